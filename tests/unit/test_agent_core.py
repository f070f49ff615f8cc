"""The robot agent's pure core (AgentCore) against the simulator's pure core (SimCore), in one process.

Every run is stepped here in lockstep: the simulator's telemetry in, the agent's command out, each robot's
odometry pose handed to the others. The oracles are the simulator's ground truth (poses, contacts, run-overs)
and the scenario's true obstacles, never the agent's own opinion of itself. Fields are small and paths short so
that 50 seeded runs per property stay cheap.
"""

from __future__ import annotations

import math
import tomllib
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.robot_agent.agent import AgentCore, Leg, _densify
from services.robot_agent.control.path_following import PathTrack
from services.robot_agent.odometry import Odometry
from services.robot_agent.planning import get_planner
from services.sim.core import Contact, SimCore
from services.sim.world import points_to_chords
from shared.kinematics import RobotProfile, uw_from_wheels, wrap_angle
from shared.messages import MineRecord, Task, Telemetry
from shared.scenario import Scenario, parse_scenario

SEEDS_MANY = range(50)
# a run-over counts as one of a known mine when the agent's own map held a mine within this distance of it
# (SPEC 8's matching radius of a found mine)
KNOWN_MINE_MATCH_M = 0.05


def scenario(text: str) -> Scenario:
    return parse_scenario(tomllib.loads(text)).resolved()


@dataclass
class Run:
    """What a driven run leaves behind for the assertions."""

    sim: SimCore
    agents: dict[str, AgentCore]
    ticks: int = 0
    detections: dict[str, list] = field(default_factory=dict)  # robot -> [(tick, NewDetection)]
    events: dict[str, list[str]] = field(default_factory=dict)
    known_run_overs: list[Contact] = field(default_factory=list)
    unknown_run_overs: list[Contact] = field(default_factory=list)
    truth: list = field(default_factory=list)  # per tick: {robot: (x, y, phi)}
    commands: list = field(default_factory=list)  # per tick: {robot: (u, w)}

    def collisions(self) -> list[Contact]:
        return [c for c in self.sim.contacts() if c.kind != "mine"]

    def true_pose(self, robot: str) -> tuple[float, float, float]:
        t = next(r for r in self.sim.truth().robots if r.robot == robot)
        return t.x, t.y, t.phi

    def true_h(self, robot: str) -> tuple[float, float]:
        x, y, phi = self.true_pose(robot)
        a = self.agents[robot].profile.detector_offset_m
        return x + a * math.cos(phi), y + a * math.sin(phi)


def drive(
    sc: Scenario,
    tasks: list[Task],
    *,
    seed: int,
    max_ticks: int,
    until_idle: bool = True,
    on_tick=None,
    record: bool = False,
) -> Run:
    """Step SimCore and one AgentCore per robot until every agent stops moving (or max_ticks)."""
    sim = SimCore(sc, seed=seed)
    agents = {r.id: AgentCore(r, sc.profile(r), sc) for r in sc.robots}
    for t in tasks:
        agents[t.robot].on_task(t)
    run = Run(sim, agents, 0, {r: [] for r in agents}, {r: [] for r in agents})
    for tick in range(max_ticks):
        if on_tick is not None:
            on_tick(tick, run)
        cmds = {}
        for tel in sim.telemetries():
            a = agents[tel.robot]
            res = a.on_telemetry(tel)
            sim.set_command(tel.robot, res.command.u_mps, res.command.w_radps)
            cmds[tel.robot] = (res.command.u_mps, res.command.w_radps)
            run.detections[tel.robot] += [(tel.tick, d) for d in res.detections]
            run.events[tel.robot] += res.events
            for other in agents.values():
                other.on_other_pose(tel.robot, res.pose.x, res.pose.y, res.pose.phi, res.pose.stamp_s)
        known = [m for a in agents.values() for m in a.mines]
        n = len(sim.contacts())
        sim.step()
        for c in sim.contacts()[n:]:
            if c.kind == "mine":
                hit = any(math.hypot(c.x - x, c.y - y) <= KNOWN_MINE_MATCH_M for x, y in known)
                (run.known_run_overs if hit else run.unknown_run_overs).append(c)
        if record:
            run.truth.append({r.robot: (r.x, r.y, r.phi) for r in sim.truth().robots})
            run.commands.append(cmds)
        run.ticks = tick + 1
        if until_idle and all(a.state != "moving" for a in agents.values()):
            break
    return run


def arrival_tolerance_m(run: Run, robot: str) -> float:
    """How near the true point h must be to the goal: the mission's tolerance plus 3 sigma of the odometry
    the agent itself reports (it cannot know better than its odometry)."""
    a = run.agents[robot]
    return a.scenario.mission.goal_tolerance_m + 3.0 * a.odom.sigma_m


def assert_arrived(run: Run, robot: str, goal: tuple[float, float], where: str) -> None:
    a = run.agents[robot]
    hx, hy = run.true_h(robot)
    err = math.hypot(hx - goal[0], hy - goal[1])
    tol = arrival_tolerance_m(run, robot)
    gave_up = [e for e in run.events[robot] if "giving up" in e or "no path" in e]
    assert a.state == "done" and a.goals_reached == 1, (
        f"{where}: {robot} did not finish: state {a.state}, task {a.task_state} after {run.ticks} ticks; "
        f"events {run.events[robot][-5:]}"
    )
    assert err <= tol, (
        f"{where}: {robot} says it reached {goal} but its true h is at ({hx:.3f}, {hy:.3f}), {err:.3f} m away "
        f"(tolerance {tol:.3f} m); odometry h {tuple(round(v, 3) for v in a.odom.h)}; gave up: {gave_up}"
    )


# ----------------------------------------------------------------------------------------------------------
# navigation with known obstacles, each planner

NAVIGATE = """
name = "navigate-small"
[field]
width = 1.0
height = 0.6
[[obstacles]]
x = 0.5
y = 0.3
radius = 0.06
known = true
[[obstacles]]
x = 0.72
y = 0.16
width = 0.06
height = 0.12
known = true
[[robots]]
id = "r1"
start = [0.12, %f, 0.0]
goal = [0.88, %f]
[mission]
kind = "navigate"
planner = "%s"
"""


@pytest.mark.parametrize("planner", ["astar", "potential", "visibility"])
@pytest.mark.parametrize("seed", [0, 1])
def test_navigation_with_known_obstacles_reaches_the_goal_without_collision(planner, seed):
    rng = np.random.default_rng(seed)
    y0, y1 = 0.3 + rng.uniform(-0.03, 0.03), 0.3 + rng.uniform(-0.03, 0.03)
    sc = scenario(NAVIGATE % (y0, y1, planner))
    r = sc.robots[0]
    task = Task(task_id="nav", robot=r.id, kind="navigate", goal=r.goal, planner=planner)
    run = drive(sc, [task], seed=seed, max_ticks=600)
    assert not run.collisions(), f"{planner} seed {seed}: collisions {run.collisions()}"
    assert_arrived(run, r.id, r.goal, f"{planner} seed {seed}")


# ----------------------------------------------------------------------------------------------------------
# exploration: unknown obstacles found, reported where they are, and listed in the agent's map

EXPLORE = """
name = "explore-small"
[field]
width = 1.0
height = 0.6
[[obstacles]]
x = 0.4
y = %f
radius = 0.05
[[obstacles]]
x = 0.68
y = %f
width = 0.06
height = 0.14
[[robots]]
id = "r1"
start = [0.1, 0.3, 0.0]
goal = [0.9, 0.3]
[mission]
kind = "explore"
planner = "potential"
"""


def _met_obstacles(sc: Scenario, profile: RobotProfile, truth: list[dict]) -> set[int]:
    """Obstacles that one of the robot's range sensors pointed straight at within the agent's report range,
    from the true poses: those the agent must have mapped (off-axis ones a narrow cone may well miss)."""
    met: set[int] = set()
    for poses in truth:
        x, y, phi = poses["r1"]
        for mount in profile.range_mount_angles_rad:
            ang = phi + mount
            ox, oy = x + profile.body_radius_m * math.cos(ang), y + profile.body_radius_m * math.sin(ang)
            for k, s in enumerate(sc.obstacles):
                if (
                    s.ray_distance(ox, oy, math.cos(ang), math.sin(ang), profile.range_max_m)
                    <= 0.8 * profile.obstacle_report_range_m
                ):
                    met.add(k)
    return met


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_exploration_finds_unknown_obstacles_and_reaches_its_goal(seed):
    rng = np.random.default_rng(100 + seed)
    sc = scenario(EXPLORE % (0.3 + rng.uniform(-0.03, 0.03), 0.3 + rng.uniform(-0.04, 0.04)))
    assert not sc.known_obstacles
    r = sc.robots[0]
    p = sc.profile(r)
    task = Task(task_id="exp", robot=r.id, kind="explore", goal=r.goal, planner="potential")
    run = drive(sc, [task], seed=seed, max_ticks=900, record=True)
    a = run.agents[r.id]
    obstacles = [d for _, d in run.detections[r.id] if d.kind == "obstacle"]
    assert obstacles, f"seed {seed}: no obstacle detected; events {run.events[r.id][-5:]}"
    # where each reported obstacle is: on a true obstacle, within the sample disc, range noise and odometry
    slack = p.obstacle_sample_radius_m + 3 * p.range_noise_m + 3 * a.odom.sigma_m + a.grid.cell_m
    for d in obstacles:
        gap = min(float(s.distance(d.x, d.y)) for s in sc.obstacles)
        assert gap <= slack, f"seed {seed}: obstacle reported at ({d.x:.3f}, {d.y:.3f}), {gap:.3f} m from any"
    met = _met_obstacles(sc, p, run.truth)
    assert met, f"seed {seed}: the robot never faced an obstacle: the scene does not test exploration"
    for k in met:
        s = sc.obstacles[k]
        near = [d for d in obstacles if float(s.distance(d.x, d.y)) <= slack]
        assert near, f"seed {seed}: obstacle {k} ({s}) was faced within range but not reported"
        # and the agent's own map holds it: occupied cells on the obstacle
        rows, cols = np.nonzero(a.grid.occupied)
        xs, ys = a.grid.cell_to_world(rows, cols)
        assert np.any(np.asarray(s.distance(xs, ys)) <= slack), f"seed {seed}: obstacle {k} not in the map"
    assert not run.collisions(), f"seed {seed}: collisions {run.collisions()}"
    assert_arrived(run, r.id, r.goal, f"explore seed {seed}")


