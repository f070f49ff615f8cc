"""Position control and path following in closed loop with the unicycle model of SPEC section 3."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.robot_agent.control import PathTrack, path_step, position_step
from services.robot_agent.planning.smoothing import smooth_path
from shared.grid import OccupancyGrid
from shared.kinematics import RobotProfile, point_h, unicycle_step, wheels_from_uw

PROFILE = RobotProfile()
TS = PROFILE.control_period_s
WHEEL_LIMIT = PROFILE.max_wheel_speed_radps * (1 + 1e-12)


def peak_wheel(u: float, w: float) -> float:
    wr, wl = wheels_from_uw(u, w, PROFILE)
    return max(abs(wr), abs(wl))


@pytest.mark.parametrize("target", [(0.0, 2.4), (2.0, 2.0), (-1.0, 2.5)])
def test_position_control_converges_within_the_wheel_limit(target):
    x = y = phi = 0.0
    errors = []
    for _ in range(400):
        c = position_step((x, y, phi), target, PROFILE)
        assert peak_wheel(c.u_mps, c.w_radps) <= WHEEL_LIMIT
        assert math.isclose(c.gain, PROFILE.pos_kmax / (1 + PROFILE.pos_k1 * c.error_m))
        errors.append(c.error_m)
        x, y, phi = unicycle_step(x, y, phi, c.u_mps, c.w_radps, TS)
    hx, hy = point_h(x, y, phi, PROFILE.detector_offset_m)
    assert math.hypot(target[0] - hx, target[1] - hy) < 0.005
    # V = |he|^2 / 2 never grows by more than a discretisation ripple, and the speed is bounded by kmax/k1
    assert max(np.diff(errors)) < 1e-3
    assert all(
        c <= PROFILE.pos_kmax / PROFILE.pos_k1 + 1e-9
        for c in [position_step((0, 0, 0), target, PROFILE).gain * errors[0]]
    )


def test_position_control_scales_at_the_wheel_limit_keeping_curvature():
    fast = RobotProfile(pos_kmax=200.0, pos_k1=0.0)
    c = position_step((0.0, 0.0, 0.0), (1.0, 1.0), fast)
    assert c.scaled and math.isclose(peak_wheel(c.u_mps, c.w_radps), PROFILE.max_wheel_speed_radps)
    raw_u, raw_w = 200.0 * (1.0 - 0.07), 200.0 * 1.0 / 0.07  # J^-1 K he at phi = 0
    assert math.isclose(c.u_mps / c.w_radps, raw_u / raw_w)


def follow(path: np.ndarray, max_speed=None, steps=2000):
    """Closed loop from h at the path's start (robot heading along it); returns the trajectory of h."""
    track = PathTrack.from_points(path)
    d = path[1] - path[0]
    phi = math.atan2(d[1], d[0])
    a = PROFILE.detector_offset_m
    x, y = path[0, 0] - a * math.cos(phi), path[0, 1] - a * math.sin(phi)
    progress = 0.0
    hs, speeds = [], []
    for _ in range(steps):
        c = path_step((x, y, phi), track, progress, PROFILE, max_speed_mps=max_speed)
        assert peak_wheel(c.u_mps, c.w_radps) <= WHEEL_LIMIT
        progress = c.progress_m
        x, y, phi = unicycle_step(x, y, phi, c.u_mps, c.w_radps, TS)
        h = point_h(x, y, phi, a)
        hs.append(h)
        speeds.append(abs(c.u_mps))
        if c.done:
            break
    return np.array(hs), c, np.array(speeds)


def cross_track(hs: np.ndarray, path: np.ndarray) -> float:
    a, b = path[:-1], path[1:]
    ab = b - a
    l2 = (ab**2).sum(axis=1)
    t = np.clip(((hs[:, None, :] - a) * ab).sum(axis=2) / l2, 0.0, 1.0)
    proj = a + t[..., None] * ab
    return float(np.hypot(*(hs[:, None, :] - proj).transpose(2, 0, 1)).min(axis=1).max())


