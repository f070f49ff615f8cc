"""Artificial potential field planner (SPEC section 4), with local-minimum detection and escape.

U = 0.5 KP dist(q, goal) + 0.5 ETA (1/d - 1/rr)^2 (d <= rr), d the distance to the nearest blocked cell
(clamped to >= 0.1), all distances in grid units. The whole map is computed at once with a Euclidean distance
transform; the path is a strict steepest descent over the 8 neighbours (compiled). A strict descent cannot
revisit a cell, so it cannot oscillate: the failure mode is a local minimum (no lower free neighbour), which is
reported as such. With escape on ("astar"), a bounded A* search from the minimum to the nearest-by-A* free
cell of strictly lower potential resumes the descent there (each escape lowers the potential, so this ends);
after `max_escapes`, or when a bounded search fails, A* to the goal completes the path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from services.robot_agent.planning._core import (
    STATUS_FOUND,
    STATUS_LIMIT,
    astar_cells,
    descend_cells,
    flat_index,
)
from services.robot_agent.planning.base import (
    Planner,
    PlanResult,
    cells_to_path,
    endpoint_check,
    polyline_length,
)
from shared.grid import OccupancyGrid

ESCAPES = ("astar", "none")
D_MIN_CELLS = 0.1  # SPEC: the obstacle distance is clamped to >= 0.1 grid units


def potential_map(
    blocked: np.ndarray,
    goal_rc: tuple[int, int],
    *,
    kp: float,
    eta: float,
    influence_cells: float,
) -> np.ndarray:
    """U on every cell (float64, grid units), vectorised: attractive cone plus repulsion from blocked cells."""
    rows, cols = blocked.shape
    gr, gc = goal_rc
    r = np.arange(rows, dtype=np.float64)[:, None] - gr
    c = np.arange(cols, dtype=np.float64)[None, :] - gc
    u = (0.5 * kp) * np.hypot(r, c)
    if blocked.any():
        d = ndimage.distance_transform_edt(~blocked)
        np.maximum(d, D_MIN_CELLS, out=d)
        near = d <= influence_cells
        rep = np.zeros_like(u)
        rep[near] = (0.5 * eta) * (1.0 / d[near] - 1.0 / influence_cells) ** 2
        u += rep
    return u


@dataclass(frozen=True)
class PotentialFieldPlanner(Planner):
    """Potential field of SPEC section 4; `escape` "astar" (default) or "none" (report the local minimum)."""

    kp: float = 5.0
    eta: float = 100.0
    influence_m: float = 0.1  # rr, the obstacles' radius of influence
    escape: str = "astar"
    max_escapes: int = 50
    escape_expansions: int = 200_000  # bound of one escape search, in cells expanded
    name: str = "potential"

    def __post_init__(self) -> None:
        if self.escape not in ESCAPES:
            raise ValueError(f"unknown escape {self.escape!r}; known: {', '.join(ESCAPES)}")
        if self.kp <= 0 or self.eta < 0 or self.influence_m <= 0:
            raise ValueError("expected kp > 0, eta >= 0, influence_m > 0")

    def potential(self, grid: OccupancyGrid, goal_xy) -> np.ndarray:
        """The potential map for a goal (metres), in grid units."""
        gr, gc = grid.world_to_cell(*goal_xy)
        return potential_map(
            grid.blocked,
            (int(gr), int(gc)),
            kp=self.kp,
            eta=self.eta,
            influence_cells=self.influence_m / grid.cell_m,
        )

    def plan(self, grid: OccupancyGrid, start_xy, goal_xy) -> PlanResult:
        refused = endpoint_check(self.name, grid, start_xy, goal_xy)
        if refused is not None:
            return refused
        pot = self.potential(grid, goal_xy)
        s, g = flat_index(grid, start_xy), flat_index(grid, goal_xy)
        n = grid.rows * grid.cols
        status, cells = descend_cells(pot, grid.blocked, s, g, n)
        pieces = [cells]
        steps = len(cells)
        expansions = 0
        escapes = 0
        flat_pot = pot.reshape(-1)
        first_min = here = int(cells[-1])
        while status != STATUS_FOUND:
            if self.escape == "none":
                x, y = grid.cell_to_world(*divmod(here, grid.cols))
                path = cells_to_path(grid, np.concatenate(pieces), start_xy, (float(x), float(y)))
                return PlanResult(
                    self.name,
                    "local_minimum",
                    path_m=path,
                    length_m=polyline_length(path),
                    expansions=steps,
                    message=f"local minimum at ({x:.3f}, {y:.3f}) m after {steps} cells of descent (no lower "
                    "free neighbour)",
                )
            if escapes < self.max_escapes:
                lower = (pot < flat_pot[here]) & ~grid.blocked
                st, seg, _, ex = astar_cells(
                    grid.blocked, here, g, max_expansions=self.escape_expansions, targets=lower
                )
                expansions += ex
                if st == STATUS_FOUND:
                    escapes += 1
                    pieces.append(seg[1:])
                    status, cells = descend_cells(pot, grid.blocked, int(seg[-1]), g, n)
                    pieces.append(cells[1:])
                    here = int(cells[-1])
                    steps += len(seg) + len(cells) - 2
                    continue
                if st != STATUS_LIMIT:
                    return self._no_path(expansions, steps, escapes)
            # fall back to a complete planner: A* from here to the goal
            st, seg, _, ex = astar_cells(grid.blocked, here, g)
            expansions += ex
            if st != STATUS_FOUND:
                return self._no_path(expansions, steps, escapes)
            pieces.append(seg[1:])
            path = cells_to_path(grid, np.concatenate(pieces), start_xy, goal_xy)
            x, y = grid.cell_to_world(*divmod(here, grid.cols))
            return PlanResult(
                self.name,
                "ok",
                path_m=path,
                length_m=polyline_length(path),
                expansions=steps + expansions,
                escaped=f"A* fallback to the goal from ({x:.3f}, {y:.3f}) m after {escapes} bounded escapes",
                message="reached the goal by A* after local minima",
            )
        path = cells_to_path(grid, np.concatenate(pieces), start_xy, goal_xy)
        escaped = ""
        if escapes:
            x, y = grid.cell_to_world(*divmod(first_min, grid.cols))
            escaped = (
                f"bounded A* escape to a lower potential, {escapes} time(s); first local minimum at "
                f"({x:.3f}, {y:.3f}) m"
            )
        return PlanResult(
            self.name,
            "ok",
            path_m=path,
            length_m=polyline_length(path),
            expansions=steps + expansions,
            escaped=escaped,
            message=f"descent of {steps} cells",
        )

    def _no_path(self, expansions: int, steps: int, escapes: int) -> PlanResult:
        return PlanResult(
            self.name,
            "no_path",
            expansions=steps + expansions,
            message=f"goal unreachable: the escape search exhausted the reachable cells after {escapes} escapes",
        )
