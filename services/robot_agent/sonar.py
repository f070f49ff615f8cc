"""A log-odds range grid (Moravec and Elfes' inverse sensor model) for the ultrasonic cones.

An HC-SR04's echo comes from the nearest object anywhere in its wedge, so one reading says where an object
might be (an arc of the wedge at the echo's range) and where there is none (the wedge short of it). A far
reading's arc is wide (plus or minus 6.5 cm at 0.5 m for a 15 degree cone), so one reading cannot place an
object; many readings can. Every reading raises the arc's cells and lowers the wedge short of the echo, and a
reading with no echo lowers the whole wedge out to `use_m`. A cell an object really fills stays on the arcs of
the readings that see it and is never inside a wedge short of an echo (the echo is the nearest point in the
wedge), while the arc's other cells are swept free by a later reading. A cell is taken for an obstacle once its
evidence passes `threshold` and the sensor has come within `accept_m` of it: a false arc cell ahead travels with
the robot while the object stays in the wedge and is carved free when the object leaves it, before the robot
has come that near.

Why: the front cone holds an object at the body's shoulder (inside its half-width but 5 cm off the axis) only
beyond 0.40 m, and the on-axis rule (readings within 0.2 m) never saw such an object until the body hit it.
"""

from __future__ import annotations

import math

import numpy as np


