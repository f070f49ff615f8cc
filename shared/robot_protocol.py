"""The serial line protocol between the host (robot agent) and the robot's firmware, both directions.

The one codec used by the agent's serial link and by the firmware's tests (firmware/src/protocol.cpp is its
C++ twin; both check the golden lines of firmware/test/golden_lines.txt).

Framed protocol (the product's firmware). A frame is one text line::

    $BODY*CRC\\n

BODY is comma-separated printable ASCII whose first field is the message type; CRC is the CRC-32 (IEEE, as
``zlib.crc32``) of BODY in 8 upper-case hex digits. Numbers: integers ``-?\\d{1,10}``, decimals
``-?\\d{1,7}(\\.\\d{1,6})?``, never an exponent. The robot refuses host lines longer than 96 bytes.

Host to robot (seq: the host's sequence number, uint32, increasing; the robot drops stale or repeated ones)::

    $V,seq,u_mps,w_radps*CRC       velocity (4 decimals); |u| <= 2 m/s, |w| <= 60 rad/s
    $S,seq*CRC                     stop now
    $P,seq*CRC                     ping (answered by R)
    $C,seq,name,value*CRC          parameter: kc, ti (s, 0 = no integral), td (s), wd (watchdog, s)

Robot to host::

    $T,seq,t_ms,wl,wr,encl,encr,errl,errr,r0,r1,r2,r3,metal_level,metal,batt_v,link,wd,pwml,pwmr,
       rej_crc,rej_malformed,rej_long,rej_stale,rej_range,loop_max_us,tick_max_us,flags*CRC
                                   telemetry every 100 ms (one line; wheel speeds rad/s, wheel-forward
                                   encoder counts, ranges m with 0 = no echo, battery V, link 0 idle /
                                   1 connected / 2 lost, wd 0 idle / 1 active / 2 tripped, flags bit 0/1 =
                                   left/right wheel stalled)
    $R,host_seq,t_ms*CRC           pong
    $A,host_seq,code*CRC           parameter acknowledged (code 0)

Legacy protocol (the thesis firmware, SPEC section 6): the host sends ``u,w\\n`` (m/s, rad/s); every 100 ms
the robot sends two lines, measured u then measured w. No checksum, no sequence numbers: `LegacyPairer`
pairs the two lines by their arrival times.

Every decoding error raises `ProtocolError` with a message that names what was wrong.
"""

from __future__ import annotations

import re
import zlib
from dataclasses import dataclass, field

HOST_LINE_MAX_BYTES = 96  # the firmware's line buffer (cfg::kLineMaxBytes), newline excluded
ROBOT_LINE_MAX_BYTES = 200  # the firmware's longest output line (cfg::kTxLineMaxBytes)
RANGE_SENSORS = 4
PARAM_NAMES = ("kc", "ti", "td", "wd")
PARAM_LIMITS: dict[str, tuple[float, float]] = {
    "kc": (0.0, 100.0),
    "ti": (0.0, 1000.0),
    "td": (0.0, 100.0),
    "wd": (0.05, 10.0),
}
MAX_COMMAND_SPEED_MPS = 2.0
MAX_COMMAND_TURN_RADPS = 60.0
COMMAND_DECIMALS = 4
PARAM_DECIMALS = 6
LINK_STATES = ("idle", "connected", "lost")
WATCHDOG_STATES = ("idle", "active", "tripped")
FLAG_STALL_LEFT = 1
FLAG_STALL_RIGHT = 2
UINT32_MAX = 2**32 - 1

_INT = re.compile(r"-?[0-9]{1,10}")
_UINT = re.compile(r"[0-9]{1,10}")
_DECIMAL = re.compile(r"-?[0-9]{1,7}(\.[0-9]{1,6})?")
_HEX8 = re.compile(r"[0-9A-F]{8}")


class ProtocolError(ValueError):
    """A line that is not a valid message of the protocol (the message says why)."""


# ----------------------------------------------------------------------------------------------------------
# framing


def crc32_hex(body: str) -> str:
    """The frame checksum of BODY: CRC-32 (IEEE) in 8 upper-case hex digits."""
    return f"{zlib.crc32(body.encode('ascii')) & 0xFFFFFFFF:08X}"


def frame(body: str) -> bytes:
    """``$BODY*CRC\\n`` for a body of printable ASCII without ``$``, ``*`` or a newline."""
    if any(c in body for c in "$*\r\n") or not body.isascii() or not body.isprintable():
        raise ProtocolError(f"body {body!r} has a character a frame cannot carry")
    return f"${body}*{crc32_hex(body)}\n".encode("ascii")


