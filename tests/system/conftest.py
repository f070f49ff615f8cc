"""System-test fixtures: field certificates, real `swarm router` processes with the field config, client sessions."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import zenoh

from services import certs
from services.up import free_port

REPO = Path(__file__).resolve().parents[2]
ROBOTS = ("r1", "r2")
CONNECT_TIMEOUT_MS = 3000  # a refused client gives up after this, so a refusal test is bounded


class RouterProcess:
    """`swarm router` as a child process (optionally inside a network namespace); it prints one JSON line."""

    def __init__(self, args: list[str], log_path: Path, *, netns: str | None = None, env: dict | None = None):
        prefix = ["ip", "netns", "exec", netns] if netns else []
        self.log_path = log_path
        self.log = open(log_path, "wb")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(
            [*prefix, sys.executable, "-m", "services.cli", "router", *args],
            stdout=subprocess.PIPE,
            stderr=self.log,
            stdin=subprocess.DEVNULL,
            cwd=REPO,
            env={**os.environ, **(env or {})},
        )
        self.info: dict = {}

    def wait_ready(self, timeout_s: float = 20.0) -> dict:
        done = threading.Event()

        def reader() -> None:
            assert self.proc.stdout is not None
            for raw in self.proc.stdout:
                line = raw.decode(errors="replace").strip()
                if line.startswith("{") and not self.info:
                    try:
                        self.info.update(json.loads(line))
                    except json.JSONDecodeError:
                        continue
                    done.set()
            done.set()

        threading.Thread(target=reader, daemon=True).start()
        if not done.wait(timeout_s) or not self.info:
            self.stop()
            raise RuntimeError(f"router did not start within {timeout_s} s: {self.logs()}")
        return self.info

    def kill9(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=5)

    def stop(self, timeout_s: float = 5.0) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.kill9()
        if not self.log.closed:
            self.log.close()

    def logs(self) -> str:
        if not self.log.closed:
            self.log.flush()
        return self.log_path.read_text(errors="replace")[-3000:]


@pytest.fixture(scope="session")
def field_certs(tmp_path_factory) -> dict:
    """`swarm certs` output for robots r1 and r2 (CA, per-role certificates, usrpwd, router and client configs)."""
    return certs.run(tmp_path_factory.mktemp("certs"), robots=ROBOTS)


@pytest.fixture(scope="session")
def field_router(field_certs: dict, tmp_path_factory) -> Iterator[str]:
    """A real router process with the generated field config (TLS, mTLS, usrpwd, ACL, 2 s lease)."""
    endpoint = f"tls/127.0.0.1:{free_port()}"
    r = RouterProcess(
        ["--zenoh-config", field_certs["router_config"], "--listen", endpoint],
        tmp_path_factory.mktemp("field-router") / "router.log",
    )
    r.wait_ready()
    yield endpoint
    r.stop()


def client_config(field_certs: dict, role: str, endpoint: str, **overrides: str) -> zenoh.Config:
    """The role's generated client config, pointed at `endpoint`, giving up after CONNECT_TIMEOUT_MS."""
    conf = zenoh.Config.from_file(field_certs["roles"][role]["config"])
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("connect/timeout_ms", str(CONNECT_TIMEOUT_MS))
    conf.insert_json5("connect/exit_on_failure", "true")
    for key, value in overrides.items():
        conf.insert_json5(key, value)
    return conf


@pytest.fixture
def open_client(field_certs: dict, field_router: str) -> Iterator[Callable[..., zenoh.Session]]:
    """open_client(role, **json5_overrides) -> a session of that role on the field router; closed at the end."""
    sessions: list[zenoh.Session] = []

    def opener(role: str, endpoint: str | None = None, **overrides: str) -> zenoh.Session:
        s = zenoh.open(client_config(field_certs, role, endpoint or field_router, **overrides))
        sessions.append(s)
        return s

    yield opener
    for s in sessions:
        if not s.is_closed():
            s.close()


class Inbox:
    """Samples received on a subscriber or liveliness subscriber, with waits that have a deadline."""

    def __init__(self) -> None:
        self.items: list[tuple[str, str, bytes]] = []
        self.cond = threading.Condition()

    def __call__(self, sample: zenoh.Sample) -> None:
        with self.cond:
            kind = "PUT" if sample.kind == zenoh.SampleKind.PUT else "DELETE"
            self.items.append((str(sample.key_expr), kind, sample.payload.to_bytes()))
            self.cond.notify_all()

    def wait_for(self, pred: Callable[[list], bool], timeout_s: float) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: pred(self.items), timeout=timeout_s)

    def key_list(self) -> list[str]:
        with self.cond:
            return [k for k, _, _ in self.items]


def wait_until(pred: Callable[[], bool], timeout_s: float, poll_s: float = 0.05) -> bool:
    """Poll `pred` until it holds or the deadline passes (for state without an event to wait on)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(poll_s)
    return pred()
