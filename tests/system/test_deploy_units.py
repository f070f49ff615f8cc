"""deploy/systemd: every unit parses, and every option its ExecStart passes to `swarm` exists."""

from __future__ import annotations

import configparser
import re
import shlex
from pathlib import Path

import pytest
from typer.testing import CliRunner

from services.cli import app

UNITS = sorted((Path(__file__).resolve().parents[2] / "deploy" / "systemd").glob("*.service"))


def _unit(path: Path) -> configparser.ConfigParser:
    cp = configparser.ConfigParser(strict=False, interpolation=None)
    cp.optionxform = str  # systemd keys are case-sensitive
    cp.read_string(path.read_text())
    return cp


def test_the_units_exist() -> None:
    names = {p.name for p in UNITS}
    assert {"swarm-router.service", "swarm-coordinator.service", "swarm-agent@.service"} <= names


@pytest.mark.parametrize("path", UNITS, ids=[p.name for p in UNITS])
def test_unit_is_well_formed(path: Path) -> None:
    cp = _unit(path)
    assert {"Unit", "Service", "Install"} <= set(cp.sections())
    assert cp["Unit"].get("Description")
    assert cp["Service"].get("ExecStart", "").startswith("/")


@pytest.mark.parametrize("path", [p for p in UNITS if "swarm " in p.read_text()], ids=lambda p: p.name)
def test_execstart_options_exist(path: Path) -> None:
    cmd = shlex.split(_unit(path)["Service"]["ExecStart"])
    sub = cmd[1]
    options = [a for a in cmd[2:] if a.startswith("--")]
    help_text = CliRunner().invoke(app, [sub, "--help"], terminal_width=200).output
    for opt in options:
        assert re.search(rf"{re.escape(opt)}\b", help_text), f"{path.name}: `swarm {sub}` has no {opt}"
    if sub != "router":
        assert "--zenoh-config" in options, "every service runs with its role's field config"
