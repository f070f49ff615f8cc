"""`swarm bench planners`: the planners against baselines measured in the same run (issue 3 targets).

Baselines, on the very same maps, start and goal:
- a straightforward dict-and-heapq A* (the style of most published Python planners: dict g-scores and
  parents, a heapq of (f, h, cell), a closed set, the grid as lists of lists), best of `ref_repeats` full
  searches per map (the same tie-break as our plain A*, so the same expansions); its length must equal ours;
- scikit-image's compiled Dijkstra `skimage.graph.MCP_Geometric` (8-connected, stopping at the goal), best
  of 3 runs including its set-up from the cost array;
- a loop-based potential map (cell by cell, obstacle by obstacle, as in the thesis): timed on the first
  `ref_rows` rows of the map and scaled by rows / ref_rows (its cost is the same for every row); its values
  on those rows must equal ours to 1e-9.
Our figures are the best of `repeats` runs (the machine is shared, best-of is the least noisy estimate) of the
`astar` planner as the agent calls it (jump point search in
the compiled core, metres in and out; the plain cell-by-cell compiled A* is reported beside it). Ratios are
baseline time / our time (higher is better).
Peak memory of the 1000 x 1000 case is the peak resident set size (VmHWM) of a fresh child process that imports
the planner, builds the grid and plans (interpreter, numpy and scipy included).
"""

from __future__ import annotations

import heapq
import math
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable

import numpy as np

from services.robot_agent.planning import get_planner
from services.robot_agent.planning._core import astar_cells
from services.robot_agent.planning.potential import potential_map
from services.robot_agent.planning.smoothing import smooth_path
from shared.grid import OccupancyGrid
from shared.scenario import load_scenario

SQRT2 = math.sqrt(2.0)
KP, ETA = 5.0, 100.0  # SPEC section 4


