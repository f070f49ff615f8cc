"""`swarm up`: a whole simulated mission, every service a process of its own, supervised, then scored.

Starts the embedded router (unless --connect names one), the simulator, the coordinator, one agent per robot and
the viewer; watches the mission on the bus until the coordinator reports it done (or the scenario's time limit
passes in simulated time, or a vital service dies); stops every child cleanly (SIGINT, then SIGTERM, then kill);
returns the summary of SPEC section 8.
"""

from __future__ import annotations

import json
import logging
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shared.bus import Bus, ZenohOptions
from shared.messages import MapUpdate, MissionState, SimTruth
from shared.scenario import Scenario

log = logging.getLogger("swarm.up")
MATCH_RADIUS_M = 0.05  # a reported mine within this of a true one counts as found (SPEC section 8)


@dataclass(frozen=True)
class UpOptions:
    scenario_path: str | None = None
    robots: int | None = None
    viewer: str = "spawn"
    seed: int = 0
    db: str | None = None
    run_dir: str | None = None
    wall_timeout_s: float = 1800.0
    start_timeout_s: float = 60.0


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Child:
    """A service process with its log file."""

    def __init__(self, name: str, args: list[str], log_dir: Path, *, vital: bool, module: str = "services.cli",
                 stdout: bool = False):
        """`python -m module *args`, its stderr (and its stdout, unless `stdout` or the router's: a pipe) in
        log_dir/name.log."""
        self.name = name
        self.vital = vital
        self.log_path = log_dir / f"{name}.log"
        self.log_file = open(self.log_path, "wb")  # noqa: SIM115 - closed in stop()
        cmd = [sys.executable, "-m", module, *args]
        piped = stdout or name == "router"
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE if piped else self.log_file,
                                     stderr=self.log_file, stdin=subprocess.DEVNULL)
        self.reported = False

    def stop(self, grace_s: float = 5.0) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                self.proc.terminate()
                try:
                    self.proc.wait(timeout=2.0)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait(timeout=2.0)
        self.log_file.close()


def _wait_router_line(child: Child, timeout_s: float) -> dict:
    """The router prints one JSON line when it listens; wait for it with a deadline."""
    assert child.proc.stdout is not None
    result: dict = {}
    done = threading.Event()

    def reader() -> None:
        assert child.proc.stdout is not None
        for raw in child.proc.stdout:
            line = raw.decode(errors="replace").strip()
            if not result and line.startswith("{"):
                try:
                    result.update(json.loads(line))
                    done.set()
                except json.JSONDecodeError:
                    pass
            child.log_file.write(raw)
            child.log_file.flush()
        done.set()

    threading.Thread(target=reader, daemon=True, name="router-stdout").start()
    if not done.wait(timeout_s) or not result:
        raise RuntimeError(f"router did not start within {timeout_s} s (see {child.log_path})")
    return result


class Scorer:
    """Listens to the mission on the bus and computes the summary against the simulator's ground truth."""

    def __init__(self, bus: Bus):
        self.cond = threading.Condition()
        self.state: MissionState | None = None
        self.truth: SimTruth | None = None
        self.map: MapUpdate | None = None
        self.first_tick_wall: float | None = None
        bus.subscribe(bus.keys.mission_state, MissionState, self._on_state)
        bus.subscribe(bus.keys.sim_truth, SimTruth, self._on_truth)
        bus.subscribe(bus.keys.map_update, MapUpdate, self._on_map)

    def _on_state(self, msg: MissionState, key: str) -> None:
        with self.cond:
            self.state = msg
            self.cond.notify_all()

    def _on_truth(self, msg: SimTruth, key: str) -> None:
        with self.cond:
            if self.first_tick_wall is None:
                self.first_tick_wall = time.monotonic()
            if self.truth is None or msg.tick >= self.truth.tick:
                self.truth = msg
            # no notify: the truth comes every tick, the wait loop looks at its time limit twice a second

    def _on_map(self, msg: MapUpdate, key: str) -> None:
        with self.cond:
            if self.map is None or msg.stamp_s >= self.map.stamp_s:
                self.map = msg
            self.cond.notify_all()


