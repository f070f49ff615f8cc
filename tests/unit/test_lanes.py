"""Lanes: their footprints cover the reachable free field, and the body never touches a known obstacle."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.coordinator.lanes import (
    Lane,
    LaneParams,
    LanePlanner,
    confirm_lane,
    footprint_mask,
    split_lanes,
)
from shared.geometry import Circle, Polygon, Rect
from shared.kinematics import RobotProfile, load_profile
from shared.scenario import load_scenario

# the straight lanes' geometry (the footprint's swath apart: the tightest); the default profile's weave lanes
# (its swing's band apart) where the tests say so
PROFILE = load_profile("thesis-robot-straight")
PARAMS = LaneParams.from_profile(PROFILE, lane_overlap_m=0.01)
WEAVE_PARAMS = LaneParams.from_profile(RobotProfile(), lane_overlap_m=0.01)
BOTH = pytest.mark.parametrize("params", [PARAMS, WEAVE_PARAMS], ids=["straight", "weave"])


def body_clearance(planner: LanePlanner, lane: Lane, step_m: float = 0.001) -> float:
    """Smallest distance from the body disc to an obstacle or the border along a lane (exact geometry)."""
    n = max(2, int(math.ceil(lane.length_m / step_m)) + 1)
    t = np.linspace(0.0, 1.0, n)
    hx = lane.x0 + t * (lane.x1 - lane.x0)
    hy = lane.y0 + t * (lane.y1 - lane.y0)
    h = lane.heading_rad
    ax, ay = hx - PARAMS.detector_offset_m * math.cos(h), hy - PARAMS.detector_offset_m * math.sin(h)
    return float(planner.clearance(ax, ay).min()) - PARAMS.body_radius_m


def coverage_of(plan, planner, params: LaneParams = PARAMS) -> float:
    """Share of the reachable field within the band a lane sweeps whole (the footprint; weaving, the swing's)."""
    fp = footprint_mask(plan.lanes, planner.bounds, planner.cell_m, params.band_m)
    return float((fp & plan.reachable).sum()) / float(plan.reachable.sum())


@BOTH
def test_default_scenario_lanes_cover_reachable_field_and_keep_body_clear(params):
    sc = load_scenario(None)
    planner = LanePlanner(sc.field.bounds, sc.field.cell, sc.known_obstacles, params)
    plan = planner.plan(len(sc.robots))
    assert coverage_of(plan, planner, params) >= 0.99
    assert min(body_clearance(planner, ln) for ln in plan.lanes) >= 0.0
    # the exclusion is reported and modest: the two border bands along the lanes plus slivers by obstacles
    assert 0 < plan.report["unreachable_m2"] < 0.1 * plan.report["free_m2"]
    assert len(plan.packages) >= len(sc.robots)
    # every lane is used exactly once
    assert sum(len(p.lanes) for p in plan.packages) == plan.report["lanes"]


@BOTH
@pytest.mark.parametrize("seed", range(6))
def test_random_fields(seed, params):
    rng = np.random.default_rng(seed)
    w, h = rng.uniform(1.0, 2.5), rng.uniform(0.8, 2.0)
    obstacles = []
    for _ in range(rng.integers(1, 6)):
        kind = rng.integers(3)
        x, y = rng.uniform(0.2, w - 0.2), rng.uniform(0.2, h - 0.2)
        if kind == 0:
            obstacles.append(Circle(x, y, rng.uniform(0.03, 0.12), known=True))
        elif kind == 1:
            obstacles.append(Rect(x, y, rng.uniform(0.05, 0.3), rng.uniform(0.05, 0.3), known=True))
        else:
            obstacles.append(Polygon(((x, y), (x + 0.15, y), (x + 0.05, y + 0.12)), known=True))
    planner = LanePlanner((0.0, 0.0, w, h), 0.01, obstacles, params)
    plan = planner.plan(int(rng.integers(1, 8)))
    assert plan.uncoverable_cells == 0
    assert coverage_of(plan, planner, params) >= 0.99
    assert min(body_clearance(planner, ln) for ln in plan.lanes) >= 0.0


@BOTH
def test_lanes_along_longer_side(params):
    planner = LanePlanner((0.0, 0.0, 0.8, 1.6), 0.01, [], params)
    plan = planner.plan(2)
    assert planner.axis == "y"
    assert all(abs(ln.x1 - ln.x0) < 1e-9 for ln in plan.lanes)
    assert coverage_of(plan, planner, params) >= 0.99


def test_regular_rows_spacing_and_alternation():
    planner = LanePlanner((0.0, 0.0, 1.0, 1.0), 0.01, [], PARAMS)
    rows = planner.regular_rows()
    ys = np.array([r[0].y0 for r in rows])
    assert np.all(np.diff(ys) <= PARAMS.spacing_m + 1e-9)
    for k, r in enumerate(rows):
        assert (r[0].x1 > r[0].x0) == (k % 2 == 0)


def test_split_by_discovered_obstacle():
    lanes = [Lane(0.2, 0.5, 1.6, 0.5), Lane(1.6, 0.9, 0.2, 0.9)]
    rock = Circle(0.9, 0.5, 0.05, known=True)
    out = split_lanes(lanes, rock, PARAMS)
    assert len(out) == 3  # the first lane is cut in two, the second is untouched
    assert out[2] == lanes[1]
    planner = LanePlanner((0.0, 0.0, 1.8, 1.5), 0.01, [rock], PARAMS)
    for ln in out[:2]:
        assert body_clearance(planner, ln) >= 0.0
    # the detector leads: the piece before the rock ends closer to it than the body could
    assert out[0].x1 > 0.9 - 0.05 - PARAMS.clearance_m


def test_confirm_lane_stops_body_short_of_candidate():
    planner = LanePlanner((0.0, 0.0, 1.8, 1.5), 0.01, [], PARAMS)
    ln = confirm_lane(planner, 0.9, 0.7, math.pi / 2)
    assert ln is not None
    body_front = ln.y1 - PARAMS.detector_offset_m + PARAMS.body_radius_m
    assert body_front < 0.7  # the body never reaches the candidate
    assert abs(ln.y1 - 0.7) <= PARAMS.detector_radius_m  # the detector is over it at the end


def test_gap_lanes_beside_a_detected_mine_keep_the_body_clear_and_reach_across_the_lanes():
    """Around a detected mine, lanes along the sweep's axis cannot put the detector beside it (the body would
    cross the keep-out): the gap lanes keep the body clear of the keep-out and sweep that ground from across,
    and only what no heading reaches leaves the coverage's denominator."""
    bounds = (0.0, 0.0, 1.2, 0.8)
    planner = LanePlanner(bounds, 0.01, [], PARAMS)
    assert planner.axis == "x"
    mine = Circle(0.6, 0.4, PROFILE.keepout_radius_m, known=True)
    # the ground beside the mine, across the lanes: 4-6 cm above and below it
    gx, gy = np.meshgrid(planner.xc, planner.yc)
    beside = (np.abs(gx - 0.6) <= 0.01) & (np.abs(np.abs(gy - 0.4) - 0.05) <= 0.01)
    along_only = LanePlanner(bounds, 0.01, [mine], PARAMS)
    assert not (along_only.reachable_mask() & beside).any(), "the x lanes do reach it: the test shows nothing"
    reach = planner.reachable_with([mine])
    assert reach[beside].all(), "ground beside the mine dropped from coverage though a y lane reaches it"
    assert not reach[mine.contains(gx, gy)].any(), "the keep-out itself is not counted"
    assert reach[planner.reachable_mask() & ~reach].sum() == 0
    pkgs, left = planner.gap_packages(beside, first_id=0, keepouts=[mine])
    lanes = [ln for p in pkgs for ln in p.lanes]
    assert lanes and left == 0
    assert any(abs(ln.x1 - ln.x0) < 1e-9 for ln in lanes), "no lane across the sweep's axis"
    with_mine = LanePlanner(bounds, 0.01, [mine], PARAMS)
    for ln in lanes:
        assert body_clearance(with_mine, ln) >= PARAMS.margin_m - 1e-3, f"{ln} brings the body onto the keep-out"
    fp = footprint_mask(lanes, bounds, 0.01, PARAMS.detector_radius_m)
    assert fp[beside].all()


def test_gap_packages_are_shared_out_among_the_robots():
    bounds = (0.0, 0.0, 1.8, 1.5)
    planner = LanePlanner(bounds, 0.01, [], PARAMS)
    gap = np.zeros((planner.rows, planner.cols), dtype=bool)
    for k in range(6):  # six short gaps, 0.15 m each, 0.2 m apart
        gap[20 + 20 * k : 23 + 20 * k, 80:95] = True
    one, _ = planner.gap_packages(gap, first_id=0)
    three, _ = planner.gap_packages(gap, first_id=0, parts=3)
    assert len(three) > len(one) and len(three) >= 3
    # each at most a third of the lanes' length (0.5 m at least), or a single lane
    limit = max(0.5, sum(ln.length_m for p in one for ln in p.lanes) / 3)
    assert all(p.length_m <= limit + 1e-9 or len(p.lanes) == 1 for p in three)
