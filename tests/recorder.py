"""A test helper: every message of one type on a key, kept with its arrival time, and a bounded wait on them."""

from __future__ import annotations

import threading
import time

from shared.bus import Bus


class Recorder:
    """Every message of one type on a key, with its arrival time, and a wait on a condition over them."""

    def __init__(self, bus: Bus, key: str, cls):
        self.items: list[tuple[float, object]] = []
        self.cond = threading.Condition()
        bus.subscribe(key, cls, self._on)

    def _on(self, msg, key: str) -> None:
        with self.cond:
            self.items.append((time.monotonic(), msg))
            self.cond.notify_all()

    def wait(self, predicate, timeout_s: float, what: str):
        """The first (time, message) that satisfies predicate(message), waiting up to timeout_s."""
        with self.cond:
            found: list = []

            def check() -> bool:
                found[:] = [(t, m) for t, m in self.items if predicate(m)][:1]
                return bool(found)

            if not self.cond.wait_for(check, timeout=timeout_s):
                last = self.items[-1][1] if self.items else None
                raise AssertionError(f"{what}: not within {timeout_s} s; last: {last}")
            return found[0]
