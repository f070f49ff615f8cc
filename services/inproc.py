"""A whole mission in one process without the bus: SimCore, one AgentCore per robot and the coordinator's
Mission, stepped in lockstep. The same pure cores the services run; used by tests that need many seeded runs
and by benchmarks. (The services' own wiring is tested separately through a real router.)
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from services.coordinator.mission import Mission
from services.coordinator.store import Store
from services.robot_agent.agent import AgentCore
from services.sim.core import SimCore
from shared.messages import Detection, MapUpdate, MissionState, SimTruth
from shared.scenario import Scenario


@dataclass
class InprocResult:
    state: MissionState
    truth: SimTruth
    map: MapUpdate
    wall_time_s: float
    events: list[str] = field(default_factory=list)
    contacts: list = field(default_factory=list)
    mines_run_over_known: int = 0  # run-overs of a mine the fleet had already reported: always 0


def run_mission(scenario: Scenario, *, seed: int = 0, db: str | Path | None = None, max_ticks: int | None = None,
                on_tick=None, kill: dict[str, int] | None = None) -> InprocResult:
    """Run to the end (mission done or the time limit); `on_tick(tick, sim, agents, mission)` may intervene.

    `kill` {robot: tick}: that robot's agent dies at that tick, as a kill -9 would leave it: no more commands (its
    robot's watchdog stops it where it is), no more poses, and the coordinator told it is gone."""
    t0 = time.monotonic()
    sc = scenario.resolved()
    sim = SimCore(sc, seed=seed)
    agents = {r.id: AgentCore(r, sc.profile(r), sc) for r in sc.robots}
    db = db or Path(tempfile.mkdtemp(prefix="swarm-inproc-")) / "mission.sqlite"
    store = Store(db)
    mission = Mission(sc, store)
    seqs = dict.fromkeys(agents, 0)
    events: list[str] = []
    for rid in agents:
        mission.on_alive(rid, True)
    ts = sc.profile(sc.robots[0]).control_period_s
    limit = max_ticks if max_ticks is not None else int(sc.mission.time_limit_s / ts)
    known_map = None
    run_over_known = 0
    dead: set[str] = set()
    for tick in range(limit):
        now = tick * ts
        for rid, at in (kill or {}).items():
            if at == tick and rid not in dead:
                dead.add(rid)
                mission.on_alive(rid, False)
        for task in mission.tick(now):
            if task.robot not in dead:
                agents[task.robot].on_task(task)
        out = mission.drain()
        for task in out.tasks:
            if task.robot not in dead:
                agents[task.robot].on_task(task)
        events += [e.text for e in out.events]
        if tick % 5 == 0:
            m = mission.map_update()
            if m.mines != known_map:
                known_map = m.mines
                for a in agents.values():
                    a.on_map_mines(m.mines)
        for tel in sim.telemetries():
            if tel.robot in dead:
                continue
            a = agents[tel.robot]
            res = a.on_telemetry(tel)
            sim.set_command(tel.robot, res.command.u_mps, res.command.w_radps)
            for other in agents.values():
                other.on_other_pose(tel.robot, res.pose.x, res.pose.y, res.pose.phi, res.pose.stamp_s)
            mission.on_pose(res.pose)
            for d in res.detections:
                det = Detection(robot=tel.robot, seq=seqs[tel.robot], stamp_s=tel.stamp_s, kind=d.kind, x=d.x,
                                y=d.y, size_m=d.size_m, sigma_m=d.sigma_m)
                seqs[tel.robot] += 1
                mission.on_detection(det)
            events += [f"{tel.robot}: {e}" for e in res.events]
            mission.on_status(a.status())
        mission.drain()
        if on_tick is not None:
            on_tick(tick, sim, agents, mission)
        n_contacts = len(sim.contacts())
        sim.step()
        for c in sim.contacts()[n_contacts:]:
            if c.kind == "mine":
                known = [(m.x, m.y) for m in mission.map.candidates if m.status != "rejected"]
                if any((c.x - x) ** 2 + (c.y - y) ** 2 <= 0.05**2 for x, y in known):
                    run_over_known += 1
                    a = agents[c.robot]
                    leg = a.legs[0] if a.legs else None
                    events.append(f"KNOWN RUN-OVER {c} by {c.robot}: task {a.task.kind if a.task else None} "
                                  f"leg {leg.kind if leg else None} backoff {a.backoff} "
                                  f"known {[(round(x, 3), round(y, 3)) for x, y in a.mines]}")
        if mission.done:
            break
    result = InprocResult(mission.state(), sim.truth(), mission.map_update(), time.monotonic() - t0, events,
                          sim.contacts(), run_over_known)
    store.close()
    return result
