"""Bench `agent`: the robot agent's control-step time (AgentCore.on_telemetry) per tick, against the tick budget.

A sweep mission on the thesis arena with its mines plus unknown obstacles and extra mines (so the agent meets
range-sensor obstacles and metal, and replans), run in one process with services/inproc.run_mission. Every
agent's `on_telemetry` is timed (time.perf_counter around the call); ticks whose events include a replan, a
back-off or a new path are counted as replanning ticks and reported on their own.

Baseline, measured in the same run on the same ticks: the straightforward agent that replans from scratch every
tick (the same planner on the same grid from the robot's pose to its current leg's target, then the B-spline
smoothing), i.e. the step time plus that plan. The ratio says what planning only on events buys.
Target (issue 5): p99 under 10 ms on the thesis arena; the tick budget is the control period (100 ms).
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np

from bench import machine, target
from services.inproc import run_mission
from services.robot_agent.planning import get_planner, smooth_path
from shared.scenario import RandomSpec, Scenario, load_scenario

TARGET_P99_MS = 10.0
MAX_TICKS = 1500  # 150 s of mission: every robot sweeps, meets mines and obstacles, replans
REPLAN_WORDS = ("replan", "backed off", "metal at", "detour", "no path", "planned round")


def bench_scenario(seed: int = 5) -> Scenario:
    """The thesis arena (3 robots, its known obstacles and mines) with 4 unknown obstacles and 8 more mines."""
    sc = load_scenario(None)
    sc = replace(sc, random=RandomSpec(seed=seed, mines=8, obstacles=4, obstacle_radius=(0.03, 0.06)))
    return sc.resolved()


def _percentiles(values_s: list[float]) -> dict[str, float]:
    if not values_s:
        return {"n": 0}
    a = np.asarray(values_s) * 1e3
    return {
        "n": int(len(a)),
        "p50_ms": float(np.percentile(a, 50)),
        "p99_ms": float(np.percentile(a, 99)),
        "max_ms": float(a.max()),
        "mean_ms": float(a.mean()),
    }


def measure(max_ticks: int = MAX_TICKS, seed: int = 5) -> dict[str, Any]:
    """Run the mission once, timing every control step and, beside it, a from-scratch replan of the same tick."""
    sc = bench_scenario(seed)
    step_s: list[float] = []
    replan_step_s: list[float] = []
    baseline_s: list[float] = []
    wrapped: set[str] = set()

    def wrap(agent) -> None:
        inner = agent.on_telemetry

        def timed(tel):
            t0 = time.perf_counter()
            res = inner(tel)
            dt = time.perf_counter() - t0
            step_s.append(dt)
            if res.path is not None or any(w in e for e in res.events for w in REPLAN_WORDS):
                replan_step_s.append(dt)
            # the baseline's extra work on this very tick: plan the current leg again from scratch
            extra = 0.0
            if agent.legs:
                planner = get_planner((agent.task.planner if agent.task is not None else "") or "astar")
                o = agent.odom
                t1 = time.perf_counter()
                found = planner.plan(agent.grid, (o.x, o.y), agent.legs[0].target)
                if found.found and len(found.path_m) >= 3:
                    smooth_path(agent.grid, np.asarray(found.path_m, dtype=float))
                extra = time.perf_counter() - t1
            baseline_s.append(dt + extra)
            return res

        agent.on_telemetry = timed

    def on_tick(tick, sim, agents, mission) -> None:
        for rid, a in agents.items():
            if rid not in wrapped:
                wrap(a)
                wrapped.add(rid)

    t0 = time.monotonic()
    res = run_mission(sc, seed=seed, max_ticks=max_ticks, on_tick=on_tick)
    wall_s = time.monotonic() - t0
    return {
        "scenario": sc.name,
        "robots": len(sc.robots),
        "ticks": max_ticks,
        "wall_s": wall_s,
        "coverage": float(res.state.coverage) if hasattr(res.state, "coverage") else None,
        "step": _percentiles(step_s),
        "replan_ticks": _percentiles(replan_step_s),
        "baseline_replan_every_tick": _percentiles(baseline_s),
        "mines_run_over_known": res.mines_run_over_known,
    }


def run() -> dict[str, Any]:
    m = measure()
    budget_ms = bench_scenario().profile(bench_scenario().robots[0]).control_period_s * 1e3
    step, base, rp = m["step"], m["baseline_replan_every_tick"], m["replan_ticks"]
    cases = [
        {
            "name": "control step, sweep on the thesis arena (all ticks)",
            "metrics": {**step, "budget_ms": budget_ms, "wall_s": m["wall_s"]},
        },
        {"name": "control step, ticks with a replanning event", "metrics": rp},
        {"name": "baseline: replan from scratch every tick", "metrics": base},
        {
            "name": "ratio baseline / agent",
            "metrics": {
                "p50": base["p50_ms"] / step["p50_ms"],
                "p99": base["p99_ms"] / step["p99_ms"],
                "mean": base["mean_ms"] / step["mean_ms"],
            },
        },
    ]
    targets = [
        target(
            "control step p99 (thesis arena, with replanning)",
            step["p99_ms"],
            TARGET_P99_MS,
            "ms",
            higher_is_better=False,
        ),
        target(
            "control step max within the tick budget", step["max_ms"], budget_ms, "ms", higher_is_better=False
        ),
    ]
    return {"bench": "agent", "machine": machine(), "cases": cases, "targets": targets}


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
