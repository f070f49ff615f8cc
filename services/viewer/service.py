"""The viewer service: listens to the whole fleet on the bus and shows it live in Rerun.

It only listens (ARCHITECTURE.md). Zenoh callbacks only decode and enqueue; one worker thread feeds the
`SwarmLogger` and flushes its batches whenever the queue is drained, so the viewer never blocks the bus and its
cost is one send per entity per batch. A late start catches up from the coordinator's map snapshot and the
simulator's world (queryables); a poller refreshes the map grids after map updates.

Modes: "spawn" (the native viewer; with no display, saves a .rrd instead and says how to open it), "web" or
"web:PORT" (serves the Rerun web viewer on localhost and prints its address), "save:FILE" (an .rrd), "none".
`rerun_url` streams to a Rerun viewer already running elsewhere (in addition to the mode's sink).
SIGINT/SIGTERM stop it cleanly: the batches are flushed and the .rrd closed.
"""

from __future__ import annotations

import logging
import os
import queue
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import rerun as rr

from services.viewer.blueprint import default_blueprint
from services.viewer.logger import SwarmLogger
from shared.bus import Bus, BusError, ZenohOptions
from shared.messages import (
    Detection,
    Event,
    MapSnapshot,
    MapUpdate,
    Message,
    MissionState,
    PathMsg,
    Pose,
    SimTruth,
    SimWorld,
    Status,
    Task,
    Trace,
)
from shared.scenario import Scenario

log = logging.getLogger("swarm.viewer")

APP_ID = "demining_swarm"
DEFAULT_FALLBACK_RRD = "out/viewer.rrd"
DEFAULT_WEB_PORT = 9090
SPAWN_PORT = 9876
QUERY_TIMEOUT_S = 2.0
SNAPSHOT_PERIOD_S = 1.0  # wall seconds between map-snapshot refreshes (only after a map update)
FLUSH_PERIOD_S = 0.5  # wall seconds between batch flushes while messages keep coming: send_columns costs ~0.2 ms a call, so batches of ~5 ticks (bench/viewer.py)
FLUSH_TIMEOUT_S = 10.0


@dataclass(frozen=True)
class ViewerMode:
    """A parsed `mode` argument."""

    kind: str  # spawn | web | save | none
    path: str | None = None  # save: the .rrd file
    web_port: int | None = None  # web: the HTTP port of the web viewer


def parse_mode(mode: str) -> ViewerMode:
    """'spawn', 'web', 'web:PORT', 'save:FILE' or 'none'; anything else raises ValueError naming the choices."""
    kind, sep, arg = mode.partition(":")
    if kind in ("spawn", "none") and not sep:
        return ViewerMode(kind)
    if kind == "web":
        if not sep:
            return ViewerMode("web", web_port=DEFAULT_WEB_PORT)
        if arg.isdigit() and 0 < int(arg) < 65536:
            return ViewerMode("web", web_port=int(arg))
        raise ValueError(f"viewer mode {mode!r}: expected web:PORT with a port number 1..65535")
    if kind == "save":
        if not arg:
            raise ValueError(f"viewer mode {mode!r}: expected save:FILE.rrd")
        return ViewerMode("save", path=arg)
    raise ValueError(f"unknown viewer mode {mode!r}; expected spawn, web, web:PORT, save:FILE or none")


def has_display(env: dict[str, str] | None = None) -> bool:
    env = dict(os.environ) if env is None else env
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def resolve_mode(mode: ViewerMode, env: dict[str, str] | None = None) -> tuple[ViewerMode, str | None]:
    """The mode to use here: 'spawn' with no display becomes saving a .rrd, with a note saying how to open it."""
    if mode.kind == "spawn" and not has_display(env):
        path = DEFAULT_FALLBACK_RRD
        return ViewerMode("save", path=path), (
            f"no display (DISPLAY/WAYLAND_DISPLAY unset): saving the recording to {path}; "
            f"open it later with `rerun {path}`, or use --viewer web"
        )
    return mode, None


def _say(text: str) -> None:
    """Operator-facing lines go to stderr: stdout stays free for --json documents."""
    print(f"viewer: {text}", file=sys.stderr, flush=True)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass(frozen=True)
class ViewerReady:
    """What `ready` is called with: the address to open, and the running service (its counters, for tests)."""

    address: str
    mode: str
    service: ViewerService

    def __str__(self) -> str:
        return self.address


