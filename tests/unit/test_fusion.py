"""Mine map: idempotent on (robot, seq); a mine seen twice is confirmed near its true place; false alarms are
rejected by a second look; obstacle reports merge; the map survives serialisation."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from services.coordinator.fusion import DetectorModel, MineMap
from services.coordinator.lanes import LaneParams, LanePlanner, confirm_lane
from shared.kinematics import RobotProfile
from shared.messages import MineRecord

PROFILE = RobotProfile()
DET = DetectorModel.from_profile(PROFILE)
BOUNDS = (0.0, 0.0, 1.0, 1.0)
PLANNER = LanePlanner(BOUNDS, 0.01, [], LaneParams.from_profile(PROFILE, 0.01))


def new_map() -> MineMap:
    return MineMap(BOUNDS, 0.01, DET)


def sweep(m, rng, robot, seq, lane, mines, heading, false_alarms=True):
    """A simulated detector along a lane (per-reading model of SPEC 1); the robot stops at its first hit."""
    x0, y0, x1, y1 = lane
    length = math.hypot(x1 - x0, y1 - y0)
    pd_r, pf_r = DET.reading_probs()
    for k in range(int(length / DET.step_m) + 2):
        t = min(k * DET.step_m, length) / length
        x, y = x0 + t * (x1 - x0), y0 + t * (y1 - y0)
        seen = any(math.hypot(x - a, y - b) <= DET.radius_m and rng.random() < pd_r for a, b in mines)
        if seen or (false_alarms and rng.random() < pf_r):
            m.add_detection(robot, seq, "metal", x, y, heading_rad=heading)
            return seq + 1
        m.add_miss(x, y)
    return seq


def second_look(m, rng, cand, mines, seq=0):
    """Another robot approaches the candidate from both sides across the first heading (half passes)."""
    for heading in (math.pi / 2, -math.pi / 2):
        lane = confirm_lane(PLANNER, cand.x, cand.y, heading)
        before = seq
        seq = sweep(m, rng, "r2", seq, lane.as_tuple(), mines, heading)
        if seq != before:
            break
    return seq


detections = st.lists(
    st.tuples(
        st.sampled_from(["r1", "r2", "r3"]),
        st.integers(0, 6),
        st.sampled_from(["metal", "obstacle"]),
        st.floats(0.0, 1.0),
        st.floats(0.0, 1.0),
        st.floats(0.0, 0.2),
    ),
    max_size=25,
)


@settings(max_examples=60, deadline=None)
@given(detections)
def test_duplicate_robot_seq_is_a_no_op(dets):
    a, b = new_map(), new_map()
    firsts = {}
    for robot, seq, kind, x, y, size in dets:
        new = a.add_detection(robot, seq, kind, x, y, size)
        assert new == ((robot, seq) not in firsts)
        firsts.setdefault((robot, seq), (robot, seq, kind, x, y, size))
        before = a.logodds.copy()
        assert a.add_detection(robot, seq, kind, x, y, size) is False  # immediately replayed: nothing changes
        assert np.array_equal(before, a.logodds)
    for d in firsts.values():
        b.add_detection(*d)
    assert np.array_equal(a.logodds, b.logodds)
    assert a.mine_records() == b.mine_records()
    assert a.obstacle_records() == b.obstacle_records()


def test_mine_seen_twice_is_confirmed_near_true_position():
    rng = np.random.default_rng(3)
    confirmed, errors, trials = 0, [], 200
    for _ in range(trials):
        m = new_map()
        mine = (0.5 + rng.uniform(-0.01, 0.01), 0.5 + rng.uniform(-0.8, 0.8) * DET.radius_m)
        seq = sweep(m, rng, "r1", 0, (0.2, 0.5, 0.8, 0.5), [mine], 0.0)
        open_ = m.needs_look()
        if not open_:
            continue
        assert all(r.status == "candidate" for r in m.mine_records())  # one look never confirms
        second_look(m, rng, open_[0], [mine], seq)
        good = [r for r in m.mine_records() if r.status == "confirmed"]
        if good:
            confirmed += 1
            errors.append(min(math.hypot(r.x - mine[0], r.y - mine[1]) for r in good))
    # pd 0.9 for the first pass and about as much for the second look
    assert confirmed / trials >= 0.65
    assert float(np.median(errors)) < 0.02


def test_false_alarms_rejected_by_second_look():
    rng = np.random.default_rng(4)
    outcomes = []
    for _ in range(200):
        m = new_map()
        # a first pass along y = 0.5 whose detector raised false alarms at 0.05/m (no mine in the field)
        seq = 0
        while seq == 0:
            m = new_map()
            seq = sweep(m, rng, "r1", 0, (0.15, 0.5, 0.85, 0.5), [], 0.0)
        cand = m.needs_look()[0]
        second_look(m, rng, cand, [], seq)
        outcomes.append(m.mine_records()[0].status)
    assert outcomes.count("rejected") / len(outcomes) >= 0.9
    assert outcomes.count("confirmed") / len(outcomes) <= 0.05


def test_a_hit_the_misses_outweigh_is_a_rejected_record_and_a_new_hit_reopens_it():
    """Ground swept twice before, then one hit: the map holds no candidate there (the misses outweigh one hit),
    but the hit is recorded, rejected, so the robot that reported it (and keeps out of it until the map has
    weighed it) knows it may lift its keep-out. Hit again there, it is a candidate again."""
    m = new_map()
    for _ in range(3):  # three passes over the point, no metal (every reading a miss)
        for k in range(60):
            m.add_miss(0.4 + k * DET.step_m * 0.5, 0.5, DET.step_m * 0.5)
    m.add_detection("r1", 0, "metal", 0.55, 0.5, heading_rad=0.0)
    recs = m.mine_records()
    assert [(r.status, r.hits) for r in recs] == [("rejected", 1)], recs
    assert (recs[0].x, recs[0].y) == (0.55, 0.5) and recs[0].probability < m.params.candidate_p
    assert not m.needs_look()
    for seq in (1, 2, 3):
        m.add_detection("r2", seq, "metal", 0.55 + 0.004 * seq, 0.5, heading_rad=math.pi / 2)
    recs = m.mine_records()
    assert len(recs) == 1 and recs[0].status != "rejected" and recs[0].hits == 4, recs


def test_two_robots_hitting_confirm_and_serialisation_round_trip():
    m = new_map()
    m.add_detection("r1", 1, "metal", 0.50, 0.50, heading_rad=0.0)
    (rec,) = m.mine_records()
    assert rec.status == "candidate" and rec.hits == 1  # one look never confirms
    m.add_detection("r1", 1, "metal", 0.50, 0.50, heading_rad=0.0)  # the same detection again: no new look
    m.add_detection("r2", 1, "metal", 0.51, 0.51, heading_rad=math.pi / 2)
    (rec,) = m.mine_records()
    assert isinstance(rec, MineRecord) and rec.status == "confirmed" and rec.probability > 0.95
    blob = m.to_bytes()
    back = MineMap.from_bytes(blob, BOUNDS, 0.01, DET)
    assert back.mine_records() == m.mine_records()
    assert back.add_detection("r2", 1, "metal", 0.51, 0.51) is False
    grid = np.frombuffer(m.probability_bytes(), dtype=np.uint8).reshape(m.rows, m.cols)
    assert grid.max() == 255 and grid.min() < 5


def test_obstacle_reports_merge():
    m = new_map()
    m.add_detection("r1", 1, "obstacle", 0.30, 0.30, 0.04)
    m.add_detection("r2", 1, "obstacle", 0.33, 0.31, 0.04)  # the same rock seen by another robot
    m.add_detection("r1", 2, "obstacle", 0.80, 0.80, 0.04)  # another rock
    recs = m.obstacle_records()
    assert len(recs) == 2
    near = min(recs, key=lambda r: r.x)
    assert abs(near.x - 0.315) < 1e-9 and near.radius_m >= 0.035
    shapes = m.pop_changed_obstacles()
    assert len(shapes) == 2 and m.pop_changed_obstacles() == []


def test_batch_readings_match_single_readings():
    rng = np.random.default_rng(5)
    xs, ys = rng.uniform(-0.05, 1.05, 300), rng.uniform(-0.05, 1.05, 300)
    steps = rng.uniform(0.0, 0.03, 300)
    a, b = new_map(), new_map()
    for x, y, s in zip(xs, ys, steps, strict=True):
        a.add_miss(float(x), float(y), float(s))
    b.add_readings(xs, ys, False, steps)
    assert np.allclose(a.logodds, b.logodds)


def _lo(m: MineMap, x: float, y: float) -> float:
    i, j = int((y - BOUNDS[1]) / m.cell_m), int((x - BOUNDS[0]) / m.cell_m)
    return float(m.logodds[i, j])


def test_a_pass_is_one_miss_per_cell_however_many_readings_and_however_near_the_rim():
    """SPEC 1's probability of detection is per pass (the simulator draws it as a mine comes under the
    footprint): a cell a pass reached gets one pass's miss, log((1 - pd) / (1 - pf)), whether the footprint
    went over its middle in many readings or reached it at the rim in one; a cell that comes under again (a
    pass back) gets another."""
    m = new_map()
    xs = np.arange(0.3, 0.7, 0.004)  # 4 mm readings over a cell on the track, one 2.3 cm beside it
    for a, b in zip(xs[:-1], xs[1:], strict=True):
        m.add_miss_pass(float(a), 0.505, float(b), 0.505)
    one = math.log((1 - DET.pd) / (1 - (1 - math.exp(-DET.false_alarm_per_m * 2 * DET.radius_m))))
    assert math.isclose(_lo(m, 0.505, 0.505) - m.l0, one)
    assert math.isclose(_lo(m, 0.505, 0.505 + 0.022) - m.l0, one)
    assert math.isclose(_lo(m, 0.505, 0.505 + 0.04) - m.l0, 0.0, abs_tol=1e-12)  # never under it
    # back over the same ground: every cell came under again, a second pass
    for a, b in zip(xs[::-1][:-1], xs[::-1][1:], strict=True):
        m.add_miss_pass(float(a), 0.505, float(b), 0.505)
    assert math.isclose(_lo(m, 0.505, 0.505) - m.l0, 2 * one)
    # standing still (or a reading at the same place) adds nothing
    before = m.logodds.copy()
    assert m.add_miss_pass(0.5, 0.505, 0.5, 0.505) == 0
    assert (m.logodds == before).all()


def _pass_to(m: MineMap, xs, y: float) -> None:
    for a, b in zip(xs[:-1], xs[1:], strict=True):
        m.add_miss_pass(float(a), y, float(b), y)


def test_a_false_alarm_is_rejected_by_a_look_that_reaches_it_only_at_the_footprints_rim():
    """The finder's own look (services/robot_agent/agent.py `_start_own_look`) passes again the same way and
    stops short of where the body stood: its footprint reaches the first hit's far cells only at its rim (on
    trial field-1: h stopped 6 mm short of where it read metal, after a 2 mm coast). A false alarm (one reading
    of metal) is rejected once such a look saw nothing (with a share of a pass per reading it was still a
    candidate at 0.66 here, and three such looks left one at 0.65 on trial field-1, reported at the mission's
    end); a mine, which reads metal again on the look, is confirmed."""
    step, y = 0.0089, 0.505  # the lane speed's reading step; a track along the cells' edge
    for mine in (False, True):
        m = new_map()
        xs = np.arange(0.2, 0.5, step)
        _pass_to(m, xs, y)  # the first pass, to the first reading of metal
        hit = float(xs[-1] + step)
        m.add_detection("r1", 0, "metal", hit, y, heading_rad=0.0)
        stood = hit + 0.002  # coasting on: metal while a mine is under, else none
        if not mine:
            _pass_to(m, [hit, stood], y)
        back = np.arange(stood, stood - 0.07, -step)
        _pass_to(m, back, y)
        look = np.arange(back[-1], hit - 0.006 + 1e-9, step)
        if mine:  # it reads metal again at the look's last reading
            _pass_to(m, look[:-1], y)
            m.add_detection("r1", 1, "metal", float(look[-1]), y, heading_rad=0.0)
        else:
            _pass_to(m, look, y)
        recs = m.mine_records()
        assert len(recs) == 1, recs
        if mine:
            assert recs[0].status == "confirmed" and abs(recs[0].x - hit) < 0.02, recs
        else:
            assert recs[0].status == "rejected" and not m.needs_look(), recs
