"""Benchmarks: each prints ratios against baselines measured in the same run (SPEC section 8's bench JSON)."""

from __future__ import annotations

import importlib
import os
import platform
from typing import Any

BENCHES = {
    "bus": "bench.bus",
    "planners": "bench.planners",
    "sim": "bench.sim",
    "agent": "bench.agent",
    "coordinator": "bench.coordinator",
    "viewer": "bench.viewer",
}


def machine() -> dict[str, Any]:
    """What the figures were measured on."""
    import numpy

    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "numpy": numpy.__version__,
    }


def target(name: str, value: float, goal: float, unit: str, *, higher_is_better: bool) -> dict[str, Any]:
    """One target line: met when value >= goal (higher_is_better) or value <= goal."""
    met = value >= goal if higher_is_better else value <= goal
    return {"name": name, "value": float(value), "target": (">= " if higher_is_better else "<= ") + f"{goal:g}",
            "unit": unit, "met": bool(met)}


def run_bench(name: str) -> dict[str, Any]:
    mod = importlib.import_module(BENCHES[name])
    doc = mod.run()
    doc.setdefault("bench", name)
    doc.setdefault("machine", machine())
    return doc
