"""A whole navigate mission with robot r2 replaced by the real firmware in simavr (`swarm sim --hil r2=ELF`).

Every service is a process on a real router. The simulator moves r2 from the wheel speeds of the harness's motor
model and feeds r2's true ranges and metal to the firmware's pins; r2's agent talks to the firmware over the
harness's pty (`--link serial:PTY`) and sees only the firmware's telemetry. An unknown post beside r2's path
(not on it) is seen by the firmware's left HC-SR04: the agent's obstacle report lands on the post, which holds
only if the echo pulses the harness made from the simulator's range had the right width.

And a whole sweep mission of the default profile (the weave) with its one robot on the firmware.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import pytest

from services.robot_agent.serial_link import SerialLink
from services.sim.core import SimCore
from services.sim.hil_bridge import (
    EVENT_KIND,
    FirmwareRobot,
    harness_ranges,
    hil_key,
    mean_wheel_speeds,
    parse_hil_option,
)
from shared.bus import Bus, BusError
from shared.kinematics import uw_from_wheels
from shared.messages import Detection, Event, MissionState, Pose, SimTruth, Status, Telemetry, Trace
from shared.scenario import load_scenario
from tests.conftest import REPO
from tests.hil.conftest import ELF

MISSION_DEADLINE_S = 90.0  # wall clock; the mission takes about 20 s of it
START_DEADLINE_S = 30.0
POSE_MARGIN_M = 0.06  # odometry (Euler on the firmware's measured speeds) against the true arc motion, and the
# firmware's 100 ms wheel PID, which rings (see firmware/README.md): r2 may weave and end a few cm off
POST = (0.455, 0.925, 0.03)  # x, y, radius (m): beside r2's lane (y = 0.755), 0.08 m from its left rim
REPORT_MARGIN_M = 0.01  # odometry, the sensor's ray, the firmware's echo timing

SCENARIO = f"""
# the thesis arena (field, known obstacles, mines), two robots, goals 0.6 m straight ahead
name = "hil-navigate"

[field]
origin = [0.0, 0.0]
width = 1.8
height = 1.5
cell = 0.01

[[obstacles]]
x = 0.9
y = 1.2
radius = 0.06
known = true

[[obstacles]]
x = 1.45
y = 0.35
width = 0.2
height = 0.1
known = true

[[obstacles]]
x = {POST[0]}
y = {POST[1]}
radius = {POST[2]}
known = false

[[mines]]
x = 0.8
y = 0.6

[[mines]]
x = 1.3
y = 0.9

[[mines]]
x = 0.45
y = 1.1

[[robots]]
id = "r1"
start = [0.155, 0.155, 0.0]
goal = [0.755, 0.155]

[[robots]]
id = "r2"
start = [0.155, 0.755, 0.0]
goal = [0.755, 0.755]

[mission]
kind = "navigate"
planner = "astar"
"""


class Recorder:
    """Every message of some kinds, kept in arrival order, with a condition to wait on."""

    def __init__(self, bus: Bus):
        self.cond = threading.Condition()
        self.got: dict[str, list] = {}
        self.bus = bus

    def record(self, name: str, key: str, cls) -> None:
        self.got[name] = []

        def on_msg(msg, _key: str) -> None:
            with self.cond:
                self.got[name].append(msg)
                self.cond.notify_all()

        self.bus.subscribe(key, cls, on_msg)

    def wait(self, predicate, timeout_s: float, what: str):
        with self.cond:
            ok = self.cond.wait_for(predicate, timeout=timeout_s)
        assert ok, f"{what} within {timeout_s} s; got {[(k, len(v)) for k, v in self.got.items()]}"


def _left_range(scn, pose) -> float:
    """The true range the simulator gives r2's left sensor at this pose (a core started there)."""
    robots = tuple(replace(r, start=(pose.x, pose.y, pose.phi)) if r.id == "r2" else r for r in scn.robots)
    core = SimCore(replace(scn, robots=robots))
    return core.sensor_inputs("r2")[0][1]


