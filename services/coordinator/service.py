"""The coordinator service: owns the mission, assigns tasks, tracks robots (liveliness), reports the state."""

from __future__ import annotations

import logging
import signal
import threading
import time
from dataclasses import dataclass, field

from shared.bus import Bus, QueryRefused, ZenohOptions
from shared.messages import Event, MissionState, Status, Task
from shared.scenario import Scenario

log = logging.getLogger("swarm.coordinator")


@dataclass
class RobotView:
    robot: str
    alive: bool = False
    task: Task | None = None
    task_acked: bool = False
    last_sent_wall: float = 0.0
    status: Status | None = None
    goals_reached: int = 0
    finished: bool = False
    history: list[str] = field(default_factory=list)


class CoordinatorService:
    RESEND_S = 1.0  # wall seconds between re-sends of an unacknowledged task

    def __init__(self, bus: Bus, scenario: Scenario):
        self.bus = bus
        self.keys = bus.keys
        self.scenario = scenario
        self.lock = threading.RLock()
        self.stop = threading.Event()
        self.robots = {r.id: RobotView(r.id) for r in scenario.robots}
        self.task_counter = 0
        self.stamp_s = 0.0
        self.done = False
        self.last_state: MissionState | None = None
        bus.watch(self.keys.alive_robots, self._on_alive)
        bus.subscribe(self.keys.all_robots("status"), Status, self._on_status)
        bus.queryable(self.keys.mission_state, self._state_query)
        bus.token(self.keys.alive("coordinator"))

    # -- events -----------------------------------------------------------------------------------------------
    def _on_alive(self, key: str, up: bool) -> None:
        rid = key.rsplit("/", 1)[-1]
        with self.lock:
            view = self.robots.get(rid)
            if view is None:
                log.warning("unknown robot %s is alive: not in the scenario, ignored", rid)
                return
            view.alive = up
            if up:
                self._event("robot_joined", f"robot {rid} is alive", rid)
                if view.task is not None and not view.finished:
                    view.task_acked = False  # make sure a restarted agent gets its task again
                self._assign(view)
            else:
                self._event("robot_lost", f"robot {rid} is gone", rid)
                view.task_acked = False
        self._publish_state()

    def _on_status(self, st: Status, key: str) -> None:
        rid = key.split("/")[-2]
        with self.lock:
            view = self.robots.get(rid)
            if view is None or st.robot != rid:
                self.bus.stats.rejected[key] += 1
                return
            self.stamp_s = max(self.stamp_s, st.stamp_s)
            view.status = st
            if view.task is not None and st.task_id == view.task.task_id:
                view.task_acked = True
                if st.task_state == "done" and not view.finished:
                    view.finished = True
                    view.goals_reached = st.goals_reached
                    self._event("task_done", f"robot {rid} finished task {st.task_id}", rid)
                    self._assign(view)
            self._check_done()
        self._publish_state()

    def _state_query(self, key: str, params: dict[str, str]) -> MissionState:
        if params:
            raise QueryRefused(f"{key} takes no parameters, got {sorted(params)}")
        return self._state()

    # -- mission ----------------------------------------------------------------------------------------------
    def _assign(self, view: RobotView) -> None:
        """Give a robot its work: in navigate/explore missions, its own goal from the scenario."""
        if view.task is None and not view.finished:
            spec = self.scenario.robot(view.robot)
            kind = self.scenario.mission.kind
            if kind in ("navigate", "explore", "sweep") and spec.goal is not None:
                self.task_counter += 1
                view.task = Task(
                    task_id=f"t{self.task_counter}-{view.robot}", robot=view.robot,
                    kind="explore" if kind == "explore" else "navigate", goal=spec.goal,
                    planner=self.scenario.mission.planner, issued_s=self.stamp_s,
                )
                view.task_acked = False
                self._event("task_assigned", f"{view.task.kind} to {spec.goal} for {view.robot}", view.robot)
        self._send(view)

    def _send(self, view: RobotView) -> None:
        if view.task is None or view.task_acked or not view.alive:
            return
        view.last_sent_wall = time.monotonic()
        self.bus.put(self.keys.robot(view.robot, "task"), view.task)

    def _check_done(self) -> None:
        if not self.done and all(v.finished for v in self.robots.values()):
            self.done = True
            self._event("mission_done", "every robot finished its work", "")

    def _state(self) -> MissionState:
        with self.lock:
            return MissionState(
                stamp_s=self.stamp_s, scenario=self.scenario.name, kind=self.scenario.mission.kind,
                done=self.done, robots=tuple(sorted(r for r, v in self.robots.items() if v.alive)),
                goals_reached=sum(v.goals_reached for v in self.robots.values()),
                tasks_open=sum(1 for v in self.robots.values() if v.task is not None and not v.finished),
            )

    def _publish_state(self) -> None:
        st = self._state()
        if st != self.last_state:
            self.last_state = st
            self.bus.put(self.keys.mission_state, st)

    def _event(self, kind: str, text: str, robot: str) -> None:
        log.info("%s", text)
        self.bus.put(self.keys.event, Event(stamp_s=self.stamp_s, source="coordinator", kind=kind, text=text,
                                            robot=robot))

    def run(self) -> int:
        while not self.stop.wait(0.2):
            with self.lock:
                now = time.monotonic()
                for view in self.robots.values():
                    if view.task is not None and not view.task_acked and now - view.last_sent_wall > self.RESEND_S:
                        self._send(view)
            self._publish_state()
        return 0


def run(options: ZenohOptions, scenario: Scenario, *, db: str | None = None) -> int:
    with Bus(options, name="coordinator") as bus:
        svc = CoordinatorService(bus, scenario)
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, lambda *_: svc.stop.set())
        return svc.run()