class RangeGrid:
    """Occupancy evidence (log-odds, float32) over the field's bounds on a `cell_m` raster."""

    L_OCC = 1.0  # an arc cell of one reading
    L_FREE = -1.0  # a cell of the wedge short of the echo (or of the whole wedge, without an echo)
    L_MIN, L_MAX = -2.0, 3.0
    THRESHOLD = 2.0  # two arcs more than wedges: an obstacle
    REVOKE = 0.0  # an obstacle cell carved below this (as many wedges as arcs): not one after all

    def __init__(self, bounds: tuple[float, float, float, float], cell_m: float, cone_rad: float, *,
                 use_m: float = 0.6, tolerance_m: float = 0.01) -> None:
        x0, y0, x1, y1 = bounds
        self.x0, self.y0, self.cell = x0, y0, cell_m
        self.cols = max(1, int(math.ceil((x1 - x0) / cell_m)))
        self.rows = max(1, int(math.ceil((y1 - y0) / cell_m)))
        self.logodds = np.zeros((self.rows, self.cols), dtype=np.float32)
        self.accepted = np.zeros((self.rows, self.cols), dtype=bool)
        self.pending: set[int] = set()  # flat cells above the threshold not yet taken for obstacles
        self.revoked: list[tuple[float, float]] = []  # centres of taken cells later seen free (to be lifted)
        self.half = cone_rad / 2.0
        self.use_m, self.tol = use_m, tolerance_m

    def update(self, sx: float, sy: float, heading: float, range_m: float, *, arc: bool = True) -> None:
        """One reading of a sensor at (sx, sy) pointing along `heading` (`range_m` 0: no echo). `arc` False:
        the echo is known to come from something else (another robot): only the wedge short of it is used."""
        echo = 0.0 < range_m <= self.use_m
        # an echo beyond use_m, or none: the wedge is free as far as we look
        reach = range_m + self.tol if echo else self.use_m
        c = self.cell
        # the wedge's bounding box, in cells
        ex = [sx, sx + reach * math.cos(heading - self.half), sx + reach * math.cos(heading + self.half),
              sx + reach * math.cos(heading)]
        ey = [sy, sy + reach * math.sin(heading - self.half), sy + reach * math.sin(heading + self.half),
              sy + reach * math.sin(heading)]
        c0 = max(int((min(ex) - self.x0) / c) - 1, 0)
        c1 = min(int((max(ex) - self.x0) / c) + 2, self.cols)
        r0 = max(int((min(ey) - self.y0) / c) - 1, 0)
        r1 = min(int((max(ey) - self.y0) / c) + 2, self.rows)
        if c0 >= c1 or r0 >= r1:
            return
        win = self.logodds[r0:r1, c0:c1]
        if not echo and not (win > 0).any():
            return  # nothing to sweep free: the wedge holds no evidence of an object (the usual open ground)
        xs = self.x0 + (np.arange(c0, c1) + 0.5) * c - sx
        ys = self.y0 + (np.arange(r0, r1) + 0.5) * c - sy
        dx, dy = np.meshgrid(xs, ys)
        ux, uy = math.cos(heading), math.sin(heading)
        along = dx * ux + dy * uy
        across = np.abs(dy * ux - dx * uy)
        dist = np.hypot(dx, dy)
        # a cell's centre may lie half a cell outside the wedge its area reaches into (arc); the free wedge is
        # taken a little narrower, so that the edge of an object seen at the wedge's edge is not swept away
        arc_half = np.tan(self.half) * along + 0.5 * c
        free_half = np.tan(0.8 * self.half) * along
        if echo:
            free = (along > 0) & (across <= free_half) & (dist < range_m - self.tol)
            hit = (along > 0) & (across <= arc_half) & (np.abs(dist - range_m) <= self.tol)
            if not arc:
                hit[:] = False
            win[hit] = np.minimum(win[hit] + self.L_OCC, self.L_MAX)
        else:
            free = (along > 0) & (across <= free_half) & (dist <= reach)
        win[free] = np.maximum(win[free] + self.L_FREE, self.L_MIN)
        touched = free | hit if echo else free
        rr, cc = np.nonzero(touched)
        flat = (rr + r0) * self.cols + (cc + c0)
        above = win[rr, cc] >= self.THRESHOLD
        self.pending.difference_update(flat[~above].tolist())
        self.pending.update(flat[above & ~self.accepted[rr + r0, cc + c0]].tolist())
        self._revoke(r0, c0, win < self.REVOKE)

    def _revoke(self, r0: int, c0: int, free: np.ndarray) -> None:
        """Taken cells of the window at (r0, c0) that `free` now says are empty are no longer obstacles."""
        win = self.accepted[r0:r0 + free.shape[0], c0:c0 + free.shape[1]]
        gone = win & free
        if gone.any():
            rr, cc = np.nonzero(gone)
            win[rr, cc] = False
            self.revoked.extend(zip((self.x0 + (cc + c0 + 0.5) * self.cell).tolist(),
                                    (self.y0 + (rr + r0 + 0.5) * self.cell).tolist(), strict=True))

    def accept_near(self, x: float, y: float, radius_m: float, corridor: np.ndarray | None = None,
                    corridor_m: float = 0.0) -> np.ndarray:
        """The centres (k, 2) of the cells with an object's evidence within `radius_m` of (x, y) not taken
        before, and with `corridor` (points (n, 2)) within `corridor_m` of one of its points: they are obstacles
        now (each is taken once; the others stay pending)."""
        if not self.pending:
            return np.empty((0, 2))
        idx = np.fromiter(self.pending, dtype=np.int64, count=len(self.pending))
        cx = self.x0 + (idx % self.cols + 0.5) * self.cell
        cy = self.y0 + (idx // self.cols + 0.5) * self.cell
        near = np.hypot(cx - x, cy - y) <= radius_m
        if corridor is not None and near.any():
            k = np.nonzero(near)[0]
            d2 = (cx[k, None] - corridor[None, :, 0]) ** 2 + (cy[k, None] - corridor[None, :, 1]) ** 2
            near[k[d2.min(axis=1) > corridor_m * corridor_m]] = False
        if not near.any():
            return np.empty((0, 2))
        taken = idx[near]
        self.accepted.flat[taken] = True
        self.pending.difference_update(taken.tolist())
        return np.column_stack((cx[near], cy[near]))

    def clear_disc(self, x: float, y: float, radius_m: float) -> None:
        """Ground the body stands on holds no object (its cells lose what evidence they had)."""
        c = self.cell
        k = int(math.ceil(radius_m / c))
        col, row = int((x - self.x0) / c), int((y - self.y0) / c)
        r0, c0 = max(row - k, 0), max(col - k, 0)
        r1, c1 = min(row + k + 1, self.rows), min(col + k + 1, self.cols)
        if r0 >= r1 or c0 >= c1:
            return
        win = self.logodds[r0:r1, c0:c1]
        if not (win > 0).any():
            return
        yy = self.y0 + (np.arange(r0, r1) + 0.5) * c - y
        xx = self.x0 + (np.arange(c0, c1) + 0.5) * c - x
        inside = (xx[None, :] ** 2 + yy[:, None] ** 2) <= radius_m * radius_m
        win[inside] = self.L_MIN
        if self.pending:
            rr, cc = np.nonzero(inside)
            self.pending.difference_update(((rr + r0) * self.cols + (cc + c0)).tolist())
        self._revoke(r0, c0, inside)

    def is_accepted(self, x: float, y: float) -> bool:
        """Whether the cell holding (x, y) is taken for an obstacle now."""
        col, row = int((x - self.x0) / self.cell), int((y - self.y0) / self.cell)
        return 0 <= row < self.rows and 0 <= col < self.cols and bool(self.accepted[row, col])

    def nearby_evidence(self, x: float, y: float, radius_m: float) -> float:
        """The most evidence for an object within `radius_m` of (x, y) (for tests and the viewer)."""
        c = self.cell
        k = int(math.ceil(radius_m / c))
        col, row = int((x - self.x0) / c), int((y - self.y0) / c)
        win = self.logodds[max(row - k, 0):row + k + 1, max(col - k, 0):col + k + 1]
        return float(win.max()) if win.size else 0.0