def _query_hil(bus: Bus, robot: str, timeout_s: float) -> dict:
    """The simulator's answer on FLEET/sim/hil/ROBOT (retried until the queryable is routed)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            ev = bus.get_one(hil_key(bus.keys, robot), Event, timeout_s=1.0)
            assert ev.kind == EVENT_KIND and ev.robot == robot
            return json.loads(ev.text)
        except BusError:
            if time.monotonic() >= deadline:
                raise


def test_navigate_mission_with_r2_on_the_firmware(firmware_built, services, bus: Bus, tmp_path: Path):
    t0 = time.monotonic()
    path = tmp_path / "hil-navigate.toml"
    path.write_text(SCENARIO)
    scn = load_scenario(path)
    k = bus.keys
    rec = Recorder(bus)
    rec.record("state", k.mission_state, MissionState)
    rec.record("truth", k.sim_truth, SimTruth)
    rec.record("events", k.event, Event)
    rec.record("r2_telemetry", k.robot("r2", "telemetry"), Telemetry)
    rec.record("r1_telemetry", k.robot("r1", "telemetry"), Telemetry)
    rec.record("r2_trace", k.robot("r2", "trace"), Trace)
    rec.record("r2_status", k.robot("r2", "status"), Status)
    rec.record("r2_detection", k.robot("r2", "detection"), Detection)
    rec.record("r1_pose", k.robot("r1", "pose"), Pose)
    rec.record("r2_pose", k.robot("r2", "pose"), Pose)

    coord = services("coordinator", "coordinator", "--scenario", str(path))
    sim = services("sim", "sim", "--scenario", str(path), "--hil", f"r2={ELF}")
    bus.wait_alive(k.alive("sim"), timeout_s=START_DEADLINE_S)
    hil = _query_hil(bus, "r2", START_DEADLINE_S)
    assert hil["serial3"].startswith("/dev/"), hil
    assert hil["steps"] == 0  # paused until every agent is up
    agents = [
        services("agent-r1", "agent", "--robot", "r1", "--scenario", str(path)),
        services(
            "agent-r2",
            "agent",
            "--robot",
            "r2",
            "--scenario",
            str(path),
            "--link",
            f"serial:{hil['serial3']}",
        ),
    ]

    rec.wait(
        lambda: any(m.done for m in rec.got["state"]),
        MISSION_DEADLINE_S,
        f"mission not done (sim log: {sim.logs()[-1500:]})",
    )
    done = next(m for m in rec.got["state"] if m.done)
    assert done.goals_reached == 2, done
    assert sim.proc.wait(timeout=15.0) == 0, sim.logs()  # the simulator stops with the mission
    for svc in (coord, *agents):
        assert svc.proc.poll() is None, f"{svc.args[0]} died: {svc.logs()}"

    # the firmware ran the whole mission, its UART busy both ways, no crash, no reset, every answer on time
    m = re.search(r"r2 firmware final (\{.*\})", sim.logs())
    assert m, sim.logs()
    final = json.loads(m.group(1))
    assert final["crashed"] is False and final["unexpected_resets"] == 0, final
    assert final["uart3"]["tx"] > 80 * final["tick"]["count"] > 0, final  # a telemetry line per tick
    assert final["uart3"]["rx"] > 20 * final["tick"]["count"], final  # a command line per telemetry
    assert final["uart3"]["dropped"] == 0, final
    assert final["late_answers"] == 0, final
    ticks = rec.got["truth"][-1].tick
    assert abs(final["steps"] - ticks) <= 1, (final["steps"], ticks)

    # r2's agent lived on the firmware's telemetry: no simulated telemetry for it, a trace per firmware tick
    assert not rec.got["r2_telemetry"], "the simulator published simulated telemetry for the firmware robot"
    assert len(rec.got["r1_telemetry"]) >= ticks
    traces = rec.got["r2_trace"]
    assert len(traces) >= 0.9 * final["tick"]["count"], (len(traces), final["tick"])
    assert max(t.tick for t in traces) <= final["tick"]["count"] + 1  # the firmware's own sequence numbers
    top = max(max(abs(t.wheel_l_radps), abs(t.wheel_r_radps)) for t in traces)
    assert top > 1.0, "the firmware never reported turning wheels"
    assert any(s.goals_reached == 1 and s.link_ok for s in rec.got["r2_status"]), rec.got["r2_status"][-3:]

    # r2's true pose, moved by the harness's motor model, ended with its point h (the detector) at its goal
    tol = scn.mission.goal_tolerance_m
    for r in scn.robots:
        truth = next(t for t in rec.got["truth"][-1].robots if t.robot == r.id)
        a = scn.profile(r).detector_offset_m
        hx, hy = truth.x + a * math.cos(truth.phi), truth.y + a * math.sin(truth.phi)
        err = math.hypot(hx - r.goal[0], hy - r.goal[1])
        odo = rec.got[f"{r.id}_pose"][-1]
        print(r.id, "truth", truth, "h", (hx, hy), "odometry", odo)
        assert err <= tol + POSE_MARGIN_M, (
            f"{r.id}'s point h ended {err:.3f} m from its goal {r.goal}: {truth}"
        )

    # the post beside the lane, seen by the firmware's left sensor as r2 drove past it: the range the firmware
    # measured (the first report's distance from r2's true sensor position, less the sample disc's radius) is
    # one the simulator gave the harness for a pose of r2 at most two ticks before the report (a reading is up
    # to a tick old, the answer another). A wrong echo width scales it and fails.
    obstacles = [d for d in rec.got["r2_detection"] if d.kind == "obstacle"]
    assert obstacles, "the firmware's range readings never showed the post beside r2's lane"
    prof = scn.profile(scn.robot("r2"))
    first = obstacles[0]
    truths = {t.tick: next(r for r in t.robots if r.robot == "r2") for t in rec.got["truth"]}
    n = round(first.stamp_s / prof.control_period_s)
    pose = truths[n]
    side = pose.phi + math.pi / 2  # the left sensor's axis
    sx, sy = pose.x + prof.body_radius_m * math.cos(side), pose.y + prof.body_radius_m * math.sin(side)
    measured_m = math.hypot(first.x - sx, first.y - sy) - prof.obstacle_sample_radius_m
    given = [r for r in (_left_range(scn, truths[i]) for i in range(n - 3, n + 1) if i in truths) if r > 0]
    assert given, f"the simulator gave no left range near tick {n}: {first}"
    lo, hi = min(given) - REPORT_MARGIN_M, max(given) + REPORT_MARGIN_M
    assert lo <= measured_m <= hi, (
        f"the firmware measured {measured_m:.3f} m to the post, given {given}: {first}"
    )
    print(
        f"HIL mission: {ticks} ticks, worst firmware tick {final['tick'].get('work_max_cycles')} cycles, "
        f"post at {measured_m:.3f} m (given {given}), {time.monotonic() - t0:.1f} s wall"
    )


BRIDGE_SCENARIO = """
name = "hil-bridge"

