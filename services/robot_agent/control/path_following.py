"""Path following of point h (SPEC section 3): [u, w] = J^-1 (pd' + K he), K = path_gain (12) times I.

The desired point pd moves along the path at vmax (pd' = vmax [cos beta, sin beta], beta the direction of the
path where pd is) and stops at the last point, where pd' = 0 so the error goes to 0. pd advances one tick's
worth of arc length when point h has reached it (|he| <= reach_m) and waits otherwise, so a robot slowed by the
wheel limit in a sharp turn is waited for instead of left behind (while pd waits, pd' = 0: it is pd's
true derivative, and it keeps a waiting pd from pushing h away). Then a speed cap (the agent's mine-safe
speed) and wheel-limit scaling, both scaling u and w together so the curvature is kept. Pure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from services.robot_agent.control import _track
from shared.kinematics import RobotProfile, jacobian_inv_apply, limit_wheels, point_h


@dataclass(frozen=True)
class PathTrack:
    """A path (N, 2) metres with its cumulative arc length; build once per path, reuse every tick."""

    points: np.ndarray
    station_m: np.ndarray

    @classmethod
    def from_points(cls, path_m) -> PathTrack:
        p = np.asarray(path_m, dtype=float).reshape(-1, 2)
        if len(p) == 0:
            raise ValueError("a path needs at least one point")
        keep = np.ones(len(p), dtype=bool)
        keep[1:] = np.hypot(*np.diff(p, axis=0).T) > 1e-12
        p = p[keep]
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
        return cls(p, s)

    @property
    def length_m(self) -> float:
        return float(self.station_m[-1])

    @cached_property
    def segments(self) -> tuple[np.ndarray, ...]:
        """Per segment i (points i to i+1): start x, start y, dx, dy, length in station, direction beta, and
        cos and sin of beta; computed once, for `points_at` several times a tick."""
        p, st = self.points, self.station_m
        d = p[1:] - p[:-1]
        beta = np.arctan2(d[:, 1], d[:, 0])
        return (np.ascontiguousarray(p[:-1, 0]), np.ascontiguousarray(p[:-1, 1]), np.ascontiguousarray(d[:, 0]),
                np.ascontiguousarray(d[:, 1]), st[1:] - st[:-1], beta, np.cos(beta), np.sin(beta))

    def locate_many(self, stations: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`locate` for many stations at once (clamped to the path): x, y and the segment index as arrays
        (beta, cos and sin of beta are `segments[5:]` at that index). In numpy: the reference the compiled
        `points_at` is held to (tests/unit/test_control.py); the agent calls `points_at`."""
        s = np.asarray(stations, dtype=float).reshape(-1)
        if len(self.points) == 1:
            n = len(s)
            return np.full(n, self.points[0, 0]), np.full(n, self.points[0, 1]), np.zeros(n, dtype=np.intp)
        x0, y0, dx, dy, seg, _b, _c, _s = self.segments
        s = np.minimum(np.maximum(s, 0.0), self.station_m[-1])
        i = np.searchsorted(self.station_m, s, side="right") - 1
        np.minimum(i, len(x0) - 1, out=i)
        np.maximum(i, 0, out=i)
        t = (s - self.station_m[i]) / seg[i]
        return x0[i] + t * dx[i], y0[i] + t * dy[i], i

    @cached_property
    def _kernel(self) -> tuple[np.ndarray, ...]:
        """`station_m` and `segments` (but beta) as the compiled `locate` reads them (C-contiguous float64)."""
        x0, y0, dx, dy, seg, _b, c, s = self.segments
        return (np.ascontiguousarray(self.station_m, dtype=float), x0, y0, dx, dy, seg, c, s)

    def points_at(self, stations: np.ndarray, behind_m: float = 0.0) -> np.ndarray:
        """`locate_many`'s points as an (n, 2) array; with `behind_m`, the points that far behind them along
        the path (a body centre one detector offset behind h). Compiled (_track.c: the numpy code's operations,
        the same bits; several calls a tick on 10-40 stations, where numpy's per-call overhead was the cost)."""
        s = np.ascontiguousarray(stations, dtype=float).reshape(-1)
        out = np.empty((len(s), 2))
        if len(self.points) == 1:  # no direction: cos 0 = 1, sin 0 = 0
            out[:, 0] = self.points[0, 0] - behind_m
            out[:, 1] = self.points[0, 1]
            return out
        _track.locate(*self._kernel, s, float(behind_m), out)
        return out

    def locate(self, s_m: float) -> tuple[float, float, float, int]:
        """(x, y, beta, segment index) of the point at arc length s_m (clamped to the path)."""
        p, st = self.points, self.station_m
        if len(p) == 1:
            return float(p[0, 0]), float(p[0, 1]), 0.0, 0
        s = min(max(s_m, 0.0), self.length_m)
        i = int(min(np.searchsorted(st, s, side="right") - 1, len(p) - 2))
        t = (s - st[i]) / (st[i + 1] - st[i])
        d = p[i + 1] - p[i]
        return float(p[i, 0] + t * d[0]), float(p[i, 1] + t * d[1]), math.atan2(d[1], d[0]), i


