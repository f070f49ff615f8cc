"""Whole sweep missions across the netns hosts with the field config, and the faults of issue 9.

Every service runs in its host's namespace with its own role's certificate and credentials (so the access
control is exercised by the real services), the simulator in lockstep on the simulator host. "Nothing lost,
nothing doubled" is checked three ways: every detection seen on the bus was acknowledged, every agent's outbox
is empty at the end, and the coordinator's count of fused (robot, seq) equals the number of distinct
detections seen.
"""

from __future__ import annotations

import json
import os
import shutil
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.system.fault_runs import (
    ACK_SETTLE_S,
    COMPLETE_COVERAGE,
    FAULTS,
    PLACEMENT,
    SCENARIO,
    figure,
    one_run,
    partition_policy,
    summary,
)
from tests.system.netns_harness import NETNS, FieldMission, Topology, sh

# In `make test`: the 30 s partition, each router killed in turn, and the seeded fault runs (which include
# clean missions, 10 % and 30 % loss and coordinator kills). The single-fault missions those runs already cover
# carry the `faults` marker and are run by `make test-faults` (the whole system suite), to keep `make test`
# within its 30 minutes on the 2-core machine.
pytestmark = [pytest.mark.timeout(400)]
MISSION_S = float(os.environ.get("SWARM_SYSTEM_MISSION_S", "150"))  # a loaded 2-core CI machine is slow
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
    assert state["coverage"] >= COMPLETE_COVERAGE, f"the mission ended at coverage {state['coverage']:.3f}"
    m.wait_acked(ACK_SETTLE_S)
    seen, acked = m.detections_seen(), m.acks_seen()
    assert seen, "the sweep detected nothing: the scenario has mines under the lanes"
    assert seen <= acked, f"detections never acknowledged: {sorted(seen - acked)}"
    assert m.outbox_pending() == dict.fromkeys(PLACEMENT, 0)
    fused = m.last_state()["detections"]
    assert fused == len(seen), f"fused {fused} of {len(seen)} distinct detections"


@pytest.mark.faults
def test_sweep_across_hosts_with_the_field_config(mission: FieldMission) -> None:
    mission.start()
    state = mission.wait_done(MISSION_S)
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
    events = mission.watch.events
    during = [e for e in events if "detection" in e and cut_at < e["t"] < healed_at]
    assert not during, "the watcher is on the base station: it cannot have seen detections during the cut"
    # the policy: a robot's work goes back to the pool only once its lease has expired (robot_lost), and a robot
    # back with its package untaken goes on with the same task; what it swept meanwhile comes as a track
    policy = partition_policy(mission, cut_at, healed_at)
    print(f"\npartition policy: {policy}")
    assert policy["lost"], "the coordinator never noticed the partition"
    assert not policy["early"], f"work handed out before a lease expired: {policy['early']}"
    assert policy["tracks"], "no robot handed over the ground it swept during the partition"


@pytest.mark.faults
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
    restarted at once (as systemd's Restart=always would); every client reconnects and the mission completes.

    The field is twice as wide as the other runs': the four kills and their reconnections take 20-30 s of wall
    time, and the 0.7 m field's mission once ended (18 s of wall time) before the sim's router was killed. The
    simulator stops when the mission is done, so its token never came back and the test failed on that."""
    Path(mission.scenario).write_text(SCENARIO.replace("width = 0.7", "width = 1.4"))
    mission.start()
    assert mission.watch is not None
    assert mission.watch.wait(lambda e: e.get("state", {}).get("coverage", 0.0) > 0.1, MISSION_S)
    for host in ("rob1", "rob2", "sim", "base"):
        with mission.watch.cond:
            ended = any(e.get("state", {}).get("done", False) for e in mission.watch.events)
        assert not ended, f"the mission ended before {host}'s router was killed: nothing left to reconnect to"
        mission.topo.routers[host].kill9()
        restarted_at = time.monotonic()
        mission.topo.start_router(host)
        # the clients of that router are back: their tokens reappear at the watcher (itself a client of base)
        if host == "sim":
            back = ["swarm/alive/sim"]
        else:
            back = [f"swarm/alive/robot/{r}" for r, h in PLACEMENT.items() if host in (h, "base")]
        # (heard as a liveliness change, or found by the watcher's query of the tokens present: a CI run's token
        # came back without the watcher's subscriber hearing it)
        for key in back:
            seen = mission.watch.wait(
                lambda e, k=key: (e.get("alive") == k and e["up"]) or k in e.get("present", ()), 30.0,
                after=restarted_at,
            )
            assert seen, f"{key} did not come back after {host}'s router was killed"
    state = mission.wait_done(MISSION_S)
    _nothing_lost_or_doubled(mission, state)


@pytest.mark.faults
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


FAULT_RUNS = int(os.environ.get("SWARM_FAULT_RUNS", "20"))


@pytest.mark.timeout(90 * FAULT_RUNS)
def test_seeded_fault_runs_all_complete_with_every_detection_delivered_once(tmp_path: Path) -> None:
    """The README's figure: FAULT_RUNS missions across the hosts, seed k and fault k % 7 (none, a 10 s partition
    of the base station, a robot host cut for 10 s, 10 % and 30 % loss with 50 ms on the base station's link, a
    router killed, the coordinator killed), each completing with nothing lost or doubled; the mission and wall
    times per fault against the clean runs are printed (the loss runs' "mission time against the clean run")."""
    runs = []
    for k in range(FAULT_RUNS):
        work = tmp_path / f"run-{k}"
        work.mkdir()
        r = one_run(k, work, mission_s=MISSION_S)
        print(json.dumps(r), flush=True)
        runs.append(r)
    (tmp_path / "fault-runs.json").write_text(json.dumps(runs, indent=1))
    figure(runs, tmp_path / "fault-runs.png")
    kinds = {f: sum(1 for r in runs if r["fault"] == f) for f in FAULTS}
    done = [r for r in runs if r["completed"] and r.get("coverage", 0.0) >= COMPLETE_COVERAGE]
    clean = [r for r in done if r["nothing_lost"]]
    print(f"\n{len(runs)} fault runs {kinds}: {len(done)} completed, {len(clean)} with every detection delivered "
          f"once ({sum(r['seen'] for r in runs)} detections); figure in {tmp_path}")
    print(json.dumps(summary(runs), indent=1))
    bad = [r for r in runs if r not in clean]
    assert not bad, f"{len(bad)} of {len(runs)} fault runs lost something or did not complete: {bad[:3]}"
    # the partition policy: no robot's work handed to another before its lease expired
    early = [(r["run"], r["early"]) for r in runs if r.get("early")]
    assert not early, f"work handed out before a lost robot's lease expired: {early}"
