"""A* on the inflated grid (SPEC section 4): 8-connected, costs 1 and sqrt(2), no corner cutting, octile
heuristic (consistent, so the path is optimal), complete. The search runs in the compiled core, by default as
jump point search (the same optimal paths, far fewer heap operations); method="astar" expands every cell."""

from __future__ import annotations

from dataclasses import dataclass

from services.robot_agent.planning._core import STATUS_FOUND, STATUS_LIMIT, astar_cells, flat_index, jps_cells
from services.robot_agent.planning.base import (
    Planner,
    PlanResult,
    cells_to_path,
    endpoint_check,
    polyline_length,
)
from shared.grid import OccupancyGrid

METHODS = ("jps", "astar")


@dataclass(frozen=True)
class AStarPlanner(Planner):
    """Optimal grid A*; `max_expansions` < 0 means unbounded, else the search ends with outcome timeout.

    method: "jps" (default, jump point search without corner cutting) or "astar" (plain cell-by-cell A*).
    """

    max_expansions: int = -1
    method: str = "jps"
    name: str = "astar"

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"unknown A* method {self.method!r}; known: {', '.join(METHODS)}")

    def plan(self, grid: OccupancyGrid, start_xy, goal_xy) -> PlanResult:
        refused = endpoint_check(self.name, grid, start_xy, goal_xy)
        if refused is not None:
            return refused
        s, g = flat_index(grid, start_xy), flat_index(grid, goal_xy)
        search = jps_cells if self.method == "jps" else astar_cells
        status, cells, cost_cells, expansions = search(grid.blocked, s, g, max_expansions=self.max_expansions)
        if status == STATUS_LIMIT:
            return PlanResult(
                self.name,
                "timeout",
                expansions=expansions,
                message=f"no path within {self.max_expansions} expansions",
            )
        if status != STATUS_FOUND:
            return PlanResult(
                self.name,
                "no_path",
                expansions=expansions,
                message=f"goal unreachable from start: searched all {expansions} reachable cells",
            )
        path = cells_to_path(grid, cells, start_xy, goal_xy)
        return PlanResult(
            self.name,
            "ok",
            path_m=path,
            length_m=polyline_length(path),
            expansions=expansions,
            message=f"{len(cells)} cells, grid cost {cost_cells * grid.cell_m:.4f} m",
        )
