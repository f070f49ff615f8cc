"""The coverage grid: which cells of the field a detector footprint has swept, from the robots' h positions.

Pure numpy. Cell (i, j) has its centre at (x0 + (j + 0.5) cell, y0 + (i + 0.5) cell); row 0 is the lowest y.
A cell is swept when its centre comes within the footprint radius of the segment between two consecutive
reported positions of h, so a fast robot leaves no gaps between its poses.

A mission that wants every point passed over more than once (`mission.passes`, SPEC 1's detector sees a mine
with probability 0.9 per pass) also counts the passes: a cell gets one each time it comes under the footprint
(within the radius of a segment, not of the segment's start), as the simulator's detector draws once per pass.
A robot standing still adds none; the cells round the first pose after a jump are not counted (too few, never
too many).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from shared import _cells


def mark_segments(
    grid: np.ndarray,
    origin: tuple[float, float],
    cell_m: float,
    segments: np.ndarray,
    radius_m: float,
    counts: np.ndarray | None = None,
) -> int:
    """Set True in `grid` every cell whose centre is within radius_m of one of the segments.

    segments: (N, 4) array of (x0, y0, x1, y1), metres. With `counts` (uint16, the grid's shape), each cell that
    comes under the footprint along a segment (within radius_m of it, not of its start; none for a segment of
    no length) gets one more pass. Returns the number of cells newly set.

    Compiled (shared/_cells.c: the operations of `mark_segments_numpy` below, the same cells and counts) for a
    C-contiguous bool grid and uint16 counts; a coordinator marks each pose's segment as it comes, and the
    numpy code's forty-odd array operations cost 0.2-0.5 ms a pose (most of its CPU in a lockstep mission).
    """
    seg = np.ascontiguousarray(segments, dtype=float).reshape(-1, 4)
    if seg.size == 0:
        return 0
    if (grid.dtype == np.bool_ and grid.ndim == 2 and grid.flags.c_contiguous and grid.flags.writeable
            and (counts is None or (counts.dtype == np.uint16 and counts.shape == grid.shape
                                    and counts.flags.c_contiguous and counts.flags.writeable))):
        return _cells.mark_segments(grid, counts, float(origin[0]), float(origin[1]), float(cell_m), seg,
                                    float(radius_m))
    return mark_segments_numpy(grid, origin, cell_m, seg, radius_m, counts)


def mark_segments_numpy(
    grid: np.ndarray,
    origin: tuple[float, float],
    cell_m: float,
    segments: np.ndarray,
    radius_m: float,
    counts: np.ndarray | None = None,
) -> int:
    """`mark_segments` in numpy: long segments are cut in pieces no longer than the footprint radius, so every
    piece fits one fixed stencil and the whole batch is one vectorised pass (in chunks: with more than ~1,600
    pieces in one call, a segment whose pieces fall in two chunks may count a cell twice; the compiled code
    counts it once)."""
    seg = np.asarray(segments, dtype=float).reshape(-1, 4)
    if seg.size == 0:
        return 0
    rows, cols = grid.shape
    piece = max(radius_m, cell_m)
    lengths = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
    n_pieces = np.maximum(1, np.ceil(lengths / piece).astype(np.int64))
    owner = np.arange(len(seg))  # each piece's segment, whose start a pass enters from
    starts = seg[:, :2].copy()
    moved = lengths > 1e-9
    if n_pieces.max() > 1:
        idx = np.repeat(np.arange(len(seg)), n_pieces)
        k = np.arange(idx.size) - np.repeat(np.cumsum(n_pieces) - n_pieces, n_pieces)
        t0 = k / n_pieces[idx]
        t1 = (k + 1) / n_pieces[idx]
        s = seg[idx]
        dx, dy = s[:, 2] - s[:, 0], s[:, 3] - s[:, 1]
        seg = np.column_stack([s[:, 0] + t0 * dx, s[:, 1] + t0 * dy, s[:, 0] + t1 * dx, s[:, 1] + t1 * dy])
        owner = idx
    ox, oy = origin
    r2 = radius_m * radius_m + 1e-12
    # stencil around each piece's midpoint cell: reaches half a piece plus the radius, plus one cell of rounding
    half = int(math.ceil((piece / 2 + radius_m) / cell_m)) + 1
    off = np.arange(-half, half + 1)
    mx = (seg[:, 0] + seg[:, 2]) / 2
    my = (seg[:, 1] + seg[:, 3]) / 2
    cj = np.floor((mx - ox) / cell_m).astype(np.int64)
    ci = np.floor((my - oy) / cell_m).astype(np.int64)
    total_new = 0
    # chunks bound the memory of the (pieces x stencil) temporaries
    chunk = max(1, 200_000 // (len(off) ** 2))
    for s0 in range(0, len(seg), chunk):
        sl = slice(s0, s0 + chunk)
        jj = cj[sl, None, None] + off[None, None, :]
        ii = ci[sl, None, None] + off[None, :, None]
        px = ox + (jj + 0.5) * cell_m
        py = oy + (ii + 0.5) * cell_m
        d2 = _seg_dist2(px, py, seg[sl])
        hit = (d2 <= r2) & (ii >= 0) & (ii < rows) & (jj >= 0) & (jj < cols)
        ii_b, jj_b = np.broadcast_arrays(ii, jj)
        flat = ii_b[hit] * cols + jj_b[hit]
        if counts is not None:
            own = owner[sl]
            sx, sy = starts[own, 0][:, None, None], starts[own, 1][:, None, None]
            enter = hit & ((px - sx) ** 2 + (py - sy) ** 2 > r2) & moved[own][:, None, None]
            key = np.broadcast_to(own[:, None, None], hit.shape)[enter] * (rows * cols) + (ii_b * cols + jj_b)[enter]
            if key.size:
                cells = np.unique(key) % (rows * cols)  # a cell once per segment, however many of its pieces
                np.add.at(counts.reshape(-1), cells, 1)
        if flat.size:
            flat = np.unique(flat)
            g = grid.reshape(-1)
            total_new += int((~g[flat]).sum())
            g[flat] = True
    return total_new


def _seg_dist2(px: np.ndarray, py: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Squared distance from points (N, A, B) to the N segments."""
    ax, ay, bx, by = (seg[:, k, None, None] for k in range(4))
    ex, ey = bx - ax, by - ay
    l2 = ex * ex + ey * ey
    t = np.where(l2 > 0, ((px - ax) * ex + (py - ay) * ey) / np.where(l2 > 0, l2, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    qx = px - (ax + t * ex)
    qy = py - (ay + t * ey)
    return qx * qx + qy * qy


class CoverageGrid:
    """Swept cells of a field; coverage counts only the `free_mask` cells (the reachable free field)."""

    def __init__(
        self,
        bounds: tuple[float, float, float, float],
        cell_m: float,
        free_mask: np.ndarray | None = None,
        *,
        max_gap_m: float = 0.2,
        passes: int = 1,
    ):
        self.bounds = tuple(float(b) for b in bounds)
        self.cell_m = float(cell_m)
        x0, y0, x1, y1 = self.bounds
        self.origin = (x0, y0)
        self.rows = int(round((y1 - y0) / cell_m))
        self.cols = int(round((x1 - x0) / cell_m))
        self.swept = np.zeros((self.rows, self.cols), dtype=bool)
        self.free = (
            np.ones_like(self.swept) if free_mask is None else np.asarray(free_mask, dtype=bool).copy()
        )
        if self.free.shape != self.swept.shape:
            raise ValueError(f"free_mask shape {self.free.shape} != grid {self.swept.shape}")
        self.max_gap_m = max_gap_m  # two consecutive poses further apart are not joined by a swept segment
        self._last: dict[str, tuple[float, float]] = {}
        if passes < 1:
            raise ValueError(f"passes must be at least 1, got {passes}")
        self.passes = int(passes)  # the detector passes over a cell the mission wants (`done`, `gap_mask`)
        self.counts = np.zeros((self.rows, self.cols), dtype=np.uint16) if passes > 1 else None

    def set_free(self, free_mask: np.ndarray) -> None:
        """Replace the cells that count (e.g. after an obstacle was found)."""
        self.free = np.asarray(free_mask, dtype=bool).copy()

    def mark_path(self, xs, ys, radius_m: float) -> int:
        """Mark the footprint along a polyline of h positions (metres); returns newly swept cells."""
        xs = np.asarray(xs, dtype=float).ravel()
        ys = np.asarray(ys, dtype=float).ravel()
        if xs.size == 0:
            return 0
        if xs.size == 1:
            seg = np.array([[xs[0], ys[0], xs[0], ys[0]]])
        else:
            seg = np.column_stack([xs[:-1], ys[:-1], xs[1:], ys[1:]])
            far = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]) > self.max_gap_m
            if far.any():  # a jump: mark both ends, not the ground between them
                ends = np.column_stack([seg[far, 2], seg[far, 3], seg[far, 2], seg[far, 3]])
                seg = np.vstack([seg[~far], ends, [[xs[0], ys[0], xs[0], ys[0]]]])
        return mark_segments(self.swept, self.origin, self.cell_m, seg, radius_m, self.counts)

    def mark_segments(self, segments: np.ndarray, radius_m: float) -> int:
        return mark_segments(self.swept, self.origin, self.cell_m, segments, radius_m, self.counts)

    def segment(self, robot: str, x: float, y: float, sweeping: bool = True) -> tuple[float, float, float, float] | None:
        """One reported position of h: the segment swept from this robot's previous one (a point after a
        jump or as the first), None if not sweeping. For `mark_segments`, one pass for many poses."""
        prev = self._last.get(robot)
        self._last[robot] = (x, y)
        if not sweeping:
            return None
        if prev is None or math.hypot(x - prev[0], y - prev[1]) > self.max_gap_m:
            prev = (x, y)
        return (prev[0], prev[1], x, y)

    def on_pose(self, robot: str, x: float, y: float, radius_m: float, sweeping: bool = True) -> int:
        """One reported position of h: marks the segment from this robot's previous one (if sweeping)."""
        seg = self.segment(robot, x, y, sweeping)
        if seg is None:
            return 0
        return mark_segments(self.swept, self.origin, self.cell_m, np.array([seg]), radius_m, self.counts)

    def forget(self, robot: str) -> None:
        """A robot gone: its next pose starts a new path."""
        self._last.pop(robot, None)

    @property
    def free_cells(self) -> int:
        return int(self.free.sum())

    def coverage(self) -> float:
        """Share (0..1) of the counted cells that have been swept."""
        n = self.free_cells
        return float((self.swept & self.free).sum()) / n if n else 1.0

    def done(self) -> float:
        """Share (0..1) of the counted cells passed over as often as the mission wants: `coverage()` with one
        pass, the cells with `passes` passes or more with more (what the coverage target and gaps go by)."""
        if self.counts is None:
            return self.coverage()
        n = self.free_cells
        return float(((self.counts >= self.passes) & self.free).sum()) / n if n else 1.0

    def describe(self) -> str:
        """The coverage for an event's text: "coverage 0.990", and the share passed as often as wanted."""
        if self.counts is None:
            return f"coverage {self.coverage():.3f}"
        return f"coverage {self.coverage():.3f} ({self.done():.3f} passed {self.passes} times)"

    def gap_mask(self) -> np.ndarray:
        """Counted cells never swept, or swept fewer times than the mission's passes."""
        if self.counts is None:
            return self.free & ~self.swept
        return self.free & (self.counts < self.passes)

    def gaps(self, min_cells: int = 1) -> list[np.ndarray]:
        """Connected components (8-neighbour) of `gap_mask`'s cells, as (K, 2) arrays of (row, col)."""
        lab, n = ndimage.label(self.gap_mask(), structure=np.ones((3, 3), dtype=bool))
        if n == 0:
            return []
        idx = ndimage.value_indices(lab, ignore_value=0)
        return [np.column_stack(v) for _, v in sorted(idx.items()) if v[0].size >= min_cells]

    def gaps_to_mask(self, min_cells: int = 1) -> np.ndarray:
        """The gap cells of components with at least min_cells cells (tiny specks are left out)."""
        m = np.zeros_like(self.swept)
        for comp in self.gaps(min_cells):
            m[comp[:, 0], comp[:, 1]] = True
        return m

    def to_bytes(self) -> bytes:
        """The swept grid as uint8 (1 = swept), row 0 = lowest y, for MapSnapshot.coverage_grid."""
        return self.swept.astype(np.uint8).tobytes()

    def load_bytes(self, data: bytes) -> None:
        arr = np.frombuffer(data, dtype=np.uint8)
        if arr.size != self.rows * self.cols:
            raise ValueError(f"coverage blob has {arr.size} cells, grid has {self.rows * self.cols}")
        self.swept = arr.reshape(self.rows, self.cols).astype(bool)

    def counts_bytes(self) -> bytes | None:
        """The pass counts (uint16, little-endian, row 0 = lowest y), None with one pass (nothing to keep)."""
        return None if self.counts is None else self.counts.astype("<u2").tobytes()

    def load_counts(self, data: bytes) -> None:
        if self.counts is None:
            return
        arr = np.frombuffer(data, dtype="<u2")
        if arr.size != self.rows * self.cols:
            raise ValueError(f"pass-count blob has {arr.size} cells, grid has {self.rows * self.cols}")
        self.counts = arr.reshape(self.rows, self.cols).astype(np.uint16)
