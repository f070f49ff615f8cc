"""One simulated robot replaced by its real firmware in simavr (firmware/hil/hil_harness, step mode).

Every simulator tick the bridge gives the harness that robot's true sensor inputs (`SimCore.sensor_inputs`:
ranges in the profile's mount order, metal under the detector, and the battery voltage), which the harness turns
into the firmware's pins (HC-SR04 echo pulses of width 2 r / 343 m/s, the detector and battery ADC inputs); it
runs the firmware for one control period, and the simulator then moves the body from the wheel speeds of the
harness's motor model (the FOPDT of SPEC section 2 driven by the firmware's PWM): the mean speed over the step,
from the encoder edges the model emitted, so the body travels exactly what the firmware's encoders counted.

The robot's agent is not on the bus for its ticks: it talks to the firmware over the harness's Serial3
pseudo-terminal (`swarm agent --robot ID --link serial:PTY`) and sees the firmware's own telemetry. Lockstep
without Zenoh: after a step in which the firmware ran a control tick (and so sent a telemetry line), the bridge
waits (with a deadline) until the agent's answer has entered the firmware's UART (the harness's rx counter).

Where to find the pty: the simulator logs it on stderr, publishes an Event (kind "hil", text a JSON document)
on FLEET/event, and answers queries on FLEET/sim/hil/ID (`hil_key`) with the same Event, updated with the
harness's counters (serial bytes, control ticks, the worst tick in cycles).
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import queue
import subprocess
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from shared.keys import Keys
from shared.kinematics import RobotProfile

log = logging.getLogger("swarm.sim.hil")

REPO = Path(__file__).resolve().parents[2]
DEFAULT_HARNESS = REPO / "firmware" / "build" / "hil" / "hil_harness"
HARNESS_ENV = "SWARM_HIL_HARNESS"  # overrides DEFAULT_HARNESS
HARNESS_RANGE_SENSORS = 4  # the harness models four HC-SR04 (front, left, back, right)
EVENT_KIND = "hil"
POLL_S = 0.002  # between two state queries while waiting for the agent's answer (the harness is paused)


class HilError(RuntimeError):
    """The harness could not start, refused a command, crashed, or did not answer in time."""


def hil_key(keys: Keys, robot_id: str) -> str:
    """Queryable of one firmware robot's pty paths and counters: FLEET/sim/hil/ID."""
    keys.robot(robot_id, "telemetry")  # validates the id as a key chunk
    return f"{keys.fleet}/sim/hil/{robot_id}"


def parse_hil_option(text: str) -> tuple[str, str]:
    """`ROBOT=ELF` (the `swarm sim --hil` option) -> (robot id, ELF path)."""
    robot, sep, elf = text.partition("=")
    if not sep or not robot.strip() or not elf.strip():
        raise ValueError(f"--hil: expected ROBOT=ELF, got {text!r}")
    return robot.strip(), elf.strip()


def harness_path(harness: str | Path | None = None) -> Path:
    """The hil_harness executable: the argument, else $SWARM_HIL_HARNESS, else the firmware build's."""
    return Path(harness or os.environ.get(HARNESS_ENV) or DEFAULT_HARNESS)


def check_hil_robots(
    robot_ids: Sequence[str], hil_robots: dict[str, str], harness: str | Path | None = None
) -> None:
    """Refuse (HilError) a firmware robot the scenario does not have, a missing ELF or a missing harness."""
    for rid, elf in hil_robots.items():
        if rid not in robot_ids:
            raise HilError(
                f"--hil {rid}={elf}: no robot {rid!r} in the scenario (known: {', '.join(robot_ids)})"
            )
        if not Path(elf).is_file():
            raise HilError(f"{rid}: no firmware ELF at {elf} (build it: make -C firmware elf)")
    exe = harness_path(harness)
    if hil_robots and not exe.is_file():
        raise HilError(f"no simavr harness at {exe} (build it: make -C firmware harness)")


def mean_wheel_speeds(
    enc_before: Sequence[int], enc_after: Sequence[int], *, counts_per_rev: int, dt_s: float
) -> tuple[float, float]:
    """Mean (left, right) wheel speeds in rad/s over a step of dt_s seconds, from wheel-forward encoder counts."""
    if dt_s <= 0:
        raise ValueError(f"dt_s must be positive, got {dt_s}")
    k = 2.0 * math.pi / (counts_per_rev * dt_s)
    return (enc_after[0] - enc_before[0]) * k, (enc_after[1] - enc_before[1]) * k


