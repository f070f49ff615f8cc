"""`swarm certs` (services/certs.py): the CA, the role certificates, the dictionary and the rendered configs."""

from __future__ import annotations

import stat
from pathlib import Path

import pytest
import zenoh
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec

from services import certs

REPO = Path(__file__).resolve().parents[2]


def test_deploy_files_are_the_rendered_configs(tmp_path: Path) -> None:
    """deploy/zenoh's field files are exactly what services/certs.py renders (edit the generator, not them)."""
    rendered = certs.render_deploy_files(tmp_path)
    for path in rendered:
        checked_in = REPO / "deploy" / "zenoh" / path.name
        assert checked_in.read_text() == path.read_text(), (
            f"{checked_in} differs from services/certs.py's output"
        )
        zenoh.Config.from_file(str(checked_in))  # zenoh itself accepts it


def test_run_issues_a_chain_zenoh_accepts(tmp_path: Path) -> None:
    out = certs.run(tmp_path, robots=("a1", "a2"), hosts=("10.77.0.1", "base.local"))
    assert set(out["roles"]) == {"router", "coordinator", "viewer", "sim", "robot-a1", "robot-a2"}
    ca = x509.load_pem_x509_certificate(Path(out["ca"]).read_bytes())
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    for role, files in out["roles"].items():
        cert = x509.load_pem_x509_certificate(Path(files["cert"]).read_bytes())
        cert.verify_directly_issued_by(ca)  # raises if not signed by the CA
        assert cert.subject.get_attributes_for_oid(x509.NameOID.COMMON_NAME)[0].value == role
        key_path = Path(files["key"])
        assert stat.S_IMODE(key_path.stat().st_mode) == 0o600
        if role != "router":
            zenoh.Config.from_file(files["config"])
            assert stat.S_IMODE(Path(files["config"]).stat().st_mode) == 0o600, "it holds a password"
    router = x509.load_pem_x509_certificate(Path(out["roles"]["router"]["cert"]).read_bytes())
    san = router.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "base.local" in san.get_values_for_type(x509.DNSName)
    assert "10.77.0.1" in {str(a) for a in san.get_values_for_type(x509.IPAddress)}
    users = dict(line.split(":", 1) for line in Path(out["usrpwd"]).read_text().split())
    assert set(users) == set(out["roles"]) and len(set(users.values())) == len(users)
    text = Path(out["router_config"]).read_text()
    assert '"robot-a1"' in text and '"robot-a2"' in text and "robot-r1" not in text
    zenoh.Config.from_file(out["router_config"])


def test_rerun_keeps_the_ca_and_passwords(tmp_path: Path) -> None:
    first = certs.run(tmp_path, robots=("r1",))
    ca_before = Path(first["ca"]).read_bytes()
    pwd_before = Path(first["usrpwd"]).read_text()
    second = certs.run(tmp_path, robots=("r1", "r2"))
    assert Path(second["ca"]).read_bytes() == ca_before
    after = dict(line.split(":", 1) for line in Path(second["usrpwd"]).read_text().split())
    before = dict(line.split(":", 1) for line in pwd_before.split())
    assert all(after[u] == p for u, p in before.items()) and "robot-r2" in after
    third = certs.run(tmp_path, robots=("r1",), overwrite=True)
    assert Path(third["ca"]).read_bytes() != ca_before


@pytest.mark.parametrize("role", ["robot-", "admin", "robot"])
def test_unknown_roles_are_refused(tmp_path: Path, role: str) -> None:
    with pytest.raises(ValueError, match="role"):
        certs.run(tmp_path, [role])


def test_keys_are_p256() -> None:
    key = certs._key()
    assert isinstance(key.curve, ec.SECP256R1)


def test_acl_names_each_robot_once() -> None:
    acl = certs.access_control(("r1", "r2", "r3"))
    ids = [r["id"] for r in acl["rules"]]
    assert len(ids) == len(set(ids)), "rule ids are unique"
    subjects = {s["id"] for s in acl["subjects"]}
    assert {"robot-r1", "robot-r2", "robot-r3", "coordinator", "viewer", "sim", "router"} == subjects
    every_rule = set(ids)
    for p in acl["policies"]:
        assert set(p["rules"]) <= every_rule and set(p["subjects"]) <= subjects
    own = next(r for r in acl["rules"] if r["id"] == "robot-r2-write")
    assert all("/robot/r2/" in k for k in own["key_exprs"])
    assert acl["default_permission"] == "deny"
