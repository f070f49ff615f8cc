"""Scenario files: the default loads, every refusal of SPEC section 8 names the file, the key and the problem."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from shared.geometry import Circle, Polygon, Rect
from shared.scenario import ScenarioError, load_scenario

GOOD = """
name = "t"
[field]
origin = [0.0, 0.0]
width = 1.8
height = 1.5
cell = 0.01
[[obstacles]]
x = 0.40
y = 0.40
radius = 0.05
known = true
[[obstacles]]
x = 1.0
y = 0.5
width = 0.2
height = 0.1
[[obstacles]]
polygon = [[0.2, 1.0], [0.5, 1.0], [0.5, 1.2]]
[[mines]]
x = 0.8
y = 0.6
[random]
seed = 7
mines = 10
obstacles = 4
obstacle_radius = [0.03, 0.08]
[[robots]]
id = "r1"
start = [0.1, 0.1, 0.0]
goal = [1.24, 0.99]
link = "sim"
profile = "thesis-robot"
[mission]
kind = "sweep"
planner = "astar"
"""


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "scn.toml"
    p.write_text(text)
    return p


def test_spec_example_loads(tmp_path):
    s = load_scenario(write(tmp_path, GOOD))
    assert s.field.bounds == (0.0, 0.0, 1.8, 1.5)
    assert [type(o) for o in s.obstacles] == [Circle, Rect, Polygon]
    assert s.obstacles[0].known and not s.obstacles[1].known
    assert s.robots[0].goal == (1.24, 0.99)
    assert s.mission.kind == "sweep"


def test_default_scenario_is_the_thesis_arena_with_three_robots():
    s = load_scenario(None)
    assert (s.field.width, s.field.height) == (1.8, 1.5)
    assert len(s.robots) == 3


def test_random_placement_is_reproducible_and_keeps_clear_of_starts(tmp_path):
    s = load_scenario(write(tmp_path, GOOD))
    a, b = s.resolved(), s.resolved()
    assert a.mines == b.mines and a.obstacles == b.obstacles
    assert len(a.mines) == 11 and len(a.obstacles) == 7
    for m in a.mines:
        for r in a.robots:
            assert math.hypot(m.x - r.start[0], m.y - r.start[1]) >= 0.15
    other = load_scenario(write(tmp_path, GOOD.replace("seed = 7", "seed = 8"))).resolved()
    assert other.mines != a.mines


@pytest.mark.parametrize(
    "old,new,key,expected",
    [
        ('name = "t"', 'name = "t"\ncolour = "red"', "colour", "unknown key"),
        ("cell = 0.01", "cell = 0.01\nfoo = 1", "field.foo", "unknown key"),
        ("width = 1.8", 'width = "wide"', "field.width", "expected a number"),
        ("height = 1.5", "height = -1.5", "field.height", "expected a number > 0"),
        ("radius = 0.05", "radius = true", "obstacles[0].radius", "expected a number"),
        ("known = true", 'known = "yes"', "obstacles[0].known", "expected true or false"),
        ('id = "r1"', 'id = "r/1"', "robots[0].id", "expected letters"),
        ("start = [0.1, 0.1, 0.0]", "start = [0.1, 0.1]", "robots[0].start", "expected an array of 3"),
        ("start = [0.1, 0.1, 0.0]", "start = [0.40, 0.41, 0.0]", "robots[0].start", "inside obstacles[0]"),
        ("start = [0.1, 0.1, 0.0]", "start = [5.0, 0.1, 0.0]", "robots[0].start", "outside the field"),
        ("goal = [1.24, 0.99]", "goal = [2.5, 0.99]", "robots[0].goal", "outside the field"),
        ("goal = [1.24, 0.99]", "goal = [0.4, 0.4]", "robots[0].goal", "inside obstacles[0]"),
        ('link = "sim"', 'link = "wifi"', "robots[0].link", "expected 'sim'"),
        ('profile = "thesis-robot"', 'profile = "tank"', "robots[0].profile", "unknown robot profile"),
        ('kind = "sweep"', 'kind = "dance"', "mission.kind", "expected one of"),
        ('planner = "astar"', 'planner = "rrt"', "mission.planner", "expected one of"),
        ('planner = "astar"', 'planner = "astar"\nallocation = "greedy"', "mission.allocation", "expected one of"),
        ('planner = "astar"', 'planner = "astar"\npasses = 3', "mission.passes", "expected 1 to 2"),
        ('planner = "astar"', 'planner = "astar"\npasses = 0', "mission.passes", "expected an integer >= 1"),
        ('planner = "astar"', 'planner = "astar"\npasses = 1.5', "mission.passes", "expected an integer"),
        ("seed = 7", "seed = 7.5", "random.seed", "expected an integer"),
        ("obstacle_radius = [0.03, 0.08]", "obstacle_radius = [0.08, 0.03]", "random.obstacle_radius", "min <= max"),
        ("[[mines]]\nx = 0.8", "[[mines]]\nx = 8.0", "mines[0]", "outside the field"),
        ("polygon = [[0.2, 1.0], [0.5, 1.0], [0.5, 1.2]]", "polygon = [[0.2, 1.0], [0.5, 1.0]]",
         "obstacles[2].polygon", "at least 3"),
    ],
)
def test_refusals_name_file_key_and_problem(tmp_path, old, new, key, expected):
    assert old in GOOD
    path = write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(ScenarioError) as e:
        load_scenario(path)
    assert e.value.source == str(path)
    assert e.value.key == key
    assert expected in e.value.problem
    assert str(path) in str(e.value) and key in str(e.value)


def test_navigate_needs_goals(tmp_path):
    text = GOOD.replace("goal = [1.24, 0.99]\n", "").replace('kind = "sweep"', 'kind = "navigate"')
    with pytest.raises(ScenarioError, match=r"robots\[0\]\.goal: missing"):
        load_scenario(write(tmp_path, text))


def test_bad_toml_and_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(write(tmp_path, "name = = 1"))
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "nope.toml")


def test_robots_too_close_refused(tmp_path):
    text = GOOD + '\n[[robots]]\nid = "r2"\nstart = [0.12, 0.1, 0.0]\ngoal = [1.0, 1.0]\n'
    with pytest.raises(ScenarioError, match=r"robots\[1\]\.start: expected at least 0.1 m"):
        load_scenario(write(tmp_path, text))


def test_with_robots_adds_robots_inside_the_field():
    s = load_scenario(None).with_robots(6)
    assert len(s.robots) == 6 and len({r.id for r in s.robots}) == 6
    for r in s.robots:
        assert s.field.contains(r.start[0], r.start[1])
        for o in s.robots:
            assert o is r or math.hypot(o.start[0] - r.start[0], o.start[1] - r.start[1]) >= 0.15
    assert len(load_scenario(None).with_robots(2).robots) == 2
