"""The lockstep mission's bus floor: the bench's 8-agent topology with agents that compute nothing.

Each stand-in agent does on the bus, every tick, what a robot agent does (services/robot_agent/service.py) and
nothing else: it takes its robot's telemetry, reads and decodes the others' poses from the same polled ring, and
answers with a command, its pose and its trace (a status every simulated second); the same keys, message types
and sizes, through the same Bus. It turns its robot on the spot (so the bodies move and nobody touches) and
integrates its heading from the measured wheel speeds. It plans nothing, runs no controller, keeps no outbox.
The simulator (the product's SimService in lockstep, for a fixed number of ticks), the coordinator and the router
are the product's own, as processes. The real-time factor so measured is about the most the lockstep mission can
reach on this machine whatever its agents' algorithms cost: what 11 processes exchanging a tick's messages cost
(a real agent sends the same messages and more: paths, detections; its coordinator has less to do, its robots
standing still once at their goals, where the stand-ins' all turn to the end).

`python -m bench.lockstep_floor agent|sim ...` runs one stand-in; `bus_floor(...)` runs the whole floor.
"""

from __future__ import annotations

import argparse
import json
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from services.sim.service import SimOptions, SimService
from services.up import Child, _wait_router_line, free_port
from shared.bus import Bus, ZenohOptions
from shared.kinematics import uw_from_wheels, wrap_angle
from shared.messages import Command, Pose, Status, Telemetry, Trace
from shared.scenario import Scenario, load_scenario

SPIN_RADPS = 0.5  # each stand-in turns its robot on the spot at this rate
FLOOR_TICKS = 600  # a minute of simulated time


def echo_agent(options: ZenohOptions, scenario: Scenario, robot: str, stop: threading.Event) -> None:
    """One stand-in agent until `stop` is set: the bus traffic of a robot agent, without its computing."""
    spec = scenario.robot(robot)
    profile = scenario.profile(spec)
    with Bus(options, name=f"floor-{robot}") as bus:
        k = bus.keys
        keys = {t: k.robot(robot, t) for t in ("cmd", "pose", "trace", "status")}
        x, y, phi = spec.start
        state = {"phi": float(phi), "status_s": -1e9}  # touched by the telemetry's one callback thread only
        poses = bus.subscribe_polled(k.all_robots("pose"), Pose, remote_only=True)

        def on_telemetry(tel: Telemetry, key: str) -> None:
            poses.drain()  # the others' poses, decoded as an agent's are (it plans with them; a stand-in does not)
            _u, w_meas = uw_from_wheels(tel.wheel_r_radps, tel.wheel_l_radps, profile)
            # wrapped as an agent's heading is (a Pose refuses |phi| > 100: 200 s of turning)
            state["phi"] = phi_now = float(wrap_angle(state["phi"] + w_meas * profile.control_period_s))
            status_due = tel.stamp_s - state["status_s"] >= 1.0
            if status_due:
                state["status_s"] = tel.stamp_s
            bus.put(keys["cmd"], Command(robot=robot, tick=tel.tick, u_mps=0.0, w_radps=SPIN_RADPS))
            bus.put(keys["pose"], Pose(robot=robot, tick=tel.tick, stamp_s=tel.stamp_s, x=x, y=y, phi=phi_now,
                                       sigma_m=0.002, metal=tel.metal, sweeping=False))
            bus.put(keys["trace"], Trace(robot=robot, tick=tel.tick, stamp_s=tel.stamp_s, u_cmd=0.0,
                                         w_cmd=SPIN_RADPS, u_meas=0.0, w_meas=w_meas, gain=1.0, ex_m=0.0, ey_m=0.0,
                                         wheel_l_radps=tel.wheel_l_radps, wheel_r_radps=tel.wheel_r_radps))
            if status_due:
                bus.put(keys["status"], Status(robot=robot, stamp_s=tel.stamp_s, state="idle",
                                               battery_v=tel.battery_v))

        bus.subscribe(k.robot(robot, "telemetry"), Telemetry, on_telemetry)
        bus.token(k.alive_robot(robot))
        stop.wait()


class _TimedSim(SimService):
    """The product's simulator, noting when its first tick goes out (once every agent is alive)."""

    first_tick: float | None = None

    def _wait_start(self) -> None:
        super()._wait_start()
        self.first_tick = time.monotonic()


