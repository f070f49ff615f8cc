"""Every path of every planner, raw and B-spline smoothed, is collision-free on the inflated grid."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from services.robot_agent.planning import PLANNERS, get_planner, plan_and_smooth
from services.robot_agent.planning.smoothing import corners, smooth_path
from shared.geometry import Circle, Polygon, Rect
from shared.grid import OccupancyGrid

shapes = st.lists(
    st.one_of(
        st.builds(Circle, st.floats(0.0, 1.5), st.floats(0.0, 1.2), st.floats(0.02, 0.15)),
        st.builds(Rect, st.floats(0.0, 1.5), st.floats(0.0, 1.2), st.floats(0.02, 0.5), st.floats(0.02, 0.5)),
        st.builds(
            lambda x, y, s: Polygon(((x, y), (x + s, y), (x + s, y + s), (x + s / 2, y + s / 3), (x, y + s))),
            st.floats(0.0, 1.3),
            st.floats(0.0, 1.0),
            st.floats(0.1, 0.4),
        ),
    ),
    max_size=8,
)


@settings(max_examples=80, deadline=None)
@given(scene=shapes, seed=st.integers(0, 2**31 - 1), inflation=st.sampled_from([0.0, 0.03, 0.06]))
def test_every_planner_raw_and_smoothed_is_collision_free(scene, seed, inflation):
    grid = OccupancyGrid.from_shapes((0.0, 0.0, 1.5, 1.2), 0.02, scene, inflation)
    free = np.flatnonzero(~grid.blocked)
    if len(free) < 2:
        return
    rng = np.random.default_rng(seed)
    r, c = np.divmod(rng.choice(free, size=2, replace=False), grid.cols)
    x, y = grid.cell_to_world(r, c)
    s, g = (float(x[0]), float(y[0])), (float(x[1]), float(y[1]))
    for name in PLANNERS:
        res, smooth = plan_and_smooth(grid, s, g, planner=name)
        if not res.found:
            assert smooth is None and res.outcome in ("no_path", "local_minimum")
            continue
        assert grid.path_free(res.path_m), name  # the numpy oracle, not the compiled check
        assert smooth is not None and smooth.collision_free, name
        assert grid.path_free(smooth.path_m), name
        assert np.allclose(smooth.path_m[0], s) and np.allclose(smooth.path_m[-1], g)


def test_spline_is_smooth_and_close_to_a_right_angle_path():
    grid = OccupancyGrid((0.0, 0.0), 0.01, np.zeros((100, 100), dtype=bool), 0.0)
    raw = np.array([[0.1, 0.1], [0.8, 0.1], [0.8, 0.8]])
    sm = smooth_path(grid, raw)
    assert sm.collision_free and sm.refinements == 0 and sm.fallback_spans == 0
    p = sm.path_m
    # no 90-degree corner left: consecutive headings change by less than 30 degrees per sample
    h = np.unwrap(np.arctan2(*np.diff(p, axis=0).T[::-1]))
    assert np.abs(np.diff(h)).max() < math.radians(30)
    # it rounds the corner within corner_cut_m (0.05 m) of it, and follows the straight legs exactly
    near = np.hypot(*(p - [0.8, 0.1]).T).min()
    assert 0.005 < near < 0.05
    on_legs = (p[:, 0] < 0.7) | (p[:, 1] > 0.2)
    assert np.all(np.minimum(np.abs(p[on_legs, 1] - 0.1), np.abs(p[on_legs, 0] - 0.8)) < 1e-3)
    assert 1.4 - 0.05 < sm.length_m < 1.4


def test_a_spline_that_cuts_an_obstacle_is_fixed():
    # a corridor one cell wide with right-angle turns: a spline through its corners alone cuts the walls
    occ = np.ones((40, 70), dtype=bool)
    occ[5, 5:30] = False
    occ[5:35, 29] = False
    occ[34, 29:65] = False
    grid = OccupancyGrid((0.0, 0.0), 0.01, occ, 0.0)
    res = get_planner("astar").plan(grid, (0.055, 0.055), (0.645, 0.345))
    assert res.found and grid.path_free(res.path_m)
    sm = smooth_path(grid, res.path_m, max_span_m=0.5)
    assert sm.collision_free and grid.path_free(sm.path_m)
    assert sm.refinements > 0
    # with no refinement allowed the local fallback still returns a collision-free path
    fb = smooth_path(grid, res.path_m, max_span_m=0.5, max_refinements=0)
    assert fb.fallback_spans > 0 and fb.collision_free and grid.path_free(fb.path_m)


def test_corners_drops_collinear_points_and_duplicates():
    p = np.array([[0, 0], [1, 0], [1, 0], [2, 0], [2, 1], [2, 2], [3, 3]], dtype=float)
    np.testing.assert_array_equal(corners(p), [[0, 0], [2, 0], [2, 2], [3, 3]])
