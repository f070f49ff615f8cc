"""The robots' sensors with their faults, vectorised: ultrasonic (HC-SR04) cones and the metal detector at h.

Range sensors: the beam is a wedge of half-angle `range_cone_rad / 2` about the sensor's axis; the echo comes
from the nearest point of any obstacle or other robot inside the wedge (exact for discs and straight edges), so
a thin post off the axis by more than the half-angle is missed, as the thesis saw. Below `range_min_m` the sensor
reads its minimum; beyond `range_max_m`, or on a dropout, it reads 0 (no echo); otherwise the true range plus
Gaussian noise of `range_noise_m`.

Metal detector: a disc of `detector_radius_m` at point h. A pass over a mine starts when the mine comes under
the footprint (anywhere along h's move during the tick) and ends when a tick's move keeps it out; each pass is
detected once, with probability `detector_pd`, and then reads metal for every tick the mine stays under. False
alarms: a Bernoulli per tick with p = `detector_false_alarm_per_m` * the distance h moved in that tick.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from services.sim.world import points_to_chords


def cone_ranges(
    ox: np.ndarray,
    oy: np.ndarray,
    theta: np.ndarray,
    half_angle: np.ndarray,
    circles: np.ndarray,
    segments: np.ndarray,
    circle_mask: np.ndarray | None = None,
    max_range: np.ndarray | None = None,
) -> np.ndarray:
    """Distance (m) from each sensor apex (S,) to the nearest point inside its beam wedge; inf if none.

    `circles` (C, 3) are discs (x, y, r), `segments` (G, 4) straight edges (ax, ay, bx, by); `circle_mask` (S, C)
    False hides a disc from a sensor (its own robot's body). The half-angle must be below 90 degrees. With
    `max_range` (S,), discs farther than it may be skipped (reported as inf).
    """
    s = len(ox)
    best = np.full(s, np.inf)
    ux, uy = np.cos(theta)[:, None], np.sin(theta)[:, None]  # axis
    vx, vy = -uy, ux  # left of the axis
    sh, ch = np.sin(half_angle)[:, None], np.cos(half_angle)[:, None]
    if len(circles):
        best = np.minimum(
            best, _cone_circles(ox, oy, ux, uy, sh, ch, half_angle, circles, circle_mask, max_range)
        )
    if len(segments):
        axr = segments[None, :, 0] - ox[:, None]
        ayr = segments[None, :, 1] - oy[:, None]
        ex = segments[None, :, 2] - segments[None, :, 0]
        ey = segments[None, :, 3] - segments[None, :, 1]
        a_x, a_y = axr * ux + ayr * uy, axr * vx + ayr * vy  # in the sensor's frame
        e_x, e_y = ex * ux + ey * uy, ex * vx + ey * vy
        lo = np.zeros(a_x.shape)
        hi = np.ones(a_x.shape)
        empty = np.zeros(a_x.shape, dtype=bool)
        for fa, fe in (
            (sh * a_x - ch * a_y, sh * e_x - ch * e_y),
            (sh * a_x + ch * a_y, sh * e_x + ch * e_y),
        ):
            # keep t with fa + t fe >= 0
            with np.errstate(divide="ignore", invalid="ignore"):
                t0 = -fa / fe
            lo = np.where(fe > 0, np.maximum(lo, t0), lo)
            hi = np.where(fe < 0, np.minimum(hi, t0), hi)
            empty |= (fe == 0) & (fa < 0)
        ok = ~empty & (lo <= hi)
        l2 = np.maximum(e_x * e_x + e_y * e_y, 1e-300)
        t = np.clip(-(a_x * e_x + a_y * e_y) / l2, lo, hi)
        d = np.where(ok, np.hypot(a_x + t * e_x, a_y + t * e_y), np.inf)
        best = np.minimum(best, d.min(axis=1))
    return best


def _cone_circles(ox, oy, ux, uy, sh, ch, half_angle, circles, circle_mask, max_range) -> np.ndarray:
    """The discs' part of `cone_ranges`: a cheap necessary test on every (sensor, disc) pair, then the exact
    nearest point in the wedge for the pairs that pass."""
    s = len(ox)
    cx = circles[None, :, 0] - ox[:, None]
    cy = circles[None, :, 1] - oy[:, None]
    r = circles[None, :, 2]
    along = cx * ux + cy * uy
    across = np.abs(cy * ux - cx * uy)
    # a point of the disc in the wedge needs |across| - r <= (along + r) tan(half)
    cand = (across - r) * ch <= (along + r) * sh
    if circle_mask is not None:
        cand &= circle_mask
    if max_range is not None:
        cand &= along - r <= max_range[:, None]
    rows, cols = np.nonzero(cand)
    best = np.full(s, np.inf)
    if not len(rows):
        return best
    px, py, pr = cx[rows, cols], cy[rows, cols], circles[cols, 2]
    pux, puy = ux[rows, 0], uy[rows, 0]
    psh, pch = sh[rows, 0], ch[rows, 0]
    p_along = px * pux + py * puy
    p_across = py * pux - px * puy
    c2 = px * px + py * py - pr * pr
    in_wedge = (p_along > 0) & (np.abs(p_across) * pch <= p_along * psh)
    edge = np.full(len(rows), np.inf)
    for sign in (1.0, -1.0):  # the wedge's two boundary rays: the axis turned by +-half
        dx = pux * pch - sign * puy * psh
        dy = puy * pch + sign * pux * psh
        b = px * dx + py * dy
        disc = b * b - c2
        with np.errstate(invalid="ignore"):
            t = b - np.sqrt(disc)
        edge = np.minimum(edge, np.where((disc >= 0) & (b > 0) & (t >= 0), t, np.inf))
    d = np.where(c2 <= 0, 0.0, np.where(in_wedge, np.sqrt(np.maximum(c2 + pr * pr, 0.0)) - pr, edge))
    np.minimum.at(best, rows, d)
    return best


def measured_ranges(
    true_m: np.ndarray,
    *,
    range_min_m: np.ndarray,
    range_max_m: np.ndarray,
    noise_m: np.ndarray,
    dropout: np.ndarray,
    normal: np.ndarray,
    uniform: np.ndarray,
) -> np.ndarray:
    """What each sensor reports (m, 0 = no echo) from its true range, given standard normal and uniform draws."""
    seen = np.isfinite(true_m) & (true_m <= range_max_m)
    noisy = np.clip(np.where(seen, true_m, 0.0) + noise_m * normal, range_min_m, range_max_m)
    return np.where(seen & (uniform >= dropout), noisy, 0.0)


def true_ranges(true_m: np.ndarray, range_min_m: np.ndarray, range_max_m: np.ndarray) -> np.ndarray:
    """The noise-free reading (m, 0 = no echo): what a perfect sensor would say."""
    seen = np.isfinite(true_m) & (true_m <= range_max_m)
    return np.where(seen, np.maximum(np.where(seen, true_m, 0.0), range_min_m), 0.0)


class MetalDetector:
    """Every robot's detector over every mine: state per (robot, mine) pass, false alarms per metre."""

    def __init__(
        self,
        mine_xy: np.ndarray,
        signature: np.ndarray,
        *,
        radius_m: np.ndarray,
        pd: np.ndarray,
        false_alarm_per_m: np.ndarray,
        false_alarm_level: np.ndarray,
    ):
        n, m = len(radius_m), len(mine_xy)
        self.mine_xy = mine_xy
        self.signature = signature
        self.radius_m = radius_m
        self.pd = pd
        self.false_alarm_per_m = false_alarm_per_m
        self.false_alarm_level = false_alarm_level
        self.under = np.zeros((n, m), dtype=bool)
        self.detected = np.zeros((n, m), dtype=bool)
        self.passes = 0  # passes started (for statistics)
        self.passes_detected = 0
        self.false_alarms = 0

    def update(
        self,
        h0: tuple[np.ndarray, np.ndarray],
        h1: tuple[np.ndarray, np.ndarray],
        path_m: np.ndarray,
        u_false_alarm: np.ndarray,
        draw_pd: Callable[[np.ndarray], np.ndarray],
    ) -> tuple[np.ndarray, np.ndarray]:
        """One tick: h moved from h0 to h1 along `path_m` metres. Returns (metal (n,), level (n,) 0..1).

        `u_false_alarm` (n,) are uniform draws; `draw_pd(rows)` returns one uniform per new pass, drawn from the
        generator of robot rows[k] (so one robot's luck never depends on another's).
        """
        n = len(self.radius_m)
        hit = np.zeros(n, dtype=bool)
        level = np.zeros(n)
        if len(self.mine_xy):
            d = points_to_chords(self.mine_xy[:, 0], self.mine_xy[:, 1], h0[0], h0[1], h1[0], h1[1])
            under = d <= self.radius_m[:, None]
            entering = under & ~self.under
            if entering.any():
                rows, cols = np.nonzero(entering)
                u = draw_pd(rows)
                ok = u < self.pd[rows]
                self.detected[rows, cols] = ok
                self.passes += len(rows)
                self.passes_detected += int(ok.sum())
            self.detected &= under
            self.under = under
            on = self.detected
            hit = on.any(axis=1)
            if hit.any():
                frac = np.clip(d / self.radius_m[:, None], 0.0, 1.0)
                lv = np.where(on, self.signature[None, :] * (1.0 - 0.5 * frac * frac), 0.0)
                level = lv.max(axis=1)
        false_alarm = u_false_alarm < self.false_alarm_per_m * path_m
        self.false_alarms += int((false_alarm & ~hit).sum())
        level = np.where(hit, level, np.where(false_alarm, self.false_alarm_level, 0.0))
        return hit | false_alarm, np.clip(level, 0.0, 1.0)
