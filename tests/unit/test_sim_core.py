"""The simulator's pure core (services/sim/core.py): determinism, bad commands, contacts, run-overs, kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.sim.core import SimCore
from shared.messages import SimTruth, SimWorld, Telemetry
from shared.scenario import load_scenario, parse_scenario


def scenario(robots, *, obstacles=(), mines=(), width=6.0, height=6.0, origin=(-3.0, -3.0), random=None):
    data = {
        "name": "test",
        "field": {"origin": list(origin), "width": width, "height": height, "cell": 0.05},
        "obstacles": list(obstacles),
        "mines": [{"x": x, "y": y} for x, y in mines],
        "robots": [
            {"id": rid, "start": list(start), **({"profile": prof} if prof else {})}
            for rid, start, prof in robots
        ],
        "mission": {"kind": "sweep"},
    }
    if random:
        data["random"] = random
    return parse_scenario(data).resolved()


def run(core: SimCore, ticks: int, commands: dict[str, tuple[float, float]]) -> list[bytes]:
    out = []
    for _ in range(ticks):
        for rid, (u, w) in commands.items():
            core.set_command(rid, u, w)
        core.step()
        out.extend(t.encode() for t in core.telemetries())
    return out


def test_first_version_interface():
    core = SimCore(load_scenario().resolved(), seed=1)
    assert core.robots == ["r1", "r2", "r3"] and core.tick == 0 and core.time_s == 0.0
    tel = core.telemetry("r1")
    assert (
        isinstance(tel, Telemetry)
        and len(tel.ranges_m) == 4
        and tel.battery_v == pytest.approx(12.6, abs=0.05)
    )
    core.set_command("r1", 0.1, 0.0)
    core.step()
    assert core.tick == 1 and core.time_s == pytest.approx(0.1)
    assert SimTruth.decode(core.truth().encode()) == core.truth()
    world = SimWorld.decode(core.world().encode())
    assert len(world.mines) == 3 and len(world.obstacles) == 2
    ranges, metal = core.sensor_inputs("r1")
    assert len(ranges) == 4 and isinstance(metal, bool)
    assert all(Telemetry.decode(t.encode()) == t for t in core.telemetries())


def test_determinism_byte_for_byte_and_seed_matters():
    sc = scenario(
        [("a", (0.0, 0.0, 0.0), None), ("b", (0.0, 0.5, 0.0), "thesis-robot-slippery")],
        obstacles=[{"x": 1.0, "y": 0.0, "radius": 0.1}, {"x": 0.5, "y": 1.2, "width": 0.3, "height": 0.2}],
        random={"seed": 3, "mines": 30, "obstacles": 5},
    )
    cmds = {"a": (0.2, 0.3), "b": (0.15, -0.2)}
    first = run(SimCore(sc, seed=11), 150, cmds)
    again = run(SimCore(sc, seed=11), 150, cmds)
    other = run(SimCore(sc, seed=12), 150, cmds)
    assert first == again
    assert first != other
    c1, c2 = SimCore(sc, seed=11), SimCore(sc, seed=11)
    run(c1, 50, cmds)
    run(c2, 50, cmds)
    assert c1.state_digest() == c2.state_digest()


def test_the_free_path_and_the_checked_path_give_the_same_bits():
    """With nothing near, a tick moves every body in one vectorised pass; it must equal the sub-step loop."""
    sc = scenario([("a", (0.0, 0.0, 0.0), "thesis-robot-slippery"), ("b", (1.0, 1.0, 1.0), None)])
    fast, slow = SimCore(sc, seed=3), SimCore(sc, seed=3)
    slow._always_check = True
    cmds = {"a": (0.2, 0.7), "b": (0.1, -0.3)}
    assert run(fast, 40, cmds) == run(slow, 40, cmds)
    assert fast.pose.tobytes() == slow.pose.tobytes()


def test_near_something_the_free_motion_is_kept_only_when_it_touches_nothing_and_gives_the_same_bits():
    """Robots near each other or an obstacle: the tick's free motion is checked against every sub-step's
    contacts at once and kept when it touches nothing; a tick with a contact is run again sub-step by
    sub-step. Against the sub-step loop on every tick: the same telemetry, poses and contacts, bit for bit."""
    sc = scenario(
        [("a", (0.0, 0.0, 0.0), "thesis-robot-slippery"), ("b", (0.6, 0.02, math.pi), None),
         ("c", (0.0, 0.25, 0.0), None)],
        obstacles=[{"x": 0.3, "y": 0.52, "radius": 0.05}],
    )
    fast, slow = SimCore(sc, seed=4), SimCore(sc, seed=4)
    slow._always_check = True
    # a and b drive head on into each other; c drives past them, then turns into the post
    cmds = {"a": (0.1, 0.0), "b": (0.1, 0.0), "c": (0.08, 0.0)}
    out_fast, out_slow = run(fast, 30, cmds), run(slow, 30, cmds)
    cmds["c"] = (0.08, 0.9)
    out_fast += run(fast, 60, cmds)
    out_slow += run(slow, 60, cmds)
    assert out_fast == out_slow
    assert fast.pose.tobytes() == slow.pose.tobytes()
    assert fast.contacts() == slow.contacts()
    kinds = {c.kind for c in fast.contacts()}
    assert kinds == {"robot", "obstacle"}, fast.contacts()
    assert fast.moves["near"] > 10 and fast.moves["checked"] >= 2, fast.moves
    assert slow.moves == {"free": 0, "near": 0, "checked": 90}


def test_adding_a_robot_does_not_change_another_robots_noise():
    base = [("a", (0.0, 0.0, 0.0), None)]
    obstacles = [{"x": 1.0, "y": 0.0, "radius": 0.1}, {"x": -1.0, "y": 0.0, "radius": 0.1}]
    field = {"width": 20, "height": 20, "origin": (-10, -10)}
    one = SimCore(scenario(base, obstacles=obstacles, **field), seed=5)
    # another robot (with more sensors) far beyond a's reach: a's readings must not change, draw for draw
    extra = ("z", (9.0, 9.0, 0.0), "thesis-robot-lidar")
    two = SimCore(scenario([extra, *base], obstacles=obstacles, **field), seed=5)
    for _ in range(60):
        one.set_command("a", 0.05, 0.4)
        two.set_command("a", 0.05, 0.4)
        two.set_command("z", 0.1, 0.0)
        one.step()
        two.step()
        assert one.telemetry("a").encode() == two.telemetry("a").encode()


@pytest.mark.parametrize(
    "robot, u, w",
    [
        ("r1", math.nan, 0.0),
        ("r1", 0.0, math.inf),
        ("r1", -math.inf, 0.0),
        ("r1", 1e9, 0.0),
        ("r1", 0.0, -1e6),
        ("nobody", 0.1, 0.0),
        ("r1", None, 0.0),
        ("r1", "fast", 0.0),
        (None, 0.1, 0.0),
    ],
)
def test_bad_commands_are_refused_counted_and_never_stop_the_simulation(robot, u, w):
    core = SimCore(load_scenario().resolved())
    core.set_command("r1", 0.1, 0.0)
    assert core.set_command(robot, u, w) is False
    assert core.rejected_commands == 1
    for _ in range(5):
        core.step()
    t = core.truth()
    assert t.rejected_commands == 1
    r1 = t.robots[0]
    assert r1.x > 0.1 and math.isfinite(r1.y)  # still obeying the last good command


def test_over_the_wheel_limit_is_clamped_keeping_the_curvature():
    core = SimCore(load_scenario().resolved())
    assert core.set_command("r1", 1.0, 2.0) is True
    assert core.clamped_commands == 1
    u, w = core.cmd[0]
    p = core.profiles[0]
    assert u / w == pytest.approx(0.5)
    assert (u + p.wheel_separation_m * w / 2) / p.wheel_radius_m == pytest.approx(p.max_wheel_speed_radps)


def test_pose_follows_the_exact_arc_over_10_m_with_wheels_given():
    """Slip off, wheels driven at constant speeds (the simavr path): pose on the exact arc to 1 mm over 10 m."""
    sc = scenario([("a", (0.0, 0.0, 0.3), None)], width=40, height=40, origin=(-20, -20))
    core = SimCore(sc)
    p = core.profiles[0]
    wl, wr = 25.0, 28.0
    core.set_wheel_override("a", wl, wr)
    u = p.wheel_radius_m * (wr + wl) / 2
    w = p.wheel_radius_m * (wr - wl) / p.wheel_separation_m
    ticks = math.ceil(10.0 / (u * core.ts))
    for _ in range(ticks):
        core.step()
    t = ticks * core.ts
    radius, phi0 = u / w, 0.3
    xe = radius * (math.sin(phi0 + w * t) - math.sin(phi0))
    ye = -radius * (math.cos(phi0 + w * t) - math.cos(phi0))
    x, y, phi = core.pose[0]
    assert math.hypot(x - xe, y - ye) < 1e-3
    assert phi == pytest.approx(phi0 + w * t, abs=1e-9)


def test_pose_after_a_constant_command_stays_on_its_circle_over_10_m():
    """Slip off, the full loop (PID, motors, dead time): both wheels share one normalized step response, so the
    robot runs along the commanded circle; after 10 m its position is where the circle puts its heading, to
    1 mm, and its speed is the commanded one."""
    sc = scenario([("a", (0.0, 0.0, 0.0), None)], width=40, height=40, origin=(-20, -20))
    core = SimCore(sc)
    u, w = 0.2, 0.5
    travelled = 0.0
    prev = core.pose[0, :2].copy()
    while travelled < 10.0:
        core.set_command("a", u, w)
        core.step()
        travelled += float(np.hypot(*(core.pose[0, :2] - prev)))
        prev = core.pose[0, :2].copy()
    x, y, phi = core.pose[0]
    radius = u / w
    assert math.hypot(x - radius * math.sin(phi), y - radius * (1 - math.cos(phi))) < 1e-3
    tel = core.telemetry("a")
    p = core.profiles[0]
    wr, wl = (
        (u + p.wheel_separation_m * w / 2) / p.wheel_radius_m,
        (u - p.wheel_separation_m * w / 2) / p.wheel_radius_m,
    )
    assert tel.wheel_r_radps == pytest.approx(wr, rel=0.02) and tel.wheel_l_radps == pytest.approx(
        wl, rel=0.02
    )


def test_slip_makes_odometry_drift():
    """Integrating the encoders as the agent does: exact without slip, drifting on the slippery profile."""

    def odometry_error(profile):
        core = SimCore(
            scenario([("a", (0.0, 0.0, 0.0), profile)], width=40, height=40, origin=(-20, -20)), seed=2
        )
        p = core.profiles[0]
        k = 2 * math.pi / p.encoder_counts_per_rev * p.wheel_radius_m
        x = y = phi = 0.0
        last = (0, 0)
        for _ in range(300):
            core.set_command("a", 0.15, 0.2)
            core.step()
            t = core.telemetry("a")
            dl, dr = (t.enc_l - last[0]) * k, (t.enc_r - last[1]) * k
            last = (t.enc_l, t.enc_r)
            ds, dphi = (dl + dr) / 2, (dr - dl) / p.wheel_separation_m
            x += ds * math.cos(phi + dphi / 2)
            y += ds * math.sin(phi + dphi / 2)
            phi += dphi
        return math.hypot(x - core.pose[0, 0], y - core.pose[0, 1])

    assert odometry_error(None) < 0.005
    assert odometry_error("thesis-robot-slippery") > 0.05


def test_obstacle_collision_stops_the_robot_and_counts_once_per_contact():
    sc = scenario([("a", (0.0, 0.0, 0.0), None)], obstacles=[{"x": 0.5, "y": 0.0, "radius": 0.1}])
    core = SimCore(sc)
    run(core, 60, {"a": (0.2, 0.0)})  # reaches the post after ~1.7 s and keeps pushing
    assert core.collisions == 1
    x = core.pose[0, 0]
    assert 0.5 - 0.1 - 0.06 - 0.01 < x <= 0.5 - 0.1 - 0.06
    assert core.telemetry("a").collided
    pushing = core.telemetry("a")
    assert pushing.wheel_l_radps == 0.0  # stalled wheels: the encoders stand still
    run(core, 20, {"a": (-0.2, 0.0)})  # back off
    assert not core.telemetry("a").collided
    run(core, 40, {"a": (0.2, 0.0)})  # and hit it again: a second contact
    assert core.collisions == 2
    kinds = [c.kind for c in core.contacts()]
    assert kinds == ["obstacle", "obstacle"] and core.contacts()[0].other == "obstacle:0"


def test_wall_of_a_polygon_and_of_a_rectangle_stop_the_body_at_its_radius():
    sc = scenario(
        [("a", (0.0, 0.0, 0.0), None), ("b", (0.0, 1.0, math.pi / 2), None)],
        obstacles=[
            {"polygon": [[0.4, -0.5], [0.6, -0.5], [0.6, 0.5], [0.4, 0.5]]},
            {"x": 0.0, "y": 1.6, "width": 1.0, "height": 0.2},
        ],
    )
    core = SimCore(sc)
    run(core, 60, {"a": (0.2, 0.0), "b": (0.2, 0.0)})
    assert core.collisions == 2
    assert 0.4 - 0.06 - 0.01 < core.pose[0, 0] <= 0.4 - 0.06
    assert 1.5 - 0.06 - 0.01 < core.pose[1, 1] <= 1.5 - 0.06


def test_robots_collide_with_each_other_once_and_both_stop():
    sc = scenario([("a", (0.0, 0.0, 0.0), None), ("b", (0.6, 0.0, math.pi), None)])
    core = SimCore(sc)
    run(core, 40, {"a": (0.15, 0.0), "b": (0.15, 0.0)})
    assert core.collisions == 1
    gap = core.pose[1, 0] - core.pose[0, 0]
    assert 0.12 <= gap < 0.12 + 0.01
    assert core.telemetry("a").collided and core.telemetry("b").collided
    (contact,) = core.contacts()
    assert contact.kind == "robot" and {contact.robot, contact.other} == {"a", "b"}


def test_bodies_placed_overlapping_can_part_but_not_close_in():
    sc = scenario(
        [("a", (0.0, 0.0, math.pi), None), ("b", (0.1, 0.0, 0.0), None), ("c", (0.0, 1.0, 0.0), None)],
        obstacles=[{"x": 0.1, "y": 1.0, "radius": 0.05}],
    )
    core = SimCore(sc)
    run(core, 20, {"a": (0.1, 0.0), "b": (0.1, 0.0), "c": (-0.1, 0.0)})  # all backing away
    assert core.collisions == 0
    assert core.pose[1, 0] - core.pose[0, 0] > 0.2 and core.pose[2, 0] < -0.1
    core2 = SimCore(sc)
    run(core2, 5, {"a": (-0.1, 0.0), "b": (-0.1, 0.0), "c": (0.1, 0.0)})  # pushing in
    assert core2.collisions == 2
    assert core2.pose[1, 0] - core2.pose[0, 0] == pytest.approx(0.1)


def test_other_robots_are_obstacles_to_the_range_sensors():
    sc = scenario([("a", (0.0, 0.0, 0.0), None), ("b", (1.0, 0.0, 0.0), None)])
    core = SimCore(sc)
    ranges, _ = core.sensor_inputs("a")
    assert ranges[0] == pytest.approx(1.0 - 0.06 - 0.06)
    assert ranges[1] == 0.0  # nothing to the left


def test_run_over_counted_once_per_pass_by_body_or_wheel():
    sc = scenario([("a", (0.0, 0.0, 0.0), None)], mines=[(0.4, 0.0), (0.4, 0.3)])
    core = SimCore(sc)
    run(core, 40, {"a": (0.2, 0.0)})  # over the first mine, well past it
    assert core.mines_run_over == 1
    (c,) = core.contacts()
    assert c.kind == "mine" and c.other == "mine:0" and (c.x, c.y) == (0.4, 0.0)
    run(core, 40, {"a": (-0.2, 0.0)})  # back over it: a second pass
    assert core.mines_run_over == 2
    assert core.truth().mines_run_over == 2


def test_a_body_wobbling_at_a_mines_edge_runs_over_it_once():
    """A body that stops with its edge at a mine and wobbles there (a turn on the spot moves it by a fraction of a
    millimetre) is over it once, not once per wobble: the mine stays under it until it is contact_release_m
    clear (trial field-5 counted a lane's undetected run-over as runs over the detected mine so)."""
    sc = scenario([("a", (0.0, 0.0, 0.0), None)], mines=[(0.12, 0.04)])
    core = SimCore(sc)
    r = core.body_radius_m[0]
    while core.mines_run_over == 0:  # creep forward until the body's edge reaches the mine
        run(core, 1, {"a": (0.03, 0.0)})
        assert core.tick < 200, "the body never reached the mine"
    run(core, 5, {"a": (0.0, 0.0)})

    def gap() -> float:
        x, y, _ = core.pose[0]
        return math.hypot(0.12 - x, 0.04 - y) - r

    gaps = []
    for _ in range(3):  # back out past the edge by a millimetre or two, then in again
        for u, out in ((-0.02, True), (0.02, False)):
            for _ in range(100):
                if (gap() > 0.001) if out else (gap() < 0.0):
                    break
                run(core, 1, {"a": (u, 0.0)})
            run(core, 4, {"a": (0.0, 0.0)})
            gaps.append(gap())
    assert max(gaps) < core.contact_release_m[0] and min(gaps) < 0.0 < max(gaps), f"gaps to the edge {gaps}"
    assert core.mines_run_over == 1, core.contacts()
    run(core, 30, {"a": (-0.1, 0.0)})  # well clear, then over it again: a second pass
    run(core, 40, {"a": (0.1, 0.0)})
    assert core.mines_run_over == 2


def test_metal_detector_in_the_loop():
    """A robot driving along a row of mines 0.2 m apart: about pd of the passes read metal, and every metal
    reading of a detected pass comes while a mine is under the footprint (or is one of the rare false alarms)."""
    mines = [(0.2 * k, 0.0) for k in range(1, 60)]
    sc = scenario([("a", (0.0, 0.0, 0.0), None)], mines=mines, width=14, height=2, origin=(-1, -1))
    core = SimCore(sc, seed=9)
    p = core.profiles[0]
    far_alarms = 0
    for _ in range(1000):
        core.set_command("a", 0.1, 0.0)
        core.step()
        if core.telemetry("a").metal:
            hx = core.pose[0, 0] + p.detector_offset_m
            if min(abs(hx - m[0]) for m in mines) > p.detector_radius_m + 0.01:
                far_alarms += 1
    det = core.detector
    assert det.passes >= 45
    assert 0.75 <= det.passes_detected / det.passes <= 1.0
    assert far_alarms <= 12  # 0.05 per metre over ~10 m: ~0.5 expected
    assert core.mines_run_over == det.passes  # the body follows the detector over every mine


@pytest.mark.parametrize("bearing_deg, seen", [(0.0, True), (5.0, True), (20.0, False), (-20.0, False)])
def test_a_thin_post_through_the_robots_front_sensor(bearing_deg, seen):
    """The post 1 m from the front sensor, `bearing_deg` off its axis: seen inside the 15-degree cone only."""
    b = math.radians(bearing_deg)
    apex = 0.06  # the front sensor sits on the body's edge
    post = {"x": apex + math.cos(b), "y": math.sin(b), "radius": 0.005}
    core = SimCore(scenario([("a", (0.0, 0.0, 0.0), None)], obstacles=[post]))
    ranges, _ = core.sensor_inputs("a")
    if seen:
        assert ranges[0] == pytest.approx(0.995, abs=1e-6)
    else:
        assert ranges[0] == 0.0


def test_bench_reports_in_the_spec_format():
    from bench.sim import run as bench_run

    out = bench_run(ticks=2, lockstep=False)  # the lockstep mission takes minutes: the bench runs it
    assert out["bench"] == "sim" and set(out["machine"]) >= {"python", "cpus"}
    names = [c["name"] for c in out["cases"]]
    assert names == ["core_1_robots", "core_10_robots", "core_50_robots"]
    for c in out["cases"]:
        m = c["metrics"]
        assert m["robot_ticks_per_s"] > 0 and m["ratio_vs_per_robot_loop"] > 0
    (target,) = out["targets"]
    assert (
        target["target"] == 5000.0 and target["unit"] == "robot-ticks/s" and isinstance(target["met"], bool)
    )


def test_a_robot_whose_commands_stop_is_stopped_by_its_watchdog_and_says_so():
    """As the firmware does (config.h kWatchdogDefaultMs): the last command is kept for command_watchdog_s of
    simulated time, then the motors stop and the telemetry reports the trip until a command comes again."""
    sc = scenario([("a", (0.0, 0.0, 0.0), None), ("b", (0.0, 1.0, 0.0), None)])
    core = SimCore(sc)
    p = core.profiles[0]
    run(core, 20, {"a": (0.1, 0.0), "b": (0.1, 0.0)})
    kept = round(p.command_watchdog_s / core.ts)
    xs = []
    for _ in range(kept + 15):  # a goes silent, b keeps answering
        core.set_command("b", 0.1, 0.0)
        core.step()
        xs.append(core.pose[0, 0])
        assert not core.telemetry("b").watchdog_tripped
    moves = np.diff(xs)
    assert np.all(moves[: kept - 1] > 0.005), "the last command is kept until the watchdog's time"
    assert abs(moves[-5:]).max() < 1e-6, "the motors stop once the watchdog trips"
    assert core.telemetry("a").watchdog_tripped
    assert core.pose[1, 0] > core.pose[0, 0] + 0.1
    run(core, 10, {"a": (0.1, 0.0)})
    assert not core.telemetry("a").watchdog_tripped and core.pose[0, 0] > xs[-1] + 0.02