def _strip_line_end(text: str) -> str:
    """Drop one trailing newline and then one CR, as the firmware does (any other CR is data)."""
    if text.endswith("\n"):
        text = text[:-1]
    if text.endswith("\r"):
        text = text[:-1]
    return text


def unframe(line: bytes | str) -> list[str]:
    """The fields of one framed line (trailing CR/LF allowed), its checksum verified."""
    if isinstance(line, bytes):
        try:
            text = line.decode("ascii")
        except UnicodeDecodeError:
            raise ProtocolError("line has non-ASCII bytes") from None
    else:
        text = line
    text = _strip_line_end(text)
    if not text.startswith("$"):
        raise ProtocolError(f"line does not start with '$': {text[:40]!r}")
    if len(text) < 11 or text[-9] != "*":
        raise ProtocolError(f"line has no '*CRC' trailer: {text[:40]!r}")
    if not text.isprintable():
        raise ProtocolError("line has non-printable characters")
    body, crc = text[1:-9], text[-8:]
    if "$" in body or "*" in body:
        raise ProtocolError("'$' or '*' inside the body")
    if not _HEX8.fullmatch(crc):
        raise ProtocolError(f"checksum {crc!r} is not 8 upper-case hex digits")
    if crc32_hex(body) != crc:
        raise ProtocolError(f"checksum mismatch: line says {crc}, body gives {crc32_hex(body)}")
    return body.split(",")


def _uint(text: str, what: str, hi: int = UINT32_MAX) -> int:
    if not _UINT.fullmatch(text) or int(text) > hi:
        raise ProtocolError(f"{what}: expected an unsigned integer up to {hi}, got {text!r}")
    return int(text)


def _int(text: str, what: str) -> int:
    if not _INT.fullmatch(text) or not -(2**31) <= int(text) < 2**31:
        raise ProtocolError(f"{what}: expected a 32-bit integer, got {text!r}")
    return int(text)


def _dec(text: str, what: str) -> float:
    if not _DECIMAL.fullmatch(text):
        raise ProtocolError(f"{what}: expected a decimal like -12.345, got {text!r}")
    return float(text)


def _fmt(value: float, decimals: int) -> str:
    """Fixed-point text the firmware parses (at most 7 integer digits)."""
    text = f"{value:.{decimals}f}"
    if text.startswith("-") and float(text) == 0.0:
        text = text[1:]
    return text


def quantize(value: float, decimals: int) -> float:
    """What a value becomes after a trip through the line format with `decimals` digits."""
    return float(_fmt(value, decimals))


# ----------------------------------------------------------------------------------------------------------
# host -> robot


@dataclass(frozen=True)
class Velocity:
    seq: int
    u_mps: float
    w_radps: float


@dataclass(frozen=True)
class Stop:
    seq: int


@dataclass(frozen=True)
class Ping:
    seq: int


@dataclass(frozen=True)
class SetParam:
    """kc (gain), ti and td (seconds), wd (the command watchdog, seconds)."""

    seq: int
    name: str
    value: float


HostMessage = Velocity | Stop | Ping | SetParam


def _check_seq(seq: int) -> None:
    if not isinstance(seq, int) or not 0 <= seq <= UINT32_MAX:
        raise ProtocolError(f"seq {seq!r} is not a uint32")


def encode_host(msg: HostMessage) -> bytes:
    """One framed host line; values beyond the firmware's limits raise ProtocolError (never sent)."""
    _check_seq(msg.seq)
    if isinstance(msg, Velocity):
        if not abs(msg.u_mps) <= MAX_COMMAND_SPEED_MPS or not abs(msg.w_radps) <= MAX_COMMAND_TURN_RADPS:
            raise ProtocolError(f"velocity ({msg.u_mps}, {msg.w_radps}) beyond the firmware's limits")
        body = f"V,{msg.seq},{_fmt(msg.u_mps, COMMAND_DECIMALS)},{_fmt(msg.w_radps, COMMAND_DECIMALS)}"
    elif isinstance(msg, Stop):
        body = f"S,{msg.seq}"
    elif isinstance(msg, Ping):
        body = f"P,{msg.seq}"
    elif isinstance(msg, SetParam):
        if msg.name not in PARAM_LIMITS:
            raise ProtocolError(f"unknown parameter {msg.name!r} (known: {', '.join(PARAM_NAMES)})")
        lo, hi = PARAM_LIMITS[msg.name]
        if not lo <= msg.value <= hi:
            raise ProtocolError(f"parameter {msg.name} = {msg.value} outside [{lo}, {hi}]")
        body = f"C,{msg.seq},{msg.name},{_fmt(msg.value, PARAM_DECIMALS)}"
    else:
        raise ProtocolError(f"not a host message: {msg!r}")
    return frame(body)