SHOULDER = """
name = "shoulder"
[field]
width = 1.4
height = 0.6
[[obstacles]]
x = 0.9
y = %f
radius = %f
[[robots]]
id = "r1"
start = [0.1, 0.3, 0.0]
[mission]
kind = "sweep"
"""


@pytest.mark.parametrize("radius", [0.03, 0.07])
def test_a_lane_past_an_unknown_obstacle_at_the_bodys_shoulder_goes_round_it(radius):
    """The lane's body passes an obstacle nobody knows, its edge 5 cm off the track (inside the 6 cm
    half-width): the front cone holds it only beyond 0.4 m, where the on-axis rule does not map, and the side
    cones only abeam. Before the range grid the body hit it (trial field-5). It must not touch it, on any seed."""
    for seed in range(6):
        sc = scenario(SHOULDER % (0.3 + 0.05 + radius, radius))
        task = Task(task_id="lane", robot="r1", kind="sweep", lanes=((0.2, 0.3, 1.3, 0.3),))
        run = drive(sc, [task], seed=seed, max_ticks=900, record=True)
        assert not run.collisions(), f"seed {seed}: {run.collisions()}; events {run.events['r1'][-6:]}"
        # it drove the lane up to the obstacle (the lane's rest goes back to the coordinator as a gap)
        contact_x = 0.9 - math.sqrt((radius + 0.06) ** 2 - (0.05 + radius) ** 2)
        far = max(tr["r1"][0] for tr in run.truth)
        assert far > contact_x - 0.25, f"seed {seed}: it stopped at x = {far:.3f}; {run.events['r1'][-6:]}"


def _caution(sc: Scenario, on: bool) -> Scenario:
    """A copy of the scenario with its robots' profile's `transit_caution` on or off (on by default)."""
    profiles = {r.profile: replace(sc.profile(r), transit_caution=on) for r in sc.robots}
    return replace(sc, profiles=profiles)


FACING = """
name = "facing"
[field]
width = 1.0
height = 0.6
[[obstacles]]
x = 0.5
y = 0.3
radius = 0.05
[[robots]]
id = "r1"
start = [0.1, 0.3, 0.0]
[mission]
kind = "sweep"
"""


def test_an_echo_puts_the_objects_unseen_rest_in_the_way_of_transits_not_lanes():
    """The front cone's echo from an unknown post: the planning grid maps the echo's point only, the grid a
    transit is planned on keeps the body off where the rest of the object may be (behind the cone's arc, its
    middle and both edges): a centre 1 cm clear of the post's true rim beside it is blocked there and not in
    the planning grid (lanes are cut by the planning grid alone). Discs where the body stands, and behind an
    arc point since seen empty, are left out."""
    sc = scenario(FACING)
    assert sc.profile(sc.robots[0]).transit_caution  # the default
    r = sc.robots[0]
    a = AgentCore(r, sc.profile(r), sc)
    tel = SimCore(sc, seed=0).telemetries()[0]
    assert 0.27 < tel.ranges_m[0] < 0.31, tel.ranges_m  # the post's near rim, 29 cm ahead of the sensor
    a._caution_from(tel)
    assert len(a.caution) == 3, a.caution  # behind the arc's middle and both edges (3.8 cm off the axis)
    beside = (0.5, 0.3 + 0.05 + a.profile.body_radius_m + 0.01)  # the body's centre 1 cm off the post's rim
    wary = a._transit_grid((0.9, 0.5))
    assert bool(wary.is_blocked(*beside)) and not bool(a.grid.is_blocked(*beside))
    assert bool(wary.is_blocked(0.5, 0.3)) and not bool(a.grid.is_blocked(0.5, 0.3))  # nothing mapped yet
    # the robot standing where the discs are: they are left out (it is already there)
    a.odom.x, a.odom.y = a.caution[0][:2]
    assert a._transit_grid((0.9, 0.5)) is a.grid
    a.odom.x, a.odom.y = 0.1, 0.3
    # every arc point seen empty since: no disc left
    rg = a.range_grid
    for _cx, _cy, ax, ay in a.caution:
        rg.logodds[int((ay - rg.y0) / rg.cell), int((ax - rg.x0) / rg.cell)] = -1.0
    assert a._transit_grid((0.9, 0.5)) is a.grid


BESIDE_LANE = """
name = "beside-lane"
[field]
width = 1.4
height = 0.8
[[obstacles]]
x = 0.7
y = %f
radius = %f
[[robots]]
id = "r1"
start = [0.15, 0.45, 0.0]
profile = "thesis-robot-straight"
[mission]
kind = "sweep"
"""


@pytest.mark.parametrize(("oy", "radius", "lane_x", "lane_y"),
                         [(0.30, 0.06, 0.95, 0.12), (0.30, 0.075, 1.05, 0.20), (0.32, 0.075, 0.95, 0.20)])
def test_a_transit_past_an_unknown_obstacle_seen_at_its_rim_keeps_off_its_unseen_rest(oy, radius, lane_x, lane_y):
    """The transit to a lane beyond an unknown obstacle: the front cone sees the obstacle's near rim from
    0.45 m, the replanned way passes it, and four cones leave blind sectors between them (the side cone sees
    it only abeam). Planned round the rim alone, the body met the obstacle's rest in a blind sector on both
    seeds of each of these scenes (trial fields 6, 9 and 10 so, one collision each). With the profile's
    `transit_caution` it must not touch it, and still sweep its lane. (The straight lanes' robot, whose
    transit the scenes were made for: the default's weave creeps past at 2.5 cm/s, and in the first scene did
    not touch the obstacle without the setting either.)"""
    sc = scenario(BESIDE_LANE % (oy, radius))  # the setting is on by default
    plain = _caution(sc, False)
    task = Task(task_id="t", robot="r1", kind="sweep", lanes=((lane_x, lane_y, lane_x + 0.25, lane_y),))
    for seed in range(2):
        run = drive(sc, [task], seed=seed, max_ticks=1200, record=True)
        assert not run.collisions(), f"seed {seed}: {run.collisions()}; events {run.events['r1'][-6:]}"
        a = run.agents["r1"]
        assert a.task_state == "done", f"seed {seed}: {a.task_state}; events {run.events['r1'][-6:]}"
        far = max(tr["r1"][0] for tr in run.truth)
        assert far > lane_x + 0.15, f"seed {seed}: the lane was not driven (centre got to x = {far:.3f})"
    # the scene is one that needs it: without the setting the body touches the obstacle
    assert drive(plain, [task], seed=0, max_ticks=1200).collisions()


# ----------------------------------------------------------------------------------------------------------
# mine fields: no run-over of a mine the agent had detected, across 50 seeded runs

MINES_EXPLORE = """
name = "minefield-explore"
[field]
width = 0.9
height = 0.6
[[mines]]
x = 0.35
y = %f
[[mines]]
x = 0.6
y = %f
[random]
seed = %d
mines = 3
min_spacing = 0.12
start_clearance = 0.2
[[robots]]
id = "r1"
start = [0.1, 0.3, 0.0]
goal = [0.8, 0.3]
[mission]
kind = "explore"
planner = "potential"
"""

MINES_SWEEP = """
name = "minefield-sweep"
[field]
width = 0.9
height = 0.6
[[mines]]
x = 0.38
y = %f
[[mines]]
x = 0.55
y = %f
[random]
seed = %d
mines = 3
min_spacing = 0.12
start_clearance = 0.2
[[robots]]
id = "r1"
start = [0.1, 0.3, 0.0]
[mission]
kind = "sweep"
"""

# three lanes of point h, boustrophedon, swath apart, well inside the field for the body
SWEEP_LANES = ((0.25, 0.25, 0.65, 0.25), (0.65, 0.295, 0.25, 0.295), (0.25, 0.34, 0.65, 0.34))


def _minefield_runs(kind: str) -> tuple[list[tuple[int, Contact]], list[tuple[int, Contact]], int]:
    known, unknown, metal = [], [], 0
    for seed in SEEDS_MANY:
        rng = np.random.default_rng(seed)
        if kind == "explore":
            sc = scenario(
                MINES_EXPLORE % (0.3 + rng.uniform(-0.02, 0.02), 0.3 + rng.uniform(-0.02, 0.02), seed)
            )
            r = sc.robots[0]
            task = Task(task_id="exp", robot=r.id, kind="explore", goal=r.goal, planner="potential")
            max_ticks = 500
        else:
            sc = scenario(
                MINES_SWEEP % (0.25 + rng.uniform(-0.015, 0.015), 0.295 + rng.uniform(-0.015, 0.015), seed)
            )
            task = Task(task_id="sweep", robot="r1", kind="sweep", lanes=SWEEP_LANES)
            max_ticks = 600
        run = drive(sc, [task], seed=seed, max_ticks=max_ticks)
        known += [(seed, c) for c in run.known_run_overs]
        unknown += [(seed, c) for c in run.unknown_run_overs]
        metal += sum(d.kind == "metal" for _, d in run.detections["r1"])
    return known, unknown, metal


