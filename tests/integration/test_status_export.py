"""`swarm status` and `swarm export --geojson` against a running coordinator on a real router."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from pathlib import Path

from shared.messages import MissionState
from tests.conftest import REPO
from tests.integration.test_mission import navigate_scenario


def test_status_and_geojson_export_of_a_finished_mission(services, bus, zopts, tmp_path):
    path = navigate_scenario(tmp_path)
    services("coordinator", "coordinator", "--scenario", path)
    services("sim", "sim", "--scenario", path)
    for rid in ("r1", "r2", "r3"):
        services(f"agent-{rid}", "agent", "--robot", rid, "--scenario", path)
    done = threading.Event()
    bus.subscribe(bus.keys.mission_state, MissionState, lambda m, k: m.done and done.set())
    assert done.wait(120), "mission not done within 120 s"
    zargs = zopts.as_args()
    out = subprocess.run([sys.executable, "-m", "services.cli", "status", "--json", *zargs], cwd=REPO,
                         capture_output=True, timeout=60)
    assert out.returncode == 0, out.stderr.decode()[-2000:]
    doc = json.loads(out.stdout)
    assert doc["done"] is True and doc["goals_reached"] == 3 and sorted(doc["robots"]) == ["r1", "r2", "r3"]
    assert 0.0 < doc["coverage"] <= 1.0
    target = tmp_path / "map.geojson"
    scn = tmp_path / "geo.toml"
    scn.write_text(Path(path).read_text().replace("width = 1.8", "width = 1.8\ngeo_origin = [45.0, 7.0]"))
    out = subprocess.run([sys.executable, "-m", "services.cli", "export", "--geojson", str(target), "--scenario",
                          str(scn), *zargs], cwd=REPO, capture_output=True, timeout=60)
    assert out.returncode == 0, out.stderr.decode()[-2000:]
    gj = json.loads(target.read_text())
    assert gj["type"] == "FeatureCollection"
    swept = [f for f in gj["features"] if f["properties"]["kind"] == "swept"]
    assert len(swept) == 1 and swept[0]["geometry"]["coordinates"], "the swept area is exported"
    lon, lat = swept[0]["geometry"]["coordinates"][0][0][0]
    assert 6.99 < lon < 7.01 and 44.99 < lat < 45.01  # a field of 1.8 m around the geographic origin


def test_status_without_a_coordinator_says_so(zopts):
    out = subprocess.run([sys.executable, "-m", "services.cli", "status", "--timeout", "1", *zopts.as_args()],
                         cwd=REPO, capture_output=True, timeout=60)
    assert out.returncode == 1
    assert b"no coordinator answered" in out.stderr