# ------------------------------------------------------------------------------------------------ references
def reference_astar(blocked: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> tuple[float, int]:
    """Textbook A* with dicts and heapq (8-connected, no corner cutting, octile): (cost in cells, expansions)."""
    grid = blocked.tolist()
    rows, cols = blocked.shape
    gr, gc = goal

    def h(r: int, c: int) -> float:
        dr, dc = abs(r - gr), abs(c - gc)
        return (max(dr, dc) - min(dr, dc)) + SQRT2 * min(dr, dc)

    moves = [(0, 1, 1.0), (0, -1, 1.0), (1, 0, 1.0), (-1, 0, 1.0)] + [
        (dr, dc, SQRT2) for dr in (1, -1) for dc in (1, -1)
    ]
    g = {start: 0.0}
    came: dict[tuple[int, int], tuple[int, int]] = {}
    closed: set[tuple[int, int]] = set()
    heap = [(h(*start), h(*start), start)]
    expansions = 0
    while heap:
        _, _, cur = heapq.heappop(heap)
        if cur in closed:
            continue
        if cur == goal:
            return g[cur], expansions
        closed.add(cur)
        expansions += 1
        r, c = cur
        for dr, dc, cost in moves:
            nr, nc = r + dr, c + dc
            if not (0 <= nr < rows and 0 <= nc < cols) or grid[nr][nc]:
                continue
            if dr and dc and (grid[r][nc] or grid[nr][c]):
                continue
            nxt = (nr, nc)
            ng = g[cur] + cost
            if ng < g.get(nxt, math.inf):
                g[nxt] = ng
                came[nxt] = cur
                hn = h(nr, nc)
                heapq.heappush(heap, (ng + hn, hn, nxt))
    return math.inf, expansions


def reference_potential_rows(
    obstacles: list[tuple[int, int]], shape, goal, rr: float, rows: int
) -> np.ndarray:
    """The potential map of SPEC section 4 cell by cell, obstacle by obstacle, for the first `rows` rows."""
    out = np.zeros((rows, shape[1]))
    for r in range(rows):
        for c in range(shape[1]):
            u = 0.5 * KP * math.hypot(r - goal[0], c - goal[1])
            dmin = math.inf
            for orow, ocol in obstacles:
                d = math.hypot(r - orow, c - ocol)
                if d < dmin:
                    dmin = d
            dmin = max(dmin, 0.1)
            if dmin <= rr:
                u += 0.5 * ETA * (1.0 / dmin - 1.0 / rr) ** 2
            out[r, c] = u
    return out


def mcp_geometric(blocked: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> float:
    """scikit-image's compiled Dijkstra on the same grid (corner cutting allowed): cost to the goal, cells."""
    from skimage.graph import MCP_Geometric

    costs = np.where(blocked, np.inf, 1.0)
    m = MCP_Geometric(costs, fully_connected=True)
    cum, _ = m.find_costs([start], [goal], find_all_ends=True)
    m.traceback(goal)
    return float(cum[goal])


# ------------------------------------------------------------------------------------------------ maps
def random_blocks(n: int, share: float, seed: int) -> np.ndarray:
    b = np.random.default_rng(seed).random((n, n)) < share
    b[0, 0] = b[-1, -1] = False
    return b


def maze(n: int, seed: int) -> np.ndarray:
    """A perfect depth-first maze (True = wall) on an n x n grid; corridors one cell wide."""
    rng = np.random.default_rng(seed)
    b = np.ones((n, n), dtype=bool)
    m = (n - 1) // 2  # lattice cells at odd coordinates 1 .. 2m-1
    seen = np.zeros((m, m), dtype=bool)
    stack = [(0, 0)]
    seen[0, 0] = True
    b[1, 1] = False
    steps = ((1, 0), (-1, 0), (0, 1), (0, -1))
    while stack:
        i, j = stack[-1]
        opts = [
            (i + di, j + dj)
            for di, dj in steps
            if 0 <= i + di < m and 0 <= j + dj < m and not seen[i + di, j + dj]
        ]
        if not opts:
            stack.pop()
            continue
        ni, nj = opts[int(rng.integers(len(opts)))]
        seen[ni, nj] = True
        b[2 * ni + 1, 2 * nj + 1] = False
        b[i + ni + 1, j + nj + 1] = False  # the wall between (2i+1, 2j+1) and (2ni+1, 2nj+1)
        stack.append((ni, nj))
    return b


# ------------------------------------------------------------------------------------------------ timing
def best_ms(fn: Callable[[], object], repeats: int) -> tuple[float, object]:
    best, out = math.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, (time.perf_counter() - t0) * 1e3)
    return best, out


def astar_case(name: str, blocked: np.ndarray, start, goal, repeats: int, ref_repeats: int) -> dict:
    """Our A* (the planner on a grid from the array), MCP and the dict-heapq reference on one map."""
    grid = OccupancyGrid((0.0, 0.0), 1.0, blocked, 0.0)
    planner = get_planner("astar")
    s_xy = (start[1] + 0.5, start[0] + 0.5)
    g_xy = (goal[1] + 0.5, goal[0] + 0.5)
    ours_ms, res = best_ms(lambda: planner.plan(grid, s_xy, g_xy), repeats)
    si, gi = start[0] * blocked.shape[1] + start[1], goal[0] * blocked.shape[1] + goal[1]
    plain_ms, plain = best_ms(lambda: astar_cells(grid.blocked, si, gi), repeats)
    mcp_ms, mcp_cost = best_ms(lambda: mcp_geometric(blocked, start, goal), 3)
    ref_ms, (ref_cost, ref_exp) = best_ms(lambda: reference_astar(blocked, start, goal), ref_repeats)
    return {
        "name": name,
        "metrics": {
            "cells": int(blocked.size),
            "blocked_share": round(float(blocked.mean()), 4),
            "found": res.found,
            "length_cells": round(res.length_m, 6),
            "expansions": res.expansions,
            "ours_ms": round(ours_ms, 3),
            "ours_plain_astar_ms": round(plain_ms, 3),
            "ours_plain_astar_expansions": plain[3],
            "reference_ms": round(ref_ms, 1),
            "reference_length_cells": round(ref_cost, 6),
            "reference_expansions": ref_exp,
            "reference_agrees": bool(
                (abs(ref_cost - res.length_m) <= 1e-6 and abs(ref_cost - plain[2]) <= 1e-9)
                or (math.isinf(ref_cost) and not res.found)
            ),
            "mcp_ms": round(mcp_ms, 3),
            "mcp_length_cells_corner_cutting": round(mcp_cost, 6),
            "speedup_vs_reference": round(ref_ms / ours_ms, 1),
            "speedup_vs_mcp": round(mcp_ms / ours_ms, 2),
            "plain_astar_speedup_vs_reference": round(ref_ms / plain_ms, 1),
        },
    }


def potential_case(n: int, obstacles: int, ref_rows: int, repeats: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    blocked = np.zeros((n, n), dtype=bool)
    cells = rng.choice(n * n, size=obstacles, replace=False)
    blocked.flat[cells] = True
    goal = (n - 10, n - 10)
    rr = 20.0  # radius of influence, cells
    ours_ms, ours = best_ms(lambda: potential_map(blocked, goal, kp=KP, eta=ETA, influence_cells=rr), repeats)
    obs = [tuple(int(v) for v in divmod(int(c), n)) for c in cells]
    t0 = time.perf_counter()
    ref = reference_potential_rows(obs, blocked.shape, goal, rr, ref_rows)
    ref_part_ms = (time.perf_counter() - t0) * 1e3
    ref_ms = ref_part_ms * n / ref_rows
    err = float(np.abs(ref - ours[:ref_rows]).max())
    return {
        "name": f"potential_map_{n}x{n}_{obstacles}_obstacles",
        "metrics": {
            "ours_ms": round(ours_ms, 3),
            "reference_rows_timed": ref_rows,
            "reference_rows_ms": round(ref_part_ms, 1),
            "reference_full_ms_scaled": round(ref_ms, 1),
            "max_abs_difference": err,
            "speedup_vs_reference": round(ref_ms / ours_ms, 1),
        },
    }


def replanning_case(repeats: int, replans: int, seed: int) -> dict:
    """Thesis arena at 1 cm: a disc discovered on the current path, then a replan; per plan, median ms."""
    sc = load_scenario()
    base = OccupancyGrid.from_scenario(sc)
    rng = np.random.default_rng(seed)
    robot = sc.robots[0]
    start, goal = robot.start[:2], robot.goal
    first = get_planner("astar").plan(base, start, goal)
    path = first.path_m
    discs = []
    while len(discs) < replans:
        p = path[int(rng.integers(len(path) // 5, 4 * len(path) // 5))]
        discs.append((float(p[0]), float(p[1]), float(rng.uniform(0.03, 0.08))))
    out: dict = {"cells": int(base.blocked.size), "replans": replans}
    for name in ("astar", "potential", "visibility"):
        planner = get_planner(name)
        plan_ms, update_ms, smooth_ms, found = [], [], [], 0
        for x, y, r in discs:
            t0 = time.perf_counter()
            grid = base.copy()
            grid.add_disc(x, y, r)
            t1 = time.perf_counter()
            res = planner.plan(grid, start, goal)
            t2 = time.perf_counter()
            if res.found:
                found += 1
                smooth_path(grid, res.path_m)
            t3 = time.perf_counter()
            update_ms.append((t1 - t0) * 1e3)
            plan_ms.append((t2 - t1) * 1e3)
            smooth_ms.append((t3 - t2) * 1e3)
        out[f"{name}_plan_ms_median"] = round(float(np.median(plan_ms)), 3)
        out[f"{name}_plan_ms_max"] = round(float(np.max(plan_ms)), 3)
        out[f"{name}_smooth_ms_median"] = round(float(np.median(smooth_ms)), 3)
        out[f"{name}_found"] = found
        out["grid_update_ms_median"] = round(float(np.median(update_ms)), 3)
        out[f"{name}_replan_total_ms_median"] = round(
            float(np.median(np.add(np.add(plan_ms, update_ms), smooth_ms))), 3
        )
    return {"name": "replanning_thesis_arena_1cm", "metrics": out}


# VmHWM, the high-water mark of this process's own memory (ru_maxrss would carry the parent's over the fork)
_HWM = "int(next(l for l in open('/proc/self/status') if l.startswith('VmHWM')).split()[1])"
_MEMORY_CHILD = f"""
import sys
import numpy as np
from services.robot_agent.planning import get_planner
from shared.grid import OccupancyGrid
b = np.random.default_rng(int(sys.argv[1])).random((1000, 1000)) < 0.2
b[0, 0] = b[-1, -1] = False
grid = OccupancyGrid((0.0, 0.0), 0.01, b, 0.0)
res = get_planner("astar").plan(grid, (0.005, 0.005), (9.995, 9.995))
assert res.found
print({_HWM})
"""


def memory_case(seed: int) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", _MEMORY_CHILD, str(seed)],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    peak_mb = int(out.stdout.strip().splitlines()[-1]) / 1024.0
    base = subprocess.run(
        [sys.executable, "-c", f"import numpy, scipy.ndimage; print({_HWM})"],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    return {
        "name": "memory_astar_1000x1000",
        "metrics": {
            "peak_rss_mb": round(peak_mb, 1),
            "interpreter_numpy_scipy_rss_mb": round(int(base.stdout.strip()) / 1024.0, 1),
        },
    }


def machine() -> dict:
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import scipy
    import skimage

    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "scikit-image": skimage.__version__,
    }


def run(*, repeats: int = 9, ref_repeats: int = 2, seed: int = 7) -> dict:
    """Every case and target of issue 3 (about a minute on one core): ours best of `repeats`, MCP best of 3,
    the dict-and-heapq reference best of `ref_repeats`."""
    n = 1000
    cases = [
        astar_case(
            "astar_1000x1000_random_20pct",
            random_blocks(n, 0.2, seed),
            (0, 0),
            (n - 1, n - 1),
            repeats,
            ref_repeats,
        ),
        astar_case("astar_1000x1000_maze", maze(n, seed), (1, 1), (n - 3, n - 3), repeats, ref_repeats),
        potential_case(500, 100, ref_rows=25, repeats=repeats, seed=seed),
        replanning_case(repeats, replans=50, seed=seed),
        memory_case(seed),
    ]
    m = {c["name"]: c["metrics"] for c in cases}
    rnd, mz = m["astar_1000x1000_random_20pct"], m["astar_1000x1000_maze"]
    pot = m["potential_map_500x500_100_obstacles"]
    rep, mem = m["replanning_thesis_arena_1cm"], m["memory_astar_1000x1000"]

    def target(name: str, value: float, goal: float, unit: str, higher_is_better: bool) -> dict:
        met = value >= goal if higher_is_better else value < goal
        return {"name": name, "value": value, "target": goal, "unit": unit, "met": bool(met)}

    targets = [
        target("astar_random_speedup_vs_dict_heapq", rnd["speedup_vs_reference"], 50.0, "x", True),
        target("astar_random_speedup_vs_mcp_geometric", rnd["speedup_vs_mcp"], 1.0, "x", True),
        target("astar_maze_speedup_vs_dict_heapq", mz["speedup_vs_reference"], 50.0, "x", True),
        target("astar_maze_speedup_vs_mcp_geometric", mz["speedup_vs_mcp"], 1.0, "x", True),
        target(
            "astar_matches_reference_length",
            float(rnd["reference_agrees"] and mz["reference_agrees"]),
            1.0,
            "bool",
            True,
        ),
        target("potential_map_speedup_vs_loops", pot["speedup_vs_reference"], 100.0, "x", True),
        target("potential_map_matches_loops", float(pot["max_abs_difference"] <= 1e-9), 1.0, "bool", True),
        target("replan_thesis_arena_astar_plan", rep["astar_plan_ms_median"], 5.0, "ms", False),
        target(
            "replan_thesis_arena_astar_update_plan_smooth",
            rep["astar_replan_total_ms_median"],
            5.0,
            "ms",
            False,
        ),
        target("peak_memory_astar_1000x1000", mem["peak_rss_mb"], 200.0, "MB", False),
    ]
    return {"bench": "planners", "machine": machine(), "cases": cases, "targets": targets}


if __name__ == "__main__":  # pragma: no cover - `swarm bench planners --json` is the entry point
    import json

    print(json.dumps(run(), indent=2))
