"""Visibility graph: never longer than A*, collision-free, no_path exactly when A* finds none."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from services.robot_agent.planning import get_planner
from services.robot_agent.planning.visibility import VERTEX_OFFSET_CELLS, corner_vertices
from shared.geometry import Circle, Rect
from shared.grid import OccupancyGrid

scenes = st.lists(
    st.tuples(
        st.sampled_from(["disc", "rect"]),
        st.floats(0.1, 1.1),
        st.floats(0.1, 0.9),
        st.floats(0.02, 0.15),
        st.floats(0.02, 0.3),
    ),
    min_size=0,
    max_size=7,
)


def build(scene, inflation=0.04, cell=0.02):
    shapes = [Circle(x, y, a) if kind == "disc" else Rect(x, y, a, b) for kind, x, y, a, b in scene]
    return OccupancyGrid.from_shapes((0.0, 0.0, 1.2, 1.0), cell, shapes, inflation)


def free_points(grid, rng, n):
    free = np.flatnonzero(~grid.blocked)
    if len(free) < n:
        return None
    cells = rng.choice(free, size=n, replace=False)
    r, c = np.divmod(cells, grid.cols)
    x, y = grid.cell_to_world(r, c)
    jitter = rng.uniform(-0.45, 0.45, size=(2, n)) * grid.cell_m
    return np.column_stack([x + jitter[0], y + jitter[1]])


@settings(max_examples=100, deadline=None)
@given(scene=scenes, seed=st.integers(0, 2**31 - 1))
def test_visibility_is_never_longer_than_astar_and_is_collision_free(scene, seed):
    grid = build(scene)
    pts = free_points(grid, np.random.default_rng(seed), 2)
    if pts is None:
        return
    s, g = tuple(pts[0]), tuple(pts[1])
    vis = get_planner("visibility").plan(grid, s, g)
    ast = get_planner("astar").plan(grid, s, g)
    assert vis.found == ast.found
    if not ast.found:
        assert vis.outcome == ast.outcome == "no_path"
        return
    bends = len(vis.path_m) - 2
    assert vis.length_m <= ast.length_m + 2 * bends * VERTEX_OFFSET_CELLS * grid.cell_m + 1e-12
    assert grid.path_free(vis.path_m)
    assert np.allclose(vis.path_m[0], s) and np.allclose(vis.path_m[-1], g)
    assert vis.length_m >= math.dist(s, g) - 1e-12


def test_line_of_sight_is_one_segment_and_a_wall_is_wrapped_at_its_corners():
    grid = OccupancyGrid((0.0, 0.0), 0.1, np.zeros((10, 10), dtype=bool), 0.0)
    res = get_planner("visibility").plan(grid, (0.15, 0.15), (0.85, 0.65))
    assert res.found and len(res.path_m) == 2 and math.isclose(res.length_m, math.hypot(0.7, 0.5))
    occ = np.zeros((10, 10), dtype=bool)
    occ[0:8, 5] = True  # a wall from the bottom, open at the top
    grid = OccupancyGrid((0.0, 0.0), 0.1, occ, 0.0)
    res = get_planner("visibility").plan(grid, (0.25, 0.15), (0.85, 0.15))
    # exact shortest path: up to the wall's top corners (0.5, 0.8) and (0.6, 0.8), then down
    expected = math.hypot(0.25, 0.65) + 0.1 + math.hypot(0.25, 0.65)
    assert res.found and abs(res.length_m - expected) < 1e-5
    assert grid.path_free(res.path_m)
    corners = corner_vertices(occ)
    assert len(corners) == 2  # the wall's two top corners; its base meets the border


def test_visibility_refuses_huge_graphs_with_timeout():
    rng = np.random.default_rng(1)
    occ = rng.random((200, 200)) < 0.2
    occ[0, 0] = occ[-1, -1] = False
    grid = OccupancyGrid((0.0, 0.0), 0.01, occ, 0.0)
    res = get_planner("visibility", max_vertices=100).plan(grid, (0.005, 0.005), (1.995, 1.995))
    assert res.outcome == "timeout" and "max_vertices=100" in res.message
