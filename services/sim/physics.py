"""Robot physics of SPEC sections 1 and 2, vectorised across robots: wheel PID, FOPDT motors, encoders, body.

Arrays have shape (n_robots,) or (n_robots, 2) with column 0 the left wheel and column 1 the right one. The
motor is G(s) = K e^(-L s) / (1 + T s) in normalized units (input % of full PWM, output % of the top wheel
speed). It is integrated exactly on each sub-step: the PWM is piecewise constant on sub-steps, the dead time is
a delay line of sub-steps plus the fraction of a sub-step left over, and the lag's step response and its
integral (the wheel's angle) are closed-form, so the sub-step only sets how finely the body and contacts are
resolved, never the motor's accuracy.

Why the wheel PID samples every `pid_period_s` (10 ms by default) and not at the 100 ms control period of SPEC
section 2: with Kc 0.31, Ti 0.09 s, Td 0.02 s against this plant, the SPEC's discrete PID sampled at 0.1 s,
measuring speed from the encoder counts of the last period, overshoots a 50 % set-point step to about 75 % and
rings for a second (tests/unit/test_sim_physics.py shows it); the gains are a continuous-time Lambda design
(lambda = 3 tau) and behave as designed, without overshoot, only when sampled well below the plant's time
constant. The firmware's inner loop can run at 10 ms while telemetry and commands stay at 100 ms.

The PWM dead zone: a set-point needing less than `pwm_dead_zone` PWM in steady state (below about 12.6 % of
top speed by default) cannot be held; the wheel limit-cycles about it, right on average, as a real one does.

Wheel slip (profile `wheel_slip`): each tick each wheel loses a fraction, uniform in [0, 2 wheel_slip], of its
turn to the ground; the encoders count the wheel's full turn, so odometry drifts.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from services.sim import _drive
from shared.kinematics import RobotProfile

PERCENT = 100.0  # normalized units: speeds and PWM in percent of their full scale


def _col(values: Sequence[float], dtype=float) -> np.ndarray:
    return np.asarray(values, dtype=dtype)


@dataclass(frozen=True)
class DriveParams:
    """Per-robot physical parameters as arrays of shape (n,), from the robots' profiles."""

    substep_s: float
    substeps: int
    wheel_radius_m: np.ndarray
    wheel_separation_m: np.ndarray
    max_wheel_speed_radps: np.ndarray
    pwm_max: np.ndarray
    pwm_dead_zone: np.ndarray
    counts_per_rev: np.ndarray
    motor_gain: np.ndarray
    motor_time_constant_s: np.ndarray
    delay_substeps: np.ndarray  # whole sub-steps of dead time (int)
    delay_rest_s: np.ndarray  # the dead time's remainder, 0 <= rest < substep_s
    pid_kc: np.ndarray
    pid_ti_s: np.ndarray
    pid_td_s: np.ndarray
    pid_period_s: np.ndarray
    pid_every: np.ndarray  # the PID runs on sub-steps j with j % pid_every == 0 (int)
    wheel_slip: np.ndarray
    battery_full_v: np.ndarray
    battery_empty_v: np.ndarray
    battery_capacity_ah: np.ndarray
    battery_idle_current_a: np.ndarray
    motor_current_a: np.ndarray
    battery_resistance_ohm: np.ndarray

    @classmethod
    def from_profiles(cls, profiles: Sequence[RobotProfile]) -> DriveParams:
        """Stack the profiles; every robot must share the control period and the number of sub-steps."""
        ts = profiles[0].control_period_s
        substeps = profiles[0].sim_substeps
        for p in profiles:
            if p.control_period_s != ts or p.sim_substeps != substeps:
                raise ValueError(
                    f"profile {p.name}: every robot of one simulation needs the same control_period_s and "
                    f"sim_substeps ({ts}, {substeps}), got ({p.control_period_s}, {p.sim_substeps})"
                )
        if substeps < 1:
            raise ValueError(f"sim_substeps must be >= 1, got {substeps}")
        dt = ts / substeps
        every = []
        for p in profiles:
            k = p.pid_period_s / dt
            if p.pid_period_s <= 0 or abs(k - round(k)) > 1e-9 or round(k) < 1 or substeps % round(k):
                raise ValueError(
                    f"profile {p.name}: pid_period_s {p.pid_period_s} must be a whole number of sub-steps "
                    f"({dt} s) dividing the control period {ts} s"
                )
            every.append(round(k))
        delays = _col([p.motor_dead_time_s for p in profiles])
        q = np.floor(delays / dt + 1e-12).astype(np.int64)
        rest = np.clip(delays - q * dt, 0.0, dt)
        return cls(
            substep_s=dt,
            substeps=substeps,
            wheel_radius_m=_col([p.wheel_radius_m for p in profiles]),
            wheel_separation_m=_col([p.wheel_separation_m for p in profiles]),
            max_wheel_speed_radps=_col([p.max_wheel_speed_radps for p in profiles]),
            pwm_max=_col([p.pwm_max for p in profiles]),
            pwm_dead_zone=_col([p.pwm_dead_zone for p in profiles]),
            counts_per_rev=_col([p.encoder_counts_per_rev for p in profiles]),
            motor_gain=_col([p.motor_gain for p in profiles]),
            motor_time_constant_s=_col([p.motor_time_constant_s for p in profiles]),
            delay_substeps=q,
            delay_rest_s=rest,
            pid_kc=_col([p.pid_kc for p in profiles]),
            pid_ti_s=_col([p.pid_ti_s for p in profiles]),
            pid_td_s=_col([p.pid_td_s for p in profiles]),
            pid_period_s=_col([p.pid_period_s for p in profiles]),
            pid_every=np.asarray(every, dtype=np.int64),
            wheel_slip=_col([p.wheel_slip for p in profiles]),
            battery_full_v=_col([p.battery_full_v for p in profiles]),
            battery_empty_v=_col([p.battery_empty_v for p in profiles]),
            battery_capacity_ah=_col([p.battery_capacity_ah for p in profiles]),
            battery_idle_current_a=_col([p.battery_idle_current_a for p in profiles]),
            motor_current_a=_col([p.motor_current_a for p in profiles]),
            battery_resistance_ohm=_col([p.battery_resistance_ohm for p in profiles]),
        )


