"""The planner interface (one work method) and its typed result (SPEC section 8 outcomes)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field, replace

import numpy as np

from shared.grid import OccupancyGrid

OUTCOMES = ("ok", "no_path", "local_minimum", "start_blocked", "goal_blocked", "timeout")


@dataclass(frozen=True)
class PlanResult:
    """What a planner returns: a typed outcome, never None or a bare exception.

    path_m is an (N, 2) array in metres from the start to the goal (empty when nothing was found, or the part
    travelled before a local minimum); length_m its polyline length; expansions the search effort (cells or
    vertices expanded); time_ms is left at 0 by the pure planner and filled by the caller that timed it.
    """

    planner: str
    outcome: str
    path_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    length_m: float = 0.0
    expansions: int = 0
    message: str = ""
    escaped: str = ""  # '' or how a local minimum was escaped
    time_ms: float = 0.0

    def __post_init__(self) -> None:
        if self.outcome not in OUTCOMES:
            raise ValueError(f"unknown outcome {self.outcome!r}; known: {', '.join(OUTCOMES)}")

    @property
    def found(self) -> bool:
        """True when path_m reaches the goal."""
        return self.outcome == "ok"

    def with_time(self, time_ms: float) -> PlanResult:
        return replace(self, time_ms=float(time_ms))

    def as_dict(self) -> dict:
        """The JSON object of `swarm plan --json` (SPEC section 8)."""
        return {
            "planner": self.planner,
            "found": self.found,
            "outcome": self.outcome,
            "length_m": round(float(self.length_m), 6),
            "time_ms": round(float(self.time_ms), 3),
            "expansions": int(self.expansions),
            "message": self.message,
            "escaped": self.escaped,
            "path": [
                [round(float(x), 6), round(float(y), 6)] for x, y in np.asarray(self.path_m).reshape(-1, 2)
            ],
        }


class Planner(ABC):
    """A path planner on an inflated occupancy grid; start and goal are the robot centre, metres."""

    name: str = "planner"

    @abstractmethod
    def plan(
        self, grid: OccupancyGrid, start_xy: tuple[float, float], goal_xy: tuple[float, float]
    ) -> PlanResult:
        """Plan from start_xy to goal_xy (metres) on `grid`; pure, deterministic."""


def polyline_length(path_m: np.ndarray) -> float:
    """Length in metres of an (N, 2) polyline."""
    p = np.asarray(path_m, dtype=float).reshape(-1, 2)
    if len(p) < 2:
        return 0.0
    return float(np.hypot(*np.diff(p, axis=0).T).sum())


def endpoint_check(
    name: str, grid: OccupancyGrid, start_xy: tuple[float, float], goal_xy: tuple[float, float]
) -> PlanResult | None:
    """The typed refusal when the start or the goal lies in a blocked cell (or outside the grid), else None."""
    if not bool(grid.is_free(*start_xy)):
        return PlanResult(name, "start_blocked", message=f"start {tuple(start_xy)} is in a blocked cell")
    if not bool(grid.is_free(*goal_xy)):
        return PlanResult(name, "goal_blocked", message=f"goal {tuple(goal_xy)} is in a blocked cell")
    return None


def cells_to_path(
    grid: OccupancyGrid, cells: np.ndarray, start_xy: tuple[float, float], goal_xy: tuple[float, float]
) -> np.ndarray:
    """Flat cell indices -> (N, 2) metres: the exact start, the cell centres, the exact goal.

    The exact endpoints lie inside the first and last cells, so the added segments stay inside free cells.
    """
    rows, cols = np.divmod(np.asarray(cells, dtype=np.int64), grid.cols)
    x, y = grid.cell_to_world(rows, cols)
    pts = np.column_stack([x, y])
    s = np.asarray(start_xy, dtype=float).reshape(1, 2)
    g = np.asarray(goal_xy, dtype=float).reshape(1, 2)
    if len(pts) == 0:
        return np.zeros((0, 2))
    parts = []
    if not np.allclose(pts[0], s[0], atol=1e-12):
        parts.append(s)
    parts.append(pts)
    if not np.allclose(pts[-1], g[0], atol=1e-12):
        parts.append(g)
    return np.vstack(parts)
