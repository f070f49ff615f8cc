"""Rerun logging of the swarm's messages: one small handler per message type, batched, time from the message.

`SwarmLogger` knows nothing of the bus: the service feeds it decoded messages (from one thread) and calls
`flush()`; the bench feeds it directly. High-rate messages (Pose, Trace, SimTruth: one per robot per tick) are
buffered and sent as columns (`send_columns`, one call per entity per flush, many ticks at once); the rest is
logged as it comes. Every row carries the message's own time: the `tick` timeline (the message's tick, or its
stamp divided by the control period) and the `sim_time` timeline (its stamp_s). The viewer's clock is never used.

Entity tree (field coordinates, metres; `field` is flipped in y for the 2D view, see blueprint.py):
    field/bounds, field/obstacles/known                                static scene (2D)
    field/map/{coverage,probability}                                   the coordinator's grids as images
    field/map/{mines,obstacles}                                        fused mines (coloured by status), obstacles
    field/truth/{mines,obstacles,robots}                               simulation ground truth (toggle-able)
    field/robots/ID (Transform3D per tick) + /body /heading /detector  the robot in its own frame (static)
    field/3d/{ground,obstacles_known,mines,obstacles}                  3D only (the 2D view leaves out every */3d)
    field/truth/3d/{mines,obstacles}, field/robots/ID/3d/{body,heading,detector}
    field/trails/ID, field/swaths/ID                                   travelled path of the axle, swept swath of h
    field/paths/ID, field/lanes/ID, field/detections                   plans, lane assignments, raw detections
    plots/ID/{linear_speed,angular_speed,gain,h_error,wheel_speed}     the thesis's plots per robot
    plots/fleet/{coverage,mines,safety}                                 fleet-level series
    events (TextLog), mission (TextDocument)
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import rerun as rr

from services.viewer import scene
from shared.kinematics import RobotProfile
from shared.messages import (
    Detection,
    Event,
    MapSnapshot,
    MapUpdate,
    Message,
    MissionState,
    PathMsg,
    Pose,
    SimTruth,
    SimWorld,
    Status,
    Task,
    Trace,
)
from shared.scenario import Scenario

log = logging.getLogger("swarm.viewer")

TICK = "tick"
SIM_TIME = "sim_time"
DRAW_BODY_HEIGHT_M = 0.05  # drawn height of a robot in 3D: the profile has no height
DRAW_OBSTACLE_HEIGHT_M = 0.08  # drawn height of obstacles in 3D (the field is a plane)
OUTLINE_TOLERANCE_M = 0.002  # curves drawn within 2 mm
LINE_RADIUS_M = 0.003  # thin lines: field bounds, obstacle outlines, trails
PATH_RADIUS_M = 0.002
MINE_RADIUS_M = 0.015
TRUTH_MINE_RADIUS_M = 0.01
DETECTION_RADIUS_M = 0.006
TRUTH_ROBOT_RADIUS_M = 0.008
FIELD_COLOUR = (200, 200, 200, 255)
KNOWN_OBSTACLE_COLOUR = (170, 170, 170, 255)
DISCOVERED_OBSTACLE_COLOUR = (90, 160, 255, 255)
TRUTH_COLOUR = (120, 255, 120, 200)
GROUND_COLOUR = (60, 50, 40, 255)
COVERAGE_DRAW_ORDER = -20.0
PROBABILITY_DRAW_ORDER = -10.0
LANE_ALPHA = 150
SWATH_ALPHA = 90

PLOTS: dict[str, tuple[str, ...]] = {
    "linear_speed": ("u commanded (m/s)", "u measured (m/s)"),
    "angular_speed": ("w commanded (rad/s)", "w measured (rad/s)"),
    "gain": ("adaptive gain k",),
    "h_error": ("error of h, x (m)", "error of h, y (m)"),
    "wheel_speed": ("left wheel (rad/s)", "right wheel (rad/s)"),
}
FLEET_PLOTS: dict[str, tuple[str, ...]] = {
    "coverage": ("coverage (share of the free field)",),
    "mines": ("candidate mines", "confirmed mines"),
    "safety": ("collisions", "mines run over"),
}
SERIES_SECOND_COLOUR = (110, 110, 110)  # the measured (or second) series, beside the robot colour


@dataclass
class _RobotDraw:
    """What the viewer knows of one robot: its colour, profile and the rows waiting to be sent."""

    index: int
    colour: tuple[int, int, int]
    profile: RobotProfile
    ticks: list[int] = field(default_factory=list)
    stamps: list[float] = field(default_factory=list)
    poses: list[tuple[float, float, float, bool]] = field(default_factory=list)  # x, y, phi, sweeping
    last_pose: tuple[float, float, float, bool] | None = None
    trace_ticks: list[int] = field(default_factory=list)
    trace_stamps: list[float] = field(default_factory=list)
    traces: list[tuple[float, ...]] = field(default_factory=list)
    status: tuple[str, str, str] | None = None


def _rgba(rgb: tuple[int, int, int], alpha: int) -> tuple[int, int, int, int]:
    return (rgb[0], rgb[1], rgb[2], alpha)


class SwarmLogger:
    """Turns swarm messages into Rerun entities on one RecordingStream. Not thread-safe: feed from one thread."""

    def __init__(
        self,
        rec: rr.RecordingStream,
        scenario: Scenario | None = None,
        *,
        max_batch_rows: int = 2048,
        on_new_robot: Callable[[str], None] | None = None,
    ):
        self.rec = rec
        self.scenario = scenario
        self.max_batch_rows = max_batch_rows
        self.on_new_robot = on_new_robot
        self.robots: dict[str, _RobotDraw] = {}
        default = scenario.profile(scenario.robots[0]) if scenario and scenario.robots else RobotProfile()
        self.period_s = default.control_period_s
        self._default_profile = default
        self._lut = scene.colormap_lut()
        self._grid_frame: tuple[float, float, float] | None = None
        self._truth_ticks: list[int] = []
        self._truth_stamps: list[float] = []
        self._truth_rows: list[SimTruth] = []
        self._pending = 0
        self.handled: dict[str, int] = {}
        self._handlers: dict[type, Callable[[Message], None]] = {
            Pose: self.on_pose,  # type: ignore[dict-item]  # each handler takes its own message type
            Trace: self.on_trace,  # type: ignore[dict-item]
            Status: self.on_status,  # type: ignore[dict-item]
            Detection: self.on_detection,  # type: ignore[dict-item]
            PathMsg: self.on_path,  # type: ignore[dict-item]
            Task: self.on_task,  # type: ignore[dict-item]
            MapUpdate: self.on_map_update,  # type: ignore[dict-item]
            MapSnapshot: self.on_map_snapshot,  # type: ignore[dict-item]
            Event: self.on_event,  # type: ignore[dict-item]
            MissionState: self.on_mission_state,  # type: ignore[dict-item]
            SimTruth: self.on_sim_truth,  # type: ignore[dict-item]
            SimWorld: self.on_sim_world,  # type: ignore[dict-item]
        }
        rec.set_log_time_enabled(False)  # no wall-clock timeline: time comes from the messages
        rec.set_log_tick_enabled(False)
        self._log_frame()
        if scenario is not None:
            self.log_scenario(scenario)
            for spec in scenario.robots:
                self._robot(spec.id)

    # -- dispatch -------------------------------------------------------------------------------------------
    def handle(self, msg: Message) -> None:
        """Log one message (buffered for the per-tick ones: call `flush()` when the input is drained)."""
        handler = self._handlers.get(type(msg))
        if handler is None:
            return
        handler(msg)
        name = type(msg).__name__
        self.handled[name] = self.handled.get(name, 0) + 1
        if self._pending >= self.max_batch_rows:
            self.flush()

    @property
    def pending_rows(self) -> int:
        return self._pending

    def robot_ids(self) -> list[str]:
        return list(self.robots)

    # -- time -----------------------------------------------------------------------------------------------
    def _at(self, stamp_s: float, tick: int | None = None) -> None:
        self.rec.set_time(
            TICK, sequence=tick if tick is not None else scene.derived_tick(stamp_s, self.period_s)
        )
        self.rec.set_time(SIM_TIME, duration=stamp_s)

    @staticmethod
    def _indexes(ticks: list[int], stamps: list[float]) -> list[rr.TimeColumn]:
        return [
            rr.TimeColumn(TICK, sequence=np.asarray(ticks, dtype=np.int64)),
            rr.TimeColumn(SIM_TIME, duration=np.asarray(stamps, dtype=np.float64)),
        ]

    # -- static scene ---------------------------------------------------------------------------------------
    def _log_frame(self) -> None:
        rec = self.rec
        # y up on screen in the 2D view (origin "/"); the 3D view's origin is `field` itself, so no mirror there
        rec.log(
            "field", rr.Transform3D(scale=[1.0, -1.0, 1.0]), rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True
        )
        rec.log(
            "field/truth/robots",
            rr.Points2D.from_fields(radii=TRUTH_ROBOT_RADIUS_M, colors=[TRUTH_COLOUR]),
            static=True,
        )
        for name, labels in FLEET_PLOTS.items():
            colours = (
                [(80, 200, 120), (230, 30, 30)][: len(labels)]
                if name != "safety"
                else [(255, 160, 0), (230, 30, 30)]
            )
            rec.log(f"plots/fleet/{name}", rr.SeriesLines(names=list(labels), colors=colours), static=True)

    def log_scenario(self, scenario: Scenario) -> None:
        """The field and its known obstacles (static)."""
        rec = self.rec
        x0, y0, x1, y1 = scenario.field.bounds
        rec.log(
            "field/bounds",
            rr.LineStrips2D(
                [scene.rectangle_strip(x0, y0, x1, y1)], radii=LINE_RADIUS_M, colors=[FIELD_COLOUR]
            ),
            static=True,
        )
        rec.log(
            "field/3d/ground",
            rr.Boxes3D(
                centers=[[(x0 + x1) / 2, (y0 + y1) / 2, -0.001]],
                half_sizes=[[(x1 - x0) / 2, (y1 - y0) / 2, 0.001]],
                colors=[GROUND_COLOUR],
                fill_mode="solid",
            ),
            static=True,
        )
        outlines = scene.shape_outlines(scenario.known_obstacles, OUTLINE_TOLERANCE_M)
        rec.log(
            "field/obstacles/known",
            rr.LineStrips2D(outlines, radii=LINE_RADIUS_M, colors=[KNOWN_OBSTACLE_COLOUR]),
            static=True,
        )
        prisms = [s for o in outlines for s in scene.prism_strips(o, DRAW_OBSTACLE_HEIGHT_M)]
        rec.log(
            "field/3d/obstacles_known",
            rr.LineStrips3D(prisms, radii=LINE_RADIUS_M / 2, colors=[KNOWN_OBSTACLE_COLOUR]),
            static=True,
        )

    def _robot(self, robot_id: str) -> _RobotDraw:
        r = self.robots.get(robot_id)
        if r is not None:
            return r
        index = len(self.robots)
        if self.scenario is not None:
            ids = [s.id for s in self.scenario.robots]
            if robot_id in ids:
                index = ids.index(robot_id)
        profile = self._default_profile
        if self.scenario is not None and any(s.id == robot_id for s in self.scenario.robots):
            profile = self.scenario.profile(robot_id)
        r = _RobotDraw(index=index, colour=scene.robot_colour(index), profile=profile)
        self.robots[robot_id] = r
        self._log_robot_body(robot_id, r)
        if self.on_new_robot is not None:
            self.on_new_robot(robot_id)
        return r

    def _log_robot_body(self, robot_id: str, r: _RobotDraw) -> None:
        """The robot's shape in its own frame (static): the parent's Transform3D moves it every tick."""
        rec, p, c = self.rec, r.profile, r.colour
        base = f"field/robots/{robot_id}"
        body = p.body_radius_m
        a = p.detector_offset_m
        rec.log(
            f"{base}/body",
            rr.Boxes2D(
                half_sizes=[[body, body]],
                colors=[c],
                radii=LINE_RADIUS_M,
                labels=[robot_id],
                show_labels=True,
            ),
            static=True,
        )
        rec.log(
            f"{base}/heading", rr.Arrows2D(vectors=[[a, 0.0]], colors=[c], radii=LINE_RADIUS_M), static=True
        )
        rec.log(
            f"{base}/detector",
            rr.Points2D([[a, 0.0]], radii=p.detector_radius_m, colors=[_rgba(c, 160)]),
            static=True,
        )
        rec.log(
            f"{base}/3d/body",
            rr.Boxes3D(
                centers=[[0.0, 0.0, DRAW_BODY_HEIGHT_M / 2]],
                half_sizes=[[body, body, DRAW_BODY_HEIGHT_M / 2]],
                colors=[c],
                fill_mode="solid",
                labels=[robot_id],
            ),
            static=True,
        )
        rec.log(
            f"{base}/3d/heading",
            rr.Arrows3D(
                origins=[[0.0, 0.0, DRAW_BODY_HEIGHT_M]],
                vectors=[[a, 0.0, 0.0]],
                colors=[c],
                radii=LINE_RADIUS_M,
            ),
            static=True,
        )
        rec.log(
            f"{base}/3d/detector",
            rr.Cylinders3D(
                lengths=[0.004],
                radii=[p.detector_radius_m],
                centers=[[a, 0.0, 0.002]],
                colors=[_rgba(c, 200)],
            ),
            static=True,
        )
        rec.log(
            f"field/trails/{robot_id}",
            rr.LineStrips2D.from_fields(radii=LINE_RADIUS_M / 2, colors=[c]),
            static=True,
        )
        rec.log(
            f"field/swaths/{robot_id}",
            rr.LineStrips2D.from_fields(
                radii=p.detector_radius_m, colors=[_rgba(c, SWATH_ALPHA)], draw_order=-5.0
            ),
            static=True,
        )
        for name, labels in PLOTS.items():
            colours = [c, SERIES_SECOND_COLOUR][: len(labels)]
            rec.log(
                f"plots/{robot_id}/{name}", rr.SeriesLines(names=list(labels), colors=colours), static=True
            )

    # -- per-tick handlers (buffered) -----------------------------------------------------------------------
    def on_pose(self, msg: Pose) -> None:
        r = self._robot(msg.robot)
        r.ticks.append(msg.tick)
        r.stamps.append(msg.stamp_s)
        r.poses.append((msg.x, msg.y, msg.phi, msg.sweeping))
        self._pending += 1

    def on_trace(self, msg: Trace) -> None:
        r = self._robot(msg.robot)
        r.trace_ticks.append(msg.tick)
        r.trace_stamps.append(msg.stamp_s)
        r.traces.append(
            (
                msg.u_cmd,
                msg.u_meas,
                msg.w_cmd,
                msg.w_meas,
                msg.gain,
                msg.ex_m,
                msg.ey_m,
                msg.wheel_l_radps,
                msg.wheel_r_radps,
            )
        )
        self._pending += 1

    def on_sim_truth(self, msg: SimTruth) -> None:
        self._truth_ticks.append(msg.tick)
        self._truth_stamps.append(msg.stamp_s)
        self._truth_rows.append(msg)
        self._pending += 1

    def flush(self) -> None:
        """Send every buffered row as columns: one call per entity, however many ticks are waiting."""
        for robot_id, r in self.robots.items():
            if r.poses:
                self._flush_poses(robot_id, r)
            if r.traces:
                self._flush_traces(robot_id, r)
        if self._truth_rows:
            self._flush_truth()
        self._pending = 0

    def _flush_poses(self, robot_id: str, r: _RobotDraw) -> None:
        rec = self.rec
        poses = np.asarray([p[:3] for p in r.poses], dtype=np.float64)
        sweeping = np.asarray([p[3] for p in r.poses], dtype=bool)
        n = len(poses)
        indexes = self._indexes(r.ticks, r.stamps)
        translation = np.column_stack([poses[:, 0], poses[:, 1], np.zeros(n)])
        rec.send_columns(
            f"field/robots/{robot_id}",
            indexes=indexes,
            columns=rr.Transform3D.columns(
                translation=translation, quaternion=scene.quaternion_z(poses[:, 2])
            ),
        )
        prev = r.last_pose if r.last_pose is not None else (*poses[0], bool(sweeping[0]))
        prev_xy = np.vstack([[prev[0], prev[1]], poses[:-1, :2]])
        segments = np.stack([prev_xy, poses[:, :2]], axis=1)  # (n, 2 points, xy)
        rec.send_columns(
            f"field/trails/{robot_id}", indexes=indexes, columns=rr.LineStrips2D.columns(strips=segments)
        )
        a = r.profile.detector_offset_m
        h = poses[:, :2] + a * np.column_stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])])
        prev_h = np.array([prev[0] + a * np.cos(prev[2]), prev[1] + a * np.sin(prev[2])])
        prev_hs = np.vstack([prev_h, h[:-1]])
        prev_sweep = np.concatenate([[prev[3]], sweeping[:-1]])
        both = sweeping & prev_sweep
        if both.any():
            idx = np.flatnonzero(both)
            swath = np.stack([prev_hs[idx], h[idx]], axis=1)
            rec.send_columns(
                f"field/swaths/{robot_id}",
                indexes=self._indexes([r.ticks[i] for i in idx], [r.stamps[i] for i in idx]),
                columns=rr.LineStrips2D.columns(strips=swath),
            )
        r.last_pose = r.poses[-1]
        r.ticks, r.stamps, r.poses = [], [], []

    def _flush_traces(self, robot_id: str, r: _RobotDraw) -> None:
        t = np.asarray(r.traces, dtype=np.float64)
        indexes = self._indexes(r.trace_ticks, r.trace_stamps)
        columns = {
            "linear_speed": t[:, 0:2],
            "angular_speed": t[:, 2:4],
            "gain": t[:, 4:5],
            "h_error": t[:, 5:7],
            "wheel_speed": t[:, 7:9],
        }
        for name, values in columns.items():
            self.rec.send_columns(
                f"plots/{robot_id}/{name}", indexes=indexes, columns=rr.Scalars.columns(scalars=values)
            )
        r.trace_ticks, r.trace_stamps, r.traces = [], [], []

    def _flush_truth(self) -> None:
        rows = self._truth_rows
        indexes = self._indexes(self._truth_ticks, self._truth_stamps)
        lengths = [len(m.robots) for m in rows]
        positions = np.asarray([(rt.x, rt.y) for m in rows for rt in m.robots], dtype=np.float64).reshape(
            -1, 2
        )
        if positions.size:
            self.rec.send_columns(
                "field/truth/robots",
                indexes=indexes,
                columns=rr.Points2D.columns(positions=positions).partition(lengths),
            )
        safety = np.asarray([(m.collisions, m.mines_run_over) for m in rows], dtype=np.float64)
        self.rec.send_columns(
            "plots/fleet/safety", indexes=indexes, columns=rr.Scalars.columns(scalars=safety)
        )
        self._truth_ticks, self._truth_stamps, self._truth_rows = [], [], []

    # -- low-rate handlers ----------------------------------------------------------------------------------
    def on_status(self, msg: Status) -> None:
        r = self._robot(msg.robot)
        key = (msg.state, msg.task_id, msg.task_state)
        if key == r.status:
            return
        r.status = key
        task = f", task {msg.task_id} {msg.task_state}" if msg.task_id else ""
        detail = f" ({msg.detail})" if msg.detail else ""
        self._at(msg.stamp_s)
        self.rec.log("events", rr.TextLog(f"{msg.robot}: {msg.state}{task}{detail}", level="DEBUG"))

    def on_detection(self, msg: Detection) -> None:
        self._at(msg.stamp_s)
        self.rec.log(
            "field/detections",
            rr.Points2D(
                [[msg.x, msg.y]],
                radii=DETECTION_RADIUS_M,
                colors=[scene.DETECTION_COLOURS[msg.kind]],
                labels=[f"{msg.robot}#{msg.seq} {msg.kind}"],
                show_labels=False,
            ),
        )

    def on_path(self, msg: PathMsg) -> None:
        r = self._robot(msg.robot)
        self._at(msg.stamp_s)
        strips = [np.asarray(msg.points, dtype=np.float64)] if len(msg.points) >= 2 else []
        self.rec.log(
            f"field/paths/{msg.robot}", rr.LineStrips2D(strips, radii=PATH_RADIUS_M, colors=[r.colour])
        )

    def on_task(self, msg: Task) -> None:
        r = self._robot(msg.robot)
        self._at(msg.issued_s)
        goals = [msg.goal] if msg.goal is not None else []
        self.rec.log(
            f"field/lanes/{msg.robot}",
            rr.LineStrips2D(
                scene.lane_strips(msg.lanes), radii=PATH_RADIUS_M, colors=[_rgba(r.colour, LANE_ALPHA)]
            ),
            rr.Points2D(
                goals, radii=MINE_RADIUS_M, colors=[r.colour], labels=[f"{msg.robot} goal"] * len(goals)
            ),
        )

    def _log_mines_and_obstacles(self, mines, obstacles, coverage: float) -> None:
        rec = self.rec
        pos = np.asarray([(m.x, m.y) for m in mines], dtype=np.float64).reshape(-1, 2)
        colours = [scene.MINE_STATUS_COLOURS[m.status] for m in mines]
        labels = [f"#{m.mine_id} {m.status} p={m.probability:.2f}" for m in mines]
        rec.log(
            "field/map/mines",
            rr.Points2D(pos, radii=MINE_RADIUS_M, colors=colours, labels=labels, show_labels=False),
        )
        rec.log(
            "field/3d/mines",
            rr.Points3D(
                np.column_stack([pos, np.full(len(pos), MINE_RADIUS_M)]), radii=MINE_RADIUS_M, colors=colours
            ),
        )
        circles = [scene.circle_strip(o.x, o.y, o.radius_m, OUTLINE_TOLERANCE_M) for o in obstacles]
        rec.log(
            "field/map/obstacles",
            rr.LineStrips2D(circles, radii=LINE_RADIUS_M, colors=[DISCOVERED_OBSTACLE_COLOUR]),
        )
        rec.log(
            "field/3d/obstacles",
            rr.Cylinders3D(
                lengths=[DRAW_OBSTACLE_HEIGHT_M] * len(obstacles),
                radii=[o.radius_m for o in obstacles],
                centers=[[o.x, o.y, DRAW_OBSTACLE_HEIGHT_M / 2] for o in obstacles],
                colors=[DISCOVERED_OBSTACLE_COLOUR],
            ),
        )
        confirmed = sum(1 for m in mines if m.status == "confirmed")
        candidates = sum(1 for m in mines if m.status == "candidate")
        rec.log("plots/fleet/coverage", rr.Scalars([coverage]))
        rec.log("plots/fleet/mines", rr.Scalars([float(candidates), float(confirmed)]))

    def on_map_update(self, msg: MapUpdate) -> None:
        self._at(msg.stamp_s)
        self._log_mines_and_obstacles(msg.mines, msg.obstacles, msg.coverage)

    def on_map_snapshot(self, msg: MapSnapshot) -> None:
        rec = self.rec
        frame = (msg.origin[0], msg.origin[1], msg.cell_m)
        if frame != self._grid_frame:
            transform = rr.Transform3D(
                translation=[msg.origin[0], msg.origin[1], 0.0], scale=[msg.cell_m, msg.cell_m, 1.0]
            )
            rec.log("field/map/coverage", transform, static=True)
            rec.log("field/map/probability", transform, static=True)
            self._grid_frame = frame
        self._at(msg.stamp_s)
        if msg.rows and msg.cols:
            coverage = scene.grid_bytes_to_array(msg.coverage_grid, msg.rows, msg.cols)
            probability = scene.grid_bytes_to_array(msg.probability_grid, msg.rows, msg.cols)
            rec.log(
                "field/map/coverage", rr.Image(scene.coverage_rgba(coverage), draw_order=COVERAGE_DRAW_ORDER)
            )
            rec.log(
                "field/map/probability",
                rr.Image(scene.probability_rgba(probability, self._lut), draw_order=PROBABILITY_DRAW_ORDER),
            )
        self._log_mines_and_obstacles(msg.mines, msg.obstacles, msg.coverage)

    def on_event(self, msg: Event) -> None:
        self._at(msg.stamp_s)
        kind = msg.kind.lower()
        level = (
            "WARN" if any(w in kind for w in ("lost", "fail", "error", "collision", "run_over")) else "INFO"
        )
        who = f"{msg.robot}: " if msg.robot else ""
        self.rec.log("events", rr.TextLog(f"[{msg.source}/{msg.kind}] {who}{msg.text}", level=level))

    def on_mission_state(self, msg: MissionState) -> None:
        self._at(msg.stamp_s)
        text = (
            f"**{msg.scenario}**: {msg.kind} mission, {'done' if msg.done else 'running'}\n\n"
            f"- robots: {', '.join(msg.robots) or '-'}\n- coverage: {msg.coverage:.1%}\n"
            f"- open tasks: {msg.tasks_open}\n- detections: {msg.detections}\n- goals reached: {msg.goals_reached}\n"
        )
        self.rec.log("mission", rr.TextDocument(text, media_type="text/markdown"))

    def on_sim_world(self, msg: SimWorld) -> None:
        rec = self.rec
        mines = np.asarray(msg.mines, dtype=np.float64).reshape(-1, 2)
        outlines = [scene.closed(np.asarray(p, dtype=np.float64)) for p in msg.obstacles if len(p) >= 3]
        rec.log(
            "field/truth/mines",
            rr.Points2D(mines, radii=TRUTH_MINE_RADIUS_M, colors=[TRUTH_COLOUR]),
            static=True,
        )
        rec.log(
            "field/truth/3d/mines",
            rr.Points3D(
                np.column_stack([mines, np.zeros(len(mines))]),
                radii=TRUTH_MINE_RADIUS_M,
                colors=[TRUTH_COLOUR],
            ),
            static=True,
        )
        rec.log(
            "field/truth/obstacles",
            rr.LineStrips2D(outlines, radii=LINE_RADIUS_M, colors=[TRUTH_COLOUR]),
            static=True,
        )
        prisms = [s for o in outlines for s in scene.prism_strips(o, DRAW_OBSTACLE_HEIGHT_M)]
        rec.log(
            "field/truth/3d/obstacles",
            rr.LineStrips3D(prisms, radii=LINE_RADIUS_M / 2, colors=[TRUTH_COLOUR]),
            static=True,
        )
