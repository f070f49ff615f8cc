"""Robot profiles and the kinematics of SPEC sections 1-3: point h, J(phi), wheels <-> (u, w).

Pure functions on floats or numpy arrays; every number comes from a `RobotProfile`.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields, replace
from importlib import resources
from typing import Any

import numpy as np


@dataclass(frozen=True)
class RobotProfile:
    """Every physical parameter of one kind of robot, SI units (defaults: the thesis robot)."""

    name: str = "thesis-robot"
    wheel_radius_m: float = 0.016
    wheel_separation_m: float = 0.084
    detector_offset_m: float = 0.07  # a: point h ahead of the axle midpoint
    max_wheel_speed_radps: float = 43.0
    pwm_max: int = 255
    pwm_dead_zone: int = 10  # |PWM| below this does not turn the motor (about 4 %)
    encoder_counts_per_rev: int = 1206
    body_radius_m: float = 0.06
    detector_radius_m: float = 0.025
    detector_pd: float = 0.9
    detector_false_alarm_per_m: float = 0.05
    range_min_m: float = 0.02
    range_max_m: float = 4.0
    range_cone_rad: float = math.radians(15.0)
    range_mount_angles_rad: tuple[float, ...] = (0.0, math.pi / 2, math.pi, -math.pi / 2)
    range_noise_m: float = 0.003
    range_dropout: float = 0.02
    control_period_s: float = 0.1
    # motor: normalized FOPDT G(s) = K e^(-L s) / (1 + T s)
    motor_gain: float = 1.6116
    motor_dead_time_s: float = 0.0837
    motor_time_constant_s: float = 0.0453
    # wheel PID, standard form, normalized units (% of max speed in, % of PWM out)
    pid_kc: float = 0.31
    pid_ti_s: float = 0.09
    pid_td_s: float = 0.02
    wheel_slip: float = 0.0  # fraction of wheel speed lost to slip (random, per wheel)
    odometry_drift_per_m: float = 0.002  # odometry position uncertainty (1 sigma) per metre travelled
    link_timeout_s: float = 0.5  # agent: no telemetry for this long = link lost, robot stopped
    # agent behaviour
    plan_margin_m: float = 0.02  # planners inflate obstacles by body_radius_m + this (lanes keep 0.022)
    border_margin_m: float = 0.01  # and the field border by body_radius_m + this
    safety_margin_m: float = 0.008  # the safety filter stops the body this near an obstacle (grid raster: < 1 cell)
    safety_slack_m: float = 0.006  # and this much more at most for the odometry's drift (twice its sigma), below
    # plan_margin_m less the margin, or planned paths stall. Weaving (the default) odometry drifts up to 1.6 cm
    # where straight lanes drift 0.5: with 4 mm, 2 of 12 missions on the thesis arena backed or crept a body
    # 0.8-1.2 cm out onto a known obstacle's corner; with 6 mm none of 18 did; 8 mm boxed a robot in on one
    # (1655 s against 700-820 s). thesis-robot-straight keeps 4 mm
    keepout_radius_m: float = 0.035  # a detected mine blocks a disc this big (plus the body inflation): how far a
    # single pass can misplace it (a footprint radius across the track, more along it after a stop) + 1 cm
    confirm_margin_m: float = 0.005  # a look's half pass stops the body's front this short of the mine's nearest
    look_coast_m: float = 0.005  # and allows for this much coasting after the stop (ramp-down floor x stopping)
    own_look: bool = True  # a robot that finds a mine on a sweep backs off and passes over it again at once
    own_look_passes: int = 3  # up to this many passes after the first, until one sees the metal again (three
    # that see nothing bring a false alarm under the map's reject_p; two left it at 0.51-0.56)
    obstacle_report_range_m: float = 0.2  # range readings nearer than this become obstacles in the agent's map
    # (an echo may come from anywhere in the cone: the on-axis estimate is off by up to range * sin(cone / 2))
    obstacle_sample_radius_m: float = 0.015  # each such reading blocks a disc this big
    robot_clearance_m: float = 0.3  # another robot nearer than this, ahead, triggers right-of-way
    package_spacing_m: float = 0.3  # the coordinator keeps a robot's next package this far from others' work
    park_clearance_m: float = 0.35  # an idle robot parks this far from the work left and the other robots
    silent_robot_s: float = 2.0  # another robot's pose this old: planned round where it stops (coasted)
    stuck_timeout_s: float = 20.0  # a leg that has not moved the robot for this long is given up
    retreat_max_m: float = 0.12  # how far a robot giving way reverses out of the way of one with right of way
    align_threshold_rad: float = 1.75  # a leg starting further than this from the heading begins with a turn
    battery_full_v: float = 12.6
    battery_empty_v: float = 9.9
    battery_capacity_ah: float = 2.2
    # simulator (services/sim): what the firmware and the world do between two control ticks
    pid_period_s: float = 0.01  # wheel PID sample time, divides control_period_s (see services/sim/physics.py)
    sim_substeps: int = 10  # motor and body integration steps per control period
    command_watchdog_s: float = 0.3  # the firmware's watchdog (firmware/src/config.h): no command for this long stops the motors
    battery_idle_current_a: float = 0.25  # controller, sensors and radio
    motor_current_a: float = 1.0  # one motor's current at full PWM
    battery_resistance_ohm: float = 0.1  # internal resistance: the voltage sags under load
    wheel_width_m: float = 0.008  # tyre width: a mine within half of it of a wheel's contact point is run over
    contact_release_m: float = 0.005  # clearance that ends a contact event (hysteresis against re-counting)
    detector_false_alarm_level: float = 0.5  # metal_level of a false alarm (0..1)
    # position control (SPEC 3)
    pos_kmax: float = 2.0
    pos_k1: float = 10.0
    # path following (SPEC 3)
    path_gain: float = 12.0
    path_vmax_mps: float = 0.2
    turn_rate_radps: float = 4.0  # fastest turn on the spot (the body stays put; point h sweeps at a*w)
    # the sweep (a sweep mission's; navigate and explore drive as the thesis did): the default weaves, below;
    # `thesis-robot-straight` sets the three settings of the weave off and sweeps straight lanes.
    # The body over swept ground only: before the body would move onto ground the detector has not passed over,
    # the robot stops and swings h over it, turning on the spot this far each side of its heading (0: off; the
    # thesis robot's 12 cm body then runs over the 3.5 cm beside its 5 cm footprint on every lane)
    swing_rad: float = 0.8727
    swing_step_m: float = 0.035  # the advance between two swings the lane spacing is made for (lane_swath_m)
    # with a swing, along a lane: weave instead of stopping to swing (0: off): the heading swings swing_rad each
    # side of the lane in a sine of this period while the body creeps on, at most weave_speed_mps and only as
    # far as the ground the footprint has passed over lets it stop (services/robot_agent/agent.py `_weave`).
    # The creep's coast after a detection (speed x stopping time: 5.8 mm) is what a mine a pass missed and a
    # later pass found at the body's rim is left: at 4 cm/s (9.2 mm) one trial field ran over one so
    weave_period_s: float = 1.6
    weave_speed_mps: float = 0.025
    # odometry integrates each tick's move as the arc the wheels drive, not SPEC 3's forward Euler (on with the
    # weave, whose heading swings 0.35 rad a tick while it moves; services/robot_agent/odometry.py)
    odometry_arcs: bool = True
    # a robot boxed in or in a pocket gets out no nearer a known mine than the body radius and the keep-out (or
    # than it stands), planned round them, or stays put; off: back along its trail, which a mine found since may
    # lie under (services/robot_agent/agent.py `_retrace`)
    way_out_clear_of_mines: bool = True
    # a sweep's transits are planned round discs behind every near echo, the unseen rest of the object whose rim
    # the cone saw (services/robot_agent/agent.py `_transit_grid`): with the region allocation, no collision and
    # no run over a detected mine on the ten trial fields (5 collisions and 1 such run-over without it, README)
    transit_caution: bool = True

    @property
    def max_wheel_linear_mps(self) -> float:
        """Ground speed of one wheel at full motor speed (0.688 m/s by default)."""
        return self.max_wheel_speed_radps * self.wheel_radius_m

    @property
    def detector_lead_m(self) -> float:
        """How far the detector footprint's leading edge is ahead of the body's (SPEC 5)."""
        return self.detector_offset_m + self.detector_radius_m - self.body_radius_m

    @property
    def stopping_time_s(self) -> float:
        """Time from a detection to a stopped robot: one tick, the dead time and the time constant."""
        return self.control_period_s + self.motor_dead_time_s + self.motor_time_constant_s

    @property
    def coast_time_s(self) -> float:
        """How long a robot whose agent died goes on under its last command: until the firmware's watchdog
        trips (half a tick after the last pose, on average), then its stopping time at half speed on average.
        Its last pose plus its velocity times this is where its body stands."""
        return self.command_watchdog_s + 0.5 * self.control_period_s + 0.5 * self.stopping_time_s

    def coasted(self, x: float, y: float, vx: float, vy: float) -> tuple[float, float]:
        """Where a robot last seen at (x, y) moving at (vx, vy) stops once its commands end (the speed capped
        at the safe sweep speed, which no agent exceeds: two poses close together in time give a wild estimate)."""
        v = math.hypot(vx, vy)
        top = self.safe_sweep_speed_mps()
        k = self.coast_time_s * (min(1.0, top / v) if v > 0.0 else 0.0)
        return x + vx * k, y + vy * k

    @property
    def robot_plan_gap_m(self) -> float:
        """How far a planned centre keeps from another robot's: the safety filter's robot distance (2 body
        radii + 0.03) and a little more. A disc standing for a robot is this minus the planner's inflation."""
        return 2 * self.body_radius_m + 0.04

    @property
    def swath_m(self) -> float:
        return 2.0 * self.detector_radius_m

    @property
    def lane_swath_m(self) -> float:
        """The width a lane sweeps whole, lanes being this less the overlap apart: the footprint's, or with a
        swing (`swing_rad`) the band h covers swinging a*sin(swing) to each side at stations `swing_step_m`
        apart (the footprint's chord at the band's edge must be as long as a step). 14.3 cm for the thesis
        robot swinging 50 degrees."""
        if self.swing_rad <= 0.0:
            return self.swath_m
        r, half = self.detector_radius_m, self.swing_step_m / 2.0
        chord = math.sqrt(max(r * r - half * half, 0.0))
        return max(self.swath_m, 2.0 * (self.detector_offset_m * math.sin(self.swing_rad) + chord))

    def lead_at_m(self, lateral_m: float = 0.0) -> float:
        """How far ahead of the body a mine `lateral_m` off the detector's track is when it enters the footprint
        (SPEC 5's a + r - R on the track; less off it: the footprint's edge is nearer the axle, the body's
        wider part nearer the mine). 1.55 cm at the footprint's rim with the thesis robot."""
        y = min(abs(lateral_m), self.detector_radius_m)
        r, big = self.detector_radius_m, self.body_radius_m
        return self.detector_offset_m + math.sqrt(r * r - y * y) - math.sqrt(max(big * big - y * y, 0.0))

    def safe_sweep_speed_mps(self, margin: float = 0.8, lateral_m: float = 0.0) -> float:
        """Fastest speed at which the robot stops before its body reaches a just-detected point.

        The detector leads the body by `detector_lead_m` (for a point on its track; `lead_at_m(lateral_m)` for
        one off it); stopping takes `stopping_time_s`. A margin < 1 keeps some of that lead in reserve. Never
        more than the path controller's vmax.
        """
        lead = self.lead_at_m(lateral_m)
        if lead <= 0:
            return 0.0
        return min(self.path_vmax_mps, margin * lead / self.stopping_time_s)