[field]
origin = [0.0, 0.0]
width = 1.8
height = 1.5
cell = 0.01

[[obstacles]]
x = 0.3
y = 0.6
radius = 0.05

[[obstacles]]
x = 0.9
y = 0.2
radius = 0.05

[[obstacles]]
x = 0.05
y = 0.2
radius = 0.03

[[obstacles]]
x = 0.3
y = 0.04
radius = 0.03

[[mines]]
x = 0.37
y = 0.2

[[robots]]
id = "r1"
start = [0.3, 0.2, 0.0]
"""
RANGE_TOL_M = 0.005  # the firmware times echoes with micros() (4 us on the Mega, 0.7 mm) and sends mm


def test_bridge_feeds_the_firmware_pins_and_moves_the_body(firmware_built, tmp_path: Path):
    """SimCore + FirmwareRobot alone: the firmware reports the simulator's true ranges and metal (so the echo
    pulses and the detector input were right), and the body moves exactly what the firmware's encoders count."""
    path = tmp_path / "bridge.toml"
    path.write_text(BRIDGE_SCENARIO)
    scn = load_scenario(path).resolved()
    prof = scn.profile(scn.robots[0])
    core = SimCore(scn)
    fw = FirmwareRobot("r1", ELF, prof)
    link = SerialLink(fw.serial3, "r1", prof)
    seen: list[tuple[tuple[float, ...], bool, Telemetry]] = []
    speed_mps = 0.1
    try:
        for k in range(30):
            ranges, metal = core.sensor_inputs("r1")
            wl, wr = fw.step(ranges, metal)
            core.set_wheel_override("r1", wl, wr)
            tel = link.read_telemetry(timeout_s=2.0)
            if tel is not None:
                seen.append((ranges, metal, tel))
                link.send_command(speed_mps if k >= 8 else 0.0, 0.0)  # as the agent: an answer per telemetry
            assert fw.wait_answer(2.0), f"tick {k}: the answer never reached the firmware's UART"
            core.step()
        enc = fw.last["enc"]
    finally:
        link.close()
        fw.close()

    # standing still over the mine, by the post: every range as the simulator has it, metal reported
    ranges, metal, tel = seen[6]
    assert metal and tel.metal and tel.metal_level >= 0.5, (metal, tel)
    assert all(r > 0 for r in ranges), ranges  # a post on every side: four echoes
    for sim_r, fw_r in zip(ranges, tel.ranges_m, strict=True):
        assert abs(fw_r - sim_r) <= RANGE_TOL_M, (ranges, tel.ranges_m)
    assert abs(ranges[1] - (0.6 - 0.05 - 0.2 - prof.body_radius_m)) <= 0.002  # the post on the left
    # driven off the mine: the firmware says no metal, and its front range follows the body to the post ahead
    still = seen[6][0][0]
    ranges, metal, tel = seen[-1]
    assert not metal and not tel.metal, (metal, tel)
    assert abs(tel.ranges_m[0] - ranges[0]) <= RANGE_TOL_M + speed_mps * prof.control_period_s, (ranges, tel)
    assert still - ranges[0] > 0.1, (still, ranges)
    assert abs(tel.wheel_l_radps - speed_mps / prof.wheel_radius_m) <= 0.1 * speed_mps / prof.wheel_radius_m

    # the body moved what the encoders counted (mean of both wheels), straight ahead
    truth = core.truth().robots[0]
    counted_m = (enc[0] + enc[1]) / 2 * 2 * math.pi * prof.wheel_radius_m / prof.encoder_counts_per_rev
    assert counted_m > 0.1
    assert abs((truth.x - 0.3) - counted_m) <= 0.002, (truth, counted_m)
    assert abs(truth.y - 0.2) <= 0.005 and abs(truth.phi) <= 0.05, truth


