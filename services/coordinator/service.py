"""The coordinator service: the Mission (services/coordinator/mission.py) wired to the bus."""

from __future__ import annotations

import logging
import signal
import tempfile
import threading
import time
from pathlib import Path

from services.coordinator.mission import Mission
from services.coordinator.store import Store
from shared.bus import Bus, QueryRefused, ZenohOptions
from shared.messages import Detection, MapSnapshot, MissionState, Pose, Status, SweptTrack
from shared.scenario import Scenario

log = logging.getLogger("swarm.coordinator")
TICK_S = 0.2  # wall seconds between housekeeping rounds (re-sends, map publication)
REDECLARE_S = 5.0  # while a robot is silent, the subscriptions are declared anew this often
REDECLARE_LATE_AFTER_S = 60.0  # ... and once every silent robot has been so for this long (gone for good?),
REDECLARE_LATE_S = 30.0  # this often: each redeclaration drops the others' messages for a moment
POSE_RING = 8192  # poses kept between two reads: 0.2 s of wall time is 10 s of a 50x lockstep, 40 robots at 10 Hz
MAP_HEARTBEAT_S = 1.0  # the map goes out at least this often, changed or not: the agents' coordinator heartbeat
CHECKPOINT_S = 2.0  # save coverage and the map at least this often, in wall seconds and in mission seconds (a
# lockstep simulation runs many mission seconds per wall second: a crash must not lose more than this of work)


