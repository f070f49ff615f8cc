"""Seeded field trials: random fields, a whole mission run in-process on each, scored as `swarm up --json` does.

The tests of the sweep's quality and `swarm bench mission` run the same trials: a field of a size that grows with
the fleet, random mines and obstacles (placed by the scenario's own [random] section, so a trial is a plain
scenario file that `swarm up --scenario` can replay), the robots lined up along the left edge. Each trial runs in
its own process (they are independent and CPU-bound), and the thesis strategy (each robot explores to a goal)
can run on the same field as the baseline.
"""

from __future__ import annotations

import dataclasses
import math
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from shared.kinematics import load_profile
from shared.scenario import Scenario, parse_scenario


@dataclass(frozen=True)
class Trial:
    seed: int
    robots: int
    mines: int
    obstacles: int
    kind: str = "sweep"  # or "explore" (the thesis baseline on the same field)
    width_m: float | None = None
    height_m: float | None = None
    scenario: str | None = None  # a scenario file instead of a random field (robots, mines, obstacles unused)
    profile: str = "thesis-robot"  # every robot's (shared/profiles): the default weaves; "thesis-robot-straight"
    # drives straight lanes, "thesis-robot-swing" swings on the spot
    lane_overlap: float | None = None  # the mission's (metres; None: the scenario's default, 0.005)
    passes: int | None = None  # the mission's detector passes over each point (None: the scenario's, 1)

    def __post_init__(self) -> None:
        load_profile(self.profile)  # an unknown name fails here, not in a worker

    @property
    def name(self) -> str:
        if self.scenario:
            name = f"{self.scenario.rsplit('/', 1)[-1].removesuffix('.toml')}-seed{self.seed}"
        else:
            name = f"field-{self.seed}-{self.robots}r-{self.mines}m-{self.obstacles}o"
            if self.profile != "thesis-robot":
                name = f"{name}-{self.profile.removeprefix('thesis-robot-')}"
        if self.passes is not None:
            name = f"{name}-passes{self.passes}"
        return name if self.lane_overlap is None else f"{name}-overlap{self.lane_overlap * 1000:g}mm"


def trial_set(n: int = 10, *, first_seed: int = 1) -> list[Trial]:
    """n seeded fields spanning 3 to 8 robots, 5 to 30 mines and 1 to 4 obstacles (the issue's range)."""
    out = []
    for k in range(n):
        f = k / max(1, n - 1)
        out.append(Trial(seed=first_seed + k, robots=3 + round(5 * f), mines=5 + round(25 * f),
                         obstacles=1 + k % 4))
    return out


def field_size(robots: int) -> tuple[float, float]:
    """A field that gives each robot about 0.8 m2: 1.8 x 1.5 m (the thesis board) for three, growing."""
    area = max(2.7, 0.8 * robots)
    height = round(max(1.5, math.sqrt(area / 1.4)), 2)
    return round(area / height, 2), height


def scenario_text(t: Trial) -> str:
    w, h = (t.width_m, t.height_m) if t.width_m and t.height_m else field_size(t.robots)
    spacing = min(0.2, (h - 0.2) / max(1, t.robots - 1))
    lines = [f'name = "{t.name}"', "[field]", f"width = {w}", f"height = {h}", "cell = 0.01", "[random]",
             f"seed = {t.seed}", f"mines = {t.mines}", f"obstacles = {t.obstacles}",
             "obstacle_radius = [0.04, 0.08]", "min_spacing = 0.12", "start_clearance = 0.25",
             "mine_edge_clearance = 0.06"]
    rng = np.random.default_rng(t.seed)
    for i in range(t.robots):
        y = 0.1 + i * spacing
        gx, gy = float(rng.uniform(0.6 * w, w - 0.15)), float(rng.uniform(0.15, h - 0.15))
        lines += ["[[robots]]", f'id = "r{i + 1}"', f"start = [0.1, {y:.3f}, 0.0]",
                  f"goal = [{gx:.3f}, {gy:.3f}]", f'profile = "{t.profile}"']
    planner = "potential" if t.kind == "explore" else "astar"
    lines += ["[mission]", f'kind = "{t.kind}"', f'planner = "{planner}"']
    if t.lane_overlap is not None:
        lines.append(f"lane_overlap = {t.lane_overlap}")
    if t.passes is not None:
        lines.append(f"passes = {t.passes}")
    return "\n".join(lines) + "\n"


def trial_scenario(t: Trial) -> Scenario:
    import tomllib

    if t.scenario:
        from shared.scenario import load_scenario

        sc = load_scenario(t.scenario)
        if t.profile != "thesis-robot":
            sc = dataclasses.replace(sc, robots=tuple(dataclasses.replace(r, profile=t.profile) for r in sc.robots),
                                     profiles={})
        mission = dataclasses.replace(sc.mission, kind=t.kind)
        if t.lane_overlap is not None:
            mission = dataclasses.replace(mission, lane_overlap=t.lane_overlap)
        if t.passes is not None:
            mission = dataclasses.replace(mission, passes=t.passes)
        return dataclasses.replace(sc, mission=mission)
    return parse_scenario(tomllib.loads(scenario_text(t)), source=f"<trial {t.name}>")


def run_trial(t: Trial) -> dict:
    """One whole mission in this process; the SPEC section 8 summary plus the trial's parameters."""
    from services.inproc import run_mission
    from services.up import score

    sc = trial_scenario(t)
    res = run_mission(sc, seed=t.seed)
    doc = score(sc, res.state, res.truth, res.map, wall_time_s=res.wall_time_s, completed=res.state.done)
    doc["mines_run_over_known"] = res.mines_run_over_known
    doc["trial"] = {"seed": t.seed, "robots": t.robots, "mines": t.mines, "obstacles": t.obstacles,
                    "kind": t.kind, "profile": t.profile, "lane_overlap": sc.mission.lane_overlap,
                    "passes": sc.mission.passes}
    doc["free_area_m2"] = round(sc.resolved().free_area_m2(), 4)
    return doc


def run_trials(trials: list[Trial], *, workers: int | None = None) -> list[dict]:
    """Every trial, each in a worker process (as many as cores by default), results in the trials' order."""
    workers = workers or max(1, min(len(trials), os.cpu_count() or 1))
    if workers == 1:
        return [run_trial(t) for t in trials]
    with ProcessPoolExecutor(max_workers=workers) as ex:
        return list(ex.map(run_trial, trials))
