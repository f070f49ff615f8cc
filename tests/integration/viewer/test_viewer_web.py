"""The viewer in web mode, loaded by headless Chromium: the page loads, shows the recording, reports no error,
and a screenshot is saved under artifacts/."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

from bench.viewer import synthetic_mission, synthetic_world
from shared.bus import Bus
from shared.messages import MapSnapshot
from shared.scenario import load_scenario

from .cdp import CHROMIUM, Browser
from .conftest import ARTIFACTS, REPO, _free_port, key_for

TICKS = 120
WIDTH, HEIGHT = 1600, 1000
LOAD_DEADLINE_S = 60.0
SETTLE_S = 3.0  # the page counts as settled when its picture stays the same this long


def _viewer_process(endpoint: str, fleet: str, web_port: int, tmp: Path, min_poses: int):
    ready, handled = tmp / "ready", tmp / "handled"
    code = (
        "import sys, threading, pathlib\n"
        "from services.viewer.service import run\n"
        "from shared.bus import ZenohOptions\n"
        "from shared.scenario import load_scenario\n"
        "def publish(path, text):\n"  # whole or not at all: a reader polling for the file never sees it empty
        "    tmp = pathlib.Path(path + '.tmp')\n"
        "    tmp.write_text(text)\n"
        "    tmp.replace(path)\n"
        "def on_ready(info):\n"
        f"    publish({str(ready)!r}, str(info))\n"
        "    def watch():\n"
        f"        if info.service.wait_handled({{'Pose': {min_poses}, 'MapSnapshot': 1}}, timeout_s=60):\n"
        f"            publish({str(handled)!r}, 'ok')\n"
        "    threading.Thread(target=watch, daemon=True).start()\n"
        f"sys.exit(run(ZenohOptions(connect=({endpoint!r},), fleet={fleet!r}), load_scenario(None),"
        f" mode='web:{web_port}', ready=on_ready))\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=REPO, stderr=subprocess.PIPE)
    return proc, ready, handled


def _wait_file(path: Path, proc: subprocess.Popen, timeout_s: float) -> str:
    deadline = time.monotonic() + timeout_s
    while not path.exists():
        assert proc.poll() is None, (
            f"the viewer exited: {proc.stderr.read().decode(errors='replace')[-2000:]}"
        )
        assert time.monotonic() < deadline, f"no {path.name} within {timeout_s} s"
        time.sleep(0.05)
    return path.read_text()


def test_web_viewer_loads_in_headless_chromium(viewer_router, viewer_opts, tmp_path):
    assert Path(CHROMIUM).exists(), "Debian's chromium is needed (scripts/apt-packages.txt)"
    sc = load_scenario(None)
    msgs = list(synthetic_mission(sc, TICKS, map_every=20))
    snap = [m for m in msgs if isinstance(m, MapSnapshot)][-1]
    web_port = _free_port()
    proc, ready, handled = _viewer_process(
        viewer_router, viewer_opts.fleet, web_port, tmp_path, TICKS * len(sc.robots)
    )
    browser = None
    try:
        with Bus(viewer_opts, name="test-pub") as pub:
            world = synthetic_world(sc)
            pub.queryable(pub.keys.sim_world, lambda k, p: world)
            pub.queryable(pub.keys.map_snapshot, lambda k, p: snap)
            url = _wait_file(ready, proc, 30)
            assert url.startswith(f"http://127.0.0.1:{web_port}/?url=rerun+http://127.0.0.1:")
            pub.wait_alive(pub.keys.alive("viewer"), timeout_s=10)
            for m in msgs:
                if not isinstance(m, MapSnapshot):
                    pub.put(key_for(pub, m), m)
            _wait_file(handled, proc, 60)
        browser = Browser(width=WIDTH, height=HEIGHT)
        browser.call("Page.navigate", url=url)
        deadline = time.monotonic() + LOAD_DEADLINE_S
        while not any("Wasm loaded" in t for t in browser.console_texts()):
            assert time.monotonic() < deadline, (
                f"the viewer's wasm did not load: {browser.console_texts()[-5:]}"
            )
            browser.pump(0.5)
        last, stable_since = browser.screenshot(), time.monotonic()
        while time.monotonic() - stable_since < SETTLE_S and time.monotonic() < deadline:
            browser.pump(1.0)
            shot = browser.screenshot()
            if shot != last:
                last, stable_since = shot, time.monotonic()
        ARTIFACTS.mkdir(exist_ok=True)
        (ARTIFACTS / "viewer-web.png").write_bytes(last)
        assert len(last) > 20_000, "the page looks empty"
        errors = browser.errors()
        assert not errors, "the page reported errors:\n" + "\n".join(errors)
    finally:
        if browser is not None:
            browser.close()
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
    assert proc.returncode == 0, err.decode(errors="replace")[-2000:]
