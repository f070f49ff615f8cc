"""Benchmark of the viewer's logging cost: CPU time per robot-tick and the rate it sustains.

Cases, measured in the same run:
- batched: the viewer's SwarmLogger (columns per entity, flushed when the input is drained);
- naive: the same picture with one `rr.log` call per point and per field (the baseline);
- live: the viewer service in its own process, fed over a real Zenoh router by 20 robots at 10 Hz for a few
  seconds; its CPU use (cores) is read from /proc, and the .rrd it saved is checked for every tick.
Target: keep up with 20 robots at 10 Hz using under half a core.
"""

from __future__ import annotations

import json
import math
import os
import platform
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import rerun as rr

from shared.messages import (
    Event,
    MapSnapshot,
    MapUpdate,
    Message,
    MineRecord,
    ObstacleRecord,
    PathMsg,
    Pose,
    RobotTruth,
    SimTruth,
    SimWorld,
    Status,
    Task,
    Trace,
)
from shared.scenario import Scenario, load_scenario

TARGET_ROBOTS = 20
TARGET_RATE_HZ = 10.0
TARGET_CORES = 0.5


# --------------------------------------------------------------------------------------------------------------
# a synthetic mission: what the agents, coordinator and simulator publish, without running them


def synthetic_world(scenario: Scenario) -> SimWorld:
    sc = scenario.resolved()
    return SimWorld(
        mines=tuple((m.x, m.y) for m in sc.mines),
        obstacles=tuple(tuple(map(tuple, o.as_polygon(0.0, 0.002).tolist())) for o in sc.obstacles),
    )


def _lanes(
    scenario: Scenario, index: int, count: int, swath_m: float
) -> list[tuple[float, float, float, float]]:
    """Vertical boustrophedon lanes in the index-th of `count` vertical strips of the field."""
    x0, y0, x1, y1 = scenario.field.bounds
    width = (x1 - x0) / count
    lanes = []
    x = x0 + index * width + swath_m / 2
    k = 0
    while x < x0 + (index + 1) * width:
        lanes.append((x, y0 + 0.05, x, y1 - 0.05) if k % 2 == 0 else (x, y1 - 0.05, x, y0 + 0.05))
        x += swath_m
        k += 1
    return lanes


def snapshot_at(
    scenario: Scenario, stamp_s: float, swept: np.ndarray, mines: list[MineRecord]
) -> MapSnapshot:
    rows, cols = swept.shape
    prob = np.zeros_like(swept, dtype=np.uint8)
    cell = scenario.field.cell
    x0, y0 = scenario.field.origin
    for m in mines:
        r, c = int((m.y - y0) / cell), int((m.x - x0) / cell)
        prob[max(0, r - 2) : r + 3, max(0, c - 2) : c + 3] = int(m.probability * 255)
    return MapSnapshot(
        stamp_s=stamp_s,
        origin=scenario.field.origin,
        cell_m=cell,
        rows=rows,
        cols=cols,
        coverage_grid=swept.astype(np.uint8).tobytes(),
        probability_grid=prob.tobytes(),
        coverage=float(swept.mean()),
        mines=tuple(mines),
        obstacles=(ObstacleRecord(x=0.9, y=0.9, radius_m=0.05),),
    )


def field_shape(scenario: Scenario) -> tuple[int, int]:
    """(rows, cols) of the field's grid."""
    f = scenario.field
    return int(round(f.height / f.cell)), int(round(f.width / f.cell))


