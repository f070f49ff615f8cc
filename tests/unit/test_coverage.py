"""Coverage grid: footprint marks match a brute-force rasterisation; fraction, gaps and bytes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.coordinator.coverage import CoverageGrid
from services.coordinator.lanes import LaneParams, LanePlanner
from shared.kinematics import RobotProfile, load_profile

# the default profile weaves (its lanes its swing's band apart); the straight lanes the footprint's swath apart
PROFILES = pytest.mark.parametrize("profile", [RobotProfile(), load_profile("thesis-robot-straight")],
                                   ids=["weave", "straight"])

BOUNDS = (-0.3, 0.2, 1.2, 1.1)
CELL = 0.01


def brute(segments, radius):
    """Per-cell loop: a cell is swept when its centre is within radius of some segment."""
    x0, y0, x1, y1 = BOUNDS
    rows, cols = round((y1 - y0) / CELL), round((x1 - x0) / CELL)
    out = np.zeros((rows, cols), dtype=bool)
    for i in range(rows):
        cy = y0 + (i + 0.5) * CELL
        for j in range(cols):
            cx = x0 + (j + 0.5) * CELL
            for ax, ay, bx, by in segments:
                ex, ey = bx - ax, by - ay
                l2 = ex * ex + ey * ey
                t = 0.0 if l2 == 0 else min(1.0, max(0.0, ((cx - ax) * ex + (cy - ay) * ey) / l2))
                if (cx - ax - t * ex) ** 2 + (cy - ay - t * ey) ** 2 <= radius * radius + 1e-12:
                    out[i, j] = True
                    break
    return out


coord = st.floats(-0.5, 1.4, allow_nan=False)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(coord, coord, coord, coord), min_size=1, max_size=6), st.floats(0.005, 0.06))
def test_marks_match_brute_force(segs, radius):
    grid = CoverageGrid(BOUNDS, CELL)
    grid.mark_segments(np.array(segs), radius)
    assert np.array_equal(grid.swept, brute(segs, radius))


def test_fast_robot_leaves_no_gap_between_poses():
    grid = CoverageGrid(BOUNDS, CELL, max_gap_m=1.0)
    for x in np.arange(0.0, 1.0, 0.15):  # 15 cm per pose, footprint only 5 cm wide
        grid.on_pose("r1", float(x), 0.5, 0.025)
    row = grid.swept[round((0.5 - BOUNDS[1]) / CELL - 0.5)]
    cols = np.flatnonzero(row)
    assert cols.size and np.all(np.diff(cols) == 1)  # one unbroken strip


def test_coverage_gaps_and_bytes():
    free = np.ones((90, 150), dtype=bool)
    free[:, :10] = False  # not counted
    grid = CoverageGrid(BOUNDS, CELL, free)
    assert grid.coverage() == 0.0
    grid.swept[:, :] = True
    grid.swept[40:45, 50:60] = False  # one gap
    grid.swept[80:82, 100:101] = False  # another
    grid.swept[:, :10] = False  # uncounted cells do not matter
    assert abs(grid.coverage() - (1 - 52 / free.sum())) < 1e-12
    gaps = grid.gaps()
    assert sorted(len(g) for g in gaps) == [2, 50]
    blob = grid.to_bytes()
    assert len(blob) == 90 * 150
    other = CoverageGrid(BOUNDS, CELL, free)
    other.load_bytes(blob)
    assert np.array_equal(other.swept, grid.swept)


@PROFILES
def test_gaps_become_lanes_that_close_them(profile):
    params = LaneParams.from_profile(profile, 0.01)
    planner = LanePlanner((0.0, 0.0, 1.2, 0.9), CELL, [], params)
    reach = planner.reachable_mask()
    grid = CoverageGrid(planner.bounds, CELL, reach)
    grid.swept[:] = True
    grid.swept[30:38, 20:70] = False  # a robot went missing mid-lane
    grid.swept[60:62, 5:9] = False  # a sliver near the left border
    packages, left = planner.gap_packages(grid.gap_mask(), first_id=100)
    assert left == 0 and packages and packages[0].package_id == 100
    for p in packages:
        for ln in p.lanes:
            grid.mark_segments(np.array([ln.as_tuple()]), params.band_m)
    assert grid.coverage() == 1.0


def _brute_entries(segments, radius):
    """Per-cell loop: the passes a cell gets, one per segment whose footprint reaches it and whose start's
    does not (a segment of no length: none)."""
    x0, y0, x1, y1 = BOUNDS
    rows, cols = round((y1 - y0) / CELL), round((x1 - x0) / CELL)
    out = np.zeros((rows, cols), dtype=int)
    r2 = radius * radius + 1e-12
    for ax, ay, bx, by in segments:
        if (bx - ax) ** 2 + (by - ay) ** 2 <= 1e-18:
            continue
        reach = brute([(ax, ay, bx, by)], radius)
        for i, j in zip(*np.nonzero(reach), strict=True):
            cx, cy = x0 + (j + 0.5) * CELL, y0 + (i + 0.5) * CELL
            if (cx - ax) ** 2 + (cy - ay) ** 2 > r2:
                out[i, j] += 1
    return out


@settings(max_examples=15, deadline=None)
@given(st.lists(st.tuples(coord, coord, coord, coord), min_size=1, max_size=4), st.floats(0.01, 0.06))
def test_pass_counts_match_a_per_cell_count_of_the_footprint_coming_over_each_cell(segments, radius):
    grid = CoverageGrid(BOUNDS, CELL, passes=2)
    grid.mark_segments(np.array(segments), radius)
    assert np.array_equal(grid.counts, _brute_entries(segments, radius))
    assert np.array_equal(grid.swept, brute(segments, radius))


def test_a_lane_is_one_pass_however_many_poses_and_two_lanes_side_by_side_pass_twice_where_they_overlap():
    """The pose stream of one lane (200 poses, each a short segment) gives each cell under it one pass, not
    one per pose; standing still adds none; with passes = 2 only the cells under both lanes count as done,
    the rest are gaps (swept once), and the reported coverage still counts every swept cell."""
    grid = CoverageGrid(BOUNDS, CELL, passes=2)
    xs = np.linspace(0.0, 1.0, 200)
    for x in xs:
        grid.on_pose("a", float(x), 0.5, 0.025)
    assert grid.counts.max() == 1
    # every cell swept is passed once, but for the first pose's disc (no segment entered it)
    first = brute([(0.0, 0.5, 0.0, 0.5)], 0.025)
    assert np.array_equal(grid.counts == 1, grid.swept & ~first)
    for _ in range(20):
        grid.on_pose("a", 1.0, 0.5, 0.025)
    assert grid.counts.max() == 1
    for x in xs[::-1]:
        grid.on_pose("b", float(x), 0.52, 0.025)
    twice = grid.counts >= 2
    assert twice.any() and grid.counts.max() == 2
    assert grid.done() == twice.sum() / grid.free_cells < grid.coverage()
    assert np.array_equal(grid.gap_mask(), ~twice)
    # the counts survive a restart (the store keeps them as a blob of their own)
    again = CoverageGrid(BOUNDS, CELL, passes=2)
    again.load_bytes(grid.to_bytes())
    again.load_counts(grid.counts_bytes())
    assert np.array_equal(again.counts, grid.counts) and again.done() == grid.done()


def test_with_one_pass_done_and_gaps_are_the_swept_cells_and_no_counts_are_kept():
    grid = CoverageGrid(BOUNDS, CELL)
    grid.mark_path([0.0, 1.0], [0.5, 0.5], 0.025)
    assert grid.counts is None and grid.counts_bytes() is None
    assert grid.done() == grid.coverage() > 0
    assert np.array_equal(grid.gap_mask(), ~grid.swept)


@PROFILES
def test_two_passes_put_the_lanes_half_as_far_apart_so_every_point_lies_under_two_footprints(profile):
    one = LaneParams.from_profile(profile, 0.005)
    two = LaneParams.from_profile(profile, 0.005, passes=2)
    assert two.spacing_m == one.spacing_m / 2
    # any point between two neighbouring tracks is within the band each sweeps whole (the footprint's radius
    # on straight lanes) of both
    assert two.spacing_m < two.band_m
    assert two.band_m == (profile.detector_radius_m if profile.swing_rad <= 0 else profile.lane_swath_m / 2)