class ViewerService:
    """Wires the bus to a SwarmLogger through a queue and one worker thread."""

    def __init__(self, bus: Bus, rec: rr.RecordingStream, scenario: Scenario | None, *, on_new_robot=None):
        self.bus = bus
        self.keys = bus.keys
        self.rec = rec
        self.scenario = scenario
        self.queue: queue.Queue[Message] = queue.Queue()
        self.max_queue = 0
        self.stop = threading.Event()
        self.map_dirty = threading.Event()
        self.have_world = threading.Event()
        self.logger = SwarmLogger(rec, scenario, on_new_robot=on_new_robot)
        self._progress = threading.Condition()
        self._worker = threading.Thread(target=self._work, name="viewer-log", daemon=True)
        self._poller = threading.Thread(target=self._poll, name="viewer-poll", daemon=True)

    # -- wiring ---------------------------------------------------------------------------------------------
    def start(self) -> None:
        k = self.keys
        for topic, cls in (
            ("pose", Pose),
            ("trace", Trace),
            ("status", Status),
            ("detection", Detection),
            ("path", PathMsg),
            ("task", Task),
        ):
            self.bus.subscribe(k.all_robots(topic), cls, self._enqueue)
        self.bus.subscribe(k.map_update, MapUpdate, self._on_map_update)
        self.bus.subscribe(k.event, Event, self._enqueue)
        self.bus.subscribe(k.mission_state, MissionState, self._enqueue)
        self.bus.subscribe(k.sim_truth, SimTruth, self._enqueue)
        self.bus.token(k.alive("viewer"))
        self._worker.start()
        self.catch_up()
        self._poller.start()

    def _enqueue(self, msg: Message, key: str) -> None:
        self.queue.put(msg)

    def _on_map_update(self, msg: MapUpdate, key: str) -> None:
        self.queue.put(msg)
        self.map_dirty.set()

    def _query(self, selector: str, cls: type[Message]) -> Message | None:
        try:
            replies = self.bus.get(selector, cls, timeout_s=QUERY_TIMEOUT_S)
        except BusError as e:
            log.info("viewer: %s", e)
            return None
        return replies[0] if replies else None

    def catch_up(self) -> None:
        """A late joiner's catch-up: the world's truth, the fused map and the mission state, from queryables."""
        world = self._query(self.keys.sim_world, SimWorld)
        if world is not None:
            self.queue.put(world)
            self.have_world.set()
        for selector, cls in ((self.keys.map_snapshot, MapSnapshot), (self.keys.mission_state, MissionState)):
            reply = self._query(selector, cls)
            if reply is not None:
                self.queue.put(reply)

    # -- threads --------------------------------------------------------------------------------------------
    def _work(self) -> None:
        """Log what comes; flush the batches when the queue is drained, at most once a flush period."""
        logger = self.logger
        last_flush = time.monotonic()
        while True:
            try:
                msg = self.queue.get(timeout=FLUSH_PERIOD_S)
            except queue.Empty:
                self._flush()
                last_flush = time.monotonic()
                if self.stop.is_set():
                    break
                continue
            self.max_queue = max(self.max_queue, self.queue.qsize() + 1)
            try:
                logger.handle(msg)
            except Exception:  # a logging bug must not stop the viewer: log it and go on
                log.exception("viewer: logging %s failed", type(msg).__name__)
            if self.queue.empty() and time.monotonic() - last_flush >= FLUSH_PERIOD_S:
                self._flush()
                last_flush = time.monotonic()
            with self._progress:
                self._progress.notify_all()
        self._flush()

    def wait_handled(self, counts: dict[str, int], *, timeout_s: float) -> bool:
        """Wait until at least counts[MessageType] messages of each type were logged; False at the deadline."""

        def done() -> bool:
            handled = self.logger.handled
            return all(handled.get(k, 0) >= n for k, n in counts.items())

        with self._progress:
            return self._progress.wait_for(done, timeout=timeout_s)

    def _flush(self) -> None:
        if self.logger.pending_rows:
            try:
                self.logger.flush()
            except Exception:  # as above: keep the viewer running
                log.exception("viewer: flushing the batches failed")

    def _poll(self) -> None:
        """Refresh the map grids after map updates; fetch the world once the simulator shows up."""
        while not self.stop.wait(SNAPSHOT_PERIOD_S):
            if self.map_dirty.is_set():
                self.map_dirty.clear()
                snap = self._query(self.keys.map_snapshot, MapSnapshot)
                if snap is not None:
                    self.queue.put(snap)
            if not self.have_world.is_set() and self.logger.handled.get("SimTruth", 0) > 0:
                world = self._query(self.keys.sim_world, SimWorld)
                if world is not None:
                    self.queue.put(world)
                    self.have_world.set()

    def shutdown(self) -> None:
        """Drain the queue, flush every batch and stop the threads (the bus is closed by its owner)."""
        self.stop.set()
        for t in (self._poller, self._worker):
            if t.is_alive():
                t.join(timeout=FLUSH_TIMEOUT_S)