def decode_host(line: bytes | str) -> HostMessage:
    """A host line as the firmware reads it (same grammar and limits)."""
    text = line.decode("ascii", "replace") if isinstance(line, bytes) else line
    if len(_strip_line_end(text)) > HOST_LINE_MAX_BYTES:
        raise ProtocolError(f"host line longer than {HOST_LINE_MAX_BYTES} bytes")
    f = unframe(line)
    kind, args = f[0], f[1:]
    if not args:
        raise ProtocolError(f"message {kind!r} has no sequence number")
    seq = _uint(args[0], "seq")
    if kind == "V":
        if len(args) != 3:
            raise ProtocolError(f"V expects seq,u,w; got {len(args)} fields")
        u, w = _dec(args[1], "u_mps"), _dec(args[2], "w_radps")
        if abs(u) > MAX_COMMAND_SPEED_MPS or abs(w) > MAX_COMMAND_TURN_RADPS:
            raise ProtocolError(f"velocity ({u}, {w}) beyond the firmware's limits")
        return Velocity(seq, u, w)
    if kind in ("S", "P"):
        if len(args) != 1:
            raise ProtocolError(f"{kind} expects only seq; got {len(args)} fields")
        return Stop(seq) if kind == "S" else Ping(seq)
    if kind == "C":
        if len(args) != 3:
            raise ProtocolError(f"C expects seq,name,value; got {len(args)} fields")
        name, value = args[1], _dec(args[2], "value")
        if name not in PARAM_LIMITS:
            raise ProtocolError(f"unknown parameter {name!r} (known: {', '.join(PARAM_NAMES)})")
        lo, hi = PARAM_LIMITS[name]
        if not lo <= value <= hi:
            raise ProtocolError(f"parameter {name} = {value} outside [{lo}, {hi}]")
        return SetParam(seq, name, value)
    raise ProtocolError(f"unknown host message type {kind!r} (known: V, S, P, C)")


# ----------------------------------------------------------------------------------------------------------
# robot -> host


@dataclass(frozen=True)
class Rejected:
    """The firmware's counts of refused host lines, by reason."""

    bad_checksum: int = 0
    malformed: int = 0
    too_long: int = 0
    stale_seq: int = 0
    out_of_range: int = 0

    @property
    def total(self) -> int:
        return self.bad_checksum + self.malformed + self.too_long + self.stale_seq + self.out_of_range


@dataclass(frozen=True)
class RobotTelemetry:
    """One firmware telemetry line, in its own units (SI; counts; microseconds)."""

    seq: int
    time_ms: int
    wheel_l_radps: float
    wheel_r_radps: float
    enc_l: int
    enc_r: int
    enc_err_l: int
    enc_err_r: int
    ranges_m: tuple[float, ...]  # 0 = no echo
    metal_level: float  # 0..1
    metal: bool
    battery_v: float
    link: str  # LINK_STATES
    watchdog: str  # WATCHDOG_STATES
    pwm_l: int
    pwm_r: int
    rejected: Rejected = field(default_factory=Rejected)
    loop_max_us: int = 0
    tick_max_us: int = 0
    flags: int = 0

    @property
    def watchdog_tripped(self) -> bool:
        return self.watchdog == "tripped"

    @property
    def stall_left(self) -> bool:
        return bool(self.flags & FLAG_STALL_LEFT)

    @property
    def stall_right(self) -> bool:
        return bool(self.flags & FLAG_STALL_RIGHT)


@dataclass(frozen=True)
class Pong:
    host_seq: int
    time_ms: int


@dataclass(frozen=True)
class Ack:
    host_seq: int
    code: int


RobotMessage = RobotTelemetry | Pong | Ack

TELEMETRY_FIELDS = 28  # including the type: keep in step with proto::format_telemetry


