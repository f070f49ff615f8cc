"""Path planners of SPEC section 4 behind one interface, chosen by name, and B-spline smoothing.

planner = get_planner("astar")            # or "potential", "visibility"; keyword parameters allowed
result = planner.plan(grid, start_xy, goal_xy)
result, smooth = plan_and_smooth(grid, start_xy, goal_xy, planner="astar")
"""

from __future__ import annotations

from collections.abc import Callable

from services.robot_agent.planning.astar import AStarPlanner
from services.robot_agent.planning.base import OUTCOMES, Planner, PlanResult
from services.robot_agent.planning.potential import PotentialFieldPlanner
from services.robot_agent.planning.smoothing import SmoothResult, smooth_path
from services.robot_agent.planning.visibility import VisibilityPlanner
from shared.grid import OccupancyGrid

PLANNERS: dict[str, Callable[..., Planner]] = {
    "astar": AStarPlanner,
    "potential": PotentialFieldPlanner,
    "visibility": VisibilityPlanner,
}


def known_planners() -> tuple[str, ...]:
    return tuple(PLANNERS)


def get_planner(name: str, **params) -> Planner:
    """The planner registered under `name`, built with `params`; an unknown name lists the known ones."""
    try:
        factory = PLANNERS[name]
    except KeyError:
        raise KeyError(f"unknown planner {name!r}; known: {', '.join(PLANNERS)}") from None
    try:
        return factory(**params)
    except TypeError as e:
        raise TypeError(f"planner {name!r}: bad parameters {sorted(params)}: {e}") from None


def plan_and_smooth(
    grid: OccupancyGrid,
    start_xy: tuple[float, float],
    goal_xy: tuple[float, float],
    *,
    planner: str | Planner = "astar",
    spacing_m: float | None = None,
    **params,
) -> tuple[PlanResult, SmoothResult | None]:
    """Plan, then smooth the path when one was found (the smooth path is what a robot should follow)."""
    p = get_planner(planner, **params) if isinstance(planner, str) else planner
    result = p.plan(grid, start_xy, goal_xy)
    if not result.found:
        return result, None
    return result, smooth_path(grid, result.path_m, spacing_m=spacing_m)


__all__ = [
    "OUTCOMES",
    "PLANNERS",
    "AStarPlanner",
    "OccupancyGrid",
    "PlanResult",
    "Planner",
    "PotentialFieldPlanner",
    "SmoothResult",
    "VisibilityPlanner",
    "get_planner",
    "known_planners",
    "plan_and_smooth",
    "smooth_path",
]
