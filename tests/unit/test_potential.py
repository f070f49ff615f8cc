"""Potential field: the vectorised map against a loop oracle, local minimum detection, escape, no_path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.robot_agent.planning import get_planner
from services.robot_agent.planning.potential import potential_map
from shared.grid import OccupancyGrid


def loop_potential(blocked, goal_rc, kp, eta, rr):
    """SPEC section 4 cell by cell, obstacle by obstacle (the thesis' way)."""
    obs = list(zip(*np.nonzero(blocked), strict=True))
    out = np.zeros(blocked.shape)
    for r in range(blocked.shape[0]):
        for c in range(blocked.shape[1]):
            u = 0.5 * kp * math.hypot(r - goal_rc[0], c - goal_rc[1])
            if obs:
                d = max(min(math.hypot(r - o[0], c - o[1]) for o in obs), 0.1)
                if d <= rr:
                    u += 0.5 * eta * (1.0 / d - 1.0 / rr) ** 2
            out[r, c] = u
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_vectorised_potential_map_equals_the_loop_oracle(seed):
    rng = np.random.default_rng(seed)
    blocked = rng.random((23, 31)) < 0.04
    goal = (int(rng.integers(23)), int(rng.integers(31)))
    fast = potential_map(blocked, goal, kp=5.0, eta=100.0, influence_cells=6.5)
    np.testing.assert_allclose(fast, loop_potential(blocked, goal, 5.0, 100.0, 6.5), rtol=0, atol=1e-9)


def u_trap() -> tuple[OccupancyGrid, tuple[float, float], tuple[float, float]]:
    """A U open to the left, the start inside it, the goal beyond its closed right side."""
    occ = np.zeros((100, 120), dtype=bool)
    occ[30:70, 70:74] = True  # the bottom of the U, facing the goal
    occ[30:34, 40:74] = True
    occ[66:70, 40:74] = True
    grid = OccupancyGrid((0.0, 0.0), 0.01, occ, 0.03)
    return grid, (0.55, 0.50), (1.05, 0.50)


def test_u_trap_is_reported_as_local_minimum_without_escape():
    grid, start, goal = u_trap()
    res = get_planner("potential", escape="none").plan(grid, start, goal)
    assert res.outcome == "local_minimum" and not res.found
    assert "local minimum at" in res.message
    # the descent went towards the goal and stopped inside the U, before its bottom
    assert 0.55 < res.path_m[-1, 0] < 0.70 and 0.34 < res.path_m[-1, 1] < 0.66
    assert grid.path_free(res.path_m)


def test_u_trap_is_escaped_and_reaches_the_goal():
    grid, start, goal = u_trap()
    res = get_planner("potential").plan(grid, start, goal)
    assert res.outcome == "ok" and res.found
    assert res.escaped.startswith("bounded A* escape")
    assert np.allclose(res.path_m[0], start) and np.allclose(res.path_m[-1], goal)
    assert grid.path_free(res.path_m)
    astar = get_planner("astar").plan(grid, start, goal)
    assert res.length_m >= astar.length_m - 1e-9
    # with no room for bounded escapes it falls back to A* to the goal, and says so
    fb = get_planner("potential", max_escapes=0).plan(grid, start, goal)
    assert fb.found and fb.escaped.startswith("A* fallback")
    assert grid.path_free(fb.path_m)


def test_potential_typed_outcomes():
    occ = np.zeros((40, 40), dtype=bool)
    occ[:, 20] = True
    grid = OccupancyGrid((0.0, 0.0), 0.01, occ, 0.0)
    p = get_planner("potential")
    res = p.plan(grid, (0.05, 0.2), (0.35, 0.2))
    assert res.outcome == "no_path"
    assert p.plan(grid, (0.205, 0.2), (0.35, 0.2)).outcome == "start_blocked"
    assert p.plan(grid, (0.05, 0.2), (0.205, 0.2)).outcome == "goal_blocked"
    free = OccupancyGrid((0.0, 0.0), 0.01, np.zeros((40, 40), dtype=bool), 0.0)
    straight = p.plan(free, (0.055, 0.055), (0.355, 0.355))
    assert (
        straight.found
        and straight.escaped == ""
        and math.isclose(straight.length_m, 30 * math.sqrt(2) * 0.01)
    )
    with pytest.raises(ValueError, match="unknown escape"):
        get_planner("potential", escape="random-walk")
