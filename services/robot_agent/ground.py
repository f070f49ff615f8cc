"""The ground a robot's body may go on (the body over swept ground only: RobotProfile.swing_rad).

A fine raster of the field, in the odometry's frame: a cell is known when all of it has been under the
detector's footprint or under the body (the robot's start, the way it came). Between two recent poses the
odometry's error is the drift between them, millimetres, so the raster is finer than the planning grid's
centimetre: at 1 cm the half-cell margins on the footprint and on the body ate most of what a swing reaches
ahead of the body, and the robot swung every 2 cm."""

from __future__ import annotations

import math

import numpy as np

CELL_M = 0.0025
HALF_DIAGONAL = math.sqrt(0.5)  # in cells: how far a cell's farthest point is from its centre


class GroundRecord:
    def __init__(self, bounds: tuple[float, float, float, float], cell_m: float = CELL_M):
        x0, y0, x1, y1 = bounds
        self.origin = (float(x0), float(y0))
        self.cell_m = cell_m
        self.known = np.zeros((max(1, math.ceil((y1 - y0) / cell_m)), max(1, math.ceil((x1 - x0) / cell_m))),
                              dtype=bool)
        self._half = HALF_DIAGONAL * cell_m

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """(x, y) of every cell's centre, each of the raster's shape."""
        rows, cols = np.indices(self.known.shape)
        return (self.origin[0] + (cols + 0.5) * self.cell_m, self.origin[1] + (rows + 0.5) * self.cell_m)

    def _disc(self, x: float, y: float, radius_m: float):
        """(row slice, col slice, dx, dy) of the cells round (x, y) within `radius_m` plus a cell; None if
        none is on the raster (off the field: nothing there to sweep)."""
        c = self.cell_m
        k = radius_m / c + 1.0
        fr, fc = (y - self.origin[1]) / c - 0.5, (x - self.origin[0]) / c - 0.5
        r0, r1 = max(int(math.floor(fr - k)), 0), min(int(math.ceil(fr + k)) + 1, self.known.shape[0])
        c0, c1 = max(int(math.floor(fc - k)), 0), min(int(math.ceil(fc + k)) + 1, self.known.shape[1])
        if r0 >= r1 or c0 >= c1:
            return None
        dy = self.origin[1] + (np.arange(r0, r1) + 0.5) * c - y
        dx = self.origin[0] + (np.arange(c0, c1) + 0.5) * c - x
        return slice(r0, r1), slice(c0, c1), dx[None, :], dy[:, None]

    def mark(self, x: float, y: float, radius_m: float) -> None:
        """The cells all of which lie within `radius_m` of (x, y) are known."""
        rad = radius_m - self._half
        if rad <= 0 or (d := self._disc(x, y, rad)) is None:
            return
        rs, cs, dx, dy = d
        self.known[rs, cs] |= dx * dx + dy * dy <= rad * rad

    def mark_segment(self, x0: float, y0: float, x1: float, y1: float, radius_m: float) -> None:
        """The cells all of which lie within `radius_m` of the segment (x0, y0)-(x1, y1) are known: the ground
        a footprint passed over moving straight between two poses (the simulator's detector sees a mine
        anywhere along that chord; a weave's arc of a tick lies within its sagitta, a millimetre, of it)."""
        rad = radius_m - self._half
        ex, ey = x1 - x0, y1 - y0
        n2 = ex * ex + ey * ey
        if rad <= 0:
            return
        if n2 < 1e-12:
            self.mark(x0, y0, radius_m)
            return
        # the discs' box about the midpoint covers the capsule: the half length plus the radius each way
        half = 0.5 * math.sqrt(n2)
        if (d := self._disc(0.5 * (x0 + x1), 0.5 * (y0 + y1), rad + half)) is None:
            return
        rs, cs, dx, dy = d
        px, py = dx + 0.5 * ex, dy + 0.5 * ey  # offsets from (x0, y0)
        t = np.clip((px * ex + py * ey) / n2, 0.0, 1.0)
        qx, qy = px - t * ex, py - t * ey
        self.known[rs, cs] |= qx * qx + qy * qy <= rad * rad

    def unknown(self, x: float, y: float, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Offsets (dx, dy) from (x, y) of the cells not known any part of which lies within `radius_m`."""
        rad = radius_m + self._half
        if (d := self._disc(x, y, rad)) is None:
            return np.zeros(0), np.zeros(0)
        rs, cs, dx, dy = d
        bad = (dx * dx + dy * dy <= rad * rad) & ~self.known[rs, cs]
        if not bad.any():
            return np.zeros(0), np.zeros(0)
        r_, c_ = np.nonzero(bad)
        return dx[0, c_], dy[r_, 0]