@pytest.mark.parametrize("kind", ["explore", "sweep"])
def test_minefield_no_run_over_of_a_detected_mine_in_50_runs(kind):
    known, unknown, metal = _minefield_runs(kind)
    # run-overs of undetected mines (detector misses, the body wider than the swath) are reported, not failed
    print(
        f"\n{kind}: {len(SEEDS_MANY)} runs, {metal} metal detections, {len(known)} run-overs of detected mines, "
        f"{len(unknown)} run-overs of undetected mines"
    )
    assert metal > 0, "no metal was ever detected: the scene does not test the safety stop"
    assert not known, (
        f"{kind}: {len(known)} run-overs of mines the agent had already detected (seed, contact): {known[:10]}; "
        f"({len(unknown)} run-overs of undetected mines besides)"
    )


ONE_MINE = """
name = "one-mine"
[field]
width = 0.9
height = 0.4
[[mines]]
x = %f
y = %f
[[robots]]
id = "r1"
start = [0.1, 0.2, 0.0]
[mission]
kind = "sweep"
"""


# the straight lanes' robot (the default profile weaves: shared/profiles/thesis-robot-straight.toml); the
# next two tests are about its pass again and its lane speed (weaving, a mine found is turned over again on the
# spot, its body creeps at 2.5 cm/s: the 50 seeded mine fields below and the weave's own tests hold for it)
ONE_MINE_STRAIGHT = ONE_MINE.replace('start = [0.1, 0.2, 0.0]\n',
                                     'start = [0.1, 0.2, 0.0]\nprofile = "thesis-robot-straight"\n')


def test_a_mine_found_on_a_lane_is_passed_over_again_no_nearer_than_the_first_stop():
    """The robot backs off a mine it has just found and passes over it again the same way, up to where its body
    stopped the first time less a margin: the second detection is a second look for the fleet, and the body
    never gets nearer the mine than at the first stop."""
    seen_again = missed_twice = first_misses = 0
    for seed in range(20):
        rng = np.random.default_rng(seed)
        mine = (0.5 + rng.uniform(-0.02, 0.02), 0.2 + rng.uniform(-0.02, 0.02))
        sc = scenario(ONE_MINE_STRAIGHT % mine)
        task = Task(task_id="sweep", robot="r1", kind="sweep", lanes=((0.25, 0.2, 0.75, 0.2),))
        run = drive(sc, [task], seed=seed, max_ticks=500, record=True)
        near = [(t, d) for t, d in run.detections["r1"] if d.kind == "metal"
                and math.hypot(d.x - mine[0], d.y - mine[1]) < 0.04]
        if not near:
            first_misses += 1  # the first pass missed it (pd 0.9; the body, wider than the swath, runs over it)
            continue
        t1 = near[0][0]
        assert not run.known_run_overs and not run.unknown_run_overs, f"seed {seed}: {run.sim.contacts()}"
        gap = [math.hypot(tr["r1"][0] - mine[0], tr["r1"][1] - mine[1]) for tr in run.truth]
        first_stop = min(gap[t1 : t1 + 8])
        after = min(gap[t1 + 8 :])
        assert after >= first_stop - 0.003, f"seed {seed}: the body came {first_stop - after:.4f} m nearer"
        if len(near) >= 2:
            seen_again += 1
            # the same candidate for the fleet: within the mine map's match radius (2 footprint radii)
            assert math.hypot(near[1][1].x - near[0][1].x, near[1][1].y - near[0][1].y) < 0.05
        else:
            assert "passed over it again and saw nothing" in run.events["r1"], run.events["r1"]
            missed_twice += 1
        assert run.agents["r1"].state != "moving", f"seed {seed}: still moving after {run.ticks} ticks"
    print(f"\n{20 - first_misses} mines found, {seen_again} seen again, {missed_twice} missed by both passes again")
    assert seen_again >= 0.8 * (20 - first_misses)


def test_a_lane_past_a_known_mine_is_swept_as_a_lane_up_to_the_keep_out_and_beyond_it():
    """A lane whose body would cross a known mine's keep-out half way along: the part before the keep-out is
    driven as a lane (the lane's line, the lane's speed), then a detour round the keep-out, then the rest of the
    lane. (The detour used to start at the lane's start: the free part before the mine was driven as a transit,
    at the side-lead speed and off the lane's line, and left strips unswept beside the neighbouring lanes.)"""
    mine = (0.5, 0.24)
    sc = scenario(ONE_MINE_STRAIGHT % mine)
    task = Task(task_id="sweep", robot="r1", kind="sweep", lanes=((0.15, 0.2, 0.8, 0.2),))
    kinds: list[tuple[float, str, float]] = []

    def on_tick(tick: int, run: Run) -> None:
        if tick == 0:
            run.agents["r1"].on_known_mine(*mine)
        a = run.agents["r1"]
        if a.legs and a.legs[0].track is not None:
            kinds.append((a.odom.h[0], a.legs[0].kind, a._last_u))

    run = drive(sc, [task], seed=0, max_ticks=1500, on_tick=on_tick)
    a = run.agents["r1"]
    assert a.state != "moving", f"still moving after {run.ticks} ticks"
    assert not run.known_run_overs and not run.collisions(), run.sim.contacts()
    keep = a.profile.body_radius_m + a.profile.keepout_radius_m
    before = [(k, u) for x, k, u in kinds if 0.2 <= x <= mine[0] - keep - 0.03 and u > 0.0]
    assert before and all(k == "lane" for k, _ in before), sorted({k for k, _ in before})
    assert max(u for _, u in before) > a.side_safe_speed + 0.02  # at the lane's speed, not a transit's
    beyond = [k for x, k, u in kinds if x >= mine[0] + keep + 0.03 and u > 0.0]
    assert "lane" in beyond
    xs = np.arange(0.2, mine[0] - keep - 0.03, 0.01)
    r, c = a.grid.world_to_cell(xs, np.full_like(xs, 0.2))
    assert a.swept[r, c].all(), "the lane's free part before the keep-out is not all swept"



@pytest.mark.parametrize(("travelled_m", "second_x"), [(0.0, 0.2), (20.0, 0.4)])
def test_a_transit_back_over_the_robots_own_lane_goes_at_the_swept_speed(travelled_m, second_x):
    """A lane, then a transit back along it to a second lane's start: the transit is over ground the robot's
    own detector has just swept, so it goes at the mine-safe speed, not the side-lead speed.

    - Second lane at 0.2 m: the transit ends with h beyond the first lane's start (it turns on the spot into
      the second lane there), on ground not swept; it used to go at the side-lead speed all the way, since
      not all of its path was over swept ground.
    - After 20 m of travel: the odometry's uncertainty (4 cm) is more than the footprint's radius (2.5 cm).
      The footprint used to be shrunk by all of it, so nothing counted as swept any more and every transit
      crawled. What matters is the drift between sweeping the ground and coming back over it: under a metre."""
    sc = scenario(ONE_MINE % (0.85, 0.03))  # the mine in a far corner, off the lanes
    task = Task(task_id="sweep", robot="r1", kind="sweep",
                lanes=((0.15, 0.2, 0.75, 0.2), (second_x, 0.2, second_x + 0.1, 0.2)))
    back: list[float] = []

    def on_tick(tick: int, run: Run) -> None:
        a = run.agents["r1"]
        if tick == 0:
            a.odom.distance_m = travelled_m  # as if it came from far into its mission
        hx = a.odom.h[0]
        if a.lanes_done >= 1 and a.legs and a.legs[0].kind == "transit" and second_x + 0.15 <= hx <= 0.6:
            back.append(a._last_u)

    run = drive(sc, [task], seed=0, max_ticks=1500, on_tick=on_tick)
    a = run.agents["r1"]
    assert a.state != "moving" and a.lanes_done == 2, (a.state, a.lanes_done, run.events["r1"][-5:])
    assert not run.sim.contacts(), run.sim.contacts()
    assert back, "no transit back along the lane"
    assert max(back) > a.side_safe_speed + 0.03, (max(back), a.side_safe_speed, a.safe_speed)
    assert max(back) <= a.safe_speed + 1e-9


def test_a_hop_over_swept_ground_slows_down_short_of_unswept_ground_and_beside_a_known_mine():
    """The swept speed holds along a straight hop up to SWEPT_LEAD_M short of the first point of its path (h or
    the body behind it) not over swept ground, and never within a body radius, a keep-out and a footprint
    radius of a known mine: a found mine lies up to its keep-out off where it was reported (a transit at the
    swept speed on from a back-off ran its body over one found 2.3 cm from it, in one of 24 seeds of the
    fault runs' field)."""
    sc = scenario(ONE_MINE % (0.85, 0.03))
    a = AgentCore(sc.robots[0], sc.profile(sc.robots[0]), sc)
    for x in np.arange(0.1, 0.6, 0.005):  # h swept along y = 0.2 from 0.17 to 0.67
        a.odom.x, a.odom.y, a.odom.phi = float(x), 0.2, 0.0
        a._mark_swept()
    a.odom.x = 0.55
    hop = Leg("transit", (0.3, 0.2))
    hop.hops = deque()
    hop.track = PathTrack.from_points(np.array([[0.6, 0.2], [0.3, 0.2]]))  # h back along it, the body behind
    assert a._swept_until(hop) == math.inf
    long_hop = Leg("transit", (0.1, 0.2))
    long_hop.track = PathTrack.from_points(np.array([[0.6, 0.2], [0.1, 0.2]]))  # on past the swept ground
    until = a._swept_until(long_hop)
    edge = 0.17 - a.profile.detector_radius_m  # where h leaves the swept ground
    assert abs(until - (0.6 - edge)) <= 0.015, (until, 0.6 - edge)
    a.on_known_mine(0.4, 0.3)  # 10 cm beside the hop's line
    near = a.profile.body_radius_m + a.profile.keepout_radius_m + a.profile.detector_radius_m
    first = 0.6 - (0.4 + math.sqrt(near**2 - 0.1**2))  # where h first comes within `near` of it
    assert abs(a._swept_until(hop) - first) <= 0.011, (a._swept_until(hop), first)

TURN_MINE = """
name = "turn-mine"
[field]
width = 0.7
height = 0.7
[[mines]]
x = 0.3495
y = 0.2495
[[robots]]
id = "r1"
start = [0.3, 0.2, 0.0]
[mission]
kind = "sweep"
"""


