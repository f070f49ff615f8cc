"""A whole navigate mission with robot r2 replaced by the real firmware in simavr (`swarm sim --hil r2=ELF`).

Every service is a process on a real router. The simulator moves r2 from the wheel speeds of the harness's motor
model and feeds r2's true ranges and metal to the firmware's pins; r2's agent talks to the firmware over the
harness's pty (`--link serial:PTY`) and sees only the firmware's telemetry. An unknown post beside r2's path
(not on it) is seen by the firmware's left HC-SR04: the agent's obstacle report lands on the post, which holds
only if the echo pulses the harness made from the simulator's range had the right width.
"""

from __future__ import annotations

import json
import math
import re
import threading
import time
from pathlib import Path

from services.sim.hil_bridge import EVENT_KIND, hil_key
from shared.bus import Bus, BusError
from shared.messages import Detection, Event, MissionState, Pose, SimTruth, Status, Telemetry, Trace
from shared.scenario import load_scenario
from tests.hil.conftest import ELF

MISSION_DEADLINE_S = 90.0  # wall clock; the mission takes about 20 s of it
START_DEADLINE_S = 30.0
POSE_MARGIN_M = 0.03  # odometry (Euler on the firmware's measured speeds) against the true arc motion
POST = (0.45, 0.92, 0.03)  # x, y, radius (m): beside r2's lane, 0.08 m from its left rim

SCENARIO = f"""
# the thesis arena (field, known obstacles, mines), two robots, goals 0.6 m straight ahead
name = "hil-navigate"

[field]
origin = [0.0, 0.0]
width = 1.8
height = 1.5
cell = 0.01

[[obstacles]]
x = 0.9
y = 1.2
radius = 0.06
known = true

[[obstacles]]
x = 1.45
y = 0.35
width = 0.2
height = 0.1
known = true

[[obstacles]]
x = {POST[0]}
y = {POST[1]}
radius = {POST[2]}
known = false

[[mines]]
x = 0.8
y = 0.6

[[mines]]
x = 1.3
y = 0.9

[[mines]]
x = 0.45
y = 1.1

[[robots]]
id = "r1"
start = [0.15, 0.15, 0.0]
goal = [0.75, 0.15]

[[robots]]
id = "r2"
start = [0.15, 0.75, 0.0]
goal = [0.75, 0.75]

[mission]
kind = "navigate"
planner = "astar"
"""


class Recorder:
    """Every message of some kinds, kept in arrival order, with a condition to wait on."""

    def __init__(self, bus: Bus):
        self.cond = threading.Condition()
        self.got: dict[str, list] = {}
        self.bus = bus

    def record(self, name: str, key: str, cls) -> None:
        self.got[name] = []

        def on_msg(msg, _key: str) -> None:
            with self.cond:
                self.got[name].append(msg)
                self.cond.notify_all()

        self.bus.subscribe(key, cls, on_msg)

    def wait(self, predicate, timeout_s: float, what: str):
        with self.cond:
            ok = self.cond.wait_for(predicate, timeout=timeout_s)
        assert ok, f"{what} within {timeout_s} s; got {[(k, len(v)) for k, v in self.got.items()]}"


