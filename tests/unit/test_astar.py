"""A*: optimal against scipy's csgraph Dijkstra on 200 random maps, no_path exactly when there is none."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from services.robot_agent.planning import get_planner
from shared.grid import OccupancyGrid


def grid_graph(blocked: np.ndarray):
    """The 8-connected grid graph of free cells (costs 1 and sqrt 2, no corner cutting) as a sparse matrix."""
    rows, cols = blocked.shape
    free = ~blocked
    idx = np.arange(rows * cols).reshape(rows, cols)
    src, dst, w = [], [], []
    for dr, dc in [(0, 1), (1, 0), (1, 1), (1, -1)]:
        r0, r1 = max(0, -dr), rows - max(0, dr)
        c0, c1 = max(0, -dc), cols - max(0, dc)
        a = (slice(r0, r1), slice(c0, c1))
        b = (slice(r0 + dr, r1 + dr), slice(c0 + dc, c1 + dc))
        ok = free[a] & free[b]
        if dr and dc:
            ok &= (
                free[(slice(r0, r1), slice(c0 + dc, c1 + dc))]
                & free[(slice(r0 + dr, r1 + dr), slice(c0, c1))]
            )
        src.append(idx[a][ok])
        dst.append(idx[b][ok])
        w.append(np.full(ok.sum(), math.sqrt(2.0) if dr and dc else 1.0))
    s, d, ww = np.concatenate(src), np.concatenate(dst), np.concatenate(w)
    n = rows * cols
    return coo_matrix(
        (np.concatenate([ww, ww]), (np.concatenate([s, d]), np.concatenate([d, s]))), shape=(n, n)
    ).tocsr()


def maze(rows: int, cols: int, rng: np.random.Generator, loops: float) -> np.ndarray:
    """A depth-first maze on an odd lattice (True = wall), with a share of walls knocked out for loops."""
    b = np.ones((rows, cols), dtype=bool)
    start = (1, 1)
    b[start] = False
    stack = [start]
    while stack:
        r, c = stack[-1]
        nbrs = [(r + dr, c + dc, dr, dc) for dr, dc in ((2, 0), (-2, 0), (0, 2), (0, -2))]
        nbrs = [n for n in nbrs if 0 < n[0] < rows - 1 and 0 < n[1] < cols - 1 and b[n[0], n[1]]]
        if not nbrs:
            stack.pop()
            continue
        nr, nc, dr, dc = nbrs[rng.integers(len(nbrs))]
        b[r + dr // 2, c + dc // 2] = False
        b[nr, nc] = False
        stack.append((nr, nc))
    knock = rng.random(b.shape) < loops
    knock[[0, -1], :] = False
    knock[:, [0, -1]] = False
    b[knock] = False
    return b


def random_map(k: int, rng: np.random.Generator) -> np.ndarray:
    rows, cols = int(rng.integers(8, 48)) | 1, int(rng.integers(8, 48)) | 1
    if k % 2:
        return maze(rows, cols, rng, loops=float(rng.choice([0.0, 0.05, 0.2])))
    return rng.random((rows, cols)) < rng.uniform(0.05, 0.45)


def check_cell_path(blocked: np.ndarray, grid: OccupancyGrid, path_m: np.ndarray) -> float:
    """The path visits free, 8-adjacent cells without cutting corners; returns its cost in cells."""
    r, c = grid.world_to_cell(path_m[:, 0], path_m[:, 1])
    assert not blocked[r, c].any()
    dr, dc = np.diff(r), np.diff(c)
    assert (np.abs(dr) <= 1).all() and (np.abs(dc) <= 1).all() and ((dr != 0) | (dc != 0)).all()
    diag = (dr != 0) & (dc != 0)
    assert not blocked[r[:-1][diag] + dr[diag], c[:-1][diag]].any()
    assert not blocked[r[:-1][diag], c[:-1][diag] + dc[diag]].any()
    return float(np.where(diag, math.sqrt(2.0), 1.0).sum())


@pytest.mark.parametrize("method", ["jps", "astar"])
def test_astar_is_optimal_on_200_random_maps_against_csgraph(method):
    rng = np.random.default_rng(20240603)
    planner = get_planner("astar", method=method)
    reachable = unreachable = 0
    for k in range(200):
        blocked = random_map(k, rng)
        free = np.flatnonzero(~blocked)
        if len(free) < 2:
            continue
        s, g = rng.choice(free, size=2, replace=False)
        grid = OccupancyGrid((0.0, 0.0), 1.0, blocked, 0.0)  # 1 m cells: lengths in cells
        dist = dijkstra(grid_graph(blocked), indices=int(s))[int(g)]
        sxy = tuple(float(v) for v in grid.cell_to_world(*divmod(int(s), blocked.shape[1])))
        gxy = tuple(float(v) for v in grid.cell_to_world(*divmod(int(g), blocked.shape[1])))
        res = planner.plan(grid, sxy, gxy)
        if math.isinf(dist):
            unreachable += 1
            assert res.outcome == "no_path" and not res.found and len(res.path_m) == 0, k
        else:
            reachable += 1
            assert res.outcome == "ok" and res.found, k
            assert abs(res.length_m - dist) <= 1e-9, (k, res.length_m, dist)
            assert abs(check_cell_path(blocked, grid, res.path_m) - dist) <= 1e-9
            assert np.allclose(res.path_m[0], sxy) and np.allclose(res.path_m[-1], gxy)
    assert reachable >= 60 and unreachable >= 15, (reachable, unreachable)


def test_astar_typed_refusals_and_limits():
    blocked = np.zeros((20, 20), dtype=bool)
    blocked[:, 10] = True
    grid = OccupancyGrid((0.0, 0.0), 0.1, blocked, 0.0)
    a = get_planner("astar")
    assert a.plan(grid, (1.05, 0.5), (0.5, 0.5)).outcome == "start_blocked"
    assert a.plan(grid, (0.5, 0.5), (1.05, 0.5)).outcome == "goal_blocked"
    assert a.plan(grid, (0.5, 0.5), (5.0, 0.5)).outcome == "goal_blocked"  # outside the grid
    res = a.plan(grid, (0.5, 0.5), (1.5, 0.5))
    assert res.outcome == "no_path" and "unreachable" in res.message
    blocked[19, 10] = False
    grid = OccupancyGrid((0.0, 0.0), 0.1, blocked, 0.0)
    assert a.plan(grid, (0.5, 0.5), (1.5, 0.5)).outcome == "ok"
    for method in ("jps", "astar"):
        limited = get_planner("astar", max_expansions=2, method=method).plan(grid, (0.5, 0.5), (1.5, 0.5))
        assert limited.outcome == "timeout" and limited.expansions == 2
    with pytest.raises(ValueError, match="unknown A\\* method"):
        get_planner("astar", method="bfs")


def test_astar_path_ends_at_the_exact_points_and_registry_refuses_unknown_names():
    grid = OccupancyGrid((0.0, 0.0), 0.1, np.zeros((10, 10), dtype=bool), 0.0)
    res = get_planner("astar").plan(grid, (0.123, 0.111), (0.871, 0.802))
    assert tuple(res.path_m[0]) == (0.123, 0.111) and tuple(res.path_m[-1]) == (0.871, 0.802)
    assert grid.path_free(res.path_m)
    with pytest.raises(KeyError, match="known: astar, potential, visibility"):
        get_planner("rrt")
    with pytest.raises(TypeError, match="bad parameters"):
        get_planner("astar", nonsense=1)
