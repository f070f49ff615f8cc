"""The serial line codec (shared/robot_protocol.py) and the SerialLink over a real pty (no firmware)."""

from __future__ import annotations

import contextlib
import math
import os
import select
import time
import tty
import zlib
from pathlib import Path

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from shared import robot_protocol as rp
from shared.kinematics import RobotProfile, wheels_from_uw

GOLDEN = Path(__file__).resolve().parents[2] / "firmware" / "test" / "golden_lines.txt"

seqs = st.integers(min_value=0, max_value=rp.UINT32_MAX)
speeds = st.floats(min_value=-rp.MAX_COMMAND_SPEED_MPS, max_value=rp.MAX_COMMAND_SPEED_MPS, allow_nan=False)
turns = st.floats(min_value=-rp.MAX_COMMAND_TURN_RADPS, max_value=rp.MAX_COMMAND_TURN_RADPS, allow_nan=False)


@st.composite
def host_messages(draw):
    kind = draw(st.sampled_from(["V", "S", "P", "C"]))
    seq = draw(seqs)
    if kind == "V":
        return rp.Velocity(seq, draw(speeds), draw(turns))
    if kind == "S":
        return rp.Stop(seq)
    if kind == "P":
        return rp.Ping(seq)
    name = draw(st.sampled_from(rp.PARAM_NAMES))
    lo, hi = rp.PARAM_LIMITS[name]
    return rp.SetParam(seq, name, draw(st.floats(min_value=lo, max_value=hi)))


def dec(lo: float, hi: float):
    return st.floats(min_value=lo, max_value=hi, allow_nan=False)


@st.composite
def telemetry(draw):
    u16 = st.integers(0, 65535)
    i32 = st.integers(-(2**31), 2**31 - 1)
    return rp.RobotTelemetry(
        seq=draw(seqs),
        time_ms=draw(seqs),
        wheel_l_radps=draw(dec(-100, 100)),
        wheel_r_radps=draw(dec(-100, 100)),
        enc_l=draw(i32),
        enc_r=draw(i32),
        enc_err_l=draw(u16),
        enc_err_r=draw(u16),
        ranges_m=tuple(draw(st.lists(dec(0, 4), min_size=4, max_size=4))),
        metal_level=draw(dec(0, 1)),
        metal=draw(st.booleans()),
        battery_v=draw(dec(0, 15)),
        link=draw(st.sampled_from(rp.LINK_STATES)),
        watchdog=draw(st.sampled_from(rp.WATCHDOG_STATES)),
        pwm_l=draw(st.integers(-255, 255)),
        pwm_r=draw(st.integers(-255, 255)),
        rejected=rp.Rejected(*draw(st.lists(u16, min_size=5, max_size=5))),
        loop_max_us=draw(seqs),
        tick_max_us=draw(seqs),
        flags=draw(st.integers(0, 255)),
    )


def quantized_host(m):
    if isinstance(m, rp.Velocity):
        return rp.Velocity(m.seq, rp.quantize(m.u_mps, 4), rp.quantize(m.w_radps, 4))
    if isinstance(m, rp.SetParam):
        return rp.SetParam(m.seq, m.name, rp.quantize(m.value, 6))
    return m


@given(host_messages())
def test_host_round_trip(m):
    line = rp.encode_host(m)
    assert line.endswith(b"\n") and len(line) - 1 <= rp.HOST_LINE_MAX_BYTES
    assert rp.decode_host(line) == quantized_host(m)
    assert rp.encode_host(rp.decode_host(line)) == line  # canonical


@given(telemetry())
def test_telemetry_round_trip(t):
    line = rp.encode_robot(t)
    assert len(line) - 1 <= rp.ROBOT_LINE_MAX_BYTES
    back = rp.decode_robot(line)
    assert isinstance(back, rp.RobotTelemetry)
    assert rp.encode_robot(back) == line
    assert back.seq == t.seq and back.enc_l == t.enc_l and back.rejected == t.rejected
    assert math.isclose(back.wheel_l_radps, t.wheel_l_radps, abs_tol=5e-4)
    assert all(math.isclose(a, b, abs_tol=5e-4) for a, b in zip(back.ranges_m, t.ranges_m, strict=True))
    assert back.watchdog_tripped == (t.watchdog == "tripped")