def synthetic_mission(
    scenario: Scenario, ticks: int, *, map_every: int = 10, with_map: bool = True
) -> Iterator[Message]:
    """The messages of a sweep of `ticks` control periods, in publishing order, every robot sweeping its lanes."""
    robots = scenario.robots
    profile = scenario.profile(robots[0])
    period = profile.control_period_s
    speed = profile.safe_sweep_speed_mps()
    rows, cols = field_shape(scenario)
    swept = np.zeros((rows, cols), dtype=bool)
    cell = scenario.field.cell
    x0, y0 = scenario.field.origin
    true_mines = [(m.x, m.y) for m in scenario.resolved().mines]
    found: list[MineRecord] = []
    plans = []
    for i, r in enumerate(robots):
        lanes = _lanes(scenario, i, len(robots), profile.swath_m)
        pts = [(a, b) for lane in lanes for (a, b) in ((lane[0], lane[1]), (lane[2], lane[3]))]
        plans.append(np.asarray(pts, dtype=np.float64))
        yield Task(task_id=f"t{i}", robot=r.id, kind="sweep", lanes=tuple(lanes), issued_s=0.0)
        yield PathMsg(robot=r.id, stamp_s=0.0, task_id=f"t{i}", points=tuple(pts))
        yield Status(robot=r.id, stamp_s=0.0, state="moving", task_id=f"t{i}", task_state="active")
        yield Event(stamp_s=0.0, source="coordinator", kind="task_assigned", text=f"sweep t{i}", robot=r.id)
    dist = np.zeros(len(robots))
    for tick in range(ticks):
        stamp = tick * period
        truths = []
        for i, r in enumerate(robots):
            path = plans[i]
            seg = np.hypot(*np.diff(path, axis=0).T)
            cum = np.concatenate([[0.0], np.cumsum(seg)])
            s = min(dist[i], cum[-1])
            k = min(int(np.searchsorted(cum, s, side="right")) - 1, len(seg) - 1)
            t = (s - cum[k]) / seg[k] if seg[k] > 0 else 0.0
            p = path[k] + t * (path[k + 1] - path[k])
            phi = math.atan2(*(path[k + 1] - path[k])[::-1])
            x, y = (
                p[0] - profile.detector_offset_m * math.cos(phi),
                p[1] - profile.detector_offset_m * math.sin(phi),
            )
            dist[i] += speed * period
            rr_, cc = int((p[1] - y0) / cell), int((p[0] - x0) / cell)
            rad = int(profile.detector_radius_m / cell)
            swept[max(0, rr_ - rad) : rr_ + rad + 1, max(0, cc - rad) : cc + rad + 1] = True
            w = 0.1 * math.sin(0.3 * tick + i)
            yield Pose(
                robot=r.id, tick=tick, stamp_s=stamp, x=x, y=y, phi=phi, sigma_m=0.001 * tick, sweeping=True
            )
            yield Trace(
                robot=r.id,
                tick=tick,
                stamp_s=stamp,
                u_cmd=speed,
                w_cmd=w,
                u_meas=speed * 0.97,
                w_meas=w * 0.9,
                gain=2.0 / (1 + 10 * 0.01),
                ex_m=0.002 * math.sin(tick / 5),
                ey_m=0.002 * math.cos(tick / 5),
                wheel_l_radps=speed / profile.wheel_radius_m,
                wheel_r_radps=speed / profile.wheel_radius_m,
            )
            truths.append(RobotTruth(robot=r.id, x=x + 0.002, y=y - 0.002, phi=phi))
            for mx, my in true_mines:
                if math.hypot(mx - p[0], my - p[1]) < profile.detector_radius_m and not any(
                    math.hypot(m.x - mx, m.y - my) < 0.01 for m in found
                ):
                    found.append(
                        MineRecord(
                            mine_id=len(found), x=mx, y=my, probability=0.6, status="candidate", hits=1
                        )
                    )
                    yield Event(
                        stamp_s=stamp, source="coordinator", kind="mine_candidate", text="metal", robot=r.id
                    )
        yield SimTruth(tick=tick, stamp_s=stamp, robots=tuple(truths))
        if with_map and tick % map_every == map_every - 1:
            found = [
                MineRecord(mine_id=m.mine_id, x=m.x, y=m.y, probability=0.95, status="confirmed", hits=2)
                if m.status == "candidate" and len(found) > 1 and m.mine_id % 2 == 0
                else m
                for m in found
            ]
            yield MapUpdate(stamp_s=stamp, coverage=float(swept.mean()), mines=tuple(found))
            if tick % (map_every * 5) == map_every * 5 - 1:
                yield snapshot_at(scenario, stamp, swept, found)
    yield snapshot_at(scenario, (ticks - 1) * period, swept, found)
    yield Event(
        stamp_s=(ticks - 1) * period, source="coordinator", kind="mission_done", text="sweep finished"
    )


# --------------------------------------------------------------------------------------------------------------
# cases


def _memory_stream(app: str) -> rr.RecordingStream:
    rec = rr.RecordingStream(app, make_default=False, make_thread_default=False)
    rec.memory_recording()  # a sink that keeps the encoded data in memory: the encoding work is real
    return rec


def _per_tick_messages(scenario: Scenario, ticks: int) -> list[Message]:
    return [
        m
        for m in synthetic_mission(scenario, ticks, with_map=False)
        if isinstance(m, Pose | Trace | SimTruth)
    ]