def score(scenario: Scenario, state: MissionState | None, truth: SimTruth | None, mmap: MapUpdate | None,
          *, wall_time_s: float, completed: bool, detections_lost: int = 0) -> dict:
    """The summary of SPEC section 8."""
    resolved = scenario.resolved()
    profile = scenario.profile(scenario.robots[0])
    n = len(scenario.robots)
    free = resolved.free_area_m2()
    lower_bound = free / (n * profile.swath_m * profile.safe_sweep_speed_mps())
    true_mines = np.array([(m.x, m.y) for m in resolved.mines]).reshape(-1, 2)
    reported = [m for m in (mmap.mines if mmap else ()) if m.status != "rejected"]
    rep = np.array([(m.x, m.y) for m in reported]).reshape(-1, 2)
    found = 0
    errors: list[float] = []
    unmatched = np.ones(len(rep), dtype=bool)  # reported mines with no true mine within the match radius
    if len(true_mines) and len(rep):
        d = np.hypot(true_mines[:, None, 0] - rep[None, :, 0], true_mines[:, None, 1] - rep[None, :, 1])
        nearest_rep = d.min(axis=1)
        found = int((nearest_rep <= MATCH_RADIUS_M).sum())
        errors = [float(v) for v in nearest_rep[nearest_rep <= MATCH_RADIUS_M]]
        unmatched = d.min(axis=0) > MATCH_RADIUS_M
    confirmed = np.array([m.status == "confirmed" for m in reported], dtype=bool)
    return {
        "scenario": scenario.name,
        "mission": scenario.mission.kind,
        "robots": n,
        "completed": completed,
        "sim_time_s": round(truth.stamp_s, 3) if truth else 0.0,
        "wall_time_s": round(wall_time_s, 3),
        "coverage": round(state.coverage, 4) if state else 0.0,
        "lower_bound_s": round(lower_bound, 3),
        "time_ratio": round(truth.stamp_s / lower_bound, 3) if truth and lower_bound > 0 else None,
        "mines_true": len(true_mines),
        "mines_found": found,
        "false_alarms": int(unmatched.sum()),
        # of those, the ones the fleet confirmed (the "false alarms after confirmation"); and the candidates
        # the mission ended with, neither confirmed nor rejected (reported as mines: a suspect is marked)
        "false_alarms_confirmed": int((unmatched & confirmed).sum()),
        "candidates_open": int((~confirmed).sum()),
        "localization_error_m": round(float(np.median(errors)), 4) if errors else None,
        "collisions": truth.collisions if truth else 0,
        "mines_run_over": truth.mines_run_over if truth else 0,
        "mines_run_over_known": getattr(truth, "mines_run_over_known", 0) if truth else 0,
        "detections_lost": detections_lost,
        "goals_reached": state.goals_reached if state else 0,
    }


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def run(options: ZenohOptions, scenario: Scenario, opts: UpOptions) -> dict:
    """Run the mission to its end and return its summary."""
    t0 = time.monotonic()
    run_dir = Path(opts.run_dir or os.environ.get("SWARM_RUN_DIR") or
                   Path("swarm-runs") / time.strftime("%Y%m%d-%H%M%S"))
    run_dir.mkdir(parents=True, exist_ok=True)
    children: list[Child] = []
    stop = threading.Event()
    prev = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            prev[sig] = signal.signal(sig, lambda *_: stop.set())
    common_scn: list[str] = ["--scenario", opts.scenario_path] if opts.scenario_path else []
    if opts.robots:
        common_scn += ["--robots", str(opts.robots)]
    completed = False
    failed = False  # a vital service died, or the run was interrupted
    first_tick = None
    end_wall: float | None = None
    state = truth = mmap = None
    try:
        if options.connect:
            endpoint = options.connect[0]
            child_opts = options
        else:
            endpoint = f"tcp/127.0.0.1:{free_port()}"
            r = Child("router", ["router", "--listen", endpoint, "--fleet", options.fleet], run_dir, vital=True)
            children.append(r)
            _wait_router_line(r, opts.start_timeout_s)
            child_opts = options.connected_to(endpoint)
        zargs = child_opts.as_args()
        db = opts.db or str(Path(tempfile.mkdtemp(prefix="swarm-")) / "coordinator.sqlite")
        with Bus(child_opts, name="up") as bus:
            scorer = Scorer(bus)
            children.append(Child("coordinator", ["coordinator", *common_scn, "--db", db, *zargs], run_dir,
                                  vital=True))
            children.append(Child("sim", ["sim", *common_scn, "--seed", str(opts.seed), *zargs], run_dir,
                                  vital=True))
            for spec in scenario.robots:
                children.append(Child(f"agent-{spec.id}", ["agent", *common_scn, "--robot", spec.id,
                                                           "--state-dir", str(run_dir / "state"), *zargs],
                                      run_dir, vital=False))
            viewer = opts.viewer
            if viewer == "spawn" and not _has_display():
                viewer = f"save:{run_dir / 'mission.rrd'}"
                log.warning("no display: saving the viewer's recording to %s (open it with `rerun %s`)",
                            viewer[5:], viewer[5:])
            if viewer != "none":
                vargs = ["--spawn"] if viewer == "spawn" else ["--web"] if viewer == "web" else ["--save",
                                                                                                   viewer[5:]]
                children.append(Child("viewer", ["viewer", *common_scn, *vargs, *zargs], run_dir, vital=False))
            time_limit = scenario.mission.time_limit_s
            deadline = t0 + opts.wall_timeout_s
            while not stop.is_set():
                with scorer.cond:
                    scorer.cond.wait(timeout=0.5)
                    state, truth, mmap = scorer.state, scorer.truth, scorer.map
                if state is not None and state.done:
                    completed = True
                    break
                if truth is not None and truth.stamp_s > time_limit:
                    log.error("mission not done after %.0f s of simulated time: stopping", time_limit)
                    break
                if time.monotonic() > deadline:
                    log.error("mission not done after %.0f s of wall time: stopping", opts.wall_timeout_s)
                    break
                dead = [c for c in children if c.proc.poll() is not None and not c.reported]
                for c in dead:
                    c.reported = True
                    log.error("%s exited with code %s (log: %s)", c.name, c.proc.returncode, c.log_path)
                if any(c.vital for c in dead):
                    failed = True
                    break
            end_wall = time.monotonic()  # the mission's end as seen here, before the services are stopped
            # the last map and state, after the final messages have arrived
            with scorer.cond:
                scorer.cond.wait_for(lambda: scorer.map is not None or scorer.state is not None, timeout=1.0)
                state, truth, mmap = scorer.state or state, scorer.truth or truth, scorer.map or mmap
                first_tick = scorer.first_tick_wall
    finally:
        for c in reversed(children):
            c.stop()
        for sig, handler in prev.items():
            signal.signal(sig, handler)
    failed = failed or (stop.is_set() and not completed)
    summary = score(scenario, state, truth, mmap, wall_time_s=time.monotonic() - t0, completed=completed)
    summary["ran_to_end"] = not failed
    # the first tick to the end of the mission (done, time limit or a failure), the services' stopping left out
    summary["mission_wall_s"] = (round(end_wall - first_tick, 3) if first_tick is not None and end_wall is not None
                                 else None)
    summary["stop_wall_s"] = round(time.monotonic() - end_wall, 3) if end_wall is not None else None
    summary["run_dir"] = str(run_dir)
    if math.isnan(summary["wall_time_s"]):
        summary["wall_time_s"] = 0.0
    return summary
