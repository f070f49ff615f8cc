"""Fixtures of the viewer's tests: an in-process Zenoh router, a fleet per test, the viewer run in a thread."""

from __future__ import annotations

import json
import socket
import threading
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from shared.bus import Bus, ZenohOptions
from shared.messages import (
    Detection,
    Event,
    MapUpdate,
    Message,
    MissionState,
    PathMsg,
    Pose,
    SimTruth,
    Status,
    Task,
    Trace,
)

REPO = Path(__file__).resolve().parents[3]
ARTIFACTS = REPO / "artifacts"
READY_TIMEOUT_S = 20.0
STOP_TIMEOUT_S = 20.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def viewer_router() -> Iterator[str]:
    """A Zenoh router in this process on a free localhost port, multicast scouting off; yields its endpoint."""
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(conf):
        yield endpoint


@pytest.fixture
def viewer_opts(viewer_router: str) -> ZenohOptions:
    """Options of a fleet of its own, so tests sharing the router never see each other's messages."""
    return ZenohOptions(connect=(viewer_router,), fleet=f"vt{uuid.uuid4().hex[:8]}")


def key_for(bus: Bus, msg: Message) -> str:
    """The key a real publisher uses for this message."""
    k = bus.keys
    robot_topics = {
        Pose: "pose",
        Trace: "trace",
        Status: "status",
        Detection: "detection",
        PathMsg: "path",
        Task: "task",
    }
    topic = robot_topics.get(type(msg))
    if topic is not None:
        return k.robot(msg.robot, topic)  # type: ignore[attr-defined]  # every robot message has .robot
    others = {MapUpdate: k.map_update, Event: k.event, MissionState: k.mission_state, SimTruth: k.sim_truth}
    if type(msg) not in others:
        raise TypeError(f"not published on a topic: {type(msg).__name__}")
    return others[type(msg)]


class ViewerThread:
    """The viewer's `run()` in a thread of the test process, stopped through its `stop` event."""

    def __init__(self, opts: ZenohOptions, scenario, mode: str):
        from services.viewer.service import run

        self.stop_event = threading.Event()
        self.ready_event = threading.Event()
        self.info = None
        self.rc: int | None = None

        def on_ready(info) -> None:
            self.info = info
            self.ready_event.set()

        def target() -> None:
            self.rc = run(opts, scenario, mode=mode, stop=self.stop_event, ready=on_ready)
            self.ready_event.set()

        self.thread = threading.Thread(target=target, name="viewer-under-test", daemon=True)
        self.thread.start()
        assert self.ready_event.wait(READY_TIMEOUT_S), "the viewer did not get ready"
        assert self.info is not None, f"the viewer stopped before it was ready (rc={self.rc})"

    def wait_handled(self, counts: dict[str, int], timeout_s: float = 20.0) -> None:
        ok = self.info.service.wait_handled(counts, timeout_s=timeout_s)
        assert ok, f"viewer logged {self.info.service.logger.handled}, expected at least {counts}"

    def stop(self) -> int:
        self.stop_event.set()
        self.thread.join(STOP_TIMEOUT_S)
        assert not self.thread.is_alive(), "the viewer did not stop"
        assert self.rc is not None
        return self.rc


def read_store(path: Path):
    """The .rrd's recording as a Rerun ChunkStore (files without a footer are streamed)."""
    import rerun.chunk as rc

    return rc.RrdReader(path).stream().collect()


def table(store, index: str | None, contents: str):
    """A pyarrow table from Rerun's dataframe API (DataFusion) over one entity expression."""
    return store.reader(index=index, contents=contents).to_arrow_table()


def chunk_values(path: Path, entity: str, column: str) -> list:
    """Every logged row of one component, straight from the chunks (the dataframe keeps one row per time)."""
    import rerun.chunk as rc

    out: list = []
    for chunk in rc.RrdReader(path).stream():
        if chunk.entity_path == entity:
            rb = chunk.to_record_batch()
            names = rb.schema.names
            matches = [n for n in names if n.endswith(column)]
            for n in matches:
                out += [v for v in rb.column(n).to_pylist() if v is not None]
    return out
