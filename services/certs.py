"""`swarm certs`: a development CA, one certificate per role, the usrpwd dictionary and the field Zenoh configs.

The field configs (router with TLS + mTLS, user/password, access control, a 2 s lease; one client config per role)
are rendered here from one source, so the access-control list always names exactly the fleet's robots. The files
in deploy/zenoh/ are this module's output for the default robots and the default directory (a test keeps them
equal); `run()` writes the same files with real paths and passwords into the output directory.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import json
import os
import secrets
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

DEFAULT_DIR = "/etc/demining-swarm/certs"
DEFAULT_ROBOTS = ("r1", "r2", "r3", "r4")
SERVICE_ROLES = ("coordinator", "viewer", "sim")
ROUTER_ROLE = "router"
PLACEHOLDER_PASSWORD = "set-by-swarm-certs"
DEFAULT_HOSTS = ("localhost", "127.0.0.1", "::1")
DEFAULT_PORT = 7447


@dataclass(frozen=True)
class LinkTiming:
    """Lease and keep-alive of every field link (ms and count per lease); see the router config's comments."""

    lease_ms: int = 2000
    keep_alive: int = 4
    open_timeout_ms: int = 10000
    connect_retry_ms: int = 500


def robot_role(robot_id: str) -> str:
    return f"robot-{robot_id}"


def all_roles(robots: Iterable[str]) -> list[str]:
    """Every role of a fleet: the routers' shared role, the services, one role per robot."""
    return [ROUTER_ROLE, *SERVICE_ROLES, *(robot_role(r) for r in robots)]


def role_kind(role: str) -> str:
    """router, coordinator, viewer, sim or robot."""
    if role == ROUTER_ROLE or role in SERVICE_ROLES:
        return role
    if role.startswith("robot-") and len(role) > len("robot-"):
        return "robot"
    raise ValueError(f"unknown role {role!r}: expected router, coordinator, viewer, sim or robot-ID")


# -- certificates ---------------------------------------------------------------------------------------------


def _key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )


def _san(hosts: Iterable[str]) -> x509.SubjectAlternativeName:
    names: list[x509.GeneralName] = []
    for h in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            names.append(x509.DNSName(h))
    return x509.SubjectAlternativeName(names)


def make_ca(
    name: str, *, now: dt.datetime, valid_days: int
) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    """A self-signed CA that may sign leaf certificates only (path length 0)."""
    key = _key()
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    cert = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=valid_days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                key_cert_sign=True,
                crl_sign=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    return key, cert


def issue(
    role: str,
    hosts: Sequence[str],
    ca_key: ec.EllipticCurvePrivateKey,
    ca_cert: x509.Certificate,
    *,
    now: dt.datetime,
    valid_days: int,
) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    """A leaf certificate whose common name is the role (the ACL matches it) and SANs are `hosts`.

    Every leaf may serve and be a client (both EKUs): a router accepts links and opens links to other routers.
    """
    key = _key()
    cert = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, role)]))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=valid_days))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                key_encipherment=False,
                key_cert_sign=False,
                crl_sign=False,
                content_commitment=False,
                data_encipherment=False,
                key_agreement=False,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(
            x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
            critical=False,
        )
        .add_extension(_san(hosts or (role,)), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False
        )
        .sign(ca_key, hashes.SHA256())
    )
    return key, cert


# -- access control -------------------------------------------------------------------------------------------
# Key expressions start with "*": the fleet name is one chunk (`--fleet`), so one config serves any fleet name.
# A router shared by several fleets that must not see each other would put the fleet name there instead.

ROBOT_WRITES = ("pose", "trace", "status", "path", "detection", "track", "cmd")
ROBOT_READS = ("telemetry", "task", "ack")


def _rule(rule_id: str, messages: Sequence[str], flows: Sequence[str], keys: Sequence[str]) -> dict:
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": list(flows),
        "messages": list(messages),
        "key_exprs": list(keys),
    }