def test_a_mine_found_turning_on_the_spot_is_turned_over_again_with_the_body_standing_still():
    """The lane starts with a quarter turn on the spot, whose arc of h crosses a mine: the robot turns back over
    it and forward again (each turn a pass of h, the body moving nowhere) before it backs off."""
    seen_again = 0
    for seed in range(10):
        sc = scenario(TURN_MINE)
        task = Task(task_id="sweep", robot="r1", kind="sweep", lanes=((0.3, 0.27, 0.3, 0.6),))
        run = drive(sc, [task], seed=seed, max_ticks=300, record=True)
        ev = run.events["r1"]
        if not any(e.startswith("metal at") for e in ev):
            continue  # the detector missed it on the first turn (pd 0.9)
        assert "turning over the mine at" in " ".join(ev), ev[:6]
        assert not run.known_run_overs and not run.unknown_run_overs, run.sim.contacts()
        metal = [t for t, d in run.detections["r1"] if d.kind == "metal"]
        # from the first detection to the end of the turns the centre stands still (then it backs off)
        t_end = next((t for t, c in enumerate(run.commands) if t > metal[0] and c["r1"][0] != 0.0), len(run.truth))
        drift = max(math.hypot(tr["r1"][0] - 0.3, tr["r1"][1] - 0.2) for tr in run.truth[metal[0]:t_end])
        assert drift < 0.003, f"seed {seed}: the body moved {drift:.4f} m during the turns"
        seen_again += len(metal) > 1
    assert seen_again >= 6


@pytest.mark.parametrize("last_u", [0.0, 0.06])
def test_metal_found_as_the_body_starts_forward_from_a_turn_is_backed_off_from(last_u):
    """The odometry says "turning on the spot" in the first tick of a forward command after a turn (the motors'
    dead time): the body is about to move on, so the robot backs off rather than turning over the mine with the
    body standing (which let it coast over the mine it had just found). A true turn on the spot still turns."""
    sc = scenario(TURN_MINE)
    task = Task(task_id="sweep", robot="r1", kind="sweep", lanes=((0.3, 0.27, 0.3, 0.6),))
    a = drive(sc, [task], seed=0, max_ticks=1).agents["r1"]
    a.odom.u_mps, a.odom.w_radps = 0.0, 1.2
    a._last_u = last_u
    a.metal_prev = False
    events: list[str] = []
    tel = Telemetry(robot="r1", tick=2, stamp_s=0.2, wheel_l_radps=0.0, wheel_r_radps=0.0, metal=True)
    assert a._metal(tel, [], events)
    turned = "turning over the mine at" in " ".join(events)
    assert turned == (last_u == 0.0), events
    assert (a.backoff is None) == turned, (a.backoff, events)


# ----------------------------------------------------------------------------------------------------------
# two robots meeting: no collision, both arrive

TWO = """
name = "two-robots"
[field]
width = 1.0
height = 0.7
[[robots]]
id = "r1"
start = [%f, %f, %f]
goal = [%f, %f]
[[robots]]
id = "r2"
start = [%f, %f, %f]
goal = [%f, %f]
[mission]
kind = "navigate"
"""


def _two_robots(kind: str, seed: int) -> Scenario:
    rng = np.random.default_rng(seed)

    def j(s: float = 0.02) -> float:
        return float(rng.uniform(-s, s))

    if kind == "head-on":
        a = (0.15 + j(), 0.35 + j(), j(0.1), 0.85 + j(), 0.35 + j())
        b = (0.85 + j(), 0.35 + j(), math.pi + j(0.1), 0.15 + j(), 0.35 + j())
    else:
        up = math.atan2(0.4, 0.7)
        a = (0.15 + j(), 0.15 + j(), up + j(0.1), 0.85 + j(), 0.55 + j())
        b = (0.15 + j(), 0.55 + j(), -up + j(0.1), 0.85 + j(), 0.15 + j())
    return scenario(TWO % (a + b))


@pytest.mark.parametrize("kind", ["head-on", "crossing"])
def test_two_robots_meeting_do_not_collide_and_both_arrive_in_50_runs(kind):
    failures = []
    refused: list[tuple[int, str]] = []
    for seed in SEEDS_MANY:
        sc = _two_robots(kind, seed)
        tasks = [Task(task_id=f"nav-{r.id}", robot=r.id, kind="navigate", goal=r.goal) for r in sc.robots]
        # 60 s: transits over unswept ground go at the side-lead safe speed (0.05 m/s), and meeting costs a wait
        run = drive(sc, tasks, seed=seed, max_ticks=600)
        if run.collisions():
            failures.append((seed, "collision", run.collisions()[:2]))
            continue
        for r in sc.robots:
            a = run.agents[r.id]
            keep = a.grid.inflation_m + a.profile.keepout_radius_m
            if a.state == "failed" and any(math.hypot(r.goal[0] - mx, r.goal[1] - my) < keep for mx, my in a.mines):
                # a (false) metal detection next to the goal: refusing to drive into a suspected mine is right
                refused.append((seed, r.id))
                continue
            try:
                assert_arrived(run, r.id, r.goal, f"{kind} seed {seed}")
            except AssertionError as e:
                failures.append((seed, "not arrived", str(e)[:300]))
    assert not failures, f"{kind}: {len(failures)} failures in {len(SEEDS_MANY)} runs: {failures[:6]}"
    assert len(refused) <= 3, f"{kind}: goals refused for a detection next to them too often: {refused}"


@pytest.mark.parametrize("seed", range(5))
def test_a_robot_held_by_a_robot_standing_in_its_way_plans_round_it_and_arrives(seed):
    """r2 stands (idle, reporting its pose) on r1's straight way. r1 has the right of way, so it does not
    yield; its safety filter stops it short of r2. It plans round r2 and arrives. (The stop used to count as
    a wedge: 12 replans on the grid, which has no robots, gave the same path each time, and the leg was given
    up; two robots so met head-on on a field's edge each gave up a lane, left for the gap rounds.)"""
    rng = np.random.default_rng(seed)
    y = 0.35 + float(rng.uniform(-0.02, 0.02))
    sc = scenario(TWO % (0.15, y, 0.0, 0.85, y, 0.5 + float(rng.uniform(-0.03, 0.03)), y + float(rng.uniform(-0.01, 0.01)),
                         math.pi / 2, 0.5, 0.6))
    task = Task(task_id="nav-r1", robot="r1", kind="navigate", goal=(0.85, y))
    run = drive(sc, [task], seed=seed, max_ticks=900)
    assert not run.collisions(), run.collisions()[:2]
    assert_arrived(run, "r1", (0.85, y), f"seed {seed}")
    assert not any("giving up" in e for e in run.events["r1"]), run.events["r1"]


# ----------------------------------------------------------------------------------------------------------
# odometry: its uncertainty grows with distance, and it is honest about it


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-43.0, 43.0), st.floats(-43.0, 43.0)), min_size=1, max_size=60))
def test_odometry_sigma_grows_with_distance(wheels):
    p = RobotProfile()
    o = Odometry(0.0, 0.0, 0.0, p)
    prev_sigma, prev_dist = 0.0, 0.0
    for wl, wr in wheels:
        o.update(wl, wr, p.control_period_s)
        assert o.sigma_m >= prev_sigma and o.distance_m >= prev_dist
        if o.distance_m > prev_dist + 1e-9:
            assert o.sigma_m > prev_sigma
        prev_sigma, prev_dist = o.sigma_m, o.distance_m
    # the path length it counts is never shorter than the displacement
    assert o.distance_m + 1e-9 >= math.hypot(o.x, o.y)
    assert math.isclose(o.sigma_m, p.odometry_drift_per_m * o.distance_m, rel_tol=1e-9, abs_tol=1e-15)


@settings(max_examples=60, deadline=None)
@given(st.floats(-20.0, 20.0), st.floats(-20.0, 20.0), st.integers(1, 80))
def test_odometry_of_steady_wheel_speeds_stays_on_their_arc(wl, wr, ticks):
    """Steady wheel speeds drive an arc (or a line, or a turn on the spot): with `odometry_arcs` (the weave
    profile's) the pose lies on it tick after tick, to a micrometre (the mid-heading chord, sinc long). SPEC 3's
    forward Euler, the default, steps off it by up to u dt sin(w dt / 2) a tick: a weaving robot's heading
    swings 0.35 rad a tick."""
    p = RobotProfile(odometry_arcs=True)
    o = Odometry(0.1, -0.2, 0.3, p)
    u, w = uw_from_wheels(wr, wl, p)
    for k in range(1, ticks + 1):
        o.update(wl, wr, p.control_period_s)
        t = k * p.control_period_s
        if abs(w) > 1e-9:
            x = 0.1 + u / w * (math.sin(0.3 + w * t) - math.sin(0.3))
            y = -0.2 - u / w * (math.cos(0.3 + w * t) - math.cos(0.3))
        else:
            x, y = 0.1 + u * t * math.cos(0.3), -0.2 + u * t * math.sin(0.3)
        assert math.hypot(o.x - x, o.y - y) < 1e-6, (k, o.x, o.y, x, y)
        assert abs(wrap_angle(o.phi - 0.3 - w * t)) < 1e-9


STRAIGHT = """
name = "straight"
[field]
width = 1.2
height = 0.5
[[robots]]
id = "r1"
start = [0.1, 0.25, 0.0]
goal = [1.05, 0.25]
profile = "%s"
[mission]
kind = "navigate"
"""


