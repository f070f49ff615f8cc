"""Cubic B-spline smoothing of planner paths (SPEC section 3), checked and fixed on the inflated grid.

The raw path is reduced to its corners (collinear cell steps dropped), its long spans are split so the
spline stays near the polyline, and each corner is replaced by two points just before and after it so the
spline rounds it; scipy's splprep (k = 3, s = 0: it passes through every control point, parametrised by arc
length along the polyline) and splev resample it every `spacing_m`. The smooth curve is checked on the
inflated grid (compiled supercover check of every sample segment). Where it cuts a blocked cell, the control
spans around the cut are halved (denser control points pull the spline onto the collision-free polyline) and
it is fitted again, up to `max_refinements` times; a cut that remains is replaced by the raw polyline there
(local fallback). The result never collides when the raw path did not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import interpolate

from services.robot_agent.planning._core import path_free, segments_free
from services.robot_agent.planning.base import polyline_length
from shared.grid import OccupancyGrid


@dataclass(frozen=True)
class SmoothResult:
    """The smoothed path (N, 2) metres, its length, and how it was made collision-free."""

    path_m: np.ndarray
    length_m: float
    refinements: int  # re-fits with denser control points
    fallback_spans: int  # cuts replaced by the raw polyline
    collision_free: bool


def corners(path_m: np.ndarray, tol_m: float = 1e-9) -> np.ndarray:
    """The polyline's start, end and the points where its direction changes (duplicates dropped)."""
    p = np.asarray(path_m, dtype=float).reshape(-1, 2)
    if len(p) < 2:
        return p
    keep = np.ones(len(p), dtype=bool)
    keep[1:] = np.hypot(*np.diff(p, axis=0).T) > tol_m
    p = p[keep]
    if len(p) < 3:
        return p
    d1 = p[1:-1] - p[:-2]
    d2 = p[2:] - p[1:-1]
    cross = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    dot = (d1 * d2).sum(axis=1)
    straight = (np.abs(cross) <= tol_m * (np.hypot(*d1.T) + np.hypot(*d2.T))) & (dot > 0)
    return np.vstack([p[:1], p[1:-1][~straight], p[-1:]])


class _Polyline:
    """A polyline parametrised by arc length s (metres)."""

    def __init__(self, pts: np.ndarray):
        self.pts = pts
        self.s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
        self.length = float(self.s[-1])

    def at(self, s: np.ndarray) -> np.ndarray:
        return np.column_stack([np.interp(s, self.s, self.pts[:, 0]), np.interp(s, self.s, self.pts[:, 1])])

    def stations(self, max_span_m: float, corner_cut_m: float) -> np.ndarray:
        """Control stations: the ends, even splits so no span exceeds max_span_m, and each interior corner
        replaced by the two points corner_cut_m before and after it (at most half of either side), so the
        spline rounds the corner instead of being forced through it (a cut is re-fitted if it collides)."""
        s = self.s
        out = [s[:1]]
        for a, b in zip(s[:-1], s[1:], strict=True):
            k = max(int(np.ceil((b - a) / max_span_m)), 1)
            out.append(a + (b - a) * np.arange(1, k) / k)
        inner = s[1:-1]
        if len(inner) and corner_cut_m > 0:
            before = np.minimum(corner_cut_m, (inner - s[:-2]) / 2)
            after = np.minimum(corner_cut_m, (s[2:] - inner) / 2)
            out += [inner - before, inner + after]
        elif len(inner):
            out.append(inner)
        out.append(s[-1:])
        st = np.unique(np.concatenate(out))
        return st[np.concatenate([[True], np.diff(st) > 1e-9])]