def harness_ranges(ranges_m: Sequence[float]) -> list[float]:
    """The simulator's true ranges (m, 0 = no echo) as the harness's four sensors: missing ones see nothing."""
    if len(ranges_m) > HARNESS_RANGE_SENSORS:
        raise ValueError(
            f"the harness models {HARNESS_RANGE_SENSORS} range sensors, the profile has {len(ranges_m)}"
        )
    out = [float(r) if math.isfinite(r) and r > 0 else 0.0 for r in ranges_m]
    return out + [0.0] * (HARNESS_RANGE_SENSORS - len(out))


def harness_args(elf: str | Path, profile: RobotProfile, *, battery_v: float) -> list[str]:
    """Command-line options that make the harness's robot the profile's robot (motor model, encoders)."""
    return [
        "--elf", str(elf), "--mode", "step", "--state-period-s", "0",
        "--battery-v", f"{battery_v:.3f}",
        "--dead-zone", "20",
        "--motor-gain", repr(profile.motor_gain),
        "--dead-time-s", repr(profile.motor_dead_time_s),
        "--time-constant-s", repr(profile.motor_time_constant_s),
        "--max-wheel-speed-radps", repr(profile.max_wheel_speed_radps),
        "--counts-per-rev", str(profile.encoder_counts_per_rev),
    ]  # fmt: skip


