"""The coordinator's pure Mission (services/coordinator/mission.py) with a real SQLite store: a robot lost
mid-sweep leaves its body in the field."""

from __future__ import annotations

import tomllib

from services.coordinator.mission import Mission
from services.coordinator.store import Store
from shared.geometry import segment_point_distance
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
    return [ln for pid in m.alloc.open_ids() for ln in m.alloc.packages[pid].lanes
            if segment_point_distance((ln.x0, ln.y0), (ln.x1, ln.y1), (x, y)) < r]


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


def test_regions_allocation_gives_each_robot_its_own_region_and_survives_a_restart(tmp_path):
    """`mission.allocation = "regions"`: each robot's first package is its region's first, the regions are
    saved, and a restarted coordinator has the same regions and owners."""
    sc = parse_scenario(tomllib.loads(SCENARIO + 'allocation = "regions"\n'), "regions.toml")
    db = tmp_path / "m.sqlite"
    m = Mission(sc, Store(db))
    assert sc.mission.allocation == "regions"
    assert len(m.alloc.regions) == 2 and sorted(m.alloc.region_of_robot.values()) == [0, 1]
    for rid in ("r1", "r2"):
        m.on_alive(rid, True)
    m.tick(0.0)
    firsts = {rid: m.alloc.held_by(rid) for rid in ("r1", "r2")}
    assert firsts == {rid: m.alloc.regions[g][0] for rid, g in m.alloc.region_of_robot.items()}
    m.checkpoint()
    regions, owners = m.alloc.regions, dict(m.alloc.region_of_robot)
    m.store.close()
    m2 = Mission(sc, Store(db))
    assert m2.alloc.regions == regions and m2.alloc.region_of_robot == owners

