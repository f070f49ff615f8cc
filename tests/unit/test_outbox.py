"""The agent's outbox files: detections until acknowledged, and the robot's pose, across a restart."""

from __future__ import annotations

import signal
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from services.robot_agent.outbox import Outbox
from shared.messages import Detection

ROOT = Path(__file__).resolve().parents[2]


def _det(seq: int) -> Detection:
    return Detection(robot="r1", seq=seq, stamp_s=1.0, kind="metal", x=0.5, y=0.25, size_m=0.05, sigma_m=0.01)


KILLED_WRITER = """
import os, signal, sys
import pytest

from services.robot_agent.outbox import Outbox
from shared.messages import Detection
box = Outbox(sys.argv[1], "r1")
assert box.load_pose() is None
det = lambda seq: Detection(robot="r1", seq=seq, stamp_s=1.0, kind="metal", x=0.5, y=0.25, size_m=0.05, sigma_m=0.01)
a = box.add(det)
box.add(det)
box.ack(a.seq)
box.save_pose(0.5, 0.25, 1.0, 3.0, "t1")
box.save_pose(0.6, 0.25, 1.1, 3.1, "t1")
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_detections_and_the_pose_survive_a_kill_9(tmp_path):
    path = tmp_path / "agent-r1.sqlite"
    proc = subprocess.run([sys.executable, "-c", KILLED_WRITER, str(path)], cwd=ROOT, timeout=60,
                          capture_output=True, text=True)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    again = Outbox(path, "r1")
    assert [d.seq for d in again.due(0.0)] == [1]
    assert again.next_seq == 2
    assert again.load_pose() == (0.6, 0.25, 1.1, 3.1)
    # the detections are in the outbox's own file, readable by another process (the system tests' harness)
    con = sqlite3.connect(str(path))
    assert con.execute("SELECT COUNT(*) FROM outbox WHERE acked = 0").fetchone()[0] == 1
    con.close()
    again.close()


def test_a_pose_file_that_cannot_be_read_is_started_afresh(tmp_path):
    path = tmp_path / "agent-r1.sqlite"
    box = Outbox(path, "r1")
    box.add(_det)
    box.save_pose(0.5, 0.25, 1.0, 3.0, "t1")
    box.close()
    box.pose_path.write_bytes(b"not a database, a power cut's leftovers" * 200)
    again = Outbox(path, "r1")
    assert again.load_pose() is None
    assert len(again) == 1  # the detection is kept
    again.save_pose(0.1, 0.2, 0.3, 0.4, "t2")
    again.close()
    assert Outbox(path, "r1").load_pose() == (0.1, 0.2, 0.3, 0.4)


def test_a_pose_file_held_by_another_agent_is_refused_not_wiped(tmp_path):
    """Two agents started for one robot on one state dir: the second fails to start; the first's pose stays."""
    path = tmp_path / "agent-r1.sqlite"
    first = Outbox(path, "r1")
    first.save_pose(0.5, 0.25, 1.0, 3.0, "t1")
    with pytest.raises(sqlite3.OperationalError, match="locked"):
        Outbox(path, "r1")
    assert first.load_pose() == (0.5, 0.25, 1.0, 3.0)
    first.close()