def encode_robot(msg: RobotMessage) -> bytes:
    """One framed robot line (the firmware's formatting: 3 decimals, battery 2)."""
    if isinstance(msg, RobotTelemetry):
        if len(msg.ranges_m) != RANGE_SENSORS:
            raise ProtocolError(f"telemetry needs {RANGE_SENSORS} ranges, got {len(msg.ranges_m)}")
        r = msg.rejected
        parts = [
            "T",
            str(msg.seq),
            str(msg.time_ms),
            _fmt(msg.wheel_l_radps, 3),
            _fmt(msg.wheel_r_radps, 3),
            str(msg.enc_l),
            str(msg.enc_r),
            str(msg.enc_err_l),
            str(msg.enc_err_r),
            *(_fmt(x, 3) for x in msg.ranges_m),
            _fmt(msg.metal_level, 3),
            "1" if msg.metal else "0",
            _fmt(msg.battery_v, 2),
            str(LINK_STATES.index(msg.link)),
            str(WATCHDOG_STATES.index(msg.watchdog)),
            str(msg.pwm_l),
            str(msg.pwm_r),
            str(r.bad_checksum),
            str(r.malformed),
            str(r.too_long),
            str(r.stale_seq),
            str(r.out_of_range),
            str(msg.loop_max_us),
            str(msg.tick_max_us),
            str(msg.flags),
        ]
        return frame(",".join(parts))
    if isinstance(msg, Pong):
        return frame(f"R,{msg.host_seq},{msg.time_ms}")
    if isinstance(msg, Ack):
        return frame(f"A,{msg.host_seq},{msg.code}")
    raise ProtocolError(f"not a robot message: {msg!r}")


def _choice(text: str, names: tuple[str, ...], what: str) -> str:
    if not _UINT.fullmatch(text) or int(text) >= len(names):
        raise ProtocolError(f"{what}: expected 0..{len(names) - 1}, got {text!r}")
    return names[int(text)]


def decode_robot(line: bytes | str) -> RobotMessage:
    """One robot line: telemetry, pong or ack."""
    if len(line) > ROBOT_LINE_MAX_BYTES + 2:
        raise ProtocolError(f"robot line longer than {ROBOT_LINE_MAX_BYTES} bytes")
    f = unframe(line)
    kind = f[0]
    if kind == "T":
        if len(f) != TELEMETRY_FIELDS:
            raise ProtocolError(f"telemetry expects {TELEMETRY_FIELDS} fields, got {len(f)}")
        pwm_l, pwm_r = _int(f[18], "pwm_l"), _int(f[19], "pwm_r")
        if abs(pwm_l) > 255 or abs(pwm_r) > 255:
            raise ProtocolError(f"pwm ({pwm_l}, {pwm_r}) beyond +-255")
        metal_level = _dec(f[13], "metal_level")
        if not 0.0 <= metal_level <= 1.0:
            raise ProtocolError(f"metal_level {metal_level} outside 0..1")
        ranges = tuple(_dec(x, f"range[{i}]") for i, x in enumerate(f[9:13]))
        if any(r < 0 for r in ranges):
            raise ProtocolError(f"negative range in {ranges}")
        battery = _dec(f[15], "battery_v")
        if battery < 0:
            raise ProtocolError(f"negative battery voltage {battery}")
        return RobotTelemetry(
            seq=_uint(f[1], "seq"),
            time_ms=_uint(f[2], "time_ms"),
            wheel_l_radps=_dec(f[3], "wheel_l_radps"),
            wheel_r_radps=_dec(f[4], "wheel_r_radps"),
            enc_l=_int(f[5], "enc_l"),
            enc_r=_int(f[6], "enc_r"),
            enc_err_l=_uint(f[7], "enc_err_l", hi=65535),
            enc_err_r=_uint(f[8], "enc_err_r", hi=65535),
            ranges_m=ranges,
            metal_level=metal_level,
            metal=_choice(f[14], ("0", "1"), "metal") == "1",
            battery_v=battery,
            link=_choice(f[16], LINK_STATES, "link"),
            watchdog=_choice(f[17], WATCHDOG_STATES, "watchdog"),
            pwm_l=pwm_l,
            pwm_r=pwm_r,
            rejected=Rejected(*(_uint(x, "rejected", hi=65535) for x in f[20:25])),
            loop_max_us=_uint(f[25], "loop_max_us"),
            tick_max_us=_uint(f[26], "tick_max_us"),
            flags=_uint(f[27], "flags", hi=255),
        )
    if kind == "R":
        if len(f) != 3:
            raise ProtocolError(f"pong expects host_seq,t_ms; got {len(f) - 1} fields")
        return Pong(_uint(f[1], "host_seq"), _uint(f[2], "time_ms"))
    if kind == "A":
        if len(f) != 3:
            raise ProtocolError(f"ack expects host_seq,code; got {len(f) - 1} fields")
        return Ack(_uint(f[1], "host_seq"), _uint(f[2], "code", hi=255))
    raise ProtocolError(f"unknown robot message type {kind!r} (known: T, R, A)")


