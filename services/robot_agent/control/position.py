"""Position control of point h (SPEC section 3): [u, w] = J^-1 K he with the adaptive gain
K = kmax / (1 + k1 d), d = |he|, then wheel-limit scaling that keeps the curvature. Pure."""

from __future__ import annotations

import math
from dataclasses import dataclass

from shared.kinematics import RobotProfile, jacobian_inv_apply, limit_wheels, point_h


@dataclass(frozen=True)
class ControlOutput:
    """One command and its diagnostics: u (m/s), w (rad/s), the gain used, the error of point h (m)."""

    u_mps: float
    w_radps: float
    gain: float
    error_m: float
    error_xy: tuple[float, float]
    scaled: bool  # True when the wheel limit (or a speed cap) scaled u and w down


def position_step(
    pose: tuple[float, float, float],
    target_xy: tuple[float, float],
    profile: RobotProfile,
    *,
    kmax: float | None = None,
    k1: float | None = None,
) -> ControlOutput:
    """The command that drives point h of a robot at pose (x, y, phi) towards target_xy (metres).

    kmax (1/s) and k1 (1/m) default to the profile's pos_kmax and pos_k1; far away |K he| tends to kmax/k1.
    """
    kmax = profile.pos_kmax if kmax is None else kmax
    k1 = profile.pos_k1 if k1 is None else k1
    x, y, phi = pose
    a = profile.detector_offset_m
    hx, hy = point_h(x, y, phi, a)
    ex, ey = target_xy[0] - float(hx), target_xy[1] - float(hy)
    d = math.hypot(ex, ey)
    gain = kmax / (1.0 + k1 * d)
    u, w = jacobian_inv_apply(phi, a, gain * ex, gain * ey)
    ul, wl = limit_wheels(u, w, profile)
    return ControlOutput(ul, wl, gain, d, (ex, ey), (ul, wl) != (u, w))