def measure_batched(scenario: Scenario, ticks: int, *, ticks_per_flush: int) -> dict:
    """The SwarmLogger, flushed every `ticks_per_flush` ticks (the service flushes once per FLUSH_PERIOD_S)."""
    from services.viewer.logger import SwarmLogger

    msgs = _per_tick_messages(scenario, ticks)
    rec = _memory_stream("bench_viewer_batched")
    logger = SwarmLogger(rec, scenario)
    n_robots = len(scenario.robots)
    t0 = time.process_time()
    w0 = time.perf_counter()
    per_flush = (2 * n_robots + 1) * ticks_per_flush
    for i, m in enumerate(msgs):
        logger.handle(m)
        if (i + 1) % per_flush == 0:
            logger.flush()
    logger.flush()
    rec.flush()
    cpu = time.process_time() - t0
    wall = time.perf_counter() - w0
    rec.disconnect()
    return _metrics(cpu, wall, ticks * n_robots)


def measure_naive(scenario: Scenario, ticks: int) -> dict:
    """One rr.log per field and per point: the baseline the batched logger is compared to."""
    msgs = _per_tick_messages(scenario, ticks)
    rec = _memory_stream("bench_viewer_naive")
    n_robots = len(scenario.robots)
    a = scenario.profile(scenario.robots[0]).detector_offset_m
    t0 = time.process_time()
    w0 = time.perf_counter()
    for m in msgs:
        if isinstance(m, Pose):
            rec.set_time("tick", sequence=m.tick)
            rec.set_time("sim_time", duration=m.stamp_s)
            base = f"field/robots/{m.robot}"
            rec.log(base, rr.Transform3D(translation=[m.x, m.y, 0.0]))
            rec.log(base, rr.Transform3D(rotation=rr.RotationAxisAngle(axis=[0, 0, 1], radians=m.phi)))
            rec.log(f"field/trails/{m.robot}", rr.Points2D([[m.x, m.y]]))
            rec.log(
                f"field/h/{m.robot}", rr.Points2D([[m.x + a * math.cos(m.phi), m.y + a * math.sin(m.phi)]])
            )
        elif isinstance(m, Trace):
            rec.set_time("tick", sequence=m.tick)
            rec.set_time("sim_time", duration=m.stamp_s)
            for name in (
                "u_cmd",
                "u_meas",
                "w_cmd",
                "w_meas",
                "gain",
                "ex_m",
                "ey_m",
                "wheel_l_radps",
                "wheel_r_radps",
            ):
                rec.log(f"plots/{m.robot}/{name}", rr.Scalars([getattr(m, name)]))
        elif isinstance(m, SimTruth):
            rec.set_time("tick", sequence=m.tick)
            for rt in m.robots:
                rec.log(f"field/truth/robots/{rt.robot}", rr.Points2D([[rt.x, rt.y]]))
    rec.flush()
    cpu = time.process_time() - t0
    wall = time.perf_counter() - w0
    rec.disconnect()
    return _metrics(cpu, wall, ticks * n_robots)


