"""The coordinator's pure Mission (services/coordinator/mission.py) with a real SQLite store: a robot lost
mid-sweep leaves its body in the field."""

from __future__ import annotations

import math
import tomllib

from services.coordinator.mission import Mission
from services.coordinator.store import Store
from shared.messages import Pose
from shared.scenario import parse_scenario

SCENARIO = """
name = "lost-body"
[field]
width = 1.2
height = 0.8
[[robots]]
id = "r1"
start = [0.1, 0.1, 0.0]
[[robots]]
id = "r2"
start = [0.1, 0.7, 0.0]
[mission]
kind = "sweep"
"""


def _cell_free(m: Mission, x: float, y: float) -> bool:
    c = m.cov
    col, row = int((x - c.origin[0]) / c.cell_m), int((y - c.origin[1]) / c.cell_m)
    return bool(c.free[row, col])


def _lanes_near(m: Mission, x: float, y: float, r: float) -> list:
    out = []
    for pid in m.alloc.open_ids():
        for ln in m.alloc.packages[pid].lanes:
            # distance from (x, y) to the lane's segment
            dx, dy = ln.x1 - ln.x0, ln.y1 - ln.y0
            t = max(0.0, min(1.0, ((x - ln.x0) * dx + (y - ln.y0) * dy) / max(dx * dx + dy * dy, 1e-12)))
            if math.hypot(ln.x0 + t * dx - x, ln.y0 + t * dy - y) < r:
                out.append(ln)
    return out


def test_a_robot_lost_mid_sweep_is_an_obstacle_where_it_stands_until_it_comes_back(tmp_path):
    sc = parse_scenario(tomllib.loads(SCENARIO)).resolved()
    db = tmp_path / "mission.sqlite"
    m = Mission(sc, Store(db))
    for rid in ("r1", "r2"):
        m.on_alive(rid, True)
    m.tick(0.0)
    x, y = 0.6, 0.42
    m.on_pose(Pose(robot="r2", tick=10, stamp_s=1.0, x=x, y=y, phi=0.0, sweeping=True))
    assert _cell_free(m, x, y)
    m.on_alive("r2", False)
    body = m.profile.body_radius_m
    assert not _cell_free(m, x, y), "the ground under the lost robot is still counted"
    assert not _lanes_near(m, x, y, body), "an open lane still runs under the lost robot"
    assert any(e.kind == "robot_obstacle" and e.robot == "r2" for e in m.drain().events)
    m.checkpoint()
    m.store.close()
    again = Mission(sc, Store(db))  # restarted: the lost robot's body is restored with the other obstacles
    assert not _cell_free(again, x, y)
    again.on_alive("r2", True)
    assert _cell_free(again, x, y), "the robot is back: its old place is free ground again"
