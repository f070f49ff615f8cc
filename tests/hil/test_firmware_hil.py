"""The real firmware ELF in simavr, driven through the agent's own SerialLink on the harness's pty.

The host answers every telemetry with one command, as the agent does, so the tests hold in free-running mode
(simulated time faster than the wall clock) and take their durations from the firmware's own clock.
"""

from __future__ import annotations

import json
import math
import random
import statistics
import time

import numpy as np
import pytest

from services.robot_agent.agent import WEAVE_LEAD_S
from services.robot_agent.serial_link import SerialLink
from shared import robot_protocol as rp
from shared.kinematics import RobotProfile, load_profile, uw_from_wheels, wheels_from_uw
from shared.messages import Telemetry

PROFILE = RobotProfile()
TICK_S = PROFILE.control_period_s
READ_TIMEOUT_S = 5.0  # wall-clock bound on one tick: the firmware hung if it passes


def drive(link: SerialLink, u: float, w: float, duration_s: float) -> list[Telemetry]:
    """Answer each telemetry with (u, w) for `duration_s` of firmware time; returns what came in."""
    seen: list[Telemetry] = []
    start = None
    while True:
        tel = link.read_telemetry(READ_TIMEOUT_S)
        assert tel is not None, f"no telemetry for {READ_TIMEOUT_S} s: the firmware hung"
        seen.append(tel)
        start = tel.stamp_s if start is None else start
        if tel.stamp_s - start >= duration_s:
            return seen
        link.send_command(u, w)


def open_link(h, *, legacy: bool = False) -> SerialLink:
    return SerialLink(h.serial3, "hil", PROFILE, legacy=legacy)


def test_velocity_reaches_wheel_speeds_and_uw_match(harness):
    link = open_link(harness)
    try:
        u, w = 0.15, 1.0
        want_r, want_l = wheels_from_uw(u, w, PROFILE)
        seen = drive(link, u, w, 4.0)
        steady = [t for t in seen if t.stamp_s >= seen[0].stamp_s + 2.0]
        assert len(steady) >= 15
        for t in steady:  # every steady tick within 5 %
            assert t.wheel_l_radps == pytest.approx(want_l, rel=0.05)
            assert t.wheel_r_radps == pytest.approx(want_r, rel=0.05)
        mu, mw = uw_from_wheels(
            statistics.mean(t.wheel_r_radps for t in steady),
            statistics.mean(t.wheel_l_radps for t in steady),
            PROFILE,
        )
        assert mu == pytest.approx(u, rel=0.05)
        assert mw == pytest.approx(w, rel=0.05)
        # the firmware's measurement agrees with the harness's motor model (ground truth)
        state = harness.state()
        assert state["wheel_radps"][0] == pytest.approx(want_l, rel=0.08)
        assert state["wheel_radps"][1] == pytest.approx(want_r, rel=0.08)
        assert all(t.enc_errors == 0 for t in seen)
        # backwards: the reverse inputs (pins 9 and 11, OC2B and OC1A) and falling encoder counts
        u, w = -0.12, 0.5
        want_r, want_l = wheels_from_uw(u, w, PROFILE)
        enc_before = (seen[-1].enc_l, seen[-1].enc_r)
        back = drive(link, u, w, 4.0)
        steady = [t for t in back if t.stamp_s >= back[0].stamp_s + 2.5]
        assert statistics.mean(t.wheel_l_radps for t in steady) == pytest.approx(want_l, rel=0.05)
        assert statistics.mean(t.wheel_r_radps for t in steady) == pytest.approx(want_r, rel=0.05)
        assert back[-1].enc_l < enc_before[0] and back[-1].enc_r < enc_before[1]
        assert link.last_raw.pwm_l < 0 and link.last_raw.pwm_r < 0
        assert link.stats["lines_rejected"] == 0 and link.stats["telemetry_gaps"] == 0
    finally:
        link.close()


