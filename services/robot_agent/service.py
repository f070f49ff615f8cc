"""The robot agent service: the pure AgentCore wired to its robot's link and to the fleet's bus."""

from __future__ import annotations

import logging
import signal
import threading
import time

from services.robot_agent.agent import AgentCore
from services.robot_agent.links import Link, open_link
from shared.bus import Bus, ZenohOptions
from shared.messages import Event, Task, Telemetry
from shared.scenario import Scenario

log = logging.getLogger("swarm.agent")


class AgentService:
    def __init__(self, bus: Bus, scenario: Scenario, robot_id: str, *, link: Link | None = None):
        self.bus = bus
        self.keys = bus.keys
        spec = scenario.robot(robot_id)
        self.profile = scenario.profile(spec)
        self.core = AgentCore(spec, self.profile, scenario)
        self.robot = robot_id
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.last_tick_wall = time.monotonic()
        self.last_status_s = -1e9
        self.link = link or open_link(spec.link, bus, robot_id, self.profile)
        bus.subscribe(self.keys.robot(robot_id, "task"), Task, self._on_task)
        bus.token(self.keys.alive_robot(robot_id))

    def _on_task(self, task: Task, key: str) -> None:
        with self.lock:
            if task.robot != self.robot:
                self.bus.stats.rejected[key] += 1
                return
            fresh = self.core.on_task(task)
            status = self.core.status()
        # re-sent tasks are acknowledged again, so a lost Status does not leave the coordinator re-sending
        self.bus.put(self.keys.robot(self.robot, "status"), status)
        if fresh:
            log.info("%s: task %s (%s)", self.robot, task.task_id, task.kind)

    def _on_telemetry(self, tel: Telemetry) -> None:
        with self.lock:
            self.last_tick_wall = time.monotonic()
            res = self.core.on_telemetry(tel)
            status = None
            if res.status_changed or tel.stamp_s - self.last_status_s >= 1.0:
                self.last_status_s = tel.stamp_s
                status = self.core.status()
        self.link.send(res.command)
        k = self.keys
        self.bus.put(k.robot(self.robot, "pose"), res.pose)
        self.bus.put(k.robot(self.robot, "trace"), res.trace)
        if status is not None:
            self.bus.put(k.robot(self.robot, "status"), status)
        for text in res.events:
            self.bus.put(k.event, Event(stamp_s=tel.stamp_s, source=self.robot, kind="agent", text=text,
                                        robot=self.robot))

    def run(self) -> int:
        self.link.start(self._on_telemetry)
        timeout = self.profile.link_timeout_s
        while not self.stop.wait(timeout / 5):
            with self.lock:
                silent = time.monotonic() - self.last_tick_wall > timeout
                changed = silent and self.core.on_link_lost()
                status = self.core.status() if changed else None
            if status is not None:
                log.warning("%s: link silent for %.1f s", self.robot, timeout)
                self.bus.put(self.keys.robot(self.robot, "status"), status)
        self.link.close()
        return 0


def run(options: ZenohOptions, scenario: Scenario, robot_id: str) -> int:
    with Bus(options, name=f"agent-{robot_id}") as bus:
        svc = AgentService(bus, scenario, robot_id)
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, lambda *_: svc.stop.set())
        return svc.run()
