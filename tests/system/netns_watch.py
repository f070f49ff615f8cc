"""Watches a mission from inside a network namespace with the viewer's credentials (system tests).

    netns_watch.py CONFIG ENDPOINT FLEET
Prints JSON lines with "t" (CLOCK_MONOTONIC): {"ready"}, one {"state": ...} per MissionState,
{"detection": [robot, seq]} the first time a detection is seen on the bus, {"ack": [robot, seq]} per
acknowledgement, {"outbox": [robot, n]} each time a robot's Status reports a different count of unacknowledged
detections, {"alive": key, "up": bool} per liveliness change, {"present": [key, ...]} every 2 s (the
tokens a liveliness query finds), {"map": {"mines": N, ...}} per map
update, and {"event": {"kind", "text", "robot"}} per coordinator event. Runs until stdin closes or SIGTERM.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from shared.bus import Bus, ZenohOptions  # noqa: E402
from shared.messages import Detection, DetectionAck, Event, MapUpdate, MissionState, Status  # noqa: E402

lock = threading.Lock()
POLL_S = 2.0


def emit(**fields) -> None:
    with lock:
        print(json.dumps({"t": time.monotonic(), **fields}), flush=True)


def main(argv: list[str]) -> int:
    config, endpoint, fleet = argv[:3]
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
    seen: set[tuple[str, int]] = set()
    outbox: dict[str, int] = {}
    with Bus(ZenohOptions(config_file=config, connect=(endpoint,), fleet=fleet), name="watch") as bus:
        k = bus.keys

        def on_det(d: Detection, key: str) -> None:
            if (d.robot, d.seq) not in seen:
                seen.add((d.robot, d.seq))
                emit(detection=[d.robot, d.seq], kind=d.kind)

        def on_status(st: Status, key: str) -> None:
            if outbox.get(st.robot) != st.outbox:
                outbox[st.robot] = st.outbox
                emit(outbox=[st.robot, st.outbox])

        bus.subscribe(k.all_robots("status"), Status, on_status)
        bus.subscribe(
            k.mission_state,
            MissionState,
            lambda m, key: emit(
                state={
                    "done": m.done,
                    "coverage": m.coverage,
                    "detections": m.detections,
                    "tasks_open": m.tasks_open,
                    "stamp_s": m.stamp_s,
                }
            ),
        )
        bus.subscribe(k.all_robots("detection"), Detection, on_det)
        bus.subscribe(k.all_robots("ack"), DetectionAck, lambda a, key: emit(ack=[a.robot, a.seq]))
        bus.subscribe(
            k.map_update,
            MapUpdate,
            lambda m, key: emit(map={"mines": len(m.mines), "coverage": m.coverage, "stamp_s": m.stamp_s}),
        )
        bus.subscribe(
            k.event,
            Event,
            lambda e, key: emit(event={"kind": e.kind, "text": e.text, "robot": e.robot})
            if e.source == "coordinator"
            else None,
        )
        bus.watch(k.alive_all, lambda key, up: emit(alive=key, up=up))

        def poll() -> None:
            # the tokens present, asked of the network every POLL_S: across this mesh a token has come back
            # after its router was restarted without the subscriber above hearing it (a late viewer asks so)
            while not stop.wait(POLL_S):
                try:
                    emit(present=sorted(bus.alive(k.alive_all)))
                except Exception as e:  # a query while the base router is down: asked again next time
                    emit(present_error=str(e)[:200])

        threading.Thread(target=poll, daemon=True).start()
        emit(ready=True)
        stop.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
