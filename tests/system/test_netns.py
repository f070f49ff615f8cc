"""The multi-host topology of deploy/netns (network namespaces, veth pairs, a bridge), with the field config.

A base station (router; coordinator and viewer roles), two robot hosts (a router and a robot each) and a
simulator host, each a namespace with its own router process, meshed through the routers over TLS. Clients
are probes (tests/system/netns_probe.py) run inside the namespaces. Every test builds its topology under a
prefix of its own and removes it, whatever happens.
"""

from __future__ import annotations

import json
import shutil
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.system.netns_harness import ADDR, NETNS, Probe, Topology, sh

pytestmark = pytest.mark.timeout(120)
NOTICE_S = 3.0  # issue 9: a lost robot is noticed within 3 s
F = "swarm"


@pytest.fixture
def topology(tmp_path: Path) -> Iterator[Topology]:
    for tool in ("ip", "bridge", "tc"):
        assert shutil.which(tool), f"{tool} (iproute2) is needed by the netns topology"
    topo = Topology(f"s{uuid.uuid4().hex[:6]}", tmp_path)
    try:
        topo.create()
        yield topo
    finally:
        topo.close()
        left = sh("ip", "netns", "list").stdout
        assert topo.prefix not in left, f"namespaces left behind: {left}"


def test_scripts_are_idempotent_and_validate(tmp_path: Path) -> None:
    prefix = f"s{uuid.uuid4().hex[:6]}"
    try:
        for _ in range(2):  # re-running create rebuilds it
            out = sh(NETNS / "create.sh", prefix).stdout.split("\n")
            assert [line.split()[0] for line in out if line] == ["base", "rob1", "rob2", "sim"]
        ports = sh("bridge", "-n", f"{prefix}-sw", "link", "show").stdout
        assert all(f"h-{h}" in ports for h in ADDR)
        addrs = sh(NETNS / "run.sh", prefix, "rob2", "ip", "-br", "addr").stdout
        assert f"{ADDR['rob2']}/24" in addrs
        assert sh(NETNS / "cut.sh", prefix, "nohost", check=False).returncode == 2
        assert sh(NETNS / "create.sh", "Bad_Prefix", check=False).returncode == 2
        sh(NETNS / "cut.sh", prefix, "rob1")
        assert "state disabled" in sh("bridge", "-n", f"{prefix}-sw", "link", "show", "dev", "h-rob1").stdout
        sh(NETNS / "heal.sh", prefix, "rob1")
        assert (
            "state forwarding" in sh("bridge", "-n", f"{prefix}-sw", "link", "show", "dev", "h-rob1").stdout
        )
    finally:
        sh(NETNS / "remove.sh", prefix)
    assert prefix not in sh("ip", "netns", "list").stdout
    assert sh(NETNS / "remove.sh", prefix).returncode == 0, "removing twice is fine"


def test_messages_cross_hosts_and_survive_a_cut(topology: Topology) -> None:
    t0 = time.monotonic()
    for host in ("base", "rob1", "rob2", "sim"):
        topology.start_router(host)
    at_coord = topology.probe("base", "coordinator", "sub", f"{F}/robot/*/status")
    at_r1 = topology.probe("rob1", "robot-r1", "sub", f"{F}/robot/r1/task")
    topology.probe("base", "coordinator", "pub", f"{F}/robot/r1/task")
    topology.probe("rob1", "robot-r1", "pub", f"{F}/robot/r1/status")
    topology.probe("rob2", "robot-r2", "pub", f"{F}/robot/r2/status")
    assert at_r1.wait(lambda e: e.get("key") == f"{F}/robot/r1/task", 15.0), "base -> rob1"
    assert at_coord.wait(lambda e: e.get("key") == f"{F}/robot/r1/status", 15.0), "rob1 -> base"
    assert at_coord.wait(lambda e: e.get("key") == f"{F}/robot/r2/status", 15.0), "rob2 -> base"

    cut_at = topology.cut("rob1")
    settle = cut_at + 0.5  # what was in flight when the link was cut
    time.sleep(2.0)  # the cut lasts 2 s: nothing from rob1 may arrive after the in-flight messages
    assert at_coord.wait(lambda e: e.get("key") == f"{F}/robot/r1/status", 0.0, after=settle) is None
    assert at_coord.wait(lambda e: e.get("key") == f"{F}/robot/r2/status", 2.0, after=settle), (
        "rob2 unaffected"
    )

    healed_at = topology.heal("rob1")
    assert at_coord.wait(lambda e: e.get("key") == f"{F}/robot/r1/status", 15.0, after=healed_at), "rob1 back"
    assert at_r1.wait(lambda e: e.get("key") == f"{F}/robot/r1/task", 15.0, after=healed_at), (
        "base -> rob1 back"
    )
    assert time.monotonic() - t0 < 60.0


