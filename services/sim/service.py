"""The simulator service: the world's pure core (services/sim/core.py) wired to the bus.

Lockstep mode: every tick the simulator publishes each robot's Telemetry, then waits until every live robot's
agent has answered that tick with a Command (a deadline after which a silent robot keeps its last command and is
counted late), then steps; when every robot that was alive is gone at once (the simulator's own link lost), it
waits for one to come back rather than run on with nobody steering. Real-time mode: steps on the wall clock,
scaled by a speed factor.

A robot in `hil_robots` runs its real firmware in simavr (services/sim/hil_bridge.py): no simulated Telemetry
for it, no Command awaited over the bus; its agent talks to the firmware's pty, and its body moves from the
wheel speeds of the harness's motor model.
"""

from __future__ import annotations

import json
import logging
import signal
import threading
import time
from dataclasses import dataclass, field

from services.sim.core import SimCore
from services.sim.hil_bridge import EVENT_KIND, FirmwareRobot, check_hil_robots, hil_key
from shared.bus import Bus, QueryRefused, ZenohOptions
from shared.messages import Command, Event, MissionState
from shared.scenario import Scenario

log = logging.getLogger("swarm.sim")
LATE_SILENT_S = 3.0  # wall seconds of late answers from a robot alive that make the subscriptions suspect
REDECLARE_S = 5.0  # ... and then they are declared anew this often


@dataclass(frozen=True)
class SimOptions:
    lockstep: bool = True
    speed: float = 1.0  # real-time mode: simulated seconds per wall second
    seed: int = 0
    answer_deadline_s: float = 2.0  # lockstep: wall seconds to wait for a tick's commands
    start_deadline_s: float = 60.0  # wall seconds to wait for every agent before starting anyway
    regain_deadline_s: float = 30.0  # lockstep: wall seconds to wait for a robot when every one alive is gone
    max_ticks: int | None = None
    stop_when_done: bool = True  # stop when the coordinator says the mission is done
    hil_robots: dict[str, str] = field(default_factory=dict)  # robot id -> firmware ELF run in simavr


