"""The robot agent's pure core: one tick of telemetry in, one command and the agent's reports out.

No bus, no clock: the service calls `on_telemetry` for every tick the robot sends and publishes what it returns.
The same core drives a simulated robot and a real one; only the link differs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from services.robot_agent.odometry import Odometry
from shared.kinematics import RobotProfile, jacobian_inv_apply, limit_wheels, point_h
from shared.messages import Command, Pose, Status, Task, Telemetry, Trace
from shared.scenario import RobotSpec, Scenario


@dataclass
class TickResult:
    command: Command
    pose: Pose
    trace: Trace
    status_changed: bool = False
    events: list[str] = field(default_factory=list)


def position_control(
    x: float, y: float, phi: float, goal: tuple[float, float], profile: RobotProfile
) -> tuple[float, float, float, float, float]:
    """SPEC 3 position control of point h: [u, w] = J^-1 K he, K = kmax / (1 + k1 |he|); wheel-limited.

    Returns (u, w, gain, ex, ey).
    """
    hx, hy = point_h(x, y, phi, profile.detector_offset_m)
    ex, ey = goal[0] - hx, goal[1] - hy
    gain = profile.pos_kmax / (1.0 + profile.pos_k1 * math.hypot(ex, ey))
    u, w = jacobian_inv_apply(phi, profile.detector_offset_m, gain * ex, gain * ey)
    u, w = limit_wheels(u, w, profile)
    return u, w, gain, float(ex), float(ey)


class AgentCore:
    """State of one robot agent: odometry, the current task, and what it reports."""

    def __init__(self, spec: RobotSpec, profile: RobotProfile, scenario: Scenario):
        self.spec = spec
        self.robot = spec.id
        self.profile = profile
        self.scenario = scenario
        x, y, phi = spec.start
        self.odom = Odometry(x, y, phi, profile)
        self.home = (x, y)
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

    # -- tasks ------------------------------------------------------------------------------------------------
    def on_task(self, task: Task) -> bool:
        """Take a task for this robot (a new one pre-empts the old); False if it is not for us or a repeat."""
        if task.robot != self.robot:
            return False
        if self.task is not None and task.task_id == self.task.task_id:
            return False
        self.task = task
        self.task_state = "accepted"
        if task.kind == "stop":
            self.state, self.task_state = "stopped", "done"
        elif task.kind in ("navigate", "explore", "home", "confirm", "sweep"):
            self.state = "moving"
        return True

    def _goal(self) -> tuple[float, float] | None:
        t = self.task
        if t is None:
            return None
        if t.kind == "home":
            return self.home
        return t.goal

    # -- link -------------------------------------------------------------------------------------------------
    def on_link_lost(self) -> bool:
        """The robot went silent: report it; the robot's own watchdog stops the wheels. True if it changed."""
        if not self.link_ok:
            return False
        self.link_ok = False
        self.detail = "no telemetry from the robot"
        return True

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
        self.odom.update(tel.wheel_l_radps, tel.wheel_r_radps, dt)
        o = self.odom
        u = w = gain = ex = ey = 0.0
        events: list[str] = []
        goal = self._goal()
        if self.state == "moving" and goal is not None:
            if self.task_state == "accepted":
                self.task_state = "active"
            u, w, gain, ex, ey = position_control(o.x, o.y, o.phi, goal, self.profile)
            if math.hypot(ex, ey) < self.scenario.mission.goal_tolerance_m:
                u = w = 0.0
                self.state = "done"
                self.task_state = "done"
                self.goals_reached += 1
                events.append(f"goal {goal} reached")
        cmd = Command(robot=self.robot, tick=tel.tick, u_mps=float(u), w_radps=float(w))
        hx, hy = o.h
        pose = Pose(
            robot=self.robot, tick=tel.tick, stamp_s=tel.stamp_s, x=o.x, y=o.y, phi=o.phi, sigma_m=o.sigma_m,
            metal=tel.metal, sweeping=False,
        )
        trace = Trace(
            robot=self.robot, tick=tel.tick, stamp_s=tel.stamp_s, u_cmd=float(u), w_cmd=float(w), u_meas=o.u_mps,
            w_meas=o.w_radps, gain=float(gain), ex_m=float(ex), ey_m=float(ey), wheel_l_radps=tel.wheel_l_radps,
            wheel_r_radps=tel.wheel_r_radps,
        )
        _ = hx, hy
        changed = before != (self.state, self.task_state, self.link_ok)
        return TickResult(command=cmd, pose=pose, trace=trace, status_changed=changed, events=events)

    def status(self, outbox: int = 0) -> Status:
        return Status(
            robot=self.robot, stamp_s=self.stamp_s, state=self.state if self.link_ok else "link_lost",
            task_id=self.task.task_id if self.task else "", task_state=self.task_state, battery_v=self.battery_v,
            link_ok=self.link_ok, goals_reached=self.goals_reached, outbox=outbox, detail=self.detail[:1024],
        )
