"""Store: every detection exactly once across close/reopen and a killed writer; tasks, packages, blobs resume."""

from __future__ import annotations

import subprocess
import sys
import textwrap

from hypothesis import given, settings
from hypothesis import strategies as st

from services.coordinator.store import PackageRow, Store
from shared.messages import Detection


def det(robot: str, seq: int, x: float = 0.5) -> Detection:
    return Detection(robot=robot, seq=seq, stamp_s=float(seq), kind="metal", x=x, y=0.25)


@settings(max_examples=20, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["r1", "r2"]), st.integers(0, 20)), max_size=60))
def test_every_detection_exactly_once_across_reopen(tmp_path_factory, keys):
    path = tmp_path_factory.mktemp("store") / "mission.db"
    seen = set()
    half = len(keys) // 2
    with Store(path) as s:
        for r, q in keys[:half]:
            assert s.add_detection(det(r, q)) == ((r, q) not in seen)
            seen.add((r, q))
    with Store(path) as s:  # reopened: duplicates of before the restart are still refused
        for r, q in keys[half:]:
            assert s.add_detection(det(r, q)) == ((r, q) not in seen)
            seen.add((r, q))
        got = [(d.robot, d.seq) for d in s.load().detections]
    assert sorted(got) == sorted(seen) and len(got) == len(set(got))


def test_resume_tasks_packages_blobs_meta(tmp_path):
    path = tmp_path / "m.db"
    with Store(path) as s:
        s.put_meta("mission", {"scenario": "thesis-arena", "kind": "sweep"})
        s.put_task("t1", "r1", "sweep", "active", package_id=3, payload=b"\x01\x02", updated_s=1.5)
        s.set_task_state("t1", "done", 2.0)
        s.put_packages(
            [PackageRow(3, ((0.0, 0.1, 1.0, 0.1),), "assigned", "r1"), PackageRow(4, (), "open", None)]
        )
        s.set_package(3, "done", "r1")
        s.put_blob("coverage", b"\x00\x01" * 10)
        with s.batch():
            for q in range(100):
                s.add_detection(det("r3", q))
    with Store(path) as s:
        snap = s.load()
    assert snap.meta["mission"]["kind"] == "sweep"
    (task,) = snap.tasks
    assert (task.state, task.package_id, task.payload, task.updated_s) == ("done", 3, b"\x01\x02", 2.0)
    assert [(p.package_id, p.state, p.robot) for p in snap.packages] == [(3, "done", "r1"), (4, "open", None)]
    assert snap.packages[0].lanes == ((0.0, 0.1, 1.0, 0.1),)
    assert snap.blobs["coverage"] == b"\x00\x01" * 10
    assert [d.seq for d in snap.detections] == list(range(100))


def test_detections_survive_a_killed_writer(tmp_path):
    """kill -9 right after add_detection returns: everything returned as new is there after reopening."""
    path = tmp_path / "k.db"
    code = textwrap.dedent(
        f"""
        import os, signal, sys
        from services.coordinator.store import Store
        from shared.messages import Detection
        s = Store({str(path)!r})
        for q in range(500):
            assert s.add_detection(Detection(robot="r1", seq=q, stamp_s=0.0, kind="metal", x=0.0, y=0.0))
        print("inserted", flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
        """
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == -9 and "inserted" in proc.stdout, proc.stderr
    with Store(path) as s:
        assert s.detection_count() == 500
        assert s.add_detection(det("r1", 7)) is False
