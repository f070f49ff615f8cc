"""`swarm plan` / `swarm plan compare` functions: the JSON of SPEC section 8 and the PNG."""

from __future__ import annotations

import json

import pytest

from services.robot_agent.planning.plan_cmd import run_compare, run_plan

KEYS = {"planner", "found", "outcome", "length_m", "time_ms", "path"}

SCENARIO = """
name = "plan-test"
[field]
width = 1.0
height = 1.0
cell = 0.01
[[obstacles]]
x = 0.5
y = 0.4
width = 0.1
height = 0.5
known = true
[[obstacles]]
x = 0.8
y = 0.2
radius = 0.05
[[robots]]
id = "a"
start = [0.15, 0.4, 0.0]
goal = [0.85, 0.4]
[[robots]]
id = "b"
start = [0.15, 0.15, 0.0]
goal = [0.85, 0.65]
[mission]
kind = "navigate"
"""


@pytest.fixture
def scenario(tmp_path):
    p = tmp_path / "plan-test.toml"
    p.write_text(SCENARIO)
    return p


def test_plan_for_every_robot_and_single(scenario, tmp_path):
    out = run_plan(scenario, "astar")
    assert isinstance(out, list) and [d["robot"] for d in out] == ["a", "b"]
    for d in out:
        assert set(d) >= KEYS and d["found"] and d["outcome"] == "ok" and d["time_ms"] > 0
        assert d["path"][0] == d["start"] and d["path"][-1] == d["goal"]
        assert d["smooth_path"][0] == d["start"]
    json.dumps(out)
    png = tmp_path / "one.png"
    one = run_plan(scenario, "visibility", start=(0.15, 0.4), goal=(0.85, 0.4), png=png)
    assert isinstance(one, dict) and set(one) >= KEYS and "robot" not in one
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    blocked = run_plan(scenario, "astar", start=(0.5, 0.4), goal=(0.85, 0.4))
    assert blocked["outcome"] == "start_blocked" and not blocked["found"] and blocked["path"] == []


def test_compare_every_planner_and_robot_and_unknown_planner(scenario, tmp_path):
    png = tmp_path / "cmp.png"
    out = run_compare(scenario, png)
    assert [(d["robot"], d["planner"]) for d in out] == [
        (r, p) for r in ("a", "b") for p in ("astar", "potential", "visibility")
    ]
    by = {(d["robot"], d["planner"]): d for d in out}
    for r in ("a", "b"):
        assert by[(r, "visibility")]["length_m"] <= by[(r, "astar")]["length_m"] + 1e-6
    assert png.stat().st_size > 10_000
    json.dumps(out)
    with pytest.raises(KeyError, match="known: astar, potential, visibility"):
        run_plan(scenario, "dstar")
    # the embedded default scenario works too
    assert len(run_compare(None)) == 9