def _query_hil(bus: Bus, robot: str, timeout_s: float) -> dict:
    """The simulator's answer on FLEET/sim/hil/ROBOT (retried until the queryable is routed)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            ev = bus.get_one(hil_key(bus.keys, robot), Event, timeout_s=1.0)
            assert ev.kind == EVENT_KIND and ev.robot == robot
            return json.loads(ev.text)
        except BusError:
            if time.monotonic() >= deadline:
                raise


def test_navigate_mission_with_r2_on_the_firmware(firmware_built, services, bus: Bus, tmp_path: Path):
    t0 = time.monotonic()
    path = tmp_path / "hil-navigate.toml"
    path.write_text(SCENARIO)
    scn = load_scenario(path)
    k = bus.keys
    rec = Recorder(bus)
    rec.record("state", k.mission_state, MissionState)
    rec.record("truth", k.sim_truth, SimTruth)
    rec.record("events", k.event, Event)
    rec.record("r2_telemetry", k.robot("r2", "telemetry"), Telemetry)
    rec.record("r1_telemetry", k.robot("r1", "telemetry"), Telemetry)
    rec.record("r2_trace", k.robot("r2", "trace"), Trace)
    rec.record("r2_status", k.robot("r2", "status"), Status)
    rec.record("r2_detection", k.robot("r2", "detection"), Detection)
    rec.record("r1_pose", k.robot("r1", "pose"), Pose)
    rec.record("r2_pose", k.robot("r2", "pose"), Pose)

    coord = services("coordinator", "coordinator", "--scenario", str(path))
    sim = services("sim", "sim", "--scenario", str(path), "--hil", f"r2={ELF}")
    bus.wait_alive(k.alive("sim"), timeout_s=START_DEADLINE_S)
    hil = _query_hil(bus, "r2", START_DEADLINE_S)
    assert hil["serial3"].startswith("/dev/"), hil
    assert hil["steps"] == 0  # paused until every agent is up
    agents = [
        services("agent-r1", "agent", "--robot", "r1", "--scenario", str(path)),
        services("agent-r2", "agent", "--robot", "r2", "--scenario", str(path), "--link", f"serial:{hil['serial3']}"),
    ]

    rec.wait(
        lambda: any(m.done for m in rec.got["state"]),
        MISSION_DEADLINE_S,
        f"mission not done (sim log: {sim.logs()[-1500:]})",
    )
    done = next(m for m in rec.got["state"] if m.done)
    assert done.goals_reached == 2, done
    assert sim.proc.wait(timeout=15.0) == 0, sim.logs()  # the simulator stops with the mission
    for svc in (coord, *agents):
        assert svc.proc.poll() is None, f"{svc.args[0]} died: {svc.logs()}"

    # the firmware ran the whole mission, its UART busy both ways, no crash, no reset, every answer on time
    m = re.search(r"r2 firmware final (\{.*\})", sim.logs())
    assert m, sim.logs()
    final = json.loads(m.group(1))
    assert final["crashed"] is False and final["unexpected_resets"] == 0, final
    assert final["uart3"]["tx"] > 100 * final["tick"]["count"] > 0, final  # a telemetry line per tick
    assert final["uart3"]["rx"] > 20 * final["tick"]["count"], final  # a command line per telemetry
    assert final["uart3"]["dropped"] == 0, final
    assert final["late_answers"] == 0, final
    ticks = rec.got["truth"][-1].tick
    assert abs(final["steps"] - ticks) <= 1, (final["steps"], ticks)

    # r2's agent lived on the firmware's telemetry: no simulated telemetry for it, a trace per firmware tick
    assert not rec.got["r2_telemetry"], "the simulator published simulated telemetry for the firmware robot"
    assert len(rec.got["r1_telemetry"]) >= ticks
    traces = rec.got["r2_trace"]
    assert len(traces) >= 0.9 * final["tick"]["count"], (len(traces), final["tick"])
    assert max(t.tick for t in traces) <= final["tick"]["count"] + 1  # the firmware's own sequence numbers
    top = max(max(abs(t.wheel_l_radps), abs(t.wheel_r_radps)) for t in traces)
    assert top > 1.0, "the firmware never reported turning wheels"
    assert any(s.goals_reached == 1 and s.link_ok for s in rec.got["r2_status"]), rec.got["r2_status"][-3:]

    # r2's true pose, moved by the harness's motor model, ended with its point h (the detector) at its goal
    tol = scn.mission.goal_tolerance_m
    for r in scn.robots:
        truth = next(t for t in rec.got["truth"][-1].robots if t.robot == r.id)
        a = scn.profile(r).detector_offset_m
        hx, hy = truth.x + a * math.cos(truth.phi), truth.y + a * math.sin(truth.phi)
        err = math.hypot(hx - r.goal[0], hy - r.goal[1])
        odo = rec.got[f"{r.id}_pose"][-1]
        print(r.id, "truth", truth, "h", (hx, hy), "odometry", odo)
        assert err <= tol + POSE_MARGIN_M, f"{r.id}'s point h ended {err:.3f} m from its goal {r.goal}: {truth}"

    # the post beside the lane: seen by the firmware's left sensor, reported on its surface
    obstacles = [d for d in rec.got["r2_detection"] if d.kind == "obstacle"]
    assert obstacles, "the firmware's range readings never showed the post beside r2's lane"
    px, py, pr = POST
    for d in obstacles:
        off = math.hypot(d.x - px, d.y - py) - pr
        assert abs(off) <= d.size_m / 2 + 0.02, f"obstacle report {off:.3f} m off the post's surface: {d}"
    print(f"HIL mission: {ticks} ticks, worst firmware tick {final['tick'].get('work_max_cycles')} cycles, "
          f"{len(obstacles)} post reports, {time.monotonic() - t0:.1f} s wall")