def dense(poly: np.ndarray, step: float = 0.01) -> np.ndarray:
    seg = np.hypot(*np.diff(poly, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    q = np.append(np.arange(0.0, s[-1], step), s[-1])
    return np.column_stack([np.interp(q, s, poly[:, 0]), np.interp(q, s, poly[:, 1])])


S_PATH = np.column_stack([np.linspace(0, 1.2, 241), 0.3 * np.sin(np.linspace(0, 2 * np.pi, 241))])
RIGHT_ANGLE = dense(np.array([[0.0, 0.0], [0.8, 0.0], [0.8, 0.8], [0.0, 0.8]]))


# Cross-track bounds measured (this model, ts = 0.1 s, K = 12, vmax = 0.2 m/s, points 1 cm apart): S path
# 3.6 mm, raw right angles 2.8 mm, the same right angles B-spline smoothed 5.2 mm (measured against the smooth
# path), raw right angles capped at the mine-safe speed 8.7 mm. Asserted with a margin.
@pytest.mark.parametrize(
    ("name", "path", "bound_m"),
    [("s", S_PATH, 0.005), ("right-angle", RIGHT_ANGLE, 0.005)],
)
def test_path_following_cross_track_error_is_bounded_and_the_end_is_reached(name, path, bound_m):
    hs, last, speeds = follow(path)
    assert last.done and last.error_m < 0.005
    assert math.hypot(*(hs[-1] - path[-1])) < 0.005
    assert cross_track(hs, path) < bound_m, name
    assert speeds.max() <= PROFILE.path_vmax_mps * 1.5


def test_smoothed_right_angles_are_followed_closer_and_speed_cap_holds():
    grid = OccupancyGrid((-0.2, -0.2), 0.01, np.zeros((120, 120), dtype=bool), 0.0)
    sm = smooth_path(grid, np.array([[0.0, 0.0], [0.8, 0.0], [0.8, 0.8], [0.0, 0.8]]))
    hs, last, _ = follow(sm.path_m)
    assert last.done and cross_track(hs, sm.path_m) < 0.008
    cap = PROFILE.safe_sweep_speed_mps()
    hs, last, speeds = follow(RIGHT_ANGLE, max_speed=cap, steps=4000)
    assert last.done and speeds.max() <= cap + 1e-12 and last.error_m < 0.005
    assert cross_track(hs, RIGHT_ANGLE) < 0.012
    step_speed = np.hypot(*np.diff(hs, axis=0).T) / TS
    assert step_speed.max() <= cap * 1.05  # h moves no faster than the cap (Euler discretisation aside)


def test_locate_many_is_locate_at_every_station():
    """PathTrack.locate_many (the agent's look along its path, several times a tick) gives locate's point and
    segment at every station, clamped at both ends, on a random polyline and on a single point."""
    rng = np.random.default_rng(7)
    track = PathTrack.from_points(np.cumsum(rng.normal(0.0, 0.1, (30, 2)), axis=0))
    stations = np.concatenate([rng.uniform(-0.5, track.length_m + 0.5, 500), track.station_m, [0.0, track.length_m]])
    x, y, i = track.locate_many(stations)
    for s, xs, ys, seg in zip(stations, x, y, i, strict=True):
        px, py, beta, k = track.locate(float(s))
        assert (xs, ys, seg) == (px, py, k)
        assert track.segments[5][seg] == beta
    one = PathTrack.from_points([[0.3, 0.4]])
    x, y, i = one.locate_many(np.array([-1.0, 0.0, 2.0]))
    assert list(x) == [0.3] * 3 and list(y) == [0.4] * 3 and list(i) == [0] * 3


@pytest.mark.parametrize("seed", range(20))
def test_points_at_is_locate_many_to_the_bit(seed):
    """PathTrack.points_at (compiled, _track.c): locate_many's points, and one offset behind them along the
    segment's direction (the agent's body centres), the same bits; stations beyond both ends, on the points,
    not a number; paths of two points, of many, of one."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 40))
    track = PathTrack.from_points(np.cumsum(rng.normal(0.0, 0.1, (n, 2)), axis=0))
    stations = np.concatenate([rng.uniform(-0.5, track.length_m + 0.5, 300), track.station_m,
                               [0.0, track.length_m, np.nan, -np.inf, np.inf]])
    x, y, i = track.locate_many(stations)
    got = track.points_at(stations)
    assert np.array_equal(got[:, 0], x, equal_nan=True) and np.array_equal(got[:, 1], y, equal_nan=True)
    a = float(rng.uniform(0.0, 0.1))
    cos_b, sin_b = track.segments[6:]
    behind = track.points_at(stations, a)
    assert np.array_equal(behind[:, 0], x - a * cos_b[i], equal_nan=True)
    assert np.array_equal(behind[:, 1], y - a * sin_b[i], equal_nan=True)
    one = PathTrack.from_points([[0.3, 0.4]])
    assert one.points_at(np.array([-1.0, 2.0]), 0.07).tolist() == [[0.3 - 0.07, 0.4]] * 2
