"""Whole sweep missions across the netns hosts with the field config, and the faults of issue 9.

Every service runs in its host's namespace with its own role's certificate and credentials (so the access
control is exercised by the real services), the simulator in lockstep on the simulator host. "Nothing lost,
nothing doubled" is checked three ways: every detection seen on the bus was acknowledged, every agent's outbox
is empty at the end, and the coordinator's count of fused (robot, seq) equals the number of distinct
detections seen.
"""

from __future__ import annotations

import os
import shutil
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.system.netns_harness import NETNS, FieldMission, Topology, sh

# Not part of `make test` yet: these missions across hosts under faults do not pass reliably (the coordinator may
# end a mission while a partitioned robot still holds detections; agents can livelock in this small field).
# `make test-faults` runs them; they fail honestly instead of being marked expected-to-fail.
pytestmark = [pytest.mark.timeout(400), pytest.mark.faults]
MISSION_S = float(os.environ.get("SWARM_SYSTEM_MISSION_S", "150"))  # a loaded 2-core CI machine is slow
PLACEMENT = {"r1": "rob1", "r2": "rob2"}
SCENARIO = """
name = "field-sweep"
[field]
width = 0.6
height = 0.4
[[mines]]
x = 0.2
y = 0.15
[[mines]]
x = 0.45
y = 0.3
[[robots]]
id = "r1"
start = [0.05, 0.05, 0.0]
[[robots]]
id = "r2"
start = [0.05, 0.35, 0.0]
[mission]
kind = "sweep"
planner = "astar"
"""


@pytest.fixture
def mission(tmp_path: Path) -> Iterator[FieldMission]:
    for tool in ("ip", "bridge", "tc"):
        assert shutil.which(tool), f"{tool} (iproute2) is needed by the netns topology"
    scenario = tmp_path / "field-sweep.toml"
    scenario.write_text(SCENARIO)
    topo = Topology(f"m{uuid.uuid4().hex[:6]}", tmp_path)
    m = FieldMission(topo, str(scenario), PLACEMENT)
    try:
        topo.create()
        yield m
    finally:
        m.stop()
        topo.close()


def _nothing_lost_or_doubled(m: FieldMission, state: dict) -> None:
    seen, acked = m.detections_seen(), m.acks_seen()
    assert seen, "the sweep detected nothing: the scenario has mines under the lanes"
    assert seen <= acked, f"detections never acknowledged: {sorted(seen - acked)}"
    assert m.outbox_pending() == dict.fromkeys(PLACEMENT, 0)
    assert state["detections"] == len(seen), f"fused {state['detections']} of {len(seen)} distinct detections"


def test_sweep_across_hosts_with_the_field_config(mission: FieldMission) -> None:
    mission.start()
    state = mission.wait_done(MISSION_S)
    # coverage is the coordinator's own business (its mission tests); here: done, and nothing lost or doubled
    assert state["coverage"] > 0.0
    _nothing_lost_or_doubled(mission, state)


def test_partition_of_the_base_station_mid_sweep(mission: FieldMission) -> None:
    """The base station (coordinator) is cut from the field for PARTITION_S once sweeping is under way. The
    simulated robots' world stays reachable from the robot hosts (the routers mesh around the base station), so
    the agents keep sweeping their assigned lanes, keep their detections in their outboxes, and deliver them
    after the heal; the mission completes with nothing lost or doubled."""
    partition_s = float(os.environ.get("SWARM_SYSTEM_PARTITION_S", "30"))
    mission.start()
    assert mission.watch is not None
    under_way = mission.watch.wait(lambda e: e.get("state", {}).get("coverage", 0.0) > 0.2, MISSION_S)
    assert under_way, "the sweep never got under way"
    cut_at = mission.topo.cut("base")
    time.sleep(partition_s)  # the partition lasts partition_s by definition: no event ends it
    healed_at = mission.topo.heal("base")
    state = mission.wait_done(MISSION_S)
    _nothing_lost_or_doubled(mission, state)
    during = [e for e in mission.watch.events if "detection" in e and cut_at < e["t"] < healed_at]
    assert not during, "the watcher is on the base station: it cannot have seen detections during the cut"


@pytest.mark.parametrize("loss_pct", [10, 30])
def test_loss_and_delay_on_the_base_station_link(mission: FieldMission, loss_pct: int) -> None:
    """50 ms each way and 10 % / 30 % loss on the radio link between the base station and the field, for the
    whole mission (the robots' own control loop stays off it, as a real robot's serial link would)."""
    mission.topo.start_router("base")
    res = sh(NETNS / "impair.sh", mission.topo.prefix, "base", "50", str(loss_pct), "7", check=False)
    assert res.returncode == 0, res.stderr
    mission.start()
    state = mission.wait_done(MISSION_S)
    _nothing_lost_or_doubled(mission, state)


def test_kill_9_each_router_in_turn(mission: FieldMission) -> None:
    """kill -9 the robot hosts' routers, the simulator's and the base station's, one after the other, each
    restarted at once (as systemd's Restart=always would); every client reconnects and the mission completes."""
    mission.start()
    assert mission.watch is not None
    assert mission.watch.wait(lambda e: e.get("state", {}).get("coverage", 0.0) > 0.1, MISSION_S)
    for host in ("rob1", "rob2", "sim", "base"):
        mission.topo.routers[host].kill9()
        restarted_at = time.monotonic()
        mission.topo.start_router(host)
        # the clients of that router are back: their tokens reappear at the watcher (itself a client of base)
        if host == "sim":
            back = ["swarm/alive/sim"]
        else:
            back = [f"swarm/alive/robot/{r}" for r, h in PLACEMENT.items() if host in (h, "base")]
        for key in back:
            seen = mission.watch.wait(
                lambda e, k=key: e.get("alive") == k and e["up"], 30.0, after=restarted_at
            )
            assert seen, f"{key} did not come back after {host}'s router was killed"
    state = mission.wait_done(MISSION_S)
    _nothing_lost_or_doubled(mission, state)


def test_coordinator_kill_9_and_restart_across_hosts(mission: FieldMission) -> None:
    """kill -9 the coordinator mid-sweep and start it again on the base station: its state comes back from its
    database, the agents (on other hosts) go on, and the mission completes with nothing lost or doubled."""
    mission.start()
    assert mission.watch is not None
    assert mission.watch.wait(lambda e: e.get("state", {}).get("coverage", 0.0) > 0.2, MISSION_S)
    coord = mission.services["coordinator"]
    coord.kill9()
    mission.services["coordinator"] = coord.restart()
    state = mission.wait_done(MISSION_S)
    _nothing_lost_or_doubled(mission, state)
