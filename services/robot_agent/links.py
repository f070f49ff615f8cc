"""Links between an agent and its robot, behind one interface, driven by the robot's ticks.

`sim`: telemetry and commands over Zenoh to the simulator. `serial:PORT` / `serial+legacy:PORT`: the robot's
firmware over a serial port (services/robot_agent/serial_link.py), read by a thread of its own.
"""

from __future__ import annotations

import logging
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable

from shared.bus import Bus
from shared.kinematics import RobotProfile
from shared.messages import Command, Telemetry

log = logging.getLogger("swarm.agent.link")
OnTelemetry = Callable[[Telemetry], None]


class Link(ABC):
    """A robot's tick source and command sink."""

    over_bus = False  # its ticks come on a bus subscription (declared anew when they stop: Bus.redeclare)

    @abstractmethod
    def start(self, on_telemetry: OnTelemetry) -> None:
        """Begin delivering each tick's Telemetry to `on_telemetry` (from any thread)."""

    @abstractmethod
    def send(self, cmd: Command) -> None:
        """Send the answer to a tick."""

    def close(self) -> None:  # noqa: B027 - optional hook, most links have nothing to release
        """Release the link."""

    @property
    def stats(self) -> dict[str, int]:
        return {}


class SimLink(Link):
    """Telemetry from the simulator on FLEET/robot/ID/telemetry, commands on FLEET/robot/ID/cmd."""

    over_bus = True

    def __init__(self, bus: Bus, robot_id: str):
        self.bus = bus
        self.robot = robot_id

    def start(self, on_telemetry: OnTelemetry) -> None:
        def on_msg(tel: Telemetry, key: str) -> None:
            if tel.robot != self.robot:
                self.bus.stats.rejected[key] += 1
                return
            on_telemetry(tel)

        self.bus.subscribe(self.bus.keys.robot(self.robot, "telemetry"), Telemetry, on_msg)

    def send(self, cmd: Command) -> None:
        self.bus.put(self.bus.keys.robot(self.robot, "cmd"), cmd, express=True)


class SerialRobotLink(Link):
    """The firmware over a serial port (product protocol, or the thesis's legacy one)."""

    def __init__(self, port: str, robot_id: str, profile: RobotProfile, *, legacy: bool = False):
        from services.robot_agent.serial_link import SerialLink

        self.serial = SerialLink(port, robot_id, profile, legacy=legacy)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self, on_telemetry: OnTelemetry) -> None:
        def loop() -> None:
            while not self._stop.is_set():
                try:
                    tel = self.serial.read_telemetry(timeout_s=0.2)
                except OSError as e:
                    log.error("serial link read failed: %s", e)
                    self._stop.wait(0.5)
                    continue
                if tel is not None:
                    on_telemetry(tel)

        self._thread = threading.Thread(target=loop, name="serial-link", daemon=True)
        self._thread.start()

    def send(self, cmd: Command) -> None:
        self.serial.send_command(cmd.u_mps, cmd.w_radps)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        try:
            self.serial.stop()
        finally:
            self.serial.close()

    @property
    def stats(self) -> dict[str, int]:
        return dict(self.serial.stats)


def open_link(link: str, bus: Bus, robot_id: str, profile: RobotProfile) -> Link:
    """The link named in the scenario: 'sim', 'serial:PORT' or 'serial+legacy:PORT'."""
    kind, _, port = link.partition(":")
    if kind == "sim":
        return SimLink(bus, robot_id)
    if kind in ("serial", "serial+legacy"):
        if not port:
            raise ValueError(f"link {link!r}: expected a port after ':'")
        return SerialRobotLink(port, robot_id, profile, legacy=kind == "serial+legacy")
    raise ValueError(f"unknown link {link!r}; known: sim, serial:PORT, serial+legacy:PORT")
