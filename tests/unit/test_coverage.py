"""Coverage grid: footprint marks match a brute-force rasterisation; fraction, gaps and bytes."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from services.coordinator.coverage import CoverageGrid
from services.coordinator.lanes import LaneParams, LanePlanner
from shared.kinematics import RobotProfile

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


def test_gaps_become_lanes_that_close_them():
    profile = RobotProfile()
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
            grid.mark_segments(np.array([ln.as_tuple()]), params.detector_radius_m)
    assert grid.coverage() == 1.0