class FirmwareRobot:
    """One robot's firmware in a hil_harness child process, stepped one control period at a time."""

    def __init__(
        self,
        robot_id: str,
        elf: str | Path,
        profile: RobotProfile,
        *,
        battery_v: float | None = None,
        harness: str | Path | None = None,
        reply_timeout_s: float = 10.0,
    ):
        self.robot = robot_id
        self.elf = str(elf)
        self.profile = profile
        self.reply_timeout_s = reply_timeout_s
        check_hil_robots([robot_id], {robot_id: self.elf}, harness)
        exe = harness_path(harness)
        # refuse a profile the harness cannot model
        harness_ranges([0.0] * len(profile.range_mount_angles_rad))
        volts = profile.battery_full_v if battery_v is None else battery_v
        self.proc = subprocess.Popen(
            [str(exe), *harness_args(self.elf, profile, battery_v=volts)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=None, text=True, bufsize=1,
        )  # fmt: skip
        self._events: queue.Queue[dict[str, Any]] = queue.Queue()
        self._reader = threading.Thread(target=self._read, name=f"hil-{robot_id}", daemon=True)
        self._reader.start()
        self.last: dict[str, Any] = {}  # the latest state or stepped line
        self.steps = 0
        self.late_answers = 0  # steps after which the agent's answer did not reach the UART in time
        self.crashed = False
        try:
            ready = self._wait(lambda e: e.get("event") in ("ready", "error"), self.reply_timeout_s)
        except HilError:
            self.close()
            raise
        if ready["event"] != "ready":
            self.close()
            raise HilError(f"{robot_id}: the harness did not start: {ready.get('message', ready)}")
        self.serial3: str = ready["serial3"]
        self.serial0: str = ready["serial0"]
        self._enc = (0, 0)
        self._ticks = 0
        self._rx_answered = 0
        self._awaiting = False

    # -- the child's output -----------------------------------------------------------------------------------
    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            try:
                event = json.loads(line)
            except json.JSONDecodeError:
                log.warning("%s: unparsable harness line %r", self.robot, line[:200])
                continue
            if isinstance(event, dict):
                self._events.put(event)
        self._events.put({"event": "eof"})

    def _wait(self, predicate: Callable[[dict[str, Any]], bool], timeout_s: float) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise HilError(f"{self.robot}: no answer from the harness within {timeout_s} s")
            try:
                event = self._events.get(timeout=left)
            except queue.Empty:
                continue
            kind = event.get("event")
            if kind == "eof":
                raise HilError(f"{self.robot}: the harness exited (code {self.proc.poll()})")
            if kind == "crashed":
                self.crashed = True
                log.error("%s: the firmware crashed in simavr: %s", self.robot, event)
            if kind == "error" and not predicate(event):
                raise HilError(f"{self.robot}: the harness refused a command: {event.get('message')}")
            if predicate(event):
                return event

    def _send(self, *cmds: dict[str, Any]) -> None:
        assert self.proc.stdin is not None
        try:
            self.proc.stdin.write("".join(json.dumps(c) + "\n" for c in cmds))
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError) as e:
            raise HilError(f"{self.robot}: the harness is gone: {e}") from None

    # -- one tick ---------------------------------------------------------------------------------------------
    def step(
        self,
        ranges_m: Sequence[float],
        metal: bool,
        *,
        battery_v: float | None = None,
        dt_s: float | None = None,
    ) -> tuple[float, float]:
        """Set the sensor inputs, run the firmware for dt_s (default: one control period) and return the mean
        (left, right) wheel speeds of the motor model over that time, rad/s, forward > 0."""
        dt = self.profile.control_period_s if dt_s is None else dt_s
        cmds: list[dict[str, Any]] = [
            {"cmd": "set_ranges", "ranges_m": harness_ranges(ranges_m)},
            {"cmd": "set_metal", "on": bool(metal)},
        ]
        if battery_v is not None and math.isfinite(battery_v):
            cmds.append({"cmd": "set_battery", "volts": max(0.0, min(15.0, float(battery_v)))})
        cmds.append({"cmd": "step", "dt_s": dt})
        self._send(*cmds)
        st = self._wait(lambda e: e.get("event") == "stepped", self.reply_timeout_s)
        self.last = st
        self.steps += 1
        enc = (int(st["enc"][0]), int(st["enc"][1]))
        wheels = mean_wheel_speeds(
            self._enc, enc, counts_per_rev=self.profile.encoder_counts_per_rev, dt_s=dt
        )
        self._enc = enc
        ticks = int(st["tick"]["count"])
        # a control tick ran, so a telemetry line went out: its answer is due (it may have come in already)
        self._awaiting = ticks > self._ticks
        self._ticks = ticks
        self._answered(st)
        return wheels

    def _answered(self, st: dict[str, Any]) -> bool:
        rx = int(st["serial3"]["rx"])
        if self._awaiting and rx > self._rx_answered:
            self._awaiting = False
        self._rx_answered = max(self._rx_answered, rx)
        return not self._awaiting

    def wait_answer(self, timeout_s: float) -> bool:
        """Wait (the firmware paused) until the agent's answer to the last telemetry has entered the UART;
        False (and counted in late_answers) when it did not within timeout_s."""
        if not self._awaiting:
            return True
        deadline = time.monotonic() + timeout_s
        while True:
            st = self.state()
            if self._answered(st):
                return True
            if time.monotonic() >= deadline:
                self._awaiting = False
                self.late_answers += 1
                return False
            time.sleep(POLL_S)

    def state(self) -> dict[str, Any]:
        """A fresh state line from the harness."""
        self._send({"cmd": "state"})
        st = self._wait(lambda e: e.get("event") == "state", self.reply_timeout_s)
        self.last = st
        return st

    def summary(self) -> dict[str, Any]:
        """Pty paths and the harness's counters, as a JSON-able document (the Event's text)."""
        st = self.last
        return {
            "robot": self.robot,
            "serial3": self.serial3,
            "serial0": self.serial0,
            "elf": self.elf,
            "steps": self.steps,
            "late_answers": self.late_answers,
            "t_s": st.get("t_s", 0.0),
            "uart3": st.get("serial3", {}),
            "enc": st.get("enc", [0, 0]),
            "wheel_radps": st.get("wheel_radps", [0.0, 0.0]),
            "tick": st.get("tick", {}),
            "unexpected_resets": st.get("unexpected_resets", 0),
            "crashed": bool(st.get("crashed", False)) or self.crashed,
        }

    def close(self) -> None:
        """Quit the harness (killed if it does not exit)."""
        if self.proc.poll() is None:
            try:
                self._send({"cmd": "quit"})
                self.proc.wait(timeout=5.0)
            except (HilError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait(timeout=5.0)
        self._reader.join(timeout=2.0)  # it ends on the child's EOF
        for f in (self.proc.stdin, self.proc.stdout):
            if f is not None:
                with contextlib.suppress(OSError):
                    f.close()
