"""Odometry from measured wheel speeds (SPEC section 3), with an uncertainty that grows with distance."""

from __future__ import annotations

import math
from dataclasses import dataclass

from shared.kinematics import RobotProfile, point_h, uw_from_wheels, wrap_angle


@dataclass
class Odometry:
    """Dead-reckoned pose of the axle midpoint; `sigma_m` is how far it is trusted (1 sigma, metres)."""

    x: float
    y: float
    phi: float
    profile: RobotProfile
    distance_m: float = 0.0
    sigma_m: float = 0.0
    u_mps: float = 0.0
    w_radps: float = 0.0

    def update(self, wheel_l_radps: float, wheel_r_radps: float, dt_s: float) -> None:
        """Integrate one tick of measured wheel speeds (the tick's means, from the encoders' counts): SPEC 3's
        forward Euler (the whole move along the tick's end heading), or with `profile.odometry_arcs` the arc
        they drive (the chord at the mid heading, sinc(w dt / 2) of the arc long). Euler is exact only driving
        straight or turning on the spot: with the heading swinging 0.35 rad a tick as the body creeps on
        (`weave_period_s`) it drifted 2.9-3.7 cm in 36 m of travel, arcs 0.4-1.6 cm (docs/architecture.md)."""
        u, w = uw_from_wheels(wheel_r_radps, wheel_l_radps, self.profile)
        self.u_mps, self.w_radps = u, w
        if self.profile.odometry_arcs:
            half = 0.5 * dt_s * w
            ds = dt_s * u * (math.sin(half) / half if abs(half) > 1e-9 else 1.0)
            mid = self.phi + half
            self.x += ds * math.cos(mid)
            self.y += ds * math.sin(mid)
            self.phi = float(wrap_angle(self.phi + dt_s * w))
        else:
            self.phi = float(wrap_angle(self.phi + dt_s * w))
            self.x += dt_s * u * math.cos(self.phi)
            self.y += dt_s * u * math.sin(self.phi)
        ds = abs(u) * dt_s + abs(w) * dt_s * self.profile.wheel_separation_m / 2
        self.distance_m += ds
        self.sigma_m = self.profile.odometry_drift_per_m * self.distance_m

    def update_turned(self, turn_l_rad: float, turn_r_rad: float) -> None:
        """Integrate what the wheels turned over a stretch of ticks that did not come (their telemetry lost
        on the link): one arc from the encoders' counts, so the pose follows the robot across the gap (its
        watchdog stops it within 0.3 s, but a turn on the spot turns 0.6 rad meanwhile)."""
        ds, dth = uw_from_wheels(turn_r_rad, turn_l_rad, self.profile)
        mid = self.phi + dth / 2.0
        self.x += ds * math.cos(mid)
        self.y += ds * math.sin(mid)
        self.phi = float(wrap_angle(self.phi + dth))
        self.distance_m += abs(ds) + abs(dth) * self.profile.wheel_separation_m / 2
        self.sigma_m = self.profile.odometry_drift_per_m * self.distance_m

    @property
    def h(self) -> tuple[float, float]:
        hx, hy = point_h(self.x, self.y, self.phi, self.profile.detector_offset_m)
        return float(hx), float(hy)
