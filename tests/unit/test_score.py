"""The summary of SPEC section 8 scored against the ground truth (services/up.py `score`)."""

from __future__ import annotations

import pytest

from services.up import score
from shared.messages import MapUpdate, MineRecord
from shared.scenario import load_scenario
from tests.conftest import REPO


def test_reported_mines_are_scored_confirmed_and_candidates_apart():
    """The thesis arena's mines lie at (0.8, 0.6), (1.3, 0.9) and (0.45, 1.1). A mine counts as found when a
    reported one (confirmed or still a candidate) lies within 5 cm; a reported one with no true mine within 5 cm
    is a false alarm, counted again among the confirmed ones if the fleet confirmed it; a rejected one is not
    reported."""
    sc = load_scenario(REPO / "shared" / "scenarios" / "thesis-arena.toml")
    records = (
        MineRecord(0, 0.81, 0.60, 0.99, "confirmed", 2),  # found
        MineRecord(1, 1.30, 0.93, 0.80, "candidate", 1),  # found, still a candidate
        MineRecord(2, 1.50, 1.20, 0.97, "confirmed", 2),  # a false alarm the fleet confirmed
        MineRecord(3, 0.20, 1.30, 0.70, "candidate", 1),  # a false alarm left a candidate
        MineRecord(4, 0.45, 1.10, 0.10, "rejected", 1),  # on a true mine, but rejected: not reported
    )
    s = score(sc, None, None, MapUpdate(stamp_s=1.0, coverage=0.5, mines=records, obstacles=()),
              wall_time_s=1.0, completed=False)
    assert s["mines_true"] == 3 and s["mines_found"] == 2
    assert s["false_alarms"] == 2 and s["false_alarms_confirmed"] == 1 and s["candidates_open"] == 2
    assert s["localization_error_m"] == pytest.approx(0.02)  # the median of 0.01 and 0.03


def test_no_map_no_mines_found():
    sc = load_scenario(REPO / "shared" / "scenarios" / "thesis-arena.toml")
    s = score(sc, None, None, None, wall_time_s=0.0, completed=False)
    assert s["mines_found"] == 0 and s["false_alarms"] == 0 and s["candidates_open"] == 0
    assert s["localization_error_m"] is None
