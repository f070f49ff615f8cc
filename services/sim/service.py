"""The simulator service: the world's pure core (services/sim/core.py) wired to the bus.

Lockstep mode: every tick the simulator publishes each robot's Telemetry, then waits until every live robot's
agent has answered that tick with a Command (a deadline after which a silent robot keeps its last command and is
counted late), then steps. Real-time mode: steps on the wall clock, scaled by a speed factor.
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from dataclasses import dataclass

from services.sim.core import SimCore
from shared.bus import Bus, QueryRefused, ZenohOptions
from shared.messages import Command, MissionState
from shared.scenario import Scenario

log = logging.getLogger("swarm.sim")


@dataclass(frozen=True)
class SimOptions:
    lockstep: bool = True
    speed: float = 1.0  # real-time mode: simulated seconds per wall second
    seed: int = 0
    answer_deadline_s: float = 2.0  # lockstep: wall seconds to wait for a tick's commands
    start_deadline_s: float = 60.0  # wall seconds to wait for every agent before starting anyway
    max_ticks: int | None = None
    stop_when_done: bool = True  # stop when the coordinator says the mission is done


class SimService:
    """Owns a SimCore and the bus; `run()` loops until stopped."""

    def __init__(self, bus: Bus, scenario: Scenario, opts: SimOptions):
        self.bus = bus
        self.keys = bus.keys
        self.opts = opts
        self.core = SimCore(scenario, seed=opts.seed)
        self.robots = list(self.core.robots)
        self.period_s = scenario.profile(scenario.robots[0]).control_period_s
        self.alive: set[str] = set()
        self.answered: dict[str, int] = {}
        self.late_commands = 0
        self.cond = threading.Condition()
        self.stop = threading.Event()
        self.mission_done = False
        for rid in self.robots:
            bus.subscribe(self.keys.robot(rid, "cmd"), Command, self._on_command)
        bus.watch(self.keys.alive_robots, self._on_alive)
        bus.subscribe(self.keys.mission_state, MissionState, self._on_mission)
        bus.queryable(self.keys.sim_world, self._world_query)
        bus.token(self.keys.alive("sim"))

    def _world_query(self, key: str, params: dict[str, str]):
        if params:
            raise QueryRefused(f"{key} takes no parameters, got {sorted(params)}")
        return self.core.world()

    def _on_alive(self, key: str, up: bool) -> None:
        rid = key.rsplit("/", 1)[-1]
        with self.cond:
            if up:
                self.alive.add(rid)
            else:
                self.alive.discard(rid)
            self.cond.notify_all()

    def _on_mission(self, msg: MissionState, key: str) -> None:
        if msg.done and self.opts.stop_when_done:
            self.mission_done = True
            with self.cond:
                self.cond.notify_all()

    def _on_command(self, cmd: Command, key: str) -> None:
        rid = key.split("/")[-2]
        if cmd.robot != rid:
            self.bus.stats.rejected[key] += 1
            log.warning("command for %s published on %s's key: refused", cmd.robot, rid)
            return
        with self.cond:
            if cmd.tick != self.core.tick:
                return  # an answer to an old tick: the robot keeps its last command
            self.core.set_command(rid, cmd.u_mps, cmd.w_radps)
            self.answered[rid] = cmd.tick
            self.cond.notify_all()

    def _answered(self, tick: int) -> bool:
        """Every live robot has answered `tick` (or the loop is stopping)."""
        if self.stop.is_set() or self.mission_done:
            return True
        return all(self.answered.get(r) == tick for r in self.alive if r in self.robots)

    def _publish_tick(self) -> None:
        for tel in self.core.telemetries():
            self.bus.put(self.keys.robot(tel.robot, "telemetry"), tel)
        truth = self.core.truth()
        self.bus.put(self.keys.sim_truth, truth)

    def _wait_start(self) -> None:
        deadline = time.monotonic() + self.opts.start_deadline_s
        with self.cond:
            ok = self.cond.wait_for(
                lambda: self.stop.is_set() or self.alive >= set(self.robots),
                timeout=max(0.0, deadline - time.monotonic()),
            )
        if not ok:
            log.warning(
                "starting without %s: not alive after %.0f s",
                set(self.robots) - self.alive,
                self.opts.start_deadline_s,
            )

    def run(self) -> int:
        if self.opts.lockstep:
            self._wait_start()
        period = self.period_s
        next_wall = time.monotonic()
        while not self.stop.is_set() and not self.mission_done:
            if self.opts.max_ticks is not None and self.core.tick >= self.opts.max_ticks:
                break
            tick = self.core.tick
            self._publish_tick()
            if self.opts.lockstep:
                deadline = time.monotonic() + self.opts.answer_deadline_s
                with self.cond:
                    self.cond.wait_for(lambda t=tick: self._answered(t), timeout=self.opts.answer_deadline_s)
                    late = [r for r in self.alive if r in self.robots and self.answered.get(r) != tick]
                    if late and time.monotonic() >= deadline:
                        self.late_commands += len(late)
                        self.core.late_commands = self.late_commands
                    self.core.step()
            else:
                with self.cond:
                    self.core.step()
                next_wall += period / max(self.opts.speed, 1e-6)
                self.stop.wait(max(0.0, next_wall - time.monotonic()))
        self._publish_tick()
        return 0


def run(options: ZenohOptions, scenario: Scenario, opts: SimOptions) -> int:
    with Bus(options, name="sim") as bus:
        svc = SimService(bus, scenario.resolved(), opts)
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, lambda *_: (svc.stop.set(), _notify(svc)))
        return svc.run()


def _notify(svc: SimService) -> None:
    with svc.cond:
        svc.cond.notify_all()
