"""The agent's log-odds range grid (services/robot_agent/sonar.py) against the simulator's own ultrasonic cones.

The readings come from services/sim/sensors.py (the wedge model, with its noise and dropouts), taken by a
sensor on the rim of a body driven straight along y = 0 at the sweep speed; the oracles are the true shapes.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.robot_agent.sonar import RangeGrid
from services.sim.sensors import cone_ranges, measured_ranges
from shared.kinematics import RobotProfile

P = RobotProfile()
STEP_M = 0.012  # 0.12 m/s at 10 Hz


def drive_past(circles: np.ndarray, seed: int, *, x_end: float = 1.2):
    """Drive the body centre from x = 0 to `x_end` along y = 0, feeding the front sensor's readings; returns the
    grid and, for every cell taken, where the body centre was when it was taken."""
    rng = np.random.default_rng(seed)
    g = RangeGrid((-0.2, -0.5, 2.0, 0.5), 0.01, P.range_cone_rad)
    taken: list[tuple[float, float, float]] = []
    x = 0.0
    while x <= x_end:
        sx = x + P.body_radius_m
        true = cone_ranges(np.array([sx]), np.zeros(1), np.zeros(1), np.array([P.range_cone_rad / 2]),
                           circles, np.empty((0, 4)))
        r = measured_ranges(true, range_min_m=np.array([P.range_min_m]), range_max_m=np.array([P.range_max_m]),
                            noise_m=np.array([P.range_noise_m]), dropout=np.array([P.range_dropout]),
                            normal=rng.normal(size=1), uniform=rng.uniform(size=1))[0]
        g.clear_disc(x, 0.0, P.body_radius_m - 0.01)
        g.update(sx, 0.0, 0.0, float(r))
        for cx, cy in g.accept_near(x, 0.0, P.body_radius_m + 0.26):
            taken.append((float(cx), float(cy), x))
        x += STEP_M
    return g, taken


def gap_to(circles: np.ndarray, x: float, y: float) -> float:
    return float(np.min(np.hypot(circles[:, 0] - x, circles[:, 1] - y) - circles[:, 2]))


@pytest.mark.parametrize("radius", [0.02, 0.05, 0.1])
def test_an_object_at_the_shoulder_is_taken_long_before_the_body_reaches_it(radius):
    """Its edge 5.3 cm off the axis, inside the body's half-width: the front cone holds it only beyond 0.40 m
    (the trial field-5 collision). The grid takes a cell on it at least 0.2 m before the body would touch it."""
    lateral = 0.053
    circles = np.array([[1.0, lateral + radius, radius]])
    contact_x = 1.0 - math.sqrt((radius + P.body_radius_m) ** 2 - (lateral + radius) ** 2)
    for seed in range(20):
        _, taken = drive_past(circles, seed)
        on_it = [(cx, cy, x) for cx, cy, x in taken if gap_to(circles, cx, cy) <= 0.015]
        assert on_it, f"seed {seed}: nothing taken on the object; taken {taken[:5]}"
        first = min(x for _, _, x in on_it)
        assert first <= contact_x - 0.2, f"seed {seed}: taken with the body at {first:.3f}, contact at {contact_x:.3f}"


def test_the_arcs_ghosts_on_the_axis_are_carved_free_before_they_are_taken():
    """The arc of each far reading crosses the axis ahead, where nothing is; those cells travel with the robot
    as long as the object stays in the wedge and must be swept free when it leaves, before the body is near."""
    circles = np.array([[1.0, 0.053 + 0.05, 0.05]])
    for seed in range(20):
        _, taken = drive_past(circles, seed)
        ghosts = [(round(cx, 3), round(cy, 3)) for cx, cy, _ in taken if abs(cy) < 0.04]
        assert not ghosts, f"seed {seed}: cells on the robot's own axis taken: {ghosts}"


def test_nothing_is_taken_in_an_open_field_or_from_an_object_well_off_the_path():
    off = np.array([[0.8, 0.3, 0.05]])  # 25 cm off the axis: never in the front wedge within 0.5 m
    for seed in range(10):
        for circles in (np.empty((0, 3)), off):
            _, taken = drive_past(circles, seed)
            assert not taken, f"seed {seed}: taken {taken[:5]} with obstacles {circles.tolist()}"


def test_an_object_dead_ahead_is_taken_on_its_face():
    circles = np.array([[0.9, 0.0, 0.05]])
    for seed in range(10):
        _, taken = drive_past(circles, seed, x_end=0.65)  # face at 0.85
        assert taken, f"seed {seed}: nothing taken"
        near = [gap_to(circles, cx, cy) for cx, cy, _ in taken if abs(cy) < 0.02]
        assert near and max(near) <= 0.015, f"seed {seed}: on-axis cells {near} off the face"


def test_a_taken_cell_the_body_then_stands_on_is_revoked():
    g = RangeGrid((0.0, 0.0, 1.0, 1.0), 0.01, P.range_cone_rad)
    for _ in range(3):
        g.update(0.2, 0.5, 0.0, 0.3)
    taken = g.accept_near(0.5, 0.5, 0.05)
    assert len(taken), "three echoes at 0.3 m: the face cell is taken"
    assert not g.revoked
    g.clear_disc(0.5, 0.5, 0.05)
    assert sorted(map(tuple, np.round(taken, 4).tolist())) == sorted(
        (round(x, 4), round(y, 4)) for x, y in g.revoked)
    g.revoked.clear()
    assert not len(g.accept_near(0.5, 0.5, 0.05)), "a revoked cell is not taken again without new echoes"


def test_readings_with_no_echo_sweep_the_wedge_free():
    g = RangeGrid((0.0, 0.0, 1.0, 1.0), 0.01, P.range_cone_rad)
    for _ in range(3):
        g.update(0.2, 0.5, 0.0, 0.3)
    assert g.nearby_evidence(0.5, 0.5, 0.01) >= RangeGrid.THRESHOLD
    for _ in range(4):  # as many as the arcs (clamped at L_MAX), and one
        g.update(0.2, 0.5, 0.0, 0.0)
    assert g.nearby_evidence(0.5, 0.5, 0.01) < RangeGrid.REVOKE
