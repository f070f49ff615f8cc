"""The default mission, the sweep of the thesis arena (1.8 m x 1.5 m, three robots, two known obstacles, three
mines), as a whole mission in-process and scored against the simulator's ground truth: it must finish with the
field covered, the mines mapped, nothing run into and no mine run over (the default profile weaves: its bodies
go only on ground their detectors have passed over; the straight lanes ran over undetected mines 5 times). (The seeded random fields are
in test_sweep_quality.py, `make test-trials`.)"""

from __future__ import annotations

import json

from services.trials import Trial, run_trial
from tests.conftest import REPO

ARENA = str(REPO / "shared" / "scenarios" / "thesis-arena.toml")


def test_the_default_sweep_covers_the_arena_and_maps_its_mines():
    s = run_trial(Trial(seed=1, robots=3, mines=3, obstacles=2, scenario=ARENA))
    print("\n" + json.dumps({k: s[k] for k in (
        "completed", "sim_time_s", "wall_time_s", "coverage", "lower_bound_s", "time_ratio", "mines_true",
        "mines_found", "false_alarms", "localization_error_m", "collisions", "mines_run_over",
        "mines_run_over_known")}))
    assert s["completed"], s
    assert s["coverage"] >= 0.99, s
    assert s["mines_run_over_known"] == 0, s
    assert s["mines_run_over"] == 0, s
    assert s["collisions"] == 0, s
    assert s["mines_found"] >= 2 and s["false_alarms"] <= 1, s
    assert s["localization_error_m"] is not None and s["localization_error_m"] < 0.02, s
    assert s["time_ratio"] < 9.0, s  # the target is 1.3 on an obstacle-free field: far from it yet
