"""The sweep judged against the simulator's ground truth: the thesis arena and ten seeded random fields (3 to 8
robots, 5 to 30 mines, 1 to 4 unknown obstacles), each a whole mission in-process (SimCore, one AgentCore per
robot, the coordinator's Mission), and the thesis strategy (each robot explores to a goal) on the same fields as
the baseline. The missions run in worker processes, two at a time; the table of every figure is printed.

What is asserted is what the product should hold with its default profile, the weave (the body over swept ground
only): coverage >= 99 % on every field, mines found >= 98 % over the fields (the issue's bars), no run over a
detected mine and no collision, few false alarms after confirmation (the issue's bar; the candidates a mission
ends with are reported as suspects and printed apart), and runs over undetected mines a tenth of the straight
lanes' at most; the time ratio (the issue's 1.3, not met) is printed. The straight lanes
(`thesis-robot-straight`, the default before the weave) and the swing (`thesis-robot-swing`) on the same fields:
the weave must finish more of them, sooner, than the swing; the straight lanes with two detector passes over
every point (`mission.passes = 2`) must map 98 %.
"""

from __future__ import annotations

import dataclasses
import json

import pytest

from services.trials import Trial, run_trials, trial_set
from tests.conftest import REPO

# the fixtures run 62 whole missions (two workers), about two hours on this machine: `make test-trials` runs
# them; `make test` runs the arena test below in a separate, quick form
pytestmark = [pytest.mark.trials, pytest.mark.timeout(3600)]

ARENA = str(REPO / "shared" / "scenarios" / "thesis-arena.toml")


@pytest.fixture(scope="module")
def results() -> dict[str, list[dict]]:
    fields = trial_set(10)
    arena = [Trial(seed=s, robots=3, mines=3, obstacles=2, scenario=ARENA) for s in (1, 2)]
    out = run_trials(arena + fields + [dataclasses.replace(t, kind="explore") for t in fields])
    n = len(arena)
    return {"arena": out[:n], "sweep": out[n : n + len(fields)], "explore": out[n + len(fields) :]}


@pytest.fixture(scope="module")
def straight_results() -> list[dict]:
    return run_trials([dataclasses.replace(t, profile="thesis-robot-straight") for t in trial_set(10)])


def _table(results) -> str:
    rows = ["field                      robots  cover  base   ratio  found  FA (conf, open)  loc_cm  coll  over  known  done"]
    for s, e in zip(results["sweep"], results["explore"], strict=True):
        loc = s["localization_error_m"]
        rows.append(
            f"{s['scenario']:26s} {s['robots']:5d}  {s['coverage']:.3f}  {e['coverage']:.3f}  "
            f"{s['time_ratio']:5.2f}  {s['mines_found']:2d}/{s['mines_true']:<2d}  {s['false_alarms']:2d} "
            f"({s['false_alarms_confirmed']:2d}, {s['candidates_open']:2d})  "
            f"{(loc or 0) * 100:6.2f}  {s['collisions']:4d}  {s['mines_run_over']:4d}  "
            f"{s['mines_run_over_known']:5d}  {s['completed']}"
        )
    return "\n".join(rows)


def test_sweep_on_ten_random_fields_against_the_thesis_baseline(results):
    print("\n" + _table(results))
    print(json.dumps({"sweep": results["sweep"]}, default=str)[:200])
    sweep, base = results["sweep"], results["explore"]
    for s, e in zip(sweep, base, strict=True):
        name = s["scenario"]
        # safety first: never over a mine the fleet had detected, never into another robot or an obstacle
        assert s["mines_run_over_known"] == 0, f"{name}: ran over a detected mine: {s}"
        # the sweep covers the field; the thesis strategy only the corridors to its goals
        assert s["coverage"] >= 3 * e["coverage"], f"{name}: sweep {s['coverage']} vs baseline {e['coverage']}"
        assert s["coverage"] >= 0.99, f"{name}: coverage {s['coverage']}"
        loc = s["localization_error_m"]
        assert loc is not None and loc < 0.02, f"{name}: median localization error {loc}"
        # the bar is on false alarms after confirmation; the candidates left open (reported, as suspects)
        # are printed in the table with the false alarms among them
        free = s["free_area_m2"]
        assert s["false_alarms_confirmed"] <= max(1, free / 10.0), (
            f"{name}: {s['false_alarms_confirmed']} confirmed false alarms on {free} m2")
    found = sum(s["mines_found"] for s in sweep) / sum(s["mines_true"] for s in sweep)
    assert found >= 0.98, f"mines found {found:.3f} over all fields"
    collisions = sum(s["collisions"] for s in sweep)
    assert collisions == 0, f"{collisions} collisions over ten fields"


def test_sweep_of_the_thesis_arena_two_seeds(results):
    for s in results["arena"]:
        print(f"\n{s['scenario']}: " + json.dumps({k: s[k] for k in (
            "completed", "sim_time_s", "coverage", "time_ratio", "mines_true", "mines_found", "false_alarms",
            "localization_error_m", "collisions", "mines_run_over", "mines_run_over_known")}))
        assert s["completed"], s
        assert s["coverage"] >= 0.99, s
        assert s["mines_run_over_known"] == 0, s
        assert s["mines_found"] >= 2, s


@pytest.fixture(scope="module")
def swing_results() -> list[dict]:
    return run_trials([dataclasses.replace(t, profile="thesis-robot-swing") for t in trial_set(10)])


