"""A minimal Chrome DevTools Protocol client: headless Chromium loads a page, we collect its errors and
take screenshots. Every wait has a deadline."""

from __future__ import annotations

import base64
import json
import re
import shutil
import subprocess
import tempfile
import threading
import time
import urllib.request
from urllib.parse import urlparse

import websocket

CHROMIUM = "/usr/bin/chromium"
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",  # WebGL on the CPU, stated explicitly (the silent fallback is deprecated)
)
LOCAL_HOSTS = ("127.0.0.1", "localhost", "[::1]", "")
# Offline, the page's own calls to outside services (fonts, telemetry, version check) fail: not our error.
OFFLINE_FETCH = re.compile(r"^TypeError: Failed to fetch")


class Browser:
    """Headless Chromium with one page under DevTools control."""

    def __init__(self, *, width: int, height: int, start_timeout_s: float = 30.0):
        self.profile = tempfile.mkdtemp(prefix="chromium-profile-")
        self.proc = subprocess.Popen(
            [
                CHROMIUM,
                *FLAGS,
                f"--user-data-dir={self.profile}",
                "--remote-debugging-port=0",
                f"--window-size={width},{height}",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        found: dict[str, str] = {}
        got = threading.Event()

        def read_stderr() -> None:
            assert self.proc.stderr is not None
            for line in self.proc.stderr:
                m = re.search(r"DevTools listening on (ws://\S+)", line)
                if m and not got.is_set():
                    found["ws"] = m.group(1)
                    got.set()
            got.set()

        threading.Thread(target=read_stderr, daemon=True).start()
        if not got.wait(start_timeout_s) or "ws" not in found:
            self.close()
            raise RuntimeError("chromium did not start its DevTools endpoint")
        port = urlparse(found["ws"]).port
        deadline = time.monotonic() + start_timeout_s
        page = None
        while page is None:
            targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5))
            page = next((t for t in targets if t.get("type") == "page"), None)
            if page is None and time.monotonic() > deadline:
                raise RuntimeError("chromium has no page target")
        self.ws = websocket.create_connection(page["webSocketDebuggerUrl"], timeout=30)
        self._id = 0
        self.events: list[dict] = []
        for method in ("Runtime.enable", "Log.enable", "Page.enable"):
            self.call(method)
        self.call(
            "Emulation.setDeviceMetricsOverride",
            width=width,
            height=height,
            deviceScaleFactor=1,
            mobile=False,
        )

    def call(self, method: str, **params) -> dict:
        self._id += 1
        self.ws.settimeout(30)
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)

    def pump(self, duration_s: float) -> None:
        """Collect page events for `duration_s` seconds."""
        end = time.monotonic() + duration_s
        while (left := end - time.monotonic()) > 0:
            self.ws.settimeout(max(0.01, left))
            try:
                self.events.append(json.loads(self.ws.recv()))
            except websocket.WebSocketTimeoutException:
                break

    def console_texts(self) -> list[str]:
        out = []
        for e in self.events:
            if e.get("method") == "Runtime.consoleAPICalled":
                out.append(
                    " ".join(str(a.get("value") or a.get("description") or "") for a in e["params"]["args"])
                )
        return out

    def errors(self) -> list[str]:
        """What the page reported as errors, less the failed calls to outside hosts (there is no internet)."""
        out = []
        for e in self.events:
            method, p = e.get("method"), e.get("params", {})
            if method == "Runtime.exceptionThrown":
                d = p.get("exceptionDetails", {})
                out.append(f"exception: {d.get('text')} {d.get('exception', {}).get('description', '')}")
            elif method == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                text = " ".join(str(a.get("value") or a.get("description") or "") for a in p.get("args", []))
                if not OFFLINE_FETCH.match(text):
                    out.append(f"console.{p['type']}: {text[:500]}")
            elif method == "Log.entryAdded" and p["entry"].get("level") == "error":
                entry = p["entry"]
                host = urlparse(entry.get("url", "")).hostname or ""
                if entry.get("source") == "network" and host not in LOCAL_HOSTS:
                    continue
                out.append(f"log: {entry.get('text')} ({entry.get('url')})")
        return out

    def screenshot(self) -> bytes:
        return base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])

    def close(self) -> None:
        try:
            if getattr(self, "ws", None) is not None:
                self.ws.close()
        finally:
            if self.proc.poll() is None:
                self.proc.terminate()
                try:
                    self.proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait()
            shutil.rmtree(self.profile, ignore_errors=True)
