"""Visibility-graph planner (SPEC section 4): shortest any-angle paths around the inflated obstacles.

The obstacles are taken as the grid rasterises them (circles and every other shape become the staircase of
their blocked cells: a tolerance of one cell), so the graph is exact for the grid the other planners use and
every edge is collision-free on it by construction. Vertices: the start, the goal and every convex corner of
the blocked region (a cell corner with exactly one of its four cells blocked), moved 1e-6 cell away from the
blocked cell so that edges along a wall stay in free cells. An edge joins two vertices when the segment
crosses only free cells (the compiled supercover check, no corner cutting). The graph is searched with A*
(Euclidean heuristic), edges checked lazily from each expanded vertex. The shortest path in a polygonal domain
bends only at such corners, so the result is never longer than grid A* (up to 2e-6 cell per bend).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from services.robot_agent.planning._core import segments_free_cells
from services.robot_agent.planning.base import Planner, PlanResult, endpoint_check, polyline_length
from shared.grid import OccupancyGrid

VERTEX_OFFSET_CELLS = 1e-6


def corner_vertices(blocked: np.ndarray) -> np.ndarray:
    """(V, 2) convex corners of the blocked region in cell units (x = column), offset into free space."""
    rows, cols = blocked.shape
    p = np.ones((rows + 2, cols + 2), dtype=np.int8)  # outside the grid counts as blocked
    p[1:-1, 1:-1] = blocked
    # lattice point (i, j) sits between cells (i-1, j-1) [ll], (i-1, j) [lr], (i, j-1) [ul], (i, j) [ur]
    ll, lr, ul, ur = p[:-1, :-1], p[:-1, 1:], p[1:, :-1], p[1:, 1:]
    count = ll + lr + ul + ur
    one = count == 1
    ii, jj = np.nonzero(one)
    # direction away from the one blocked cell
    ax = np.where(ll[ii, jj] | ul[ii, jj], 1.0, -1.0)
    ay = np.where(ll[ii, jj] | lr[ii, jj], 1.0, -1.0)
    return np.column_stack([jj + VERTEX_OFFSET_CELLS * ax, ii + VERTEX_OFFSET_CELLS * ay])


@dataclass(frozen=True)
class VisibilityPlanner(Planner):
    """Visibility graph over the grid's inflated obstacles, A* search; refuses graphs above max_vertices."""

    max_vertices: int = 20_000
    name: str = "visibility"

    def plan(self, grid: OccupancyGrid, start_xy, goal_xy) -> PlanResult:
        refused = endpoint_check(self.name, grid, start_xy, goal_xy)
        if refused is not None:
            return refused
        corners = corner_vertices(grid.blocked)
        if len(corners) > self.max_vertices:
            return PlanResult(
                self.name,
                "timeout",
                message=f"{len(corners)} obstacle corners exceed max_vertices={self.max_vertices}",
            )
        s = grid.to_cell_units(np.asarray(start_xy, dtype=float).reshape(1, 2))
        g = grid.to_cell_units(np.asarray(goal_xy, dtype=float).reshape(1, 2))
        verts = np.vstack([s, g, corners])  # 0 = start, 1 = goal
        n = len(verts)
        hx = np.hypot(verts[:, 0] - g[0, 0], verts[:, 1] - g[0, 1])
        best = np.full(n, math.inf)
        parent = np.full(n, -1, dtype=np.int64)
        closed = np.zeros(n, dtype=bool)
        best[0] = 0.0
        heap = [(hx[0], 0.0, 0)]
        expansions = 0
        blocked = grid.blocked
        while heap:
            _, gu, u = heapq.heappop(heap)
            if closed[u] or gu > best[u]:
                continue
            closed[u] = True
            if u == 1:
                break
            expansions += 1
            cand = np.nonzero(~closed)[0]
            d = np.hypot(verts[cand, 0] - verts[u, 0], verts[cand, 1] - verts[u, 1])
            better = gu + d < best[cand]
            cand, d = cand[better], d[better]
            if len(cand) == 0:
                continue
            segs = np.hstack([np.broadcast_to(verts[u], (len(cand), 2)), verts[cand]])
            vis = segments_free_cells(blocked, segs)
            for v, dv in zip(cand[vis].tolist(), d[vis].tolist(), strict=True):
                nd = gu + dv
                if nd < best[v]:
                    best[v] = nd
                    parent[v] = u
                    heapq.heappush(heap, (nd + hx[v], nd, v))
        if not closed[1]:
            return PlanResult(
                self.name,
                "no_path",
                expansions=expansions,
                message=f"goal not visible through any of {n - 2} obstacle corners",
            )
        chain = [1]
        while chain[-1] != 0:
            chain.append(int(parent[chain[-1]]))
        pts = verts[chain[::-1]] * grid.cell_m + np.asarray(grid.origin_m)
        pts[0] = start_xy
        pts[-1] = goal_xy
        return PlanResult(
            self.name,
            "ok",
            path_m=pts,
            length_m=polyline_length(pts),
            expansions=expansions,
            message=f"{len(pts) - 2} bends, graph of {n} vertices",
        )