def _role_rules(
    prefix: str,
    *,
    writes: Sequence[str] = (),
    reads: Sequence[str] = (),
    asks: Sequence[str] = (),
    serves: Sequence[str] = (),
    tokens: Sequence[str] = (),
    watches: Sequence[str] = (),
) -> list[dict]:
    """The allow rules of one role. Ingress is what the router accepts from the role's session, egress what it
    forwards to it; each capability needs both halves (a subscriber is declared in, its samples go out)."""
    rules = []
    if writes:  # publish; the router tells it who subscribes, or a zenoh 1.x client publishes nothing
        # (write-side filtering): the subscribers' key expressions are wildcards such as FLEET/robot/*/status,
        # not included in the writer's own keys, so the writer learns of every subscription in the fleet
        # (key expressions only, no data)
        rules += [
            _rule(f"{prefix}-write", ["put", "delete"], ["ingress"], writes),
            _rule(f"{prefix}-write-matching", ["declare_subscriber"], ["egress"], ["*/**"]),
        ]
    if reads:  # subscribe and receive
        rules += [
            _rule(f"{prefix}-read", ["declare_subscriber"], ["ingress"], reads),
            _rule(f"{prefix}-read-data", ["put", "delete"], ["egress"], reads),
        ]
    if asks:  # query a queryable and receive its replies
        rules += [
            _rule(f"{prefix}-ask", ["query"], ["ingress"], asks),
            _rule(f"{prefix}-ask-replies", ["reply", "declare_queryable"], ["egress"], asks),
        ]
    if serves:  # declare a queryable, receive queries, reply
        rules += [
            _rule(f"{prefix}-serve", ["declare_queryable", "reply"], ["ingress"], serves),
            _rule(f"{prefix}-serve-queries", ["query"], ["egress"], serves),
        ]
    if tokens:  # its own presence
        rules += [_rule(f"{prefix}-token", ["liveliness_token"], ["ingress"], tokens)]
    if watches:  # others' presence
        rules += [
            _rule(
                f"{prefix}-watch", ["declare_liveliness_subscriber", "liveliness_query"], ["ingress"], watches
            ),
            _rule(f"{prefix}-watch-tokens", ["liveliness_token"], ["egress"], watches),
        ]
    return rules