@given(seqs, seqs, st.integers(0, 255))
def test_pong_and_ack_round_trip(a, b, code):
    assert rp.decode_robot(rp.encode_robot(rp.Pong(a, b))) == rp.Pong(a, b)
    assert rp.decode_robot(rp.encode_robot(rp.Ack(a, code))) == rp.Ack(a, code)


@settings(max_examples=300)
@given(st.binary(max_size=300))
def test_garbage_raises_only_protocol_error(data):
    for decode in (rp.decode_host, rp.decode_robot, rp.decode_legacy_value, rp.decode_legacy_command):
        with contextlib.suppress(rp.ProtocolError):
            decode(data)


@settings(max_examples=500)
@given(host_messages(), st.data())
def test_mutated_frames_are_rejected(m, data):
    line = bytearray(rp.encode_host(m)[:-1])
    op = data.draw(st.sampled_from(["flip", "delete", "insert", "swap"]))
    i = data.draw(st.integers(0, len(line) - 1))
    if op == "flip":
        line[i] ^= 1 << data.draw(st.integers(0, 7))
    elif op == "delete":
        del line[i]
    elif op == "insert":
        line.insert(i, data.draw(st.integers(0, 255)))
    else:
        j = i + 1 if i + 1 < len(line) else i - 1
        assume(line[i] != line[j])
        line[i], line[j] = line[j], line[i]
    with pytest.raises(rp.ProtocolError):
        rp.decode_host(bytes(line))


def test_errors_say_what_is_wrong():
    good = rp.encode_host(rp.Velocity(3, 0.1, 0.2))
    with pytest.raises(rp.ProtocolError, match="checksum mismatch"):
        rp.decode_host(good.replace(b"0.1000", b"0.1001"))
    with pytest.raises(rp.ProtocolError, match="does not start"):
        rp.decode_host(b"V,1,0,0*00000000")
    with pytest.raises(rp.ProtocolError, match="beyond"):
        rp.encode_host(rp.Velocity(1, 3.0, 0.0))
    with pytest.raises(rp.ProtocolError, match="unknown parameter"):
        rp.encode_host(rp.SetParam(1, "kp", 1.0))
    body = "T,1,2"
    with pytest.raises(rp.ProtocolError, match="28 fields"):
        rp.decode_robot(f"${body}*{zlib.crc32(body.encode()):08X}")
    with pytest.raises(rp.ProtocolError, match="longer than"):
        rp.decode_host(b"$" + b"x" * 200)


def test_golden_lines_shared_with_the_firmware():
    checked = 0
    for row in GOLDEN.read_text().splitlines():
        if not row or row.startswith("#"):
            continue
        kind, line, *fields = row.split()
        if kind == "H":
            m = rp.decode_host(line)
            assert rp.encode_host(m).decode().strip() == line
            assert m.seq == int(fields[1])
            if fields[0] == "V":
                assert (m.u_mps, m.w_radps) == (float(fields[2]), float(fields[3]))
        else:
            m = rp.decode_robot(line)
            assert rp.encode_robot(m).decode().strip() == line
        checked += 1
    assert checked >= 10


def test_line_splitter_bounds_and_crlf():
    s = rp.LineSplitter(max_bytes=10)
    assert s.feed(b"ab") == []
    assert s.feed(b"c\r\n\nde") == [b"abc"]
    assert s.feed(b"f" * 20 + b"\nxy\n") == [b"xy"]
    assert s.too_long == 1