class CoordinatorService:
    def __init__(self, bus: Bus, scenario: Scenario, store: Store):
        self.bus = bus
        self.keys = bus.keys
        self.lock = threading.RLock()
        self.stop = threading.Event()
        self.mission = Mission(scenario, store)
        self.last_state: MissionState | None = None
        self.last_map = None
        self.last_map_s = -1e9
        self.last_redeclare = -1e9
        k = self.keys
        # poses are read in batches (each housekeeping round, and before any other message is handled, so the
        # mission sees everything in order): one coverage pass for many poses, no callback per pose. Declared
        # first: every handler below reads it, and the liveliness history comes at once, on zenoh's thread
        self.poses = bus.subscribe_polled(k.all_robots("pose"), Pose, capacity=POSE_RING)
        bus.watch(k.alive_robots, self._on_alive)
        bus.subscribe(k.all_robots("status"), Status, self._on_status)
        bus.subscribe(k.all_robots("detection"), Detection, self._on_detection)
        bus.subscribe(k.all_robots("track"), SweptTrack, self._on_track)
        bus.queryable(k.mission_state, self._state_query)
        bus.queryable(k.map_snapshot, self._snapshot_query)
        bus.token(k.alive("coordinator"))

    @staticmethod
    def _robot_of(key: str) -> str:
        return key.split("/")[-2]

    def _on_alive(self, key: str, up: bool) -> None:
        with self.lock:
            self._read_poses()
            self.mission.on_alive(key.rsplit("/", 1)[-1], up)
        self._flush()

    def _on_status(self, st: Status, key: str) -> None:
        if st.robot != self._robot_of(key):
            self.bus.stats.rejected[key] += 1
            return
        with self.lock:
            self._read_poses()
            self.mission.on_status(st)
        self._flush()

    def _read_poses(self) -> None:
        """Every pose received since the last read, in order (the caller holds the lock)."""
        poses = []
        for pose, key in self.poses.drain():
            if pose.robot != self._robot_of(key):
                self.bus.stats.rejected[self.poses.key] += 1  # a robot may only report under its own key
                continue
            poses.append(pose)
        if poses:
            self.mission.on_poses(poses, wall_s=time.monotonic())

    def _on_track(self, track: SweptTrack, key: str) -> None:
        if track.robot != self._robot_of(key):
            self.bus.stats.rejected[key] += 1
            return
        with self.lock:
            self._read_poses()
            self.mission.on_track(track)
        self._flush()

    def _on_detection(self, det: Detection, key: str) -> None:
        if det.robot != self._robot_of(key):
            self.bus.stats.rejected[key] += 1  # a robot may only report under its own key
            return
        with self.lock:
            self._read_poses()
            self.mission.on_detection(det)
        self._flush()

    def _state_query(self, key: str, params: dict[str, str]) -> MissionState:
        if params:
            raise QueryRefused(f"{key} takes no parameters, got {sorted(params)}")
        with self.lock:
            self._read_poses()
            return self.mission.state()

    def _snapshot_query(self, key: str, params: dict[str, str]) -> MapSnapshot:
        if params:
            raise QueryRefused(f"{key} takes no parameters, got {sorted(params)}")
        with self.lock:
            self._read_poses()
            return self.mission.snapshot()

    def _flush(self, tasks=()) -> None:
        """Publish what the mission produced: tasks, acks, events, and the map and state when they changed."""
        with self.lock:
            out = self.mission.drain()
            state = self.mission.state()
        k = self.keys
        for ack in out.acks:
            self.bus.put(k.robot(ack.robot, "ack"), ack)
        for task in list(out.tasks) + list(tasks):
            self.bus.put(k.robot(task.robot, "task"), task)
        for ev in out.events:
            self.bus.put(k.event, ev)
        if state != self.last_state:
            self.last_state = state
            self.bus.put(k.mission_state, state)

    def _publish_map(self, now: float) -> None:
        """The map on change, and at least every MAP_HEARTBEAT_S: the agents take it as the coordinator's
        heartbeat (they keep the ground they sweep while it is silent: services/robot_agent/track.py)."""
        with self.lock:
            m = self.mission.map_update()
        key = (m.mines, m.obstacles, round(m.coverage, 3))
        if key != self.last_map or now - self.last_map_s >= MAP_HEARTBEAT_S:
            self.last_map, self.last_map_s = key, now
            self.bus.put(self.keys.map_update, m)

    def _maybe_redeclare(self, now: float) -> None:
        """A robot heard before and silent for SILENT_S (one of them or all): every REDECLARE_S (every
        REDECLARE_LATE_S once the newest silence is REDECLARE_LATE_AFTER_S old), the coordinator's
        subscriptions are declared anew (shared/bus.py `redeclare`: a healed partition has left a client's
        declarations unknown beyond its own router). One robot's host cut and healed while the other robots
        are heard is the case the all-silent rule missed: that robot's agent declares its own subscriptions
        anew and hears the map again, but what it publishes may find no subscriber beyond its router."""
        with self.lock:
            if self.mission.done:
                return
            silent = [now - r.heard_wall for r in self.mission.robots.values()
                      if r.heard_wall is not None and now - r.heard_wall >= self.mission.SILENT_S]
        if not silent:
            return
        every = REDECLARE_S if min(silent) < REDECLARE_LATE_AFTER_S else REDECLARE_LATE_S
        if now - self.last_redeclare < every:
            return
        self.last_redeclare = now
        n = self.bus.redeclare()
        log.info("%d robot(s) silent for %.0f s or more: %d subscriptions declared anew", len(silent),
                 min(silent), n)

    def run(self) -> int:
        last_ck = time.monotonic()
        last_ck_stamp = self.mission.stamp_s
        while not self.stop.wait(TICK_S):
            now = time.monotonic()
            with self.lock:
                self._read_poses()
                resend = self.mission.tick(now)
                done = self.mission.done
                stamp = self.mission.stamp_s
            self._publish_map(now)
            self._maybe_redeclare(now)
            self._flush(resend)
            if now - last_ck > CHECKPOINT_S or stamp - last_ck_stamp >= CHECKPOINT_S or done:
                with self.lock:
                    self.mission.checkpoint()
                last_ck, last_ck_stamp = now, stamp
        with self.lock:
            self._read_poses()
            self.mission.checkpoint()
        return 0


def run(options: ZenohOptions, scenario: Scenario, *, db: str | Path | None = None) -> int:
    db = db or Path(tempfile.mkdtemp(prefix="swarm-coordinator-")) / "mission.sqlite"
    store = Store(db)
    try:
        with Bus(options, name="coordinator") as bus:
            svc = CoordinatorService(bus, scenario, store)
            if threading.current_thread() is threading.main_thread():
                for sig in (signal.SIGINT, signal.SIGTERM):
                    signal.signal(sig, lambda *_: svc.stop.set())
            return svc.run()
    finally:
        store.close()