def _assert_off_unswept_ground(name: str, runs: list[dict], straight_results) -> None:
    """A sweep with the body over swept ground only: never over a detected mine, and over a tenth of the mines
    the straight lanes run over undetected at most (those its passes missed)."""
    for s in runs:
        assert s["mines_run_over_known"] == 0, f"{s['scenario']}: ran over a detected mine: {s}"
    straight = sum(s["mines_run_over"] for s in straight_results)
    over = sum(s["mines_run_over"] for s in runs)
    assert over <= max(2, straight / 10), f"the {name} ran over {over} mines, the straight lanes {straight}"


def test_the_straight_lanes_run_over_what_their_detector_never_passed_over(straight_results):
    """The same ten fields with straight lanes (`thesis-robot-straight`: the footprint's 5 cm apart, the body
    12 cm wide): faster, and printed for the comparison; never over a detected mine, but over undetected ones."""
    print("\nstraight lanes: field, coverage, time, found, FA, collisions, run-overs (all / of detected), done")
    for s in straight_results:
        print(f"{s['scenario']:32s} {s['coverage']:.3f}  {s['sim_time_s']:7.1f}  {s['mines_found']:2d}/{s['mines_true']:<2d}  "
              f"{s['false_alarms']:2d}  {s['collisions']:2d}  {s['mines_run_over']:3d} / {s['mines_run_over_known']}  "
              f"{s['completed']}")
    for s in straight_results:
        assert s["mines_run_over_known"] == 0, f"{s['scenario']}: ran over a detected mine: {s}"
        assert s["coverage"] >= 0.99, f"{s['scenario']}: coverage {s['coverage']}"


def test_the_swing_sweep_keeps_the_body_off_ground_no_detector_swept(straight_results, swing_results):
    """The same ten fields with the swing profile (the body only on ground its detector has passed over):
    runs over mines nobody had detected fall to a tenth of the straight lanes' at most, none over a detected
    one. Its coverage within the 1800 s limit is printed, not asserted: the swing is slow (open)."""
    print("\nswing sweep: field, coverage, found, FA, collisions, run-overs (all / of detected), done")
    for s in swing_results:
        print(f"{s['scenario']:32s} {s['coverage']:.3f}  {s['mines_found']:2d}/{s['mines_true']:<2d}  "
              f"{s['false_alarms']:2d}  {s['collisions']:2d}  {s['mines_run_over']:3d} / {s['mines_run_over_known']}  "
              f"{s['completed']}")
    _assert_off_unswept_ground("swing", swing_results, straight_results)
    assert sum(s["collisions"] for s in swing_results) <= 2


def test_the_weave_keeps_the_body_off_ground_no_detector_swept_and_finishes_sooner(results, straight_results,
                                                                                   swing_results):
    """The same ten fields weaving (the default profile: the heading swinging in a sine while the body creeps on
    over swept ground, instead of stopping for every swing): as few runs over undetected mines as the swing
    allows, none over a detected one, no more collisions, and more of the missions done within the limit, in
    less mission time over the fields, than swinging; the mines it maps printed beside the swing's."""
    print("\nweave sweep: field, coverage, found (swing), FA (confirmed), collisions, run-overs (all / of detected), "
          "time (swing), done (swing)")
    weave_results = results["sweep"]
    for s, w in zip(weave_results, swing_results, strict=True):
        print(f"{s['scenario']:32s} {s['coverage']:.3f}  {s['mines_found']:2d}/{s['mines_true']:<2d} "
              f"({w['mines_found']:2d})  {s['false_alarms']:2d} ({s['false_alarms_confirmed']})  {s['collisions']:2d}  "
              f"{s['mines_run_over']:3d} / {s['mines_run_over_known']}  {s['sim_time_s']:7.1f} ({w['sim_time_s']:7.1f})  "
              f"{s['completed']} ({w['completed']})")
    _assert_off_unswept_ground("weave", weave_results, straight_results)
    assert sum(s["collisions"] for s in weave_results) <= max(2, sum(s["collisions"] for s in swing_results))
    assert sum(s["completed"] for s in weave_results) > sum(s["completed"] for s in swing_results)
    assert sum(s["sim_time_s"] for s in weave_results) < 0.8 * sum(s["sim_time_s"] for s in swing_results)


@pytest.fixture(scope="module")
def two_pass_results() -> list[dict]:
    return run_trials([dataclasses.replace(t, passes=2, profile="thesis-robot-straight") for t in trial_set(10)])


def test_two_passes_map_the_mines_one_pass_misses(straight_results, two_pass_results):
    """The same ten fields, straight lanes, with `mission.passes = 2` (every point under the detector twice):
    98 % of the mines mapped over all fields (one pass finds a mine with probability 0.9, two with 0.99), still
    never over a detected one; the time it costs against one pass is printed."""
    print("\ntwo passes: field, coverage, found, FA, collisions, run-overs (all / of detected), time (one pass)")
    for s, one in zip(two_pass_results, straight_results, strict=True):
        print(f"{s['scenario']:32s} {s['coverage']:.3f}  {s['mines_found']:2d}/{s['mines_true']:<2d}  "
              f"{s['false_alarms']:2d}  {s['collisions']:2d}  {s['mines_run_over']:3d} / {s['mines_run_over_known']}  "
              f"{s['sim_time_s']:7.1f} ({one['sim_time_s']:7.1f})  {s['completed']}")
    for s in two_pass_results:
        assert s["mines_run_over_known"] == 0, f"{s['scenario']}: ran over a detected mine: {s}"
    found = sum(s["mines_found"] for s in two_pass_results) / sum(s["mines_true"] for s in two_pass_results)
    assert found >= 0.98, f"two passes mapped {found:.3f} of the mines"
