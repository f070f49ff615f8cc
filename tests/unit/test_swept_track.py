"""What an agent keeps of the ground it swept while the coordinator was out of reach (services/robot_agent/track.py)."""

from __future__ import annotations

import math

from services.robot_agent.track import SweptRecorder
from shared.messages import Pose

A = 0.07


def pose(x: float, sweeping: bool = True) -> Pose:
    return Pose(robot="r1", tick=0, stamp_s=0.0, x=x, y=0.3, phi=0.0, sweeping=sweeping)


def test_swept_ground_is_kept_while_the_coordinator_is_gone_and_handed_over_once_when_it_is_back():
    rec = SweptRecorder(A, recent_s=5.0)
    rec.set_listener(True)
    for i in range(100):  # 10 s at 10 Hz while it listens: only the last 5 s are kept
        rec.on_pose(pose(0.1 + 0.01 * i), now_s=0.1 * i)
    assert 45 <= len(rec.segments) <= 51
    assert rec.set_listener(False) == []  # gone (the lease expired): keep everything from here on
    for i in range(100, 200):
        rec.on_pose(pose(0.1 + 0.01 * i), now_s=0.1 * i)
    out = rec.set_listener(True)
    # the recent ones before it went (the lease) and all those since, as segments of h
    assert 145 <= len(out) <= 151
    assert all(math.isclose(y0, 0.3) and math.isclose(x1 - x0, 0.01) for x0, y0, x1, _ in out)
    assert math.isclose(out[-1][2], 0.1 + 0.01 * 199 + A)
    assert rec.set_listener(True) == []  # handed over once


def test_only_sweeping_poses_make_swept_segments_and_a_jump_makes_none():
    rec = SweptRecorder(A, recent_s=5.0)
    rec.on_pose(pose(0.1), now_s=0.0)
    rec.on_pose(pose(0.11, sweeping=False), now_s=0.1)  # a transit: not swept, and it breaks the track
    rec.on_pose(pose(0.12), now_s=0.2)
    rec.on_pose(pose(0.5), now_s=0.3)  # 0.38 m in one tick: a jump, not ground swept
    rec.on_pose(pose(0.51), now_s=0.4)
    out = rec.set_listener(True)
    assert len(out) == 1 and math.isclose(out[0][0], 0.5 + A) and math.isclose(out[0][2], 0.51 + A)
