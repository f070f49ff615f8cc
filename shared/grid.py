"""The field's occupancy grid shared by planners, agent, coordinator and simulator (SPEC section 4).

Cell (row, col) covers x in [x0 + col * cell, x0 + (col + 1) * cell), y likewise with row; row 0 is the lowest
y. `occupied` holds the cells whose centre lies inside an obstacle; `blocked` is the configuration space of the
robot's centre: cells whose centre is within `inflation_m` of an occupied cell's centre (a Euclidean distance
transform) or of the field border. Pure numpy/scipy, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from shared.geometry import Circle, Shape

# Two crossings closer than this (in cells) along a segment are one crossing through a cell corner.
CORNER_TOL_CELLS = 1e-9


@dataclass
class OccupancyGrid:
    """Occupied and blocked (inflated) cells of a rectangular field, with world <-> cell conversions."""

    origin_m: tuple[float, float]
    cell_m: float
    occupied: np.ndarray  # bool (rows, cols): centre inside an obstacle
    inflation_m: float
    blocked: np.ndarray = field(default=None)  # type: ignore[assignment]  # computed when not given
    shapes: tuple[Shape, ...] = ()  # the obstacles rasterised into `occupied`, for drawing
    version: int = 0  # bumped by every change, so planners may cache maps derived from `blocked`
    border_m: float | None = None  # how near the field border a centre may come (default: inflation_m)

    def __post_init__(self) -> None:
        if self.cell_m <= 0 or self.inflation_m < 0:
            raise ValueError(
                f"expected cell_m > 0 and inflation_m >= 0, got {self.cell_m}, {self.inflation_m}"
            )
        self.occupied = np.ascontiguousarray(self.occupied, dtype=bool)
        if self.occupied.ndim != 2 or min(self.occupied.shape) < 1:
            raise ValueError(f"expected a 2-D occupied array, got shape {self.occupied.shape}")
        if self.blocked is None:
            self.blocked = self._inflate(self.occupied) | self._border_mask()
        else:
            self.blocked = np.ascontiguousarray(self.blocked, dtype=bool)

    # ---------------------------------------------------------------------------------------------- builders
    @classmethod
    def from_shapes(
        cls,
        bounds: tuple[float, float, float, float],
        cell_m: float,
        shapes: Iterable[Shape],
        inflation_m: float,
        border_m: float | None = None,
    ) -> OccupancyGrid:
        """A grid over `bounds` (xmin, ymin, xmax, ymax, metres) with `shapes` rasterised and inflated."""
        x0, y0, x1, y1 = bounds
        rows, cols = _cells(y1 - y0, cell_m), _cells(x1 - x0, cell_m)
        shapes = tuple(shapes)
        occ = np.zeros((rows, cols), dtype=bool)
        grid = cls((x0, y0), cell_m, occ, inflation_m, blocked=np.zeros_like(occ), shapes=shapes,
                   border_m=border_m)
        for s in shapes:
            grid._rasterise(s)
        grid.blocked = grid._inflate(grid.occupied) | grid._border_mask()
        return grid

    @classmethod
    def from_scenario(
        cls,
        scenario,
        *,
        robot=None,
        inflation_m: float | None = None,
        known_only: bool = True,
    ) -> OccupancyGrid:
        """The grid of a scenario at its field.cell, inflated by the robot's body radius.

        `robot` (a RobotSpec or id, default the first robot) chooses the profile; `inflation_m` overrides it.
        With `known_only` only obstacles known beforehand are drawn (what a planner may use).
        """
        sc = scenario.resolved()
        if inflation_m is None:
            spec = robot if robot is not None else sc.robots[0]
            inflation_m = sc.profile(spec).body_radius_m
        shapes = sc.known_obstacles if known_only else sc.obstacles
        return cls.from_shapes(sc.field.bounds, sc.field.cell, shapes, inflation_m)

    # ---------------------------------------------------------------------------------------------- geometry
    @property
    def shape(self) -> tuple[int, int]:
        return self.occupied.shape  # type: ignore[return-value]

    @property
    def rows(self) -> int:
        return self.occupied.shape[0]

    @property
    def cols(self) -> int:
        return self.occupied.shape[1]

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the grid in metres."""
        x0, y0 = self.origin_m
        return (x0, y0, x0 + self.cols * self.cell_m, y0 + self.rows * self.cell_m)

    def world_to_cell(self, x, y):
        """(row, col) integer indices of the cells containing (x, y) metres (may be outside the grid)."""
        col = np.floor((np.asarray(x, dtype=float) - self.origin_m[0]) / self.cell_m).astype(np.int64)
        row = np.floor((np.asarray(y, dtype=float) - self.origin_m[1]) / self.cell_m).astype(np.int64)
        return row, col

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        """`world_to_cell` of one point, as Python ints (the same arithmetic, without numpy's per-call cost)."""
        return (math.floor((float(y) - self.origin_m[1]) / self.cell_m),
                math.floor((float(x) - self.origin_m[0]) / self.cell_m))

    def cell_to_world(self, row, col):
        """(x, y) metres of the centres of cells (row, col)."""
        x = self.origin_m[0] + (np.asarray(col, dtype=float) + 0.5) * self.cell_m
        y = self.origin_m[1] + (np.asarray(row, dtype=float) + 0.5) * self.cell_m
        return x, y

    def to_cell_units(self, xy_m: np.ndarray) -> np.ndarray:
        """Points (N, 2) in metres -> continuous cell coordinates (column axis first, like x)."""
        xy = np.asarray(xy_m, dtype=float)
        return (xy - np.asarray(self.origin_m)) / self.cell_m

    def in_bounds_cell(self, row, col):
        row, col = np.asarray(row), np.asarray(col)
        return (row >= 0) & (row < self.rows) & (col >= 0) & (col < self.cols)

    def is_free_cell(self, row, col):
        """True where (row, col) is inside the grid and not blocked (arrays broadcast)."""
        row, col = np.asarray(row, dtype=np.int64), np.asarray(col, dtype=np.int64)
        inside = self.in_bounds_cell(row, col)
        r = np.clip(row, 0, self.rows - 1)
        c = np.clip(col, 0, self.cols - 1)
        return inside & ~self.blocked[r, c]

    def is_free(self, x, y):
        """True where the point (x, y) metres lies in a free cell of the inflated grid."""
        return self.is_free_cell(*self.world_to_cell(x, y))

    def is_blocked(self, x, y):
        return ~self.is_free(x, y)

    # ---------------------------------------------------------------------------------------------- changes
    def add_disc(self, x: float, y: float, radius_m: float) -> None:
        """Mark a discovered disc obstacle (metres) and re-inflate around it, in place."""
        self.add_shape(Circle(x, y, radius_m, known=True))

    def add_shape(self, shape: Shape) -> None:
        """Rasterise one more obstacle and inflate the window it affects, in place."""
        window = self._rasterise(shape)
        self.shapes = (*self.shapes, shape)
        if window is None:
            return
        r0, r1, c0, c1 = window
        pad = int(math.ceil(self.inflation_m / self.cell_m)) + 1
        r0, c0 = max(r0 - pad, 0), max(c0 - pad, 0)
        r1, c1 = min(r1 + pad, self.rows), min(c1 + pad, self.cols)
        # the window's EDT must see occupied cells up to `pad` beyond it
        R0, C0 = max(r0 - pad, 0), max(c0 - pad, 0)
        R1, C1 = min(r1 + pad, self.rows), min(c1 + pad, self.cols)
        local = self._inflate(self.occupied[R0:R1, C0:C1])
        self.blocked[r0:r1, c0:c1] |= local[r0 - R0 : r1 - R0, c0 - C0 : c1 - C0]
        self.version += 1

    def copy(self) -> OccupancyGrid:
        """An independent copy (arrays copied, shapes shared: they are immutable)."""
        return OccupancyGrid(
            self.origin_m,
            self.cell_m,
            self.occupied.copy(),
            self.inflation_m,
            blocked=self.blocked.copy(),
            shapes=self.shapes,
            version=self.version,
            border_m=self.border_m,
        )

    # ---------------------------------------------------------------------------------------------- checks
    def segment_free(self, p0, p1) -> bool:
        """True if the segment p0-p1 (metres) crosses only free cells.

        Exact supercover in numpy: every cell whose interior the segment crosses, the cells at both ends, and
        where it passes through a cell corner the four cells around it (no corner cutting, as in A*).
        """
        a = self.to_cell_units(np.asarray(p0, dtype=float).reshape(1, 2))[0]
        b = self.to_cell_units(np.asarray(p1, dtype=float).reshape(1, 2))[0]
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            return False
        d = b - a
        length = float(np.hypot(*d))
        ts = [np.array([0.0, 1.0])]
        crossings = []
        for axis in (0, 1):
            if d[axis] != 0:
                lo, hi = sorted((a[axis], b[axis]))
                k = np.arange(math.floor(lo) + 1, math.ceil(hi))
                t = (k - a[axis]) / d[axis]
                ts.append(t)
                crossings.append(t)
        t = np.unique(np.concatenate(ts))
        tol = CORNER_TOL_CELLS / length if length > 0 else CORNER_TOL_CELLS
        cells = [np.floor(a), np.floor(b)]
        if len(t) > 1:
            keep = np.diff(t) > tol
            mid = (t[:-1] + t[1:])[keep] / 2
            cells.append(np.floor(a + mid[:, None] * d))
        crossings = [c[(c > tol) & (c < 1.0 - tol)] for c in crossings]  # not at the end points
        if len(crossings) == 2 and len(crossings[0]) and len(crossings[1]):
            tx, ty = crossings
            j = np.searchsorted(ty, tx)
            near = np.zeros(len(tx), dtype=bool)
            for jj in (j - 1, j):
                ok = (jj >= 0) & (jj < len(ty))
                near[ok] |= np.abs(ty[jj[ok]] - tx[ok]) <= tol
            for tc in tx[near]:
                corner = np.round(a + tc * d)
                cells.append(corner + np.array([[0, 0], [-1, 0], [0, -1], [-1, -1]]))
        allc = np.vstack([np.atleast_2d(c) for c in cells]).astype(np.int64)
        return bool(np.all(self.is_free_cell(allc[:, 1], allc[:, 0])))

    def path_free(self, path_m) -> bool:
        """True if every point and every segment of the polyline (N, 2) metres is free."""
        p = np.asarray(path_m, dtype=float).reshape(-1, 2)
        if len(p) == 0:
            return False
        if not np.all(self.is_free(p[:, 0], p[:, 1])):
            return False
        return all(self.segment_free(p[i], p[i + 1]) for i in range(len(p) - 1))

    # ---------------------------------------------------------------------------------------------- internals
    def _rasterise(self, shape: Shape) -> tuple[int, int, int, int] | None:
        """Set `occupied` where cell centres lie inside `shape`; the (r0, r1, c0, c1) window touched."""
        bx0, by0, bx1, by1 = shape.bounds()
        r0, c0 = self.world_to_cell(bx0, by0)
        r1, c1 = self.world_to_cell(bx1, by1)
        r0, c0 = max(int(r0), 0), max(int(c0), 0)
        r1, c1 = min(int(r1) + 1, self.rows), min(int(c1) + 1, self.cols)
        if r0 >= r1 or c0 >= c1:
            return None
        xs, ys = self.cell_to_world(np.arange(r0, r1)[:, None], np.arange(c0, c1)[None, :])
        xs, ys = np.broadcast_arrays(xs, ys)
        self.occupied[r0:r1, c0:c1] |= np.asarray(shape.contains(xs, ys), dtype=bool)
        return r0, r1, c0, c1

    def _inflate(self, occ: np.ndarray) -> np.ndarray:
        """Cells whose centre is within inflation_m of an occupied centre (scipy's exact Euclidean EDT)."""
        if not occ.any():
            return np.zeros_like(occ)
        if self.inflation_m <= 0:
            return occ.copy()
        dist_m = ndimage.distance_transform_edt(~occ, sampling=self.cell_m)
        # a tolerance of 1e-9 cells so that a radius of exactly k cells blocks the k-th cell
        return dist_m <= self.inflation_m + 1e-9 * self.cell_m

    def _border_mask(self) -> np.ndarray:
        """Cells whose centre is within inflation_m of the field border."""
        r = self.inflation_m if self.border_m is None else self.border_m
        x, y = self.cell_to_world(np.arange(self.rows)[:, None], np.arange(self.cols)[None, :])
        bx0, by0, bx1, by1 = self.bounds
        near_x = (x - bx0 <= r) | (bx1 - x <= r)
        near_y = (y - by0 <= r) | (by1 - y <= r)
        return np.asarray(near_x | near_y, dtype=bool)


def _cells(length_m: float, cell_m: float) -> int:
    """Number of cells along a side: a whole number when the side is one (within rounding), else rounded up."""
    n = length_m / cell_m
    rounded = round(n)
    return max(int(rounded if abs(n - rounded) < 1e-6 else math.ceil(n)), 1)
