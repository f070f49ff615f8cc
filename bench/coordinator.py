"""Coordinator bench: detector readings fused per second (vectorised vs a per-cell Python loop, same run),
allocation time for 500 packages and 50 robots, and how both grow with field size and fleet size; poses
marked on the coverage grid per second, with the pass counts of `mission.passes = 2` against without."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from bench import machine, target
from services.coordinator.allocation import assign_batch, euclidean_cost
from services.coordinator.coverage import CoverageGrid
from services.coordinator.fusion import DetectorModel, MineMap
from services.coordinator.lanes import Lane, WorkPackage
from shared.kinematics import RobotProfile


def _naive_fuse(m: MineMap, xs: np.ndarray, ys: np.ndarray) -> None:
    """Baseline: every reading updates its footprint cell by cell in Python."""
    r = m.detector.radius_m
    v = m.detector.miss_logodds()
    c = m.cell_m
    x0, y0 = m.bounds[0], m.bounds[1]
    grid = m.logodds
    for x, y in zip(xs.tolist(), ys.tolist(), strict=True):
        for i in range(max(0, int((y - r - y0) / c)), min(m.rows, int((y + r - y0) / c) + 2)):
            cy = y0 + (i + 0.5) * c
            for j in range(max(0, int((x - r - x0) / c)), min(m.cols, int((x + r - x0) / c) + 2)):
                cx = x0 + (j + 0.5) * c
                if (cx - x) ** 2 + (cy - y) ** 2 <= r * r:
                    grid[i, j] += v


def _best_rate(fn, n: int, repeats: int = 3) -> float:
    best = math.inf
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return n / best


def _fusion_case(side_m: float, n: int, rng: np.random.Generator) -> dict[str, Any]:
    det = DetectorModel.from_profile(RobotProfile())
    bounds = (0.0, 0.0, side_m, side_m)
    xs, ys = rng.uniform(0, side_m, n), rng.uniform(0, side_m, n)
    m = MineMap(bounds, 0.01, det)
    batch = _best_rate(lambda: m.add_readings(xs, ys, False), n)
    single = _best_rate(lambda: [m.add_miss(x, y) for x, y in zip(xs.tolist(), ys.tolist(), strict=True)], n)
    # the mission's misses: one per pose, a whole pass for the cells that came under the footprint (readings
    # 12 mm apart along a track, as a sweep's)
    along = np.arange(n) * det.step_m
    tx = 0.05 + along % (side_m - 0.1)
    ty = 0.05 + (along // (side_m - 0.1) * 0.045) % (side_m - 0.1)
    prev = tx - det.step_m

    def passes() -> None:
        for a, b, y in zip(prev.tolist(), tx.tolist(), ty.tolist(), strict=True):
            m.add_miss_pass(a, y, b, y)

    per_pass = _best_rate(passes, n)
    k = min(n, 2000)
    naive = _best_rate(lambda: _naive_fuse(m, xs[:k], ys[:k]), k, repeats=1)
    # Detection messages (idempotent hits) and the candidate refresh that follows them
    t = time.perf_counter()
    for q in range(200):
        m.add_detection("r1", q, "metal", float(xs[q]), float(ys[q]))
    m.refresh()
    det_rate = 200 / (time.perf_counter() - t)
    return {
        "name": f"fusion {side_m:g} m field",
        "metrics": {
            "cells": m.rows * m.cols,
            "readings": n,
            "batch_per_s": batch,
            "single_call_per_s": single,
            "pass_call_per_s": per_pass,  # Mission's add_miss_pass, one per pose
            "pass_vs_single": per_pass / single,
            "naive_per_s": naive,
            "batch_vs_naive": batch / naive,
            "single_vs_naive": single / naive,
            "detections_with_refresh_per_s": det_rate,
        },
    }


def _coverage_case(side_m: float, n: int) -> dict[str, Any]:
    """Poses of a sweep (h 12 mm apart along lanes 22.5 mm apart) marked one at a time, as the mission does,
    and as one batch of segments, each with and without pass counts."""
    p = RobotProfile()
    step = p.safe_sweep_speed_mps() * p.control_period_s
    along = np.arange(n) * step
    xs = 0.05 + along % (side_m - 0.1)
    ys = 0.05 + (along // (side_m - 0.1) * 0.0225) % (side_m - 0.1)
    seg = np.column_stack([xs[:-1], ys[:-1], xs[1:], ys[1:]])
    r = p.detector_radius_m
    out: dict[str, float] = {}
    for passes in (1, 2):
        def poses(passes=passes) -> None:
            g = CoverageGrid((0.0, 0.0, side_m, side_m), 0.01, passes=passes)
            for x, y in zip(xs.tolist(), ys.tolist(), strict=True):
                g.on_pose("r1", x, y, r)

        def batch(passes=passes) -> None:
            CoverageGrid((0.0, 0.0, side_m, side_m), 0.01, passes=passes).mark_segments(seg, r)

        out[f"poses_per_s_passes{passes}"] = _best_rate(poses, n)
        out[f"batch_per_s_passes{passes}"] = _best_rate(batch, n)
    out["poses_counted_vs_not"] = out["poses_per_s_passes2"] / out["poses_per_s_passes1"]
    out["batch_counted_vs_not"] = out["batch_per_s_passes2"] / out["batch_per_s_passes1"]
    return {"name": f"coverage {side_m:g} m field", "metrics": out}


def _packages(n: int, rng: np.random.Generator) -> list[WorkPackage]:
    out = []
    for k in range(n):
        x, y = rng.uniform(0, 20, 2)
        out.append(WorkPackage(k, (Lane(x, y, x + 1.5, y), Lane(x + 1.5, y + 0.04, x, y + 0.04))))
    return out


def _alloc_case(n_packages: int, n_robots: int, rng: np.random.Generator) -> tuple[dict[str, Any], float]:
    pk = _packages(n_packages, rng)
    robots = rng.uniform(0, 20, (n_robots, 2))
    best = math.inf
    for _ in range(5):
        t = time.perf_counter()
        got = assign_batch(euclidean_cost(robots, pk))
        best = min(best, time.perf_counter() - t)
    assert len(got) == min(n_packages, n_robots)
    ms = best * 1000
    return {"name": f"allocation {n_packages} packages x {n_robots} robots", "metrics": {"time_ms": ms}}, ms


def run() -> dict[str, Any]:
    rng = np.random.default_rng(0)
    cases = [_fusion_case(side, 20_000, rng) for side in (1.8, 5.0, 20.0)]
    cases += [_coverage_case(side, 5_000) for side in (1.8, 5.0)]
    alloc_ms = 0.0
    for n_p, n_r in ((50, 5), (500, 10), (500, 50), (2000, 50), (2000, 200)):
        case, ms = _alloc_case(n_p, n_r, rng)
        cases.append(case)
        if (n_p, n_r) == (500, 50):
            alloc_ms = ms
    base = cases[0]["metrics"]
    targets = [
        target(
            "detections fused per second (batch)", base["batch_per_s"], 20_000, "1/s", higher_is_better=True
        ),
        target(
            "detections fused per second (one call each)",
            base["single_call_per_s"],
            20_000,
            "1/s",
            higher_is_better=True,
        ),
        target("fusion speed-up over per-cell loop", base["batch_vs_naive"], 1.0, "x", higher_is_better=True),
        target("allocation 500 packages x 50 robots", alloc_ms, 100.0, "ms", higher_is_better=False),
    ]
    return {"bench": "coordinator", "machine": machine(), "cases": cases, "targets": targets}


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