def _sinks(rec: rr.RecordingStream, mode: ViewerMode, rerun_url: str | None) -> tuple[list, str]:
    """The Rerun sinks of a mode and the address to tell the operator."""
    sinks: list = []
    address = ""
    if mode.kind == "save":
        assert mode.path is not None
        Path(mode.path).parent.mkdir(parents=True, exist_ok=True)
        # no footer: its per-chunk index grows without bound over a long mission; readers stream the file
        sinks.append(rr.FileSink(mode.path, write_footer=False))
        address = str(Path(mode.path).resolve())
    elif mode.kind == "web":
        grpc_port = _free_port()
        sinks.append(rr.GrpcServerSink("127.0.0.1", grpc_port))
        grpc_url = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
        address = f"http://127.0.0.1:{mode.web_port}/?url={grpc_url}"
    elif mode.kind == "spawn":
        rr.spawn(port=SPAWN_PORT, connect=False, recording=rec)
        sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{SPAWN_PORT}/proxy"))
        address = f"native viewer on port {SPAWN_PORT}"
    if rerun_url:
        sinks.append(rr.GrpcSink(rerun_url))
        address = address or rerun_url
    return sinks, address


def run(
    options: ZenohOptions,
    scenario: Scenario | None,
    *,
    mode: str,
    rerun_url: str | None = None,
    stop: threading.Event | None = None,
    ready: Callable[[ViewerReady], object] | None = None,
) -> int:
    """Run the viewer until `stop` is set or SIGINT/SIGTERM arrives; 0 on a clean stop, 2 on a bad mode.

    `ready(info)` is called once everything listens; `info.address` (also `str(info)`) is the .rrd path, the
    web viewer's URL or the Rerun URL (empty for mode "none"), `info.service` the running service.
    """
    try:
        parsed = parse_mode(mode)
    except ValueError as e:
        _say(str(e))
        return 2
    parsed, note = resolve_mode(parsed)
    if note:
        _say(note)
    stop = stop or threading.Event()
    rec = rr.RecordingStream(APP_ID, make_default=False, make_thread_default=False)
    robot_ids = [r.id for r in scenario.robots] if scenario else []
    bounds = scenario.field.bounds if scenario else None
    sinks, address = _sinks(rec, parsed, rerun_url)
    if sinks:
        rec.set_sinks(*sinks, default_blueprint=default_blueprint(robot_ids, bounds))
    if parsed.kind == "web":
        grpc_url = address.split("?url=", 1)[1]
        rr.serve_web_viewer(web_port=parsed.web_port, open_browser=False, connect_to=grpc_url)

    def on_new_robot(robot_id: str) -> None:
        if robot_id not in robot_ids:
            robot_ids.append(robot_id)
            rec.send_blueprint(default_blueprint(robot_ids, bounds), make_active=True, make_default=True)

    previous: dict[int, object] = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
    try:
        with Bus(options, name="viewer") as bus:
            service = ViewerService(bus, rec, scenario, on_new_robot=on_new_robot)
            try:
                service.start()
                if parsed.kind == "web":
                    _say(f"web viewer at {address}")
                elif parsed.kind == "save":
                    _say(f"recording to {address}")
                if ready is not None:
                    ready(ViewerReady(address=address, mode=parsed.kind, service=service))
                stop.wait()
            finally:
                service.shutdown()
                counts = ", ".join(f"{k} {v}" for k, v in sorted(service.logger.handled.items())) or "nothing"
                log.info("viewer: logged %s; longest queue %d", counts, service.max_queue)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)  # type: ignore[arg-type]  # the handler signal.signal returned
        rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
        rec.disconnect()  # closes the .rrd (or the gRPC server) cleanly
    if parsed.kind == "save":
        _say(f"saved {address}; open it with `rerun {address}`")
    return 0