class SimService:
    """Owns a SimCore and the bus; `run()` loops until stopped."""

    def __init__(self, bus: Bus, scenario: Scenario, opts: SimOptions):
        self.bus = bus
        self.keys = bus.keys
        self.opts = opts
        self.core = SimCore(scenario, seed=opts.seed)
        self.robots = list(self.core.robots)
        self.robot_ids = frozenset(self.robots)
        self.period_s = scenario.profile(scenario.robots[0]).control_period_s
        self.alive: set[str] = set()
        self.steered = False  # a robot has been alive since the world last ran on with none
        self.answered: dict[str, int] = {}
        self.late_commands = 0
        self.late_since: dict[str, float] = {}  # robot -> wall time since which each tick found it late
        self.last_redeclare = -1e9
        self.cond = threading.Condition()
        self.stop = threading.Event()
        self.mission_done = False
        self._contacts_logged = 0  # contacts written to the log so far
        # one subscription for every robot's commands: one thread takes a tick's answers one after the other
        # (one per robot woke eight threads a tick, each in turn for the GIL)
        bus.subscribe(self.keys.all_robots("cmd"), Command, self._on_command)
        bus.watch(self.keys.alive_robots, self._on_alive)
        bus.subscribe(self.keys.mission_state, MissionState, self._on_mission)
        bus.queryable(self.keys.sim_world, self._world_query)
        self.hil: dict[str, FirmwareRobot] = {}
        try:
            check_hil_robots(self.robots, opts.hil_robots)
            for rid, elf in opts.hil_robots.items():
                fw = FirmwareRobot(
                    rid,
                    elf,
                    scenario.profile(scenario.robot(rid)),
                    battery_v=self.core.telemetry(rid).battery_v,
                )
                self.hil[rid] = fw
                log.info(
                    "%s runs the firmware %s in simavr: its agent's link is serial:%s (debug serial0 %s)",
                    rid,
                    elf,
                    fw.serial3,
                    fw.serial0,
                )
                bus.queryable(hil_key(self.keys, rid), lambda key, params, fw=fw: self._hil_event(fw))
                bus.put(self.keys.event, self._hil_event(fw))
        except BaseException:
            self.close_hil()
            raise
        bus.token(self.keys.alive("sim"))

    def _hil_event(self, fw: FirmwareRobot) -> Event:
        return Event(
            stamp_s=self.core.time_s,
            source="sim",
            kind=EVENT_KIND,
            text=json.dumps(fw.summary()),
            robot=fw.robot,
        )

    def close_hil(self) -> None:
        """Stop every firmware robot's harness (its final counters logged and published)."""
        for fw in self.hil.values():
            if fw.proc.poll() is None:
                summary = fw.summary()
                log.info("%s firmware final %s", fw.robot, json.dumps(summary))
                self.bus.put(self.keys.event, self._hil_event(fw))
            fw.close()

    def _world_query(self, key: str, params: dict[str, str]):
        if params:
            raise QueryRefused(f"{key} takes no parameters, got {sorted(params)}")
        return self.core.world()

    def _on_alive(self, key: str, up: bool) -> None:
        rid = key.rsplit("/", 1)[-1]
        with self.cond:
            if up:
                self.alive.add(rid)
                self.steered = self.steered or rid in self.robots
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
        if rid not in self.robot_ids:
            self.bus.stats.rejected[key] += 1
            return  # not a robot of this world (another scenario's on the same fleet)
        if cmd.robot != rid:
            self.bus.stats.rejected[key] += 1
            log.warning("command for %s published on %s's key: refused", cmd.robot, rid)
            return
        with self.cond:
            if cmd.tick != self.core.tick:
                return  # an answer to an old tick: the robot keeps its last command
            self.core.set_command(rid, cmd.u_mps, cmd.w_radps)
            self.answered[rid] = cmd.tick
            if self._answered(cmd.tick):  # the tick's loop wakes once, for the last answer
                self.cond.notify_all()

    def _answered(self, tick: int) -> bool:
        """Every live robot has answered `tick` (or the loop is stopping)."""
        if self.stop.is_set() or self.mission_done:
            return True
        return all(self.answered.get(r) == tick for r in self.alive if r in self.robots and r not in self.hil)

    def _publish_tick(self) -> None:
        for tel in self.core.telemetries():
            if tel.robot in self.hil:
                continue  # its agent reads the firmware's own telemetry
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

    def _wait_regain(self) -> None:
        """Lockstep with every robot that was alive gone: the world waits for one to come back (for at most
        regain_deadline_s) instead of running on with nobody steering. Its own link lost looks so (its router
        killed: every token goes at once), and a fault run's world then ran 200 s in a second that no agent saw:
        a robot turning when it went came back 0.6 rad off, and mapped the other robot as obstacles."""
        robots = set(self.robots)
        with self.cond:
            if not self.steered or self.alive & robots:
                return
        self._event("robots_gone", f"every robot's agent gone at tick {self.core.tick}: the world waits up to "
                                   f"{self.opts.regain_deadline_s:.0f} s for one to come back")
        with self.cond:
            back = self.cond.wait_for(
                lambda: self.stop.is_set() or self.mission_done or bool(self.alive & robots),
                timeout=self.opts.regain_deadline_s,
            )
            if not back:
                self.steered = False  # gone for good: the world runs on, their watchdogs stop them
            who = ", ".join(sorted(self.alive & robots))
        if back and who:
            self._event("robots_back", f"{who} back at tick {self.core.tick}: the world goes on", logging.INFO)
        elif not back:
            self._event("robots_gone", f"no robot back after {self.opts.regain_deadline_s:.0f} s: the world runs "
                                       "on without them")

    def _event(self, kind: str, text: str, level: int = logging.WARNING) -> None:
        log.log(level, "%s", text)
        self.bus.put(self.keys.event, Event(stamp_s=self.core.time_s, source="sim", kind=kind, text=text))

    def _step_hil(self) -> None:
        """Each firmware robot: this tick's true sensor inputs in, one control period of firmware, and its
        wheel speeds set as the body's for the next core step."""
        for rid, fw in self.hil.items():
            with self.cond:
                ranges, metal = self.core.sensor_inputs(rid)
                battery_v = self.core.telemetry(rid).battery_v
            wl, wr = fw.step(ranges, metal, battery_v=battery_v)
            with self.cond:
                self.core.set_wheel_override(rid, wl, wr)

    def run(self) -> int:
        try:
            return self._run()
        finally:
            self.close_hil()

    def _maybe_redeclare(self, late: list[str], now: float) -> None:
        """A robot alive (its token) whose commands have not come for LATE_SILENT_S: every REDECLARE_S, the
        simulator's subscriptions are declared anew (shared/bus.py `redeclare`: a healed cut has left a
        client's declarations unknown beyond its own router; the agent's commands would find no subscriber)."""
        for r in list(self.late_since):
            if r not in late:
                del self.late_since[r]
        for r in late:
            self.late_since.setdefault(r, now)
        stuck = [r for r, t in self.late_since.items() if now - t >= LATE_SILENT_S]
        if stuck and now - self.last_redeclare >= REDECLARE_S:
            self.last_redeclare = now
            n = self.bus.redeclare()
            log.info("no command from %s for %.0f s: %d subscriptions declared anew", ", ".join(sorted(stuck)),
                     LATE_SILENT_S, n)

    def _log_contacts(self) -> None:
        """Every new collision and mine run over, in the simulator's log (where and with what)."""
        if self.core.collisions + self.core.mines_run_over == self._contacts_logged:
            return  # (every contact counts in one of the two: no copy of the list a tick)
        contacts = self.core.contacts()
        for c in contacts[self._contacts_logged:]:
            log.warning("tick %d: %s %s at (%.3f, %.3f): %s", c.tick, c.robot,
                        "ran over" if c.kind == "mine" else "collided with", c.x, c.y, c.other)
        self._contacts_logged = len(contacts)

    def _run(self) -> int:
        if self.opts.lockstep:
            self._wait_start()
        period = self.period_s
        next_wall = time.monotonic()
        while not self.stop.is_set() and not self.mission_done:
            if self.opts.max_ticks is not None and self.core.tick >= self.opts.max_ticks:
                break
            if self.opts.lockstep:
                self._wait_regain()
            tick = self.core.tick
            self._publish_tick()
            self._step_hil()
            if self.opts.lockstep:
                deadline = time.monotonic() + self.opts.answer_deadline_s
                for rid, fw in self.hil.items():  # its answer goes to the firmware's UART, not the bus
                    if rid in self.alive and not fw.wait_answer(max(0.0, deadline - time.monotonic())):
                        self.late_commands += 1
                with self.cond:
                    self.cond.wait_for(
                        lambda t=tick: self._answered(t), timeout=max(0.0, deadline - time.monotonic())
                    )
                    late = [
                        r
                        for r in self.alive
                        if r in self.robots and r not in self.hil and self.answered.get(r) != tick
                    ]
                    if late and time.monotonic() >= deadline:
                        self.late_commands += len(late)
                    self.core.late_commands = self.late_commands
                    self.core.step()
                self._maybe_redeclare(late, time.monotonic())
            else:
                with self.cond:
                    self.core.step()
                next_wall += period / max(self.opts.speed, 1e-6)
                self.stop.wait(max(0.0, next_wall - time.monotonic()))
            self._log_contacts()
        self._publish_tick()
        return 0


def run(options: ZenohOptions, scenario: Scenario, opts: SimOptions) -> int:
    check_hil_robots([r.id for r in scenario.robots], opts.hil_robots)  # before the bus: fail fast
    with Bus(options, name="sim") as bus:
        svc = SimService(bus, scenario.resolved(), opts)
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, lambda *_: (svc.stop.set(), _notify(svc)))
        return svc.run()


def _notify(svc: SimService) -> None:
    with svc.cond:
        svc.cond.notify_all()