def test_hil_option_and_pure_helpers():
    assert parse_hil_option("r2=firmware/build/avr/robot.elf") == ("r2", "firmware/build/avr/robot.elf")
    for bad in ("r2", "=x.elf", "r2=", ""):
        try:
            parse_hil_option(bad)
        except ValueError:
            continue
        raise AssertionError(f"{bad!r} accepted")
    assert harness_ranges([0.5, 0.0, math.nan]) == [0.5, 0.0, 0.0, 0.0]
    wl, wr = mean_wheel_speeds((0, 0), (1206, -603), counts_per_rev=1206, dt_s=0.1)
    assert math.isclose(wl, 2 * math.pi / 0.1) and math.isclose(wr, -math.pi / 0.1)


def test_sim_refuses_an_unknown_hil_robot_or_a_missing_elf(firmware_built, tmp_path: Path):
    for hil, expect in (
        ("r9=" + str(ELF), "no robot 'r9'"),
        ("r1=" + str(tmp_path / "none.elf"), "no firmware ELF"),
    ):
        out = subprocess.run(
            [sys.executable, "-m", "services.cli", "sim", "--hil", hil, "--connect", "tcp/127.0.0.1:1"],
            cwd=REPO,
            capture_output=True,
            timeout=60,
            text=True,
        )
        assert out.returncode == 2 and expect in out.stderr, (out.returncode, out.stderr[-2000:])


