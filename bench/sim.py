"""Bench `sim`: robot-ticks per second of the simulator's pure core for 1, 10 and 50 robots.

The baseline, measured in the same run, is the straightforward way: one single-robot SimCore per robot, stepped
in a Python loop (the same physics and sensors, nothing shared across robots). The ratio says what vectorising
across robots buys (about 1 with one robot, by construction). Wall-clock rates are the figures; CPU-time
rates are reported beside them because the machine may be shared. The lead's part of this bench adds the 8-agent lockstep mission's real-time factor.
"""

from __future__ import annotations

import os
import platform
import time
from dataclasses import replace
from typing import Any

import numpy as np

from services.sim.core import SimCore
from shared.scenario import Scenario, parse_scenario

ROBOT_COUNTS = (1, 10, 50)
TARGET_ROBOT_TICKS_PER_S = 5000.0  # issue 4: the pure core with 50 robots
FIELD_M = 10.0
SPACING_M = 0.8


def bench_scenario(n_robots: int, *, seed: int = 1) -> Scenario:
    """A 10 m x 10 m field with 12 obstacles of every kind, 100 mines and n robots on a grid."""
    per_row = int(FIELD_M // SPACING_M) - 1
    robots = [
        {"id": f"r{i + 1}", "start": [SPACING_M * (1 + i % per_row), SPACING_M * (1 + i // per_row), 0.0]}
        for i in range(n_robots)
    ]
    data: dict[str, Any] = {
        "name": f"bench-sim-{n_robots}",
        "field": {"width": FIELD_M, "height": FIELD_M, "cell": 0.05},
        "obstacles": [
            {"x": 9.3, "y": 9.3, "width": 0.4, "height": 0.3},
            {"polygon": [[9.0, 0.3], [9.6, 0.3], [9.3, 0.8]]},
        ],
        "robots": robots,
        "random": {"seed": seed, "mines": 100, "obstacles": 10, "start_clearance": 0.3},
    }
    return parse_scenario(data, source="<bench sim>").resolved()


def _commands(robots: list[str], tick: int) -> list[tuple[str, float, float]]:
    return [(rid, 0.12 + 0.02 * (k % 3), 0.4 * np.sin(0.05 * tick + k)) for k, rid in enumerate(robots)]


def _timed(step_fns, robots: int, ticks: int, repeats: int = 3) -> list[tuple[float, float]]:
    """Best (wall, CPU) robot-ticks per second of each stepping function over `repeats` runs of `ticks` ticks,
    the functions taking turns so a busy machine slows them alike."""
    best = [[0.0, 0.0] for _ in step_fns]
    for fn in step_fns:  # warm-up
        for t in range(3):
            fn(t)
    for repeat in range(repeats):
        for k, fn in enumerate(step_fns):
            wall, cpu = time.perf_counter(), time.process_time()
            for t in range(ticks):
                fn(3 + repeat * ticks + t)
            wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
            best[k][0] = max(best[k][0], robots * ticks / wall)
            best[k][1] = max(best[k][1], robots * ticks / max(cpu, 1e-9))
    return [(w, c) for w, c in best]


def _vectorised(scenario: Scenario):
    core = SimCore(scenario, seed=1)

    def step_all(tick: int) -> None:
        for rid, u, w in _commands(core.robots, tick):
            core.set_command(rid, u, w)
        core.step()
        core.telemetries()

    return step_all


def _per_robot_loop(scenario: Scenario):
    """The baseline: a single-robot core per robot, each stepped on its own."""
    cores = [SimCore(replace(scenario, robots=(r,)), seed=1) for r in scenario.robots]
    robots = [c.robots[0] for c in cores]

    def step_all(tick: int) -> None:
        for core, (rid, u, w) in zip(cores, _commands(robots, tick), strict=True):
            core.set_command(rid, u, w)
            core.step()
            core.telemetries()

    return step_all


def machine() -> dict[str, Any]:
    return {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "cpus": os.cpu_count(),
        "processor": platform.processor() or platform.machine(),
    }


def run(*, ticks: int | None = None, lockstep: bool = True) -> dict[str, Any]:
    """Measure every case, best of 3 repeats of `ticks` ticks (default: 500 robot-ticks, at least 50 ticks)."""
    cases = []
    targets = []
    for n in ROBOT_COUNTS:
        sc = bench_scenario(n)
        k = ticks or max(50, 500 // n)
        (vec, vec_cpu), (loop, loop_cpu) = _timed([_vectorised(sc), _per_robot_loop(sc)], n, k)
        cases.append(
            {
                "name": f"core_{n}_robots",
                "metrics": {
                    "robots": n,
                    "ticks": k,
                    "robot_ticks_per_s": round(vec, 1),
                    "robot_ticks_per_cpu_s": round(vec_cpu, 1),
                    "ms_per_tick": round(1000.0 * n / vec, 3),
                    "baseline_per_robot_loop_robot_ticks_per_s": round(loop, 1),
                    "baseline_per_robot_loop_robot_ticks_per_cpu_s": round(loop_cpu, 1),
                    "ratio_vs_per_robot_loop": round(vec / loop, 2),
                    "real_time_factor": round(vec / n * sc.profile(sc.robots[0]).control_period_s, 1),
                },
            }
        )
        if n == max(ROBOT_COUNTS):
            targets.append(
                {
                    "name": f"core_{n}_robots_robot_ticks_per_s",
                    "value": round(vec, 1),
                    "target": TARGET_ROBOT_TICKS_PER_S,
                    "unit": "robot-ticks/s",
                    "met": vec >= TARGET_ROBOT_TICKS_PER_S,
                }
            )
    if not lockstep:
        return {"bench": "sim", "machine": machine(), "cases": cases, "targets": targets}
    rtf = lockstep_mission_rtf()
    cases.append({"name": "lockstep_mission_8_agents", "metrics": rtf})
    targets.append({"name": "lockstep_8_agents_real_time_factor", "value": rtf["real_time_factor"],
                    "target": LOCKSTEP_TARGET_RTF, "unit": "x real time",
                    "met": rtf["real_time_factor"] >= LOCKSTEP_TARGET_RTF})
    return {"bench": "sim", "machine": machine(), "cases": cases, "targets": targets}


LOCKSTEP_TARGET_RTF = 20.0
LOCKSTEP_SCENARIO = """
name = "bench-lockstep"
[field]
width = 3.0
height = 2.0
[mission]
kind = "navigate"
time_limit_s = 300
"""
CPU_SAMPLE_S = 0.2  # how often the services' CPU times are read (/proc): every 50 ms, reading every thread's
# list of children too, the sampler took a tenth of a core from the mission it measured (2 cores, 11 services)


def lockstep_scenario_text(n_agents: int = 8) -> str:
    """The bench's field with n robots in a column, each with its goal straight across."""
    lines = [LOCKSTEP_SCENARIO]
    for i in range(n_agents):
        y = round(0.15 + 0.22 * i, 2)
        lines.append(f"[[robots]]\nid = \"r{i + 1}\"\nstart = [0.15, {y}, 0.0]\ngoal = [2.6, {y}]\n")
    return "\n".join(lines)


class _CpuSampler:
    """CPU seconds (user + system) of every child process of this one (the services `swarm up` starts), by
    service, read from /proc every CPU_SAMPLE_S; `window(t0, t1)` gives each service's CPU spent between two
    monotonic times (the samples nearest to them; a process that ended keeps its last reading)."""

    def __init__(self) -> None:
        import threading

        self.samples: list[tuple[float, dict[int, float]]] = []
        self.role: dict[int, str] = {}
        self.stop = threading.Event()
        self.tck = os.sysconf("SC_CLK_TCK")
        self.thread = threading.Thread(target=self._loop, name="cpu-sampler", daemon=True)

    def __enter__(self) -> _CpuSampler:
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop.set()
        self.thread.join()

    def _children(self, pid: int) -> list[int]:
        out: list[int] = []
        try:
            for t in os.listdir(f"/proc/{pid}/task"):
                with open(f"/proc/{pid}/task/{t}/children") as f:
                    out += [int(x) for x in f.read().split()]
        except OSError:
            pass
        return out

    def _loop(self) -> None:
        last: dict[int, float] = {}
        while not self.stop.is_set():
            for pid in self._children(os.getpid()):
                try:
                    with open(f"/proc/{pid}/stat") as f:
                        fields = f.read().rsplit(")", 1)[1].split()
                    if self.role.get(pid, "other") == "other":  # read again until the child has exec'd its service
                        with open(f"/proc/{pid}/cmdline") as f:
                            argv = f.read().split("\0")
                        ours = len(argv) > 3 and argv[1] == "-m" and argv[2] in ("services.cli", "bench.lockstep_floor")
                        self.role[pid] = argv[3] if ours else "other"
                    last[pid] = (int(fields[11]) + int(fields[12])) / self.tck
                except (OSError, IndexError, ValueError):
                    pass
            self.samples.append((time.monotonic(), dict(last)))
            self.stop.wait(CPU_SAMPLE_S)

    def window(self, t0: float, t1: float) -> dict[str, float]:
        a = min(self.samples, key=lambda s: abs(s[0] - t0))[1]
        b = min(self.samples, key=lambda s: abs(s[0] - t1))[1]
        out: dict[str, float] = {}
        for pid, cpu in b.items():
            role = self.role.get(pid, "other")
            out[role] = out.get(role, 0.0) + cpu - a.get(pid, 0.0)
        return out


def lockstep_mission_rtf(n_agents: int = 8) -> dict[str, Any]:
    """Real-time factor of a lockstep navigate mission: 8 agents as separate processes through a router.

    Measured from the first tick to the end as simulated seconds per wall second; the whole `swarm up` run
    (process start-up included) is reported beside it, and the CPU each service spent per tick in that window
    (summed over its processes: what a faster lockstep has to cut, on a machine of `cpus` cores).

    Baseline, in the same run: the same scenario in one process (services/inproc.py: the same simulator core,
    agent cores and mission, called in turn, no bus and no processes). Its real-time factor says what the
    computing costs; the ratio, what the processes and the bus add. The mission's length is not the same
    (timing decides how the robots yield to each other), which is why the factors are per simulated second.

    The other bound, also in the same run: the bus floor (bench/lockstep_floor.py), the same processes and
    the same messages a tick with stand-in agents that compute nothing, for 600 ticks: about the most the
    mission could reach on this machine with agents, however fast, that talk as these do."""
    import tempfile
    import tomllib
    from pathlib import Path

    from bench.lockstep_floor import bus_floor
    from services.inproc import run_mission
    from services.up import UpOptions
    from services.up import run as up_run
    from shared.bus import ZenohOptions

    tmp = Path(tempfile.mkdtemp(prefix="bench-lockstep-"))
    path = tmp / "scenario.toml"
    path.write_text(lockstep_scenario_text(n_agents))
    scn = parse_scenario(tomllib.loads(path.read_text()), str(path))
    with _CpuSampler() as cpu:
        t_start = time.monotonic()
        summary = up_run(ZenohOptions(fleet="benchlockstep"), scn,
                         UpOptions(scenario_path=str(path), viewer="none", run_dir=str(tmp / "run")))
    sim_s = float(summary["sim_time_s"])
    wall = float(summary.get("mission_wall_s") or summary["wall_time_s"])
    ticks = max(1, round(sim_s / scn.profile(scn.robots[0]).control_period_s))
    # the window: wall_time_s runs from t_start to the services stopped, mission_wall_s from the first tick to
    # the mission's end (before they are stopped); the stopping takes what is left
    first_tick = t_start + float(summary["wall_time_s"]) - wall - float(summary.get("stop_wall_s") or 0.0)
    spent = cpu.window(first_tick, first_tick + wall)
    with _CpuSampler() as floor_cpu:
        floor = bus_floor(path, scn.resolved(), cpu=floor_cpu)
    t0 = time.perf_counter()
    inproc = run_mission(scn, seed=0)
    inproc_wall = time.perf_counter() - t0
    inproc_rtf = float(inproc.truth.stamp_s) / inproc_wall if inproc_wall > 0 else 0.0
    rtf = sim_s / wall if wall > 0 else 0.0
    return {"agents": n_agents, "sim_time_s": sim_s, "mission_wall_s": round(wall, 3),
            "total_wall_s": summary["wall_time_s"], "completed": summary["completed"],
            "real_time_factor": round(rtf, 2),
            "cpu_ms_per_tick": {k: round(1000.0 * v / ticks, 2) for k, v in sorted(spent.items())},
            "cpu_ms_per_tick_total": round(1000.0 * sum(spent.values()) / ticks, 2),
            "baseline_inproc_sim_time_s": round(float(inproc.truth.stamp_s), 1),
            "baseline_inproc_real_time_factor": round(inproc_rtf, 2),
            "ratio_vs_inproc": round(rtf / inproc_rtf, 3) if inproc_rtf > 0 else None,
            "bus_floor": floor,
            "ratio_vs_bus_floor": (round(rtf / floor["real_time_factor"], 3) if floor["real_time_factor"] > 0
                                   else None)}


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