def test_legacy_codec_and_pairing():
    assert rp.encode_legacy_command(0.2, -0.5) == b"0.2000,-0.5000\n"
    assert rp.decode_legacy_command(b"0.2,-0.5\n") == (0.2, -0.5)
    assert rp.decode_legacy_value(b"-0.125\r") == -0.125
    with pytest.raises(rp.ProtocolError):
        rp.decode_legacy_value(b"0.1,0.2")
    p = rp.LegacyPairer(gap_s=0.05)
    assert p.feed(0.5, 0.00) is None  # a stray w: the report's u was missed
    assert p.feed(0.1, 0.10) is None  # next report's u, after a gap: the stray is dropped
    assert p.feed(0.5, 0.101) == (0.1, 0.5)
    assert p.dropped == 1


# ----------------------------------------------------------------------------------------------------------
# SerialLink over a pty, the test playing the robot


@pytest.fixture
def pty_pair():
    master, slave = os.openpty()
    tty.setraw(slave)
    yield master, os.ttyname(slave)
    os.close(master)
    os.close(slave)


def read_until(fd: int, n_lines: int, timeout_s: float = 2.0) -> list[bytes]:
    deadline = time.monotonic() + timeout_s
    buf = b""
    while buf.count(b"\n") < n_lines and time.monotonic() < deadline:
        r, _, _ = select.select([fd], [], [], 0.05)
        if r:
            buf += os.read(fd, 4096)
    return [x for x in buf.split(b"\n") if x]


def test_serial_link_framed(pty_pair):
    from services.robot_agent.serial_link import SerialLink

    master, path = pty_pair
    profile = RobotProfile()
    link = SerialLink(path, "r1", profile)
    try:
        t = rp.RobotTelemetry(
            7,
            700,
            1.5,
            -2.5,
            10,
            -20,
            1,
            2,
            (0.5, 0.0, 1.0, 2.0),
            0.8,
            True,
            11.5,
            "connected",
            "tripped",
            0,
            0,
            rp.Rejected(1, 1, 1, 1, 1),
        )
        os.write(master, b"garbage\n" + rp.encode_robot(t)[:-3] + b"00\n" + rp.encode_robot(t))
        tel = link.read_telemetry(2.0)
        assert tel is not None
        assert (tel.robot, tel.tick, tel.stamp_s) == ("r1", 7, 0.7)
        assert (tel.wheel_l_radps, tel.wheel_r_radps, tel.enc_l, tel.enc_r, tel.enc_errors) == (
            1.5,
            -2.5,
            10,
            -20,
            3,
        )
        assert tel.ranges_m == (0.5, 0.0, 1.0, 2.0) and tel.metal and tel.metal_level == 0.8
        assert tel.watchdog_tripped and tel.rejected_lines == 5 and tel.battery_v == 11.5
        assert link.stats["lines_rejected"] == 2 and link.stats["lines_ok"] == 1
        assert link.read_telemetry(0.05) is None

        link.send_command(0.2, 0.5)
        link.send_command(5.0, 0.0)  # beyond the wheels' limit: scaled, never refused
        link.stop()
        lines = read_until(master, 4)
        msgs = [rp.decode_host(x) for x in lines if x.startswith(b"$")]
        assert msgs[0] == rp.Velocity(1, 0.2, 0.5)
        assert isinstance(msgs[1], rp.Velocity) and math.isclose(
            msgs[1].u_mps, profile.max_wheel_linear_mps, abs_tol=1e-4
        )
        assert msgs[2] == rp.Stop(3)
    finally:
        link.close()


def test_serial_link_legacy(pty_pair):
    from services.robot_agent.serial_link import SerialLink

    master, path = pty_pair
    profile = RobotProfile()
    link = SerialLink(path, "r2", profile, legacy=True)
    try:
        os.write(master, b"0.100\r\n0.500\r\n")
        tel = link.read_telemetry(2.0)
        assert tel is not None
        wr, wl = wheels_from_uw(0.1, 0.5, profile)
        assert math.isclose(tel.wheel_r_radps, wr) and math.isclose(tel.wheel_l_radps, wl)
        link.send_command(0.1, 0.5)
        assert b"0.1000,0.5000" in read_until(master, 2)
    finally:
        link.close()
