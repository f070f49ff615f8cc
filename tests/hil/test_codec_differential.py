"""Differential test: the firmware's own line parser (firmware/src/protocol.cpp, built as build/parse_cli)
and the host codec (shared/robot_protocol.py) must agree on every byte stream: valid lines, mutated lines,
stray CRs, over-long lines, garbage."""

from __future__ import annotations

import math
import subprocess

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shared import robot_protocol as rp

seqs = st.integers(min_value=0, max_value=rp.UINT32_MAX)


@st.composite
def host_lines(draw) -> bytes:
    kind = draw(st.sampled_from("VSPC"))
    seq = draw(seqs)
    if kind == "V":
        m = rp.Velocity(seq, draw(st.floats(-2, 2)), draw(st.floats(-60, 60)))
    elif kind == "S":
        m = rp.Stop(seq)
    elif kind == "P":
        m = rp.Ping(seq)
    else:
        name = draw(st.sampled_from(rp.PARAM_NAMES))
        m = rp.SetParam(seq, name, draw(st.floats(*rp.PARAM_LIMITS[name])))
    return rp.encode_host(m)


@st.composite
def mutated(draw) -> bytes:
    b = bytearray(draw(host_lines()))
    for _ in range(draw(st.integers(1, 3))):
        i = draw(st.integers(0, len(b) - 1))
        op = draw(st.sampled_from(["flip", "delete", "insert", "cr"]))
        if op == "flip":
            b[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "delete" and len(b) > 1:
            del b[i]
        elif op == "insert":
            b.insert(i, draw(st.integers(0, 255)))
        else:
            b.insert(i, 13)
    return bytes(b)


def raw_frame(body: str) -> bytes:
    """A correctly checksummed frame around any body (edge cases of the field grammar)."""
    return f"${body}*{rp.crc32_hex(body)}\n".encode()


bodies = st.one_of(
    st.from_regex(r"V,[0-9]{1,11},-?[0-9]{0,8}(\.[0-9]{0,7})?,-?[0-9]{1,3}(\.[0-9]{1,7})?", fullmatch=True),
    st.from_regex(r"C,[0-9]{1,3},(kc|ti|td|wd|xx),-?[0-9]{1,5}(\.[0-9]{1,6})?", fullmatch=True),
    st.from_regex(r"[SPVCQ],[0-9+-]{0,11}(,[0-9.]{0,4})?", fullmatch=True),
)

chunks = st.one_of(
    host_lines(),
    mutated(),
    bodies.map(raw_frame),
    st.binary(max_size=40),
    st.just(b"\r\n"),
    st.just(b"x" * 95 + b"\r\n"),
    st.just(b"x" * 97 + b"\n"),
    host_lines().map(lambda line: line[:-1] + b"\r\r\n"),
)


def host_verdicts(stream: bytes) -> list[tuple]:
    """What the host codec says about each line the robot's assembler would complete."""
    out: list[tuple] = []
    for piece in stream.split(b"\n")[:-1]:
        line = piece[:-1] if piece.endswith(b"\r") else piece
        if not line:
            continue
        if len(line) > rp.HOST_LINE_MAX_BYTES:
            out.append(("REJ",))
            continue
        try:
            m = rp.decode_host(piece)  # it drops the one CR before the newline itself
        except rp.ProtocolError:
            out.append(("REJ",))
            continue
        if isinstance(m, rp.Velocity):
            out.append(("V", m.seq, m.u_mps, m.w_radps))
        elif isinstance(m, rp.SetParam):
            out.append(("C", m.seq, m.name, m.value))
        else:
            out.append(("S" if isinstance(m, rp.Stop) else "P", m.seq))
    return out


def firmware_verdicts(cli, stream: bytes) -> list[tuple]:
    r = subprocess.run([str(cli)], input=stream, capture_output=True, timeout=10, check=True)
    out: list[tuple] = []
    for row in r.stdout.decode().splitlines():
        f = row.split()
        if f[0] == "REJ":
            out.append(("REJ",))
        elif f[1] == "V":
            out.append(("V", int(f[2]), float(f[3]), float(f[4])))
        elif f[1] == "C":
            out.append(("C", int(f[2]), f[3], float(f[4])))
        else:
            out.append((f[1], int(f[2])))
    return out


def same(a: tuple, b: tuple) -> bool:
    if len(a) != len(b) or a[:2] != b[:2]:
        return False
    for x, y in zip(a[2:], b[2:], strict=True):
        if isinstance(x, float):
            if not math.isclose(x, y, rel_tol=1e-6, abs_tol=1e-6):  # float32 on the robot
                return False
        elif x != y:
            return False
    return True


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(chunks, min_size=1, max_size=12))
def test_firmware_and_host_agree_on_every_line(parse_cli, parts):
    stream = b"".join(parts) + b"\n"
    host = host_verdicts(stream)
    fw = firmware_verdicts(parse_cli, stream)
    assert len(host) == len(fw), (stream, host, fw)
    for h, f in zip(host, fw, strict=True):
        assert same(h, f), (stream, h, f)
