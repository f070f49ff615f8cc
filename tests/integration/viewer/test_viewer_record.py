"""The viewer over a real router: a short mission saved to .rrd and read back with Rerun's dataframe API,
a late start that catches up from the queryables, and a clean stop on SIGTERM in its own process."""

from __future__ import annotations

import dataclasses
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from bench.viewer import field_shape, synthetic_mission, synthetic_world
from shared.bus import Bus, QueryRefused
from shared.messages import Event, MapSnapshot, MineRecord, Pose, SimTruth, Trace
from shared.scenario import load_scenario

from .conftest import REPO, ViewerThread, chunk_values, key_for, read_store, table

TICKS = 40


def _serve(bus: Bus, world, snapshot_box: dict) -> None:
    """The simulator's world and the coordinator's snapshot queryables, as the real services serve them."""
    bus.queryable(bus.keys.sim_world, lambda key, params: world)

    def snap(key, params):
        if "snap" not in snapshot_box:
            raise QueryRefused("no map yet")
        return snapshot_box["snap"]

    bus.queryable(bus.keys.map_snapshot, snap)


def _counts(msgs) -> dict[str, int]:
    out: dict[str, int] = {}
    for m in msgs:
        if not isinstance(m, MapSnapshot):
            out[type(m).__name__] = out.get(type(m).__name__, 0) + 1
    return out


def _image_size(store, path: str) -> tuple[int, int]:
    t = table(store, "tick", path)
    fmt = t.column(f"{path}:Image:format").to_pylist()
    last = [f for f in fmt if f][-1][0]
    return last["height"], last["width"]


def test_short_mission_saved_and_read_back(viewer_opts, tmp_path):
    sc = load_scenario(None)
    rows, cols = field_shape(sc)
    msgs = list(synthetic_mission(sc, TICKS, map_every=10))
    rrd = tmp_path / "mission.rrd"
    box: dict = {}
    with Bus(viewer_opts, name="test-pub") as pub:
        _serve(pub, synthetic_world(sc), box)
        viewer = ViewerThread(viewer_opts, sc, f"save:{rrd}")
        pub.wait_alive(pub.keys.alive("viewer"), timeout_s=10)
        for m in msgs:
            if isinstance(m, MapSnapshot):
                box["snap"] = m  # served on query, never published
            else:
                pub.put(key_for(pub, m), m)
        expected = _counts(msgs)
        viewer.wait_handled({**expected, "MapSnapshot": 1, "SimWorld": 1})
        assert viewer.stop() == 0
    store = read_store(rrd)
    summary = store.summary()
    for path in (
        "/field/bounds",
        "/field/obstacles/known",
        "/field/map/coverage",
        "/field/map/probability",
        "/field/map/mines",
        "/field/truth/mines",
        "/field/truth/obstacles",
        "/field/truth/robots",
        "/field/3d/ground",
        "/events",
        "/plots/fleet/coverage",
        "/plots/fleet/mines",
        "/plots/fleet/safety",
    ):
        assert f"{path} " in summary, f"{path} missing from the recording"
    for r in sc.robots:
        for sub in ("", "/body", "/heading", "/detector", "/3d/body"):
            assert f"/field/robots/{r.id}{sub} " in summary
        for path in (
            f"/field/trails/{r.id}",
            f"/field/swaths/{r.id}",
            f"/field/paths/{r.id}",
            f"/field/lanes/{r.id}",
        ):
            assert f"{path} " in summary
        pose = table(store, "tick", f"/field/robots/{r.id}")
        assert pose.column("tick").to_pylist() == list(range(TICKS)), "one pose row per tick"
        for plot in ("linear_speed", "angular_speed", "gain", "h_error", "wheel_speed"):
            t = table(store, "tick", f"/plots/{r.id}/{plot}")
            assert t.column("tick").to_pylist() == list(range(TICKS))
        # the logged pose is the published one (an independent check of the transform columns)
        published = [m for m in msgs if isinstance(m, Pose) and m.robot == r.id]
        tr = np.array(
            [v[0] for v in pose.column(f"/field/robots/{r.id}:Transform3D:translation").to_pylist()]
        )
        assert np.allclose(tr[:, :2], [(p.x, p.y) for p in published], atol=1e-5)
    assert _image_size(store, "/field/map/coverage") == (rows, cols)
    assert _image_size(store, "/field/map/probability") == (rows, cols)
    flat = [t for row in chunk_values(rrd, "/events", "TextLog:text") for t in row]
    events = [m for m in msgs if isinstance(m, Event)]
    for e in events:
        assert any(e.text in t and e.kind in t for t in flat), f"event {e.kind} missing"
    truth = (
        table(store, None, "/field/truth/mines")
        .column("/field/truth/mines:Points2D:positions")
        .to_pylist()[0]
    )
    assert np.allclose(sorted(map(tuple, truth)), sorted(synthetic_world(sc).mines), atol=1e-5)
    # time comes from the messages only: no wall-clock timeline in the recording
    index_names = {
        f.name
        for f in table(store, "tick", "/field/**").schema
        if f.metadata and f.metadata.get(b"rerun:kind") == b"index"
    }
    assert index_names == {"tick", "sim_time"}
    import rerun.chunk as rc

    assert rc.RrdReader(rrd).blueprints(), "the default blueprint is saved with the recording"


