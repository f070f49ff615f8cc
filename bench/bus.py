"""Bench `bus`: codec rates of every message, and publish-to-callback latency through a real router.

The typed bus (encode, publish, decode and validate in the callback) is measured against raw zenoh bytes of the
same size in the same run, alternating blocks so both see the same machine state. Target: typed p50 within 1.5x
of raw p50.
"""

from __future__ import annotations

import random
import subprocess
import sys
import threading
import time

import numpy as np
import zenoh

from bench import machine, target
from bench._examples import typical
from shared.bus import Bus, ZenohOptions
from shared.messages import REGISTRY, Telemetry

CODEC_SECONDS = 0.15  # per message type
ROUNDS = 10
PER_ROUND = 200


def codec_rates() -> list[dict]:
    """Encode+decode round trips per second for each registered message, on a typical instance."""
    cases = []
    for kind, cls in sorted(REGISTRY.items()):
        msg = typical(cls)
        payload = msg.encode()
        n = 0
        t0 = time.perf_counter()
        while True:
            for _ in range(200):
                cls.decode(msg.encode())
            n += 200
            dt = time.perf_counter() - t0
            if dt > CODEC_SECONDS:
                break
        cases.append({"name": f"codec/{kind}", "metrics": {"roundtrips_per_s": n / dt, "bytes": len(payload)}})
    return cases


def _start_router() -> tuple[subprocess.Popen, str]:
    from services.up import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen([sys.executable, "-m", "services.cli", "router", "--listen", endpoint],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    assert proc.stdout is not None
    line = proc.stdout.readline()  # the router prints one JSON line when it listens
    if not line.startswith(b"{"):
        proc.kill()
        raise RuntimeError("router did not start")
    return proc, endpoint


def latency(endpoint: str) -> tuple[dict, dict]:
    """p50/p99 publish-to-callback latency, typed vs raw, one message in flight at a time."""
    opts = ZenohOptions(connect=(endpoint,), fleet="bench")
    typed_lat: list[float] = []
    raw_lat: list[float] = []
    got = threading.Event()
    sent_at = [0.0]
    with Bus(opts, name="bench-sub") as sub_bus, Bus(opts, name="bench-pub") as pub_bus:
        key_t = sub_bus.keys.robot("r1", "telemetry")
        key_r = "bench/raw"

        def on_typed(msg: Telemetry, key: str) -> None:
            typed_lat.append(time.perf_counter() - sent_at[0])
            got.set()

        def on_raw(sample: zenoh.Sample) -> None:
            sample.payload.to_bytes()
            raw_lat.append(time.perf_counter() - sent_at[0])
            got.set()

        sub_bus.subscribe(key_t, Telemetry, on_typed)
        raw_sub = sub_bus.session.declare_subscriber(key_r, on_raw)
        raw_pub = pub_bus.session.declare_publisher(key_r)
        tel = Telemetry(robot="r1", tick=1, stamp_s=0.1, wheel_l_radps=10.0, wheel_r_radps=10.5, enc_l=1000,
                        enc_r=1020, ranges_m=(1.0, 2.0, 0.0, 3.5), metal=False, battery_v=12.1)
        size = len(tel.encode())
        raw_payload = random.Random(1).randbytes(size)

        def one(kind: str) -> bool:
            got.clear()
            sent_at[0] = time.perf_counter()
            if kind == "typed":
                pub_bus.put(key_t, tel)
            else:
                raw_pub.put(raw_payload)
            return got.wait(2.0)

        # warm up until both paths deliver (subscriptions propagate through the router)
        deadline = time.monotonic() + 10.0
        while not (one("typed") and one("raw")):
            if time.monotonic() > deadline:
                raise RuntimeError("no delivery through the router within 10 s")
        typed_lat.clear()
        raw_lat.clear()
        for _ in range(ROUNDS):
            for kind in ("typed", "raw"):
                for _ in range(PER_ROUND):
                    one(kind)
        raw_sub.undeclare()
        raw_pub.undeclare()

    def stats(v: list[float]) -> dict:
        a = np.asarray(v) * 1e6
        return {"p50_us": float(np.percentile(a, 50)), "p99_us": float(np.percentile(a, 99)), "n": len(a),
                "payload_bytes": size}

    return stats(typed_lat), stats(raw_lat)


def run() -> dict:
    cases = codec_rates()
    proc, endpoint = _start_router()
    try:
        typed, raw = latency(endpoint)
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    ratio_p50 = typed["p50_us"] / raw["p50_us"]
    cases.append({"name": "latency/typed_bus", "metrics": typed})
    cases.append({"name": "latency/raw_zenoh", "metrics": raw})
    cases.append({"name": "latency/overhead", "metrics": {"p50_ratio": ratio_p50,
                                                          "p99_ratio": typed["p99_us"] / raw["p99_us"]}})
    return {
        "bench": "bus",
        "machine": machine(),
        "cases": cases,
        "targets": [target("typed_vs_raw_p50_ratio", ratio_p50, 1.5, "x", higher_is_better=False)],
    }