def pid_step(
    setpoint_pct: np.ndarray,
    measured_pct: np.ndarray,
    integral: np.ndarray,
    error_prev: np.ndarray,
    *,
    kc: np.ndarray,
    ti_s: np.ndarray,
    td_s: np.ndarray,
    period_s: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One sample of the SPEC 2 PID in normalized units: returns (output % of PWM, new integral, error).

    I += ts*e; D = (e - e_prev)/ts; out = Kc (e + I/Ti + Td D), clamped to +-100 %. Anti-windup by conditional
    integration: while the output is saturated, an error that pushes it further in is not integrated.
    """
    e = setpoint_pct - measured_pct
    deriv = (e - error_prev) / period_s
    i_new = integral + period_s * e
    raw = kc * (e + i_new / ti_s + td_s * deriv)
    winding = (np.abs(raw) > PERCENT) & (np.sign(raw) == np.sign(e))
    i_new = np.where(winding, integral, i_new)
    raw = np.where(winding, kc * (e + i_new / ti_s + td_s * deriv), raw)
    return np.clip(raw, -PERCENT, PERCENT), i_new, e


def pwm_counts(output_pct: np.ndarray, pwm_max: np.ndarray, dead_zone: np.ndarray) -> np.ndarray:
    """The integer PWM the driver gets (signed), zero inside the dead zone where the motor does not turn."""
    pwm = np.rint(output_pct * (pwm_max / PERCENT))
    return np.where(np.abs(pwm) < dead_zone, 0.0, pwm)


def lag_advance(y0: np.ndarray, u: np.ndarray, dur_s, gain, tau_s) -> tuple[np.ndarray, np.ndarray]:
    """Exact first-order lag tau y' = gain u - y over `dur_s` with constant u: (y at the end, integral of y)."""
    decay = np.exp(-dur_s / tau_s)
    y_ss = gain * u
    y1 = y_ss + (y0 - y_ss) * decay
    area = y_ss * dur_s + (y0 - y_ss) * tau_s * (1.0 - decay)
    return y1, area


def sinc_half(half: np.ndarray) -> np.ndarray:
    """sin(x)/x, by its series near 0 (chord / arc of a turn by 2x)."""
    small = np.abs(half) < 1e-4
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(small, 1.0 - half * half / 6.0, np.sin(half) / half)


def arc_step(x, y, phi, ds, dphi):
    """Exact pose update for a constant-curvature move of length ds turning by dphi (a unicycle sub-step)."""
    half = 0.5 * dphi
    chord = ds * sinc_half(half)
    mid = phi + half
    return x + chord * np.cos(mid), y + chord * np.sin(mid), phi + dphi


def two_phase_lag_coefficients(
    rest_s: np.ndarray, substep_s: float, gain: np.ndarray, tau_s: np.ndarray
) -> tuple[np.ndarray, ...]:
    """Coefficients of one sub-step of the lag whose input is u_old for `rest_s`, then u_new for the rest:

    y_end = cy0 y0 + cu_old u_old + cu_new u_new and area = ay0 y0 + au_old u_old + au_new u_new (two
    `lag_advance` calls folded into two linear forms). Returns (cy0, cu_old, cu_new, ay0, au_old, au_new).
    """
    after = substep_s - rest_s
    d1, d2 = np.exp(-rest_s / tau_s), np.exp(-after / tau_s)
    cy0 = d1 * d2
    cu_old = d2 * gain * (1.0 - d1)
    cu_new = gain * (1.0 - d2)
    ay0 = tau_s * (1.0 - d1) + tau_s * (1.0 - d2) * d1
    au_old = gain * (rest_s - tau_s * (1.0 - d1)) + tau_s * (1.0 - d2) * gain * (1.0 - d1)
    au_new = gain * (after - tau_s * (1.0 - d2))
    return cy0, cu_old, cu_new, ay0, au_old, au_new


class Drive:
    """The wheels of every robot: PID, PWM, delayed motor, encoders, battery. Advanced one sub-step at a time."""

    def __init__(self, params: DriveParams):
        self.p = params
        n = len(params.wheel_radius_m)
        self.n = n
        self.setpoint_pct = np.zeros((n, 2))
        self.integral = np.zeros((n, 2))
        self.error_prev = np.zeros((n, 2))
        self.output_pct = np.zeros((n, 2))
        self.pwm = np.zeros((n, 2))
        self.speed_pct = np.zeros((n, 2))  # motor output, % of top speed
        self.angle_rad = np.zeros((n, 2))  # true wheel angle
        self.counts_at_pid = np.zeros((n, 2), dtype=np.int64)
        self.charge_used_ah = np.zeros(n)
        self.current_a = np.full(n, 0.0) + params.battery_idle_current_a
        depth = int(params.delay_substeps.max()) + 2
        self.history = np.zeros((n, 2, depth))  # motor input (% PWM) of the last `depth` sub-steps
        self.head = 0  # history[:, :, head] is the current sub-step's input
        self.override = np.zeros(n, dtype=bool)
        self.override_radps = np.zeros((n, 2))
        p = params
        self._input_pct = np.zeros((n, 2))
        self._rows = np.arange(n)[:, None]
        self._cols = np.array([0, 1])[None, :]
        self._same_delay = bool(np.all(p.delay_substeps == p.delay_substeps[0]))
        self._scale_radps = p.max_wheel_speed_radps[:, None] / PERCENT
        self._counts_per_rad = (p.counts_per_rev / (2 * math.pi))[:, None]
        self._meas_scale = (
            2 * math.pi / (p.counts_per_rev * p.pid_period_s) / p.max_wheel_speed_radps * PERCENT
        )[:, None]
        self._pwm_to_pct = (PERCENT / p.pwm_max)[:, None]
        coef = two_phase_lag_coefficients(p.delay_rest_s, p.substep_s, p.motor_gain, p.motor_time_constant_s)
        cy0, cu_old, cu_new, ay0, au_old, au_new = (c[:, None] for c in coef)
        self._cy = (cy0, cu_old, cu_new)
        scale = self._scale_radps
        self._ca = (ay0 * scale, au_old * scale, au_new * scale)  # the wheel's turn in rad
        self._pid_kw = dict(
            kc=p.pid_kc[:, None],
            ti_s=p.pid_ti_s[:, None],
            td_s=p.pid_td_s[:, None],
            period_s=p.pid_period_s[:, None],
        )
        # which robots sample their PID on sub-step j (None: all of them)
        self._pid_rows: list[np.ndarray | None] = []
        self._pid_any: list[bool] = []
        for j in range(p.substeps):
            due = j % p.pid_every == 0
            self._pid_rows.append(None if due.all() else due[:, None])
            self._pid_any.append(bool(due.any()))
        # the compiled sub-steps (services/sim/_drive.c) when every robot's PID is due on the same sub-steps and
        # every dead time is the same: the same operations as the numpy code, so the same bits
        self._compiled = self._same_delay and all(r is None for r in self._pid_rows)
        self._pid_due = np.array(self._pid_any, dtype=np.uint8)
        self._params = tuple(
            np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=float).reshape(n, -1)[:, 0], (n,)))
            for v in (self._counts_per_rad, self._meas_scale, p.pid_kc, p.pid_ti_s, p.pid_td_s, p.pid_period_s,
                      p.pwm_max, p.pwm_dead_zone, self._pwm_to_pct, cy0, cu_old, cu_new, *self._ca,
                      p.battery_idle_current_a, p.motor_current_a)
        )

    @property
    def counts(self) -> np.ndarray:
        """Encoder counts (cumulative, int64, (n, 2)): the wheel angle quantized to counts per revolution."""
        return np.floor(self.angle_rad * self._counts_per_rad).astype(np.int64)

    def set_wheel_setpoints(self, left_radps: np.ndarray, right_radps: np.ndarray) -> None:
        """Wheel set-points in rad/s (clamped to the top speed)."""
        lim = self.p.max_wheel_speed_radps
        sp = np.column_stack([np.clip(left_radps, -lim, lim), np.clip(right_radps, -lim, lim)])
        self.setpoint_pct = sp / self._scale_radps

    def set_override(self, i: int, wheels_radps: tuple[float, float] | None) -> None:
        """Drive robot i's wheels at these speeds (rad/s) instead of its motors; None hands them back."""
        if wheels_radps is None:
            if self.override[i]:
                self.override[i] = False
                self.integral[i] = 0.0
                self.error_prev[i] = 0.0
                self.output_pct[i] = 0.0
                self.pwm[i] = 0.0
                self._input_pct[i] = 0.0
                self.history[i] = 0.0
                self.counts_at_pid[i] = self.counts[i]
            return
        self.override[i] = True
        self.override_radps[i] = wheels_radps

    def _run_pid(self, rows: np.ndarray | None) -> None:
        p = self.p
        counts = self.counts
        measured = (counts - self.counts_at_pid) * self._meas_scale
        out, integ, err = pid_step(
            self.setpoint_pct, measured, self.integral, self.error_prev, **self._pid_kw
        )
        if self.override.any():
            free = ~self.override[:, None]
            rows = free if rows is None else rows & free
        if rows is None:
            self.output_pct, self.integral, self.error_prev, self.counts_at_pid = out, integ, err, counts
        else:
            self.output_pct = np.where(rows, out, self.output_pct)
            self.integral = np.where(rows, integ, self.integral)
            self.error_prev = np.where(rows, err, self.error_prev)
            self.counts_at_pid = np.where(rows, counts, self.counts_at_pid)
        self.pwm = pwm_counts(self.output_pct, p.pwm_max[:, None], p.pwm_dead_zone[:, None])
        self._input_pct = self.pwm * self._pwm_to_pct
        pwm_frac = np.abs(self.pwm).sum(axis=1) / p.pwm_max
        self.current_a = p.battery_idle_current_a + p.motor_current_a * np.where(self.override, 0.0, pwm_frac)

    def substeps(self, j0: int, j1: int) -> np.ndarray:
        """Advance sub-steps j0 .. j1-1 of the tick; each wheel's turn (rad) on each, before slip: (j1-j0, n, 2)."""
        if self._compiled and not self.override.any():
            for name in self._STATE_ARRAYS:  # the kernel works in place: arrays of their own, contiguous
                a = getattr(self, name)
                if not (a.flags.c_contiguous and a.flags.writeable and a.flags.owndata):
                    setattr(self, name, np.array(a, order="C"))
            turns = np.empty((j1 - j0, self.n, 2))
            self.head = _drive.run(j0, j1, self.head, int(self.p.delay_substeps[0]), self._pid_due,
                                   tuple(getattr(self, name) for name in self._STATE_ARRAYS), self._params,
                                   self.p.substep_s, turns)
            return turns
        return np.stack([self._substep_numpy(j) for j in range(j0, j1)])

    # the state the sub-steps read and change, in the kernel's order (services/sim/_drive.c); with `head`, what
    # save() keeps
    _STATE_ARRAYS = ("setpoint_pct", "integral", "error_prev", "output_pct", "pwm", "_input_pct", "speed_pct",
                     "angle_rad", "counts_at_pid", "history", "charge_used_ah", "current_a")

    def substep(self, j: int) -> np.ndarray:
        """Advance sub-step j of the tick; returns each wheel's turn (rad) this sub-step, before slip."""
        return self.substeps(j, j + 1)[0]

    def _substep_numpy(self, j: int) -> np.ndarray:
        """Sub-step j in numpy: every case (overrides, robots with different dead times or PID periods), and
        the reference the compiled one is tested against."""
        p = self.p
        if self._pid_any[j]:
            self._run_pid(self._pid_rows[j])
        depth = self.history.shape[2]
        self.head = (self.head + 1) % depth
        self.history[:, :, self.head] = self._input_pct
        if self._same_delay:
            q = int(p.delay_substeps[0])
            u_old = self.history[:, :, (self.head - q - 1) % depth]
            u_new = self.history[:, :, (self.head - q) % depth]
        else:
            q = p.delay_substeps[:, None]
            u_old = self.history[self._rows, self._cols, (self.head - q - 1) % depth]
            u_new = self.history[self._rows, self._cols, (self.head - q) % depth]
        y0 = self.speed_pct
        cy0, cu_old, cu_new = self._cy
        ay0, au_old, au_new = self._ca
        turn = ay0 * y0 + au_old * u_old + au_new * u_new
        y = cy0 * y0 + cu_old * u_old + cu_new * u_new
        if self.override.any():
            ov = self.override[:, None]
            y = np.where(ov, self.override_radps / self._scale_radps, y)
            turn = np.where(ov, self.override_radps * p.substep_s, turn)
        self.speed_pct = y
        self.angle_rad = self.angle_rad + turn
        self.charge_used_ah = self.charge_used_ah + self.current_a * (p.substep_s / 3600.0)
        return turn

    def save(self) -> dict:
        """A copy of the state the sub-steps change, for `restore` (the simulator runs a tick again)."""
        return {"head": self.head, **{k: getattr(self, k).copy() for k in self._STATE_ARRAYS}}

    def restore(self, state: dict) -> None:
        for k, v in state.items():
            setattr(self, k, v)

    def undo_turn(self, mask: np.ndarray, turn: np.ndarray) -> None:
        """A contact blocked these robots this sub-step: their wheels did not turn (stalled)."""
        m = mask[:, None]
        self.angle_rad = self.angle_rad - np.where(m, turn, 0.0)
        self.speed_pct = np.where(m, 0.0, self.speed_pct)

    def battery_v(self) -> np.ndarray:
        """Terminal voltage: linear in the charge left between full and empty, minus the load's sag."""
        p = self.p
        soc = np.clip(1.0 - self.charge_used_ah / p.battery_capacity_ah, 0.0, 1.0)
        v = (
            p.battery_empty_v
            + (p.battery_full_v - p.battery_empty_v) * soc
            - p.battery_resistance_ohm * self.current_a
        )
        return np.maximum(v, 0.0)

    def wheel_radps(self) -> np.ndarray:
        """True wheel speeds now (rad/s), (n, 2)."""
        return self.speed_pct * self._scale_radps


def body_move(turn_rad: np.ndarray, params: DriveParams, slip: np.ndarray | None = None):
    """(ds, dphi) of each body from its wheels' turn (..., n, 2); `slip` (n, 2) is the fraction lost to the ground."""
    ground = turn_rad if slip is None else turn_rad * (1.0 - slip)
    r = params.wheel_radius_m
    ds = r * (ground[..., 1] + ground[..., 0]) / 2.0
    dphi = r * (ground[..., 1] - ground[..., 0]) / params.wheel_separation_m
    return ds, dphi
