"""The netns test harness: deploy/netns topologies, field routers and clients inside the namespaces.

Topology builds deploy/netns's topology under a prefix of its own with a field router per host; Probe runs
tests/system/netns_probe.py in a namespace; FieldMission runs a whole mission across the hosts (coordinator on
the base station, one agent per robot host, the simulator on its host), each service with its role's
certificate and credentials, watched by tests/system/netns_watch.py with the viewer's.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

from services import certs
from tests.system.conftest import RouterProcess

REPO = Path(__file__).resolve().parents[2]
NETNS = REPO / "deploy" / "netns"
PROBE = Path(__file__).with_name("netns_probe.py")
WATCH = Path(__file__).with_name("netns_watch.py")
ADDR = {"base": "10.77.0.1", "rob1": "10.77.0.11", "rob2": "10.77.0.12", "sim": "10.77.0.20"}
PORT = 7447


def sh(*args, check: bool = True, timeout_s: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(a) for a in args], capture_output=True, text=True, timeout=timeout_s, check=check
    )


def ep(host: str) -> str:
    return f"tls/{ADDR[host]}:{PORT}"


class Probe:
    """A probe process inside a namespace; its JSON lines are collected as they come."""

    def __init__(
        self,
        netns: str,
        config: str,
        endpoint: str,
        action: str,
        key: str,
        log: Path,
        *,
        period_s: float = 0.1,
    ):
        self.log = open(log, "wb")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(
            [
                "ip",
                "netns",
                "exec",
                netns,
                sys.executable,
                str(PROBE),
                config,
                endpoint,
                action,
                key,
                str(period_s),
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self.log,
            cwd=REPO,
        )
        self.events: list[dict] = []
        self.cond = threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for raw in self.proc.stdout:
            try:
                ev = json.loads(raw)
            except json.JSONDecodeError:
                continue
            with self.cond:
                self.events.append(ev)
                self.cond.notify_all()

    def wait(self, pred: Callable[[dict], bool], timeout_s: float, *, after: float = -1.0) -> dict | None:
        """The first event with t > `after` satisfying `pred`, waiting up to `timeout_s`."""

        def find():
            return next((e for e in self.events if e["t"] > after and pred(e)), None)

        with self.cond:
            self.cond.wait_for(lambda: find() is not None or self.proc.poll() is not None, timeout=timeout_s)
            return find()

    def stop(self) -> None:
        if self.proc.poll() is None:
            assert self.proc.stdin is not None
            self.proc.stdin.close()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self.log.close()


class Topology:
    """deploy/netns's topology under one prefix, with a field router per host."""

    def __init__(self, prefix: str, work: Path):
        self.prefix = prefix
        self.work = work
        self.routers: dict[str, RouterProcess] = {}
        self.probes: list[Probe] = []
        self.certs = certs.run(work / "certs", robots=("r1", "r2"), hosts=tuple(ADDR.values()))

    def ns(self, host: str) -> str:
        return f"{self.prefix}-{host}"

    def create(self) -> None:
        sh(NETNS / "create.sh", self.prefix)

    def start_router(self, host: str) -> RouterProcess:
        args = ["--zenoh-config", self.certs["router_config"], "--listen", ep(host)]
        # the routers mesh: every one dials the base station; robot hosts also dial the simulator host, so the
        # robots' control loop (telemetry -> command, every tick) never crosses the base station's link
        for peer in {"base": (), "sim": ("base",)}.get(host, ("base", "sim")):
            args += ["--connect", ep(peer)]
        r = RouterProcess(args, self.work / f"router-{host}-{len(self.routers)}.log", netns=self.ns(host))
        r.wait_ready()
        self.routers[host] = r
        return r

    def probe(self, host: str, role: str, action: str, key: str, *, period_s: float = 0.1) -> Probe:
        p = Probe(
            self.ns(host),
            self.certs["roles"][role]["config"],
            ep(host),
            action,
            key,
            self.work / f"probe-{host}-{role}-{action}-{len(self.probes)}.log",
            period_s=period_s,
        )
        self.probes.append(p)
        assert p.wait(lambda e: e.get("ready", False), 20.0), f"probe {role}@{host} did not start"
        return p

    def cut(self, host: str) -> float:
        sh(NETNS / "cut.sh", self.prefix, host)
        return time.monotonic()

    def heal(self, host: str) -> float:
        sh(NETNS / "heal.sh", self.prefix, host)
        return time.monotonic()

    def close(self) -> None:
        for p in self.probes:
            p.stop()
        for r in self.routers.values():
            r.stop()
        sh(NETNS / "remove.sh", self.prefix, check=False)


class ServiceInNs:
    """A `swarm` service in a namespace, its stderr in a log file."""

    def __init__(self, netns: str, name: str, args: list[str], log: Path):
        self.name = name
        self.args = args
        self.netns = netns
        self.log_path = log
        self.log = open(log, "ab")  # noqa: SIM115 - closed in stop(); appended across restarts
        self.proc = subprocess.Popen(
            ["ip", "netns", "exec", netns, sys.executable, "-m", "services.cli", *args],
            stdin=subprocess.DEVNULL,
            stdout=self.log,
            stderr=self.log,
            cwd=REPO,
        )

    def kill9(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=5)

    def stop(self, grace_s: float = 5.0) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(2)
            try:
                self.proc.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                self.kill9()
        if not self.log.closed:
            self.log.close()

    def restart(self) -> ServiceInNs:
        self.stop()
        return ServiceInNs(self.netns, self.name, self.args, self.log_path)


class FieldMission:
    """A whole mission across the topology with the field config: routers on every host, the coordinator on
    base, the simulator on sim, robot rN's agent on robot host robN, a viewer-role watcher on base."""

    def __init__(self, topo: Topology, scenario_path: str, placement: dict[str, str], *, seed: int = 0):
        self.topo = topo
        self.scenario = scenario_path
        self.placement = placement  # robot id -> host
        self.seed = seed
        self.services: dict[str, ServiceInNs] = {}
        self.watch: Probe | None = None
        self.state_dir = topo.work / "state"
        self.state_dir.mkdir(exist_ok=True)

    def _role_args(self, role: str, host: str) -> list[str]:
        return ["--zenoh-config", self.topo.certs["roles"][role]["config"], "--connect", ep(host)]

    def _start(self, name: str, host: str, args: list[str]) -> ServiceInNs:
        svc = ServiceInNs(self.topo.ns(host), name, args, self.topo.work / f"{name}.log")
        self.services[name] = svc
        return svc

    def start(self) -> None:
        for host in {"base", "sim", *self.placement.values()}:
            if host not in self.topo.routers:
                self.topo.start_router(host)
        self._start_watch()
        scn = ["--scenario", self.scenario]
        self._start(
            "coordinator",
            "base",
            [
                "coordinator",
                *scn,
                "--db",
                str(self.state_dir / "coord.sqlite"),
                *self._role_args("coordinator", "base"),
            ],
        )
        self._start("sim", "sim", ["sim", *scn, "--seed", str(self.seed), *self._role_args("sim", "sim")])
        for rid, host in self.placement.items():
            self._start(
                f"agent-{rid}",
                host,
                [
                    "agent",
                    "--robot",
                    rid,
                    *scn,
                    "--state-dir",
                    str(self.state_dir / rid),
                    *self._role_args(f"robot-{rid}", host),
                ],
            )

    def _start_watch(self) -> None:
        log = self.topo.work / "watch.log"
        p = Probe.__new__(Probe)
        p.log = open(log, "wb")  # noqa: SIM115 - closed by Probe.stop
        p.proc = subprocess.Popen(
            [
                "ip",
                "netns",
                "exec",
                self.topo.ns("base"),
                sys.executable,
                str(WATCH),
                self.topo.certs["roles"]["viewer"]["config"],
                ep("base"),
                "swarm",
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=p.log,
            cwd=REPO,
        )
        p.events, p.cond = [], threading.Condition()
        threading.Thread(target=p._read, daemon=True).start()
        self.topo.probes.append(p)
        assert p.wait(lambda e: e.get("ready", False), 20.0), "the mission watcher did not start"
        self.watch = p

    def wait_done(self, timeout_s: float) -> dict:
        assert self.watch is not None
        ev = self.watch.wait(lambda e: e.get("state", {}).get("done", False), timeout_s)
        if ev is None:
            last = [e for e in self.watch.events if "state" in e][-1:]
            raise AssertionError(
                f"mission not done within {timeout_s} s; last state {last}; logs in {self.topo.work}"
            )
        return ev["state"]

    def last_state(self) -> dict:
        """The last MissionState the watcher saw (the coordinator publishes one on each change, after the
        mission's end too)."""
        assert self.watch is not None
        with self.watch.cond:
            return next(e["state"] for e in reversed(self.watch.events) if "state" in e)

    def wait_acked(self, timeout_s: float) -> bool:
        """Wait until every detection seen on the bus has been acknowledged (a detection made as the mission
        ended is acknowledged after its done state) and every agent's Status says its outbox is empty (an ack
        the watcher heard may be lost on its way to the robot: the robot sends again, with back-off up to
        5 s), and every agent's outbox file holds nothing unacknowledged (a robot still driving to its parking
        spot after the end can detect: CI read one such detection in an outbox that its Status had not yet
        counted), up to timeout_s; True if so. Checked at each message the watcher hears."""
        assert self.watch is not None

        def settled() -> bool:
            reported = self.outbox_reported()
            return (self.detections_seen() <= self.acks_seen()
                    and all(reported.get(rid, 1) == 0 for rid in self.placement)
                    and not any(self.outbox_pending().values()))

        with self.watch.cond:  # an RLock: detections_seen, acks_seen and outbox_reported take it again
            return self.watch.cond.wait_for(settled, timeout=timeout_s)

    def outbox_reported(self) -> dict[str, int]:
        """Each robot's last reported count of unacknowledged detections (its Status, as the watcher saw it)."""
        assert self.watch is not None
        with self.watch.cond:
            out: dict[str, int] = {}
            for e in self.watch.events:
                if "outbox" in e:
                    out[e["outbox"][0]] = int(e["outbox"][1])
            return out

    def detections_seen(self) -> set[tuple[str, int]]:
        assert self.watch is not None
        with self.watch.cond:
            return {tuple(e["detection"]) for e in self.watch.events if "detection" in e}

    def acks_seen(self) -> set[tuple[str, int]]:
        assert self.watch is not None
        with self.watch.cond:
            return {tuple(e["ack"]) for e in self.watch.events if "ack" in e}

    def outbox_pending(self) -> dict[str, int]:
        """Unacknowledged detections left in each agent's outbox (its SQLite file)."""
        import sqlite3

        from services.robot_agent.outbox import POSE_SUFFIX

        out = {}
        for rid in self.placement:
            # the outbox files, not the pose files beside them
            files = [f for f in (self.state_dir / rid).glob("*.sqlite") if not f.name.endswith(POSE_SUFFIX)]
            n = 0
            for f in files:
                with sqlite3.connect(f) as db:
                    n += db.execute("SELECT COUNT(*) FROM outbox WHERE acked = 0").fetchone()[0]
            out[rid] = n
        return out

    def stop(self) -> None:
        for svc in reversed(list(self.services.values())):
            svc.stop()