def _metrics(cpu_s: float, wall_s: float, robot_ticks: int) -> dict:
    per = cpu_s / robot_ticks
    return {
        "robot_ticks": robot_ticks,
        "cpu_s": round(cpu_s, 4),
        "wall_s": round(wall_s, 4),
        "cpu_us_per_robot_tick": round(per * 1e6, 2),
        "sustained_robot_ticks_per_s": round(1.0 / per, 1) if per > 0 else math.inf,
        "cores_at_20_robots_10hz": round(per * TARGET_ROBOTS * TARGET_RATE_HZ, 4),
    }


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _proc_cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure_live(scenario: Scenario, duration_s: float = 4.0) -> dict:
    """The viewer service in its own process, fed by 20 robots at 10 Hz over a real router."""
    import zenoh

    from shared.bus import Bus, ZenohOptions

    sc = scenario.with_robots(TARGET_ROBOTS) if len(scenario.robots) < TARGET_ROBOTS else scenario
    port = _free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    ticks = int(duration_s * TARGET_RATE_HZ)
    msgs = _per_tick_messages(sc, ticks)
    with tempfile.TemporaryDirectory() as tmp, zenoh.open(conf):
        rrd = Path(tmp) / "live.rrd"
        ready_file = Path(tmp) / "ready"
        code = (
            "import sys, pathlib\n"
            "from services.viewer.service import run\n"
            "from shared.bus import ZenohOptions\n"
            "from shared.scenario import load_scenario\n"
            f"sc = load_scenario(None).with_robots({TARGET_ROBOTS})\n"
            f"sys.exit(run(ZenohOptions(connect=({endpoint!r},)), sc, mode={('save:' + str(rrd))!r},"
            f" ready=lambda info: pathlib.Path({str(ready_file)!r}).write_text(str(info))))\n"
        )
        proc = subprocess.Popen([sys.executable, "-c", code], cwd=str(Path(__file__).resolve().parents[1]))
        try:
            deadline = time.monotonic() + 30.0
            while not ready_file.exists():
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError("the viewer did not get ready")
                time.sleep(0.05)
            with Bus(ZenohOptions(connect=(endpoint,)), name="bench-pub") as bus:
                keys = bus.keys
                cpu0 = _proc_cpu_s(proc.pid)
                w0 = time.perf_counter()
                per_tick = 2 * len(sc.robots) + 1
                for i in range(0, len(msgs), per_tick):
                    for m in msgs[i : i + per_tick]:
                        if isinstance(m, Pose):
                            bus.put(keys.robot(m.robot, "pose"), m)
                        elif isinstance(m, Trace):
                            bus.put(keys.robot(m.robot, "trace"), m)
                        else:
                            bus.put(keys.sim_truth, m)
                    target = w0 + (i // per_tick + 1) / TARGET_RATE_HZ
                    threading.Event().wait(max(0.0, target - time.perf_counter()))
                wall = time.perf_counter() - w0
                cpu = _proc_cpu_s(proc.pid) - cpu0
            proc.send_signal(signal.SIGINT)
            rc = proc.wait(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        rows = _pose_rows(rrd, sc.robots[0].id)
    return {
        "robots": len(sc.robots),
        "rate_hz": TARGET_RATE_HZ,
        "wall_s": round(wall, 3),
        "viewer_cpu_s": round(cpu, 3),
        "viewer_cores": round(cpu / wall, 4),
        "exit_code": rc,
        "ticks_published": ticks,
        "ticks_logged_first_robot": rows,
    }


def _pose_rows(rrd: Path, robot_id: str) -> int:
    import rerun.chunk as rc

    store = rc.RrdReader(rrd).stream().collect()
    table = store.reader(index="tick", contents=f"/field/robots/{robot_id}").to_arrow_table()
    return table.num_rows


def run(*, ticks: int = 200, live: bool = True) -> dict:
    """The bench in SPEC section 8's JSON form."""
    scenario = load_scenario(None).with_robots(TARGET_ROBOTS)
    from services.viewer.service import FLUSH_PERIOD_S

    per_flush = max(1, int(FLUSH_PERIOD_S * TARGET_RATE_HZ))
    batched = measure_batched(scenario, ticks, ticks_per_flush=per_flush)
    every_tick = measure_batched(scenario, ticks, ticks_per_flush=1)
    naive = measure_naive(scenario, ticks)
    batched["ticks_per_flush"] = per_flush
    every_tick["ticks_per_flush"] = 1
    cases = [
        {"name": "batched", "metrics": batched},
        {"name": "batched_flush_every_tick", "metrics": every_tick},
        {"name": "naive", "metrics": naive},
    ]
    ratio = naive["cpu_us_per_robot_tick"] / batched["cpu_us_per_robot_tick"]
    targets = [
        {
            "name": "cores_at_20_robots_10hz",
            "value": batched["cores_at_20_robots_10hz"],
            "target": TARGET_CORES,
            "unit": "cores",
            "met": batched["cores_at_20_robots_10hz"] < TARGET_CORES,
        },
        {
            "name": "speedup_vs_naive",
            "value": round(ratio, 2),
            "target": 1.0,
            "unit": "x",
            "met": ratio > 1.0,
        },
    ]
    if live:
        lv = measure_live(scenario)
        cases.append({"name": "live_20_robots_10hz", "metrics": lv})
        targets.append(
            {
                "name": "live_viewer_cores",
                "value": lv["viewer_cores"],
                "target": TARGET_CORES,
                "unit": "cores",
                "met": lv["viewer_cores"] < TARGET_CORES
                and lv["ticks_logged_first_robot"] == lv["ticks_published"],
            }
        )
    return {
        "bench": "viewer",
        "machine": {
            "python": platform.python_version(),
            "machine": platform.machine(),
            "cpus": os.cpu_count(),
            "rerun": rr.__version__,
        },
        "cases": cases,
        "targets": targets,
    }


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
