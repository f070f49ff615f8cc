"""The coordinator's mission logic, without the bus: events in, messages out, state in the SQLite store.

navigate / explore: each robot its own goal from the scenario. sweep: boustrophedon lanes of point h grouped
into work packages and assigned by travel cost (linear_sum_assignment for the batch, the cheapest open package
when a robot finishes); coverage gaps become new packages until the coverage target; candidate mines get a
confirm pass by another robot (or from another heading) before they are reported as confirmed. Robots that
disappear give their unfinished work back to the pool. Every accepted detection is acknowledged, duplicates too
(fusion is idempotent on (robot, seq)), so a robot's outbox empties.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from services.coordinator.allocation import Allocator, balanced_groups, box_gap, package_box
from services.coordinator.coverage import CoverageGrid
from services.coordinator.fusion import DetectorModel, MineMap
from services.coordinator.lanes import (
    Lane,
    LaneParams,
    LanePlanner,
    WorkPackage,
    confirm_lane,
    look_overshoot_m,
)
from services.coordinator.store import PackageRow, Store
from shared.geometry import Circle
from shared.kinematics import point_h, pose_velocity
from shared.messages import (
    Detection,
    DetectionAck,
    Event,
    MapSnapshot,
    MapUpdate,
    MissionState,
    Pose,
    Status,
    SweptTrack,
    Task,
)
from shared.scenario import Scenario

log = logging.getLogger("swarm.coordinator")
MAX_LOOKS_PER_CANDIDATE = 3


@dataclass
class RobotState:
    robot: str
    alive: bool = False
    task: Task | None = None
    acked: bool = False
    last_sent_s: float = -1e9
    state: str = "idle"
    xy: tuple[float, float] = (0.0, 0.0)
    phi: float = 0.0
    last_h: tuple[float, float] | None = None
    goals_reached: int = 0
    finished: bool = False  # navigate/explore: its goal is reached
    confirm_id: int | None = None  # the candidate it is confirming
    parked: bool = False  # sent home for want of work
    park_goal: tuple[float, float] | None = None  # where it was sent to park
    lost_task: tuple[Task, int] | None = None  # the sweep task (and package) it had when it went
    lost_at: float | None = None  # mission time of the first report from any robot after its token went
    lost_pending: bool = False  # gone, and nobody has reported since (its grace has not started)
    sigma_m: float = 0.0  # its odometry's own uncertainty, from its last pose
    v: tuple[float, float] = (0.0, 0.0)  # its velocity, from its last two poses
    pose_s: float | None = None  # its last pose's stamp
    token: bool = False  # its liveliness token is present
    outbox: int = 0  # detections in its outbox not yet acknowledged, by its last status
    heard_since: float | None = None  # wall time of the first pose heard while its token is gone
    heard_wall: float | None = None  # wall time of its last pose (when the service gives one)
    active_task: str | None = None  # the task whose "active" state is in the store (written once, not per status)


@dataclass
class Outbox:
    """What the mission wants published, drained by the service after each event."""

    tasks: list[Task] = field(default_factory=list)
    acks: list[DetectionAck] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    map: MapUpdate | None = None


def travel_cost(robot_xy: np.ndarray, packages) -> np.ndarray:
    """Squared distance from each robot to each package's start (R, P). Squared, so that the batch prefers
    assignments whose transits do not cross (a convex cost on a line is minimised by the sorted matching)."""
    starts = np.array([p.start for p in packages], dtype=float).reshape(-1, 2)
    d = robot_xy[:, None, :] - starts[None, :, :]
    return (d**2).sum(axis=2)


class Mission:
    RESEND_S = 1.0  # wall seconds between re-sends of an unacknowledged task
    OUTBOX_WAIT_S = 60.0  # wall seconds the end waits for detections still in the robots' outboxes
    HEARD_ALIVE_S = 1.0  # wall seconds of poses that make a robot counted lost alive again
    SILENT_S = 3.0  # wall seconds without a pose that make a robot lost (its token's lease is 2 s in the field)
    GAP_ROUNDS = 3  # gap rounds that sweep something; after that the gaps left are taken as unreachable
    GAP_PROGRESS = 0.002  # a gap round that raised coverage by less than this swept nothing: it does not count,
    GAP_RETRY_S = 30.0  # and the next comes no sooner than this (mission seconds: a walled-in robot gets out,
    GAP_RETRY_WALL_S = 10.0  # and wall seconds: a lost one comes back in its own time, not the simulation's)
    MAX_FUTILE_ROUNDS = 5  # at most this many times
    LOST_GRACE_S = 300.0  # mission seconds the coverage gaps wait for a lost robot to come back, counted from
    # the first report of any robot after it went: a lockstep simulation runs on through a partition, and its
    # first pose after one jumps by minutes (a robot host rejoined 13-24 s of wall time after a 30 s cut healed)

    def __init__(self, scenario: Scenario, store: Store):
        self.scenario = scenario.resolved()
        self.store = store
        sc = self.scenario
        self.profile = sc.profile(sc.robots[0])
        self.kind = sc.mission.kind
        self.bounds = sc.field.bounds
        self.cell = sc.field.cell
        self.robots = {r.id: RobotState(r.id, xy=(r.start[0], r.start[1]), phi=r.start[2]) for r in sc.robots}
        self.stamp_s = 0.0
        self.done = False
        self.out = Outbox()
        self.task_counter = 0
        self.looks: dict[int, int] = {}  # candidate id -> confirm tasks sent
        self.package_of_task: dict[str, int] = {}
        params = LaneParams.from_profile(self.profile, sc.mission.lane_overlap, passes=sc.mission.passes)
        self.lanes = LanePlanner(self.bounds, self.cell, sc.known_obstacles, params)
        self.alloc = Allocator(cost_fn=travel_cost)
        self.map = MineMap(self.bounds, self.cell, DetectorModel.from_profile(self.profile))
        self.gap_rounds = 0
        self.futile_rounds = 0
        self.gap_mark: tuple[float, float] | None = None  # (coverage, mission time) when the last round began
        self._pending_since: float | None = None  # wall time the end began waiting for outboxes
        self._gap_wall = -math.inf  # and the wall time (a lockstep run does many mission seconds per wall second)
        self.phase = "work"
        self._obstacle_circles: list[tuple[float, float, float]] = []  # discovered, as (x, y, r)
        self._lost_bodies: dict[str, tuple[float, float, float]] = {}  # robots gone mid-sweep, where they stand
        self._beside_mines: np.ndarray | None = None  # cells beside detected mines no lane reaches (gap rounds)
        self._trimmed: set[int] = set()  # confirmed mines whose keep-outs the open packages' lanes are cut by
        self._early_ids: set[int] = set()  # gap packages made while the plan's last packages were being swept
        self._early_mark: tuple[float, float] | None = None  # (coverage, mission time) of the last such round
        self.report: dict = {}
        snap = store.load()
        if snap.empty:
            reach = self.lanes.reachable_mask() if self.kind == "sweep" else None
            self.cov = CoverageGrid(self.bounds, self.cell, reach if reach is not None else self._free_mask(),
                                    passes=sc.mission.passes)
            if self.kind == "sweep":
                plan = self.lanes.plan(len(sc.robots), packages_per_robot=4)
                self.alloc.add(plan.packages)
                if sc.mission.allocation == "regions":
                    self.alloc.set_regions(balanced_groups(plan.packages, len(sc.robots)),
                                           {r.id: (r.start[0], r.start[1]) for r in sc.robots})
                store.put_meta("regions", self.alloc.regions)
                store.put_meta("region_of_robot", self.alloc.region_of_robot)
                self._save_packages(plan.packages)
                self.report = plan.report
            store.put_meta("scenario", sc.name)
            store.put_meta("kind", self.kind)
        else:
            self._resume(snap)
        self.map_version = -1

    # -- persistence ------------------------------------------------------------------------------------------
    def _free_mask(self):
        free, _, _ = self.lanes.grids()
        return free

    def _save_packages(self, packages: list[WorkPackage]) -> None:
        self.store.put_packages([
            PackageRow(p.package_id, tuple(ln.as_tuple() for ln in p.lanes), self.alloc.state[p.package_id],
                       self.alloc.owner.get(p.package_id)) for p in packages
        ])

    def _resume(self, snap) -> None:
        """A restarted coordinator goes on where it was: packages, tasks, coverage and the map."""
        meta = snap.meta
        self.task_counter = int(meta.get("task_counter", 0))
        self.gap_rounds = int(meta.get("gap_rounds", 0))
        self.futile_rounds = int(meta.get("futile_rounds", 0))
        self.gap_mark = tuple(meta["gap_mark"]) if meta.get("gap_mark") else None
        self._early_ids = {int(k) for k in meta.get("early_gap_ids", [])}
        self.phase = meta.get("phase", "work")
        self.looks = {int(k): v for k, v in meta.get("looks", {}).items()}
        reach = self.lanes.reachable_mask() if self.kind == "sweep" else self._free_mask()
        self._lost_bodies = {k: tuple(v) for k, v in meta.get("lost_bodies", {}).items()}
        for ob in meta.get("obstacles", []):
            self._obstacle_circles.append(tuple(ob))
            self.lanes = self.lanes.with_obstacle(Circle(ob[0], ob[1], ob[2], known=True))
        if meta.get("obstacles"):
            reach = self.lanes.reachable_mask()
        self.cov = CoverageGrid(self.bounds, self.cell, reach, passes=self.scenario.mission.passes)
        if "coverage" in snap.blobs:
            self.cov.load_bytes(snap.blobs["coverage"])
        if "coverage_passes" in snap.blobs:
            self.cov.load_counts(snap.blobs["coverage_passes"])
        if "minemap" in snap.blobs:
            self.map = MineMap.from_bytes(snap.blobs["minemap"], self.bounds, self.cell,
                                          DetectorModel.from_profile(self.profile))
        for det in snap.detections:  # idempotent: those already in the saved map change nothing
            self.map.add_detection(det.robot, det.seq, det.kind, det.x, det.y, det.size_m)
        for p in snap.packages:
            pkg = WorkPackage(p.package_id, tuple(Lane(*ln) for ln in p.lanes))
            self.alloc.packages[p.package_id] = pkg
            # a package in the hands of a robot when we crashed is open again: the robot gets it back when its
            # status shows it, or another robot does
            self.alloc.state[p.package_id] = "open" if p.state == "assigned" else p.state
        for t in snap.tasks:
            if t.state in ("sent", "active") and t.payload is not None and t.robot in self.robots:
                task = Task.decode(t.payload)
                rs = self.robots[t.robot]
                rs.task, rs.acked = task, False
                if t.package_id is not None and self.alloc.state.get(t.package_id) == "open":
                    self.alloc.state[t.package_id] = "assigned"
                    self.alloc.owner[t.package_id] = t.robot
                    self.package_of_task[task.task_id] = t.package_id
            elif t.state == "done" and t.kind in ("navigate", "explore") and t.robot in self.robots:
                self.robots[t.robot].finished = True
                self.robots[t.robot].goals_reached = 1
        self.alloc.regions = [[int(k) for k in g] for g in meta.get("regions", [])]
        self.alloc.region_of_robot = {r: int(g) for r, g in meta.get("region_of_robot", {}).items()}
        self.done = bool(meta.get("done", False))
        self._event("resumed", f"resumed: {len(snap.detections)} detections, {self.alloc.remaining()} packages "
                    f"left, coverage {self.cov.coverage():.3f}", "")

    def checkpoint(self) -> None:
        """Save the coverage grid, the map and the counters (the detections are saved as they come)."""
        with self.store.batch():
            self.store.put_blob("coverage", self.cov.to_bytes())
            if (counts := self.cov.counts_bytes()) is not None:
                self.store.put_blob("coverage_passes", counts)
            self.store.put_blob("minemap", self.map.to_bytes())
            self.store.put_meta("task_counter", self.task_counter)
            self.store.put_meta("gap_rounds", self.gap_rounds)
            self.store.put_meta("futile_rounds", self.futile_rounds)
            self.store.put_meta("gap_mark", list(self.gap_mark) if self.gap_mark else None)
            self.store.put_meta("early_gap_ids", sorted(self._early_ids))
            self.store.put_meta("phase", self.phase)
            self.store.put_meta("looks", {str(k): v for k, v in self.looks.items()})
            self.store.put_meta("done", self.done)
            self.store.put_meta("regions", self.alloc.regions)
            self.store.put_meta("obstacles", [list(c) for c in self._obstacle_circles])
            self.store.put_meta("lost_bodies", {k: list(v) for k, v in self._lost_bodies.items()})

    # -- events -----------------------------------------------------------------------------------------------
    def on_alive(self, robot: str, up: bool) -> None:
        rs = self.robots.get(robot)
        if rs is None:
            log.warning("unknown robot %s: not in the scenario, ignored", robot)
            return
        rs.token = up
        if up and not rs.alive:
            rs.heard_wall = None  # its silence is timed from its next pose, not from one before it went
        self._set_alive(rs, up)

    def _set_alive(self, rs: RobotState, up: bool) -> None:
        robot = rs.robot
        if rs.alive == up:
            return
        rs.alive = up
        rs.lost_at, rs.lost_pending, rs.heard_since = None, not up, None
        if up:
            self._event("robot_joined", f"robot {robot} is alive", robot)
            self._body_back(robot)
            rs.acked = False  # a (re)started agent gets its task again
            self._readopt(rs)
            self._give_work(rs)
        else:
            self._event("robot_lost", f"robot {robot} is gone: its work goes back to the pool", robot)
            back = self.alloc.on_lost(robot)
            for pid in back:
                self.store.set_package(pid, "open", None)
            if rs.task is not None and rs.task.kind == "sweep" and back:
                rs.lost_task = (rs.task, back[0])
            if rs.task is not None and rs.task.kind in ("sweep", "confirm"):
                self.store.set_task_state(rs.task.task_id, "lost", self.stamp_s)
                rs.task = None
            rs.confirm_id = None
            self.cov.forget(robot)
            self._lost_body(rs)
            self._assign_idle()

    def _readopt(self, rs: RobotState) -> None:
        """A robot back after a partition (its token went when the lease expired, it comes back when the link
        heals) has gone on with its task meanwhile: if no other robot has taken its package since, it keeps it,
        with the same task, so nothing is swept twice; the agent takes the re-sent task as a repeat and its
        status says how far it got. If another robot took the package (it had to: a robot that goes silent
        cannot be told from a dead one), the returning robot gets new work instead."""
        lost, rs.lost_task = rs.lost_task, None
        if lost is None:
            return
        task, pid = lost
        # its body, an obstacle while it was gone, may have split its own package: undone if nobody took a part
        dropped = self.alloc.restore(pid)
        if dropped is None:
            return
        for k in dropped:
            self.store.set_package(k, "dropped", None)
        self.alloc.take(rs.robot, pid)
        self.store.set_package(pid, "assigned", rs.robot)
        self.store.set_task_state(task.task_id, "sent", self.stamp_s)
        rs.task, rs.acked, rs.last_sent_s, rs.active_task = task, False, -1e9, None
        self.package_of_task[task.task_id] = pid
        self._event("task_assigned", f"robot {rs.robot} back: goes on with task {task.task_id} (package {pid})",
                    rs.robot)

    def on_status(self, st: Status) -> None:
        rs = self.robots.get(st.robot)
        if rs is None:
            return
        self.stamp_s = max(self.stamp_s, st.stamp_s)
        rs.state = st.state
        rs.outbox = st.outbox
        if rs.task is None or st.task_id != rs.task.task_id:
            return
        rs.acked = True
        if st.task_state in ("done", "failed"):
            task = rs.task
            self.store.set_task_state(task.task_id, st.task_state, st.stamp_s)
            rs.task = None
            if task.kind in ("navigate", "explore"):
                rs.finished = True
                rs.goals_reached = max(rs.goals_reached, st.goals_reached, 1 if st.task_state == "done" else 0)
                self._event("goal_reached" if st.task_state == "done" else "task_failed",
                            f"robot {rs.robot} {st.task_state} task {task.task_id}", rs.robot)
            elif task.kind == "sweep":
                pid = self.package_of_task.pop(task.task_id, None)
                if pid is not None and st.task_state == "failed":
                    # the robot could reach none of its lanes (walled in by keep-outs, say): another robot
                    # sweeps it, never this one again (given back to the same robot at once, a robot boxed in
                    # for good failed it twice and it was counted swept); when every robot alive has failed
                    # it, it is dropped (the gap rounds see what coverage it leaves)
                    self.alloc.refuse(pid, rs.robot)
                    self._event("package_failed", f"robot {rs.robot} could not sweep package {pid}", rs.robot)
                    alive = {r.robot for r in self.robots.values() if r.alive}
                    if alive <= self.alloc.refused.get(pid, set()):
                        self.alloc.state[pid] = "dropped"
                        self.store.set_package(pid, "dropped", None)
                        self._event("package_unreachable", f"package {pid}: no robot could sweep it", rs.robot)
                    else:
                        self.store.set_package(pid, "open", None)
                        # what keep-outs found since it was handed out cut from its lanes do not go round
                        # the fleet (on trial field-6 five robots in turn crossed the field to a corner's
                        # lanes beside a mine found there, 270 s of the mission, every robot idle meanwhile)
                        self._trim_for_mines([pid], self._keepouts())
                        self._assign_idle()  # to a robot without work now, if one has not failed it
                elif pid is not None:
                    self.alloc.state[pid] = "done"
                    self.store.set_package(pid, "done", rs.robot)
                    self._event("package_done", f"robot {rs.robot} swept package {pid}", rs.robot)
            elif task.kind == "confirm":
                rs.confirm_id = None
            if task.kind != "home":
                rs.parked = False
            self._give_work(rs)
        elif st.task_state == "active" and rs.active_task != rs.task.task_id:
            self.store.set_task_state(rs.task.task_id, "active", st.stamp_s)
            rs.active_task = rs.task.task_id

    def on_pose(self, pose: Pose, wall_s: float | None = None) -> None:
        self.on_poses([pose], wall_s)

    def on_poses(self, poses: list[Pose], wall_s: float | None = None) -> None:
        """Poses in the order they came (the service reads them in batches): each robot's state and the mine
        map pose by pose, the ground swept between consecutive poses marked in one pass at the end."""
        segments: list[tuple[float, float, float, float]] = []
        for pose in poses:
            seg = self._on_pose(pose, wall_s)
            if seg is not None:
                segments.append(seg)
        if segments:
            self.cov.mark_segments(np.array(segments), self.profile.detector_radius_m)

    def _on_pose(self, pose: Pose, wall_s: float | None) -> tuple[float, float, float, float] | None:
        rs = self.robots.get(pose.robot)
        if rs is None:
            return None
        self.stamp_s = max(self.stamp_s, pose.stamp_s)
        if wall_s is not None:
            rs.heard_wall = wall_s
            if not rs.alive and rs.heard_since is None:
                rs.heard_since = wall_s
        hx, hy = (float(v) for v in point_h(pose.x, pose.y, pose.phi, self.profile.detector_offset_m))
        v = pose_velocity(*rs.xy, rs.pose_s, pose.x, pose.y, pose.stamp_s) if rs.pose_s is not None else None
        if v is not None:
            rs.v = v
        rs.pose_s = pose.stamp_s
        rs.xy, rs.phi, rs.sigma_m = (pose.x, pose.y), pose.phi, pose.sigma_m
        for other in self.robots.values():
            if other.lost_pending:  # the first report since it went: its grace starts now
                other.lost_pending, other.lost_at = False, self.stamp_s
        seg = self.cov.segment(pose.robot, hx, hy, pose.sweeping)
        if pose.sweeping and not pose.metal and rs.last_h is not None:
            step = math.hypot(hx - rs.last_h[0], hy - rs.last_h[1])
            if 1e-4 < step <= self.cov.max_gap_m:  # a jump between two poses (lost ones) is not a reading
                self.map.add_miss_pass(rs.last_h[0], rs.last_h[1], hx, hy)
        rs.last_h = (hx, hy)
        return seg

    def on_track(self, track: SweptTrack) -> int:
        """Ground a robot swept while this coordinator could not hear it: counted as swept (segments longer
        than the coverage's pose gap are left out, as a jump between two poses is). Returns new cells."""
        if track.robot not in self.robots or not track.segments:
            return 0
        seg = np.asarray(track.segments, dtype=float).reshape(-1, 4)
        seg = seg[np.isfinite(seg).all(axis=1)]
        seg = seg[np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]) <= self.cov.max_gap_m]
        n = self.cov.mark_segments(seg, self.profile.detector_radius_m)
        self._event("track", f"{track.robot}: {len(seg)} segments swept while out of reach, {n} cells new",
                    track.robot)
        return n

    def on_detection(self, det: Detection) -> None:
        """Fuse (once per (robot, seq)), and acknowledge every time so the robot's outbox empties."""
        self.stamp_s = max(self.stamp_s, det.stamp_s)
        if det.robot not in self.robots:
            return
        new = self.store.add_detection(det)
        if new:
            rs = self.robots[det.robot]
            self.map.add_detection(det.robot, det.seq, det.kind, det.x, det.y, det.size_m, heading_rad=rs.phi)
            if det.kind == "metal":
                self._event("detection", f"{det.robot} detected metal at ({det.x:.3f}, {det.y:.3f})", det.robot)
        self.out.acks.append(DetectionAck(robot=det.robot, seq=det.seq))
        if det.kind == "obstacle":
            self._obstacles_changed()

    def _obstacles_changed(self) -> None:
        changed = self.map.pop_changed_obstacles()
        if not changed or self.kind != "sweep":
            return
        for shape in changed:
            self._add_obstacle(shape)
        self._refresh_free()

    def _add_obstacle(self, shape: Circle) -> None:
        """An obstacle found during the sweep: the lanes it cuts split (open packages replaced)."""
        self._obstacle_circles.append((shape.x, shape.y, shape.radius))
        self.lanes = self.lanes.with_obstacle(shape)
        for pid in self.alloc.open_ids():
            pkg = self.alloc.packages[pid]
            new_lanes = self.lanes.split(list(pkg.lanes), shape)
            if tuple(new_lanes) != pkg.lanes:
                self._replace_package(pid, new_lanes)

    def _trim_new_mines(self) -> None:
        """A mine confirmed cuts the open packages' lanes where the body would come within the lanes' clearance
        of its keep-out, as a discovered obstacle does: the agents skip what their keep-outs block, and a
        package left with no lane they can reach would be failed by one robot after another. Only confirmed
        mines (a confirmed candidate stays confirmed): the ground cut off beside a candidate the fleet rejects
        later would be left to the gap rounds, which end at the coverage target, while a lane driven after
        the rejection sweeps it."""
        if self.kind != "sweep" or not self.alloc.open_ids():
            return
        self.map.refresh()  # (only reclusters after new hits)
        new = [c for c in self.map.candidates if c.status == "confirmed" and c.mine_id not in self._trimmed]
        if not new:
            return
        self._trimmed.update(c.mine_id for c in new)
        r = self.profile.keepout_radius_m
        self._trim_for_mines(self.alloc.open_ids(), [Circle(c.x, c.y, r, known=True) for c in new])

    def _trim_for_mines(self, pids: list[int], keepouts: list[Circle]) -> None:
        """Cut these open packages' lanes by the keep-outs (a package with nothing left is dropped)."""
        if not keepouts:
            return
        reach = self.lanes.params.clearance_m + self.profile.keepout_radius_m
        for pid in pids:
            if self.alloc.state.get(pid) != "open":
                continue
            pkg = self.alloc.packages[pid]
            box = package_box(pkg)
            near = [k for k in keepouts if box_gap(box, (k.x, k.y, k.x, k.y)) <= reach + 0.1]
            lanes = list(pkg.lanes)
            for k in near:
                lanes = self.lanes.split(lanes, k)
            if tuple(lanes) == pkg.lanes:
                continue
            nid = self._replace_package(pid, lanes)  # who failed it may reach what is left: no refusal carried
            self._event("package_trimmed", f"package {pid}: lanes cut by a detected mine's keep-out"
                        + (f", now package {nid}" if nid is not None else ", nothing left"), "")

    def _replace_package(self, pid: int, lanes: list[Lane]) -> int | None:
        """An open package's lanes changed (split by an obstacle, cut by a keep-out): the old one is dropped and
        the lanes left, if any, are a new package (its id returned), a gap package if the old one was."""
        nid = self.alloc.next_id()
        new = [WorkPackage(nid, tuple(lanes))] if lanes else []
        self.alloc.replace(pid, new)
        self.store.set_package(pid, "dropped", None)
        self._save_packages(new)
        if pid in self._early_ids and new:
            self._early_ids.add(nid)
        return nid if new else None

    def _lost_body(self, rs: RobotState) -> None:
        """A robot gone mid-sweep stops where its last pose and velocity take it before its watchdog trips: its
        body is an obstacle to the others' lanes, and the ground under it is not counted until it moves again."""
        if self.kind != "sweep" or rs.robot in self._lost_bodies:
            return
        # sized so a lane's centre keeps the agents' distance from a robot
        radius = max(self.profile.body_radius_m, self.profile.robot_plan_gap_m - self.lanes.params.clearance_m)
        x, y = self.profile.coasted(rs.xy[0], rs.xy[1], *rs.v)  # its last command ran on until its watchdog
        body = (float(x), float(y), float(radius))
        self._lost_bodies[rs.robot] = body
        self._add_obstacle(Circle(*body, known=True))
        self._refresh_free()
        self._event("robot_obstacle", f"robot {rs.robot} stands at ({body[0]:.3f}, {body[1]:.3f}): the others "
                    "plan round it and the ground under it is not counted", rs.robot)

    def _body_back(self, robot: str) -> None:
        """A lost robot is back: its old place is free ground again (its split lanes stay split; what is left
        unswept there becomes gap work)."""
        body = self._lost_bodies.pop(robot, None)
        if body is None:
            return
        self._obstacle_circles = [c for c in self._obstacle_circles if tuple(c) != body]
        old = self.lanes
        kept = [o for o in old.obstacles if not (isinstance(o, Circle) and (o.x, o.y, o.radius) == body)]
        self.lanes = LanePlanner(old.bounds, old.cell_m, kept, old.params, old.axis)
        self._refresh_free()

    # -- work -------------------------------------------------------------------------------------------------
    def _new_task(self, rs: RobotState, *, package_id: int | None = None, **kw) -> Task:
        self.task_counter += 1
        task = Task(task_id=f"t{self.task_counter}-{rs.robot}", robot=rs.robot,
                    planner=self.scenario.mission.planner, issued_s=self.stamp_s, **kw)
        rs.task, rs.acked, rs.last_sent_s = task, False, -1e9
        pid = package_id
        if pid is not None:
            self.package_of_task[task.task_id] = pid
        self.store.put_task(task.task_id, rs.robot, task.kind, "sent", package_id=pid, payload=task.encode(),
                            updated_s=self.stamp_s)
        return task

    def _give_work(self, rs: RobotState, *, park: bool = True) -> None:
        if not rs.alive or self.done:
            return
        if rs.task is not None:
            return  # it is still working on (or has not acknowledged) its task: re-sent by tick()
        if self.kind in ("navigate", "explore"):
            spec = self.scenario.robot(rs.robot)
            if not rs.finished and spec.goal is not None:
                self._new_task(rs, kind=self.kind, goal=spec.goal)
                self._event("task_assigned", f"{self.kind} to {spec.goal} for {rs.robot}", rs.robot)
            return
        pid = self.alloc.give_next(rs.robot, rs.xy, avoid=self._others_work(rs.robot, positions=True),
                                   exclude=self._others_work(rs.robot, positions=False), keep_m=self.keep_m,
                                   alive={r.robot for r in self.robots.values() if r.alive},
                                   # gap work (after the first gap round every package left is some)
                                   loose=self.alloc.packages if self.gap_rounds > 0 else self._early_ids)
        if pid is not None:
            pkg = self.alloc.packages[pid]
            self.store.set_package(pid, "assigned", rs.robot)
            self._new_task(rs, package_id=pid, kind="sweep", lanes=tuple(ln.as_tuple() for ln in pkg.lanes))
            self._event("task_assigned", f"package {pid} ({len(pkg.lanes)} lanes) to {rs.robot}", rs.robot)
            return
        self._confirm_work(rs)
        if rs.task is None and park:
            self._send_home(rs)

    def _others_work(self, robot: str, *, positions: bool) -> list[tuple[float, float, float, float]]:
        """Where the other robots work: their packages' boxes and the candidates they confirm, plus (with
        `positions`) where they are, as points."""
        out = []
        for r in self.robots.values():
            if r.robot == robot or not r.alive:
                continue
            if positions:
                out.append((r.xy[0], r.xy[1], r.xy[0], r.xy[1]))
            pid = self.alloc.held_by(r.robot)
            if pid is not None:
                out.append(package_box(self.alloc.packages[pid]))
            if r.task is not None and r.task.kind == "confirm" and r.task.goal is not None:
                gx, gy = r.task.goal
                out.append((gx, gy, gx, gy))
        return out

    @property
    def keep_m(self) -> float:
        """How far apart robots' work is kept: the profile's spacing, less on a field too small for the
        fleet at that spacing (every robot must still get work at the start)."""
        x0, y0, x1, y1 = self.bounds
        across = (y1 - y0) if self.lanes.axis == "x" else (x1 - x0)
        return min(self.profile.package_spacing_m, 0.5 * across / max(1, len(self.robots)))

    def _send_home(self, rs: RobotState) -> None:
        """No work for this robot now: park it out of the way of the work that is left (where it stands, if
        that is far enough from it), so that it blocks no one's lane, lane end or transit."""
        if rs.parked:
            return
        rs.parked = True
        spot = self._parking_spot(rs)
        # a home goal is for point h (as every goal): standing there already is no task (one is done at once,
        # and the next would be sent at once, for ever)
        hx, hy = point_h(rs.xy[0], rs.xy[1], rs.phi, self.profile.detector_offset_m)
        if spot is not None and math.hypot(spot[0] - hx, spot[1] - hy) > 0.05:
            rs.park_goal = spot
            self._new_task(rs, kind="home", goal=spot)

    def _parking_spot(self, rs: RobotState) -> tuple[float, float] | None:
        """The nearest place at least `park_clearance_m` from every piece of work left (open and assigned
        packages, candidates to confirm) and from the other robots and their parking spots; the farthest
        such place when none is that far. Candidates on a 0.1 m lattice with the body clear of known
        obstacles and the border."""
        x0, y0, x1, y1 = self.bounds
        c = self.lanes.params.clearance_m
        xs, ys = np.meshgrid(np.arange(x0 + c, x1 - c + 1e-9, 0.1), np.arange(y0 + c, y1 - c + 1e-9, 0.1))
        px, py = xs.ravel(), ys.ravel()
        ok = self.lanes.clearance(px, py) >= c + 0.01
        px, py = px[ok], py[ok]
        if not len(px):
            return None
        boxes = [package_box(self.alloc.packages[k]) for k, st in self.alloc.state.items()
                 if st in ("open", "assigned")]
        pts = [(m.x, m.y) for m in self.map.needs_look()]
        for r in self.robots.values():
            if r.robot != rs.robot and r.alive:
                pts.append(r.xy)
                if r.park_goal is not None and r.parked:
                    pts.append(r.park_goal)
        # the robot's own place last: one distance computation for the candidates and for staying put
        px, py = np.append(px, rs.xy[0]), np.append(py, rs.xy[1])
        d = np.full(len(px), np.inf)
        for bx0, by0, bx1, by1 in boxes:
            dx = np.maximum(np.maximum(bx0 - px, px - bx1), 0.0)
            dy = np.maximum(np.maximum(by0 - py, py - by1), 0.0)
            d = np.minimum(d, np.hypot(dx, dy))
        for qx, qy in pts:
            d = np.minimum(d, np.hypot(px - qx, py - qy))
        mine, d, px, py = d[-1], d[:-1], px[:-1], py[:-1]
        here = np.hypot(px - rs.xy[0], py - rs.xy[1])
        keep = max(2 * self.keep_m, self.profile.park_clearance_m)  # idle robots stand well clear
        far = d >= keep
        i = int(np.argmin(np.where(far, here, np.inf))) if far.any() else int(np.argmax(d))
        # standing where it is will do if that is as far from the work as the spot found
        if mine >= min(keep, float(d[i])):
            return None
        return (float(px[i]), float(py[i]))

    def _assign_idle(self) -> None:
        for rs in self.robots.values():
            if not rs.alive:
                continue
            if rs.task is None:
                rs.parked = False if self._work_open() else rs.parked
                self._give_work(rs)
            elif rs.task.kind == "home" and self._work_open():
                # called back from parking if work came up that it may take; else it goes on parking (a new
                # parking task every tick would restart its transit for ever)
                saved, acked, sent = rs.task, rs.acked, rs.last_sent_s
                rs.task = None
                self._give_work(rs, park=False)
                if rs.task is None:
                    rs.task, rs.acked, rs.last_sent_s = saved, acked, sent

    def _work_open(self) -> bool:
        return bool(self.alloc.open_ids())

    def _confirm_work(self, rs: RobotState) -> None:
        """A second look at a candidate, preferably by a robot that has not looked at it yet."""
        busy = {r.confirm_id for r in self.robots.values() if r.confirm_id is not None}
        best = None
        others = self._others_work(rs.robot, positions=False)
        for c in self.map.needs_look():
            if c.mine_id in busy or self.looks.get(c.mine_id, 0) >= MAX_LOOKS_PER_CANDIDATE:
                continue
            if any(box_gap((c.x, c.y, c.x, c.y), b) < self.keep_m for b in others):
                continue  # beside another robot's work: later, or by that robot
            looked = {r for r, _ in c.looks}
            score = (rs.robot in looked, math.hypot(c.x - rs.xy[0], c.y - rs.xy[1]))
            if best is None or score < best[0]:
                best = (score, c)
        if best is None:
            return
        c = best[1]
        self.looks[c.mine_id] = self.looks.get(c.mine_id, 0) + 1
        # the half pass stops short by how far the mine may lie nearer: a single pass places it only to within
        # the footprint radius across its heading, and the two robots' odometries (the finder's and this
        # one's: the largest in the fleet stands for the finder's) may disagree by twice their sigmas. If
        # the footprint would then stop short of the candidate, the look could see nothing there: not taken,
        # and the candidate stays reported (its finder's own passes are the look that counts, agent.py)
        fleet_sigma = max((r.sigma_m for r in self.robots.values()), default=0.0)
        u = self.profile.detector_radius_m + 2.0 * (rs.sigma_m + fleet_sigma)
        reach = self.lanes.params.detector_radius_m + look_overshoot_m(self.lanes.params, u)
        if reach < 0.005:
            self._event("look_skipped", f"candidate {c.mine_id}: a look by {rs.robot} would stop its footprint "
                        f"short of it (pose uncertainty {u - self.profile.detector_radius_m:.3f} m): not taken",
                        rs.robot)
            return
        # across the first look's heading, from whichever side the body can approach
        h0 = next((h for _, h in c.looks if h is not None), 0.0)
        lane = None
        for dh in (math.pi / 2, -math.pi / 2, math.pi, 0.0):
            lane = confirm_lane(self.lanes, c.x, c.y, h0 + dh, uncertainty_m=u)
            if lane is not None:
                break
        if lane is None:
            return
        rs.confirm_id = c.mine_id
        self._new_task(rs, kind="confirm", goal=(c.x, c.y), lanes=(lane.as_tuple(),))
        self._event("task_assigned", f"confirm candidate {c.mine_id} at ({c.x:.3f}, {c.y:.3f}) by {rs.robot}",
                    rs.robot)

    def _keepouts(self) -> list[Circle]:
        """The agents' keep-out discs round the mines the fleet has detected (not the rejected ones)."""
        r = self.profile.keepout_radius_m
        return [Circle(c.x, c.y, r, known=True) for c in self.map.candidates if c.status != "rejected"]

    def _refresh_free(self, *, mines: bool = False) -> None:
        """The cells coverage counts: what a lane can reach, less the ground beside a detected mine that no
        lane along either axis reaches with the body clear of its keep-out. That part is recomputed only with
        `mines` (each gap round: it costs several times the rest, 240 ms on a 2.8 x 2 m field with 60
        obstacles and 24 mines) and kept for the obstacle updates in between."""
        if self.kind != "sweep":
            return
        base = self.lanes.reachable_mask()
        if mines:
            self._beside_mines = base & ~self.lanes.reachable_with(self._keepouts())
        if self._beside_mines is not None:
            base = base & ~self._beside_mines
        self.cov.set_free(base)

    def _gap_work(self, wall_s: float) -> bool | None:
        """Coverage gaps become packages; True if some were made, None if the next round must wait.

        A round that swept nothing (a robot walled in by keep-outs and a lost robot's last place reports every
        lane unreachable in a second) does not count toward GAP_ROUNDS: the next one waits GAP_RETRY_S of
        mission time, for the world to change, at most MAX_FUTILE_ROUNDS times."""
        mark = self.gap_mark
        waited = (mark is not None and self.stamp_s - mark[1] >= self.GAP_RETRY_S
                  and wall_s - self._gap_wall >= self.GAP_RETRY_WALL_S)
        if (mark is not None and not waited and self.futile_rounds < self.MAX_FUTILE_ROUNDS
                and self.cov.done() - mark[0] < self.GAP_PROGRESS):
            return None  # waiting to try again (before the costly refresh: this is asked every tick)
        self._refresh_free(mines=True)
        cov = self.cov.done()
        if cov >= self.scenario.mission.coverage_target:
            return False
        if mark is not None and cov - mark[0] < self.GAP_PROGRESS:
            if self.futile_rounds >= self.MAX_FUTILE_ROUNDS:
                return False
            self.futile_rounds += 1
            self.gap_rounds -= 1
            self._event("gaps_futile", f"coverage {cov:.3f}: the last gap round swept nothing; trying again "
                        f"({self.futile_rounds} of {self.MAX_FUTILE_ROUNDS})", "")
        if self.gap_rounds >= self.GAP_ROUNDS:
            return False
        self.gap_rounds += 1
        self.gap_mark, self._gap_wall = (cov, self.stamp_s), wall_s
        pkgs, left = self.lanes.gap_packages(self.cov.gaps_to_mask(2), first_id=self.alloc.next_id(),
                                             parts=sum(1 for r in self.robots.values() if r.alive),
                                             keepouts=self._keepouts())
        if not pkgs:
            return False
        self.alloc.add(pkgs)
        self._save_packages(pkgs)
        self._event("gaps", f"{self.cov.describe()}: {len(pkgs)} gap packages", "")
        return True

    def _early_gap_work(self) -> bool:
        """No package is open, some robots still sweep theirs and another has nothing to do: the coverage gaps
        away from the work still held become gap packages now, for the robots without work, instead of once
        the last package is done (trial field-6: from 390 s to 465 s of its mission three to four of six
        robots stood parked while the last packages were swept). The ground within the keep distance and
        a swath of a package held is left out (it is being swept); such a round does not count toward
        GAP_ROUNDS, and the next comes only when coverage has grown by GAP_PROGRESS or after GAP_RETRY_S.
        True if packages were made."""
        if self.gap_rounds > 0 or self._waiting_for_lost():
            return False
        idle = [r for r in self.robots.values() if r.alive and (r.task is None or r.task.kind == "home")]
        if not idle:
            return False
        cov = self.cov.done()
        mark = self._early_mark
        if mark is not None and cov - mark[0] < self.GAP_PROGRESS and self.stamp_s - mark[1] < self.GAP_RETRY_S:
            return False
        self._early_mark = (cov, self.stamp_s)
        self._refresh_free(mines=True)
        if self.cov.done() >= self.scenario.mission.coverage_target:
            return False
        gaps = self.cov.gaps_to_mask(2)
        c = self.cov
        xc = c.origin[0] + (np.arange(c.cols) + 0.5) * c.cell_m
        yc = c.origin[1] + (np.arange(c.rows) + 0.5) * c.cell_m
        margin = self.lanes.params.band_m + self.keep_m
        held = [k for k, st in self.alloc.state.items() if st == "assigned"]
        for k in held:
            bx0, by0, bx1, by1 = package_box(self.alloc.packages[k])
            rows = (yc >= by0 - margin) & (yc <= by1 + margin)
            cols = (xc >= bx0 - margin) & (xc <= bx1 + margin)
            gaps[np.ix_(rows, cols)] = False
        if not gaps.any():
            return False
        pkgs, _ = self.lanes.gap_packages(gaps, first_id=self.alloc.next_id(), parts=len(idle),
                                          keepouts=self._keepouts())
        if not pkgs:
            return False
        self.alloc.add(pkgs)
        self._save_packages(pkgs)
        self._early_ids.update(p.package_id for p in pkgs)
        self._event("gaps_early", f"{self.cov.describe()}: {len(pkgs)} gap packages away from the {len(held)} "
                    "packages still being swept", "")
        return True

    def _gaps_at_target(self) -> None:
        """Gap work is there to bring coverage up to the mission's target: once it is there, what is left of
        it (open gap packages, and the gap tasks robots are on) is dropped, and those robots park, so the
        mission ends. (On trial field-3 coverage passed 0.99 at 717 s and the gap packages of the same round,
        handed out at 765 and 861 s with coverage at 0.995, kept one robot sweeping to 940 s.) Gap rounds
        begin only when every package of the plan is done, so after the first one every package left is a gap
        package or a piece of one; before it, only the gap packages of the rounds made while the plan's last
        packages were swept (`_early_gap_work`) are dropped, not the plan's packages."""
        if (self.kind != "sweep" or not self.alloc.remaining()
                or self.cov.done() < self.scenario.mission.coverage_target):
            return
        if self.gap_rounds == 0 and not self._early_ids:
            return
        left = [k for k, st in self.alloc.state.items() if st in ("open", "assigned")
                and (self.gap_rounds > 0 or k in self._early_ids)]
        if not left:
            return
        for k in left:
            self.alloc.state[k] = "dropped"
            self.alloc.owner.pop(k, None)
            self.store.set_package(k, "dropped", None)
        self._event("gaps_done", f"{self.cov.describe()} reached the target: the {len(left)} gap "
                    "packages left are not needed", "")
        gone = set(left)
        for rs in self.robots.values():
            if (rs.task is not None and rs.task.kind == "sweep"
                    and (self.gap_rounds > 0 or self.package_of_task.get(rs.task.task_id) in gone)):
                self.store.set_task_state(rs.task.task_id, "dropped", self.stamp_s)
                self.package_of_task.pop(rs.task.task_id, None)
                rs.task, rs.parked = None, False
                self._give_work(rs)  # a look left to take, or parking

    # -- the periodic tick ------------------------------------------------------------------------------------
    def _heartbeats(self, wall_s: float) -> None:
        """Poses are the robots' heartbeat, besides their tokens: across the netns hosts (a mesh of four routers,
        zenoh 1.10.2) a partition healed without a robot's token coming back while its poses did, and a
        partition went by without the tokens going while no pose came. A robot heard for HEARD_ALIVE_S while
        counted lost is alive again; a robot alive whose poses stop for SILENT_S is lost, token or not."""
        for rs in self.robots.values():
            if rs.heard_wall is None:
                continue
            recent = wall_s - rs.heard_wall < self.SILENT_S
            if (not rs.alive and recent and rs.heard_since is not None
                    and rs.heard_wall - rs.heard_since >= self.HEARD_ALIVE_S):
                how = "with" if rs.token else "without"
                self._event("robot_heard", f"robot {rs.robot} heard for {self.HEARD_ALIVE_S:.0f} s, {how} its "
                            "liveliness token: alive by its poses", rs.robot)
                self._set_alive(rs, True)
            elif rs.alive and not recent:
                self._event("robot_silent", f"robot {rs.robot}: no pose for {self.SILENT_S:.0f} s"
                            + ("" if rs.token else " (and no token)"), rs.robot)
                self._set_alive(rs, False)
            elif not rs.alive and not recent:
                rs.heard_since = None  # a stray late pose: not a robot back

    def tick(self, wall_s: float) -> list[Task]:
        """Re-send unacknowledged tasks, hand out work, check the end; returns tasks to (re)send now."""
        self._heartbeats(wall_s)
        resend = []
        for rs in self.robots.values():
            if rs.alive and rs.task is not None and not rs.acked and wall_s - rs.last_sent_s > self.RESEND_S:
                rs.last_sent_s = wall_s
                resend.append(rs.task)
        if self.done:
            return resend
        self._trim_new_mines()
        self._assign_idle()
        self._gaps_at_target()
        working = [r for r in self.robots.values() if r.task is not None and r.task.kind != "home"]
        if self.kind == "sweep" and working and not self.alloc.open_ids() and self._early_gap_work():
            self._assign_idle()
        if self.kind == "sweep" and self.alloc.remaining() == 0 and not working:
            gaps = None if self._waiting_for_lost() else self._gap_work(wall_s)
            if gaps is None:
                pass
            elif gaps:
                self._assign_idle()
            elif not any(r.task is not None and r.task.kind != "home" for r in self.robots.values()):
                open_c = [c for c in self.map.needs_look()
                          if self.looks.get(c.mine_id, 0) < MAX_LOOKS_PER_CANDIDATE]
                if (not open_c or not any(r.alive for r in self.robots.values())) and not self._outboxes_pending(wall_s):
                    self._finish()
        elif self.kind != "sweep" and all(r.finished for r in self.robots.values()):
            self._finish()
        return resend

    def _outboxes_pending(self, wall_s: float) -> bool:
        """A robot's last status says detections are still in its outbox (sent, not yet acknowledged: lost on
        a lossy link, they are re-sent): the mission waits for them, up to OUTBOX_WAIT_S of wall time, so it does
        not end with them unfused."""
        pending = {r.robot: r.outbox for r in self.robots.values() if r.alive and r.outbox > 0}
        if not pending:
            self._pending_since = None
            return False
        if self._pending_since is None:
            self._pending_since = wall_s
            self._event("outbox_wait", f"waiting for detections still in outboxes: {pending}", "")
        if wall_s - self._pending_since < self.OUTBOX_WAIT_S:
            return True
        self._event("outbox_given_up", f"finishing with detections never received: {pending}", "")
        return False

    def _waiting_for_lost(self) -> bool:
        """The packages are done, but a robot went recently (within LOST_GRACE_S of mission time) or none is
        left: the gaps wait. A partitioned robot sweeps on and hands its track over when it is back, and it may
        have been walling another in (its last place is an obstacle to the others' plans); gap rounds spent
        meanwhile would be wasted, and a mission ended then would end with its detections still in the
        robots' outboxes. A robot that stays away longer is counted out, and the others sweep the gaps."""
        lost = [r for r in self.robots.values() if not r.alive and (r.lost_pending or r.lost_at is not None)]
        if not lost:
            return False
        if not any(r.alive for r in self.robots.values()):
            return True
        return any(r.lost_pending or self.stamp_s - r.lost_at < self.LOST_GRACE_S for r in lost)

    def _finish(self) -> None:
        self.done = True
        self._event("mission_done", f"mission done: coverage {self.cov.coverage():.3f}, "
                    f"{sum(1 for c in self.map.candidates if c.status == 'confirmed')} confirmed mines", "")
        self.checkpoint()

    # -- reports ----------------------------------------------------------------------------------------------
    def map_update(self) -> MapUpdate:
        return MapUpdate(stamp_s=self.stamp_s, coverage=float(min(1.0, self.cov.coverage())),
                         mines=tuple(self.map.mine_records()), obstacles=tuple(self.map.obstacle_records()))

    def snapshot(self) -> MapSnapshot:
        rows, cols = self.cov.rows, self.cov.cols
        return MapSnapshot(stamp_s=self.stamp_s, origin=(self.bounds[0], self.bounds[1]), cell_m=self.cell,
                           rows=int(rows), cols=int(cols), coverage_grid=self.cov.to_bytes(),
                           probability_grid=self.map.probability_bytes(),
                           coverage=float(min(1.0, self.cov.coverage())), mines=tuple(self.map.mine_records()),
                           obstacles=tuple(self.map.obstacle_records()))

    def state(self) -> MissionState:
        return MissionState(
            stamp_s=self.stamp_s, scenario=self.scenario.name, kind=self.kind, done=self.done,
            robots=tuple(sorted(r for r, v in self.robots.items() if v.alive)),
            goals_reached=sum(v.goals_reached for v in self.robots.values()),
            coverage=float(min(1.0, self.cov.coverage())),
            tasks_open=self.alloc.remaining() + sum(1 for v in self.robots.values() if v.task is not None),
            detections=self.store.detection_count(),
        )

    def _event(self, kind: str, text: str, robot: str) -> None:
        log.info("%s", text)
        self.out.events.append(Event(stamp_s=self.stamp_s, source="coordinator", kind=kind, text=text[:4000],
                                     robot=robot))

    def drain(self) -> Outbox:
        out, self.out = self.out, Outbox()
        return out