def test_pose_sigma_grows_along_a_run_and_covers_the_true_error_on_a_slippery_floor():
    sc = scenario(STRAIGHT % "thesis-robot-slippery")
    assert sc.profile(sc.robots[0]).wheel_slip > 0
    r = sc.robots[0]
    sigmas, errors = [], []
    for seed in range(4):
        task = Task(task_id="nav", robot=r.id, kind="navigate", goal=r.goal)
        run = drive(sc, [task], seed=seed, max_ticks=600, record=True)
        a = run.agents[r.id]
        x, y, _ = run.true_pose(r.id)
        errors.append(math.hypot(a.odom.x - x, a.odom.y - y))
        sigmas.append(a.odom.sigma_m)
        assert a.odom.distance_m > 0.8, f"seed {seed}: the robot did not drive: {run.events[r.id]}"
    # sigma grows with distance: ~ drift per metre times path length
    assert all(s >= 0.5 * sc.profile(r).odometry_drift_per_m for s in sigmas)
    # on a slippery floor the true error stays within 3 sigma in most runs
    inside = sum(e <= 3 * s for e, s in zip(errors, sigmas, strict=True))
    assert inside >= 3, f"odometry error {errors} vs sigma {sigmas}: the agent trusts its odometry too much"


def test_pose_sigma_in_the_reported_poses_is_nondecreasing():
    sc = scenario(NAVIGATE % (0.3, 0.3, "astar"))
    r = sc.robots[0]
    sim = SimCore(sc, seed=0)
    a = AgentCore(r, sc.profile(r), sc)
    a.on_task(Task(task_id="nav", robot=r.id, kind="navigate", goal=r.goal))
    sig = []
    for _ in range(200):
        tel = sim.telemetries()[0]
        res = a.on_telemetry(tel)
        sig.append(res.pose.sigma_m)
        sim.set_command(r.id, res.command.u_mps, res.command.w_radps)
        sim.step()
    assert all(b >= s for s, b in zip(sig, sig[1:], strict=False))
    assert sig[0] == 0.0 and sig[-1] > sig[len(sig) // 4] > 0.0


# ----------------------------------------------------------------------------------------------------------
# tasks: pre-emption and stop


def test_a_new_task_preempts_the_old_one_cleanly():
    sc = scenario(NAVIGATE % (0.3, 0.3, "astar"))
    r = sc.robots[0]
    first = Task(task_id="t-first", robot=r.id, kind="navigate", goal=(0.88, 0.5))
    second = Task(task_id="t-second", robot=r.id, kind="navigate", goal=(0.3, 0.5))

    def swap(tick, run):
        if tick == 25:
            assert run.agents[r.id].state == "moving"
            assert run.agents[r.id].on_task(second)
            assert not run.agents[r.id].on_task(second), "a repeated task must not restart it"

    run = drive(sc, [first], seed=0, max_ticks=700, on_tick=swap, record=True)
    a = run.agents[r.id]
    st_ = a.status()
    assert st_.task_id == "t-second" and st_.task_state == "done" and a.goals_reached == 1
    assert "pre-empted" in st_.detail
    assert not a.legs
    assert_arrived(run, r.id, (0.3, 0.5), "pre-empted navigate")
    # after the switch the robot never went on toward the first goal: its true h came no nearer to it than the
    # second goal is (heading for the second goal may well bring it nearer the first, when both lie ahead)
    ax, ay = 0.88, 0.5
    prof = a.profile
    d = [
        math.hypot(
            x + prof.detector_offset_m * math.cos(p) - ax, y + prof.detector_offset_m * math.sin(p) - ay
        )
        for x, y, p in (t[r.id] for t in run.truth)
    ]
    stop_m = prof.path_vmax_mps * prof.stopping_time_s
    floor = math.hypot(0.3 - ax, 0.5 - ay)
    assert min(d[30:]) >= min(d[25], floor) - stop_m, "the robot kept driving toward the pre-empted goal"


def test_a_sweep_preempted_by_home_drops_its_lanes():
    sc = scenario(NAVIGATE % (0.3, 0.3, "astar"))
    r = sc.robots[0]
    sweep = Task(
        task_id="t-sweep", robot=r.id, kind="sweep", lanes=((0.2, 0.45, 0.8, 0.45), (0.8, 0.5, 0.2, 0.5))
    )
    home = Task(task_id="t-home", robot=r.id, kind="home")

    def swap(tick, run):
        if tick == 40:
            run.agents[r.id].on_task(home)
            assert all(leg.lane < 0 for leg in run.agents[r.id].legs), (
                "lanes of the old task left in the queue"
            )

    run = drive(sc, [sweep], seed=0, max_ticks=700, on_tick=swap)
    a = run.agents[r.id]
    assert a.status().task_id == "t-home" and a.state == "done"
    assert_arrived(run, r.id, r.start[:2], "home after sweep")


def test_a_stop_task_stops_the_robot():
    sc = scenario(NAVIGATE % (0.3, 0.3, "astar"))
    r = sc.robots[0]
    prof = sc.profile(r)
    stop_tick = 35
    seen = {}

    def stop(tick, run):
        if tick == stop_tick:
            seen["at"] = run.true_pose(r.id)
            run.agents[r.id].on_task(Task(task_id="t-stop", robot=r.id, kind="stop"))

    nav = Task(task_id="t-nav", robot=r.id, kind="navigate", goal=r.goal)
    run = drive(sc, [nav], seed=0, max_ticks=stop_tick + 30, until_idle=False, on_tick=stop, record=True)
    a = run.agents[r.id]
    assert a.status().state == "stopped" and a.status().task_id == "t-stop"
    moving = [c[r.id] for c in run.commands[stop_tick:]]
    assert all(u == 0.0 and w == 0.0 for u, w in moving), f"commands after stop: {moving[:5]}"
    assert max(abs(u) for u, _ in (c[r.id] for c in run.commands[:stop_tick])) > 0.0
    # the body coasts at most the stopping distance at the fastest speed, then stands still
    x0, y0, _ = seen["at"]
    x1, y1, _ = run.truth[-1][r.id]
    assert math.hypot(x1 - x0, y1 - y0) <= prof.path_vmax_mps * prof.stopping_time_s
    xa, ya, _ = run.truth[-10][r.id]
    assert math.hypot(x1 - xa, y1 - ya) < 1e-3


def test_link_lost_is_reported_and_cleared_by_the_next_tick():
    sc = scenario(NAVIGATE % (0.3, 0.3, "astar"))
    r = sc.robots[0]
    a = AgentCore(r, sc.profile(r), sc)
    a.on_task(Task(task_id="t", robot=r.id, kind="navigate", goal=r.goal))
    a.on_telemetry(Telemetry(robot=r.id, tick=1, stamp_s=0.1, wheel_l_radps=0.0, wheel_r_radps=0.0))
    assert a.on_link_lost() and not a.on_link_lost()
    assert a.status().state == "link_lost" and not a.status().link_ok
    res = a.on_telemetry(Telemetry(robot=r.id, tick=2, stamp_s=0.2, wheel_l_radps=0.0, wheel_r_radps=0.0))
    assert res.status_changed and a.status().link_ok and a.status().state == "moving"


SILENT = """
name = "silent"
[field]
width = 1.5
height = 1.0
[[robots]]
id = "r1"
start = [0.2, 0.2, 0.0]
[[robots]]
id = "r2"
start = [1.0, 0.6, 0.0]
[mission]
kind = "sweep"
"""


def test_a_silent_robot_is_planned_round_where_it_was_last_seen_until_it_reports_again():
    """A neighbour whose agent died stands where its watchdog stopped it: after silent_robot_s without its pose
    it is an obstacle of the planning grid (and of the safety filter); its next pose lifts that."""
    sc = scenario(SILENT)
    sim = SimCore(sc, seed=1)
    a = AgentCore(sc.robots[0], sc.profile(sc.robots[0]), sc)
    wait = a.profile.silent_robot_s
    a.on_other_pose("r2", 1.0, 0.6, 0.0, 0.0)
    events: list[str] = []
    while sim.time_s <= wait + 0.25:
        events += a.on_telemetry(sim.telemetry("r1")).events
        sim.step()
        if sim.time_s < wait:
            assert not a.grid.is_blocked(1.0, 0.6), "planned round before it was silent for long"
    assert "r2" in a.silent and a.grid.is_blocked(1.0, 0.6)
    assert any("r2 silent" in e for e in events)
    # its safety distance holds even though the pose is old: driving at it is stopped
    a.odom.x, a.odom.y, a.odom.phi = 1.0 - 0.14, 0.6, 0.0
    assert a._safety_filter(0.1, 0.0)[2]
    a.on_other_pose("r2", 1.0, 0.6, 0.0, sim.time_s)
    a.on_telemetry(sim.telemetry("r1"))
    assert "r2" not in a.silent and not a.grid.is_blocked(1.0, 0.6)


def test_a_neighbour_gone_silent_while_moving_is_planned_round_where_its_watchdog_stops_it():
    """Its last command runs on until its watchdog trips: the body stops past its last pose, along its velocity
    from its last two poses; the planning grid and the safety filter hold it there."""
    sc = scenario(SILENT)
    sim = SimCore(sc, seed=1)
    a = AgentCore(sc.robots[0], sc.profile(sc.robots[0]), sc)
    a.on_other_pose("r2", 0.99, 0.6, 0.0, 0.0)
    a.on_other_pose("r2", 1.0, 0.6, 0.0, 0.1)  # 0.1 m/s along +x
    while sim.time_s <= a.profile.silent_robot_s + 0.35:
        a.on_telemetry(sim.telemetry("r1"))
        sim.step()
    stop_x = 1.0 + 0.1 * a.profile.coast_time_s
    assert "r2" in a.silent
    sx, sy = a.silent["r2"]
    assert abs(sx - stop_x) < 1e-9 and abs(sy - 0.6) < 1e-9, f"planned round ({sx:.3f}, {sy:.3f})"
    assert a.grid.is_blocked(stop_x + 0.02, 0.6)
    # driving at where it stopped is stopped, from a place the last pose alone would have let pass
    a.odom.x, a.odom.y, a.odom.phi = stop_x, 0.6 - 0.175, math.pi / 2
    assert math.hypot(a.odom.x - 1.0, a.odom.y - 0.6) > 2 * a.profile.body_radius_m + 0.03 + 0.004
    assert a._safety_filter(0.1, 0.0)[2]

POCKET = """
name = "pocket"
[field]
width = 0.6
height = 0.4
[[robots]]
id = "r1"
start = [0.15, 0.316, 0.0]
[mission]
kind = "sweep"
"""


@pytest.mark.parametrize("clear_of_mines", [True, False])
def test_a_robot_boxed_in_over_ground_where_a_mine_was_found_since(clear_of_mines):
    """Seen in the fault runs: a robot stopped inside one keep-out's margin with another behind it and the
    field's corner beside had no free cell it could drive to without nearing a mine, and reported every task
    it was given done at once, for good. It went back along its own trail, over ground its body stood on. But
    here the mine that boxes it in (found by another robot, say) lies 3.6 cm beside the way it came: its body
    went over the mine undetected, and going back runs over a known mine (trial field-9 did so); no way round
    keeps the safety filter's distance from it either. With `way_out_clear_of_mines` (the default) it stays
    where it is, says it has no way out, and never nears the mine (the coordinator gives its work to the
    others); off, it goes back along its trail, no nearer the mine than on the way in, and out to its goal."""
    sc = way_out(scenario(POCKET), clear_of_mines)
    discs = ((0.463, 0.280),)
    phase = {"n": 0, "min_in": math.inf, "at_stop": math.inf, "min_out": math.inf}

    def gap(run: Run) -> float:
        x, y, _ = run.true_pose("r1")
        return min(math.hypot(x - mx, y - my) for mx, my in discs)

    def on_tick(tick: int, run: Run) -> None:
        a = run.agents["r1"]
        if phase["n"] == 0:
            phase["min_in"] = min(phase["min_in"], gap(run))
            if a.state != "moving" and tick > 5:
                for mx, my in discs:
                    a.on_known_mine(mx, my)
                x, y, _ = run.true_pose("r1")
                assert not a.grid.is_free(x, y) and a._escape() is None, "not boxed in: the test shows nothing"
                phase["at_stop"] = gap(run)
                a.on_task(Task(task_id="out", robot="r1", kind="home", goal=(0.2, 0.15)))
                phase["n"] = 1
        else:
            phase["min_out"] = min(phase["min_out"], gap(run))

    lane = Task(task_id="in", robot="r1", kind="sweep", lanes=((0.2, 0.316, 0.59, 0.316),))
    run = drive(sc, [lane], seed=0, max_ticks=600 if clear_of_mines else 1500, until_idle=False, on_tick=on_tick)
    assert phase["n"] == 1, "the robot never got into the corner"
    assert not run.collisions()
    events = run.events["r1"]
    if clear_of_mines:
        assert not any("boxed in: " in e for e in events), events
        assert any("no way out" in e for e in events), events
        assert phase["min_out"] >= phase["at_stop"] - 0.004, phase
        return
    assert any("boxed in: going back the way it came" in e for e in events), events
    x, y = run.true_h("r1")  # a goal is for the detector's point h
    assert math.hypot(x - 0.2, y - 0.15) < 0.03, f"boxed in for good, h at ({x:.3f}, {y:.3f}): {events[-6:]}"
    assert run.agents["r1"].task_state == "done"
    assert phase["min_out"] >= min(phase["min_in"], 0.075) - 0.004, phase


@pytest.mark.parametrize("status", ["candidate", "confirmed", "own report, rejected"])
def test_a_robot_boxed_in_beside_a_candidate_turns_over_it_again_and_gets_out_when_it_is_rejected(status):
    """Seen in the fault runs: a robot's detector, turning, raised a false alarm with the body in the field's
    corner; its keep-out, the corner and the way it came (its body had passed 3 cm from the point) left no way
    out that keeps clear of it, and nobody else could look at it with the robot standing there: boxed in for the
    rest of the mission. A candidate that is not confirmed and lies where the footprint passes when the body
    turns on the spot is looked at again from where it stands, turning (the body moves nowhere); the fleet's
    map rejects it on the look's readings, the keep-out is lifted, and the robot goes to its goal. A confirmed
    mine is not looked at again: the robot stays put. Its own report beside a rejected record, which the map
    has not counted yet, is lifted when the look sees nothing there."""
    sc = way_out(scenario(POCKET), True)
    cand: dict = {}
    phase = {"n": 0, "at_stop": math.inf, "min_look": math.inf}
    goal = (0.2, 0.15)

    def gap(run: Run) -> float:
        x, y, _ = run.true_pose("r1")
        return math.hypot(x - cand["xy"][0], y - cand["xy"][1])

    def on_tick(tick: int, run: Run) -> None:
        a = run.agents["r1"]
        if phase["n"] == 0 and a.state != "moving" and tick > 5:
            o = a.odom
            bearing = math.atan2(goal[1] - o.y, goal[0] - o.x)  # between the robot and its goal
            cx = o.x + a.profile.detector_offset_m * math.cos(bearing)
            cy = o.y + a.profile.detector_offset_m * math.sin(bearing)
            cand["xy"] = (cx, cy)
            if status == "own report, rejected":  # beside an old rejected record, not counted by the map yet
                a.own_reports.append((cx, cy))
                a.report_hits[(cx, cy)] = 1
                a.on_map_mines([MineRecord(0, cx, cy, 0.1, "rejected", 1)])
            else:
                a.on_map_mines([MineRecord(0, cx, cy, 0.9, status, 1)])
            x, y, _ = run.true_pose("r1")
            assert not a.grid.is_free(x, y) and a._escape() is None, "not boxed in: the test shows nothing"
            phase["at_stop"] = gap(run)
            a.on_task(Task(task_id="out", robot="r1", kind="home", goal=goal))
            phase["n"] = 1
        elif phase["n"] == 1:
            phase["min_look"] = min(phase["min_look"], gap(run))
            looked = any("turning over it again" in e for e in run.events["r1"])
            if looked and not (a.legs and a.legs[0].own_look):  # the look is over: the fleet rejects it
                if status == "candidate":
                    a.on_map_mines([MineRecord(0, *cand["xy"], 0.2, "rejected", 1)])
                phase["n"] = 2

    lane = Task(task_id="in", robot="r1", kind="sweep", lanes=((0.2, 0.316, 0.59, 0.316),))
    run = drive(sc, [lane], seed=0, max_ticks=900, until_idle=False, on_tick=on_tick)
    events = run.events["r1"]
    assert not run.collisions()
    assert phase["min_look"] >= phase["at_stop"] - 0.004, f"the body moved toward the candidate: {phase}"
    if status == "confirmed":
        assert phase["n"] == 1 and not any("turning over it again" in e for e in events), events
        assert any("no way out" in e for e in events), events
        return
    assert phase["n"] == 2, f"no look from where it stands: {events[-6:]}"
    x, y = run.true_h("r1")
    assert math.hypot(x - goal[0], y - goal[1]) < 0.03, f"boxed in for good, h at ({x:.3f}, {y:.3f}): {events[-6:]}"


def test_own_reports_of_one_mine_become_the_maps_record():
    """A robot's several reports of one mine (a pass again, a turn over it: a few centimetres apart) were each a
    keep-out of its own beside the fleet's fused candidate, walling in more ground than the mine needs. Once the
    map shows a live record within OWN_REPORT_MERGE_M of a report, the record's keep-out stands for it. A report
    the map has not counted yet stays, even beside a rejected record (metal seen again there, not fused yet);
    once the map has counted it (the record's hits went up) and holds it rejected, it is lifted."""
    sc = scenario(POCKET)
    a = AgentCore(sc.robots[0], sc.profile(sc.robots[0]), sc)
    far = (0.25, 0.10)
    a.own_reports += [(0.40, 0.20), (0.43, 0.21), (0.40, 0.23), far]
    a.report_hits[far] = 1  # made beside a record with one hit already: not counted by the map yet
    a._sync_mines()
    for _ in range(2):
        a.on_map_mines([MineRecord(0, 0.415, 0.212, 0.9, "candidate", 3), MineRecord(1, *far, 0.1, "rejected", 1)])
        assert len(a.mines) == 2 and far in a.mines, a.mines
        (mx, my), = (m for m in a.mines if m != far)
        assert math.hypot(mx - 0.415, my - 0.212) <= 0.02, "one keep-out, within 2 cm of the record, stands for it"
        assert a.grid.is_blocked(0.415, 0.212) and a.grid.is_blocked(*far)
    # a point only the dropped report at (0.40, 0.23) kept out of: 10.5 cm beyond it from the record
    ux, uy = (0.40 - 0.415) / math.hypot(0.015, 0.018), (0.23 - 0.212) / math.hypot(0.015, 0.018)
    assert not a.grid.is_blocked(0.40 + 0.105 * ux, 0.23 + 0.105 * uy), "a dropped report's keep-out stayed"
    assert a.own_reports == [far]
    a.on_map_mines([MineRecord(0, 0.44, 0.19, 0.9, "candidate", 4), MineRecord(1, *far, 0.1, "rejected", 1)])
    assert sorted(a.mines) == sorted([far, (0.44, 0.19)]), "the keep-out follows the candidate the map moved"
    a.on_map_mines([MineRecord(0, 0.44, 0.19, 0.2, "rejected", 4), MineRecord(1, *far, 0.1, "rejected", 1)])
    assert a.mines == [far], "the record that stood for the reports was rejected: its keep-out is lifted"
    # the map has counted it (two hits now) and holds it rejected still (the misses before outweigh it): lifted
    a.on_map_mines([MineRecord(0, 0.44, 0.19, 0.2, "rejected", 4), MineRecord(1, *far, 0.1, "rejected", 2)])
    assert a.mines == [] and a.own_reports == []


def test_a_way_outs_floor_for_obstacles_does_not_let_the_body_into_a_keep_out():
    """A way out lets the safety filter's contact distance fall to the way's own least (`retrace_floor`). It was
    one floor for every contact: a way back past another robot's disc with no room to spare (0) let the body
    into a known mine's keep-out, and a fault-runs seed ran over that mine. Each kind of contact has its own
    floor: the keep-outs' is the way's least distance to them."""
    sc = scenario(POCKET)
    a = AgentCore(sc.robots[0], sc.profile(sc.robots[0]), sc)
    a.odom.x, a.odom.y, a.odom.phi = 0.3, 0.2, 0.0
    a.on_known_mine(0.39, 0.2)  # the keep-out's edge 5.5 cm ahead of the centre: within the filter's distance
    obstacle, keep_out = a._contact_parts(a.odom.x, a.odom.y)
    assert keep_out == pytest.approx(0.055) and obstacle > keep_out
    a.retrace_floor = (-0.002, keep_out - 0.002)
    assert a._safety_filter(0.1, 0.0)[2], "the body went on toward the keep-out, below the way's least to it"
    a.retrace_floor = (-0.002, -0.002)  # a way that itself goes that near it: let through, as before
    assert not a._safety_filter(0.1, 0.0)[2]


@pytest.mark.parametrize("clear_of_mines", [False, True])
def test_a_robot_in_a_pocket_goes_back_the_way_it_came_to_ground_its_goal_is_reachable_from(clear_of_mines):
    """Seen in the fault runs: a robot in the field's corner, its way out inflated shut by a keep-out that came
    while it stood there, was in a free pocket of one cell ("searched all 1 reachable cells") and reported every
    lane it was given unreachable. It goes back along its trail to where its goal can be planned to; with
    `way_out_clear_of_mines`, by a way planned round the keep-outs at the safety filter's margins."""
    sc = way_out(scenario(POCKET), clear_of_mines)
    phase = {"n": 0}

    def on_tick(tick: int, run: Run) -> None:
        a = run.agents["r1"]
        if phase["n"] == 0 and a.state != "moving" and tick > 5:
            x, y, _ = run.true_pose("r1")
            # keep-outs (found by another robot, say) on both sides of the way the robot came, none on it
            a.on_known_mine(x - 0.12, y - 0.115)
            a.on_known_mine(x - 0.12, y + 0.115)
            start = a._nearest_free(a.odom.x, a.odom.y)
            assert start is not None, "boxed in, not in a pocket: the other test's case"
            res = get_planner("astar").plan(a.grid, start, (0.2, 0.15))
            assert res.outcome == "no_path", f"not in a pocket: {res.outcome}"
            a.on_task(Task(task_id="out", robot="r1", kind="home", goal=(0.2, 0.15)))
            phase["n"] = 1

    lane = Task(task_id="in", robot="r1", kind="sweep", lanes=((0.2, 0.2, 0.59, 0.2),))
    run = drive(sc, [lane], seed=0, max_ticks=1500, until_idle=False, on_tick=on_tick)
    assert phase["n"] == 1
    how = "a way out planned at the safety margins" if clear_of_mines else "going back the way it came"
    assert any(f"in a pocket: {how}" in e for e in run.events["r1"]), run.events["r1"]
    x, y = run.true_h("r1")
    assert math.hypot(x - 0.2, y - 0.15) < 0.03, (f"stuck in the pocket, h at ({x:.3f}, {y:.3f}): "
                                                 f"{run.events['r1'][-6:]}")
    assert run.agents["r1"].task_state == "done" and not run.collisions()


SIDE_MINE = ONE_MINE.replace('start = [0.1, 0.2, 0.0]\n', 'start = [0.1, 0.2, 0.0]\nprofile = "%s"\n')  # and a profile


@pytest.mark.parametrize("profile", ["thesis-robot-straight", "thesis-robot-swing", "thesis-robot-weave",
                                     "thesis-robot"])
def test_a_mine_beside_the_footprint_is_swung_over_before_the_body_reaches_it(profile):
    """A mine 4-5 cm beside a lane's track lies under the 12 cm body but outside the 5 cm footprint: the
    thesis robot driving straight runs over it undetected. Swinging (profile.swing_rad), the robot stops
    before its body enters ground the detector has not passed over and turns h over it; weaving
    (profile.weave_period_s), h swings over it while the body creeps on over the ground swept: either way the
    mine is found and never run over. The body's cells are checked against the agent's own ground record on
    every tick."""
    found = run_over = 0
    swings, weaved = [], []
    for seed in range(10):
        rng = np.random.default_rng(seed)
        mine = (0.5 + rng.uniform(-0.03, 0.03), 0.2 + rng.choice([-1, 1]) * rng.uniform(0.04, 0.05))
        sc = scenario(SIDE_MINE % (mine[0], mine[1], profile))
        task = Task(task_id="sweep", robot="r1", kind="sweep", lanes=((0.25, 0.2, 0.75, 0.2),))
        run = drive(sc, [task], seed=seed, max_ticks=3000)
        run_over += bool(run.known_run_overs or run.unknown_run_overs)
        found += any(d.kind == "metal" and math.hypot(d.x - mine[0], d.y - mine[1]) < 0.05
                     for _, d in run.detections["r1"])
        swings.append(run.agents["r1"].swings)
        weaved.append(run.agents["r1"].weave_ticks)
    print(f"\n{profile}: 10 runs, {found} found, {run_over} run over, swings per run {swings}, ticks weaved {weaved}")
    if profile == "thesis-robot-straight":
        assert run_over >= 8, "the straight lane no longer runs over a mine beside its footprint: the test's premise"
    else:
        assert run_over == 0, f"{run_over} of 10 runs drove the body over the mine beside the track"
        assert found >= 9, f"the swing found the mine beside the track in {found} of 10 runs"
        if profile != "thesis-robot-swing":  # the default weaves (a false alarm at the lane's start may leave a run nothing to weave)
            assert sum(n > 50 for n in weaved) >= 8, f"lanes not weaved: ticks weaved {weaved}"


WALL_BESIDE = """
name = "wall-beside"
[field]
width = 1.0
height = 0.6
[[obstacles]]
x = 0.5
y = 0.168
width = 0.4
height = 0.1
known = true
[[robots]]
id = "r1"
start = [0.1, 0.3, 0.0]
[mission]
kind = "sweep"
"""


def test_a_weave_beside_a_known_obstacle_keeps_the_planners_clearance(monkeypatch):
    """A lane the lanes' clearance (body radius + 2.2 cm) beside a known wall: weaving, the heading swings 50
    degrees off the lane and the body's way wanders off its line; the creep toward the wall within the
    planner's clearance (body radius + plan_margin_m, 8 cm) waits for the sine's half that turns it away, so
    the true body stays at the planner's clearance (less the raster's 2 mm); without that rule it wandered
    to 7.6 cm, where a body 1-2 cm out by odometry (weaving, 0.4-1.6 cm in 36 m) meets the wall."""
    from shared.geometry import Rect

    wall = Rect(0.5, 0.168, 0.4, 0.1, known=True)
    task = Task(task_id="t", robot="r1", kind="sweep", lanes=((0.2, 0.3, 0.8, 0.3),))

    def nearest(seed: int) -> tuple[float, int]:
        run = drive(scenario(WALL_BESIDE), [task], seed=seed, max_ticks=3000, record=True)
        assert not run.collisions(), run.collisions()  # (a false alarm's keep-out may end the lane early)
        return min(float(wall.distance(tr["r1"][0], tr["r1"][1])) for tr in run.truth), run.agents["r1"].weave_ticks

    p = RobotProfile()
    need = p.body_radius_m + p.plan_margin_m
    got = [nearest(seed) for seed in range(4)]
    print(f"\nnearest the wall, ticks weaved: {got}")
    assert all(n > 200 for _, n in got), "the lane was not weaved"
    assert min(d for d, _ in got) >= need - 0.002, got
    monkeypatch.setattr(AgentCore, "_weave_clear", lambda self: True)
    assert nearest(0)[0] < need - 0.002, "without the rule the weave keeps the clearance too: the test shows nothing"


def _two_lanes_on_swept_ground(profile: str):
    """Two lanes and the transits round them with the swing or weave profile, checked on every tick: the
    cells under the body's disc were under the footprint before (or under the body, from its start), by what
    the sim's true poses say of it (a mine on any cell the body newly covers would have been under the
    footprint first: the simulator's detector sees a mine anywhere along h's move of a tick, the chord between
    two poses). Returns the run and the ticks the body went on such cells, with how many."""
    sc = scenario(SIDE_MINE % (0.88, 0.02, profile))  # the mine out of the way
    # and no false alarm: a keep-out on the lane's end would cut it short (what is checked is the ground)
    sc.profiles[profile] = replace(sc.profile("r1"), detector_false_alarm_per_m=0.0)
    task = Task(task_id="sweep", robot="r1", kind="sweep",
                lanes=((0.25, 0.2, 0.75, 0.2), (0.75, 0.32, 0.25, 0.32)))
    passed = None
    last_h = None
    bad = []

    def on_tick(tick, run):
        nonlocal passed, last_h
        a = run.agents["r1"]
        t = run.sim.truth().robots[0]
        cx, cy = a.ground.centres()
        body = (cx - t.x) ** 2 + (cy - t.y) ** 2 <= (a.profile.body_radius_m - 0.004) ** 2
        if passed is None:  # the ground under the whole body where it started
            passed = (cx - t.x) ** 2 + (cy - t.y) ** 2 <= a.profile.body_radius_m ** 2
        hx = t.x + a.profile.detector_offset_m * math.cos(t.phi)
        hy = t.y + a.profile.detector_offset_m * math.sin(t.phi)
        new = body & ~passed
        if new.any():
            bad.append((tick, int(new.sum())))
        x0, y0 = last_h or (hx, hy)
        chord = points_to_chords(cx.ravel(), cy.ravel(), np.array([x0]), np.array([y0]), np.array([hx]),
                                 np.array([hy]))[0].reshape(cx.shape)  # the simulator's detector's own distance
        passed |= body | (chord <= a.profile.detector_radius_m)
        last_h = (hx, hy)

    return drive(sc, [task], seed=3, max_ticks=6000, on_tick=on_tick), bad


def test_with_a_swing_the_body_only_goes_on_ground_the_detector_passed_over():
    """Swinging on the spot before the body would go on ground not yet under the footprint: never on it."""
    run, bad = _two_lanes_on_swept_ground("thesis-robot-swing")
    a = run.agents["r1"]
    assert a.lanes_done == 2, run.events["r1"][-10:]
    assert a.swings > 5
    assert not bad, f"the body went on {sum(n for _, n in bad)} cells never under the footprint, first {bad[:5]}"


def test_weaving_the_body_only_goes_on_ground_the_detector_passed_over_in_less_time_than_swinging():
    """Weaving (the heading swinging in a sine while the body creeps on as far as the ground swept lets it
    stop): the body never on ground not yet under the footprint either, and the two lanes done in at most
    70 % of the time the swing takes (measured: 62 %, 741 ticks against 1203, creeping at 2.5 cm/s; 51 % at
    4 cm/s)."""
    run, bad = _two_lanes_on_swept_ground("thesis-robot-weave")
    swing, _ = _two_lanes_on_swept_ground("thesis-robot-swing")
    a = run.agents["r1"]
    print(f"\ntwo lanes: weaving {run.ticks} ticks ({a.weave_ticks} weaved, {a.swings} swings), swinging "
          f"{swing.ticks} ticks ({swing.agents['r1'].swings} swings)")
    assert a.lanes_done == 2, run.events["r1"][-10:]
    assert a.weave_ticks > 100
    assert not bad, f"the body went on {sum(n for _, n in bad)} cells never under the footprint, first {bad[:5]}"
    assert run.ticks <= 0.7 * swing.ticks, f"weaving took {run.ticks} ticks, swinging {swing.ticks}"


@pytest.mark.parametrize("turning", [True, False])
def test_odometry_follows_the_robot_across_a_gap_in_its_telemetry(turning):
    """Ticks whose telemetry never reaches the agent (a link's gap, a router killed): the robot goes on with
    its last command (or its watchdog stops it), and the agent bridges the gap with the encoders' counts: its
    pose ends as near the truth as with no gap. Integrating the next tick's speeds over a capped dt instead
    lost the gap's motion: 0.5 rad of a turn on the spot, and the field's edge was mapped as obstacles."""

    def run(lost: range) -> tuple[float, float, int]:
        sc = scenario(ONE_MINE % (0.85, 0.05))
        sim = SimCore(sc, seed=1)
        agent = AgentCore(sc.robots[0], sc.profile(sc.robots[0]), sc)
        u, w = (0.0, 2.5) if turning else (0.1, 0.3)
        for tick in range(40):
            for tel in sim.telemetries():
                if tick not in lost:
                    agent.on_telemetry(tel)
            sim.set_command("r1", u, w)
            sim.step()
        for tel in sim.telemetries():
            agent.on_telemetry(tel)
        t, o = sim.truth().robots[0], agent.odom
        return abs(float(wrap_angle(o.phi - t.phi))), math.hypot(o.x - t.x, o.y - t.y), agent.encoder_gaps

    dphi0, dxy0, _ = run(range(0))
    dphi, dxy, gaps = run(range(20, 26))  # six ticks lost: longer than the dt cap of five
    assert gaps == 1
    assert dphi < dphi0 + 0.01, (dphi, dphi0)
    assert dxy < dxy0 + 0.002, (dxy, dxy0)


@pytest.mark.parametrize("turning", [True, False])
def test_odometry_bridges_a_long_gap_while_the_watchdog_stopped_the_robot(turning):
    """A fault run's simulator ran on 2000 ticks while its router was down and no agent heard it; the robot,
    turning on the spot when its commands stopped, turned 0.6 rad more before its watchdog stopped it. A gap
    that long is bridged as a short one is (a fixed cap of 600 ticks lost that turn), since the counts' turn is
    one the wheels could make in it."""
    sc = scenario(ONE_MINE % (0.85, 0.05))
    sim = SimCore(sc, seed=1)
    agent = AgentCore(sc.robots[0], sc.profile(sc.robots[0]), sc)
    u, w = (0.0, 2.5) if turning else (0.1, 0.3)
    lost = range(20, 2020)
    for tick in range(2040):
        for tel in sim.telemetries():
            if tick not in lost:
                agent.on_telemetry(tel)
        if tick not in lost:  # the agent answers only what it hears: the watchdog stops the robot in the gap
            sim.set_command("r1", u, w)
        sim.step()
    for tel in sim.telemetries():
        agent.on_telemetry(tel)
    t, o = sim.truth().robots[0], agent.odom
    assert agent.encoder_gaps == 1
    assert abs(float(wrap_angle(o.phi - t.phi))) < 0.02
    assert math.hypot(o.x - t.x, o.y - t.y) < 0.01


def test_odometry_does_not_bridge_counts_the_wheels_could_not_have_turned():
    """Counts further off than the wheels' top speed could turn them in the gap (a firmware reset's, its ticks
    counted on past the last ones heard) are not bridged: the pose does not jump with them."""
    sc = scenario(ONE_MINE % (0.85, 0.05))
    sim = SimCore(sc, seed=1)
    agent = AgentCore(sc.robots[0], sc.profile(sc.robots[0]), sc)
    for _ in range(10):
        sim.set_command("r1", 0.1, 0.0)
        sim.step()
        agent.on_telemetry(sim.telemetry("r1"))
    tel = sim.telemetry("r1")
    x0 = agent.odom.x
    jumped = replace(tel, tick=tel.tick + 10, enc_l=tel.enc_l + 100_000, enc_r=tel.enc_r + 100_000)
    agent.on_telemetry(jumped)
    assert agent.encoder_gaps == 0
    assert abs(agent.odom.x - x0) < 0.05, "the pose jumped with counts no wheel could have turned"


def way_out(sc: Scenario, clear_of_mines: bool) -> Scenario:
    """The scenario with its robots' profile's `way_out_clear_of_mines` set (on by default)."""
    for r in sc.robots:
        sc.profiles[r.profile] = replace(sc.profile(r), way_out_clear_of_mines=clear_of_mines)
    return sc


def test_a_way_out_does_not_go_back_over_the_approach_to_a_mine_it_found():
    """A trial's robot, in a pocket after backing off a mine it had found head-on, went back the way it came:
    the trail, reversed, first retraced the back-off, the coast past the detection and the approach, toward the
    mine, and the odometry's error and the coast ran the body over it, twice. With `way_out_clear_of_mines` no
    point of the way out comes nearer the mine than the body stands."""
    sc = scenario(ONE_MINE % (0.5, 0.2))
    sc = way_out(sc, True)
    a = AgentCore(sc.robots[0], sc.profile(sc.robots[0]), sc)
    for x in np.arange(0.1, 0.425, 0.005):  # in along y = 0.2; h (7 cm ahead) meets the mine at centre x 0.405
        a.trail.append((float(x), 0.2))
    for x in np.arange(0.425, 0.3975, -0.005):  # coasted to 0.425, backed off to 0.40 (still in the margin)
        a.trail.append((float(x), 0.2 + 0.3 * (0.425 - float(x))))
    a.odom.x, a.odom.y = a.trail[-1]
    a.on_known_mine(0.5, 0.2)
    found = a._retrace()
    assert found is not None, "no way out"
    path = _densify(found[0], 0.005)
    nearest = float(np.hypot(path[:, 0] - 0.5, path[:, 1] - 0.2).min())
    stands = math.hypot(a.odom.x - 0.5, a.odom.y - 0.2)
    assert nearest >= stands - 0.003, f"the way out comes within {nearest:.3f} m of the mine it found ({stands:.3f})"


@pytest.mark.parametrize("beside", [0.03, 0.06])
def test_a_way_out_does_not_go_back_over_a_mine_found_after_the_body_passed_it(beside):
    """On trial field-9 a robot's lane took its body over a mine its detector missed (3 cm beside the track);
    it found the mine from the next lane, and later, in a pocket, went back along its trail over the mine.
    Retraced ground is safe from obstacles, not from mines found since: with `way_out_clear_of_mines` no point
    of the way out is nearer a known mine than the body radius and the keep-out (9.5 cm), or than it stands. Standing 4 cm inside another's margin changes nothing for this one: each mine keeps its distance."""
    sc = scenario(ONE_MINE % (0.5, 0.1 + beside))
    sc = way_out(sc, True)
    a = AgentCore(sc.robots[0], sc.profile(sc.robots[0]), sc)
    trail = [(x, 0.1) for x in np.arange(0.1, 0.8, 0.005)]  # the first lane: its body over the mine
    trail += [(0.8, y) for y in np.arange(0.1, 0.3, 0.005)]  # up to the next lane
    trail += [(x, 0.3) for x in np.arange(0.8, 0.5499, -0.005)]  # west on it, stopped 10 cm short of a mine
    a.trail.extend((float(x), float(y)) for x, y in trail)
    a.odom.x, a.odom.y = a.trail[-1]
    mines = [(0.5, 0.1 + beside), (0.45, 0.3), (0.55, 0.26)]  # found from the next lane; the one it stopped
    for m in mines:  # at; one 4 cm from where it stands: the keep-outs wall the field's west end off
        a.on_known_mine(*m)
    got = 0
    for goal in (None, (0.15, 0.2)):
        found = a._retrace(goal)
        if found is None:
            continue
        got += 1
        pts = _densify(found[0], 0.005)
        for mx, my in mines:
            stands = math.hypot(a.odom.x - mx, a.odom.y - my)
            nearest = float(np.hypot(pts[:, 0] - mx, pts[:, 1] - my).min())
            assert nearest >= min(stands, 0.095) - 0.003, (goal, (mx, my), nearest, stands)
        assert a._contact_distance(*found[0][-1]) > 0.06  # out on free ground
    assert got, "no way out at all: the test shows nothing"
