#!/usr/bin/env python3
"""A userspace netem: forwards Ethernet frames between two TAP devices with a delay and a loss rate.

impair.sh uses it when the kernel has no netem qdisc. It creates TAP devices A and B in its network namespace
(impair.sh runs it in the switch namespace and bridges A with the host's veth end, B with the radio bridge),
prints "ready" once both exist, then forwards frames both ways: each frame is dropped with probability
LOSS_PCT / 100, else written to the other side DELAY_MS after it was read (order kept per direction).
Standard library only. Runs until SIGTERM or SIGINT.

    wire.py TAP_A TAP_B DELAY_MS LOSS_PCT [SEED]
"""

from __future__ import annotations

import collections
import fcntl
import os
import random
import select
import signal
import struct
import sys
import time

TUNSETIFF = 0x400454CA
IFF_TAP = 0x0002
IFF_NO_PI = 0x1000
MAX_FRAME = 65536


def open_tap(name: str) -> int:
    """Create (or attach to) TAP device `name`; returns its file descriptor."""
    fd = os.open("/dev/net/tun", os.O_RDWR | os.O_NONBLOCK)
    fcntl.ioctl(fd, TUNSETIFF, struct.pack("16sH", name.encode(), IFF_TAP | IFF_NO_PI))
    return fd


def main(argv: list[str]) -> int:
    if len(argv) not in (4, 5):
        print(__doc__, file=sys.stderr)
        return 2
    name_a, name_b = argv[0], argv[1]
    delay_s = float(argv[2]) / 1000.0
    loss = float(argv[3]) / 100.0
    if delay_s < 0 or not 0.0 <= loss <= 1.0:
        print("wire: DELAY_MS must be >= 0 and LOSS_PCT in 0..100", file=sys.stderr)
        return 2
    rng = random.Random(int(argv[4]) if len(argv) == 5 else None)
    fds = {name_a: open_tap(name_a), name_b: open_tap(name_b)}
    other = {fds[name_a]: fds[name_b], fds[name_b]: fds[name_a]}
    queues: dict[int, collections.deque] = {fd: collections.deque() for fd in fds.values()}  # by destination
    running = [True]

    def stop(*_: object) -> None:
        running[0] = False

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    print("ready", flush=True)
    passed = dropped = 0
    poller = select.poll()
    for fd in fds.values():
        poller.register(fd, select.POLLIN)
    while running[0]:
        now = time.monotonic()
        due = [q[0][0] for q in queues.values() if q]
        timeout_ms = max(0.0, (min(due) - now) * 1000.0) if due else 200.0
        try:
            events = poller.poll(timeout_ms)
        except InterruptedError:
            continue
        now = time.monotonic()
        for fd, _ in events:
            while True:
                try:
                    frame = os.read(fd, MAX_FRAME)
                except BlockingIOError:
                    break
                except OSError:  # the device went away (namespace removed)
                    running[0] = False
                    break
                if rng.random() < loss:
                    dropped += 1
                    continue
                queues[other[fd]].append((now + delay_s, frame))
        for dest, q in queues.items():
            while q and q[0][0] <= now:
                _, frame = q.popleft()
                try:
                    os.write(dest, frame)
                    passed += 1
                except BlockingIOError:
                    dropped += 1  # the device's queue is full: as a full netem queue, the frame is lost
                except OSError:
                    running[0] = False
                    break
    print(f"stopped: {passed} frames passed, {dropped} dropped", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
