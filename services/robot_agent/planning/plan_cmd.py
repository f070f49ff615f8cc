"""`swarm plan` and `swarm plan compare` (SPEC section 8): plan on a scenario's grid, print JSON, draw a PNG.

The shell around the pure planners: it loads the scenario, times each plan (the planners never read a
clock) and writes the picture. services/cli.py parses the arguments and calls `run_plan` / `run_compare`.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from services.robot_agent.planning import PLANNERS, get_planner
from services.robot_agent.planning.base import PlanResult
from services.robot_agent.planning.smoothing import smooth_path
from shared.grid import OccupancyGrid
from shared.scenario import Scenario, load_scenario


def _grid_for(scenario: Scenario, robot, cache: dict[float, OccupancyGrid]) -> OccupancyGrid:
    r = scenario.profile(robot).body_radius_m
    if r not in cache:
        cache[r] = OccupancyGrid.from_scenario(scenario, robot=robot)
    return cache[r]


def _plan_one(
    grid: OccupancyGrid, planner: str, start, goal, robot_id: str | None
) -> tuple[dict, PlanResult]:
    p = get_planner(planner)
    t0 = time.perf_counter()
    result = p.plan(grid, (float(start[0]), float(start[1])), (float(goal[0]), float(goal[1])))
    result = result.with_time((time.perf_counter() - t0) * 1e3)
    out = result.as_dict()
    out["start"] = [float(start[0]), float(start[1])]
    out["goal"] = [float(goal[0]), float(goal[1])]
    if result.found:
        sm = smooth_path(grid, result.path_m)
        out["smooth_length_m"] = round(sm.length_m, 6)
        out["smooth_path"] = [[round(float(x), 6), round(float(y), 6)] for x, y in sm.path_m]
    if robot_id is not None:
        out["robot"] = robot_id
    return out, result


def run_plan(
    scenario_path: str | Path | None,
    planner: str,
    start: tuple[float, float] | None = None,
    goal: tuple[float, float] | None = None,
    png: str | Path | None = None,
) -> dict | list[dict]:
    """One plan from start to goal, or (without both) one per robot of the scenario from its start to its goal.

    The grid is the scenario's known obstacles inflated by the (first, or each) robot's body radius. A missing
    start or goal is taken from each robot. An unknown planner raises KeyError naming the known ones.
    """
    get_planner(planner)  # refuse an unknown name before any work
    sc = load_scenario(scenario_path).resolved()
    cache: dict[float, OccupancyGrid] = {}
    drawn: list[tuple[str, PlanResult, OccupancyGrid]] = []
    if start is not None and goal is not None:
        grid = _grid_for(sc, sc.robots[0], cache)
        out, res = _plan_one(grid, planner, start, goal, None)
        drawn.append((planner, res, grid))
        result: dict | list[dict] = out
    else:
        result = []
        for rb in sc.robots:
            g = goal if goal is not None else rb.goal
            if g is None:
                raise ValueError(f"scenario {sc.name}: robot {rb.id!r} has no goal; give --goal")
            s = start if start is not None else rb.start[:2]
            grid = _grid_for(sc, rb, cache)
            out, res = _plan_one(grid, planner, s, g, rb.id)
            result.append(out)
            drawn.append((f"{planner} {rb.id}", res, grid))
    if png is not None:
        draw_png(png, sc, drawn)
    return result


def run_compare(scenario_path: str | Path | None, png: str | Path | None = None) -> list[dict]:
    """Every planner for every robot of the scenario, from its start to its goal (the thesis' comparison)."""
    sc = load_scenario(scenario_path).resolved()
    cache: dict[float, OccupancyGrid] = {}
    out: list[dict] = []
    drawn: list[tuple[str, PlanResult, OccupancyGrid]] = []
    for rb in sc.robots:
        if rb.goal is None:
            raise ValueError(f"scenario {sc.name}: robot {rb.id!r} has no goal to plan to")
        grid = _grid_for(sc, rb, cache)
        for name in PLANNERS:
            d, res = _plan_one(grid, name, rb.start[:2], rb.goal, rb.id)
            out.append(d)
            drawn.append((f"{name} {rb.id}", res, grid))
    if png is not None:
        draw_png(png, sc, drawn)
    return out


def draw_png(
    path: str | Path, scenario: Scenario, drawn: list[tuple[str, PlanResult, OccupancyGrid]]
) -> None:
    """The field, the inflated (light) and occupied (dark) cells, the obstacles' outlines and every path."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    grid = drawn[0][2] if drawn else OccupancyGrid.from_scenario(scenario)
    x0, y0, x1, y1 = grid.bounds
    fig, ax = plt.subplots(figsize=(8, 8 * (y1 - y0) / max(x1 - x0, 1e-9) + 0.6), dpi=110)
    img = np.zeros(grid.shape, dtype=float)
    img[grid.blocked] = 0.35
    img[grid.occupied] = 0.8
    ax.imshow(
        img, origin="lower", extent=(x0, x1, y0, y1), cmap="Greys", vmin=0, vmax=1, interpolation="nearest"
    )
    for shape in scenario.obstacles:
        poly = shape.as_polygon()
        style = "-" if shape.known else "--"
        ax.plot(*np.vstack([poly, poly[:1]]).T, style, color="black", lw=0.8)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (label, res, _) in enumerate(drawn):
        c = colors[k % len(colors)]
        if len(res.path_m):
            ax.plot(
                res.path_m[:, 0],
                res.path_m[:, 1],
                "-",
                color=c,
                lw=1.4,
                label=f"{label}: {res.outcome}, {res.length_m:.3f} m",
            )
            ax.plot(*res.path_m[0], "o", color=c, ms=4)
            ax.plot(*res.path_m[-1], "*", color=c, ms=8)
        else:
            ax.plot([], [], "-", color=c, label=f"{label}: {res.outcome}")
    for m in scenario.mines:
        ax.plot(m.x, m.y, "x", color="red", ms=5)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{scenario.name}: planners on the grid inflated by {grid.inflation_m:.3f} m")
    ax.legend(fontsize=7, loc="upper left", framealpha=0.8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