def _fit(line: _Polyline, ctrl_s: np.ndarray, spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The interpolating cubic spline through the control stations: (samples (N, 2), their arc lengths)."""
    ctrl = line.at(ctrl_s)
    tck, u = interpolate.splprep([ctrl[:, 0], ctrl[:, 1]], u=ctrl_s / line.length, k=3, s=0)
    n = max(int(np.ceil(line.length / spacing_m)) + 1, 2)
    uu = np.unique(np.concatenate([np.linspace(0.0, 1.0, n), u]))
    uu = uu[np.concatenate([[True], np.diff(uu) > 1e-9])]  # no near-duplicate samples
    uu[-1] = 1.0
    x, y = interpolate.splev(uu, tck)
    return np.column_stack([x, y]), uu * line.length


def smooth_path(
    grid: OccupancyGrid,
    path_m: np.ndarray,
    *,
    spacing_m: float | None = None,
    max_span_m: float = 0.1,
    corner_cut_m: float = 0.05,
    max_refinements: int = 8,
) -> SmoothResult:
    """Smooth a planner path with a cubic B-spline and make it collision-free on `grid`.

    spacing_m: distance between output samples (default one cell); max_span_m: longest span between control
    points (default 0.1 m, so the spline stays close to the polyline between corners); corner_cut_m: how far
    before and after each corner the spline may leave the polyline to round it (0 = through every corner).
    """
    raw = np.asarray(path_m, dtype=float).reshape(-1, 2)
    spacing = spacing_m or grid.cell_m
    pts = corners(raw)
    if len(pts) < 2:
        return SmoothResult(pts, 0.0, 0, 0, bool(len(pts)) and path_free(grid, pts))
    line = _Polyline(pts)
    ctrl_s = line.stations(max_span_m, corner_cut_m)
    if len(ctrl_s) < 4:  # k = 3 needs at least 4 control points
        ctrl_s = np.unique(np.concatenate([ctrl_s, np.linspace(0.0, line.length, 4)]))
    refinements = 0
    while True:
        smooth, s = _fit(line, ctrl_s, spacing)
        ok = segments_free(grid, smooth[:-1], smooth[1:])
        if ok.all():
            return SmoothResult(smooth, polyline_length(smooth), refinements, 0, True)
        if refinements >= max_refinements:
            break
        refinements += 1
        # halve the control spans holding a cut, and their neighbours
        bad_s = np.concatenate([s[:-1][~ok], s[1:][~ok]])
        span = np.clip(np.searchsorted(ctrl_s, bad_s) - 1, 0, len(ctrl_s) - 2)
        span = np.unique(np.concatenate([span - 1, span, span + 1]))
        span = span[(span >= 0) & (span < len(ctrl_s) - 1)]
        ctrl_s = np.unique(np.concatenate([ctrl_s, (ctrl_s[span] + ctrl_s[span + 1]) / 2]))
    fixed, cuts = _fallback(grid, line, smooth, s, ok, spacing)
    return SmoothResult(fixed, polyline_length(fixed), refinements, cuts, path_free(grid, fixed))


def _fallback(
    grid: OccupancyGrid, line: _Polyline, smooth: np.ndarray, s: np.ndarray, ok: np.ndarray, spacing
):
    """Replace each colliding run of the smooth path by the raw polyline over the same arc-length interval."""
    n = len(ok)
    bad = ~ok
    # runs of bad segments, widened until the joins from the smooth path to the polyline are free
    pieces = []
    cuts = 0
    k = 0
    start_smooth = 0
    while k < n:
        if not bad[k]:
            k += 1
            continue
        j = k
        while j < n and bad[j]:
            j += 1
        a, b = k, j  # samples a..b bracket the run
        while True:
            sa, sb = s[a], s[b]
            inner = line.s[(line.s > sa) & (line.s < sb)]
            bridge_s = np.unique(np.concatenate([[sa], inner, np.arange(sa, sb, spacing), [sb]]))
            bridge = line.at(bridge_s)
            joins = segments_free(grid, np.vstack([smooth[a], bridge[-1]]), np.vstack([bridge[0], smooth[b]]))
            if joins.all() or (a <= start_smooth and b >= n):
                break
            a, b = max(a - 1, start_smooth), min(b + 1, n)
        pieces += [smooth[start_smooth : a + 1], bridge, smooth[b : b + 1]]
        cuts += 1
        start_smooth = b + 1
        k = max(b, j)
        bad[:k] = False
    pieces.append(smooth[start_smooth:])
    path = np.vstack([p for p in pieces if len(p)])
    step = np.hypot(*np.diff(path, axis=0).T)
    path = np.vstack([path[:1], path[1:][step > 1e-12]])
    if not path_free(grid, path):
        # the raw polyline itself, finely sampled: collision-free whenever the planner's path was
        return line.at(np.unique(np.concatenate([line.s, np.arange(0.0, line.length, spacing)]))), cuts
    return path, cuts
