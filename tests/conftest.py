"""Fixtures shared by every test: a real Zenoh router process per session, a fleet name per test."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from services.up import free_port
from shared.bus import Bus, ZenohOptions

REPO = Path(__file__).resolve().parents[1]


class ServiceProcess:
    """A `swarm` service as a child process, its stderr kept in a log file for failure messages."""

    def __init__(self, args: list[str], log_path: Path, *, env: dict | None = None):
        self.args = args
        self.log_path = log_path
        self.log = open(log_path, "wb")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "services.cli", *args], stdout=subprocess.PIPE, stderr=self.log,
            stdin=subprocess.DEVNULL, cwd=REPO, env={**os.environ, **(env or {})},
        )

    def stop(self, timeout_s: float = 10.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self.log.close()
        return self.proc.returncode

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait(timeout=5)

    def logs(self) -> str:
        self.log.flush()
        return self.log_path.read_text(errors="replace")[-4000:]


def wait_json_line(proc: subprocess.Popen, timeout_s: float) -> dict:
    """Read stdout until a JSON line arrives, with a deadline."""
    out: dict = {}
    done = threading.Event()

    def reader() -> None:
        assert proc.stdout is not None
        for raw in proc.stdout:
            line = raw.decode(errors="replace").strip()
            if line.startswith("{"):
                try:
                    out.update(json.loads(line))
                except json.JSONDecodeError:
                    continue
                done.set()
                break
        done.set()

    threading.Thread(target=reader, daemon=True).start()
    if not done.wait(timeout_s) or not out:
        raise TimeoutError(f"no JSON line from {proc.args} within {timeout_s} s")
    return out


@pytest.fixture(scope="session")
def router_endpoint(tmp_path_factory) -> Iterator[str]:
    """A real router process (the embedded one, `swarm router`) on a free localhost port."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    log = tmp_path_factory.mktemp("router") / "router.log"
    svc = ServiceProcess(["router", "--listen", endpoint], log)
    try:
        wait_json_line(svc.proc, 30.0)
    except TimeoutError:
        svc.stop()
        raise RuntimeError(f"router did not start: {svc.logs()}") from None
    yield endpoint
    svc.stop()


@pytest.fixture
def fleet() -> str:
    """A fleet name of its own per test, so tests sharing the router never see each other's keys."""
    return f"t{uuid.uuid4().hex[:10]}"


@pytest.fixture
def zopts(router_endpoint: str, fleet: str) -> ZenohOptions:
    return ZenohOptions(connect=(router_endpoint,), fleet=fleet)


@pytest.fixture
def bus(zopts: ZenohOptions) -> Iterator[Bus]:
    with Bus(zopts, name="test") as b:
        yield b


@pytest.fixture
def services(tmp_path: Path, zopts: ZenohOptions):
    """Start `swarm` services as processes connected to the test router; all stopped at the end."""
    started: list[ServiceProcess] = []

    def start(name: str, *args: str, env: dict | None = None) -> ServiceProcess:
        svc = ServiceProcess([*args, *zopts.as_args()], tmp_path / f"{name}-{len(started)}.log", env=env)
        started.append(svc)
        return svc

    yield start
    for s in reversed(started):
        s.stop()
