"""The robot's firmware over a serial port (an HC-05 rfcomm device, a USB adapter, or simavr's pty).

Framed protocol by default (shared/robot_protocol.py); `legacy=True` speaks the thesis protocol of SPEC
section 6 and derives wheel speeds from the measured (u, w) it reports. Lines that do not decode (garbled, bad
checksum, too long) are dropped and counted in `stats`; they never raise.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable

import serial

from shared import robot_protocol as rp
from shared.kinematics import RobotProfile, limit_wheels, wheels_from_uw
from shared.messages import Telemetry

log = logging.getLogger("swarm.agent.serial")

READ_CHUNK_BYTES = 4096
POLL_S = 0.01  # longest single blocking read: keeps every deadline within 10 ms


class SerialLink:
    """One robot's serial port: `read_telemetry` once per tick, `send_command` to answer it."""

    def __init__(
        self,
        port: str,
        robot_id: str,
        profile: RobotProfile,
        *,
        legacy: bool = False,
        baud: int = 115200,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.port = port
        self.robot_id = robot_id
        self.profile = profile
        self.legacy = legacy
        self._clock = clock
        self._serial = serial.Serial(port, baud, timeout=POLL_S, write_timeout=1.0)
        self._splitter = rp.LineSplitter(rp.ROBOT_LINE_MAX_BYTES)
        self._ready: deque[Telemetry] = deque()
        self._pairer = rp.LegacyPairer()
        self._legacy_tick = 0
        self._t0 = clock()
        self._seq = 0
        self._last_seq: int | None = None
        self.last_raw: rp.RobotTelemetry | None = None
        self.pongs: dict[int, int] = {}  # host seq -> robot time_ms
        self.acks: dict[int, int] = {}  # host seq -> code
        self.stats: dict[str, int] = {
            "lines_ok": 0,
            "lines_rejected": 0,
            "lines_too_long": 0,
            "bytes_in": 0,
            "bytes_out": 0,
            "telemetry": 0,
            "telemetry_gaps": 0,  # telemetry sequence numbers skipped (lost lines)
        }
        # end whatever partial line the port held, so the first command is read whole
        self._write(b"\n")

    # ------------------------------------------------------------------------------------------------------
    # host -> robot

    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & rp.UINT32_MAX
        return self._seq

    def _write(self, data: bytes) -> None:
        self._serial.write(data)
        self.stats["bytes_out"] += len(data)

    def send_command(self, u_mps: float, w_radps: float) -> None:
        """Body speeds (m/s, rad/s), limited so no wheel exceeds the profile's maximum."""
        u, w = limit_wheels(float(u_mps), float(w_radps), self.profile)
        u = max(-rp.MAX_COMMAND_SPEED_MPS, min(rp.MAX_COMMAND_SPEED_MPS, u))
        w = max(-rp.MAX_COMMAND_TURN_RADPS, min(rp.MAX_COMMAND_TURN_RADPS, w))
        if self.legacy:
            self._write(rp.encode_legacy_command(u, w))
        else:
            self._write(rp.encode_host(rp.Velocity(self._next_seq(), u, w)))

    def stop(self) -> None:
        """Stop the wheels now (legacy: a zero command)."""
        if self.legacy:
            self._write(rp.encode_legacy_command(0.0, 0.0))
        else:
            self._write(rp.encode_host(rp.Stop(self._next_seq())))

    def ping(self) -> int:
        """Send a ping; the robot's answer lands in `pongs[seq]`. Returns the seq (framed protocol only)."""
        seq = self._next_seq()
        self._write(rp.encode_host(rp.Ping(seq)))
        return seq

    def set_param(self, name: str, value: float) -> int:
        """Set a firmware parameter (kc, ti, td, wd); the answer lands in `acks[seq]`. Returns the seq."""
        seq = self._next_seq()
        self._write(rp.encode_host(rp.SetParam(seq, name, value)))
        return seq

    def send_raw(self, data: bytes) -> None:
        """Bytes as they are (tests: garbage, mutated lines)."""
        self._write(data)

    # ------------------------------------------------------------------------------------------------------
    # robot -> host

    def read_telemetry(self, timeout_s: float) -> Telemetry | None:
        """The oldest telemetry not yet returned, waiting up to `timeout_s`; None when none came."""
        deadline = self._clock() + max(0.0, timeout_s)
        while not self._ready:
            self._pump()
            if self._ready or self._clock() >= deadline:
                break
        return self._ready.popleft() if self._ready else None

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Read (and queue telemetry) until `predicate()` holds or the deadline passes."""
        deadline = self._clock() + timeout_s
        while not predicate():
            if self._clock() >= deadline:
                return False
            self._pump()
        return True

    def _pump(self) -> None:
        n = self._serial.in_waiting
        data = self._serial.read(min(max(n, 1), READ_CHUNK_BYTES))
        if not data:
            return
        now = self._clock()
        self.stats["bytes_in"] += len(data)
        before = self._splitter.too_long
        for line in self._splitter.feed(data):
            self._line(line, now)
        dropped = self._splitter.too_long - before
        self.stats["lines_too_long"] += dropped
        self.stats["lines_rejected"] += dropped

    def _line(self, line: bytes, now: float) -> None:
        try:
            if self.legacy:
                value = rp.decode_legacy_value(line)
            else:
                msg = rp.decode_robot(line)
        except rp.ProtocolError as e:
            self.stats["lines_rejected"] += 1
            log.debug("%s: dropped line: %s", self.robot_id, e)
            return
        self.stats["lines_ok"] += 1
        if self.legacy:
            pair = self._pairer.feed(value, now)
            if pair is not None:
                self._ready.append(self._legacy_telemetry(pair[0], pair[1], now))
            return
        if isinstance(msg, rp.RobotTelemetry):
            if self._last_seq is not None and msg.seq != (self._last_seq + 1) & rp.UINT32_MAX:
                self.stats["telemetry_gaps"] += (msg.seq - self._last_seq - 1) & rp.UINT32_MAX
            self._last_seq = msg.seq
            self.last_raw = msg
            self.stats["telemetry"] += 1
            self._ready.append(self._telemetry(msg))
        elif isinstance(msg, rp.Pong):
            self.pongs[msg.host_seq] = msg.time_ms
        elif isinstance(msg, rp.Ack):
            self.acks[msg.host_seq] = msg.code

    def _telemetry(self, t: rp.RobotTelemetry) -> Telemetry:
        return Telemetry(
            robot=self.robot_id,
            tick=t.seq,
            stamp_s=t.time_ms / 1000.0,
            wheel_l_radps=t.wheel_l_radps,
            wheel_r_radps=t.wheel_r_radps,
            enc_l=t.enc_l,
            enc_r=t.enc_r,
            enc_errors=t.enc_err_l + t.enc_err_r,
            ranges_m=t.ranges_m,
            metal=t.metal,
            metal_level=t.metal_level,
            battery_v=t.battery_v,
            watchdog_tripped=t.watchdog_tripped,
            rejected_lines=t.rejected.total,
        )

    def _legacy_telemetry(self, u_mps: float, w_radps: float, now: float) -> Telemetry:
        """The thesis firmware reports only measured (u, w): wheel speeds from them, no other sensor."""
        w_right, w_left = wheels_from_uw(u_mps, w_radps, self.profile)
        tick = self._legacy_tick
        self._legacy_tick += 1
        self.stats["telemetry"] += 1
        return Telemetry(
            robot=self.robot_id,
            tick=tick,
            stamp_s=max(0.0, now - self._t0),
            wheel_l_radps=float(w_left),
            wheel_r_radps=float(w_right),
        )

    def close(self) -> None:
        self._serial.close()
