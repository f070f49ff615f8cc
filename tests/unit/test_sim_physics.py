"""Wheel loop and body kinematics of the simulator (services/sim/physics.py) against independent oracles."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import signal

from services.sim.physics import (
    Drive,
    DriveParams,
    arc_step,
    body_move,
    lag_advance,
    pid_step,
    pwm_counts,
    two_phase_lag_coefficients,
)
from shared.kinematics import RobotProfile

PROFILE = RobotProfile()
# the same robot with its quantizers made negligible: the loop as a linear system, for the analytic oracles
LINEAR = dataclasses.replace(PROFILE, encoder_counts_per_rev=10**9, pwm_max=10**7, pwm_dead_zone=0)


def step_response(
    profile: RobotProfile, setpoint_pct: float, duration_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Both wheels stepped to setpoint_pct at t = 0: (times, motor speed % at every sub-step)."""
    d = Drive(DriveParams.from_profiles([profile]))
    sp = np.array([setpoint_pct / 100.0 * profile.max_wheel_speed_radps])
    d.set_wheel_setpoints(sp, sp)
    ys = [0.0]
    for _ in range(round(duration_s / profile.control_period_s)):
        for j in range(profile.sim_substeps):
            d.substep(j)
            ys.append(float(d.speed_pct[0, 0]))
    dt = profile.control_period_s / profile.sim_substeps
    return np.arange(len(ys)) * dt, np.asarray(ys)


