"""The robot agent's pure core: one tick of telemetry in, one command and the agent's reports out.

No bus, no clock: the service calls `on_telemetry` for every tick the robot sends and publishes what it returns.
The same core drives a simulated robot and a real one; only the link differs.

A task becomes a queue of legs; each leg is a path of point h (the detector) followed with the path controller
of SPEC section 3 at a speed cap. Legs over ground that may not be swept run at the mine-safe speed of the
profile. On a metal detection the robot stops at once (the detector leads the body), reports it, marks a
keep-out disc, backs straight off over the ground it came from, and replans the rest of its leg around the disc.
Range readings near the robot become obstacles in its map, and the front cone's farther ones do through a log-odds
range grid (sonar.py); either triggers a replan when it cuts the robot's path.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from skimage.graph import MCP_Geometric

from services.robot_agent.control.path_following import PathTrack, path_step
from services.robot_agent.ground import GroundRecord
from services.robot_agent.odometry import Odometry
from services.robot_agent.planning import get_planner, smooth_path
from services.robot_agent.planning._core import segments_free
from services.robot_agent.sonar import RangeGrid
from shared import _cells
from shared.geometry import Circle
from shared.grid import OccupancyGrid
from shared.kinematics import RobotProfile, limit_wheels, pose_velocity, uw_from_wheels, wrap_angle
from shared.messages import Command, Pose, Status, Task, Telemetry, Trace
from shared.scenario import RobotSpec, Scenario


@dataclass
class Leg:
    """One stretch of a task: a path of point h (or a target, planned when the leg starts)."""

    kind: str  # "transit" (plan to target), "lane" (fixed path, sweeping), "scan" (fixed path, confirm)
    target: tuple[float, float]
    path: np.ndarray | None = None  # fixed path (lanes, scans); transits are planned when they start
    speed_mps: float = 0.0
    lane: int = -1
    track: PathTrack | None = None
    progress_m: float = 0.0
    approach: tuple[float, float] | None = None  # transit: unit direction of the lane it leads into
    start_heading: float | None = None  # turn on the spot to this heading before following the path
    end_heading: float | None = None  # and to this one at its end (the heading of the lane it leads into)
    aligned: bool = False
    replans: int = 0
    replan_xy: tuple[float, float] | None = None  # where the body was at the last replan
    swept_until_m: float | None = None  # how far along its path the leg is over swept ground (inf: all of it)
    hops: deque | None = None  # a straight-hop transit: the hops still to go, each (h path, heading)
    full_path: np.ndarray | None = None  # the whole planned path of h (for the viewer)
    own_look: bool = False  # a leg of the second look the robot takes at a mine it has just found
    turned: bool = False  # a look turning on the spot has turned: it stands still, then ends
    dwell_ticks: int = 0  # ticks to stand still at the end (a scan: the detector's reading of the last move
    # comes with the next telemetry, and the body coasts on for the stopping time)


def _is_disc(shape, radius_m: float) -> bool:
    """A disc the agent put in its grid with this radius (a mine's keep-out, a silent robot)."""
    return isinstance(shape, Circle) and abs(shape.radius - radius_m) < 1e-9


TRAIL_STEP_M = 0.005  # the body centre's trail: a point every this far
# a transit goes at the swept speed until h is this short of the first point of its path not over swept ground
# (h or the body behind it): what slowing from that speed to the side-lead speed takes (its stopping time at
# 0.12 m/s is 2.7 cm) and the 1 cm the path is sampled at
SWEPT_LEAD_M = 0.05
SWEPT_DRIFT_MARGIN_M = 0.003  # the odometry's drift over ten ticks at that speed (0.0025 m), rounded up
GROUND_STEP_M = 0.005  # the body over swept ground only: how finely the ground ahead is checked
MIN_LANE_PREFIX_M = 0.05  # a lane's free part before a blocked one is driven as a lane if at least this long
MAX_WEDGED_REPLANS = 12  # safety-stop replans from one place (within 2 cm) before the leg is given up
SWING_REACH_RAD = 0.25  # a swing to heading + b sweeps the footprint over a cell of bearing b + this
SWING_MAX_RAD = 1.6  # the widest swing (h abreast of the axle reaches the body's flanks)
GAP_TURN_SLACK = 1.5  # a gap is bridged if the counts' turn is within this times the wheels' top speed over it
CREEP_MPS = 0.02  # the slowest forward speed the guard holds the body to (slower asks for the motors' dead zone)
WEAVE_END_M = 0.03  # a weave hands the lane back to the path controller this far from its end (point h's)
WEAVE_ENTER_M = 0.03  # and begins only with the axle this near its line (and its heading within the swing)
WEAVE_KPHI = 3.0  # 1/s: the heading's feedback on the weave's sine
WEAVE_KE = 10.0  # rad/m: the heading's offset that steers the axle back onto the lane's line
WEAVE_STEER_MAX_RAD = 0.3
WEAVE_LEAD_S = 0.13  # the motors' dead time and time constant: the sine's turn rate is asked this early
WEAVE_AHEAD_M = 0.08  # a weave begins where the body's way this far ahead is not all on known ground, ends where it is
WEAVE_CLEAR_LOOK_M = 0.02  # a weave's creep toward an obstacle within the planner's clearance is read this far ahead
WEAVE_STALL_PERIODS = 1.5  # a weave whose body has not moved for this many periods stops, for a swing
WAY_OUT_SLACK_M = 0.004  # a planned way out keeps the safety filter's distance and this (the raster, diagonals)
UNSWEPT_COST = 4.0  # a planned way out's cost per metre over ground neither its detector nor its body has been on
# a robot's own metal report is the fleet map's live record within this (the coordinator's match radius, two
# footprint radii: a cluster that near a candidate is that candidate): the keep-out moves to where the map puts it
OWN_REPORT_MERGE_M = 0.05
RANGE_GRID_ACCEPT_M = 0.26  # a cell of the range grid with an object's evidence is mapped this near the body
SONAR_DISC_M = 0.006  # such a cell's disc in the planning grid (its own cell; the inflation does the rest)
# an echo gives an object's near rim only: transits are planned round a disc this size behind each one (the
# object's unseen rest). Four cones leave blind sectors between them: a transit planned past the rim alone
# turned toward the object and met the rest of it there (trial fields 6, 9 and 10, one collision each)
CAUTION_DISC_M = 0.08
CAUTION_RANGE_M = 0.35  # echoes this near give caution discs
CAUTIOUS_TASKS = ("sweep", "confirm", "home")  # the tasks whose transits keep off them
RANGE_GRID_MAX_TURN_RADPS = 0.2  # readings go into the range grid only driving nearly straight,
RANGE_GRID_MIN_SPEED_MPS = 0.02  # toward what the cone faces
VERDICT_WAIT_S = 5.0  # after a look from a box, how long the robot stands waiting for the map's verdict on it


def _densify(pts: np.ndarray, step_m: float) -> np.ndarray:
    """The polyline's vertices and points between them at most step_m apart."""
    out = [pts[:1]]
    for p, q in zip(pts[:-1], pts[1:], strict=True):
        n = max(1, int(math.ceil(float(np.hypot(*(q - p))) / step_m)))
        out.append(p + (q - p) * (np.arange(1, n + 1)[:, None] / n))
    return np.vstack(out)


def _simplify(pts: np.ndarray, tol_m: float) -> np.ndarray:
    """Ramer-Douglas-Peucker: the fewest of the points with the polyline within tol_m of them all."""
    keep = np.zeros(len(pts), dtype=bool)
    keep[[0, -1]] = True
    stack = [(0, len(pts) - 1)]
    while stack:
        i0, i1 = stack.pop()
        if i1 - i0 < 2:
            continue
        a, d = pts[i0], pts[i1] - pts[i0]
        n = float(np.hypot(*d))
        rel = pts[i0 + 1 : i1] - a
        dist = np.abs(d[0] * rel[:, 1] - d[1] * rel[:, 0]) / n if n > 1e-12 else np.hypot(rel[:, 0], rel[:, 1])
        k = int(np.argmax(dist))
        if dist[k] > tol_m:
            keep[i0 + 1 + k] = True
            stack += [(i0, i0 + 1 + k), (i0 + 1 + k, i1)]
    return pts[keep]


@dataclass
class Found:
    """A mine this robot has just found on a sweep, while it looks at it again (`AgentCore._start_own_look`)."""

    x: float
    y: float
    heading: float  # the body's heading when the detector saw it
    distance_m: float  # the odometry's distance travelled then
    reach_h: tuple[float, float]  # the farthest point h got along that heading before backing off
    passes: int = 0  # passes over it since
    turn: float = 0.0  # found turning on the spot: the turn's direction (+1 left, -1 right); 0 driving straight
    curve: bool = False  # found on a curve (or a slow turn): passed over again only by turning on the spot


@dataclass
class NewDetection:
    kind: str  # "metal" | "obstacle"
    x: float
    y: float
    size_m: float
    sigma_m: float


@dataclass
class TickResult:
    command: Command
    pose: Pose
    trace: Trace
    status_changed: bool = False
    events: list[str] = field(default_factory=list)
    detections: list[NewDetection] = field(default_factory=list)
    path: np.ndarray | None = None  # a new planned path to publish


def _prune_ends(path: np.ndarray, near_m: float) -> np.ndarray:
    """Drop the cell centres next to the exact start and goal that a grid planner puts in: they make a
    zig-zag of a few millimetres whose direction is meaningless, and the start's direction matters here."""
    p = np.asarray(path, dtype=float).reshape(-1, 2)
    if len(p) <= 2:
        return p
    d0 = np.hypot(*(p[1:-1] - p[0]).T)
    d1 = np.hypot(*(p[1:-1] - p[-1]).T)
    keep = (d0 >= near_m) & (d1 >= near_m)
    return np.vstack([p[:1], p[1:-1][keep], p[-1:]])


def _h_path(centre_path: np.ndarray, a: float, phi0: float) -> np.ndarray:
    """The path of point h that makes a trailing centre run along `centre_path`: each point moved forward by
    the offset a along the path's tangent (the current heading where the path has no direction yet)."""
    p = np.asarray(centre_path, dtype=float).reshape(-1, 2)
    if len(p) < 2:
        return p + a * np.array([math.cos(phi0), math.sin(phi0)])
    t = np.gradient(p, axis=0)
    n = np.hypot(t[:, 0], t[:, 1])
    ok = n > 1e-12
    t[ok] /= n[ok, None]
    t[~ok] = (math.cos(phi0), math.sin(phi0))
    return p + a * t


class AgentCore:
    """State of one robot agent: odometry, its own map, the current task as legs, and what it reports."""

    MAX_REPLANS = 6

    def __init__(self, spec: RobotSpec, profile: RobotProfile, scenario: Scenario, *,
                 pose: tuple[float, float, float] | None = None, distance_m: float = 0.0):
        self.spec = spec
        self.robot = spec.id
        self.profile = profile
        self.scenario = scenario
        x, y, phi = pose if pose is not None else spec.start
        self.odom = Odometry(x, y, phi, profile, distance_m=distance_m,
                             sigma_m=profile.odometry_drift_per_m * distance_m)
        self.home = tuple(float(v) for v in spec.start[:2])
        # obstacles are inflated by more than the border: the grid's cell-centre raster can under-draw a shape by
        # most of a cell, while the border is exact
        self.grid = OccupancyGrid.from_shapes(scenario.field.bounds, scenario.field.cell,
                                              scenario.resolved().known_obstacles,
                                              profile.body_radius_m + profile.plan_margin_m,
                                              border_m=profile.body_radius_m + profile.border_margin_m)
        self.safe_speed = profile.safe_sweep_speed_mps()
        # a mine first found by a lane may lie up to half the lane spacing off its track (beyond, the neighbouring
        # lane's footprint covers it too), where it enters the footprint nearer the body than on the track: a
        # mine 2.26 cm off a lane was run over at the on-track speed (0.122 m/s) in a trial, after its detection.
        # Lanes and looks go at the speed that stops short of such a mine (0.088 m/s with the default overlap).
        half_spacing = profile.detector_radius_m - scenario.mission.lane_overlap / 2
        self.lane_speed = min(self.safe_speed, profile.safe_sweep_speed_mps(lateral_m=half_spacing))
        # a look stands still at its end until the body has stopped and the detector's last reading is in
        self.scan_dwell = int(math.ceil(profile.stopping_time_s / profile.control_period_s)) + 1
        # on curves a mine can enter the footprint from its side, where it leads the body by less: transits over
        # ground not yet swept go at the speed that stops within that smaller lead
        side_lead = math.hypot(profile.detector_offset_m, profile.detector_radius_m) - profile.body_radius_m
        self.side_safe_speed = min(self.safe_speed, 0.8 * max(side_lead, 0.0) / profile.stopping_time_s)
        self.task: Task | None = None
        self.task_state = "none"
        self.state = "idle"
        self.detail = ""
        self.goals_reached = 0
        self.battery_v = 0.0
        self.link_ok = True
        self.last_stamp_s: float | None = None
        self.stamp_s = 0.0
        self.tick = 0
        self.legs: deque[Leg] = deque()
        self.metal_prev = False
        self.backoff: tuple[float, float] | None = None  # detection point we are backing away from
        self.stopped_by_robot = False  # the safety filter's last stop was for a robot, not an obstacle or keep-out
        self.found: Found | None = None  # the mine just found, while the robot passes over it again
        self.backoff_ticks = 0
        self.mines: list[tuple[float, float]] = []  # the keep-outs (_sync_mines): map, own reports, pinned
        self.own_reports: list[tuple[float, float]] = []  # own metal reports no live record of the map stands for
        self.map_live: list[tuple[float, float]] = []  # the last map's candidates and confirmed mines
        self.pinned: list[tuple[float, float]] = []  # mines known from elsewhere (on_known_mine)
        self.map_hits: list[tuple[float, float, int]] = []  # the last map's records: where, and the hits counted
        # each own report: the hits the map had counted within 3 cm when it was made (more since: fused)
        self.report_hits: dict[tuple[float, float], int] = {}
        self.confirmed: list[tuple[float, float]] = []  # the map's confirmed mines
        self.rejected: list[tuple[float, float]] = []  # and its rejected ones
        self.box_looks: list[tuple[float, float]] = []  # candidates looked at again because they boxed it in
        self.no_way_out = False  # the last plan found the body in a blocked cell with no way out
        # the candidate a look from a box was at, while the robot waits for the map's verdict on it: (x, y, until
        # when (set when the look is over; None while it lasts), own reports when the look began)
        self.verdict: tuple[float, float, float | None, int] | None = None
        # where the body centre has been (a point per TRAIL_STEP_M): the way back out of a pocket (_retrace)
        self.trail: deque[tuple[float, float]] = deque(maxlen=2000)
        # on a way out (_retrace): the least contact distance it has, to obstacles and the edge, and to keep-outs
        self.retrace_floor: tuple[float, float] | None = None
        self.retrace_end = (math.inf, math.inf)  # and where the retrace ends
        # other robots: id -> (x, y, phi, stamp_s); their scenario starts until their poses arrive, so the range
        # sensors do not map a neighbour as an obstacle in the first ticks
        self.others: dict[str, tuple[float, float, float, float]] = {
            r.id: (r.start[0], r.start[1], r.start[2], -1e9) for r in scenario.robots if r.id != spec.id
        }
        # the ground this robot's own detector has swept (cells of the planning grid): transits entirely over it
        # may go at full speed (SPEC section 5). Kept as a credit per cell: how far inside the footprint its
        # centre lay, plus the odometry's drift allowance at that moment (drift per metre times the distance
        # travelled then); a cell counts as swept while its credit covers the drift allowance now, that is while
        # the footprint's margin there exceeds the odometry's error relative to when it was swept (`swept`)
        self.swept_credit = np.full(self.grid.occupied.shape, -np.inf)
        # how many cells round a footprint's cell `_mark_swept` looks at
        self._stencil_k = int(math.ceil(profile.detector_radius_m / self.grid.cell_m)) + 1
        self.others_moved: dict[str, float] = {}  # when each other robot last moved (its stamp)
        self.others_v: dict[str, tuple[float, float]] = {}  # each other robot's velocity, from its last two poses
        # robots silent for silent_robot_s (agent dead, link cut): planned round where they stop, since a stopped
        # robot's body stays in the field (its watchdog stops it); lifted when its poses come again
        self.silent: dict[str, tuple[float, float]] = {}
        self.known_shapes = scenario.resolved().known_obstacles
        self.range_grid = RangeGrid(scenario.field.bounds, scenario.field.cell, profile.range_cone_rad)
        # with `transit_caution`: the discs behind echoes that transits are planned round (`_caution_from`,
        # `_transit_grid`), and the cells within half a disc of their centres (no other centre goes there)
        self.caution: list[tuple[float, float, float, float]] = []  # centre, and the arc point it is behind
        self.caution_new: list[tuple[float, float]] = []  # added this tick
        self._transit_cache: tuple[tuple, OccupancyGrid] | None = None  # the last `_transit_grid`, by what made it
        self._caution_cover = np.zeros(self.grid.occupied.shape, dtype=bool)
        self._range_rebuilt_tick = -10**9
        self.wait_ticks = 0
        self._last_u = 0.0
        self._prog_ref: tuple[float, float, float] | None = None
        self._noprog_s = 0.0
        self._stall_ticks = 0
        self._stall_xy: tuple[float, float] | None = None
        self.retreat_m = 0.0  # reversed so far to give way, in this wait
        self.lanes_done = 0
        self.lanes_skipped = 0
        self.checked_version = -1  # the grid version the current leg was last checked against
        self.safety_stops = 0
        self.safety_streak = 0
        self.gave_up = False
        self.confirm_target: tuple[float, float] | None = None
        self.lifted: tuple[float, float] | None = None  # the candidate whose keep-out a look has lifted
        self._edt = None
        self._edt_version = -1
        self._turn_sign = 0.0  # the direction of the turn on the spot in progress (0: none)
        # the body over swept ground only (profile.swing_rad > 0): the cells the detector's footprint has passed
        # over or the body has stood on, in the odometry's frame (between two recent poses its error is the
        # drift between them: millimetres); the headings of a swing under way; where the last one was made
        self.ground = GroundRecord(scenario.field.bounds)
        # a sweep mission's rule: the thesis's tasks (navigate, explore: each robot to its goal) drive as the
        # thesis robot did, the body over whatever lies on its way (the baseline the sweep is measured against)
        self.swept_ground_only = profile.swing_rad > 0.0 and scenario.mission.kind == "sweep"
        self.swing: list[float] = []
        self.last_enc: tuple[int, int, int] | None = None  # (tick, enc_l, enc_r) of the last telemetry
        self.encoder_gaps = 0  # gaps in the ticks bridged with the encoders' counts
        self._wedged_xy: tuple[float, float] | None = None  # where the safety stops' replans began
        self._wedged_n = 0  # and how many there have been since, the body not getting 2 cm away
        self.swing_xy: tuple[float, float] | None = None
        self.swings = 0
        self.unswept_steps = 0  # steps the body took onto ground no swing from there could reach
        # weaving along a lane (profile.weave_period_s > 0): the sine's time, whether this and the last tick weaved,
        # ticks the body stood still in it, where a stalled weave left off (none again until the body moves on)
        self._weave_clock = 0.0
        self._weaved = False
        self._weaved_last = False
        self._weave_still = 0
        self._weave_stalled_xy: tuple[float, float] | None = None
        self._h_before: tuple[float, float] | None = None
        self.weave_ticks = 0

    # -- the world ------------------------------------------------------------------------------------------
    def on_other_pose(self, robot: str, x: float, y: float, phi: float, stamp_s: float) -> None:
        if robot == self.robot:
            return
        prev = self.others.get(robot)
        if prev is None or math.hypot(x - prev[0], y - prev[1]) > 0.003 or abs(phi - prev[2]) > 0.05:
            self.others_moved[robot] = stamp_s
        v = pose_velocity(prev[0], prev[1], prev[3], x, y, stamp_s) if prev is not None else None
        if v is not None:
            self.others_v[robot] = v
        self.others[robot] = (x, y, phi, stamp_s)

    def _track_silent(self, events: list[str]) -> None:
        """A robot whose pose has not come for silent_robot_s becomes an obstacle of the planning grid where it
        was last seen (where it stood at the start if it never reported); it stops being one when it reports."""
        wait = self.profile.silent_robot_s
        if self.stamp_s < wait:
            return
        back = []
        for rid, (x, y, phi, st) in self.others.items():
            quiet = self.stamp_s - st > wait
            if quiet and rid not in self.silent:
                # where it stops if its agent died: its last command runs on until the watchdog. A robot killed
                # on the agent-kill test's field stood 3.8 cm past its last pose, and another drove into it
                x, y = self.profile.coasted(x, y, *self.others_v.get(rid, (0.0, 0.0)))
                self.others[rid] = (x, y, phi, st)
                self.silent[rid] = (x, y)
                self.grid.add_disc(x, y, self._robot_disc_m())
                events.append(f"{rid} silent for {wait:.1f} s: planned round where it stops, at ({x:.3f}, {y:.3f})")
            elif not quiet and rid in self.silent:
                back.append(rid)
        if back:
            gone = [self.silent.pop(rid) for rid in back]
            self._rebuild_grid_without(gone, self._robot_disc_m())
            events.append(f"{', '.join(back)} reporting again: no longer an obstacle")

    def _robot_disc_m(self) -> float:
        """The disc that stands for another robot in the planning grid: with the grid's inflation, a planned
        centre keeps the safety filter's robot distance (2 body radii + 0.03) and a little more."""
        return max(self.grid.cell_m, self.profile.robot_plan_gap_m - self.grid.inflation_m)

    def _rebuild_grid_without(self, points: list[tuple[float, float]], radius_m: float,
                              within_m: float = 0.03) -> None:
        """The planning grid without the discs of this radius within `within_m` of these points (a silent robot
        heard again, range-grid cells seen empty)."""
        exact = {(round(x, 6), round(y, 6)) for x, y in points} if within_m < 1e-5 else None

        def lifted(s) -> bool:
            if not _is_disc(s, radius_m):
                return False
            if exact is not None:
                return (round(s.x, 6), round(s.y, 6)) in exact
            return any(math.hypot(s.x - x, s.y - y) <= within_m for x, y in points)

        kept = [s for s in self.grid.shapes if not lifted(s)]
        g = OccupancyGrid.from_shapes(self.scenario.field.bounds, self.grid.cell_m, kept, self.grid.inflation_m,
                                      border_m=self.grid.border_m)
        g.version = self.grid.version + 1
        self.grid = g

    def on_known_mine(self, x: float, y: float) -> None:
        """A mine the fleet knows from elsewhere than the map (a test, an operator): keep out of it until a
        rejection lifts it."""
        self.pinned.append((x, y))
        self._sync_mines()

    def on_map_mines(self, records) -> None:
        """The fleet's mine map (MineRecord-like: x, y, status): keep out of its candidates and confirmed mines,
        where the map puts them now (a candidate moves to its better estimate as hits come: the place it had
        is no keep-out any more). A rejected record lifts what was pinned there, unless a live one lies there
        too (a rejected duplicate must not uncover the real mine beside it).
        An own report the map shows (a live record within OWN_REPORT_MERGE_M) is that record from now on: the
        keep-out moves to the fused position, so the several reports of one mine (a pass again, a turn over
        it) do not stay as keep-outs of their own beside it and box the robot in. A rejection never lifts an
        own report before the map has counted it (the record's hits have gone up since the report): metal seen
        again beside an old rejection keeps its keep-out until the coordinator has fused it. A hit the map holds
        no mine for (the misses of the passes before outweigh it) comes back as a rejected record, and the map,
        the fleet's one view (the other robots drive there), lifts it."""
        live = [(r.x, r.y) for r in records if r.status != "rejected"]
        self.confirmed = [(r.x, r.y) for r in records if r.status == "confirmed"]
        self.rejected = [(r.x, r.y) for r in records if r.status == "rejected"]
        self.map_hits = [(r.x, r.y, int(r.hits)) for r in records]
        for r in records:
            if r.status != "rejected" or any(math.hypot(r.x - lx, r.y - ly) <= 0.03 for lx, ly in live):
                continue
            self.pinned = [q for q in self.pinned if math.hypot(r.x - q[0], r.y - q[1]) > 0.03]
            # an own report the map has counted (its hits went up since) and holds rejected: lifted
            self.own_reports = [q for q in self.own_reports if math.hypot(r.x - q[0], r.y - q[1]) > 0.03
                                or r.hits <= self.report_hits.get(q, 0)]
        self.own_reports = [q for q in self.own_reports
                            if all(math.hypot(q[0] - x, q[1] - y) > OWN_REPORT_MERGE_M for x, y in live)]
        t = self.lifted
        if t is not None and live:  # a look's lifted keep-out follows its candidate as the map moves it
            d = [math.hypot(t[0] - x, t[1] - y) for x, y in live]
            if min(d) <= OWN_REPORT_MERGE_M:
                self.lifted = live[int(np.argmin(d))]
        self.map_live = live
        self._sync_mines()

    def on_rejected_mine(self, x: float, y: float) -> None:
        """Nothing is there after all (a look from a box saw nothing where the map holds it rejected): lift
        every keep-out of this robot's own within 3 cm of it."""
        self.pinned = [q for q in self.pinned if math.hypot(x - q[0], y - q[1]) > 0.03]
        self.own_reports = [q for q in self.own_reports if math.hypot(x - q[0], y - q[1]) > 0.03]
        self._sync_mines()

    def _sync_mines(self) -> None:
        """The keep-outs (`mines`, discs in the planning grid): the map's live records, own reports no record
        stands for yet and pinned mines, one per 2 cm, less the one a look has lifted while it lasts."""
        want: list[tuple[float, float]] = []
        t = self.lifted
        for q in self.map_live + self.own_reports + self.pinned:
            if t is not None and math.hypot(q[0] - t[0], q[1] - t[1]) < 0.03:
                continue
            if any(math.hypot(q[0] - w[0], q[1] - w[1]) <= 0.02 for w in want):
                continue
            # a keep-out already within 2 cm stands for it (a candidate nudged by a hit moves no disc)
            want.append(next((m for m in self.mines if math.hypot(m[0] - q[0], m[1] - q[1]) <= 0.02
                              and m not in want), q))
        gone = [m for m in self.mines if m not in want]
        new = [q for q in want if q not in self.mines]
        self.mines = want
        r = self.profile.keepout_radius_m
        if gone:
            drop = set(gone)
            kept = [sh for sh in self.grid.shapes if not (_is_disc(sh, r) and (sh.x, sh.y) in drop)]
            g = OccupancyGrid.from_shapes(self.scenario.field.bounds, self.grid.cell_m, kept, self.grid.inflation_m,
                                          border_m=self.grid.border_m)
            g.version = self.grid.version + 1
            self.grid = g
        for x, y in new:
            self.grid.add_disc(x, y, r)

    # -- tasks ------------------------------------------------------------------------------------------------
    def on_task(self, task: Task) -> bool:
        """Take a task for this robot (a new one pre-empts the old); False if it is not for us or a repeat."""
        if task.robot != self.robot:
            return False
        if self.task is not None and task.task_id == self.task.task_id:
            return False
        if self.task is not None and self.task_state in ("accepted", "active"):
            self.detail = f"task {self.task.task_id} pre-empted by {task.task_id}"
        self.task = task
        self.task_state = "accepted"
        self.retrace_floor = None
        self._restore_keepout()
        self.confirm_target = None
        if task.kind == "confirm" and task.goal is not None:
            # its keep-out stays while the robot goes there, and is lifted only for the look itself
            self.confirm_target = (float(task.goal[0]), float(task.goal[1]))
        self.lanes_done = self.lanes_skipped = 0
        self.gave_up = False
        self.swing = []
        self.legs.clear()
        self.backoff = None
        self.found = None
        speed = task.speed_mps or self.safe_speed
        speed = min(speed, self.safe_speed) if task.kind in ("sweep", "explore", "confirm") else speed
        # a robot never drives faster than the mine-safe speed over ground that may not be swept
        speed = min(speed, self.safe_speed)
        lane_speed = min(speed, self.lane_speed)
        if task.kind == "stop":
            self.state, self.task_state = "stopped", "done"
            return True
        if task.kind == "home":  # to its start, or to the parking spot the coordinator chose
            target = (float(task.goal[0]), float(task.goal[1])) if task.goal is not None else self.home
            self.legs.append(Leg("transit", target, speed_mps=speed))
        elif task.kind in ("navigate", "explore") and task.goal is not None:
            self.legs.append(Leg("transit", (float(task.goal[0]), float(task.goal[1])), speed_mps=speed))
        elif task.kind == "sweep":
            for i, (x0, y0, x1, y1) in enumerate(task.lanes):
                n_ = math.hypot(x1 - x0, y1 - y0) or 1.0
                self.legs.append(Leg("transit", (x0, y0), speed_mps=self.side_safe_speed, lane=i,
                                     approach=((x1 - x0) / n_, (y1 - y0) / n_)))
                n = max(2, int(math.hypot(x1 - x0, y1 - y0) / 0.02) + 1)
                pts = np.column_stack([np.linspace(x0, x1, n), np.linspace(y0, y1, n)])
                self.legs.append(Leg("lane", (x1, y1), path=pts, speed_mps=lane_speed, lane=i))
        elif task.kind == "confirm" and task.lanes:
            for x0, y0, x1, y1 in task.lanes:  # half passes that stop short of the candidate
                n_ = math.hypot(x1 - x0, y1 - y0) or 1.0
                self.legs.append(Leg("transit", (x0, y0), speed_mps=speed, approach=((x1 - x0) / n_, (y1 - y0) / n_)))
                pts = np.column_stack([np.linspace(x0, x1, 8), np.linspace(y0, y1, 8)])
                self.legs.append(Leg("scan", (x1, y1), path=pts, speed_mps=lane_speed,
                                     dwell_ticks=self.scan_dwell))
        elif task.kind == "confirm" and task.goal is not None:
            self.legs.extend(self._confirm_legs(task.goal, speed, lane_speed))
        else:
            self.task_state = "failed"
            self.detail = f"task {task.task_id}: {task.kind} needs {'a goal' if task.goal is None else 'lanes'}"
            self.state = "idle"
            return True
        self.state = "moving"
        return True

    def _lift_keepout(self) -> None:
        """The look at a candidate starts: lift its keep-out (the half pass stops the body short of it)."""
        t = self.confirm_target
        if t is None or self.lifted is not None:
            return
        known = [(mx, my) for mx, my in self.mines if math.hypot(mx - t[0], my - t[1]) < 0.03]
        self.lifted = known[0] if known else t
        self._sync_mines()

    def _restore_keepout(self) -> None:
        """The look is over (or pre-empted): the candidate is a keep-out again until the fleet rejects it."""
        if self.lifted is not None:
            self.lifted = None
            self._sync_mines()

    def _confirm_legs(self, goal: tuple[float, float], speed: float, scan_speed: float) -> list[Leg]:
        """A confirm task with a goal only: approach the candidate from across the lanes, then a half pass at
        it that stops the body's front short of a mine a footprint radius (and the odometry's 2 sigma) nearer
        than the candidate, after coasting."""
        p = self.profile
        gx, gy = goal
        stop = (p.body_radius_m + p.confirm_margin_m + p.look_coast_m + p.detector_radius_m
                + 2.0 * self.odom.sigma_m - p.detector_offset_m)
        for ang in (math.pi / 2, -math.pi / 2, 0.0, math.pi):
            c, s_ = math.cos(ang), math.sin(ang)
            sx, sy = gx - 0.12 * c, gy - 0.12 * s_
            ex, ey = gx - stop * c, gy - stop * s_
            if bool(self.grid.is_free(sx, sy)) and self.scenario.field.contains(ex, ey):
                pts = np.column_stack([np.linspace(sx, ex, 8), np.linspace(sy, ey, 8)])
                return [Leg("transit", (sx, sy), speed_mps=speed), Leg("scan", (ex, ey), path=pts, speed_mps=scan_speed,
                                                                               dwell_ticks=self.scan_dwell)]
        return [Leg("transit", (gx, gy), speed_mps=speed)]

    def _start_own_look(self, events: list[str]) -> bool:
        """Backed off a mine found on a sweep: pass over it again at once, the same way, up to where the body
        stopped the first time less a margin (`found.reach_h`), then back off again. The body has been there,
        short of the mine; the mine, which entered the footprint's leading edge and was coasted past, lies under
        the footprint there. The pose error since the first pass is only the drift of the back-off and the way
        back. A second look by another robot (or later) would add its whole drift and the finder's, and a half
        pass across the first heading must stop short by the first footprint's reach across it, which leaves
        the footprint short of the candidate. Up to `own_look_passes` passes, until one sees the metal again.
        False if none is to be taken (the fleet then looks at it)."""
        f = self.found
        if f is None or self.task is None or self.task.kind != "sweep" or not self.profile.own_look:
            self.found = None
            return False
        p = self.profile
        drift = 2.0 * p.odometry_drift_per_m * (self.odom.distance_m - f.distance_m + 0.3)
        stop = p.confirm_margin_m + p.look_coast_m + drift
        c, s_ = math.cos(f.heading), math.sin(f.heading)
        hx, hy = self.odom.h
        length = (f.reach_h[0] - hx) * c + (f.reach_h[1] - hy) * s_ - stop
        if f.passes == 0 and f.turn == 0.0 and length < 0.02:
            # it could not back off (the field's edge or another keep-out behind): turn over the mine instead,
            # the body standing where it stopped (else a false alarm there would box it in for good)
            f.turn = 1.0
            events.append("cannot back off for a second pass: turning over it instead")
            return self._start_turn_look(f, events, sweeps=4)
        if f.curve:  # found on a curve: h swept sideways over ground the body never took
            self.found = None
            return False
        if f.passes >= p.own_look_passes or length < 0.02:
            self.found = None
            if f.passes == 0:
                return False
            events.append("passed over it again and saw nothing")
            self._end_own_look(events)
            return True
        f.passes += 1
        ex, ey = hx + length * c, hy + length * s_
        n = max(2, int(length / 0.01) + 1)
        pts = np.column_stack([np.linspace(hx, ex, n), np.linspace(hy, ey, n)])
        self.confirm_target = (f.x, f.y)
        self.legs.appendleft(Leg("scan", (ex, ey), path=pts, speed_mps=self.lane_speed, own_look=True,
                                  dwell_ticks=self.scan_dwell))
        events.append(f"pass {f.passes + 1} over the mine at ({f.x:.3f}, {f.y:.3f})")
        return True

    def _start_turn_look(self, f: Found, events: list[str], sweeps: int = 2) -> bool:
        """Found turning on the spot (h sweeps an arc round the body, which moves nowhere): turn back past where
        the detector saw it, then forward past it again (`sweeps` turns in all), each turn a pass of h over the
        mine with the body standing where it stands; a turn that sees it again ends the look. Only on a
        sweep."""
        if self.task is None or self.task.kind != "sweep" or not self.profile.own_look:
            return False
        f.passes = self.profile.own_look_passes
        self.found = f
        self.confirm_target = (f.x, f.y)
        self.legs.extendleft(reversed(self._turn_legs(f.heading, f.turn, sweeps)))
        events.append(f"turning over the mine at ({f.x:.3f}, {f.y:.3f}) again")
        return True

    def _turn_legs(self, heading: float, turn: float, sweeps: int) -> list[Leg]:
        """Turns on the spot to 0.35 rad (2.5 cm of h's arc, the footprint's radius) each side of `heading`,
        first against `turn`, then with it, `sweeps` turns in all: the legs of a look turning on the spot."""
        hx, hy = self.odom.h
        still = np.array([[hx, hy], [hx, hy]])
        past = 0.35
        return [Leg("scan", (hx, hy), path=still, own_look=True,
                    end_heading=heading - turn * past * (1 if k % 2 == 0 else -1), dwell_ticks=self.scan_dwell)
                for k in range(sweeps)]

    def _back_off_again(self) -> None:
        """A pass over the mine being looked at ended without metal: back off (the body stands within its
        keep-out's margin) before the next pass, or before going on round it."""
        assert self.found is not None
        self.backoff, self.backoff_ticks = (self.found.x, self.found.y), 0

    def _end_own_look(self, events: list[str]) -> None:
        """The own look is over: the mine is a keep-out again; the sweep goes on round it."""
        self._restore_keepout()
        self.confirm_target = None
        while self.legs and self.legs[0].own_look:
            self.legs.popleft()
        if self.legs and self.legs[0].track is not None and not self._detour(self.legs[0], events):
            self._drop_leg(events)

    # -- link -------------------------------------------------------------------------------------------------
    def on_link_lost(self) -> bool:
        """The robot went silent: report it; the robot's own watchdog stops the wheels. True if it changed."""
        if not self.link_ok:
            return False
        self.link_ok = False
        self.detail = "no telemetry from the robot"
        return True

    # -- planning ---------------------------------------------------------------------------------------------
    def _plan(self, leg: Leg, events: list[str]) -> np.ndarray | None:
        """Plan a transit for the body centre on the inflated grid, then turn it into a path of point h.

        The grid is the centre's free space. The centre's path P is planned from where the centre is; h is
        made to follow P shifted forward by the detector offset along its tangent, so the centre, trailing h,
        runs along P. A lane's start is where h must be, so the centre's target is one offset behind it.
        """
        o = self.odom
        a = self.profile.detector_offset_m
        goal = self._centre_goal(leg)
        goal = self._nearest_free(*goal, search_m=0.03) or goal
        begin = self._start_for(goal, events)
        if begin is None:
            return None
        start, escape = begin
        name = self.task.planner if self.task is not None else "astar"
        if self.task is not None and self.task.kind == "explore":
            name = "potential"
        try:
            planner = get_planner(name)
        except KeyError:
            planner = get_planner("astar")
        res = planner.plan(self.grid, start, goal)
        if not res.found and name != "astar":
            events.append(f"{name} planner: {res.outcome}; falling back to astar")
            res = get_planner("astar").plan(self.grid, start, goal)
        if not res.found and escape is None:
            out = self._out_of_pocket(goal, res, events)
            if out is not None:
                escape, res = out
        if not res.found:
            events.append(f"no path to {tuple(round(v, 3) for v in goal)}: {res.outcome} {res.message}")
            return None
        path = _prune_ends(np.asarray(res.path_m, dtype=float), 1.5 * self.grid.cell_m)
        if len(path) >= 3:
            sm = smooth_path(self.grid, path)
            if sm.collision_free:
                path = np.asarray(sm.path_m, dtype=float)
        if escape is not None:  # first out to the free cell (_way_out's drive)
            path = np.vstack([escape[:-1], path])
        if len(path) >= 2:
            d = path[min(len(path) - 1, 3)] - path[0]
            if math.hypot(d[0], d[1]) > 1e-9:
                leg.start_heading = math.atan2(d[1], d[0])  # the centre path's first direction
        path = _h_path(path, a, o.phi)
        if leg.approach is None:
            # a goal for h: h passes the goal one offset before the centre would; stop the path there
            g = np.asarray(leg.target, dtype=float)
            i = int(np.argmin(np.hypot(path[:, 0] - g[0], path[:, 1] - g[1])))
            path = np.vstack([path[: i + 1], g.reshape(1, 2)])
        # with an approach the closing turn on the spot (to the lane's heading) brings h onto the lane's start
        return path

    def _free_start(self) -> tuple[float, float] | None:
        """Where to plan from: point h, else the body centre, else the free cell nearest the centre (the
        odometry or a tracking error can leave the centre a few millimetres inside the inflated border)."""
        o = self.odom
        hx, hy = o.h
        if bool(self.grid.is_free(hx, hy)):
            return (hx, hy)
        return self._nearest_free(o.x, o.y)

    def _nearest_free(self, x: float, y: float, search_m: float = 0.06) -> tuple[float, float] | None:
        """(x, y) if free, else the centre of the nearest free cell within search_m, else None."""
        g = self.grid
        if bool(g.is_free(x, y)):
            return (x, y)
        r0, c0 = g.cell_of(x, y)
        k = int(math.ceil(search_m / g.cell_m))
        rows = np.arange(max(r0 - k, 0), min(r0 + k + 1, g.rows))
        cols = np.arange(max(c0 - k, 0), min(c0 + k + 1, g.cols))
        if not len(rows) or not len(cols):
            return None
        rr, cc = np.meshgrid(rows, cols, indexing="ij")
        free = ~g.blocked[rr, cc]
        if not free.any():
            return None
        d2 = np.where(free, (rr - r0) ** 2 + (cc - c0) ** 2, np.iinfo(np.int64).max)
        i = np.unravel_index(int(np.argmin(d2)), d2.shape)
        fx, fy = g.cell_to_world(rr[i], cc[i])
        return (float(fx), float(fy))

    def _start_for(self, goal: tuple[float, float], events: list[str]):
        """Where to plan to `goal` from: (start, None) with the centre in free space (or a few millimetres off
        it), else (end of the way out, the way out's points) from _way_out; None if there is no way out."""
        o = self.odom
        self.no_way_out = False
        start = self._nearest_free(o.x, o.y)
        if start is not None:
            return start, None
        escape = self._way_out(events, goal)
        if escape is None:
            return None
        return (float(escape[-1, 0]), float(escape[-1, 1])), escape

    def _way_out(self, events: list[str], goal: tuple[float, float]) -> np.ndarray | None:
        """The centre stands in a blocked cell with no free cell near it: the body centre's way out to free
        space the goal is reachable from, as points from where it stands (straight, else `_retrace`), or None."""
        o = self.odom
        cell = self._escape()
        if cell is not None and self._connected(cell, goal):
            return np.array([[o.x, o.y], cell])
        found = self._retrace(goal)
        if found is not None:
            back, how = found
            events.append(f"boxed in: {how} ({len(back) - 1} hops)")
            return back
        events.append("the robot is in a blocked cell with no way out to free ground its goal is reachable from")
        self.no_way_out = True
        return None

    def _look_at_what_boxes_in(self, events: list[str]) -> bool:
        """No way out: if an open candidate (not confirmed) lies where the detector's footprint passes when the
        body turns on the spot, turn over it again (three turns), once per candidate. The body moves nowhere, so the
        look is safe whatever is near; a false alarm's keep-out is lifted when the fleet's map rejects it on
        the look's readings (else it would box the robot in for good), and a mine seen again is confirmed."""
        o, p = self.odom, self.profile
        best = None
        for mx, my in self.mines:
            if any(math.hypot(mx - x, my - y) <= 0.02 for x, y in self.confirmed + self.box_looks):
                continue
            off = abs(math.hypot(mx - o.x, my - o.y) - p.detector_offset_m)
            if off <= 0.8 * p.detector_radius_m and (best is None or off < best[0]):
                best = (off, mx, my)
        if best is None:
            return False
        _, mx, my = best
        self.box_looks.append((mx, my))
        bearing = math.atan2(my - o.y, mx - o.x)
        side = math.copysign(1.0, math.remainder(bearing - o.phi, math.tau) or 1.0)
        # no Found and no lifted keep-out: nothing is to be passed again, and the body stays where it stands
        self.legs.extendleft(reversed(self._turn_legs(bearing, side, 3)))
        self.verdict = (mx, my, None, len(self.own_reports))
        events.append(f"boxed in beside the candidate at ({mx:.3f}, {my:.3f}): turning over it again")
        return True

    def _awaiting_verdict(self) -> bool:
        """A look from a box is over: stand still until the map rejects or confirms the candidate (its keep-out
        lifted, or it confirmed), for VERDICT_WAIT_S at most, before the leg is planned again. An own report the
        map holds rejected is lifted now if the look saw no metal near it."""
        if self.verdict is None:
            return False
        mx, my, until, n_reports = self.verdict
        near = [q for q in self.own_reports if math.hypot(mx - q[0], my - q[1]) <= 0.03]
        seen = any(math.hypot(mx - q[0], my - q[1]) <= OWN_REPORT_MERGE_M for q in self.own_reports[n_reports:])
        if near and not seen and any(math.hypot(mx - x, my - y) <= 0.03 for x, y in self.rejected):
            self.on_rejected_mine(mx, my)
        kept = any(math.hypot(mx - x, my - y) <= 0.02 for x, y in self.mines)
        decided = not kept or any(math.hypot(mx - x, my - y) <= 0.03 for x, y in self.confirmed)
        if until is None:
            until = self.stamp_s + VERDICT_WAIT_S
            self.verdict = (mx, my, until, n_reports)
        if decided or self.stamp_s >= until:
            self.verdict = None
            return False
        return True

    def _components(self, xs, ys) -> np.ndarray:
        """The connected free space of the planning grid each point lies in (0: blocked or off the grid)."""
        g = self.grid
        labels = ndimage.label(~g.blocked)[0]
        rr, cc = (np.atleast_1d(v) for v in g.world_to_cell(xs, ys))
        inside = (rr >= 0) & (rr < g.rows) & (cc >= 0) & (cc < g.cols)
        out = np.zeros(len(rr), dtype=np.int64)
        out[inside] = labels[rr[inside], cc[inside]]
        return out

    def _connected(self, a: tuple[float, float], b: tuple[float, float]) -> bool:
        """Are these two points in the same connected free space of the planning grid?"""
        la, lb = self._components([a[0], b[0]], [a[1], b[1]])
        return bool(la != 0 and la == lb)

    def _out_of_pocket(self, goal: tuple[float, float], res, events: list[str]):
        """No path from a free start (`no_path`: the start's free space is a pocket, walled by keep-outs and the
        field's edge, that the robot drove into through ground now inflated shut): `_retrace` to the nearest
        point from which the goal is reachable, and the plan from there. (escape points, plan) or None."""
        if res.outcome != "no_path":
            return None
        found = self._retrace(goal)
        if found is None:
            return None
        back, how = found
        res2 = get_planner("astar").plan(self.grid, (float(back[-1, 0]), float(back[-1, 1])), goal)
        if not res2.found:
            self.retrace_floor = None
            return None
        events.append(f"in a pocket: {how} ({len(back) - 1} hops)")
        return back, res2

    def _retrace(self, goal: tuple[float, float] | None = None) -> tuple[np.ndarray, str] | None:
        """Boxed in or in a pocket: the way out to free ground (with `goal`: ground the goal is reachable from),
        as body-centre points from where it stands, and what kind of way it is.

        With the profile's `way_out_clear_of_mines` (the default), no way out may come nearer a known mine than
        the body radius and the keep-out (9.5 cm), or than it stands where that is less: a way planned at the
        safety filter's margins over ground it has swept (`_planned_way_out`), else back along its trail if that
        keeps so clear (`_trail_back`), else none (it stays put, and says so). Off, back along its trail
        whatever it passes: its body stood at every point of it without touching anything, which is safe from
        obstacles, not from mines found since (a lane's body can cross a mine its detector misses, and trial
        field-9 ran over a detected mine so). The safety filter lets the contact distance fall to the way's own
        least (`retrace_floor`)."""
        p = self.profile
        way = None
        if p.way_out_clear_of_mines:
            clear = p.body_radius_m + p.keepout_radius_m
            how = "a way out planned at the safety margins, clear of the known mines"
            way = self._planned_way_out(goal, clear)
            if way is not None:
                way = _densify(way, 0.005)  # the least contact between its vertices too
            else:
                how = "going back the way it came, clear of the known mines"
                way = self._trail_back(goal, clear)
        else:
            how = "going back the way it came"
            way = self._trail_back(goal, 0.0)
        if way is None:
            return None
        parts = [self._contact_parts(float(x), float(y)) for x, y in way]
        # each kind of contact its own floor: a way past a robot's disc with no room to spare must not let the
        # filter take the body into a keep-out (a fault-runs seed ran over a known mine so)
        self.retrace_floor = (min(o for o, _ in parts) - 0.002, min(k for _, k in parts) - 0.002)
        keep = _simplify(way, 0.003)  # straight hops 3 mm off it at most, joined by turns on the spot
        self.retrace_end = (float(keep[-1, 0]), float(keep[-1, 1]))
        return keep, how

    def _mine_clear(self, way: np.ndarray, clear_m: float) -> bool:
        """Does this way of the body centre keep clear of every known mine: no nearer to each than clear_m, or
        than the body stands now where that is less (3 mm of tolerance)? Ground the body has been on is safe
        from obstacles, not from the mines found since (trial field-9: a lane's body went over a mine its
        detector missed; retracing that lane after the next one found it ran over it)."""
        if not self.mines or clear_m <= 0.0:
            return True
        pts = _densify(way, 0.005)
        o = self.odom
        for mx, my in self.mines:
            d = np.hypot(pts[:, 0] - mx, pts[:, 1] - my)
            if d.min() < min(math.hypot(o.x - mx, o.y - my), clear_m) - 0.003:
                return False
        return True

    def _planned_way_out(self, goal: tuple[float, float] | None, clear_m: float) -> np.ndarray | None:
        """A way out planned on a grid inflated only by what the safety filter keeps (the body radius, its
        margin and WAY_OUT_SLACK_M; a known mine's keep-out exactly), so a pocket whose planning inflation shut
        it opens; over ground its detector or its body has been on where it can (elsewhere costs UNSWEPT_COST
        a metre), to the cheapest free cell of the planning grid (in the goal's free space, with a goal).
        From inside the margin, first straight out to that grid's nearest free cell (`_escape`'s rule)."""
        g, o, p = self.grid, self.odom, self.profile
        need = p.body_radius_m + p.safety_margin_m + WAY_OUT_SLACK_M
        kept = [sh for sh in g.shapes if not _is_disc(sh, p.keepout_radius_m)]
        blocked = OccupancyGrid.from_shapes(g.bounds, g.cell_m, kept, need, border_m=g.border_m).blocked.copy()
        if self.mines:
            cx, cy = g.cell_to_world(np.arange(g.rows)[:, None], np.arange(g.cols)[None, :])
            reach = (p.keepout_radius_m + need) ** 2
            for mx, my in self.mines:
                blocked |= (cx - mx) ** 2 + (cy - my) ** 2 <= reach
        targets = ~g.blocked & ~blocked
        if goal is not None:
            labels = ndimage.label(~g.blocked)[0]
            gr, gc = g.cell_of(*goal)
            lg = labels[gr, gc] if 0 <= gr < g.rows and 0 <= gc < g.cols else 0
            if lg == 0:
                return None
            targets &= labels == lg
        if not targets.any():
            return None
        lead = [(o.x, o.y)]
        r0, c0 = g.cell_of(o.x, o.y)
        if not (0 <= r0 < g.rows and 0 <= c0 < g.cols):
            return None
        if blocked[r0, c0]:
            cell = self._escape(free=~blocked)
            if cell is None:
                return None
            lead.append(cell)
            r0, c0 = g.cell_of(*cell)
        visited = self.swept
        if self.trail:
            tr = np.asarray(self.trail, dtype=float)
            rr, cc = g.world_to_cell(tr[:, 0], tr[:, 1])
            ok = g.in_bounds_cell(rr, cc)
            visited[rr[ok], cc[ok]] = True
        costs = np.where(blocked, np.inf, np.where(visited, 1.0, UNSWEPT_COST))
        mcp = MCP_Geometric(costs, fully_connected=True)
        cum, _ = mcp.find_costs([(r0, c0)])
        cum = np.where(targets, cum, np.inf)
        t = np.unravel_index(int(np.argmin(cum)), cum.shape)
        if not np.isfinite(cum[t]):
            return None
        cells = np.asarray(mcp.traceback(t), dtype=float)
        xs, ys = g.cell_to_world(cells[:, 0], cells[:, 1])
        way = np.vstack([np.asarray(lead, dtype=float), np.column_stack([xs, ys])[1:]])
        way = _simplify(way, 0.003)
        return way if self._mine_clear(way, clear_m) else None

    def _trail_back(self, goal: tuple[float, float] | None, clear_m: float) -> np.ndarray | None:
        """Back along the trail its own body came by, to the last free point on it (with `goal`: the last one
        in the goal's connected free space), if that keeps clear_m from every known mine (`_mine_clear`). The body
        stood at every point of it without touching anything, so it is as safe from obstacles as coming was."""
        o = self.odom
        if len(self.trail) < 2:
            return None
        pts = np.asarray(self.trail, dtype=float)[::-1]
        xs, ys = pts[:, 0], pts[:, 1]
        free = self.grid.is_free(xs, ys)
        if goal is not None:
            lg = self._components([goal[0]], [goal[1]])[0]
            if lg == 0:
                return None
            free = free & (self._components(xs, ys) == lg)
        hits = np.flatnonzero(free)
        if not len(hits):
            return None
        back = np.vstack([[o.x, o.y], pts[: int(hits[0]) + 1]])
        return back if self._mine_clear(back, clear_m) else None

    def _escape(self, search_m: float = 0.3, free: np.ndarray | None = None) -> tuple[float, float] | None:
        """The body centre stands in a blocked cell with no free cell near it (stopped inside a keep-out's
        margin with another keep-out behind, say): the nearest free cell, within search_m, that a straight drive
        reaches without the body coming nearer to contact while it is within the safety margin (the motion the
        safety filter lets through, after a turn on the spot to face it). `free`: the free cells of another grid
        (a way out's, `_planned_way_out`) instead of the planning grid's."""
        g, o = self.grid, self.odom
        r0, c0 = g.cell_of(o.x, o.y)
        k = int(math.ceil(search_m / g.cell_m))
        rr, cc = np.meshgrid(np.arange(max(r0 - k, 0), min(r0 + k + 1, g.rows)),
                             np.arange(max(c0 - k, 0), min(c0 + k + 1, g.cols)), indexing="ij")
        free = (~g.blocked if free is None else free)[rr, cc]
        if not free.any():
            return None
        fx, fy = g.cell_to_world(rr[free], cc[free])
        d = np.hypot(fx - o.x, fy - o.y)
        need = self.profile.body_radius_m + self.profile.safety_margin_m
        for i in np.argsort(d, kind="stable")[:200]:
            if d[i] > search_m:
                break
            n = max(2, int(d[i] / 0.005) + 1)
            prev, ok = self._contact_distance(o.x, o.y), True
            for t in np.linspace(0.0, 1.0, n)[1:]:
                cd = self._contact_distance(o.x + t * (fx[i] - o.x), o.y + t * (fy[i] - o.y))
                if cd < need and cd < prev - 1e-6:
                    ok = False
                    break
                prev = cd
            if ok:
                return (float(fx[i]), float(fy[i]))
        return None

    def _contact_distance(self, x: float, y: float) -> float:
        """Distance from a body-centre position to the nearest obstacle cell, mine keep-out or field edge.

        Obstacles by the grid's raster (distance to the nearest occupied cell's centre); the keep-outs exactly
        (to the disc's edge), because a robot left inside one's margin (its back-off blocked) must be able to
        leave along it: on the raster a tangent step can read nearer by a fraction of a cell, and the filter
        held such a robot for good."""
        return min(self._contact_parts(x, y))

    def _contact_parts(self, x: float, y: float, mines: list[tuple[float, float]] | None = None) -> tuple[float, float]:
        """`_contact_distance` in two: (to obstacle cells and the field's edge, to the keep-outs of `mines`,
        by default every known mine's)."""
        g = self.grid
        edt = self._obstacle_edt()
        r, c = g.cell_of(x, y)
        if not (0 <= r < g.rows and 0 <= c < g.cols):
            return 0.0, 0.0
        x0, y0, x1, y1 = self.scenario.field.bounds
        # the field's edge: not a wall, but not to be crossed; exact, so it gets the cell's worth of margin back
        border = min(x - x0, x1 - x, y - y0, y1 - y) + self.profile.safety_margin_m - 0.005
        keep = min((math.hypot(x - mx, y - my) for mx, my in (self.mines if mines is None else mines)),
                   default=math.inf)
        return float(min(edt[r, c], border)), float(keep - self.profile.keepout_radius_m)

    def _obstacle_edt(self) -> np.ndarray:
        """Distance (m) from each cell to the nearest obstacle cell, keep-outs left out; made again when the
        grid changes."""
        g = self.grid
        if self._edt_version != g.version:
            kept = [sh for sh in g.shapes if not _is_disc(sh, self.profile.keepout_radius_m)]
            occ = OccupancyGrid.from_shapes(g.bounds, g.cell_m, kept, 0.0).occupied if kept else None
            self._edt = (ndimage.distance_transform_edt(~occ) * g.cell_m if occ is not None and occ.any()
                         else np.full(g.shape, np.inf))
            self._edt_version = g.version
        return self._edt

    def _safety_filter(self, u: float, w: float) -> tuple[float, float, bool]:
        """Stop the motion that would bring the body into contact with an obstacle or a known mine's keep-out
        within the stopping time (the arc of (u, w) is predicted a few steps ahead). Turning on the spot moves
        the body nowhere, so it stays allowed."""
        o = self.odom
        t_stop = self.profile.stopping_time_s + self.profile.control_period_s
        if abs(u) * t_stop < 1e-4:
            return u, w, False
        # odometry drifts: the margin grows with how far the pose is trusted (capped: beyond that, stop anyway)
        slack = min(2.0 * o.sigma_m, self.profile.safety_slack_m)  # below the planning inflation
        need = self.profile.body_radius_m + self.profile.safety_margin_m + slack
        here = self._contact_distance(o.x, o.y)
        need_r = 2 * self.profile.body_radius_m + 0.03 + slack
        # the arc ahead is |u| t_stop long: robots and mines further than that beyond what would stop the
        # robot cannot stop it, and are left out of the steps (the same answer, for less work a step)
        reach = abs(u) * t_stop + 1e-6
        dist = [(math.hypot(rx - o.x, ry - o.y), rx, ry) for rx, ry, _p, _st in self.others.values()]
        # a silent robot's body is still there
        here_r = min((d for d, _x, _y in dist), default=math.inf)
        robots = [(rx, ry) for d, rx, ry in dist if d < need_r + reach]
        mines = None
        if self.retrace_floor is None:  # (a retrace compares the keep-outs with its floor: all of them)
            far = need + self.profile.keepout_radius_m + reach
            mines = [(mx, my) for mx, my in self.mines if math.hypot(mx - o.x, my - o.y) < far]
        x, y, phi = o.x, o.y, o.phi
        steps = 4
        dt = t_stop / steps
        for _ in range(steps):
            phi += w * dt
            x += u * dt * math.cos(phi)
            y += u * dt * math.sin(phi)
            ahead_o, ahead_k = self._contact_parts(x, y, mines)
            ahead = min(ahead_o, ahead_k)
            f = self.retrace_floor
            if ahead < need and ahead < here - 1e-6 and (f is None or ahead_o < f[0] or ahead_k < f[1]):
                self.stopped_by_robot = False
                return 0.0, w, True
            near = min((math.hypot(rx - x, ry - y) for rx, ry in robots), default=math.inf)
            if near < need_r and near < here_r - 1e-6:
                self.stopped_by_robot = True
                return 0.0, w, True
        return u, w, False

    def _start_leg(self, leg: Leg, events: list[str]) -> bool:
        """Make the leg's track; False when it cannot be done (no path)."""
        self.retrace_floor = None  # a way out is for the plan that made it only
        leg.hops = None
        leg.full_path = None
        if leg.kind == "transit" and leg.approach is not None:
            hops = self._cautiously(leg, self._plan_hops, events)
            if hops is None:
                return False
            leg.hops = deque(hops)
            leg.full_path = np.vstack([h for h, _ in hops])
            self._next_hop(leg)
            return True
        if leg.kind == "transit":
            leg.start_heading = None
            path = self._cautiously(leg, self._plan, events)
            if path is None:
                return False
        else:
            assert leg.path is not None
            path = leg.path
            if leg.kind == "scan":
                self._lift_keepout()
        leg.track = PathTrack.from_points(path)
        leg.progress_m = 0.0
        leg.aligned = False
        tr = leg.track
        if leg.kind != "transit" and tr.length_m > 1e-6:
            leg.start_heading = tr.locate(0.0)[2]  # fixed paths (lanes, scans) start along their direction
        if leg.approach is not None:
            leg.end_heading = math.atan2(leg.approach[1], leg.approach[0])
        return True

    def _cautiously(self, leg: Leg, plan, events: list[str]):
        """`plan(leg, events)`: with the profile's `transit_caution`, for a sweep's, a look's or a way home's
        transit (navigate and explore go as the thesis's robots did), on the grid with the caution discs
        (`_transit_grid`); where that finds no way, with the discs that hold the goal left out too (a lane's
        start beside the object); where that finds none either (an object's assumed rest closing a passage
        that is there), on the grid alone."""
        if not self._cautious():
            return plan(leg, events)
        goal = self._centre_goal(leg)
        saved = self.grid
        for spare_goal in (False, True):
            wary = self._transit_grid(goal, spare_goal=spare_goal)
            if wary is saved:
                break
            self.grid = wary
            try:
                out = plan(leg, [])
            finally:
                self.grid = saved
            if out is not None:
                return out
        return plan(leg, events)

    def _centre_goal(self, leg: Leg) -> tuple[float, float]:
        """Where a transit's body centre goes: a lane's (or look's) start less the detector offset along the
        approach, h being the point that must be at the start; a goal for h itself without an approach."""
        if leg.approach is None:
            return leg.target
        a = self.profile.detector_offset_m
        return (leg.target[0] - a * leg.approach[0], leg.target[1] - a * leg.approach[1])

    def _cautious(self) -> bool:
        """Are this task's transits planned round the caution discs?"""
        return self.profile.transit_caution and self.task is not None and self.task.kind in CAUTIOUS_TASKS

    def _next_hop(self, leg: Leg) -> None:
        """Load the next straight hop of a transit: turn on the spot to its heading, then drive it."""
        assert leg.hops
        path, heading = leg.hops.popleft()
        leg.track = PathTrack.from_points(path)
        leg.progress_m = 0.0
        leg.aligned = False
        leg.start_heading = heading
        leg.swept_until_m = None
        leg.end_heading = math.atan2(leg.approach[1], leg.approach[0]) if not leg.hops and leg.approach else None

    def _plan_hops(self, leg: Leg, events: list[str]) -> list[tuple[np.ndarray, float]] | None:
        """Plan a lane transit as straight hops of the body centre joined by turns on the spot.

        Straight hops keep the detector leading the body (no sideways sweep of the body on a curve), need
        fewer corrections than a curve, and give turns on the spot where the body moves nowhere. The A* path of the centre is pulled taut (the farthest vertex in straight free sight, greedily); each
        hop's path of h is the centre's segment moved forward by the detector offset along it.
        """
        o = self.odom
        a = self.profile.detector_offset_m
        assert leg.approach is not None
        goal = self._centre_goal(leg)
        goal = self._nearest_free(*goal, search_m=0.03) or goal
        begin = self._start_for(goal, events)
        if begin is None:
            return None
        start, escape = begin
        res = get_planner("astar").plan(self.grid, start, goal)
        if not res.found and escape is None:
            out = self._out_of_pocket(goal, res, events)
            if out is not None:
                escape, res = out
        if not res.found:
            events.append(f"no path to {tuple(round(v, 3) for v in goal)}: {res.outcome} {res.message}")
            return None
        p = _prune_ends(np.asarray(res.path_m, dtype=float), 1.5 * self.grid.cell_m)
        if escape is not None:  # first out to free space by _way_out's drive (a vertex per hop: none is free)
            p = np.vstack([escape[:-1], p])
        elif bool(self.grid.is_free(o.x, o.y)):
            p[0] = (o.x, o.y)
        else:  # the body is a few millimetres inside an inflated border (odometry, a new keep-out): hop out
            p = np.vstack([[o.x, o.y], p])
        verts = [p[0]]
        i = 0
        while i < len(p) - 1:
            js = np.arange(i + 1, len(p))
            ok = segments_free(self.grid, np.repeat(p[i : i + 1], len(js), axis=0), p[js])
            j = int(js[np.flatnonzero(ok)[-1]]) if ok.any() else i + 1
            verts.append(p[j])
            i = j
        hops = []
        for v0, v1 in zip(verts[:-1], verts[1:], strict=True):
            d = v1 - v0
            n = float(np.hypot(*d))
            if n < 0.004:
                continue
            u = d / n
            k = max(2, int(n / 0.02) + 1)
            seg = np.column_stack([np.linspace(v0[0], v1[0], k), np.linspace(v0[1], v1[1], k)]) + a * u
            hops.append((seg, math.atan2(u[1], u[0])))
        if not hops:  # already there: only the closing turn is left
            h = np.array([[o.h[0], o.h[1]], [o.h[0], o.h[1]]])
            hops.append((h, o.phi))
        return hops

    def _centres(self, tr: PathTrack, stations: np.ndarray) -> np.ndarray:
        """Where the body centre will be when h is at these stations: one detector offset behind, along the
        path (the grid is the centre's free space; h itself may go nearer the border than the body)."""
        return tr.points_at(stations, self.profile.detector_offset_m)

    def _blocked_ahead(self, leg: Leg, horizon_m: float = 0.4) -> bool:
        if leg.track is None or leg.track.length_m < 1e-6:
            return False  # not started, or a turn on the spot (a look turning over a mine): nothing ahead
        tr = leg.track
        s = np.arange(leg.progress_m, min(leg.progress_m + horizon_m, tr.length_m) + 1e-9, 0.01)
        pts = self._centres(tr, s)
        return not bool(np.all(self.grid.is_free(pts[:, 0], pts[:, 1])))

    def _detour(self, leg: Leg, events: list[str]) -> bool:
        """The leg's path is cut: re-join it beyond the blocked part (lanes) or re-plan it (transits)."""
        o = self.odom
        if leg.replan_xy is not None and math.hypot(o.x - leg.replan_xy[0], o.y - leg.replan_xy[1]) > 0.05:
            leg.replans = 0  # it got somewhere since the last replan: a new obstacle, not a dead end
        leg.replan_xy = (o.x, o.y)
        leg.replans += 1
        if leg.replans > self.MAX_REPLANS:
            events.append(f"giving up leg to {leg.target} after {self.MAX_REPLANS} replans")
            return False
        if leg.kind == "transit":
            ok = self._start_leg(leg, events)
            if ok:
                leg.replans = 0  # a new obstacle, planned round: only replans that fail count toward giving up
            return ok
        if leg.track is None:  # not started yet: it is checked (and detoured) when it starts
            return True
        if leg.kind == "scan":
            # a look is a straight half pass at a candidate whose keep-out is lifted: never a detour round
            # something with that keep-out down; the look is given up (and the keep-out restored)
            events.append("the look is blocked: given up")
            return False
        tr = leg.track
        s = np.arange(leg.progress_m, tr.length_m + 1e-9, 0.01)
        pts = tr.points_at(s)
        centres = self._centres(tr, s)
        free = np.asarray(self.grid.is_free(centres[:, 0], centres[:, 1]), dtype=bool)
        blocked_idx = np.flatnonzero(~free)
        if len(blocked_idx) == 0:
            return True
        after = np.flatnonzero(free[blocked_idx[0]:]) + blocked_idx[0]
        # re-join where the rest of the lane is free for a while
        rejoin = None
        for i in after:
            if free[i: i + 4].all():
                rejoin = int(i + 2) if i + 2 < len(pts) else int(i)
                break
        if rejoin is None:
            events.append(f"lane {leg.lane}: the rest is blocked, skipped")
            self.lanes_skipped += 1
            return False
        remainder = pts[rejoin:]
        d = remainder[min(1, len(remainder) - 1)] - remainder[0]
        nd = float(np.hypot(*d)) or 1.0
        detour = Leg("transit", (float(remainder[0, 0]), float(remainder[0, 1])), speed_mps=leg.speed_mps,
                     lane=leg.lane, approach=(float(d[0] / nd), float(d[1] / nd)))
        if not self._start_leg(detour, events):
            events.append(f"lane {leg.lane}: no detour around the blocked part, skipped")
            self.lanes_skipped += 1
            return False
        rest = Leg(leg.kind, leg.target, path=remainder if len(remainder) > 1 else np.vstack([remainder, remainder]),
                   speed_mps=leg.speed_mps, lane=leg.lane, replans=leg.replans)
        # the free part before the blocked one stays a lane: the detour used to start from here, driving that
        # part as a transit (at the side-lead speed, 0.05 m/s, and off the lane's line): a lane that passed a
        # known mine was so driven as a transit from its start, and left strips unswept beside its neighbours
        cut = int(blocked_idx[0]) - 2
        prefix = pts[:cut + 1] if cut > 0 else pts[:0]
        if len(prefix) > 1 and float(np.hypot(*(prefix[-1] - prefix[0]))) >= MIN_LANE_PREFIX_M:
            detour = Leg("transit", detour.target, speed_mps=leg.speed_mps, lane=leg.lane, approach=detour.approach)
            first = Leg(leg.kind, (float(prefix[-1, 0]), float(prefix[-1, 1])), path=prefix, speed_mps=leg.speed_mps,
                        lane=leg.lane, replans=leg.replans)
            self._start_leg(first, events)
            self.legs.popleft()
            self.legs.extendleft([rest, detour, first])
            return True
        self.legs.popleft()
        self.legs.appendleft(rest)
        self.legs.appendleft(detour)
        return True

    # -- perception -------------------------------------------------------------------------------------------
    def _ranges(self, tel: Telemetry, detections: list[NewDetection]) -> bool:
        """Near range readings become obstacles (not where another robot is); True if the map changed."""
        o = self.odom
        p = self.profile
        changed = False
        x0, y0, x1, y1 = self.scenario.field.bounds
        if p.transit_caution:
            self._caution_from(tel)
        for r, mount in zip(tel.ranges_m, p.range_mount_angles_rad, strict=False):
            if not (p.range_min_m <= r <= p.obstacle_report_range_m):
                continue
            ang = o.phi + mount
            # the sensor sits on the body's rim
            dist = p.body_radius_m + r + p.obstacle_sample_radius_m
            ox, oy = o.x + dist * math.cos(ang), o.y + dist * math.sin(ang)
            if not (x0 + 0.01 < ox < x1 - 0.01 and y0 + 0.01 < oy < y1 - 0.01):
                continue
            if any(math.hypot(ox - rx, oy - ry) < self._robot_reach(st) for rx, ry, _, st in self.others.values()):
                continue
            if any(float(s.distance(ox, oy)) < 0.06 for s in self.known_shapes):
                continue  # a known obstacle seen again (the cone's echo may come from off its axis)
            r_c, c_c = self.grid.world_to_cell(ox, oy)
            if self.grid.in_bounds_cell(r_c, c_c) and self.grid.occupied[int(r_c), int(c_c)]:
                continue
            self.grid.add_disc(ox, oy, p.obstacle_sample_radius_m)
            detections.append(NewDetection("obstacle", ox, oy, p.obstacle_sample_radius_m * 2, o.sigma_m))
            changed = True
        return self._range_evidence(tel) or changed

    def _caution_from(self, tel: Telemetry) -> None:
        """Each echo within CAUTION_RANGE_M: the object is somewhere on the cone's arc at that range, and its
        rest lies beyond. Transits keep clear of a CAUTION_DISC_M disc touching the arc from beyond at its
        middle and at both edges (`_transit_grid`), where none lies about there already."""
        o, p = self.odom, self.profile
        x0, y0, x1, y1 = self.scenario.field.bounds
        half = p.range_cone_rad / 2
        for r, mount in zip(tel.ranges_m, p.range_mount_angles_rad, strict=False):
            if not (p.range_min_m <= r <= CAUTION_RANGE_M):
                continue
            ang = o.phi + mount
            reach = p.body_radius_m + r
            ex, ey = o.x + reach * math.cos(ang), o.y + reach * math.sin(ang)
            arc_m = r * math.tan(half)
            if any(math.hypot(ex - rx, ey - ry) < self._robot_reach(st) + arc_m
                   for rx, ry, _, st in self.others.values()):
                continue  # another robot's echo
            if any(float(s.distance(ex, ey)) < 0.06 for s in self.known_shapes):
                continue
            for da in (0.0, -half, half):
                d = reach + CAUTION_DISC_M
                cx, cy = o.x + d * math.cos(ang + da), o.y + d * math.sin(ang + da)
                if x0 < cx < x1 and y0 < cy < y1:
                    self._add_caution(cx, cy, o.x + reach * math.cos(ang + da), o.y + reach * math.sin(ang + da))

    def _add_caution(self, cx: float, cy: float, ax: float, ay: float) -> None:
        """A caution disc centred at (cx, cy) behind the arc point (ax, ay), unless another one's centre lies
        within half a disc of it."""
        g = self.grid
        r, c = g.cell_of(cx, cy)
        if not g.in_bounds_cell(r, c) or self._caution_cover[r, c]:
            return
        self.caution.append((cx, cy, ax, ay))
        self.caution_new.append((cx, cy))
        k = int(math.ceil(0.5 * CAUTION_DISC_M / g.cell_m))
        r0, r1, c0, c1 = max(r - k, 0), min(r + k + 1, g.rows), max(c - k, 0), min(c + k + 1, g.cols)
        xx, yy = g.cell_to_world(np.arange(r0, r1)[:, None], np.arange(c0, c1)[None, :])
        win = self._caution_cover[r0:r1, c0:c1]
        win[(xx - cx) ** 2 + (yy - cy) ** 2 <= (0.5 * CAUTION_DISC_M) ** 2] = True

    def _transit_grid(self, goal: tuple[float, float], *, spare_goal: bool = False) -> OccupancyGrid:
        """The planning grid with the caution discs, for a transit from here to `goal` (the grid itself if none
        apply). Left out: the discs that would hold the body where it stands, those whose arc point a cone has
        since seen empty (the range grid's evidence there below zero: the object was at the arc's other
        edge), and with `spare_goal` those that would hold the body at the goal."""
        o, g = self.odom, self.grid
        reach = CAUTION_DISC_M + g.inflation_m + g.cell_m
        rg = self.range_grid
        discs, kept = [], []
        for i, (cx, cy, ax, ay) in enumerate(self.caution):
            if math.hypot(cx - o.x, cy - o.y) <= reach:
                continue
            if spare_goal and math.hypot(cx - goal[0], cy - goal[1]) <= reach:
                continue
            col, row = int((ax - rg.x0) / rg.cell), int((ay - rg.y0) / rg.cell)
            if 0 <= row < rg.rows and 0 <= col < rg.cols and rg.logodds[row, col] < 0:
                continue
            discs.append(Circle(cx, cy, CAUTION_DISC_M, known=True))
            kept.append(i)
        if not discs:
            return g
        key = (id(g), g.version, tuple(kept))
        if self._transit_cache is not None and self._transit_cache[0] == key:
            return self._transit_cache[1]  # a replan from the same map (a rasterisation is ~10 ms)
        t = OccupancyGrid.from_shapes(g.bounds, g.cell_m, (*g.shapes, *discs), g.inflation_m, border_m=g.border_m)
        t.shapes, t.version = g.shapes, g.version  # the safety filter's distances stay the grid's own
        self._transit_cache = (key, t)
        return t

    def _caution_ahead(self, leg: Leg, horizon_m: float = 0.4) -> bool:
        """Does the transit's centre path over the next stretch come within a body of this tick's new caution
        discs (then it is planned again, round them)?"""
        if not self.caution_new or leg.kind != "transit" or leg.track is None or not self._cautious():
            return False
        tr = leg.track
        s = np.arange(leg.progress_m, min(leg.progress_m + horizon_m, tr.length_m) + 1e-9, 0.01)
        pts = self._centres(tr, s)
        new = np.asarray(self.caution_new)
        d2 = ((pts[:, None, :] - new[None, :, :]) ** 2).sum(axis=2)
        return bool(d2.min() < (CAUTION_DISC_M + self.grid.inflation_m) ** 2)

    def _range_evidence(self, tel: Telemetry) -> bool:
        """The front and rear cones' readings, near and far, into the log-odds range grid (sonar.py). The cells
        it takes for obstacles near the body go into the planning grid, and out again if later readings or the
        body's own passage show them empty. They are not reported: one straight approach cannot tell an object
        at one edge of the wedge from its mirror image at the other, so each such object comes with a ghost the
        coordinator would split lanes round for good. True if the map changed."""
        o = self.odom
        p = self.profile
        if abs(o.w_radps) > RANGE_GRID_MAX_TURN_RADPS:
            # the wedge must move along its axis: turning, it lays each echo's arc across ground the next
            # wedges leave behind unswept (rings of false cells on a trial field), and standing, every reading
            # lays the same arc again
            return False
        x0, y0, x1, y1 = self.scenario.field.bounds
        rg = self.range_grid
        rg.clear_disc(o.x, o.y, p.body_radius_m - 0.01)  # where the body is, nothing is
        for r, mount in zip(tel.ranges_m, p.range_mount_angles_rad, strict=False):
            if abs(math.cos(mount)) < 0.9 or math.cos(mount) * o.u_mps < RANGE_GRID_MIN_SPEED_MPS:
                continue  # the side cones (a body turning on the spot or driving on never meets what they see),
                # and a cone not moving toward what it sees
            ang = o.phi + mount
            sx, sy = o.x + p.body_radius_m * math.cos(ang), o.y + p.body_radius_m * math.sin(ang)
            if 0.0 < r <= rg.use_m:
                ex, ey = sx + r * math.cos(ang), sy + r * math.sin(ang)
                arc_m = r * math.tan(rg.half)
                if any(math.hypot(ex - rx, ey - ry) < self._robot_reach(st) + arc_m
                       for rx, ry, _, st in self.others.values()):
                    rg.update(sx, sy, ang, r, arc=False)  # another robot's echo: its wedge only
                    continue
            rg.update(sx, sy, ang, r)
        changed = False
        # only what the body would touch on its way: the centre's path over the next stretch (the robot's own
        # place on a turn or a look), within a body radius and the plan margin; the rest waits until a path
        # comes near it (each mapped cell makes a replan, and many of the arcs' ghosts lie off the way)
        leg = self.legs[0] if self.legs else None
        tr = leg.track if leg is not None else None
        corridor = np.array([[o.x, o.y]])
        if tr is not None and tr.length_m > 1e-6:
            s = np.arange(leg.progress_m, min(leg.progress_m + RANGE_GRID_ACCEPT_M + p.body_radius_m,
                                              tr.length_m) + 1e-9, 0.02)
            corridor = np.vstack((corridor, self._centres(tr, s)))
        for cx, cy in rg.accept_near(o.x, o.y, p.body_radius_m + RANGE_GRID_ACCEPT_M, corridor,
                                     p.body_radius_m + p.plan_margin_m):
            cx, cy = float(cx), float(cy)
            if not (x0 + 0.01 < cx < x1 - 0.01 and y0 + 0.01 < cy < y1 - 0.01):
                continue
            if any(math.hypot(cx - rx, cy - ry) < self._robot_reach(st) for rx, ry, _, st in self.others.values()):
                continue
            if any(float(s.distance(cx, cy)) < 0.06 for s in self.known_shapes):
                continue
            self.grid.add_disc(cx, cy, SONAR_DISC_M)
            changed = True
        if rg.revoked and self.tick - self._range_rebuilt_tick >= 10:  # a rebuild at most once a second
            # a cell seen empty and taken again since (new echoes) keeps its disc
            gone = [q for q in rg.revoked if not rg.is_accepted(*q)]
            if gone:
                self._rebuild_grid_without(gone, SONAR_DISC_M, within_m=1e-6)
            rg.revoked = []
            self._range_rebuilt_tick = self.tick
            changed = True
        return changed

    def _robot_reach(self, stamp_s: float) -> float:
        """How far from another robot's last pose (of `stamp_s`) a range reading may be that robot: its body
        and a little, and as far as it can have driven since (capped at 3 s: after 2 s it is planned round as a
        silent robot anyway). A stale pose (its poses held up by a router's restart, say) left the robot mapped
        as obstacles where it had moved to, and those walled its neighbour in for good."""
        age = min(max(self.stamp_s - stamp_s, 0.0), 3.0) if stamp_s > -1e8 else 0.0  # never heard: its start
        return self.profile.body_radius_m + 0.04 + 1.2 * self.safe_speed * age

    def _watch_progress(self, dt: float, events: list[str]) -> None:
        """A leg that has not moved the robot for `stuck_timeout_s` (boxed in by robots, keep-outs and
        obstacles, whatever the reason) is given up, so the task ends and the coordinator hands the ground it
        did not sweep to whoever can reach it."""
        o = self.odom
        ref = self._prog_ref
        if ref is None or math.hypot(o.x - ref[0], o.y - ref[1]) > 0.01 or abs(wrap_angle(o.phi - ref[2])) > 0.3:
            self._prog_ref = (o.x, o.y, o.phi)
            self._noprog_s = 0.0
            return
        self._noprog_s += dt
        if self._noprog_s < self.profile.stuck_timeout_s or not self.legs:
            return
        self._noprog_s = 0.0
        leg = self.legs[0]
        events.append(f"no progress for {self.profile.stuck_timeout_s:.0f} s: giving up the leg to "
                      f"({leg.target[0]:.3f}, {leg.target[1]:.3f})")
        if leg.kind == "lane":
            self.lanes_skipped += 1
        self._drop_leg(events)

    def _stall(self, detections: list[NewDetection], events: list[str]) -> None:
        """Driven forward but not moving (the encoders say so): something the ultrasonic cones missed is
        against the body. Map it where the body's front is and report it, so the leg is replanned round it."""
        o = self.odom
        moved = self._stall_xy is None or math.hypot(o.x - self._stall_xy[0], o.y - self._stall_xy[1]) > 0.002
        if self._last_u <= 0.02 or moved:
            self._stall_ticks = 0
            self._stall_xy = (o.x, o.y)
            return
        self._stall_ticks += 1
        if self._stall_ticks < 8:
            return
        self._stall_ticks = 0
        p = self.profile
        d = p.body_radius_m + p.obstacle_sample_radius_m
        ox, oy = o.x + d * math.cos(o.phi), o.y + d * math.sin(o.phi)
        self.grid.add_disc(ox, oy, p.obstacle_sample_radius_m)
        detections.append(NewDetection("obstacle", ox, oy, p.obstacle_sample_radius_m * 2, o.sigma_m))
        events.append(f"stalled against something unseen at ({ox:.3f}, {oy:.3f}): mapped as an obstacle")

    def _metal(self, tel: Telemetry, detections: list[NewDetection], events: list[str]) -> bool:
        """A rising edge of the detector: report the mine and back off. True when it happened."""
        rising = tel.metal and not self.metal_prev
        self.metal_prev = tel.metal
        if not rising or self.backoff is not None:
            return False
        o = self.odom
        hx, hy = o.h
        self.swing = []
        # the mine entered the footprint at its leading edge: half a footprint ahead of h along the motion
        # (turning on the spot, h's: across the heading at a*w)
        vx = o.u_mps * math.cos(o.phi)
        vy = o.u_mps * math.sin(o.phi)
        a = self.profile.detector_offset_m
        if self._weaved_last:  # weaving: h moves along the heading and across it at once (SPEC 3's J)
            vx, vy = vx - o.w_radps * a * math.sin(o.phi), vy + o.w_radps * a * math.cos(o.phi)
        elif abs(o.u_mps) < 0.02:
            vx, vy = -o.w_radps * a * math.sin(o.phi), o.w_radps * a * math.cos(o.phi)
        speed = math.hypot(vx, vy)
        lead = self.profile.detector_radius_m * 0.6
        mx, my = (hx + lead * vx / speed, hy + lead * vy / speed) if speed > 1e-3 else (hx, hy)
        detections.append(NewDetection("metal", mx, my, 0.0, o.sigma_m))
        events.append(f"metal at ({mx:.3f}, {my:.3f}): stopping")
        self.own_reports.append((mx, my))
        self.report_hits[(mx, my)] = max((h for x, y, h in self.map_hits if math.hypot(x - mx, y - my) <= 0.03),
                                         default=0)
        self._sync_mines()
        self.backoff = (mx, my)
        self.backoff_ticks = 0
        if not (self.legs and self.legs[0].own_look):
            # passed over again only if found driving straight ahead: the pass again retraces the body's way
            # (found on a turn, h swept sideways to the mine over ground the body never took)
            f = Found(mx, my, o.phi, o.distance_m, o.h)
            f.curve = not (o.u_mps > 0.02 and abs(o.w_radps) < 0.2)  # not straight ahead: no second pass
            self.found = f
            # turning on the spot, and staying put: in the first ticks of a forward command after a turn the
            # odometry still says "on the spot" (the motors' dead time), but the body is about to move on, and a
            # turn look with no back-off let it coast 1.1 cm on, over the mine it had just found. Weaving, the
            # body creeps only as far as stops it 5 mm short of ground not yet under the footprint (`_weave`):
            # its coast (at most weave_speed_mps x the stopping time) does not reach a mine found there; it turns
            # over it again as a swing does. (A mine a pass missed and a later one found may lie nearer.)
            on_spot = abs(o.u_mps) < 0.02 and abs(self._last_u) < 0.02
            if abs(o.w_radps) > 0.3 and (on_spot or self._weaved_last):
                f.turn = math.copysign(1.0, o.w_radps)
                if self._start_turn_look(f, events):
                    self.backoff = None  # h swept onto it sideways: the body stays put and turns over it again
        return True

    def _yield_to_others(self) -> bool:
        """Right of way: stop while a robot with the right of way (the lower id) stands on the next stretch
        of our path. A robot beside the path is no reason to wait; contact itself is prevented by the safety
        filter, which treats every robot as an obstacle."""
        if not self.legs or self.legs[0].track is None:
            return False
        o = self.odom
        leg = self.legs[0]
        tr = leg.track
        body = self.profile.body_radius_m
        ahead = None
        for rid, (x, y, _phi, stamp) in self.others.items():
            if self.stamp_s - stamp > 2.0 or rid > self.robot:
                continue
            if self.stamp_s - self.others_moved.get(rid, -1e9) > 3.0:
                continue  # standing still: an obstacle (the safety filter and a replan deal with it), not traffic
            if math.hypot(x - o.x, y - o.y) > self.profile.robot_clearance_m:
                continue
            if ahead is None:
                s = np.arange(leg.progress_m, min(leg.progress_m + self.profile.robot_clearance_m, tr.length_m)
                              + 1e-9, 0.02)
                ahead = self._centres(tr, s)
            if len(ahead) and float(np.min(np.hypot(ahead[:, 0] - x, ahead[:, 1] - y))) <= 2 * body + 0.02:
                return True
        return False

    def _retreat(self) -> tuple[float, float]:
        """Give way to a robot with the right of way that is stuck near us: reverse straight back (over the
        ground the body came from, so over nothing the detector has not passed) while that opens the gap, up
        to `retreat_max_m` per wait."""
        o = self.odom
        near = [(math.hypot(x - o.x, y - o.y), x, y) for rid, (x, y, _p, st) in self.others.items()
                if rid < self.robot and self.stamp_s - st <= 2.0]
        if not near:
            return 0.0, 0.0
        _, rx, ry = min(near)
        back = (-math.cos(o.phi), -math.sin(o.phi))
        if back[0] * (o.x - rx) + back[1] * (o.y - ry) <= 0.0:  # reversing would not take us away from it
            return 0.0, 0.0
        if self.retreat_m >= self.profile.retreat_max_m:
            return 0.0, 0.0
        u, w = limit_wheels(-0.5 * self.safe_speed, 0.0, self.profile)
        u, w, blocked = self._safety_filter(u, w)
        if blocked:
            return 0.0, 0.0
        self.retreat_m += abs(u) * self.profile.control_period_s
        return u, w

    def _lower_id_close(self) -> bool:
        o = self.odom
        return any(rid < self.robot and math.hypot(x - o.x, y - o.y) < self.profile.robot_clearance_m
                   for rid, (x, y, _p, st) in self.others.items() if self.stamp_s - st <= 2.0)

    def _robot_close(self) -> bool:
        o = self.odom
        return any(math.hypot(x - o.x, y - o.y) < 2 * self.profile.body_radius_m + 0.06
                   for x, y, _p, st in self.others.values() if self.stamp_s - st <= 2.0)

    def _replan_around_others(self, events: list[str]) -> bool:
        """Waited too long for a robot in the way: plan round it (an obstacle for this plan only); a lane is
        left where the robot stands and re-joined beyond it. True if a way round was planned."""
        leg = self.legs[0]
        saved = self.grid
        tmp = self.grid.copy()
        o = self.odom
        r = self._robot_disc_m()
        for x, y, _phi, stamp in self.others.values():
            if self.stamp_s - stamp <= 2.0 and math.hypot(x - o.x, y - o.y) < 2 * self.profile.robot_clearance_m:
                tmp.add_disc(x, y, r)
        self.grid = tmp
        try:
            ok = self._start_leg(leg, events) if leg.kind == "transit" else self._detour(leg, events)
        finally:
            self.grid = saved
        if ok:
            events.append("planned round a robot in the way")
        return ok

    # -- ticks ------------------------------------------------------------------------------------------------
    def on_telemetry(self, tel: Telemetry) -> TickResult:
        before = (self.state, self.task_state, self.link_ok)
        dt = self.profile.control_period_s
        if self.last_stamp_s is not None and tel.stamp_s > self.last_stamp_s:
            dt = min(tel.stamp_s - self.last_stamp_s, 5 * self.profile.control_period_s)
        self.last_stamp_s = tel.stamp_s
        self.stamp_s = tel.stamp_s
        self.tick = tel.tick
        self.battery_v = tel.battery_v
        self.link_ok = True
        self._odometry(tel, dt)
        self._weaved_last, self._weaved = self._weaved, False
        self._mark_swept(chord=self._weaved_last)
        o = self.odom
        if not self.trail or math.hypot(o.x - self.trail[-1][0], o.y - self.trail[-1][1]) >= TRAIL_STEP_M:
            self.trail.append((o.x, o.y))
        if self.retrace_floor is not None and math.hypot(o.x - self.retrace_end[0], o.y - self.retrace_end[1]) < 0.01:
            self.retrace_floor = None  # back where the way out ends: the safety margin holds again
        events: list[str] = []
        if self.lifted is not None and not (self.legs and self.legs[0].kind == "scan"):
            # a keep-out is lifted only while a pass of a look is under way (restored for the back-off between
            # passes; the next pass lifts it again): one left lifted after a look ended another way let a trial's
            # transit run over the mine it stood for
            if self.backoff is None:
                self.confirm_target = None
                events.append("a keep-out left lifted with no look under way: restored")
            self._restore_keepout()
        self._track_silent(events)
        detections: list[NewDetection] = []
        new_path: np.ndarray | None = None
        u = w = gain = ex = ey = 0.0
        moving = self.state == "moving"
        if moving:
            if self.task_state == "accepted":
                self.task_state = "active"
            if self._metal(tel, detections, events):
                u = w = 0.0
            elif self.backoff is not None:
                u, w = self._back_off(events)
                if self.backoff is None and self.legs and self.legs[0].kind == "scan":
                    # the look saw metal: that is its answer (the coordinator fuses it); going on would only
                    # bring the body nearer the mine
                    events.append("the look found metal: done looking")
                    self.found = None
                    if self.legs[0].own_look:
                        self._end_own_look(events)
                    else:
                        self.legs.clear()
                    self._maybe_finish(events)
                elif self.backoff is None and self._start_own_look(events):
                    pass
                elif self.backoff is None and self.legs and not self._detour(self.legs[0], events):
                    self._drop_leg(events)
                if self.legs and self.legs[0].track is not None and self.backoff is None:
                    new_path = self._leg_path(self.legs[0])
            else:
                self.caution_new = []
                self._ranges(tel, detections)
                self._stall(detections, events)
                if self.legs and ((self.grid.version != self.checked_version and self._blocked_ahead(self.legs[0]))
                                  or self._caution_ahead(self.legs[0])):
                    events.append("obstacle on the path: replanning")
                    if not self._detour(self.legs[0], events):
                        self._drop_leg(events)
                    elif self.legs and self.legs[0].track is not None:
                        new_path = self._leg_path(self.legs[0])
                self.checked_version = self.grid.version
                if self.swing:
                    u, w, started = 0.0, self._swing_step(), None
                else:
                    u, w, gain, ex, ey, started = self._follow(events)
                    if not self._weaved:  # a weave holds its own speed to the ground ahead
                        u, w = self._guard_ground(u, w, events)
                if started is not None:
                    new_path = started
                u, w, stopped = self._safety_filter(u, w)
                if stopped:
                    self.safety_streak += 1
                    self.safety_stops += 1
                    if self.safety_streak >= 10 and self.legs and self._nearly_there(self.legs[0]):
                        # the last centimetres of a transit, held back by the margin: start the next leg here
                        self.safety_streak = 0
                        events.append("safety stop at the end of a transit: going on from here")
                        self.legs.popleft()
                    elif (self.safety_streak >= 10 and self.legs and self.stopped_by_robot
                          and self._replan_around_others(events)):
                        # held by a robot (the last stop was for one): a replan on the grid (which has no
                        # robots) gives the same path, and 12 of them gave up the lane. Two robots met head-on
                        # on a field's edge so, each giving up a lane (a strip left for the gap rounds). So it
                        # plans round the robot; if that fails, it is wedged as by an obstacle
                        self.safety_streak = 0
                    elif self.safety_streak >= 10 and self.legs:  # wedged: replan from here
                        self.safety_streak = 0
                        o = self.odom
                        if self._wedged_xy is None or math.hypot(o.x - self._wedged_xy[0], o.y - self._wedged_xy[1]) > 0.02:
                            self._wedged_xy, self._wedged_n = (o.x, o.y), 0
                        self._wedged_n += 1
                        if self._wedged_n > MAX_WEDGED_REPLANS:
                            # replanned again and again from the same place: the turns of each new start reset
                            # the no-progress watchdog, and a fault run spent 2000 s so; the leg is given up
                            self._wedged_xy, self._wedged_n = None, 0
                            events.append(f"safety stop: {MAX_WEDGED_REPLANS} replans without getting away: "
                                          "giving up the leg")
                            if self.legs[0].kind == "lane":
                                self.lanes_skipped += 1
                            self._drop_leg(events)
                        else:
                            events.append("safety stop: the body would touch an obstacle; replanning")
                            if not self._detour(self.legs[0], events):
                                self._drop_leg(events)
                else:
                    self.safety_streak = 0
                blocked_by_robot = self._yield_to_others() or (stopped and self._robot_close())
                if blocked_by_robot:
                    turning = u == 0.0 and w != 0.0  # a turn on the spot moves the body nowhere: let it be
                    u, w = (0.0, w) if turning else (0.0, 0.0)
                    self.wait_ticks += 1
                    if not turning and self.wait_ticks >= 30 and self._lower_id_close():
                        u, w = self._retreat()
                    # the robot without the right of way gets out of the way soon; the one with it waits longer
                    period = 10 if self._lower_id_close() else 150
                    if self.wait_ticks % period == 0 and self.legs:
                        self._replan_around_others(events)
                else:
                    self.wait_ticks = 0
                    self.retreat_m = 0.0
        else:
            self.metal_prev = tel.metal
        if moving:
            self._watch_progress(dt, events)
        self._last_u = float(u)
        cmd = Command(robot=self.robot, tick=tel.tick, u_mps=float(u), w_radps=float(w))
        o = self.odom
        pose = Pose(robot=self.robot, tick=tel.tick, stamp_s=tel.stamp_s, x=o.x, y=o.y, phi=o.phi,
                    sigma_m=o.sigma_m, metal=tel.metal, sweeping=moving)
        trace = Trace(robot=self.robot, tick=tel.tick, stamp_s=tel.stamp_s, u_cmd=float(u), w_cmd=float(w),
                      u_meas=o.u_mps, w_meas=o.w_radps, gain=float(gain), ex_m=float(ex), ey_m=float(ey),
                      wheel_l_radps=tel.wheel_l_radps, wheel_r_radps=tel.wheel_r_radps)
        changed = before != (self.state, self.task_state, self.link_ok)
        return TickResult(command=cmd, pose=pose, trace=trace, status_changed=changed, events=events,
                          detections=detections, path=new_path)

    def _back_off(self, events: list[str]) -> tuple[float, float]:
        """Reverse straight back (over the ground the detector just swept) until the body clears the mine."""
        assert self.backoff is not None
        mx, my = self.backoff
        o = self.odom
        f = self.found
        if f is not None:  # how far h got along the heading it found the mine on (the body coasts on a little)
            c, s_ = math.cos(f.heading), math.sin(f.heading)
            hx, hy = o.h
            if (hx - f.reach_h[0]) * c + (hy - f.reach_h[1]) * s_ > 0:
                f.reach_h = (hx, hy)
        clear = self.grid.inflation_m + self.profile.keepout_radius_m + 2 * self.grid.cell_m
        self.backoff_ticks += 1
        if math.hypot(o.x - mx, o.y - my) >= clear or self.backoff_ticks > 40:
            self.backoff = None
            events.append("backed off; replanning around the mine")
            return 0.0, 0.0
        u, w = limit_wheels(-0.5 * self.safe_speed, 0.0, self.profile)
        u, w, blocked = self._safety_filter(u, w)
        if blocked:  # something behind (an earlier mine's keep-out, an obstacle): replan from here
            self.backoff = None
            events.append("cannot back off further; replanning around the mine")
        return u, w

    def _drop_leg(self, events: list[str]) -> None:
        if self.no_way_out and self.legs and not self.legs[0].own_look:
            leg = self.legs[0]
            if self._look_at_what_boxes_in(events):
                self.no_way_out = False
                leg.track = None  # planned again after the look, from where it stands then
                return
        if self.legs and self.legs[0].own_look:  # the second look cannot be taken: left to the fleet
            events.append("the second look cannot be taken: left to the fleet")
            self._end_own_look(events)
        elif self.legs:
            leg = self.legs.popleft()
            if self.task is not None and self.task.kind in ("navigate", "explore", "home") and not self.legs:
                self.gave_up = True  # the goal's own leg: the goal is not reached
            # a lane's own transit failing means the lane cannot be reached: drop it too (one whose start lies
            # on a keep-out too: started past it, a fault run's robot was boxed in there by the next detection)
            if leg.kind == "transit" and self.legs and self.legs[0].lane == leg.lane and leg.lane >= 0:
                self.legs.popleft()
                self.lanes_skipped += 1
        self._maybe_finish(events)

    def _maybe_finish(self, events: list[str]) -> None:
        if not self.legs and self.state == "moving":
            self.state = "done"
            self._restore_keepout()
            # a sweep whose lanes could none of them be reached failed: the coordinator gives them to another
            lanes = len(self.task.lanes) if self.task is not None and self.task.kind == "sweep" else 0
            self.task_state = "failed" if lanes and self.lanes_done == 0 and self.lanes_skipped >= lanes else "done"
            if self.gave_up:
                self.task_state = "failed"
                self.state = "failed"
                events.append(f"goal {self.task.goal if self.task else None} not reached: no way there")
            elif self.task is not None and self.task.kind in ("navigate", "explore", "home"):
                self.goals_reached += 1
                events.append(f"goal {self.task.goal} reached")
            else:
                events.append(f"task {self.task.task_id if self.task else ''} done")

    def _follow(self, events: list[str]):
        """Run the path controller on the current leg; start the next legs as they come."""
        started = None
        was = self._weaved_last  # weaved the tick before
        for _ in range(4):  # a few legs may finish in one tick (e.g. zero-length transits)
            if not self.legs:
                self._maybe_finish(events)
                return 0.0, 0.0, 0.0, 0.0, 0.0, started
            leg = self.legs[0]
            if leg.track is None and not leg.own_look and self._awaiting_verdict():
                return 0.0, 0.0, 0.0, 0.0, 0.0, started
            if leg.track is None:
                hx, hy = self.odom.h
                if leg.kind == "transit" and math.hypot(leg.target[0] - hx, leg.target[1] - hy) < 0.01:
                    self.legs.popleft()
                    continue
                if not self._start_leg(leg, events):
                    self._drop_leg(events)
                    continue
                if leg.kind != "transit" and self._blocked_ahead(leg, horizon_m=leg.track.length_m):
                    # a lane over a known mine or obstacle: go round the blocked part
                    if not self._detour(leg, events):
                        self._drop_leg(events)
                        continue
                    leg = self.legs[0]
                started = self._leg_path(leg)
            assert leg.track is not None
            o = self.odom
            if not leg.aligned:
                if leg.start_heading is not None:
                    turn = self._turn_to(leg.start_heading)
                    if turn is not None:
                        return 0.0, turn, 0.0, 0.0, 0.0, started
                leg.aligned = True
            if leg.progress_m >= leg.track.length_m and leg.hops:
                self._next_hop(leg)
                started = leg.full_path
                continue
            if leg.progress_m >= leg.track.length_m and leg.end_heading is not None:
                turn = self._turn_to(leg.end_heading)
                if turn is not None:
                    return 0.0, turn, 0.0, 0.0, 0.0, started
                if leg.kind == "scan" and leg.own_look:  # a look turning on the spot: dwell, then done
                    leg.end_heading = None
                    leg.turned = True
                    continue
                self.legs.popleft()
                continue
            if leg.turned:
                if leg.dwell_ticks > 0:
                    leg.dwell_ticks -= 1
                    return 0.0, 0.0, 0.0, 0.0, 0.0, started
                self.legs.popleft()
                if self.found is not None and not (self.legs and self.legs[0].own_look):
                    self._back_off_again()  # then go on round it
                    return 0.0, 0.0, 0.0, 0.0, 0.0, started
                continue
            tol = self.scenario.mission.goal_tolerance_m if leg.kind == "transit" and len(self.legs) == 1 else 0.01
            leg.progress_m = self._catch_up(leg)
            if leg.kind != "transit":
                speed = leg.speed_mps
            else:
                if leg.swept_until_m is None or (self.tick % 10 == 0):
                    leg.swept_until_m = self._swept_until(leg)
                # over ground not swept, a mine can enter the footprint from its side (the ground beside a
                # transit was not swept as a neighbouring lane's is): the side-lead speed. Over swept ground,
                # the mine-safe speed, not the controller's full speed: one pass misses 1 mine in 10, and a
                # detection on the transit must still stop the body short of it (two run-overs in 50 runs of
                # tests/unit/test_agent_core.py came from transits at 0.2 m/s over a mine the lane had missed)
                # a straight hop slows down short of ground not swept; a curve (a planner's path) goes at the
                # side-lead speed unless all the rest of it is over swept ground: turning, the body's rim can
                # sweep onto a mine as soon as the footprint's rim does (an explore run was so run over)
                ahead = SWEPT_LEAD_M if leg.hops is not None else math.inf
                fast = leg.progress_m + ahead < leg.swept_until_m
                speed = self.safe_speed if fast else min(leg.speed_mps, self.side_safe_speed)
            speed = min(speed, self._ramp_down(leg))
            if self.profile.weave_period_s > 0.0 and (cmd := self._weave(leg, was)):
                return cmd[0], cmd[1], 0.0, 0.0, 0.0, started
            out = path_step((o.x, o.y, o.phi), leg.track, leg.progress_m, self.profile,
                            max_speed_mps=speed, tolerance_m=tol)
            leg.progress_m = out.progress_m
            if (out.done or (out.at_end and out.error_m <= tol)) and leg.dwell_ticks > 0:
                leg.dwell_ticks -= 1
                leg.progress_m = leg.track.length_m
                return 0.0, 0.0, 0.0, 0.0, 0.0, started
            if out.done or (out.at_end and out.error_m <= tol):
                if leg.end_heading is not None or leg.hops:
                    leg.progress_m = leg.track.length_m
                    continue
                self.legs.popleft()
                if leg.kind == "lane" and (not self.legs or self.legs[0].lane != leg.lane):
                    self.lanes_done += 1
                if leg.kind == "scan" and leg.own_look and self.found is not None:
                    self._back_off_again()  # then come again, or go on round it
                    return 0.0, 0.0, 0.0, 0.0, 0.0, started
                continue
            return out.u_mps, out.w_radps, out.gain, out.error_xy[0], out.error_xy[1], started
        return 0.0, 0.0, 0.0, 0.0, 0.0, started

    def _nearly_there(self, leg: Leg, within_m: float = 0.03) -> bool:
        """A transit on its last hop with h within `within_m` of its end."""
        if leg.kind != "transit" or leg.track is None or leg.hops or len(self.legs) < 2:
            return False
        end = leg.track.points[-1]
        hx, hy = self.odom.h
        return math.hypot(end[0] - hx, end[1] - hy) <= within_m

    def _ramp_down(self, leg: Leg) -> float:
        """Speed cap that lets h stop at the leg's end instead of coasting past it: the motors take
        `stopping_time_s` to stop, so the speed is kept below what is left to go over that time. A look at a
        candidate must stop where it was planned to, and a lane's end is as near an obstacle as planned."""
        tr = leg.track
        assert tr is not None
        if tr.length_m - leg.progress_m > 0.1:
            return math.inf
        end = tr.points[-1]
        hx, hy = self.odom.h
        rem = math.hypot(end[0] - hx, end[1] - hy)
        return max(0.02, rem / self.profile.stopping_time_s)

    @staticmethod
    def _leg_path(leg: Leg) -> np.ndarray | None:
        if leg.full_path is not None:
            return leg.full_path
        return leg.track.points if leg.track is not None else None

    def _odometry(self, tel: Telemetry, dt: float) -> None:
        """One tick of odometry from the wheel speeds; after ticks that did not come (a link's gap), from the
        encoders' counts since the last one that did (the speeds times a capped dt lost the motion of the gap:
        a robot turning when its router was killed came back with its heading 0.5 rad off, and mapped the
        field's edge as obstacles inside it). A gap of any length is bridged while the counts' turn is one the
        wheels could make in it (a fixed cap of 60 s left a robot 0.63 rad off after its simulator's router was
        killed); counts that jumped further are not (a firmware reset restarts them, and its ticks: ticks that
        went back are never bridged)."""
        last, self.last_enc = self.last_enc, (tel.tick, tel.enc_l, tel.enc_r)
        if last is not None and tel.tick > last[0] + 1 and (tel.enc_l, tel.enc_r) != (0, 0):
            p = self.profile
            per_count = 2.0 * math.pi / p.encoder_counts_per_rev
            turn_l, turn_r = (tel.enc_l - last[1]) * per_count, (tel.enc_r - last[2]) * per_count
            reach = GAP_TURN_SLACK * p.max_wheel_speed_radps * (tel.tick - last[0]) * p.control_period_s
            if max(abs(turn_l), abs(turn_r)) <= reach:
                self.odom.update_turned(turn_l, turn_r)
                self.odom.u_mps, self.odom.w_radps = uw_from_wheels(tel.wheel_r_radps, tel.wheel_l_radps, p)
                self.encoder_gaps += 1
                return
        self.odom.update(tel.wheel_l_radps, tel.wheel_r_radps, dt)

    @property
    def swept(self) -> np.ndarray:
        """The cells of the planning grid its detector has swept, with the odometry's drift since."""
        return self.swept_credit >= self._drift_allowance()

    def _drift_allowance(self) -> float:
        return self.profile.odometry_drift_per_m * self.odom.distance_m

    def _mark_swept(self, *, chord: bool = False) -> None:
        """Credit the cells under the detector's footprint at h (their centres' depth inside it, plus the drift
        allowance now: `swept_credit`); with a swing, the footprint and the body's disc as ground the body may
        go on (`ground`).

        What makes ground swept is where the robot is relative to where its detector was, and the odometry's
        error between two poses is the drift between them: the footprint shrunk by the odometry's whole
        uncertainty since the start (as it was) counted nothing as swept once the robot had travelled 12 m
        (0.002 per metre against a 2.5 cm footprint radius), and every transit after that crawled at the
        side-lead speed over ground it had swept itself."""
        hx, hy = self.odom.h
        p = self.profile
        g = self.grid
        r_m = p.detector_radius_m
        r0, c0 = g.cell_of(hx, hy)
        k = self._stencil_k
        ra, rb = max(r0 - k, 0), min(r0 + k + 1, g.rows)
        ca, cb = max(c0 - k, 0), min(c0 + k + 1, g.cols)
        if ra < rb and ca < cb:
            # the stencil's cell centres about (r0, c0), cut to the grid: every tick, compiled (shared/_cells.c,
            # the operations of the numpy code, tests/unit/test_cells.py)
            bx = g.origin_m[0] + (c0 + 0.5) * g.cell_m - hx
            by = g.origin_m[1] + (r0 + 0.5) * g.cell_m - hy
            _cells.credit_disc(self.swept_credit, ra, rb, ca, cb, r0, c0, g.cell_m, bx, by, r_m,
                               self._drift_allowance())
        if not self.swept_ground_only:
            return
        before, self._h_before = self._h_before, (hx, hy)
        if chord and before is not None:
            # weaving, h moves up to 2.4 cm a tick: the footprint along its way since the last tick (a chord of
            # its arc round the axle; the footprint shrunk by the arc's sagitta so the chord's capsule lies on it)
            step = math.hypot(hx - before[0], hy - before[1])
            sag = step * step / (8.0 * p.detector_offset_m)
            self.ground.mark_segment(before[0], before[1], hx, hy, p.detector_radius_m - sag)
        self.ground.mark(hx, hy, p.detector_radius_m)
        self.ground.mark(self.odom.x, self.odom.y, p.body_radius_m)

    def _free_ahead(self, limit_m: float, needed_m: float) -> tuple[float, np.ndarray]:
        """How far the body can go straight ahead with every cell it may touch on `ground` (in GROUND_STEP_M
        steps, up to `limit_m`), and the offsets (n, 2: along the heading, across it, left +) from the body's
        centre of the cells not on it that the body would touch within `needed_m`."""
        o = self.odom
        c, s_ = math.cos(o.phi), math.sin(o.phi)
        free, lateral = None, []
        for d in np.arange(GROUND_STEP_M, max(limit_m, needed_m) + 1e-9, GROUND_STEP_M):
            dx, dy = self.ground.unknown(o.x + d * c, o.y + d * s_, self.profile.body_radius_m)
            if len(dx):
                if free is None:
                    free = float(d) - GROUND_STEP_M
                if d > needed_m + 1e-9:
                    break
                # offsets from the body's centre now, along the heading and across it (left +)
                dx, dy = dx + d * c, dy + d * s_
                lateral.append(np.column_stack([dx * c + dy * s_, -dx * s_ + dy * c]))
            elif free is None and d >= limit_m:
                # asked with no limit for the cells a swing needs (`_guard_ground`), the scan ends here at the first
                # free step, before `needed_m`, and the swing then swings both sides at swing_rad; scanning on to
                # `needed_m` (one side where only one needs it, and narrower where the lane before swept beside the
                # body) swept an obstacle-free field 27 % faster but on the ten trial fields mapped fewer mines with
                # more false alarms and collisions (docs/architecture.md): kept as measured
                break
        return (limit_m if free is None else free), (np.concatenate(lateral) if lateral else np.zeros((0, 2)))

    def _guard_ground(self, u: float, w: float, events: list[str]) -> tuple[float, float]:
        """The body onto ground the detector has passed over only (profile.swing_rad > 0, a sweep mission).
        Driving forward, the speed is held to what stops the body within the ground known ahead; with none
        known ahead, the robot stops and swings h over it: turning on the spot (the body moves nowhere) to
        swing_rad each side it is needed on, and back. A place swung from already (the rest is beyond the
        detector's reach from there: the end of a lane at an obstacle) lets the body creep on, counted in
        `unswept_steps`."""
        p = self.profile
        if not self.swept_ground_only or u <= 0.0:
            return u, w
        look = u * p.stopping_time_s + 2 * GROUND_STEP_M
        free, lateral = self._free_ahead(look, 0.0)
        if free >= look:
            return u, w
        if free >= 2 * GROUND_STEP_M:
            return min(u, max(CREEP_MPS, (free - GROUND_STEP_M) / p.stopping_time_s)), w
        o = self.odom
        if self.swing_xy is not None and math.hypot(o.x - self.swing_xy[0], o.y - self.swing_xy[1]) < 0.003:
            self.unswept_steps += 1
            return min(u, CREEP_MPS), w
        # swing each side the next step needs, both in one go, far enough to reach the cells' bearings (the
        # body's flanks just ahead, off its start or a turn, lie near 90 degrees: beyond swing_rad)
        _, off = self._free_ahead(0.0, p.swing_step_m)
        bearing = np.arctan2(off[:, 1], off[:, 0])
        swing = []
        for side in (1.0, -1.0):
            b = bearing[side * off[:, 1] > 0.01] * side
            if len(b):
                swing.append(o.phi + side * float(np.clip(b.max() - SWING_REACH_RAD, p.swing_rad, SWING_MAX_RAD)))
        if not swing:
            swing = [o.phi + p.swing_rad, o.phi - p.swing_rad]
        self.swing = swing + [o.phi]
        self.swing_xy = (o.x, o.y)
        self.swings += 1
        return 0.0, self._swing_step()

    def _weave(self, leg: Leg, was: bool) -> tuple[float, float] | None:
        """Along a straight lane, or a transit's straight hop, whose way ahead is not all on known ground, with a
        swing (profile.swing_rad > 0, weave_period_s > 0): the heading swings swing_rad each side of the leg's
        in a sine of weave_period_s (point h sweeps the band the lanes are spaced for) while the body creeps
        on, at weave_speed_mps at most and only as fast as stops it within the ground known ahead along its
        heading (`_free_ahead`, the guard's rule; standing still while the swing sweeps on, where that ground
        runs out). It begins near the leg's line with the heading within the swing (at the sine's phase for
        it), hands the leg back to the path controller WEAVE_END_M short of its end or where the way ahead is
        all known, and stops for a swing on the spot where the body stood still for WEAVE_STALL_PERIODS (none
        again until the body has moved 2 cm). None: not weaving (the path controller drives)."""
        p = self.profile
        tr = leg.track
        if (leg.kind not in ("lane", "transit") or leg.own_look or tr is None or self.swing
                or self.backoff is not None or not self.swept_ground_only):
            return None
        (x0, y0), (x1, y1) = tr.points[0], tr.points[-1]
        length = math.hypot(x1 - x0, y1 - y0)
        if length < WEAVE_END_M + 0.02 or abs(length - tr.length_m) > 1e-3:
            return None  # not a straight lane (a detour's curve)
        dx, dy = (x1 - x0) / length, (y1 - y0) / length
        o = self.odom
        rel = float(wrap_angle(o.phi - math.atan2(dy, dx)))
        s_h = (o.x - x0) * dx + (o.y - y0) * dy + p.detector_offset_m
        e = -(o.x - x0) * dy + (o.y - y0) * dx
        rem = length - s_h
        if self._weave_stalled_xy is not None:
            if math.hypot(o.x - self._weave_stalled_xy[0], o.y - self._weave_stalled_xy[1]) < 0.02:
                return None
            self._weave_stalled_xy = None
        t = self._weave_clock if was else None
        # only where the ground ahead is not known (a lane beside a swept one, a transit back over its own
        # lane: the path controller goes faster there)
        ahead, _ = self._free_ahead(WEAVE_AHEAD_M, 0.0)
        om = 2.0 * math.pi / p.weave_period_s
        if t is None:
            if (rem < WEAVE_END_M + 0.02 or abs(rel) >= p.swing_rad or abs(e) > WEAVE_ENTER_M
                    or ahead >= WEAVE_AHEAD_M):
                return None
            # the sine's phase that has the heading where it is, turning the way it turns
            t = math.asin(rel / p.swing_rad) / om
            if o.w_radps < -0.3:
                t = p.weave_period_s / 2.0 - t
            self._weave_still = 0
        elif rem < 0.01 or (abs(rel) < 0.15 and (rem < WEAVE_END_M or ahead >= WEAVE_AHEAD_M)):
            return None
        steer = float(np.clip(-WEAVE_KE * e, -WEAVE_STEER_MAX_RAD, WEAVE_STEER_MAX_RAD))
        phi_d = p.swing_rad * math.sin(om * t) + steer
        w = p.swing_rad * om * math.cos(om * (t + WEAVE_LEAD_S)) + WEAVE_KPHI * float(wrap_angle(phi_d - rel))
        w = float(np.clip(w, -p.turn_rate_radps, p.turn_rate_radps))
        look = p.weave_speed_mps * p.stopping_time_s + 2 * GROUND_STEP_M
        free = min(ahead, look)  # (what `_free_ahead(look, 0.0)` says: its scan to WEAVE_AHEAD_M begins the same)
        u = p.weave_speed_mps if free >= look else max(0.0, (free - GROUND_STEP_M) / p.stopping_time_s)
        u = min(u, p.weave_speed_mps)
        if u > 0.0 and not self._weave_clear():
            u = 0.0
        self._weave_still = self._weave_still + 1 if u <= 0.0 else 0
        if self._weave_still * p.control_period_s > WEAVE_STALL_PERIODS * p.weave_period_s:
            self._weave_stalled_xy = (o.x, o.y)
            return None
        leg.progress_m = max(leg.progress_m, min(s_h, tr.length_m))
        self._weave_clock = t + p.control_period_s
        self._weaved = True
        self.weave_ticks += 1
        return limit_wheels(u, w, p)

    def _weave_clear(self) -> bool:
        """Whether the weave's creep along the heading keeps the body the planner's clearance (body radius and
        `plan_margin_m`) from every obstacle, or takes it no nearer. The heading swings 50 degrees off the leg's
        line, so the body's way wanders off the line the path was planned on: on the thesis arena it took a
        body whose odometry was 1.2 cm out onto a known obstacle's corner past the safety filter's 8 mm margin
        (that margin is for a body on its planned path). Read on the obstacle grid's distance raster
        WEAVE_CLEAR_LOOK_M ahead: near an obstacle the body creeps on the half of the sine that turns it away."""
        p, o, g = self.profile, self.odom, self.grid
        edt = self._obstacle_edt()

        def clear(x: float, y: float) -> float:
            r, c = g.cell_of(x, y)
            return float(edt[r, c]) if 0 <= r < g.rows and 0 <= c < g.cols else 0.0

        need = p.body_radius_m + p.plan_margin_m
        here = clear(o.x, o.y)
        if here >= need + WEAVE_CLEAR_LOOK_M + g.cell_m:
            return True
        ahead = clear(o.x + WEAVE_CLEAR_LOOK_M * math.cos(o.phi), o.y + WEAVE_CLEAR_LOOK_M * math.sin(o.phi))
        return not (ahead < need and ahead < here)

    def _swing_step(self) -> float:
        """The turn on the spot of the swing under way (0 when it has ended)."""
        while self.swing:
            turn = self._turn_to(self.swing[0])
            if turn is not None:
                return turn
            self.swing.pop(0)
        return 0.0

    def _swept_until(self, leg: Leg) -> float:
        """How far along its path (h's arc length) the leg lies over ground already swept, h and the body
        behind it (inf: to its end). A transit that ends on ground not swept, a package's first lane say, goes
        at the swept speed up to `SWEPT_LEAD_M` short of it (it went at the side-lead speed all the way)."""
        tr = leg.track
        if tr is None:
            return leg.progress_m
        s = np.arange(leg.progress_m, tr.length_m + 1e-9, 0.01)
        pts = np.vstack([tr.points_at(s), self._centres(tr, s)])
        r, c = self.grid.world_to_cell(pts[:, 0], pts[:, 1])
        ok = self.grid.in_bounds_cell(r, c)
        # a margin for the drift until the next look (ten ticks at the swept speed: 2.5 mm)
        need = self._drift_allowance() + SWEPT_DRIFT_MARGIN_M
        ok[ok] = self.swept_credit[r[ok], c[ok]] >= need
        if self.mines:
            # ground swept beside a mine found there is no ground to hurry over: a found mine lies up to its
            # keep-out off where it was reported (a transit at the swept speed on from a back-off ran its body
            # over a mine found 2.3 cm from where it was)
            p = self.profile
            near = p.body_radius_m + p.keepout_radius_m + p.detector_radius_m
            m = np.asarray(self.mines, dtype=float).reshape(-1, 2)
            d2 = ((pts[:, None, :] - m[None, :, :]) ** 2).sum(axis=2).min(axis=1)
            ok &= d2 > near * near
        ok = ok[: len(s)] & ok[len(s):]
        return math.inf if ok.all() else float(s[int(np.argmin(ok))])

    def _catch_up(self, leg: Leg) -> float:
        """The desired point waits for h; when h has got ahead of it along the path (an overshoot), move it
        up to h's projection, so the controller never drives h backwards to a point it has passed."""
        tr = leg.track
        assert tr is not None
        s = np.arange(leg.progress_m, min(leg.progress_m + 0.1, tr.length_m) + 1e-9, 0.005)
        if len(s) < 2:
            return leg.progress_m
        hx, hy = self.odom.h
        pts = tr.points_at(s)
        i = int(np.argmin(np.hypot(pts[:, 0] - hx, pts[:, 1] - hy)))
        return float(s[i]) if i > 0 else leg.progress_m

    def _turn_to(self, heading: float, tol_rad: float = 0.06) -> float | None:
        """Angular speed that turns the robot on the spot toward `heading`; None once it is there. Turning on
        the spot moves the body nowhere and sweeps h around it, so it is safe anywhere the robot already is;
        it keeps h ahead of the body (following a path backwards would put the body ahead of the detector)."""
        err = float(wrap_angle(heading - self.odom.phi))
        if abs(err) < tol_rad:
            self._turn_sign = 0.0
            return None
        # near a half turn the shorter way flips with every step: keep the direction the turn started in
        if self._turn_sign and abs(err) > math.pi / 2 and math.copysign(1.0, err) != self._turn_sign:
            err = err + self._turn_sign * 2 * math.pi
        if self._turn_sign and math.copysign(1.0, err) != self._turn_sign and abs(err) < 3 * tol_rad:
            # it turned through the heading (the motors' lag carries it on): done, the path controller takes
            # the few hundredths of a radian left; turning back would rock about the heading for ever
            self._turn_sign = 0.0
            return None
        self._turn_sign = math.copysign(1.0, err)
        # at least 0.8 rad/s: slower turns ask the wheels for speeds inside the motors' dead zone
        w = math.copysign(max(0.8, min(self.profile.turn_rate_radps, 2.5 * abs(err))), err)
        return limit_wheels(0.0, w, self.profile)[1]

    def status(self, outbox: int = 0) -> Status:
        return Status(
            robot=self.robot, stamp_s=self.stamp_s, state=self.state if self.link_ok else "link_lost",
            task_id=self.task.task_id if self.task else "", task_state=self.task_state, battery_v=self.battery_v,
            link_ok=self.link_ok, goals_reached=self.goals_reached, outbox=outbox, detail=self.detail[:1024],
        )
