"""A zenoh client run inside a network namespace by the system tests (`ip netns exec NS python netns_probe.py`).

    netns_probe.py CONFIG ENDPOINT ACTION KEY [PERIOD_S]
ACTION: sub (print each sample), watch (print each liveliness change), token (declare a token),
pub (put {"n": counter, "sent": CLOCK_MONOTONIC} on KEY every PERIOD_S). Prints one JSON line per event, each with "t" (CLOCK_MONOTONIC,
shared by every namespace, so the test can time events against its own clock); {"ready": true} first. Runs
until its stdin closes or it gets SIGTERM.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time

import zenoh


def emit(**fields) -> None:
    print(json.dumps({"t": time.monotonic(), **fields}), flush=True)


def main(argv: list[str]) -> int:
    config, endpoint, action, key = argv[:4]
    period_s = float(argv[4]) if len(argv) > 4 else 0.1
    conf = zenoh.Config.from_file(config)
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()

    def kind(s: zenoh.Sample) -> str:
        return "PUT" if s.kind == zenoh.SampleKind.PUT else "DELETE"

    with zenoh.open(conf) as session:
        keep = []
        if action == "sub":
            keep.append(
                session.declare_subscriber(
                    key, lambda s: emit(key=str(s.key_expr), kind=kind(s), payload=s.payload.to_string())
                )
            )
        elif action == "watch":
            keep.append(
                session.liveliness().declare_subscriber(
                    key, lambda s: emit(key=str(s.key_expr), kind=kind(s)), history=True
                )
            )
        elif action == "token":
            keep.append(session.liveliness().declare_token(key))
        elif action != "pub":
            raise SystemExit(f"unknown action {action!r}: expected sub, watch, token or pub")
        emit(ready=True, zid=str(session.zid()))
        n = 0
        while not stop.is_set():
            if action == "pub":
                session.put(key, json.dumps({"n": n, "sent": time.monotonic()}))
                n += 1
            stop.wait(period_s)
        for k in keep:
            k.undeclare()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
