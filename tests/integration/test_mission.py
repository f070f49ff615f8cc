"""The thin mission through every service as separate processes on a real router; garbage does not stop it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading

from shared.bus import Bus
from shared.messages import MissionState
from shared.scenario import load_scenario
from tests.conftest import REPO


def _wait_done(bus: Bus, timeout_s: float) -> MissionState:
    cond = threading.Condition()
    box: list[MissionState] = []

    def on_state(msg, key):
        with cond:
            box.append(msg)
            cond.notify_all()

    bus.subscribe(bus.keys.mission_state, MissionState, on_state)
    with cond:
        ok = cond.wait_for(lambda: any(m.done for m in box), timeout=timeout_s)
    assert ok, f"mission not done within {timeout_s} s; last state: {box[-1] if box else None}"
    return next(m for m in box if m.done)


NAVIGATE = """
name = "navigate-arena"
[field]
width = 1.8
height = 1.5
[[obstacles]]
x = 0.9
y = 1.2
radius = 0.06
known = true
[[robots]]
id = "r1"
start = [0.1, 0.1, 0.0]
goal = [1.6, 0.7]
[[robots]]
id = "r2"
start = [0.1, 0.3, 0.0]
goal = [1.6, 1.0]
[[robots]]
id = "r3"
start = [0.1, 0.5, 0.0]
goal = [1.3, 1.35]
[mission]
kind = "navigate"
planner = "astar"
"""


def navigate_scenario(tmp_path) -> str:
    p = tmp_path / "navigate.toml"
    p.write_text(NAVIGATE)
    return str(p)


def test_services_survive_garbage_on_every_key_and_finish(services, bus: Bus, tmp_path):
    path = navigate_scenario(tmp_path)
    scn = load_scenario(path)
    coord = services("coordinator", "coordinator", "--scenario", path)
    sim = services("sim", "sim", "--scenario", path)
    agents = [services(f"agent-{r.id}", "agent", "--robot", r.id, "--scenario", path) for r in scn.robots]
    bus.wait_alive(bus.keys.alive_robots, count=len(scn.robots), timeout_s=30.0)
    bus.wait_alive(bus.keys.alive("coordinator"), timeout_s=30.0)
    k = bus.keys
    keys = [k.mission_state, k.map_update, k.event, k.sim_truth]
    for r in scn.robots:
        keys += [k.robot(r.id, t) for t in ("telemetry", "cmd", "pose", "status", "task", "ack", "detection")]
    garbage = [b"", b"\xff" * 10, b"\x93\x01\xa4task\x90", json.dumps({"u": 1}).encode(), os.urandom(64)]
    for _ in range(20):
        for key in keys:
            for g in garbage:
                bus.put_raw(key, g)
    state = _wait_done(bus, timeout_s=90.0)
    assert state.goals_reached == len(scn.robots)
    for svc in (coord, sim, *agents):
        assert svc.proc.poll() is None, f"{svc.args[0]} died: {svc.logs()}"
    for svc in (coord, sim, agents[0]):
        assert "rejected payload" in svc.logs(), f"{svc.args[0]} did not report the garbage"


def test_swarm_up_json_summary(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "services.cli", "up", "--viewer", "none", "--json", "--scenario",
         navigate_scenario(tmp_path)], cwd=REPO, capture_output=True,
        timeout=240, env={**os.environ, "SWARM_RUN_DIR": str(REPO / "swarm-runs" / "test-up")},
    )
    assert out.returncode == 0, out.stderr.decode()[-3000:]
    doc = json.loads(out.stdout)  # one JSON document and nothing else on stdout
    for key in ("scenario", "mission", "robots", "sim_time_s", "wall_time_s", "coverage", "lower_bound_s",
                "mines_true", "mines_found", "false_alarms", "localization_error_m", "collisions",
                "mines_run_over", "mines_run_over_known", "detections_lost", "goals_reached"):
        assert key in doc, key
    assert doc["robots"] == 3 and doc["completed"] is True
    assert doc["mines_run_over_known"] == 0


def test_swarm_up_with_connect_uses_that_router(router_endpoint, fleet, tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "services.cli", "up", "--viewer", "none", "--json", "--robots", "2", "--scenario",
         navigate_scenario(tmp_path),
         "--connect", router_endpoint, "--fleet", fleet],
        cwd=REPO, capture_output=True, timeout=240,
        env={**os.environ, "SWARM_RUN_DIR": str(REPO / "swarm-runs" / "test-up-connect")},
    )
    assert out.returncode == 0, out.stderr.decode()[-3000:]
    doc = json.loads(out.stdout)
    assert doc["robots"] == 2 and doc["goals_reached"] == 2
    assert not (REPO / "swarm-runs" / "test-up-connect" / "router.log").exists()