@dataclass(frozen=True)
class PathCommand:
    """One command, the progress to pass back next tick, and diagnostics."""

    u_mps: float
    w_radps: float
    progress_m: float  # arc length of pd for the next tick
    index: int  # the path segment pd was on
    gain: float
    error_m: float  # |he| = |pd - h|
    error_xy: tuple[float, float]
    at_end: bool  # pd is the last point
    done: bool  # at the last point and |he| <= tolerance_m
    scaled: bool  # a speed cap or the wheel limit scaled u and w down


def path_step(
    pose: tuple[float, float, float],
    track: PathTrack | np.ndarray,
    progress_m: float,
    profile: RobotProfile,
    *,
    gain: float | None = None,
    vmax_mps: float | None = None,
    max_speed_mps: float | None = None,
    reach_m: float | None = None,
    tolerance_m: float = 0.005,
) -> PathCommand:
    """The command that makes point h of a robot at pose (x, y, phi) follow `track` (a PathTrack or (N, 2)).

    progress_m: arc length of the desired point (start at 0, then pass back the returned one).
    gain (1/s) and vmax_mps default to the profile's path_gain and path_vmax_mps; max_speed_mps caps the
    speed of point h and the feed-forward (e.g. to the mine-safe sweep speed); reach_m (default three ticks at
    vmax) is how close h must be for pd to move on.
    """
    tr = track if isinstance(track, PathTrack) else PathTrack.from_points(track)
    k = profile.path_gain if gain is None else gain
    vmax = profile.path_vmax_mps if vmax_mps is None else vmax_mps
    if max_speed_mps is not None:
        vmax = min(vmax, max_speed_mps)
    ts = profile.control_period_s
    # pd waits for h only when h is well behind (three ticks at vmax): a one-tick reach stops pd at every small
    # lag of the motors, and that stop-and-go rocks the heading (the lanes wobbled 8 mm rms, 18 mm at worst,
    # against 2.5 and 12 with three ticks, and took 40 % longer)
    reach = 3.0 * vmax * ts if reach_m is None else reach_m
    x, y, phi = pose
    a = profile.detector_offset_m
    hx, hy = (float(v) for v in point_h(x, y, phi, a))
    s = min(max(float(progress_m), 0.0), tr.length_m)
    px, py, beta, i = tr.locate(s)
    ex, ey = px - hx, py - hy
    err = math.hypot(ex, ey)
    at_end = s >= tr.length_m
    moving = not at_end and err <= reach  # pd moves on this tick; otherwise it waits and pd' = 0
    if not moving:
        fx = fy = 0.0
    else:
        fx, fy = vmax * math.cos(beta), vmax * math.sin(beta)
    vx, vy = fx + k * ex, fy + k * ey
    scaled = False
    if max_speed_mps is not None:
        speed = math.hypot(vx, vy)
        if speed > max_speed_mps > 0:
            vx, vy = vx * max_speed_mps / speed, vy * max_speed_mps / speed
            scaled = True
    u, w = jacobian_inv_apply(phi, a, vx, vy)
    ul, wl = limit_wheels(u, w, profile)
    next_s = min(s + vmax * ts, tr.length_m) if moving else s
    return PathCommand(
        u_mps=ul,
        w_radps=wl,
        progress_m=next_s,
        index=i,
        gain=k,
        error_m=err,
        error_xy=(ex, ey),
        at_end=at_end,
        done=at_end and err <= tolerance_m,
        scaled=scaled or (ul, wl) != (u, w),
    )
