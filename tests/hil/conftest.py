"""Fixtures of the HIL tests: the real firmware ELF in simavr through firmware/hil/hil_harness.

The ELFs and the harness are built with `make -C firmware elf harness` when missing or older than their
sources; a missing toolchain or simavr fails the tests with the reason (they never skip).
"""

from __future__ import annotations

import json
import queue
import shutil
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
FIRMWARE = ROOT / "firmware"
BUILD = FIRMWARE / "build"
ELF = BUILD / "avr" / "robot.elf"
ELF_LEGACY = BUILD / "avr-legacy" / "robot-legacy.elf"
HARNESS = BUILD / "hil" / "hil_harness"
PARSE_CLI = BUILD / "parse_cli"  # the firmware's line parser as a stdin filter
TIMING_REPORT = BUILD / "hil-timing.json"
_built = False


def _stale(target: Path) -> bool:
    if not target.exists():
        return True
    newest = max(
        p.stat().st_mtime
        for p in [
            *FIRMWARE.glob("src/**/*"),
            *FIRMWARE.glob("hil/*"),
            *FIRMWARE.glob("test/*.cpp"),
            FIRMWARE / "Makefile",
        ]
    )
    return target.stat().st_mtime < newest


def ensure_built() -> None:
    """Build (or find up to date) both ELFs and the harness, or fail with what is missing."""
    global _built
    if _built:
        return
    if any(_stale(p) for p in (ELF, ELF_LEGACY, HARNESS, PARSE_CLI)):
        missing = [tool for tool in ("make", "avr-g++", "gcc") if shutil.which(tool) is None]
        if missing:
            pytest.fail(f"cannot build the firmware: {', '.join(missing)} not installed (run `make apt`)")
        r = subprocess.run(
            ["make", "-C", str(FIRMWARE), "elf", "harness", "build/parse_cli"],
            capture_output=True,
            text=True,
            timeout=600,
        )
        if r.returncode != 0:
            pytest.fail(
                "building the firmware or the simavr harness failed (are gcc-avr, avr-libc, arduino-core-avr,"
                f" simavr and libsimavr-dev installed? `make apt`):\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
            )
    for p in (ELF, ELF_LEGACY, HARNESS, PARSE_CLI):
        if not p.exists():
            pytest.fail(f"{p} is missing after the build")
    _built = True


class Harness:
    """One running hil_harness: its JSON lines on stdout, its commands on stdin."""

    def __init__(self, elf: Path, mode: str = "free", extra: list[str] | None = None):
        self.proc = subprocess.Popen(
            [str(HARNESS), "--elf", str(elf), "--mode", mode, "--state-period-s", "0.1", *(extra or [])],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            bufsize=1,
        )
        self.events: queue.Queue[dict[str, Any]] = queue.Queue()
        self.latest: dict[str, Any] = {}
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self.ready = self.wait_event(lambda e: e["event"] in ("ready", "error"), 10.0)
        if self.ready["event"] != "ready":
            raise RuntimeError(f"harness failed to start: {self.ready}")
        self.serial3: str = self.ready["serial3"]
        self.serial0: str = self.ready["serial0"]

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            try:
                event = json.loads(line)
            except json.JSONDecodeError:
                event = {"event": "unparsable", "line": line}
            if event.get("event") == "state":
                self.latest = event
            self.events.put(event)
        self.events.put({"event": "eof"})

    def send(self, **cmd: Any) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(json.dumps(cmd) + "\n")
        self.proc.stdin.flush()

    def wait_event(self, predicate: Callable[[dict[str, Any]], bool], timeout_s: float) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(
                    f"no matching harness event within {timeout_s} s; last state {self.latest}"
                )
            try:
                event = self.events.get(timeout=left)
            except queue.Empty:
                continue
            if event["event"] == "eof":
                raise RuntimeError(f"harness exited: {self.proc.stderr.read() if self.proc.stderr else ''}")
            if predicate(event):
                return event

    def command(self, timeout_s: float = 5.0, **cmd: Any) -> dict[str, Any]:
        """Send a command and wait for its ack (or raise on its error)."""
        self.send(**cmd)
        event = self.wait_event(lambda e: e["event"] in ("ack", "error"), timeout_s)
        if event["event"] == "error":
            raise RuntimeError(f"harness refused {cmd}: {event['message']}")
        return event

    def state(self, timeout_s: float = 5.0) -> dict[str, Any]:
        """A fresh state line (requested now)."""
        self.send(cmd="state")
        t_request = self.latest.get("t_s", 0.0)
        return self.wait_event(lambda e: e["event"] == "state" and e["t_s"] >= t_request, timeout_s)

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.send(cmd="quit")
                self.proc.wait(timeout=5)
            except (BrokenPipeError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait(timeout=5)


@pytest.fixture(scope="session")
def firmware_built() -> None:
    ensure_built()


@pytest.fixture
def make_harness(firmware_built) -> Iterator[Callable[..., Harness]]:
    """Start a harness: make_harness(legacy=False, mode="free", extra=[...]); all are closed at teardown."""
    started: list[Harness] = []

    def make(*, legacy: bool = False, mode: str = "free", extra: list[str] | None = None) -> Harness:
        h = Harness(ELF_LEGACY if legacy else ELF, mode=mode, extra=extra)
        started.append(h)
        return h

    yield make
    for h in started:
        h.close()


@pytest.fixture(scope="session")
def parse_cli(firmware_built) -> Path:
    return PARSE_CLI


@pytest.fixture
def timing_report_path() -> Path:
    return TIMING_REPORT


@pytest.fixture
def harness(firmware_built) -> Iterator[Harness]:
    h = Harness(ELF, mode="free")
    yield h
    h.close()


@pytest.fixture
def legacy_harness(firmware_built) -> Iterator[Harness]:
    h = Harness(ELF_LEGACY, mode="free")
    yield h
    h.close()