def access_control(robots: Sequence[str]) -> dict:
    """The field ACL: default deny, each role only its keys (shared/keys.py), routers forward everything."""
    all_msgs = [
        "put",
        "delete",
        "declare_subscriber",
        "query",
        "reply",
        "declare_queryable",
        "liveliness_token",
        "liveliness_query",
        "declare_liveliness_subscriber",
    ]
    rules: list[dict] = [_rule("router-mesh", all_msgs, ["ingress", "egress"], ["**"])]
    rules += _role_rules(
        "coordinator",
        writes=["*/robot/*/task", "*/robot/*/ack", "*/map/update", "*/mission/state", "*/event"],
        reads=[f"*/robot/*/{t}" for t in ("pose", "trace", "status", "path", "detection", "track")],
        serves=["*/map/snapshot", "*/mission/state"],
        tokens=["*/alive/coordinator"],
        watches=["*/alive/**"],
    )
    rules += _role_rules(
        "viewer",
        reads=["*/**"],
        asks=["*/**"],
        tokens=["*/alive/viewer"],
        watches=["*/alive/**"],
    )
    rules += _role_rules(
        "sim",
        writes=["*/robot/*/telemetry", "*/sim/truth", "*/event"],
        reads=["*/robot/*/cmd", "*/mission/state"],
        serves=["*/sim/world", "*/sim/hil/*"],
        tokens=["*/alive/sim"],
        watches=["*/alive/**"],
    )
    # what every robot may do, whichever it is: read the fleet's map, mission and the others' poses (to keep
    # clear of them), log events, watch the services
    rules += _role_rules(
        "robots",
        writes=["*/event"],
        reads=["*/map/update", "*/mission/state", "*/robot/*/pose"],
        asks=["*/map/snapshot", "*/mission/state"],
        watches=["*/alive/coordinator", "*/alive/sim"],
    )
    # A router that dialled another one knows it by its TLS certificate only (usrpwd authenticates the dialling
    # side to the listening one, not back), so the router subject is the certificate's common name alone; every
    # session a router accepts has passed usrpwd anyway.
    subjects: list[dict] = [{"id": ROUTER_ROLE, "cert_common_names": [ROUTER_ROLE]}]
    subjects += [{"id": r, "cert_common_names": [r], "usernames": [r]} for r in SERVICE_ROLES]
    policies: list[dict] = [{"id": ROUTER_ROLE, "rules": ["router-mesh"], "subjects": [ROUTER_ROLE]}]
    for r in SERVICE_ROLES:
        policies.append(
            {"id": r, "rules": [x["id"] for x in rules if x["id"].startswith(f"{r}-")], "subjects": [r]}
        )
    common = [x["id"] for x in rules if x["id"].startswith("robots-")]
    for rid in robots:
        role = robot_role(rid)
        own = _role_rules(
            role,
            writes=[f"*/robot/{rid}/{t}" for t in ROBOT_WRITES],
            reads=[f"*/robot/{rid}/{t}" for t in ROBOT_READS],
            tokens=[f"*/alive/robot/{rid}"],
        )
        rules += own
        subjects.append({"id": role, "cert_common_names": [role], "usernames": [role]})
        policies.append({"id": role, "rules": [*common, *(x["id"] for x in own)], "subjects": [role]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


# -- config text ----------------------------------------------------------------------------------------------


def _j(value) -> str:
    return json.dumps(value)


def _acl_text(acl: dict) -> str:
    """The ACL as JSON5 text, one rule, subject or policy a line."""
    lines = [
        "{",
        f"    enabled: {_j(acl['enabled'])},",
        f"    default_permission: {_j(acl['default_permission'])},",
    ]
    for part in ("rules", "subjects", "policies"):
        lines.append(f"    {part}: [")
        lines += [f"      {_j(item)}," for item in acl[part]]
        lines.append("    ],")
    lines.append("  }")
    return "\n".join(lines)


def router_config_text(
    robots: Sequence[str] = DEFAULT_ROBOTS,
    *,
    cert_dir: str = DEFAULT_DIR,
    password: str = PLACEHOLDER_PASSWORD,
    timing: LinkTiming = LinkTiming(),
) -> str:
    """The field router's JSON5, every choice commented."""
    d = cert_dir.rstrip("/")
    acl = _acl_text(access_control(robots))
    return f"""// Field router of the Demining Swarm: one per host (base station, each robot host, the simulator host).
// Generated by `swarm certs` (services/certs.py) for robots {", ".join(robots)}; regenerate it when the fleet changes
// (the access-control list names every robot). Start with:
//   swarm router --zenoh-config {d}/router.json5 --listen tls/0.0.0.0:7447 [--connect tls/BASE:7447]
{{
  mode: "router",
  // TLS only: no plain tcp/udp endpoint exists, so a stranger's session cannot even be opened.
  listen: {{ endpoints: ["tls/0.0.0.0:{DEFAULT_PORT}"] }},
  connect: {{
    endpoints: [],
    // keep retrying a router that is down (a robot host rebooting, a radio out of range), every 0.5 s at first
    retry: {{ period_init_ms: {timing.connect_retry_ms}, period_max_ms: 4000, period_increase_factor: 2 }},
  }},
  scouting: {{
    // multicast scouting would announce the fleet to anyone on the radio network and mix fleets: off
    multicast: {{ enabled: false }},
    // gossip lets the routers learn of each other's endpoints through the ones they are given
    gossip: {{ enabled: true }},
  }},
  transport: {{
    // only TLS links are opened or accepted
    link: {{
      protocols: ["tls"],
      tx: {{
        // A lost robot (host) must be noticed within 3 s: a link with no traffic for `lease` ms is closed and
        // its liveliness tokens are dropped (DELETE at the coordinator). 2 s leaves 1 s for the undeclaration to
        // travel, while one lost keep-alive (below) does not close a healthy link. Zenoh's default is 10 s.
        lease: {timing.lease_ms},
        // keep-alives per lease: one every {timing.lease_ms // timing.keep_alive} ms when a link is otherwise idle, so three can be
        // lost (radio loss, TCP retransmission) before the lease expires
        keep_alive: {timing.keep_alive},
      }},
      tls: {{
        // the fleet's own CA: only certificates it signed are accepted, in both directions
        root_ca_certificate: {_j(d + "/ca.pem")},
        listen_certificate: {_j(d + "/router.pem")},
        listen_private_key: {_j(d + "/router.key")},
        // mTLS: every client and router must present a certificate of the fleet CA; its common name is its role
        enable_mtls: true,
        // a router connecting to another one presents the router certificate
        connect_certificate: {_j(d + "/router.pem")},
        connect_private_key: {_j(d + "/router.key")},
        // the router certificate names the hosts it runs on (swarm certs --host): check it
        verify_name_on_connect: true,
        // a certificate that expires closes its links instead of living on
        close_link_on_expiration: true,
      }},
    }},
    unicast: {{
      // a link that has not finished its TLS + auth handshake in 10 s is dropped (a half-open probe); shorter
      // limits made loaded robot hosts (2 cores, a handshake starved of CPU) fail their redials after a heal
      open_timeout: {timing.open_timeout_ms},
      accept_timeout: {timing.open_timeout_ms},
    }},
    auth: {{
      // user/password on top of mTLS: the username must match the certificate's role (ACL subjects below);
      // usrpwd.txt holds one `user:password` per line (0600); user/password here are for router-to-router links
      usrpwd: {{
        user: "{ROUTER_ROLE}",
        password: {_j(password)},
        dictionary_file: {_j(d + "/usrpwd.txt")},
      }},
    }},
  }},
  // no admin space: nothing about the router to read or write remotely
  adminspace: {{ enabled: false }},
  // Access control: deny by default. A subject is a role: certificate common name AND username must both match
  // (a router: its certificate alone, see below).
  // Ingress is what the router accepts from a session, egress what it forwards to it. Each robot may publish only
  // under its own FLEET/robot/ID/ keys and announce only its own FLEET/alive/robot/ID; the coordinator publishes
  // tasks, acks, the map, the mission state and events; the simulator telemetry and ground truth; the viewer
  // only reads. Routers forward everything among themselves (each router applies this same list to its clients).
  access_control: {acl},
}}
"""


_CLIENT_CONNECT = {
    "robot": "tls/localhost:7447",
    "coordinator": "tls/localhost:7447",
    "viewer": "tls/localhost:7447",
    "sim": "tls/localhost:7447",
}


def client_config_text(
    role: str,
    *,
    cert_dir: str = DEFAULT_DIR,
    password: str = PLACEHOLDER_PASSWORD,
    timing: LinkTiming = LinkTiming(),
) -> str:
    """The field client JSON5 of one role (its certificate, its credentials, the field lease)."""
    kind = role_kind(role)
    if kind == "router":
        raise ValueError("the router's config is router_config_text()")
    d = cert_dir.rstrip("/")
    return f"""// Field client config of role {role} (Demining Swarm). Generated by `swarm certs` (services/certs.py).
// It connects to the router of its own host; pass --connect tls/HOST:7447 to use another one.
//   swarm {"agent --robot " + role[6:] if kind == "robot" else kind} --zenoh-config {d}/{role}.json5
{{
  mode: "client",
  connect: {{
    endpoints: [{_j(_CLIENT_CONNECT[kind])}],
    // a client whose router is gone keeps trying to reach it (a router restart, kill -9) instead of giving up
    timeout_ms: -1,
    exit_on_failure: false,
    retry: {{ period_init_ms: {timing.connect_retry_ms}, period_max_ms: 4000, period_increase_factor: 2 }},
  }},
  // never scout: the router is named above
  scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }},
  transport: {{
    link: {{
      protocols: ["tls"],
      // the same lease as the routers: the router notices this client gone within {timing.lease_ms / 1000:g} s
      tx: {{ lease: {timing.lease_ms}, keep_alive: {timing.keep_alive} }},
      tls: {{
        root_ca_certificate: {_j(d + "/ca.pem")},
        // mTLS: present this certificate; its common name ({role}) is the ACL subject of this client
        enable_mtls: true,
        connect_certificate: {_j(f"{d}/{role}.pem")},
        connect_private_key: {_j(f"{d}/{role}.key")},
        verify_name_on_connect: true,
        close_link_on_expiration: true,
      }},
    }},
    unicast: {{ open_timeout: {timing.open_timeout_ms} }},
    // the username must equal the certificate's common name, or the ACL gives this session nothing
    auth: {{ usrpwd: {{ user: {_j(role)}, password: {_j(password)} }} }},
  }},
}}
"""


# -- the command ----------------------------------------------------------------------------------------------


def _read_dictionary(path: Path) -> dict[str, str]:
    out: dict[str, str] = {}
    if path.exists():
        for line in path.read_text().splitlines():
            user, sep, pwd = line.partition(":")
            if sep and user.strip():
                out[user.strip()] = pwd.strip()
    return out


def _write(path: Path, data: bytes | str, *, secret: bool) -> None:
    raw = data.encode() if isinstance(data, str) else data
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600 if secret else 0o644)
    with os.fdopen(fd, "wb") as f:
        f.write(raw)
    os.chmod(path, 0o600 if secret else 0o644)


def run(
    out_dir: str | os.PathLike,
    roles: Iterable[str] | None = None,
    *,
    robots: Iterable[str] = DEFAULT_ROBOTS,
    hosts: Iterable[str] = (),
    valid_days: int = 365,
    overwrite: bool = False,
    timing: LinkTiming = LinkTiming(),
    now: dt.datetime | None = None,
) -> dict:
    """Write a development CA, a certificate and key per role, usrpwd.txt and the field configs into `out_dir`.

    roles: the roles to issue (default: router, coordinator, viewer, sim and robot-ID for each of `robots`);
    robots: the fleet's robot ids, named by the router's access-control list; hosts: extra DNS names or IP
    addresses of the router hosts (added to localhost, 127.0.0.1 and ::1 in the router certificate).
    An existing CA, certificate or password is kept unless `overwrite` (so adding a robot keeps the others).
    Returns a summary: {"dir", "ca", "roles": {role: {"cert", "key", "config", "user"}}, "router_config"}.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    robots = list(robots)
    chosen = list(roles) if roles is not None else all_roles(robots)
    for r in chosen:
        role_kind(r)
    for rid in robots:
        role_kind(robot_role(rid))  # validates the id through the role name
    now = now or dt.datetime.now(dt.UTC)
    ca_pem, ca_key_path = out / "ca.pem", out / "ca.key"
    if overwrite or not (ca_pem.exists() and ca_key_path.exists()):
        ca_key, ca_cert = make_ca("Demining Swarm development CA", now=now, valid_days=valid_days)
        _write(ca_key_path, _key_pem(ca_key), secret=True)
        _write(ca_pem, ca_cert.public_bytes(serialization.Encoding.PEM), secret=False)
        overwrite = True  # a new CA invalidates every certificate signed by the old one
    else:
        loaded = serialization.load_pem_private_key(ca_key_path.read_bytes(), password=None)
        if not isinstance(loaded, ec.EllipticCurvePrivateKey):
            raise ValueError(f"{ca_key_path}: expected an EC private key")
        ca_key, ca_cert = loaded, x509.load_pem_x509_certificate(ca_pem.read_bytes())
    dict_path = out / "usrpwd.txt"
    passwords = {} if overwrite else _read_dictionary(dict_path)
    router_hosts = [*DEFAULT_HOSTS, *(h for h in hosts if h not in DEFAULT_HOSTS)]
    summary: dict = {"dir": str(out), "ca": str(ca_pem), "roles": {}}
    for role in chosen:
        cert_path, key_path = out / f"{role}.pem", out / f"{role}.key"
        if overwrite or not (cert_path.exists() and key_path.exists()):
            sans = router_hosts if role == ROUTER_ROLE else [role]
            key, cert = issue(role, sans, ca_key, ca_cert, now=now, valid_days=valid_days)
            _write(key_path, _key_pem(key), secret=True)
            _write(cert_path, cert.public_bytes(serialization.Encoding.PEM), secret=False)
        passwords.setdefault(role, secrets.token_urlsafe(18))
        entry = {"cert": str(cert_path), "key": str(key_path), "user": role}
        if role != ROUTER_ROLE:
            cfg = out / f"{role}.json5"
            _write(
                cfg,
                client_config_text(role, cert_dir=str(out), password=passwords[role], timing=timing),
                secret=True,
            )
            entry["config"] = str(cfg)
        summary["roles"][role] = entry
    _write(dict_path, "".join(f"{u}:{p}\n" for u, p in sorted(passwords.items())), secret=True)
    router_cfg = out / "router.json5"
    _write(
        router_cfg,
        router_config_text(
            robots,
            cert_dir=str(out),
            password=passwords.get(ROUTER_ROLE, PLACEHOLDER_PASSWORD),
            timing=timing,
        ),
        secret=True,
    )
    summary["router_config"] = str(router_cfg)
    summary["usrpwd"] = str(dict_path)
    return summary


def render_deploy_files(deploy_dir: str | os.PathLike) -> list[Path]:
    """(Re)write deploy/zenoh's field configs: the default robots, the default directory, placeholder passwords."""
    d = Path(deploy_dir)
    files = {d / "router-field.json5": router_config_text()}
    for kind in ("robot", *SERVICE_ROLES):
        role = robot_role(DEFAULT_ROBOTS[0]) if kind == "robot" else kind
        files[d / f"client-{kind}.json5"] = client_config_text(role)
    for path, text in files.items():
        path.write_text(text)
    return list(files)