SWEEP_SCENARIO = """
# a small field swept by one robot, r1, on the real firmware: the default profile weaves
name = "hil-sweep"

[field]
origin = [0.0, 0.0]
width = 0.6
height = 0.45
cell = 0.01

[[mines]]
x = 0.33
y = 0.22

[[robots]]
id = "r1"
start = [0.1, 0.1, 0.0]

[mission]
kind = "sweep"
planner = "astar"
"""
SWEEP_DEADLINE_S = 600.0  # wall clock: the mission took 269 s of simulated time in 162 s (in-process, on the
# simulator's modelled firmware, the same field took 219-427 s on seeds 0-2)


@pytest.mark.timeout(SWEEP_DEADLINE_S + 120)
def test_weaving_sweep_with_the_robot_on_the_firmware(firmware_built, services, bus: Bus, tmp_path: Path):
    """A whole sweep mission of the default profile (the weave: the heading swinging 50 degrees each side in a
    1.6 s sine while the body creeps on over swept ground) with its only robot on the real firmware in simavr:
    the mission ends with the field covered, the mine found, no collision and no mine run over, the firmware
    having run every tick (no crash, no reset, no late answer) and swung its heading both ways."""
    t0 = time.monotonic()
    path = tmp_path / "hil-sweep.toml"
    path.write_text(SWEEP_SCENARIO)
    scn = load_scenario(path)
    k = bus.keys
    rec = Recorder(bus)
    rec.record("state", k.mission_state, MissionState)
    rec.record("truth", k.sim_truth, SimTruth)
    rec.record("trace", k.robot("r1", "trace"), Trace)
    rec.record("detection", k.robot("r1", "detection"), Detection)

    coord = services("coordinator", "coordinator", "--scenario", str(path))
    sim = services("sim", "sim", "--scenario", str(path), "--hil", f"r1={ELF}")
    bus.wait_alive(k.alive("sim"), timeout_s=START_DEADLINE_S)
    hil = _query_hil(bus, "r1", START_DEADLINE_S)
    agent = services("agent-r1", "agent", "--robot", "r1", "--scenario", str(path),
                     "--link", f"serial:{hil['serial3']}")
    rec.wait(lambda: any(m.done for m in rec.got["state"]), SWEEP_DEADLINE_S,
             f"sweep not done (sim log: {sim.logs()[-1500:]}; agent log: {agent.logs()[-1500:]})")
    done = next(m for m in rec.got["state"] if m.done)
    assert sim.proc.wait(timeout=15.0) == 0, sim.logs()
    for svc in (coord, agent):
        assert svc.proc.poll() is None, f"{svc.args[0]} died: {svc.logs()}"
    m = re.search(r"r1 firmware final (\{.*\})", sim.logs())
    assert m, sim.logs()
    final = json.loads(m.group(1))
    assert final["crashed"] is False and final["unexpected_resets"] == 0, final
    assert final["uart3"]["dropped"] == 0, final
    truth = rec.got["truth"][-1]
    # an answer that missed its tick's 2 s deadline leaves the firmware on the command before for that tick: one
    # in about 2000 ticks on the loaded CI machine (none in the two runs alone); more would be a stuck link
    assert final["late_answers"] <= max(1, truth.tick // 500), final
    prof = scn.profile(scn.robots[0])
    w = [uw_from_wheels(t.wheel_r_radps, t.wheel_l_radps, prof)[1] for t in rec.got["trace"]]
    print(f"HIL sweep: {truth.tick} ticks ({truth.stamp_s:.1f} s), coverage {done.coverage:.3f}, "
          f"{len(rec.got['detection'])} detections, collisions {truth.collisions}, run over {truth.mines_run_over}, "
          f"turn rate measured {min(w):.2f} to {max(w):.2f} rad/s, late answers {final['late_answers']}, "
          f"{time.monotonic() - t0:.1f} s wall")
    assert done.coverage >= scn.mission.coverage_target - 0.01, done
    assert truth.collisions == 0 and truth.mines_run_over == 0, truth
    mine = scn.mines[0]
    assert any(d.kind == "metal" and math.hypot(d.x - mine.x, d.y - mine.y) < 0.05 for d in rec.got["detection"]), \
        rec.got["detection"]
    # the weave: the firmware's measured turn rate swung both ways at the sine's rate (its peak 0.87 x 3.9 rad/s)
    assert max(w) > 2.0 and min(w) < -2.0, (max(w), min(w))