def test_the_firmware_follows_the_weave(harness):
    """The weave profile's heading sine (services/robot_agent/agent.py `_weave`: 50 degrees each side, 1.6 s,
    the turn rate asked 0.13 s early, creeping at 2.5 cm/s), sent open loop: the firmware's 100 ms wheel PID
    swings the heading within 20 % of the sine's amplitude (measured 0.91 rad for 0.87; the simulator's
    modelled firmware 0.76), its turn rate within the profile's turn rate on the spot."""
    p = load_profile("thesis-robot-weave")
    om = 2.0 * math.pi / p.weave_period_s
    link = open_link(harness)
    ws = []
    try:
        start = None
        while True:
            tel = link.read_telemetry(READ_TIMEOUT_S)
            assert tel is not None, f"no telemetry for {READ_TIMEOUT_S} s: the firmware hung"
            start = tel.stamp_s if start is None else start
            t = tel.stamp_s - start
            ws.append(uw_from_wheels(tel.wheel_r_radps, tel.wheel_l_radps, PROFILE)[1])
            if t >= 5 * p.weave_period_s:
                break
            link.send_command(p.weave_speed_mps, p.swing_rad * om * math.cos(om * (t + WEAVE_LEAD_S)))
    finally:
        link.close()
    heading = np.cumsum(np.asarray(ws) * TICK_S)[len(ws) // 4:]  # after the first period and a quarter
    amplitude = (heading.max() - heading.min()) / 2.0
    print(f"\nweave on the firmware: heading swing {amplitude:.3f} rad for {p.swing_rad:.3f}, "
          f"peak turn rate {max(abs(w) for w in ws):.2f} rad/s")
    assert amplitude == pytest.approx(p.swing_rad, rel=0.2)
    assert max(abs(w) for w in ws) <= p.turn_rate_radps


def test_stalled_wheel_is_visible_in_telemetry(harness):
    link = open_link(harness)
    try:
        drive(link, 0.2, 0.0, 1.5)
        harness.command(cmd="stall", wheel="right", on=True)
        seen = drive(link, 0.2, 0.0, 1.5)
        last = seen[-5:]
        assert all(abs(t.wheel_r_radps) < 0.2 for t in last)
        assert all(t.wheel_l_radps == pytest.approx(0.2 / PROFILE.wheel_radius_m, rel=0.1) for t in last)
        assert link.last_raw is not None and link.last_raw.stall_right and not link.last_raw.stall_left
        assert abs(link.last_raw.pwm_r) == PROFILE.pwm_max  # the PID pushes against the blocked wheel
        harness.command(cmd="stall", wheel="right", on=False)
        # released against a full integral: it overshoots and rings (the firmware's PID runs at 100 ms), then
        # settles; how long that takes depends on where in the ring the release fell, so allow 6 s
        seen = drive(link, 0.2, 0.0, 6.0)
        assert statistics.mean(t.wheel_r_radps for t in seen[-10:]) == pytest.approx(
            0.2 / PROFILE.wheel_radius_m, rel=0.05
        )
    finally:
        link.close()


def test_host_silence_stops_the_motors_within_the_watchdog_time(harness):
    link = open_link(harness)
    try:
        drive(link, 0.2, 0.3, 1.5)
        assert any(harness.state()["pwm"])
        # silence: read, never write
        assert link.wait_for(lambda: link.last_raw is not None and link.last_raw.watchdog_tripped, 10.0)
        state = harness.wait_event(lambda e: e["event"] == "state" and e["pwm"] == [0, 0], 10.0)
        latency_s = state["last_motion_s"] - state["serial3"]["last_rx_s"]
        assert 0.3 - TICK_S <= latency_s <= 0.3 + TICK_S, f"stopped {latency_s:.3f} s after the last byte"
        # checked on every loop pass, not only per tick: late by at most one loop pass (a control tick, ~5 ms)
        assert latency_s == pytest.approx(0.3, abs=0.012)
        tel = link.read_telemetry(READ_TIMEOUT_S)
        while tel is not None and link.read_telemetry(0.0) is not None:
            pass
        assert link.last_raw.pwm_l == 0 and link.last_raw.pwm_r == 0
    finally:
        link.close()


def _assert_firmware_alive_and_still(h, link: SerialLink, seq_before: int) -> dict:
    seq = link.ping()
    assert link.wait_for(lambda: seq in link.pongs, 20.0), "no pong after the flood: the firmware hung"
    assert link.last_raw is not None and link.last_raw.seq > seq_before
    state = h.state()
    assert state["max_abs_pwm"] == 0, "a motor moved"
    assert state["enc_moved"] == [0, 0]
    assert state["unexpected_resets"] == 0 and not state["crashed"]
    assert link.stats["telemetry_gaps"] == 0, "telemetry lines went missing: the firmware stalled"
    return state


def _flood(h, link: SerialLink, data: bytes) -> None:
    """Write `data` while reading telemetry, never more than a pty buffer ahead of the firmware's UART (so a
    slow, loaded machine slows the test down instead of timing out a write), and wait until the UART took it."""
    rx_before = h.state()["serial3"]["rx"]
    chunk, ahead_max = 512, 2048
    sent = 0
    deadline = time.monotonic() + 240
    while sent < len(data):
        assert time.monotonic() < deadline, "the harness stopped feeding the UART"
        if sent - (h.latest["serial3"]["rx"] - rx_before) > ahead_max:
            link.read_telemetry(0.02)
            continue
        link.send_raw(data[sent : sent + chunk])
        sent += chunk
        while link.read_telemetry(0.0) is not None:
            pass
    while h.state()["serial3"]["rx"] < rx_before + len(data):
        assert time.monotonic() < deadline, "the harness stopped feeding the UART"
        link.read_telemetry(0.05)
    link.send_raw(b"\n")


def test_random_bytes_move_no_motor_and_never_hang_or_reset(harness):
    link = open_link(harness)
    try:
        first = link.read_telemetry(READ_TIMEOUT_S)
        assert first is not None
        harness.command(cmd="mark")
        rng = random.Random(8)
        data = bytes(rng.getrandbits(8) for _ in range(100_000))
        _flood(harness, link, data)
        _assert_firmware_alive_and_still(harness, link, first.tick)
        assert link.last_raw.rejected.total > 100  # the garbage was seen and refused
    finally:
        link.close()


def _mutate(line: bytes, rng: random.Random) -> bytes:
    b = bytearray(line[:-1])
    while True:
        m = bytearray(b)
        i = rng.randrange(len(m))
        op = rng.randrange(4)
        if op == 0:
            m[i] ^= 1 << rng.randrange(8)
        elif op == 1:
            del m[i : i + rng.randint(1, 3)]
        elif op == 2:
            m.insert(i, rng.randrange(256))
        else:
            j = i + 1 if i + 1 < len(m) else i - 1
            m[i], m[j] = m[j], m[i]
        if m != b:
            return bytes(m) + b"\n"


def test_mutated_valid_lines_move_no_motor(harness):
    link = open_link(harness)
    try:
        first = link.read_telemetry(READ_TIMEOUT_S)
        assert first is not None
        harness.command(cmd="mark")
        rng = random.Random(9)
        lines = []
        for k in range(10_000):
            good = rp.encode_host(rp.Velocity(1000 + k, rng.uniform(0.05, 0.5), rng.uniform(-3, 3)))
            bad = _mutate(good, rng)
            for part in bad.split(b"\n")[:-1]:  # the oracle: no fragment is a valid line
                with pytest.raises(rp.ProtocolError):
                    rp.decode_host(part)
            lines.append(bad)
        _flood(harness, link, b"".join(lines))
        _assert_firmware_alive_and_still(harness, link, first.tick)
        assert link.last_raw.rejected.total >= 9_000
    finally:
        link.close()


def test_ranges_metal_and_battery_reach_the_telemetry(make_harness):
    h = make_harness(extra=["--battery-v", "11.1"])
    link = open_link(h)
    try:
        h.command(cmd="set_ranges", ranges_m=[0.5, 1.25, 0.0, 3.0])
        h.command(cmd="set_metal", on=True)
        seen = drive(link, 0.0, 0.0, 0.6)
        t = seen[-1]
        assert t.ranges_m[0] == pytest.approx(0.5, abs=0.01)
        assert t.ranges_m[1] == pytest.approx(1.25, abs=0.01)
        assert t.ranges_m[2] == 0.0  # no echo
        assert t.ranges_m[3] == pytest.approx(3.0, abs=0.01)
        assert t.metal and t.metal_level == pytest.approx(0.9, abs=0.01)
        assert t.battery_v == pytest.approx(11.1, abs=0.05)
        h.command(cmd="set_metal", on=False)
        h.command(cmd="set_ranges", ranges_m=[0.0, 0.0, 0.0, 0.0])
        t = drive(link, 0.0, 0.0, 0.6)[-1]
        assert not t.metal and t.ranges_m == (0.0, 0.0, 0.0, 0.0)
    finally:
        link.close()


def test_parameters_and_ping(harness):
    link = open_link(harness)
    try:
        assert link.read_telemetry(READ_TIMEOUT_S) is not None  # booted: its UART listens
        seq = link.set_param("wd", 1.0)
        assert link.wait_for(lambda: seq in link.acks, 10.0) and link.acks[seq] == 0
        drive(link, 0.2, 0.0, 1.0)
        # with a 1 s watchdog the wheels still turn 0.6 s after the last command
        t_last = link.last_raw.time_ms
        assert link.wait_for(lambda: link.last_raw.time_ms >= t_last + 600, 10.0)
        assert link.last_raw.pwm_l != 0 and link.last_raw.watchdog == "active"
        assert link.wait_for(lambda: link.last_raw.watchdog_tripped, 10.0)
        p = link.ping()
        assert link.wait_for(lambda: p in link.pongs, 10.0)
    finally:
        link.close()


def test_legacy_build_answers_the_thesis_protocol(legacy_harness):
    link = open_link(legacy_harness, legacy=True)
    try:
        u, w = 0.1, 0.5
        want_r, want_l = wheels_from_uw(u, w, PROFILE)
        seen = []
        deadline = time.monotonic() + 60
        while len(seen) < 40:
            assert time.monotonic() < deadline
            tel = link.read_telemetry(READ_TIMEOUT_S)
            assert tel is not None, "the legacy firmware stopped reporting"
            seen.append(tel)
            link.send_command(u, w)
        steady = seen[-10:]
        mu, mw = uw_from_wheels(
            statistics.mean(t.wheel_r_radps for t in steady),
            statistics.mean(t.wheel_l_radps for t in steady),
            PROFILE,
        )
        assert mu == pytest.approx(u, rel=0.05)
        assert mw == pytest.approx(w, rel=0.05)
        assert statistics.mean(t.wheel_r_radps for t in steady) == pytest.approx(want_r, rel=0.05)
        assert link.stats["lines_rejected"] == 0
    finally:
        link.close()


def test_loop_timing_report(harness, timing_report_path):
    """Worst control tick and loop pass, from the firmware's own micros() and the harness's cycle count."""
    link = open_link(harness)
    try:
        drive(link, 0.3, 1.0, 2.0)
        harness.command(cmd="set_ranges", ranges_m=[0.5, 1.0, 2.0, 3.9])
        harness.command(cmd="set_metal", on=True)
        # under load: commands, echoes, and a burst of garbage on the link
        link.send_raw(bytes(random.Random(3).getrandbits(8) for _ in range(3000)) + b"\n")
        drive(link, 0.3, 1.0, 2.0)
        state = harness.state()
        raw = link.last_raw
        assert raw is not None
        f_cpu = harness.ready["f_cpu"]
        period_cycles = f_cpu * TICK_S
        report = {
            "tick_work_max_cycles": state["tick"]["work_max_cycles"],
            "tick_work_max_ms": state["tick"]["work_max_cycles"] / f_cpu * 1e3,
            "tick_period_min_cycles": state["tick"]["period_min_cycles"],
            "tick_period_max_cycles": state["tick"]["period_max_cycles"],
            "firmware_tick_max_us": raw.tick_max_us,
            "firmware_loop_max_us": raw.loop_max_us,
            "firmware_loop_max_cycles": raw.loop_max_us * f_cpu / 1e6,
            "period_cycles": period_cycles,
            "ticks": state["tick"]["count"],
        }
        timing_report_path.write_text(json.dumps(report, indent=2) + "\n")
        print("firmware loop timing:", json.dumps(report))
        assert report["tick_work_max_cycles"] < 0.1 * period_cycles
        assert raw.loop_max_us * 1e-6 < 0.1 * TICK_S
        # the harness's cycle count and the firmware's micros() tell the same story (4 us resolution)
        assert raw.tick_max_us * f_cpu / 1e6 == pytest.approx(report["tick_work_max_cycles"], rel=0.2)
        assert abs(state["tick"]["period_max_cycles"] - period_cycles) < 0.02 * period_cycles
    finally:
        link.close()


def test_realtime_step_and_reset_modes(make_harness):
    rt = make_harness(mode="realtime")
    t0_sim, t0_wall = rt.state()["t_s"], time.monotonic()
    state = rt.wait_event(lambda e: e["event"] == "state" and e["t_s"] >= t0_sim + 1.0, 10.0)
    wall = time.monotonic() - t0_wall
    # real time: never ahead of the wall clock (a little slack for pipes), behind only on a loaded machine
    assert state["t_s"] - t0_sim <= wall + 0.1
    assert wall < 5.0

    h = make_harness(mode="step", extra=["--state-period-s", "0"])
    t_start = h.state()["t_s"]
    h.send(cmd="step", dt_s=0.55)
    stepped = h.wait_event(lambda e: e["event"] == "stepped", 20.0)
    assert stepped["t_s"] == pytest.approx(t_start + 0.55, abs=0.002)
    assert stepped["tick"]["count"] == 5  # five control ticks in 0.55 s
    assert h.state()["t_s"] == stepped["t_s"]  # paused between steps
    h.command(cmd="reset")
    h.send(cmd="step", dt_s=0.35)
    stepped = h.wait_event(lambda e: e["event"] == "stepped", 20.0)
    assert stepped["resets"] == 1 and stepped["unexpected_resets"] == 0 and not stepped["crashed"]
    with pytest.raises(RuntimeError, match="unknown cmd"):
        h.command(cmd="fly")
