"""Loads the compiled core (_astar.c) and wraps it for numpy arrays; the one place that imports it."""

from __future__ import annotations

import numpy as np

try:
    from services.robot_agent.planning import _astar as _c
except ImportError as e:  # pragma: no cover - the message is the point
    raise ImportError(
        "the compiled planner core services.robot_agent.planning._astar is missing or broken "
        f"({e}); build it with `.venv/bin/pip install -e '.[dev]'` (needs gcc and the Python headers, "
        "python3-dev)"
    ) from e

from shared.grid import OccupancyGrid

STATUS_FOUND, STATUS_NONE, STATUS_LIMIT = 0, 1, 2


def astar_cells(
    blocked: np.ndarray,
    start: int,
    goal: int,
    *,
    max_expansions: int = -1,
    targets: np.ndarray | None = None,
) -> tuple[int, np.ndarray, float, int]:
    """A* on a bool grid between flat cell indices: (status, path cells int64, cost in cells, expansions)."""
    b = np.ascontiguousarray(blocked, dtype=bool)
    t = None if targets is None else np.ascontiguousarray(targets, dtype=bool)
    status, raw, cost, expansions = _c.astar(b, int(start), int(goal), int(max_expansions), t)
    return status, np.frombuffer(raw, dtype=np.int32).astype(np.int64), cost, expansions


def jps_cells(blocked: np.ndarray, start: int, goal: int, *, max_expansions: int = -1):
    """Jump point search, the same optimal paths as astar_cells (expansions count jump points)."""
    b = np.ascontiguousarray(blocked, dtype=bool)
    status, raw, cost, expansions = _c.jps(b, int(start), int(goal), int(max_expansions))
    return status, np.frombuffer(raw, dtype=np.int32).astype(np.int64), cost, expansions


def descend_cells(
    potential: np.ndarray, blocked: np.ndarray, start: int, goal: int, max_steps: int
) -> tuple[int, np.ndarray]:
    """Strict steepest descent: (status 0 goal / 1 local minimum / 2 step limit, path cells int64)."""
    p = np.ascontiguousarray(potential, dtype=np.float64)
    b = np.ascontiguousarray(blocked, dtype=bool)
    status, raw = _c.descend(p, b, int(start), int(goal), int(max_steps))
    return status, np.frombuffer(raw, dtype=np.int32).astype(np.int64)


def segments_free_cells(blocked: np.ndarray, segments_cells: np.ndarray) -> np.ndarray:
    """Bool per segment (M, 4: x0, y0, x1, y1 in cell units) that crosses only free cells (compiled)."""
    s = np.ascontiguousarray(np.asarray(segments_cells, dtype=np.float64).reshape(-1, 4))
    if len(s) == 0:
        return np.zeros(0, dtype=bool)
    b = np.ascontiguousarray(blocked, dtype=bool)
    return np.frombuffer(_c.segments_free(b, s), dtype=np.uint8).astype(bool)


def segments_free(grid: OccupancyGrid, p0_m: np.ndarray, p1_m: np.ndarray) -> np.ndarray:
    """Bool per segment p0[i]-p1[i] (metres, (M, 2) each) free on the grid; same rule as grid.segment_free."""
    a = grid.to_cell_units(np.asarray(p0_m, dtype=float).reshape(-1, 2))
    b = grid.to_cell_units(np.asarray(p1_m, dtype=float).reshape(-1, 2))
    return segments_free_cells(grid.blocked, np.hstack([a, b]))


def path_free(grid: OccupancyGrid, path_m: np.ndarray) -> bool:
    """True if every point and segment of the polyline (N, 2) metres is free (compiled check)."""
    p = np.asarray(path_m, dtype=float).reshape(-1, 2)
    if len(p) == 0:
        return False
    if len(p) == 1:
        return bool(grid.is_free(p[0, 0], p[0, 1]))
    return bool(np.all(segments_free(grid, p[:-1], p[1:])))


def flat_index(grid: OccupancyGrid, xy: tuple[float, float]) -> int:
    """The flat index of the cell containing the point (metres); it must be inside the grid."""
    r, c = grid.world_to_cell(xy[0], xy[1])
    return int(r) * grid.cols + int(c)