def run_sim(options: ZenohOptions, scenario: Scenario, ticks: int, stop: threading.Event) -> dict[str, Any]:
    """The simulator in lockstep for `ticks` ticks; its first tick's and its end's monotonic times."""
    with Bus(options, name="floor-sim") as bus:
        svc = _TimedSim(bus, scenario, SimOptions(lockstep=True, max_ticks=ticks, stop_when_done=False))
        threading.Thread(target=lambda: (stop.wait(), svc.stop.set()), daemon=True).start()
        svc.run()
        end = time.monotonic()
    return {"ticks": svc.core.tick, "first_tick": svc.first_tick, "end": end, "late_commands": svc.late_commands}


def bus_floor(scenario_path: Path, scenario: Scenario, *, ticks: int = FLOOR_TICKS, fleet: str = "benchfloor",
              timeout_s: float = 300.0, cpu=None) -> dict[str, Any]:
    """Run the floor: router, coordinator, the stand-in agents and the simulator, each a process. Returns the
    real-time factor over the simulator's ticks and, with a `cpu` sampler (bench/sim.py), each role's CPU."""
    run_dir = Path(tempfile.mkdtemp(prefix="bench-floor-"))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    zargs = ["--connect", endpoint, "--fleet", fleet]
    children: list[Child] = []
    try:
        router = Child("router", ["router", "--listen", endpoint, "--fleet", fleet], run_dir, vital=True)
        children.append(router)
        _wait_router_line(router, 60.0)
        children.append(Child("coordinator", ["coordinator", "--scenario", str(scenario_path), "--db",
                                              str(run_dir / "coordinator.sqlite"), *zargs], run_dir, vital=True))
        for spec in scenario.robots:
            children.append(Child(f"agent-{spec.id}", ["agent", "--scenario", str(scenario_path), "--robot", spec.id,
                                                       *zargs], run_dir, vital=True, module="bench.lockstep_floor"))
        sim = Child("sim", ["sim", "--scenario", str(scenario_path), "--ticks", str(ticks), *zargs], run_dir,
                    vital=True, module="bench.lockstep_floor", stdout=True)
        children.append(sim)
        try:
            out, _ = sim.proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise RuntimeError(f"the floor's simulator did not end within {timeout_s} s (see {run_dir})") from None
        lines = [ln for ln in out.decode(errors="replace").splitlines() if ln.startswith("{")]
        if sim.proc.returncode != 0 or not lines:
            raise RuntimeError(f"the floor's simulator failed (code {sim.proc.returncode}; see {sim.log_path})")
        res = json.loads(lines[-1])
    finally:
        for c in reversed(children):
            c.stop()
    shutil.rmtree(run_dir, ignore_errors=True)  # its logs are kept only when it failed
    wall = res["end"] - res["first_tick"]
    period = scenario.profile(scenario.robots[0]).control_period_s
    out_: dict[str, Any] = {"ticks": res["ticks"], "wall_s": round(wall, 3), "late_commands": res["late_commands"],
                            "real_time_factor": round(res["ticks"] * period / wall, 2) if wall > 0 else 0.0}
    if cpu is not None:
        spent = cpu.window(res["first_tick"], res["end"])
        n = max(1, res["ticks"])
        out_["cpu_ms_per_tick"] = {k: round(1000.0 * v / n, 2) for k, v in sorted(spent.items())}
        out_["cpu_ms_per_tick_total"] = round(1000.0 * sum(spent.values()) / n, 2)
    return out_


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.lockstep_floor", description=__doc__.split("\n\n")[0])
    ap.add_argument("role", choices=("agent", "sim"))
    ap.add_argument("--scenario", required=True)
    ap.add_argument("--robot")
    ap.add_argument("--ticks", type=int, default=FLOOR_TICKS)
    ap.add_argument("--connect", required=True)
    ap.add_argument("--fleet", required=True)
    a = ap.parse_args(argv)
    options = ZenohOptions(connect=(a.connect,), fleet=a.fleet)
    scenario = load_scenario(a.scenario).resolved()
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    if a.role == "agent":
        if not a.robot:
            ap.error("agent: --robot is required")
        echo_agent(options, scenario, a.robot, stop)
    else:
        print(json.dumps(run_sim(options, scenario, a.ticks, stop)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
