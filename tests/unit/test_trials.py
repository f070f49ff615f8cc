"""The seeded trial fields (services/trials.py): what a trial's options put in its scenario."""

from __future__ import annotations

import dataclasses

import pytest

from services.coordinator.lanes import LaneParams
from services.trials import Trial, trial_scenario, trial_set
from shared.scenario import ScenarioError
from tests.conftest import REPO


def test_trial_set_spans_the_issue_range():
    ts = trial_set(10)
    assert [t.robots for t in (ts[0], ts[-1])] == [3, 8]
    assert [t.mines for t in (ts[0], ts[-1])] == [5, 30]
    assert {t.obstacles for t in ts} == {1, 2, 3, 4}
    assert len({t.name for t in ts}) == 10


def test_lane_overlap_goes_into_the_mission_and_the_lane_spacing():
    t = trial_set(1)[0]
    default = trial_scenario(t)
    wide = trial_scenario(dataclasses.replace(t, lane_overlap=0.027))
    assert default.mission.lane_overlap == pytest.approx(0.005)
    assert wide.mission.lane_overlap == pytest.approx(0.027)
    profile = wide.profile(wide.robots[0])
    spacing = LaneParams.from_profile(profile, wide.mission.lane_overlap).spacing_m
    assert spacing == pytest.approx(profile.lane_swath_m - 0.027)
    # the same field otherwise: mines, obstacles and robots
    assert wide.resolved().mines == default.resolved().mines
    assert [r.start for r in wide.robots] == [r.start for r in default.robots]
    assert dataclasses.replace(t, lane_overlap=0.027).name == f"{t.name}-overlap27mm"


def test_lane_overlap_on_a_scenario_file_trial():
    arena = str(REPO / "shared" / "scenarios" / "thesis-arena.toml")
    t = Trial(seed=1, robots=3, mines=3, obstacles=2, scenario=arena, lane_overlap=0.02)
    sc = trial_scenario(t)
    assert sc.mission.lane_overlap == pytest.approx(0.02)
    assert sc.mission.kind == "sweep"
    assert t.name == "thesis-arena-seed1-overlap20mm"


def test_an_overlap_not_under_the_swath_is_refused():
    t = dataclasses.replace(trial_set(1)[0], lane_overlap=0.06)
    with pytest.raises(ScenarioError, match="mission.lane_overlap: expected less than the detector swath"):
        trial_scenario(t)