def test_a_cut_robot_host_is_noticed_within_3_s(topology: Topology) -> None:
    """The field lease (2 s, keep-alive every 0.5 s): the coordinator's liveliness subscriber gets a DELETE
    for a robot whose host was cut within 3 s, and a PUT again after the heal."""
    for host in ("base", "rob1", "rob2"):
        topology.start_router(host)
    watch = topology.probe("base", "coordinator", "watch", f"{F}/alive/robot/*")
    topology.probe("rob1", "robot-r1", "token", f"{F}/alive/robot/r1")
    topology.probe("rob2", "robot-r2", "token", f"{F}/alive/robot/r2")
    for rid in ("r1", "r2"):
        assert watch.wait(
            lambda e, k=f"{F}/alive/robot/{rid}": e.get("key") == k and e["kind"] == "PUT", 15.0
        )
    noticed, rejoined = [], []
    for attempt in range(2):
        cut_at = topology.cut("rob1")
        gone = watch.wait(
            lambda e: e.get("key") == f"{F}/alive/robot/r1" and e["kind"] == "DELETE",
            NOTICE_S + 2.0,
            after=cut_at,
        )
        assert gone is not None, f"attempt {attempt}: the cut was not noticed within {NOTICE_S + 2.0} s"
        noticed.append(gone["t"] - cut_at)
        healed_at = topology.heal("rob1")
        back = watch.wait(
            lambda e: e.get("key") == f"{F}/alive/robot/r1" and e["kind"] == "PUT", 15.0, after=healed_at
        )
        assert back is not None, f"attempt {attempt}: r1 did not come back after the heal"
        rejoined.append(back["t"] - healed_at)
    assert watch.wait(lambda e: e.get("key") == f"{F}/alive/robot/r2" and e["kind"] == "DELETE", 0.0) is None
    print(
        f"cut noticed after {', '.join(f'{s:.2f}' for s in noticed)} s; "
        f"back after the heal in {', '.join(f'{s:.2f}' for s in rejoined)} s"
    )
    assert max(noticed) < NOTICE_S, f"noticed after {noticed} s (must be < {NOTICE_S} s)"


def _latencies(probe: Probe, key: str, after: float) -> list[float]:
    with probe.cond:
        return [
            e["t"] - json.loads(e["payload"])["sent"]
            for e in probe.events
            if e.get("key") == key and e["t"] > after
        ]


# 30 % loss fails about one run in four on a loaded 2-core machine (a message does not cross within the wait):
# it runs with the fault missions (`make test-faults`) until the link handling is made to pass it reliably
@pytest.mark.parametrize("loss_pct", [10, pytest.param(30, marks=pytest.mark.faults)])
def test_delay_and_loss_on_a_robot_link(topology: Topology, loss_pct: int) -> None:
    """impair.sh: 50 ms each way and 10 % / 30 % loss on rob1's link. Messages still cross both ways (TCP
    retransmits what is lost) with at least the delay added, and the robot is not declared lost (2 s lease)."""
    delay_ms = 50
    for host in ("base", "rob1"):
        topology.start_router(host)
    watch = topology.probe("base", "coordinator", "watch", f"{F}/alive/robot/*")
    topology.probe("rob1", "robot-r1", "token", f"{F}/alive/robot/r1")
    at_coord = topology.probe("base", "coordinator", "sub", f"{F}/robot/r1/status")
    at_r1 = topology.probe("rob1", "robot-r1", "sub", f"{F}/robot/r1/task")
    topology.probe("rob1", "robot-r1", "pub", f"{F}/robot/r1/status", period_s=0.05)
    topology.probe("base", "coordinator", "pub", f"{F}/robot/r1/task", period_s=0.05)
    assert at_coord.wait(lambda e: "payload" in e, 15.0) and at_r1.wait(lambda e: "payload" in e, 15.0)
    clean_from = time.monotonic()
    assert at_coord.wait(lambda e: "payload" in e, 5.0, after=clean_from + 1.0)
    clean = sorted(_latencies(at_coord, f"{F}/robot/r1/status", clean_from))

    res = sh(NETNS / "impair.sh", topology.prefix, "rob1", str(delay_ms), str(loss_pct), "7", check=False)
    assert res.returncode == 0, res.stderr
    impaired_from = time.monotonic() + 0.5  # what was in flight before
    # at 30 % loss TCP's retransmission back-off can hold a link for several seconds: allow 30 s, bounded
    assert at_coord.wait(lambda e: "payload" in e, 30.0, after=impaired_from + 4.0), "rob1 -> base, impaired"
    assert at_r1.wait(lambda e: "payload" in e, 30.0, after=impaired_from + 4.0), "base -> rob1, impaired"
    lat = sorted(_latencies(at_coord, f"{F}/robot/r1/status", impaired_from))
    assert lat, "no message crossed the impaired link"
    median = lat[len(lat) // 2]
    print(
        f"loss {loss_pct} %: median latency {median * 1000:.0f} ms over {len(lat)} messages "
        f"(clean {clean[len(clean) // 2] * 1000:.1f} ms), worst {lat[-1] * 1000:.0f} ms"
    )
    assert median >= delay_ms / 1000.0, f"median {median:.3f} s: the delay was not applied"
    gone = watch.wait(lambda e: e.get("kind") == "DELETE", 0.0, after=impaired_from)
    assert gone is None, f"the impaired robot was declared lost: {gone}"
    assert sh(NETNS / "impair.sh", topology.prefix, "rob1", "clear").returncode == 0
    cleared = time.monotonic() + 0.5
    assert at_coord.wait(lambda e: "payload" in e, 10.0, after=cleared + 1.0)
    after = sorted(_latencies(at_coord, f"{F}/robot/r1/status", cleared + 1.0))
    assert after[len(after) // 2] < delay_ms / 1000.0, "clear removed the delay"