_PROFILE_FIELDS = {f.name: f for f in fields(RobotProfile)}


def load_profile(name: str, overrides: dict[str, Any] | None = None) -> RobotProfile:
    """The named profile shipped in shared/profiles, with optional overrides (unknown keys refused)."""
    base = RobotProfile()
    if name != base.name:
        path = resources.files("shared").joinpath("profiles", f"{name}.toml")
        if not path.is_file():
            known = sorted(
                p.name.removesuffix(".toml")
                for p in resources.files("shared").joinpath("profiles").iterdir()
                if p.name.endswith(".toml")
            )
            raise KeyError(f"unknown robot profile {name!r}; known: {', '.join(known)}")
        data = tomllib.loads(path.read_text())
        base = _apply(base, data, f"profile {name}")
    if overrides:
        base = _apply(base, overrides, "profile overrides")
    return base


def _apply(profile: RobotProfile, data: dict[str, Any], where: str) -> RobotProfile:
    clean: dict[str, Any] = {}
    for key, value in data.items():
        if key not in _PROFILE_FIELDS:
            raise KeyError(f"{where}: unknown key {key!r}")
        current = getattr(profile, key)
        if isinstance(current, tuple):
            value = tuple(float(v) for v in value)
        elif isinstance(current, (bool, str)):
            value = type(current)(value)
        elif isinstance(current, int):
            if not isinstance(value, int):
                raise TypeError(f"{where}: key {key!r} expects an integer, got {value!r}")
        elif isinstance(current, float):
            if not isinstance(value, int | float) or isinstance(value, bool):
                raise TypeError(f"{where}: key {key!r} expects a number, got {value!r}")
            value = float(value)
        clean[key] = value
    return replace(profile, **clean)


