"""`swarm agent` as a process through the real router: a fake robot on a real pseudo-terminal speaking the product
protocol (shared/robot_protocol.py), and the outbox across a kill -9 against the coordinator and simulator
processes.
"""

from __future__ import annotations

import math
import os
import select
import signal
import sqlite3
import threading
import time
import tty
from pathlib import Path

import pytest

from shared import robot_protocol as rp
from shared.bus import Bus
from shared.kinematics import RobotProfile, limit_wheels, wheels_from_uw
from shared.messages import Detection, MapUpdate, MissionState, Pose, Status, SweptTrack, Task
from tests.recorder import Recorder

SERIAL_SCENARIO = """
name = "serial-small"
[field]
width = 1.0
height = 0.6
[[robots]]
id = "r1"
start = [0.15, 0.3, 0.0]
goal = [0.8, 0.3]
[mission]
kind = "navigate"
"""


class FakeRobot:
    """The robot's side of a real pty: a unicycle integrating the last velocity command, one telemetry line
    per control period, every host line decoded (the firmware's grammar) and kept with its arrival time."""

    def __init__(self, profile: RobotProfile):
        self.profile = profile
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        tty.setraw(self.master)
        self.path = os.ttyname(self.slave)
        self.lock = threading.Lock()
        self.commands: list[tuple[float, rp.Velocity | rp.Stop | rp.Ping | rp.SetParam]] = []
        self.rejected_lines = 0
        self.ticking = threading.Event()
        self.ticking.set()
        self.last_tick_s = 0.0
        self.ticks = 0
        self.garbage: bytes | None = None  # written, in chunks between ticks, while set
        self.x, self.y, self.phi = 0.15, 0.3, 0.0
        self.u = self.w = 0.0
        self._stop = threading.Event()
        self._splitter = rp.LineSplitter(rp.HOST_LINE_MAX_BYTES)
        self._thread = threading.Thread(target=self._loop, name="fake-robot", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        ts = self.profile.control_period_s
        t_next = time.monotonic()
        seq = 0
        while not self._stop.is_set():
            self._read_until(t_next)
            t_next += ts
            if self.garbage:
                chunk, self.garbage = self.garbage[:1000], self.garbage[1000:]
                # a line end after each burst, so the tick's own line arrives whole and the agent is still driven
                self._write(chunk + b"\n")
            if not self.ticking.is_set():
                continue
            with self.lock:
                u, w = self.u, self.w
            self.phi += ts * w
            self.x += ts * u * math.cos(self.phi)
            self.y += ts * u * math.sin(self.phi)
            wr, wl = wheels_from_uw(u, w, self.profile)
            seq += 1
            tel = rp.RobotTelemetry(
                seq,
                int(seq * ts * 1000),
                float(wl),
                float(wr),
                0,
                0,
                0,
                0,
                (0.0, 0.0, 0.0, 0.0),
                0.0,
                False,
                12.0,
                "connected",
                "active",
                0,
                0,
            )
            self._write(rp.encode_robot(tel))
            self.last_tick_s = time.monotonic()
            self.ticks += 1

    def _write(self, data: bytes) -> None:
        try:
            os.write(self.master, data)
        except OSError:
            self._stop.set()

    def _read_until(self, deadline: float) -> None:
        while not self._stop.is_set():
            left = deadline - time.monotonic()
            if left <= 0:
                return
            r, _, _ = select.select([self.master], [], [], left)
            if not r:
                continue
            try:
                data = os.read(self.master, 4096)
            except OSError:
                return
            now = time.monotonic()
            for line in self._splitter.feed(data):
                try:
                    msg = rp.decode_host(line)
                except rp.ProtocolError:
                    self.rejected_lines += 1
                    continue
                with self.lock:
                    self.commands.append((now, msg))
                    if isinstance(msg, rp.Velocity):
                        self.u, self.w = limit_wheels(msg.u_mps, msg.w_radps, self.profile)
                    elif isinstance(msg, rp.Stop):
                        self.u = self.w = 0.0

    def velocities(self, since_s: float = 0.0) -> list[rp.Velocity]:
        with self.lock:
            return [m for t, m in self.commands if t >= since_s and isinstance(m, rp.Velocity)]

    def wait(self, predicate, timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > deadline:
                raise AssertionError(f"fake robot: {what} not within {timeout_s} s")
            time.sleep(0.02)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        os.close(self.master)
        os.close(self.slave)


@pytest.fixture
def fake_robot():
    robot = FakeRobot(RobotProfile())
    yield robot
    robot.close()


def _start_serial_agent(services, tmp_path: Path, bus: Bus, robot: FakeRobot):
    scn = tmp_path / "serial.toml"
    scn.write_text(SERIAL_SCENARIO)
    status = Recorder(bus, bus.keys.robot("r1", "status"), Status)
    agent = services(
        "agent",
        "agent",
        "--robot",
        "r1",
        "--scenario",
        str(scn),
        "--state-dir",
        str(tmp_path / "st"),
        "--link",
        f"serial:{robot.path}",
    )
    bus.wait_alive(bus.keys.alive_robot("r1"), timeout_s=30.0)
    # the agent answers ticks: commands flow
    robot.wait(lambda: len(robot.velocities()) >= 3, 10.0, "the agent's first commands")
    return agent, status


def test_commands_and_telemetry_flow_over_the_serial_link(services, bus: Bus, tmp_path, fake_robot):
    poses = Recorder(bus, bus.keys.robot("r1", "pose"), Pose)
    agent, status = _start_serial_agent(services, tmp_path, bus, fake_robot)
    assert all(v.u_mps == 0.0 and v.w_radps == 0.0 for v in fake_robot.velocities()), "an idle agent moved"
    # a task over the bus: the agent accepts it, drives the robot over the serial line, and its odometry (from
    # the robot's telemetry) follows the robot
    goal = (0.8, 0.3)
    t0 = time.monotonic()
    bus.put(bus.keys.robot("r1", "task"), Task(task_id="nav-1", robot="r1", kind="navigate", goal=goal))
    status.wait(
        lambda s: s.task_id == "nav-1" and s.task_state in ("accepted", "active"), 10.0, "task accepted"
    )
    fake_robot.wait(lambda: any(v.u_mps > 0.0 for v in fake_robot.velocities(t0)), 10.0, "a forward command")
    _, pose = poses.wait(lambda p: p.x > 0.3, 30.0, "the agent's pose following the robot")
    assert abs(pose.y - 0.3) < 0.1
    # the robot's integrated position and the agent's odometry agree (same ticks, same model)
    _, done = status.wait(lambda s: s.task_id == "nav-1" and s.task_state == "done", 40.0, "goal reached")
    assert done.goals_reached == 1 and done.link_ok
    a = RobotProfile().detector_offset_m
    hx, hy = fake_robot.x + a * math.cos(fake_robot.phi), fake_robot.y + a * math.sin(fake_robot.phi)
    assert math.hypot(hx - goal[0], hy - goal[1]) < 0.05, f"robot's h at ({hx:.3f}, {hy:.3f})"
    assert fake_robot.rejected_lines == 0, "the agent sent lines the firmware's grammar refuses"
    assert agent.proc.poll() is None, agent.logs()


def test_random_bytes_on_the_line_move_nothing_and_crash_nothing(services, bus: Bus, tmp_path, fake_robot):
    agent, status = _start_serial_agent(services, tmp_path, bus, fake_robot)
    t0 = time.monotonic()
    n_ticks = fake_robot.ticks
    fake_robot.garbage = os.urandom(100_000)  # 1000 bytes between consecutive ticks, ticks keep coming
    fake_robot.wait(lambda: not fake_robot.garbage, 60.0, "100,000 random bytes written")
    t1 = time.monotonic()
    fake_robot.wait(lambda: len(fake_robot.velocities(t1)) >= 5, 10.0, "commands after the garbage")
    during = fake_robot.velocities(t0)
    moving = [v for v in during if v.u_mps != 0.0 or v.w_radps != 0.0]
    assert not moving, (
        f"{len(moving)} nonzero commands of {len(during)} while idle under garbage: {moving[:3]}"
    )
    assert fake_robot.ticks - n_ticks >= 90
    assert len(during) >= 0.5 * (fake_robot.ticks - n_ticks), "the agent stopped answering ticks"
    assert agent.proc.poll() is None, agent.logs()
    # and it still works: a task moves the robot
    t2 = time.monotonic()
    bus.put(bus.keys.robot("r1", "task"), Task(task_id="nav-2", robot="r1", kind="navigate", goal=(0.8, 0.3)))
    fake_robot.wait(lambda: any(v.u_mps > 0.0 for v in fake_robot.velocities(t2)), 10.0, "a forward command")
    assert fake_robot.rejected_lines == 0


def test_a_silent_link_is_reported_within_its_deadline_and_ticks_resume(
    services, bus: Bus, tmp_path, fake_robot
):
    agent, status = _start_serial_agent(services, tmp_path, bus, fake_robot)
    profile = RobotProfile()
    bus.put(bus.keys.robot("r1", "task"), Task(task_id="nav-3", robot="r1", kind="navigate", goal=(0.8, 0.3)))
    status.wait(lambda s: s.task_id == "nav-3" and s.state == "moving", 10.0, "moving")
    fake_robot.ticking.clear()
    time.sleep(2 * profile.control_period_s)  # let the last tick be written and answered
    silent_from = fake_robot.last_tick_s
    t_lost, lost = status.wait(lambda s: s.state == "link_lost", 5.0, "link_lost status")
    assert not lost.link_ok
    # the deadline (0.5 s) plus one tick, plus 0.1 s for the status to cross the router
    limit_s = profile.link_timeout_s + profile.control_period_s + 0.1
    assert t_lost - silent_from <= limit_s, f"link_lost {t_lost - silent_from:.3f} s after the last tick"
    t_back = time.monotonic()
    fake_robot.ticking.set()
    _, back = status.wait(
        lambda s: s.link_ok and s.state == "moving" and s.stamp_s > lost.stamp_s, 5.0, "resumed"
    )
    assert back.task_id == "nav-3"
    fake_robot.wait(lambda: any(v.u_mps != 0.0 for v in fake_robot.velocities(t_back)), 5.0, "commands again")
    assert agent.proc.poll() is None, agent.logs()


# ----------------------------------------------------------------------------------------------------------
# the outbox across kill -9

OUTBOX_SCENARIO = """
name = "outbox-small"
[field]
width = 0.7
height = 0.45
[[mines]]
x = 0.25
y = 0.1
[[mines]]
x = 0.45
y = 0.1
[[mines]]
x = 0.3
y = 0.2
[[mines]]
x = 0.5
y = 0.3
[[robots]]
id = "r1"
start = [0.08, 0.08, 0.0]
[mission]
kind = "sweep"
time_limit_s = 400.0
"""


def _outbox_rows(path: Path) -> dict[int, tuple[Detection, bool]]:
    db = sqlite3.connect(str(path))
    try:
        return {
            int(s): (Detection.decode(p), bool(a))
            for s, p, a in db.execute("SELECT seq, payload, acked FROM outbox")
        }
    finally:
        db.close()


def _store_rows(path: Path, robot: str) -> list[tuple[int, str, float, float]]:
    db = sqlite3.connect(str(path))
    try:
        return [
            (int(s), k, float(x), float(y))
            for s, k, x, y in db.execute("SELECT seq, kind, x, y FROM detections WHERE robot = ?", (robot,))
        ]
    finally:
        db.close()


def test_kill_9_mid_mission_loses_no_detection_and_doubles_none(services, bus: Bus, tmp_path):
    scn = tmp_path / "outbox.toml"
    scn.write_text(OUTBOX_SCENARIO)
    state_dir, db = tmp_path / "agent-state", tmp_path / "mission.sqlite"
    sent = Recorder(bus, bus.keys.robot("r1", "detection"), Detection)
    states = Recorder(bus, bus.keys.mission_state, MissionState)
    coord = services("coordinator", "coordinator", "--scenario", str(scn), "--db", str(db))
    sim = services("sim", "sim", "--scenario", str(scn))
    agent_args = ("agent", "--robot", "r1", "--scenario", str(scn), "--state-dir", str(state_dir))
    agent = services("agent", *agent_args)
    bus.wait_alive(bus.keys.alive("coordinator"), timeout_s=30.0)
    # mid-mission: once the agent has made a few detections, kill -9 it
    sent.wait(lambda d: d.seq >= 1, 60.0, "the agent's second detection")
    time.sleep(0.3)
    assert not any(m.done for _, m in states.items), "the mission ended before the kill: not mid-mission"
    os.kill(agent.proc.pid, signal.SIGKILL)
    agent.proc.wait(timeout=5)
    before = _outbox_rows(state_dir / "agent-r1.sqlite")
    assert before, "the outbox on disk is empty after detections were sent"
    agent2 = services("agent-restarted", *agent_args)
    states.wait(lambda m: m.done, 120.0, "mission done")
    # every detection the agent made (its outbox before and after the kill, and every one seen on the wire) is
    # acknowledged and in the coordinator's store exactly once
    time.sleep(1.0)
    for svc in (agent2, coord, sim):
        svc.stop()
    after = _outbox_rows(state_dir / "agent-r1.sqlite")
    assert set(before) <= set(after)
    for seq, (det, _acked) in before.items():
        assert after[seq][0] == det, f"seq {seq} changed across the restart"
    wire: dict[int, set[Detection]] = {}
    for _, d in sent.items:
        wire.setdefault(d.seq, set()).add(d)
    doubled = {s: v for s, v in wire.items() if len(v) > 1}
    assert not doubled, f"one seq carried different detections: {doubled}"
    assert set(wire) <= set(after), f"sent but not in the outbox: {sorted(set(wire) - set(after))}"
    unacked = [s for s, (_, acked) in after.items() if not acked]
    assert not unacked, f"never acknowledged: {unacked}"
    rows = _store_rows(db, "r1")
    seqs = [s for s, *_ in rows]
    assert len(seqs) == len(set(seqs)), "a detection stored twice"
    assert sorted(seqs) == sorted(after), (
        f"outbox seqs {sorted(after)} vs coordinator's {sorted(seqs)}: lost {sorted(set(after) - set(seqs))}"
    )
    for s, kind, x, y in rows:
        d = after[s][0]
        assert (kind, round(x, 9), round(y, 9)) == (d.kind, round(d.x, 9), round(d.y, 9)), f"seq {s} differs"
    print(
        f"\noutbox: {len(before)} detections before the kill, {len(after)} in all, {len(sent.items)} sends seen"
    )
    # seq continued across the restart: no number reused, none skipped
    assert sorted(after) == list(range(len(after))), f"seqs {sorted(after)}"


def test_ground_swept_while_the_coordinator_is_silent_is_handed_over_when_it_is_heard_again(
    services, bus: Bus, tmp_path, fake_robot
):
    """The coordinator's map comes at least every second (its heartbeat: its liveliness token has been seen
    not to go, or not to come back, across a healed partition). While it is silent for more than 3 s, the agent
    keeps the ground its detector sweeps; when it is heard again, that ground comes as one SweptTrack."""
    tracks = Recorder(bus, bus.keys.robot("r1", "track"), SweptTrack)
    poses = Recorder(bus, bus.keys.robot("r1", "pose"), Pose)
    beating = threading.Event()
    beating.set()
    done = threading.Event()

    def heartbeat() -> None:
        while not done.wait(0.5):
            if beating.is_set():
                bus.put(bus.keys.map_update, MapUpdate(stamp_s=0.0, coverage=0.0))

    threading.Thread(target=heartbeat, daemon=True).start()
    try:
        _start_serial_agent(services, tmp_path, bus, fake_robot)
        bus.put(bus.keys.robot("r1", "task"),
                Task(task_id="sweep-1", robot="r1", kind="sweep", lanes=((0.2, 0.3, 0.9, 0.3),)))
        _, p0 = poses.wait(lambda p: p.sweeping and p.x > 0.2, 30.0, "sweeping")
        beating.clear()
        silent_at = time.monotonic()
        _, p1 = poses.wait(lambda p: p.x > p0.x + 0.4, 30.0, "sweeping on while the coordinator is silent")
        assert time.monotonic() - silent_at > 3.5
        assert not tracks.items, "a track was sent while the coordinator was silent"
        beating.set()
        _, tr = tracks.wait(lambda t: bool(t.segments), 10.0, "the track, once the coordinator is heard")
        a = RobotProfile().detector_offset_m
        xs = [x for seg in tr.segments for x in (seg[0], seg[2])]
        # h's segments: from before the silence was noticed (3 s, and the 6 s always kept) to past p1
        assert min(xs) <= p0.x + a + 0.05 and max(xs) >= p1.x + a - 0.05, (min(xs), max(xs), p0.x, p1.x)
        # one unbroken path of h (the transit to the lane's start included: the detector sweeps there too)
        jumps = [(a_, b_) for a_, b_ in zip(tr.segments, tr.segments[1:], strict=False) if a_[2:] != b_[:2]]
        assert not jumps, jumps[:3]
    finally:
        done.set()