# ----------------------------------------------------------------------------------------------------------
# bytes to lines


class LineSplitter:
    """Bytes to lines with a bounded buffer: a line longer than `max_bytes` is dropped whole and counted."""

    def __init__(self, max_bytes: int = ROBOT_LINE_MAX_BYTES):
        self.max_bytes = max_bytes
        self.too_long = 0
        self._buf = bytearray()
        self._overflow = False

    def feed(self, data: bytes) -> list[bytes]:
        """The complete lines (without CR/LF) that `data` finishes; empty lines are skipped."""
        out: list[bytes] = []
        parts = data.split(b"\n")
        for i, chunk in enumerate(parts):
            self._add(chunk)
            if i < len(parts) - 1:
                line = self._end()
                if line:
                    out.append(line)
        return out

    def _add(self, chunk: bytes) -> None:
        if self._overflow:
            return
        self._buf += chunk
        if len(self._buf) > self.max_bytes:
            self._overflow = True
            self._buf.clear()

    def _end(self) -> bytes | None:
        overflow, line = self._overflow, bytes(self._buf).rstrip(b"\r")
        self._buf.clear()
        self._overflow = False
        if overflow:
            self.too_long += 1
            return None
        return line


# ----------------------------------------------------------------------------------------------------------
# the thesis legacy protocol (SPEC section 6)

LEGACY_DECIMALS = 4


def encode_legacy_command(u_mps: float, w_radps: float) -> bytes:
    """``u,w\\n`` as the thesis firmware reads it."""
    if not abs(u_mps) <= MAX_COMMAND_SPEED_MPS or not abs(w_radps) <= MAX_COMMAND_TURN_RADPS:
        raise ProtocolError(f"velocity ({u_mps}, {w_radps}) beyond the firmware's limits")
    return f"{_fmt(u_mps, LEGACY_DECIMALS)},{_fmt(w_radps, LEGACY_DECIMALS)}\n".encode("ascii")


def decode_legacy_command(line: bytes | str) -> tuple[float, float]:
    """(u, w) from a legacy command line (the firmware's grammar)."""
    text = line.decode("ascii", "replace") if isinstance(line, bytes) else line
    parts = text.rstrip("\r\n").split(",")
    if len(parts) != 2:
        raise ProtocolError(f"legacy command expects 'u,w', got {text[:40]!r}")
    u, w = _dec(parts[0], "u_mps"), _dec(parts[1], "w_radps")
    if abs(u) > MAX_COMMAND_SPEED_MPS or abs(w) > MAX_COMMAND_TURN_RADPS:
        raise ProtocolError(f"velocity ({u}, {w}) beyond the firmware's limits")
    return u, w


def decode_legacy_value(line: bytes | str) -> float:
    """One legacy report line: a plain decimal (the thesis firmware's Serial.println of a float)."""
    text = line.decode("ascii", "replace") if isinstance(line, bytes) else line
    text = text.strip()
    if not re.fullmatch(r"[-+]?[0-9]{1,7}(\.[0-9]{1,6})?", text):
        raise ProtocolError(f"legacy report line is not a number: {text[:40]!r}")
    return float(text)


class LegacyPairer:
    """Pairs the legacy report's two lines (u then w): a report's lines come back to back, reports 100 ms
    apart, so a line that arrives more than `gap_s` after an unpaired one starts a new report."""

    def __init__(self, gap_s: float = 0.05):
        self.gap_s = gap_s
        self._pending: tuple[float, float] | None = None  # (u, arrival time)
        self.dropped = 0

    def feed(self, value: float, t_s: float) -> tuple[float, float] | None:
        """(u, w) when `value` completes a report, else None."""
        if self._pending is not None and t_s - self._pending[1] <= self.gap_s:
            u = self._pending[0]
            self._pending = None
            return u, value
        if self._pending is not None:
            self.dropped += 1
        self._pending = (value, t_s)
        return None