def pose_velocity(x0: float, y0: float, s0: float, x1: float, y1: float, s1: float) -> tuple[float, float] | None:
    """Another robot's velocity from two of its poses (stamps s0 < s1), or None if they are too far apart in
    time (over 0.5 s: a gap in its reports, not its motion) or out of order."""
    dt = s1 - s0
    if not 0.0 < dt <= 0.5:
        return None
    return (x1 - x0) / dt, (y1 - y0) / dt

def point_h(x, y, phi, a: float):
    """Point h, `a` metres ahead of the axle midpoint on the heading."""
    return x + a * np.cos(phi), y + a * np.sin(phi)


def jacobian(phi: float, a: float) -> np.ndarray:
    """J(phi) with [hx', hy'] = J [u, w]."""
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -a * s], [s, a * c]])


def jacobian_inv_apply(phi: float, a: float, vx: float, vy: float) -> tuple[float, float]:
    """[u, w] = J(phi)^-1 [vx, vy], in closed form (det J = a)."""
    c, s = math.cos(phi), math.sin(phi)
    u = c * vx + s * vy
    w = (-s * vx + c * vy) / a
    return u, w


def wheels_from_uw(u, w, profile: RobotProfile):
    """(wR, wL) in rad/s from linear u (m/s) and angular w (rad/s)."""
    half = profile.wheel_separation_m * w / 2.0
    return (u + half) / profile.wheel_radius_m, (u - half) / profile.wheel_radius_m


def uw_from_wheels(w_right, w_left, profile: RobotProfile):
    """(u, w) from wheel speeds in rad/s."""
    r = profile.wheel_radius_m
    return r * (w_right + w_left) / 2.0, r * (w_right - w_left) / profile.wheel_separation_m


def limit_wheels(u: float, w: float, profile: RobotProfile) -> tuple[float, float]:
    """Scale u and w together so neither wheel exceeds its limit; the path's curvature u/w is kept."""
    wr, wl = wheels_from_uw(u, w, profile)
    peak = max(abs(wr), abs(wl))
    lim = profile.max_wheel_speed_radps
    if peak <= lim or peak == 0.0:
        return u, w
    k = lim / peak
    return u * k, w * k


def unicycle_step(x, y, phi, u, w, dt: float):
    """Forward Euler of SPEC 3: phi first, then x, y with the new heading."""
    phi = phi + dt * w
    x = x + dt * u * np.cos(phi)
    y = y + dt * u * np.sin(phi)
    return x, y, phi


def wrap_angle(a):
    """Angle wrapped to [-pi, pi)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi
