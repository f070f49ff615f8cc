"""The field config keeps strangers out and gives each role only its keys (issue 9, security).

A real `swarm router` process runs the config `swarm certs` generates (TLS + mTLS, usrpwd, access control); the
clients are plain zenoh sessions with the generated per-role client configs. A message that must not pass is
checked against a positive control sent after it on the same path: the control arrives, the denied one does not.
"""

from __future__ import annotations

import datetime as dt
import json
import time
from pathlib import Path

import pytest
import zenoh
from cryptography.hazmat.primitives import serialization

from services import certs
from services.up import free_port
from tests.system.conftest import CONNECT_TIMEOUT_MS, Inbox, RouterProcess, client_config, wait_until

pytestmark = pytest.mark.timeout(60)
F = "swarm"
QUIET_S = 0.5  # after the positive control arrived: how long a denied message gets to show up anyway
ARRIVE_S = 5.0  # deadline for a message that must arrive


def _refused(conf: zenoh.Config) -> str:
    t0 = time.monotonic()
    with pytest.raises(zenoh.ZError) as e:
        s = zenoh.open(conf)
        s.close()
    assert time.monotonic() - t0 < CONNECT_TIMEOUT_MS / 1000 + 5, "a refusal must be bounded in time"
    return str(e.value)


def _quiet(inbox: Inbox, key: str) -> bool:
    """True when nothing on `key` arrived during the quiet period."""
    return not inbox.wait_for(lambda items: any(k == key for k, _, _ in items), QUIET_S)


# -- strangers ------------------------------------------------------------------------------------------------


def test_plain_tcp_client_cannot_connect(field_router: str) -> None:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([field_router.replace("tls/", "tcp/")]))
    conf.insert_json5("connect/timeout_ms", str(CONNECT_TIMEOUT_MS))
    conf.insert_json5("scouting/multicast/enabled", "false")
    _refused(conf)


def test_tls_client_without_certificate_cannot_connect(field_certs: dict, field_router: str) -> None:
    conf = client_config(field_certs, "viewer", field_router)
    conf.insert_json5("transport/link/tls/enable_mtls", "false")
    conf.insert_json5("transport/link/tls/connect_certificate", "null")
    conf.insert_json5("transport/link/tls/connect_private_key", "null")
    _refused(conf)


def test_certificate_of_another_ca_cannot_connect(
    field_certs: dict, field_router: str, tmp_path: Path
) -> None:
    """A stranger's own CA signing a certificate named like a fleet role: refused by the router's mTLS."""
    other = certs.run(tmp_path / "other", robots=("r1",))
    conf = client_config(field_certs, "viewer", field_router)
    conf.insert_json5("transport/link/tls/connect_certificate", json.dumps(other["roles"]["viewer"]["cert"]))
    conf.insert_json5("transport/link/tls/connect_private_key", json.dumps(other["roles"]["viewer"]["key"]))
    _refused(conf)


def test_router_of_another_ca_is_not_trusted(field_certs: dict, field_router: str, tmp_path: Path) -> None:
    """A client with the fleet's certificate refuses a router it cannot verify (a stranger's access point)."""
    other = certs.run(tmp_path / "other", robots=("r1",))
    conf = client_config(field_certs, "viewer", field_router)
    conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(other["ca"]))
    _refused(conf)


def test_valid_certificate_without_password_cannot_connect(field_certs: dict, field_router: str) -> None:
    conf = client_config(field_certs, "viewer", field_router)
    conf.insert_json5("transport/auth/usrpwd/user", "null")
    conf.insert_json5("transport/auth/usrpwd/password", "null")
    _refused(conf)


def test_wrong_password_cannot_connect(field_certs: dict, field_router: str) -> None:
    conf = client_config(field_certs, "viewer", field_router)
    conf.insert_json5("transport/auth/usrpwd/password", '"not-the-password"')
    _refused(conf)


def test_roles_connect(open_client) -> None:
    for role in ("coordinator", "viewer", "sim", "robot-r1", "robot-r2"):
        assert not open_client(role).is_closed()


def _stranger_config(field_certs: dict, endpoint: str, tmp_path: Path) -> zenoh.Config:
    """A session with a certificate of the fleet CA and valid credentials, for a role the ACL does not name."""
    d = Path(field_certs["dir"])
    ca_key = serialization.load_pem_private_key((d / "ca.key").read_bytes(), password=None)
    from cryptography import x509

    ca_cert = x509.load_pem_x509_certificate((d / "ca.pem").read_bytes())
    key, cert = certs.issue(
        "stranger", ["stranger"], ca_key, ca_cert, now=dt.datetime.now(dt.UTC), valid_days=1
    )
    (tmp_path / "stranger.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    (tmp_path / "stranger.key").write_bytes(certs._key_pem(key))
    conf = client_config(field_certs, "viewer", endpoint)
    conf.insert_json5("transport/link/tls/connect_certificate", json.dumps(str(tmp_path / "stranger.pem")))
    conf.insert_json5("transport/link/tls/connect_private_key", json.dumps(str(tmp_path / "stranger.key")))
    return conf


def test_username_must_match_the_certificate(open_client, field_certs: dict) -> None:
    """robot-r1's certificate with robot-r2's credentials authenticates, but matches no ACL subject: nothing."""
    r2_pwd = dict(line.split(":", 1) for line in Path(field_certs["usrpwd"]).read_text().split())["robot-r2"]
    coord = open_client("coordinator")
    inbox = Inbox()
    coord.declare_subscriber(f"{F}/robot/*/status", inbox)
    mixed = open_client(
        "robot-r1",
        **{"transport/auth/usrpwd/user": '"robot-r2"', "transport/auth/usrpwd/password": json.dumps(r2_pwd)},
    )
    r2 = open_client("robot-r2")
    time.sleep(0.3)  # declarations propagate through the router (no event tells the publisher)
    mixed.put(f"{F}/robot/r2/status", b"spoof")
    mixed.put(f"{F}/robot/r1/status", b"spoof")
    r2.put(f"{F}/robot/r2/status", b"control")
    assert inbox.wait_for(lambda items: (f"{F}/robot/r2/status", "PUT", b"control") in items, ARRIVE_S)
    time.sleep(QUIET_S)
    assert [p for _, _, p in inbox.items] == [b"control"]


# -- roles ----------------------------------------------------------------------------------------------------


def test_viewer_cannot_publish_task_or_detection_but_reads_the_map(open_client) -> None:
    coord, r1, viewer = open_client("coordinator"), open_client("robot-r1"), open_client("viewer")
    at_robot, at_coord, at_viewer = Inbox(), Inbox(), Inbox()
    r1.declare_subscriber(f"{F}/robot/r1/task", at_robot)
    r1.declare_subscriber(f"{F}/map/update", at_robot)
    coord.declare_subscriber(f"{F}/robot/*/detection", at_coord)
    viewer.declare_subscriber(f"{F}/map/update", at_viewer)
    coord.declare_queryable(f"{F}/map/snapshot", lambda q: q.reply(f"{F}/map/snapshot", b"snapshot"))
    time.sleep(0.3)
    viewer.put(f"{F}/robot/r1/task", b"from-viewer")
    viewer.put(f"{F}/robot/r1/detection", b"from-viewer")
    viewer.put(f"{F}/map/update", b"from-viewer")
    # positive controls on the same subscribers, from the roles allowed to publish there
    coord.put(f"{F}/robot/r1/task", b"from-coordinator")
    coord.put(f"{F}/map/update", b"map")
    r1.put(f"{F}/robot/r1/detection", b"from-r1")
    assert at_robot.wait_for(lambda it: {p for _, _, p in it} >= {b"from-coordinator", b"map"}, ARRIVE_S)
    assert at_coord.wait_for(lambda it: any(p == b"from-r1" for _, _, p in it), ARRIVE_S)
    assert at_viewer.wait_for(lambda it: any(p == b"map" for _, _, p in it), ARRIVE_S), (
        "the viewer reads the map"
    )
    time.sleep(QUIET_S)
    assert b"from-viewer" not in {p for _, _, p in at_robot.items}
    assert b"from-viewer" not in {p for _, _, p in at_coord.items}
    replies = [r.ok.payload.to_bytes() for r in viewer.get(f"{F}/map/snapshot", timeout=ARRIVE_S) if r.ok]
    assert replies == [b"snapshot"], "the viewer queries the map snapshot"


def test_robot_cannot_publish_under_another_robots_keys(open_client) -> None:
    coord, viewer, r1, r2 = (open_client(r) for r in ("coordinator", "viewer", "robot-r1", "robot-r2"))
    seen, at_r2 = Inbox(), Inbox()
    viewer.declare_subscriber(f"{F}/robot/**", seen)
    coord.declare_subscriber(f"{F}/robot/*/detection", seen)
    r2.declare_subscriber(f"{F}/robot/r2/task", at_r2)
    time.sleep(0.3)
    for topic in ("pose", "status", "path", "detection", "trace", "cmd"):
        r1.put(f"{F}/robot/r2/{topic}", b"spoof")
    r1.put(f"{F}/robot/r2/task", b"spoof")  # a robot may not publish tasks at all, not even to another robot
    r1.put(f"{F}/robot/r1/task", b"spoof")
    r1.put(f"{F}/robot/r1/detection", b"own")
    assert seen.wait_for(lambda it: (f"{F}/robot/r1/detection", "PUT", b"own") in it, ARRIVE_S)
    time.sleep(QUIET_S)
    assert all(p != b"spoof" for _, _, p in seen.items), seen.items
    assert at_r2.items == []


def test_robot_presence_cannot_be_spoofed(open_client) -> None:
    coord, r1, viewer = open_client("coordinator"), open_client("robot-r1"), open_client("viewer")
    alive = Inbox()
    coord.liveliness().declare_subscriber(f"{F}/alive/**", alive, history=True)
    # a token is undeclared when its object is dropped: keep them all
    tokens = [
        r1.liveliness().declare_token(f"{F}/alive/robot/r2"),
        viewer.liveliness().declare_token(f"{F}/alive/robot/r9"),
        viewer.liveliness().declare_token(f"{F}/alive/coordinator"),
        r1.liveliness().declare_token(f"{F}/alive/robot/r1"),
    ]
    assert alive.wait_for(lambda it: f"{F}/alive/robot/r1" in [k for k, _, _ in it], ARRIVE_S)
    time.sleep(QUIET_S)
    present = {str(r.ok.key_expr) for r in coord.liveliness().get(f"{F}/alive/**", timeout=2.0) if r.ok}
    assert present == {f"{F}/alive/robot/r1"}
    assert set(alive.key_list()) == {f"{F}/alive/robot/r1"}
    assert len(tokens) == 4


def test_sim_and_coordinator_keep_to_their_keys(open_client) -> None:
    coord, sim, viewer, r1 = (open_client(r) for r in ("coordinator", "sim", "viewer", "robot-r1"))
    at_r1, at_viewer = Inbox(), Inbox()
    for topic in ("telemetry", "task", "ack"):  # a wildcard wider than a role's keys is refused whole
        r1.declare_subscriber(f"{F}/robot/r1/{topic}", at_r1)
    viewer.declare_subscriber(f"{F}/**", at_viewer)
    time.sleep(0.3)
    sim.put(f"{F}/robot/r1/task", b"sim-task")  # the simulator may not task robots
    coord.put(f"{F}/robot/r1/telemetry", b"coord-telemetry")  # the coordinator may not fake sensors
    coord.put(f"{F}/sim/truth", b"coord-truth")
    sim.put(f"{F}/robot/r1/telemetry", b"tel")
    coord.put(f"{F}/robot/r1/task", b"task")
    assert at_r1.wait_for(lambda it: {p for _, _, p in it} >= {b"tel", b"task"}, ARRIVE_S)
    assert at_viewer.wait_for(lambda it: {p for _, _, p in it} >= {b"tel", b"task"}, ARRIVE_S)
    time.sleep(QUIET_S)
    assert {p for _, _, p in at_r1.items} == {b"tel", b"task"}
    assert {p for _, _, p in at_viewer.items} == {b"tel", b"task"}


def test_declared_publishers_reach_wildcard_subscribers(open_client) -> None:
    """The services' pattern: a declared publisher per key (shared/bus.py) and subscribers on wildcards
    (FLEET/robot/*/detection). A zenoh 1.x client publishes only when it knows a matching subscriber, so the
    router must forward the subscribers' declarations to writers even though they are wider than the writer's
    own keys (a first field config did not: nothing was delivered)."""
    coord, r1 = open_client("coordinator"), open_client("robot-r1")
    got = Inbox()
    coord.declare_subscriber(f"{F}/robot/*/detection", got)
    coord.declare_subscriber(f"{F}/robot/*/status", got)
    pubs = [r1.declare_publisher(f"{F}/robot/r1/detection"), r1.declare_publisher(f"{F}/robot/r1/status")]
    deadline = time.monotonic() + ARRIVE_S
    while len(got.items) < 10 and time.monotonic() < deadline:
        for p in pubs:
            p.put(b"x")
        got.wait_for(lambda it: len(it) >= 10, 0.1)
    assert {k for k, _, _ in got.items} == {f"{F}/robot/r1/detection", f"{F}/robot/r1/status"}
    for p in pubs:
        p.undeclare()


# -- each message kind the ACL governs, on the field config -----------------------------------------------------


def test_put_and_delete(open_client) -> None:
    """put: r1 may publish its status, not a task; delete: r1 may delete its status, the viewer not the map."""
    viewer, r1, coord = open_client("viewer"), open_client("robot-r1"), open_client("coordinator")
    seen, at_r1 = Inbox(), Inbox()
    viewer.declare_subscriber(f"{F}/robot/r1/*", seen)
    r1.declare_subscriber(f"{F}/map/update", at_r1)
    time.sleep(0.3)
    r1.put(f"{F}/robot/r1/task", b"x")
    r1.delete(f"{F}/robot/r1/task")
    viewer.delete(f"{F}/map/update")
    r1.put(f"{F}/robot/r1/status", b"s")
    r1.delete(f"{F}/robot/r1/status")
    coord.delete(f"{F}/map/update")
    assert seen.wait_for(lambda it: (f"{F}/robot/r1/status", "DELETE", b"") in it, ARRIVE_S)
    assert at_r1.wait_for(lambda it: len(it) >= 1, ARRIVE_S)
    time.sleep(QUIET_S)
    assert [(k, kind) for k, kind, _ in seen.items] == [
        (f"{F}/robot/r1/status", "PUT"),
        (f"{F}/robot/r1/status", "DELETE"),
    ]
    assert len(at_r1.items) == 1, "only the coordinator's delete of the map reached the robot"


def test_query_reply_and_declare_queryable(open_client) -> None:
    """query: r1 may ask the map, not the simulator's world; declare_queryable/reply: only the roles serving."""
    coord, sim, r1, viewer = (open_client(r) for r in ("coordinator", "sim", "robot-r1", "viewer"))
    asked: list[str] = []

    def answer(payload: bytes):
        def on_query(q: zenoh.Query) -> None:
            asked.append(str(q.key_expr))
            q.reply(str(q.key_expr), payload)

        return on_query

    coord.declare_queryable(f"{F}/map/snapshot", answer(b"map"))
    sim.declare_queryable(f"{F}/sim/world", answer(b"world"))
    r1.declare_queryable(f"{F}/robot/r1/status", answer(b"r1-serves"))  # a robot may not serve anything
    viewer.declare_queryable(f"{F}/mission/state", answer(b"viewer-serves"))  # nor may the viewer
    time.sleep(0.3)
    ok = [r.ok.payload.to_bytes() for r in r1.get(f"{F}/map/snapshot", timeout=ARRIVE_S) if r.ok]
    assert ok == [b"map"]
    assert [r for r in r1.get(f"{F}/sim/world", timeout=1.0) if r.ok] == [], (
        "robots may not read ground truth"
    )
    assert [r.ok.payload.to_bytes() for r in viewer.get(f"{F}/sim/world", timeout=ARRIVE_S) if r.ok] == [
        b"world"
    ]
    assert [r for r in coord.get(f"{F}/robot/r1/status", timeout=1.0) if r.ok] == []
    assert [r for r in r1.get(f"{F}/mission/state", timeout=1.0) if r.ok] == []
    assert sorted(asked) == [f"{F}/map/snapshot", f"{F}/sim/world"]


def test_declare_subscriber(open_client) -> None:
    """r1 may subscribe to its own tasks and the map, not to r2's tasks nor the simulator's truth."""
    coord, sim, r1 = open_client("coordinator"), open_client("sim"), open_client("robot-r1")
    at_r1 = Inbox()
    for key in ("robot/r1/task", "robot/r2/task", "sim/truth", "map/update"):
        r1.declare_subscriber(f"{F}/{key}", at_r1)
    time.sleep(0.3)
    coord.put(f"{F}/robot/r2/task", b"for-r2")
    sim.put(f"{F}/sim/truth", b"truth")
    coord.put(f"{F}/robot/r1/task", b"for-r1")
    coord.put(f"{F}/map/update", b"map")
    assert at_r1.wait_for(lambda it: {p for _, _, p in it} >= {b"for-r1", b"map"}, ARRIVE_S)
    time.sleep(QUIET_S)
    assert {p for _, _, p in at_r1.items} == {b"for-r1", b"map"}


def test_liveliness_subscriber_and_query(open_client) -> None:
    """The coordinator watches every robot; a robot may watch the coordinator but not the other robots."""
    coord, r1, r2 = open_client("coordinator"), open_client("robot-r1"), open_client("robot-r2")
    tokens = [
        coord.liveliness().declare_token(f"{F}/alive/coordinator"),
        r2.liveliness().declare_token(f"{F}/alive/robot/r2"),
    ]
    at_coord, at_r1 = Inbox(), Inbox()
    coord.liveliness().declare_subscriber(f"{F}/alive/**", at_coord, history=True)
    r1.liveliness().declare_subscriber(f"{F}/alive/coordinator", at_r1, history=True)
    r1.liveliness().declare_subscriber(f"{F}/alive/robot/r2", at_r1, history=True)
    assert at_coord.wait_for(lambda it: f"{F}/alive/robot/r2" in [k for k, _, _ in it], ARRIVE_S)
    assert at_r1.wait_for(lambda it: f"{F}/alive/coordinator" in [k for k, _, _ in it], ARRIVE_S)
    got = {str(r.ok.key_expr) for r in r1.liveliness().get(f"{F}/alive/coordinator", timeout=2.0) if r.ok}
    assert got == {f"{F}/alive/coordinator"}
    assert [r for r in r1.liveliness().get(f"{F}/alive/robot/r2", timeout=1.0) if r.ok] == []
    time.sleep(QUIET_S)
    assert at_r1.key_list() == [f"{F}/alive/coordinator"]
    assert len(tokens) == 2


# -- each message kind, isolated: a router whose ACL allows all kinds but one on a key ------------------------

KINDS = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
)


@pytest.fixture(scope="module")
def kinds_router(tmp_path_factory):
    """A router (plain TCP, no auth) with default deny, `acl/open/**` open, `acl/no-K/**` open except for kind K,
    and nothing allowed on `acl/closed/**` (deny-all)."""
    rules = [
        {
            "id": "open",
            "permission": "allow",
            "flows": ["ingress", "egress"],
            "messages": list(KINDS),
            "key_exprs": ["acl/open/**"],
        }
    ]
    rules += [
        {
            "id": f"no-{k}",
            "permission": "allow",
            "flows": ["ingress", "egress"],
            "messages": [m for m in KINDS if m != k],
            "key_exprs": [f"acl/no-{k}/**"],
        }
        for k in KINDS
    ]
    acl = {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": [{"id": "everyone"}],
        "policies": [{"id": "p", "rules": [r["id"] for r in rules], "subjects": ["everyone"]}],
    }
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    r = RouterProcess(
        ["--listen", endpoint, "--cfg", f"access_control:{json.dumps(acl)}"],
        tmp_path_factory.mktemp("kinds") / "router.log",
    )
    r.wait_ready()
    yield endpoint
    r.stop()


def _plain(endpoint: str, **overrides: str) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    for k, v in overrides.items():
        conf.insert_json5(k, v)
    return zenoh.open(conf)


class _Side:
    """b's subscriber, queryable, liveliness subscriber and token under one prefix."""

    def __init__(self, b: zenoh.Session, prefix: str):
        self.prefix = prefix
        self.data, self.alive = Inbox(), Inbox()
        self.queries: list[str] = []
        self.decls = [
            b.declare_subscriber(f"{prefix}/data", self.data),
            b.declare_queryable(f"{prefix}/q", self._on_query),
            b.liveliness().declare_subscriber(f"{prefix}/alive/a", self.alive, history=True),
            b.liveliness().declare_token(f"{prefix}/alive/b"),
        ]

    def _on_query(self, q: zenoh.Query) -> None:
        self.queries.append(str(q.key_expr))
        q.reply(f"{self.prefix}/q", b"r")

    def close(self) -> None:
        for d in self.decls:
            d.undeclare()


LATE_S = ARRIVE_S  # 2 s was short once on a quiet machine (CI, 2026-12-21: the put and the delete on
# acl/no-liveliness_token not seen): the wait returns as soon as both are there


def _exercise(a: zenoh.Session, b: zenoh.Session, prefix: str) -> dict:
    """Every kind from a to b (and back) under `prefix`; what went through.

    The same is declared under acl/open first waited for: once a reaches b's declarations there, it reaches
    the ones declared before them under `prefix` (one link, in order). A marker on acl/open sent after each
    message under `prefix` bounds the wait for that message: the marker arrived, so would the message have."""
    side = _Side(b, prefix)
    ctl = _Side(b, "acl/open") if prefix != "acl/open" else side
    tokens = []
    try:
        deadline = time.monotonic() + ARRIVE_S
        while not ctl.data.items and time.monotonic() < deadline:  # b's subscriber is known to the router
            a.put("acl/open/data", b"ready")
            ctl.data.wait_for(lambda it: bool(it), 0.1)
        assert ctl.data.items, "control: the subscriber on acl/open never matched"
        assert wait_until(
            lambda: any(r.ok for r in a.liveliness().get("acl/open/alive/b", timeout=1.0)), ARRIVE_S
        ), "control: b's token on acl/open never became visible"
        n = len(ctl.data.items)
        a.put(f"{prefix}/data", b"p")
        a.delete(f"{prefix}/data")
        a.put("acl/open/data", b"marker")
        assert ctl.data.wait_for(lambda it: len(it) > n + (prefix == "acl/open") * 2, ARRIVE_S)
        if ctl is not side:
            # under load the router has been seen to match b's subscriber under `prefix` after the control one:
            # a bounded wait for the put and the delete (it returns as soon as both are there; a denied kind
            # costs the whole bound)
            side.data.wait_for(lambda it: len(it) >= 2, LATE_S)
        replies = [r for r in a.get(f"{prefix}/q", timeout=1.0) if r.ok]
        tokens.append(a.liveliness().declare_token(f"{prefix}/alive/a"))
        if ctl is not side:
            tokens.append(a.liveliness().declare_token("acl/open/alive/a"))
            assert ctl.alive.wait_for(lambda it: bool(it), ARRIVE_S), (
                "control: a's token on acl/open not seen"
            )
        else:
            side.alive.wait_for(lambda it: bool(it), ARRIVE_S)
        remote = [str(r.ok.key_expr) for r in a.liveliness().get(f"{prefix}/alive/b", timeout=1.0) if r.ok]
        return {
            "put": any(kind == "PUT" and p == b"p" for _, kind, p in side.data.items),
            "delete": any(kind == "DELETE" for _, kind, _ in side.data.items),
            "query": bool(side.queries),
            "reply": bool(replies),
            "token": bool(side.alive.items),
            "liveliness_query": bool(remote),
        }
    finally:
        for t in tokens:
            t.undeclare()
        side.close()
        if ctl is not side:
            ctl.close()


ALL_PASS = {
    "put": True,
    "delete": True,
    "query": True,
    "reply": True,
    "token": True,
    "liveliness_query": True,
}
EXPECTED = {  # what a denied kind stops (a denied declaration stops everything that needs it)
    "put": {"put": False},
    "delete": {"delete": False},
    "declare_subscriber": {"put": False, "delete": False},
    "query": {"query": False, "reply": False},
    "reply": {"reply": False},
    "declare_queryable": {"query": False, "reply": False},
    "liveliness_token": {"token": False, "liveliness_query": False},
    "liveliness_query": {"liveliness_query": False},
    "declare_liveliness_subscriber": {"token": False},
}


@pytest.mark.parametrize("kind", KINDS)
def test_each_message_kind_is_governed(kinds_router: str, kind: str) -> None:
    a, b = _plain(kinds_router), _plain(kinds_router)
    try:
        assert _exercise(a, b, "acl/open") == ALL_PASS, "control: everything passes on the open key"
        assert _exercise(a, b, f"acl/no-{kind}") == {**ALL_PASS, **EXPECTED[kind]}
    finally:
        a.close()
        b.close()


def test_deny_all_stops_liveliness_tokens_at_the_router(kinds_router: str) -> None:
    """The known zenoh issue (#1562: deny-all let liveliness tokens through): on `acl/closed/**` nothing is
    allowed; a token declared there must not reach another session, by subscriber or by query."""
    a, b = _plain(kinds_router), _plain(kinds_router)
    try:
        assert _exercise(a, b, "acl/closed") == dict.fromkeys(ALL_PASS, False)
    finally:
        a.close()
        b.close()


def test_deny_all_in_the_declaring_session(kinds_router: str) -> None:
    """The shape of zenoh issue #1562: the deny-all ACL in the session that declares the token (the router lets
    everything on acl/open/** through). What 1.10.2 does is recorded in deploy/README.md; the field relies on the
    routers' ACL, never on a client's own."""
    deny_all = json.dumps(
        {"enabled": True, "default_permission": "deny", "rules": [], "subjects": [], "policies": []}
    )
    a = _plain(kinds_router, access_control=deny_all)
    b, c = _plain(kinds_router), _plain(kinds_router)
    try:
        alive, data = Inbox(), Inbox()
        decls = [
            b.liveliness().declare_subscriber("acl/open/deny-all/alive/*", alive, history=True),
            b.declare_subscriber("acl/open/deny-all/data", data),
        ]
        time.sleep(0.3)  # b's declarations reach the router (c's control below proves it)
        decls.append(a.liveliness().declare_token("acl/open/deny-all/alive/a"))
        a.put("acl/open/deny-all/data", b"from-a")
        time.sleep(0.3)  # a's messages, if they leave a, reach the router before c's controls (another link)
        decls.append(c.liveliness().declare_token("acl/open/deny-all/alive/c"))
        c.put("acl/open/deny-all/data", b"from-c")
        assert alive.wait_for(lambda it: "acl/open/deny-all/alive/c" in [k for k, _, _ in it], ARRIVE_S)
        assert data.wait_for(lambda it: any(p == b"from-c" for _, _, p in it), ARRIVE_S)
        time.sleep(QUIET_S)
        assert "acl/open/deny-all/alive/a" not in alive.key_list(), (
            "a deny-all session's token reached another one"
        )
        assert all(p != b"from-a" for _, _, p in data.items), "a deny-all session's put reached another one"
        for d in decls:
            d.undeclare()
    finally:
        for s in (a, b, c):
            s.close()
