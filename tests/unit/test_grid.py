"""The occupancy grid: rasterisation, inflation against a k-d tree oracle, borders, updates, segment checks."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from services.robot_agent.planning._core import segments_free
from shared.geometry import Circle, Polygon, Rect
from shared.grid import OccupancyGrid
from shared.scenario import load_scenario


def _oracle_blocked(grid: OccupancyGrid) -> np.ndarray:
    """Blocked by brute force: centre within r of an occupied centre (k-d tree) or of the border."""
    rr, cc = np.meshgrid(np.arange(grid.rows), np.arange(grid.cols), indexing="ij")
    x, y = grid.cell_to_world(rr, cc)
    pts = np.column_stack([x.ravel(), y.ravel()])
    occ = pts[grid.occupied.ravel()]
    out = np.zeros(len(pts), dtype=bool)
    if len(occ):
        d, _ = cKDTree(occ).query(pts)
        out |= d <= grid.inflation_m + 1e-9 * grid.cell_m
    x0, y0, x1, y1 = grid.bounds
    r = grid.inflation_m
    out |= (pts[:, 0] - x0 <= r) | (x1 - pts[:, 0] <= r) | (pts[:, 1] - y0 <= r) | (y1 - pts[:, 1] <= r)
    return out.reshape(grid.shape)


def test_thesis_arena_grid_matches_the_oracle_and_the_shapes():
    sc = load_scenario()
    g = OccupancyGrid.from_scenario(sc)
    assert g.shape == (150, 180)
    assert g.cell_m == 0.01 and g.inflation_m == sc.profile(sc.robots[0]).body_radius_m
    np.testing.assert_array_equal(g.blocked, _oracle_blocked(g))
    # occupied = centre inside a known obstacle
    rr, cc = np.meshgrid(np.arange(g.rows), np.arange(g.cols), indexing="ij")
    x, y = g.cell_to_world(rr, cc)
    inside = np.zeros(g.shape, dtype=bool)
    for o in sc.known_obstacles:
        inside |= o.contains(x, y)
    np.testing.assert_array_equal(g.occupied, inside)
    # every robot start and goal is free, the obstacle centres are not
    for r in sc.robots:
        assert g.is_free(*r.start[:2]) and g.is_free(*r.goal)
    assert not g.is_free(0.9, 1.2) and not g.is_free(1.45, 0.35)
    # a point 0.05 m from the circle's edge is blocked (within the 0.06 m radius), 0.08 m is free
    assert not g.is_free(0.9 + 0.06 + 0.05, 1.2) and g.is_free(0.9 + 0.06 + 0.08, 1.2)


def test_cells_and_metres_round_trip_row_zero_is_lowest_y():
    g = OccupancyGrid.from_shapes((-1.0, 2.0, 1.0, 3.0), 0.05, [], 0.0)
    assert g.shape == (20, 40)
    assert g.world_to_cell(-1.0 + 0.01, 2.0 + 0.01) == (0, 0)
    r, c = g.world_to_cell(0.97, 2.99)
    assert (r, c) == (19, 39)
    x, y = g.cell_to_world(r, c)
    assert math.isclose(x, 0.975) and math.isclose(y, 2.975)
    assert not g.is_free(-1.01, 2.5) and not g.is_free(0.0, 3.01)  # outside the grid
    assert g.is_free(0.0, 2.5) and not g.blocked.any()


def test_border_blocking_uses_the_inflation_radius():
    g = OccupancyGrid.from_shapes((0.0, 0.0, 1.0, 1.0), 0.01, [], 0.03)
    # centres at 0.005, 0.015, 0.025 are within 0.03 of x = 0; 0.035 is not
    assert g.blocked[50, :3].all() and not g.blocked[50, 3]
    assert g.blocked[:3, 50].all() and not g.blocked[3, 50]
    assert g.blocked[-3:, 50].all() and not g.blocked[-4, 50]


def test_add_disc_equals_rebuilding_with_the_disc_and_copy_is_independent():
    shapes = [Rect(0.5, 0.5, 0.2, 0.1, known=True), Polygon(((0.1, 0.7), (0.4, 0.7), (0.3, 0.9)), known=True)]
    g = OccupancyGrid.from_shapes((0.0, 0.0, 1.2, 1.0), 0.01, shapes, 0.06)
    before = g.copy()
    g.add_disc(0.62, 0.55, 0.05)  # overlaps the rectangle's inflation
    g.add_disc(1.18, 0.02, 0.03)  # at a corner, partly outside
    full = OccupancyGrid.from_shapes(
        (0.0, 0.0, 1.2, 1.0), 0.01, [*shapes, Circle(0.62, 0.55, 0.05), Circle(1.18, 0.02, 0.03)], 0.06
    )
    np.testing.assert_array_equal(g.occupied, full.occupied)
    np.testing.assert_array_equal(g.blocked, full.blocked)
    assert g.version == before.version + 2
    assert before.blocked.sum() < g.blocked.sum()
    np.testing.assert_array_equal(
        before.blocked, OccupancyGrid.from_shapes((0, 0, 1.2, 1.0), 0.01, shapes, 0.06).blocked
    )


def _dense_sample_free(grid: OccupancyGrid, p0, p1, n: int = 4000) -> bool:
    t = np.linspace(0.0, 1.0, n)[:, None]
    pts = np.asarray(p0) + t * (np.asarray(p1) - np.asarray(p0))
    return bool(grid.is_free(pts[:, 0], pts[:, 1]).all())


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), density=st.floats(0.02, 0.3))
def test_segment_checks_numpy_and_compiled_agree_and_are_exact(seed, density):
    rng = np.random.default_rng(seed)
    occ = rng.random((25, 30)) < density
    g = OccupancyGrid((0.0, 0.0), 0.1, occ, 0.0)
    p0 = rng.uniform([0, 0], [3.0, 2.5], size=(40, 2))
    p1 = rng.uniform([0, 0], [3.0, 2.5], size=(40, 2))
    # also segments through exact cell centres and corners, like A*'s moves and corner-touching lines
    cells = rng.integers(0, 25, size=(20, 2)) * 0.1
    p0 = np.vstack([p0, cells + 0.05, cells])
    p1 = np.vstack([p1, cells + 0.05 + rng.integers(-1, 2, size=(20, 2)) * 0.1, cells + 0.3])
    fast = segments_free(g, p0, p1)
    for a, b, f in zip(p0, p1, fast, strict=True):
        slow = g.segment_free(a, b)
        assert slow == f, (a, b)
        if f:  # a free verdict must survive dense sampling; a blocked one may come from a corner touch only
            assert _dense_sample_free(g, a, b)
    # grid-level path check
    assert g.path_free(np.array([[0.05, 0.05]])) == bool(g.is_free(0.05, 0.05))


def test_cell_of_one_point_is_world_to_cell():
    """The scalar fast path gives the same cells as the array one, cell edges and outside the grid included."""
    g = OccupancyGrid.from_shapes((-0.37, 0.11, 2.63, 2.11), 0.05, [], 0.0)
    rng = np.random.default_rng(3)
    xs = np.concatenate([rng.uniform(-1.0, 3.5, 2000), -0.37 + 0.05 * np.arange(-3, 64)])
    ys = np.concatenate([rng.uniform(-1.0, 3.0, 2000), 0.11 + 0.05 * np.arange(-3, 64)])
    rows, cols = g.world_to_cell(xs, ys)
    got = [g.cell_of(x, y) for x, y in zip(xs, ys, strict=True)]
    assert got == [(int(r), int(c)) for r, c in zip(rows, cols, strict=True)]
    assert all(type(r) is int and type(c) is int for r, c in got)