def tick_means(profile: RobotProfile, ys: np.ndarray) -> np.ndarray:
    """Speed averaged over each control period (what the telemetry reports), from sub-step samples."""
    n = profile.sim_substeps
    y = ys[1:]
    return y[: len(y) // n * n].reshape(-1, n).mean(axis=1)


def euler_oracle(profile: RobotProfile, setpoint_pct: float, duration_s: float, fine_s: float = 1e-5):
    """An independent brute-force loop: the same discrete PID, the motor by forward Euler on a 10 us grid with
    the dead time as an integer delay line; the PID measures the mean speed of its last period."""
    K, T, L = profile.motor_gain, profile.motor_time_constant_s, profile.motor_dead_time_s
    kc, ti, td, ts = profile.pid_kc, profile.pid_ti_s, profile.pid_td_s, profile.pid_period_s
    per_pid = round(ts / fine_s)
    delay = [0.0] * round(L / fine_s)
    y = integral = e_prev = area = out = 0.0
    samples = [0.0]
    every = round(profile.control_period_s / profile.sim_substeps / fine_s)
    steps = round(duration_s / fine_s)
    for k in range(steps):
        if k % per_pid == 0:
            e = setpoint_pct - area / ts
            area = 0.0
            i_new = integral + ts * e
            raw = kc * (e + i_new / ti + td * (e - e_prev) / ts)
            if abs(raw) > 100.0 and math.copysign(1.0, raw) == math.copysign(1.0, e):
                i_new = integral
                raw = kc * (e + i_new / ti + td * (e - e_prev) / ts)
            integral, e_prev = i_new, e
            out = max(-100.0, min(100.0, raw))
        delay.append(out)
        u = delay.pop(0)
        area += y * fine_s
        y += fine_s * (K * u - y) / T
        if (k + 1) % every == 0:
            samples.append(y)
    return np.asarray(samples)


def pade(delay_s: float, order: int) -> tuple[np.ndarray, np.ndarray]:
    """(numerator, denominator) of the (order, order) Pade approximant of e^(-delay s), highest power first."""
    c = [
        math.factorial(2 * order - k)
        * math.factorial(order)
        / (math.factorial(2 * order) * math.factorial(k) * math.factorial(order - k))
        for k in range(order + 1)
    ]
    num = np.array([(-1) ** k * c[k] * delay_s**k for k in range(order + 1)])[::-1]
    den = np.array([c[k] * delay_s**k for k in range(order + 1)])[::-1]
    return num, den


def test_step_response_matches_independent_fine_euler_loop():
    """Stated error: the exact sub-step motor against a 10 us Euler loop, < 0.01 % of full speed throughout
    (measured 0.0023 %)."""
    t, ys = step_response(LINEAR, 50.0, 1.0)
    ref = euler_oracle(LINEAR, 50.0, 1.0)
    assert len(ref) == len(ys)
    err = np.abs(ys - ref).max()
    assert err < 0.01, f"max error {err:.5f} % of full speed"


def test_step_response_matches_the_continuous_design_within_stated_error():
    """Stated error: the 10 ms discrete loop against the continuous PID + FOPDT design (5th-order Pade delay):
    during the rise (from 2 dead times on) < 5 % of full speed (measured 4.8: sampling and measuring the mean
    speed of the last period lag the continuous loop), after 0.3 s < 1 % (measured 0.77); neither overshoots."""
    p = LINEAR
    t, ys = step_response(p, 50.0, 1.5)
    num_d, den_d = pade(p.motor_dead_time_s, 5)
    c_num = p.pid_kc * np.array([p.pid_ti_s * p.pid_td_s, p.pid_ti_s, 1.0])
    c_den = np.array([p.pid_ti_s, 0.0])
    g_num = p.motor_gain * num_d
    g_den = np.polymul(den_d, [p.motor_time_constant_s, 1.0])
    loop_num, loop_den = np.polymul(c_num, g_num), np.polymul(c_den, g_den)
    closed = signal.TransferFunction(loop_num, np.polyadd(loop_den, loop_num))
    _, yc = signal.step(closed, T=t)
    yc = 50.0 * yc
    after = t >= 2 * p.motor_dead_time_s
    rise_err = np.abs(ys - yc)[after].max()
    late_err = np.abs(ys - yc)[t >= 0.3].max()
    assert rise_err < 5.0, f"max error {rise_err:.3f} % of full speed during the rise"
    assert late_err < 1.0, f"max error {late_err:.3f} % of full speed after 0.3 s"
    assert ys.max() <= 50.0 + 1e-6 and yc[after].max() <= 50.0 + 1e-3


@pytest.mark.parametrize("setpoint_pct", [20.0, 35.0, 50.0, 80.0, -50.0])
def test_step_settles_without_overshoot_and_tracks_within_2_percent(setpoint_pct):
    """The real robot (integer PWM with its dead zone, 1206-count encoders): the tick-averaged speed never
    passes the set-point by more than one PWM count's worth, and is within 2 % of it after 1 s."""
    p = PROFILE
    _, ys = step_response(p, setpoint_pct, 3.0)
    means = tick_means(p, ys)
    one_count_pct = p.motor_gain * 100.0 / p.pwm_max
    s = math.copysign(1.0, setpoint_pct)
    assert (s * means).max() <= abs(setpoint_pct) + one_count_pct
    settled = means[round(1.0 / p.control_period_s) :]
    assert np.abs(settled - setpoint_pct).max() <= 0.02 * abs(setpoint_pct)


def test_the_spec_literal_100ms_pid_overshoots():
    """Why pid_period_s defaults to 10 ms: the same gains sampled at 0.1 s overshoot a step by > 30 %."""
    p = dataclasses.replace(LINEAR, pid_period_s=0.1)
    _, ys = step_response(p, 50.0, 3.0)
    assert ys.max() > 65.0
    assert abs(ys[-1] - 50.0) < 1.0  # it does settle, after ringing


def test_anti_windup_bounds_the_integral_while_stalled():
    """A wheel held still for 3 s at 80 % set-point: the integral stays bounded (without anti-windup it would
    reach 0.31 * 240 / 0.09 = 827 % PWM and hold the motor at full PWM, 161 % speed, for seconds after the
    release); once released the wheel is back within 2 % of its set-point in 1.5 s."""
    p = PROFILE
    d = Drive(DriveParams.from_profiles([p]))
    sp_pct = 80.0
    sp = np.array([sp_pct / 100.0 * p.max_wheel_speed_radps])
    d.set_wheel_setpoints(sp, sp)
    stalled = np.array([True])
    for _ in range(30):
        for j in range(p.sim_substeps):
            turn = d.substep(j)
            d.undo_turn(stalled, turn)
    assert np.all(np.abs(p.pid_kc * d.integral / p.pid_ti_s) <= 100.0 + 1e-6)
    assert np.all(d.output_pct >= 95.0)  # held at the limit, not wound past it
    trace = []
    for _ in range(30):
        for j in range(p.sim_substeps):
            d.substep(j)
            trace.append(float(d.speed_pct[0, 0]))
    y = np.asarray(trace)
    assert y.max() < 150.0
    means = tick_means(p, np.concatenate([[0.0], y]))
    assert np.abs(means[15:] - sp_pct).max() <= 0.02 * sp_pct


def test_pid_step_formula_and_clamp():
    kw = dict(kc=np.array(0.31), ti_s=np.array(0.09), td_s=np.array(0.02), period_s=np.array(0.1))
    out, integ, e = pid_step(np.array(10.0), np.array(4.0), np.array(1.0), np.array(2.0), **kw)
    expected = 0.31 * (6.0 + (1.0 + 0.1 * 6.0) / 0.09 + 0.02 * (6.0 - 2.0) / 0.1)
    assert out == pytest.approx(expected) and integ == pytest.approx(1.6) and e == 6.0
    out, integ, _ = pid_step(np.array(1000.0), np.array(0.0), np.array(5.0), np.array(1000.0), **kw)
    assert out == 100.0 and integ == 5.0  # saturated and pushing further: not integrated


def test_dead_zone_and_pwm_rounding():
    out = np.array([-100.0, -7.0, 5.0, 7.9, 8.0, 60.0])
    pwm = pwm_counts(out, np.array(255.0), np.array(20.0))
    assert pwm.tolist() == [-255.0, 0.0, 0.0, 20.0, 20.0, 153.0]


@given(
    y0=st.floats(-150, 150),
    u=st.floats(-100, 100),
    dur=st.floats(1e-4, 0.2),
)
def test_lag_advance_is_exact(y0, u, dur):
    """Against scipy's exact zero-order-hold discretisation of K/(1+Ts) and the integral of its output."""
    K, T = PROFILE.motor_gain, PROFILE.motor_time_constant_s
    y1, area = lag_advance(np.array(y0), np.array(u), dur, K, T)
    a, b, *_ = signal.cont2discrete(
        (np.array([[-1 / T]]), np.array([[K / T]]), np.eye(1), np.zeros((1, 1))), dur
    )
    assert float(y1) == pytest.approx(float(a[0, 0] * y0 + b[0, 0] * u), abs=1e-9)
    ts = np.linspace(0.0, dur, 2001)
    y_t = K * u + (y0 - K * u) * np.exp(-ts / T)
    assert float(area) == pytest.approx(float(np.trapezoid(y_t, ts)), abs=1e-6 * (1 + abs(y0) + abs(u)))


@given(
    y0=st.floats(-150, 150), u_old=st.floats(-100, 100), u_new=st.floats(-100, 100), rest=st.floats(0.0, 0.01)
)
def test_folded_sub_step_equals_two_lag_advances(y0, u_old, u_new, rest):
    K, T, dt = PROFILE.motor_gain, PROFILE.motor_time_constant_s, 0.01
    cy0, cu_old, cu_new, ay0, au_old, au_new = two_phase_lag_coefficients(np.array(rest), dt, K, T)
    y1, a1 = lag_advance(np.array(y0), np.array(u_old), rest, K, T)
    y2, a2 = lag_advance(y1, np.array(u_new), dt - rest, K, T)
    assert float(cy0 * y0 + cu_old * u_old + cu_new * u_new) == pytest.approx(float(y2), abs=1e-9)
    assert float(ay0 * y0 + au_old * u_old + au_new * u_new) == pytest.approx(float(a1 + a2), abs=1e-11)


def test_arc_over_10_m_matches_closed_form_to_1_mm():
    """Constant (u, w) for 10 m of travel in 2,000 sub-steps lands on the exact circle to 1 mm (200 cases)."""
    rng = np.random.default_rng(4)
    n = 200
    u = rng.uniform(0.02, 0.6, n)
    w = rng.uniform(-4.0, 4.0, n)
    w = np.where(np.abs(w) < 1e-3, 1e-3, w)
    phi0 = rng.uniform(-math.pi, math.pi, n)
    steps = 2000
    t = 10.0 / u
    dt = t / steps
    x, y, phi = np.zeros(n), np.zeros(n), phi0.copy()
    for _ in range(steps):
        x, y, phi = arc_step(x, y, phi, u * dt, w * dt)
    radius = u / w
    xe = radius * (np.sin(phi0 + w * t) - np.sin(phi0))
    ye = -radius * (np.cos(phi0 + w * t) - np.cos(phi0))
    assert np.hypot(x - xe, y - ye).max() < 1e-3


def test_body_move_is_the_spec_kinematics_and_slip_loses_ground():
    params = DriveParams.from_profiles([PROFILE])
    turn = np.array([[1.0, 2.0]])  # left, right (rad)
    ds, dphi = body_move(turn, params)
    r, d = PROFILE.wheel_radius_m, PROFILE.wheel_separation_m
    assert ds[0] == pytest.approx(r * 1.5) and dphi[0] == pytest.approx(r * 1.0 / d)
    ds2, _ = body_move(turn, params, np.array([[0.5, 0.5]]))
    assert ds2[0] == pytest.approx(ds[0] / 2)


def test_encoders_quantize_to_counts_per_revolution():
    p = PROFILE
    d = Drive(DriveParams.from_profiles([p]))
    d.set_override(0, (3.0, -7.0))
    for _ in range(10):
        for j in range(p.sim_substeps):
            d.substep(j)
    expected = [math.floor(3.0 * 1.0 * 1206 / (2 * math.pi)), math.floor(-7.0 * 1.0 * 1206 / (2 * math.pi))]
    assert d.counts[0].tolist() == expected


def test_battery_falls_with_use_and_sags_under_load():
    p = PROFILE
    d = Drive(DriveParams.from_profiles([p, p]))
    fast = np.array([0.0, 0.9 * p.max_wheel_speed_radps])
    d.set_wheel_setpoints(fast, fast)
    v0 = d.battery_v().copy()
    for _ in range(600):
        for j in range(p.sim_substeps):
            d.substep(j)
    v1 = d.battery_v()
    assert v0[0] == pytest.approx(p.battery_full_v - p.battery_resistance_ohm * p.battery_idle_current_a)
    assert v1[1] < v1[0] < v0[0]  # driving drains more than idling
    used = d.charge_used_ah
    expect_idle = p.battery_idle_current_a * 60.0 / 3600.0
    assert used[0] == pytest.approx(expect_idle)


def test_profiles_that_do_not_fit_the_substep_are_refused():
    with pytest.raises(ValueError, match="pid_period_s"):
        DriveParams.from_profiles([dataclasses.replace(PROFILE, pid_period_s=0.015)])
    with pytest.raises(ValueError, match="same control_period_s"):
        DriveParams.from_profiles([PROFILE, dataclasses.replace(PROFILE, sim_substeps=20, pid_period_s=0.01)])


def test_the_compiled_sub_steps_give_the_numpy_bits():
    """services/sim/_drive.c against Drive._substep_numpy: three robots (one slippery, one with a wide dead
    zone), set-points stepping, reversing and beyond the top speed, 40 ticks in one call each and 40 a sub-step
    at a time with robot 1 stalled for 8 of them (its PID saturates and stops integrating): every state array
    the same, bit for bit, and the same turns."""
    profiles = [PROFILE, dataclasses.replace(PROFILE, wheel_slip=0.05), dataclasses.replace(PROFILE, pwm_dead_zone=60)]
    fast, ref = Drive(DriveParams.from_profiles(profiles)), Drive(DriveParams.from_profiles(profiles))
    assert fast._compiled
    ref._compiled = False
    rng = np.random.default_rng(7)
    lim = PROFILE.max_wheel_speed_radps
    n_sub = PROFILE.sim_substeps
    saturated, dead = False, False
    stall = np.array([False, True, False])
    for tick in range(80):
        if tick % 6 == 0:
            left, right = rng.uniform(-1.3 * lim, 1.3 * lim, 3), rng.uniform(-1.3 * lim, 1.3 * lim, 3)
            if tick % 18 == 0:
                left[:] = right[:] = 0.0
            if tick == 42:
                left[1] = right[1] = lim
            for d in (fast, ref):
                d.set_wheel_setpoints(left, right)
        if tick < 40:
            a, b = fast.substeps(0, n_sub), ref.substeps(0, n_sub)
            assert a.tobytes() == b.tobytes(), tick
        else:
            for j in range(n_sub):
                a, b = fast.substep(j), ref.substep(j)
                assert a.tobytes() == b.tobytes(), (tick, j)
                if 44 <= tick < 52:  # robot 1 against a wall: its wheels do not turn
                    fast.undo_turn(stall, a)
                    ref.undo_turn(stall, b)
        for name in Drive._STATE_ARRAYS + ("head",):
            assert np.asarray(getattr(fast, name)).tobytes() == np.asarray(getattr(ref, name)).tobytes(), (tick, name)
        saturated = saturated or bool((np.abs(fast.output_pct) > 99.0).any())  # held below 100 by anti-windup
        dead = dead or bool(((fast.pwm == 0) & (fast.output_pct != 0)).any())
    assert saturated and dead