def test_late_start_shows_the_full_map(viewer_opts, tmp_path):
    sc = load_scenario(None)
    rows, cols = field_shape(sc)
    msgs = list(synthetic_mission(sc, 60, map_every=10))
    snaps = [m for m in msgs if isinstance(m, MapSnapshot)]
    late = dataclasses.replace(
        snaps[-1],
        mines=(
            MineRecord(mine_id=0, x=0.8, y=0.6, probability=0.9, status="confirmed", hits=3),
            MineRecord(mine_id=1, x=0.45, y=1.1, probability=0.4, status="candidate", hits=1),
        ),
    )
    rrd = tmp_path / "late.rrd"
    with Bus(viewer_opts, name="test-pub") as pub:
        _serve(pub, synthetic_world(sc), {"snap": late})
        for m in msgs[:40]:  # the mission runs before the viewer starts: nobody listens to this
            if not isinstance(m, MapSnapshot):
                pub.put(key_for(pub, m), m)
        viewer = ViewerThread(viewer_opts, sc, f"save:{rrd}")
        pub.wait_alive(pub.keys.alive("viewer"), timeout_s=10)
        after = [m for m in msgs if isinstance(m, Pose | Trace | SimTruth) and m.tick >= 50]
        for m in after:
            pub.put(key_for(pub, m), m)
        viewer.wait_handled({"MapSnapshot": 1, "SimWorld": 1, "Pose": 10 * len(sc.robots)})
        assert viewer.stop() == 0
    store = read_store(rrd)
    assert _image_size(store, "/field/map/coverage") == (rows, cols)
    cov = table(store, "tick", "/field/map/coverage")
    first = cov.column("/field/map/coverage:Image:buffer").to_pylist()[0][0]
    rgba = np.frombuffer(bytes(first), dtype=np.uint8).reshape(rows, cols, 4)
    swept = np.frombuffer(late.coverage_grid, dtype=np.uint8).reshape(rows, cols)
    assert np.array_equal(rgba[..., 3] > 0, swept > 0), "the coverage image is the snapshot's grid"
    assert cov.column("tick").to_pylist()[0] == round(late.stamp_s / 0.1)
    mines = table(store, "tick", "/field/map/mines").column("/field/map/mines:Points2D:positions").to_pylist()
    assert np.allclose(mines[0], [(m.x, m.y) for m in late.mines]), "the snapshot's mines are shown"
    colours = (
        table(store, "tick", "/field/map/mines").column("/field/map/mines:Points2D:colors").to_pylist()[0]
    )
    assert colours[0] != colours[1], "confirmed and candidate mines have their own colours"
    pose = table(store, "tick", f"/field/robots/{sc.robots[0].id}")
    assert pose.column("tick").to_pylist() == list(range(50, 60))
    assert "/field/truth/obstacles " in store.summary()


def test_sigterm_flushes_and_closes_the_rrd(viewer_router, viewer_opts, tmp_path):
    rrd = tmp_path / "term.rrd"
    handled = tmp_path / "handled"
    code = (
        "import sys, threading, pathlib\n"
        "from services.viewer.service import run\n"
        "from shared.bus import ZenohOptions\n"
        "from shared.scenario import load_scenario\n"
        "def ready(info):\n"
        "    def watch():\n"
        "        if info.service.wait_handled({'Pose': 15}, timeout_s=30):\n"
        f"            pathlib.Path({str(handled)!r}).write_text('ok')\n"
        "    threading.Thread(target=watch, daemon=True).start()\n"
        f"sys.exit(run(ZenohOptions(connect=({viewer_router!r},), fleet={viewer_opts.fleet!r}), load_scenario(None),"
        f" mode={'save:' + str(rrd)!r}, ready=ready))\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=REPO, stderr=subprocess.PIPE)
    try:
        with Bus(viewer_opts, name="test-pub") as pub:
            pub.wait_alive(pub.keys.alive("viewer"), timeout_s=20)
            for tick in range(5):
                for rid in ("r1", "r2", "r3"):
                    pub.put(
                        pub.keys.robot(rid, "pose"),
                        Pose(robot=rid, tick=tick, stamp_s=tick * 0.1, x=0.1, y=0.1, phi=0.0),
                    )
            deadline = time.monotonic() + 30
            while not handled.exists():
                assert proc.poll() is None and time.monotonic() < deadline, "the viewer did not log the poses"
                time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err.decode(errors="replace")[-2000:]
    assert b"saved" in err
    store = read_store(Path(rrd))
    assert table(store, "tick", "/field/robots/r2").column("tick").to_pylist() == list(range(5))
