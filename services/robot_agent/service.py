"""The robot agent service: the pure AgentCore wired to its robot's link and to the fleet's bus."""

from __future__ import annotations

import logging
import signal
import tempfile
import threading
import time
from pathlib import Path

from services.robot_agent.agent import AgentCore
from services.robot_agent.links import Link, open_link
from services.robot_agent.outbox import Outbox
from services.robot_agent.track import SweptRecorder
from shared.bus import Bus, ZenohOptions
from shared.messages import (
    Detection,
    DetectionAck,
    Event,
    MapUpdate,
    PathMsg,
    Pose,
    SweptTrack,
    Task,
    Telemetry,
)
from shared.scenario import Scenario

log = logging.getLogger("swarm.agent")
REDECLARE_S = 5.0  # while the coordinator is silent, the subscriptions are declared anew this often
COORDINATOR_SILENT_S = 3.0  # wall seconds without a message from the coordinator (its map comes every second)
# after which it is taken as out of reach
TRACK_RECENT_S = 6.0  # wall seconds of swept ground always kept: longer than the zenoh lease (2 s in the field
# config, 10 s by default would need more) plus a re-send


class AgentService:
    def __init__(self, bus: Bus, scenario: Scenario, robot_id: str, *, state_dir: str | Path | None = None,
                 link: Link | None = None):
        self.bus = bus
        self.keys = bus.keys
        spec = scenario.robot(robot_id)
        self.profile = scenario.profile(spec)
        self.robot = robot_id
        # without a state dir nothing is resumed (a fresh one per process); with one, a restarted agent goes on
        # from its saved pose and re-sends what was never acknowledged
        state_dir = Path(state_dir) if state_dir else Path(tempfile.mkdtemp(prefix=f"swarm-agent-{robot_id}-"))
        state_dir.mkdir(parents=True, exist_ok=True)
        self.outbox = Outbox(state_dir / f"agent-{robot_id}.sqlite", robot_id)
        saved = self.outbox.load_pose()
        if saved is not None:
            log.info("%s: resuming from the saved pose %s and %d unacknowledged detections", robot_id, saved[:3],
                     len(self.outbox))
        self.core = AgentCore(spec, self.profile, scenario, pose=saved[:3] if saved else None,
                              distance_m=saved[3] if saved else 0.0)
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.last_tick_wall = time.monotonic()
        self.last_status_s = -1e9
        self.link = link or open_link(spec.link, bus, robot_id, self.profile)
        k = self.keys
        # what the handlers use, before any subscription can call one
        self.track = SweptRecorder(self.profile.detector_offset_m, recent_s=TRACK_RECENT_S)
        self.coordinator_heard: float | None = None  # wall time of the coordinator's last message to us
        self.last_redeclare = -1e9
        self.redeclaring = threading.Event()
        bus.subscribe(k.robot(robot_id, "task"), Task, self._on_task)
        bus.subscribe(k.robot(robot_id, "ack"), DetectionAck, self._on_ack)
        # the others' poses are read at each tick (and while the link is silent), not a callback per pose: with
        # 8 robots at 10 Hz a callback each was most of an agent's CPU in lockstep; its own are not delivered
        self.poses = bus.subscribe_polled(k.all_robots("pose"), Pose, remote_only=True)
        bus.subscribe(k.map_update, MapUpdate, self._on_map)
        bus.watch(k.alive("coordinator"), self._on_coordinator_token)
        bus.token(k.alive_robot(robot_id))

    def _on_coordinator_token(self, key: str, up: bool) -> None:
        """The coordinator's token going: it cannot hear us, keep the ground swept (its coming back is not
        trusted: zenoh has been seen to leave a token present, and not to bring one back, across a healed
        partition; its messages say when it is back)."""
        if not up:
            self._coordinator(False)

    def _heard_coordinator(self) -> None:
        """A message from the coordinator (the map, at least once a second; a task; an ack): it is there."""
        self.coordinator_heard = time.monotonic()
        if not self.track.listening:
            self._coordinator(True)

    def _maybe_redeclare(self, now: float, *, why: str = "nothing from the coordinator") -> None:
        """Nothing heard from the coordinator: every REDECLARE_S, this agent's subscriptions are declared anew
        (shared/bus.py `redeclare`: a healed partition has left them unknown beyond this host's router). In a
        thread of its own: telemetry may come on a subscription's callback, which must not undeclare itself."""
        if now - self.last_redeclare < REDECLARE_S or self.redeclaring.is_set():
            return
        self.last_redeclare = now
        self.redeclaring.set()

        def run() -> None:
            try:
                n = self.bus.redeclare()
                log.info("%s: %s: %d subscriptions declared anew", self.robot, why, n)
            finally:
                self.redeclaring.clear()

        threading.Thread(target=run, name=f"redeclare-{self.robot}", daemon=True).start()

    def _coordinator(self, up: bool) -> None:
        """While the coordinator is away the ground swept is kept, and sent as one SweptTrack when it is back."""
        with self.lock:
            if up == self.track.listening:
                return
            if not up:
                log.info("%s: the coordinator is out of reach: keeping the ground swept", self.robot)
            segments = self.track.set_listener(up)
            stamp = self.core.stamp_s
        if segments:
            log.info("%s: the coordinator is back: sending %d segments swept meanwhile", self.robot, len(segments))
            self.bus.put(self.keys.robot(self.robot, "track"),
                         SweptTrack(robot=self.robot, stamp_s=max(stamp, 0.0), segments=tuple(segments)))

    # -- bus events -------------------------------------------------------------------------------------------
    def _on_task(self, task: Task, key: str) -> None:
        with self.lock:
            if task.robot != self.robot:
                self.bus.stats.rejected[key] += 1
                return
            fresh = self.core.on_task(task)
            status = self.core.status(len(self.outbox))
        self._heard_coordinator()
        # re-sent tasks are acknowledged again, so a lost Status does not leave the coordinator re-sending
        self.bus.put(self.keys.robot(self.robot, "status"), status)
        if fresh:
            log.info("%s: task %s (%s, %d lanes)", self.robot, task.task_id, task.kind, len(task.lanes))

    def _on_ack(self, ack: DetectionAck, key: str) -> None:
        if ack.robot != self.robot:
            self.bus.stats.rejected[key] += 1
            return
        self.outbox.ack(ack.seq)
        self._heard_coordinator()

    def _read_poses(self) -> None:
        """Every other robot's pose received since the last call, oldest first (the caller holds the lock)."""
        for pose, _key in self.poses.drain():
            if pose.robot != self.robot:
                self.core.on_other_pose(pose.robot, pose.x, pose.y, pose.phi, pose.stamp_s)

    def _on_map(self, msg: MapUpdate, key: str) -> None:
        with self.lock:
            self.core.on_map_mines(msg.mines)
        self._heard_coordinator()

    # -- ticks ------------------------------------------------------------------------------------------------
    def _on_telemetry(self, tel: Telemetry) -> None:
        with self.lock:
            self.last_tick_wall = time.monotonic()
            self._read_poses()
            res = self.core.on_telemetry(tel)
            status = None
            if res.status_changed or tel.stamp_s - self.last_status_s >= 1.0:
                self.last_status_s = tel.stamp_s
                status = self.core.status(len(self.outbox) + len(res.detections))
            o = self.core.odom
            task_id = self.core.task.task_id if self.core.task else ""
            self.track.on_pose(res.pose, self.last_tick_wall)
            heard = self.coordinator_heard
        if heard is not None and self.last_tick_wall - heard > COORDINATOR_SILENT_S:
            self._coordinator(False)
            self._maybe_redeclare(self.last_tick_wall)
        self.link.send(res.command)  # first: the robot waits for it
        self.outbox.save_pose(o.x, o.y, o.phi, o.distance_m, task_id)
        k = self.keys
        for d in res.detections:
            det = self.outbox.add(lambda seq, d=d: Detection(
                robot=self.robot, seq=seq, stamp_s=tel.stamp_s, kind=d.kind, x=d.x, y=d.y, size_m=d.size_m,
                sigma_m=d.sigma_m))
            log.info("%s: detection %d: %s at (%.3f, %.3f)", self.robot, det.seq, det.kind, det.x, det.y)
        for det in self.outbox.due(time.monotonic()):
            self.bus.put(k.robot(self.robot, "detection"), det)
        self.bus.put(k.robot(self.robot, "pose"), res.pose)
        self.bus.put(k.robot(self.robot, "trace"), res.trace)
        if res.path is not None:
            pts = tuple((float(x), float(y)) for x, y in res.path)
            self.bus.put(k.robot(self.robot, "path"), PathMsg(robot=self.robot, stamp_s=tel.stamp_s,
                                                               task_id=task_id, points=pts))
        if status is not None:
            self.bus.put(k.robot(self.robot, "status"), status)
        for text in res.events:
            log.info("%s: %s", self.robot, text)
            self.bus.put(k.event, Event(stamp_s=tel.stamp_s, source=self.robot, kind="agent", text=text[:4000],
                                        robot=self.robot))

    def run(self) -> int:
        self.link.start(self._on_telemetry)
        timeout = self.profile.link_timeout_s
        while not self.stop.wait(timeout / 5):
            with self.lock:
                self._read_poses()
                silent = time.monotonic() - self.last_tick_wall > timeout
                changed = silent and self.core.on_link_lost()
                status = self.core.status(len(self.outbox)) if changed else None
            if status is not None:
                log.warning("%s: link silent for %.1f s", self.robot, timeout)
                self.bus.put(self.keys.robot(self.robot, "status"), status)
            if silent:  # no ticks drive the outbox now: keep re-sending from here
                now = time.monotonic()
                for det in self.outbox.due(now):
                    self.bus.put(self.keys.robot(self.robot, "detection"), det)
                heard = self.coordinator_heard
                if heard is not None and now - heard > COORDINATOR_SILENT_S:
                    self._coordinator(False)
                if self.link.over_bus:  # a simulated robot's telemetry may be what a healed cut left undeclared
                    self._maybe_redeclare(now, why="no telemetry")
        self.link.close()
        self.outbox.close()
        return 0


def run(options: ZenohOptions, scenario: Scenario, robot_id: str, *, state_dir: str | Path | None = None) -> int:
    with Bus(options, name=f"agent-{robot_id}") as bus:
        svc = AgentService(bus, scenario, robot_id, state_dir=state_dir)
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, lambda *_: svc.stop.set())
        return svc.run()
