"""The embedded Zenoh router: zenoh's own runtime opened in router mode, so no separate binary is needed."""

from __future__ import annotations

import json
import logging
import signal
import sys
import threading

import zenoh

from shared.bus import ZenohOptions

log = logging.getLogger("swarm.router")
DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


def router_config(options: ZenohOptions) -> zenoh.Config:
    """Router mode, multicast scouting off, listening on --listen (default tcp/127.0.0.1:7447)."""
    listen = options.listen or (() if options.config_file else (DEFAULT_LISTEN,))
    opts = ZenohOptions(
        connect=options.connect,
        listen=tuple(listen),
        mode=options.mode or "router",
        config_file=options.config_file,
        cfg=options.cfg,
        fleet=options.fleet,
        multicast_scouting=options.multicast_scouting,
    )
    return opts.to_config(default_mode="router", default_connect=())


def run(options: ZenohOptions, *, stop: threading.Event | None = None) -> int:
    """Run the router until SIGINT/SIGTERM (or `stop` is set). Prints one JSON line when it is listening."""
    stop = stop or threading.Event()
    conf = router_config(options)
    with zenoh.open(conf) as session:
        endpoints = json.loads(conf.get_json("listen/endpoints") or "[]")
        print(json.dumps({"router": str(session.zid()), "listen": endpoints, "fleet": options.fleet}), flush=True)
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, lambda *_: stop.set())
        stop.wait()
    log.info("router stopped")
    sys.stdout.flush()
    return 0
