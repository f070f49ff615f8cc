"""The simulator's pure core (first version): unicycle kinematics, perfect sensors, score counters.

No Zenoh, no clock, no sleeps: the service (services/sim/service.py) calls `set_command` and `step`.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numpy as np

from shared.kinematics import uw_from_wheels, wheels_from_uw
from shared.messages import RobotTruth, SimTruth, SimWorld, Telemetry
from shared.scenario import Scenario

ABSURD_SPEED_FACTOR = 10.0  # a command beyond this many times the robot's top speed is garbage, not a command


@dataclass(frozen=True)
class Contact:
    """One contact event: a collision (kind "obstacle" or "robot") or a mine run over ("mine")."""

    robot: str
    kind: str
    x: float
    y: float
    tick: int
    other: str = ""


class SimCore:
    """Every robot of a resolved scenario, stepped together one control period at a time."""

    def __init__(self, scenario: Scenario, *, seed: int = 0):
        self.scenario = scenario
        self.seed = seed
        self.robots: list[str] = [r.id for r in scenario.robots]
        self.profiles = [scenario.profile(r) for r in scenario.robots]
        self.ts = self.profiles[0].control_period_s
        self.tick = 0
        n = len(self.robots)
        self._index = {rid: i for i, rid in enumerate(self.robots)}
        self.pose = np.array([r.start for r in scenario.robots], dtype=float).reshape(n, 3)
        self.cmd = np.zeros((n, 2))
        self.wheels = np.zeros((n, 2))  # (left, right) rad/s
        self.enc_angle = np.zeros((n, 2))
        self.override: dict[int, tuple[float, float]] = {}
        self.collisions = 0
        self.mines_run_over = 0
        self.rejected_commands = 0
        self._contacts: list[Contact] = []

    @property
    def time_s(self) -> float:
        return self.tick * self.ts

    def set_command(self, robot: str, u_mps: float, w_radps: float) -> bool:
        i = self._index.get(robot)
        if i is None or not (math.isfinite(u_mps) and math.isfinite(w_radps)):
            self.rejected_commands += 1
            return False
        p = self.profiles[i]
        vmax = p.max_wheel_linear_mps
        if (
            abs(u_mps) > ABSURD_SPEED_FACTOR * vmax
            or abs(w_radps) > ABSURD_SPEED_FACTOR * 2 * vmax / p.wheel_separation_m
        ):
            self.rejected_commands += 1
            return False
        self.cmd[i] = (u_mps, w_radps)
        return True

    def set_wheel_override(self, robot: str, wl_radps: float | None, wr_radps: float | None) -> None:
        i = self._index[robot]
        if wl_radps is None or wr_radps is None:
            self.override.pop(i, None)
        else:
            self.override[i] = (float(wl_radps), float(wr_radps))

    def step(self) -> None:
        for i, p in enumerate(self.profiles):
            if i in self.override:
                wl, wr = self.override[i]
            else:
                wr, wl = wheels_from_uw(self.cmd[i, 0], self.cmd[i, 1], p)
                lim = p.max_wheel_speed_radps
                wl, wr = float(np.clip(wl, -lim, lim)), float(np.clip(wr, -lim, lim))
            self.wheels[i] = (wl, wr)
            u, w = uw_from_wheels(wr, wl, p)
            x, y, phi = self.pose[i]
            phi2 = phi + w * self.ts
            self.pose[i] = (x + u * self.ts * math.cos(phi2), y + u * self.ts * math.sin(phi2), phi2)
            self.enc_angle[i] += self.wheels[i] * self.ts
        self.tick += 1

    def sensor_inputs(self, robot: str) -> tuple[tuple[float, ...], bool]:
        i = self._index[robot]
        p = self.profiles[i]
        x, y, phi = self.pose[i]
        ranges = []
        for a in p.range_mount_angles_rad:
            dx, dy = math.cos(phi + a), math.sin(phi + a)
            ox, oy = x + p.body_radius_m * dx, y + p.body_radius_m * dy
            best = math.inf
            for o in self.scenario.obstacles:
                best = min(best, o.ray_distance(ox, oy, dx, dy, p.range_max_m))
            ranges.append(0.0 if not math.isfinite(best) else max(best, p.range_min_m))
        hx, hy = x + p.detector_offset_m * math.cos(phi), y + p.detector_offset_m * math.sin(phi)
        metal = any(math.hypot(m.x - hx, m.y - hy) <= p.detector_radius_m for m in self.scenario.mines)
        return tuple(ranges), metal

    def telemetry(self, robot: str) -> Telemetry:
        i = self._index[robot]
        p = self.profiles[i]
        ranges, metal = self.sensor_inputs(robot)
        cpr = p.encoder_counts_per_rev
        enc = np.floor(self.enc_angle[i] * cpr / (2 * math.pi)).astype(int)
        return Telemetry(
            robot=robot,
            tick=self.tick,
            stamp_s=self.time_s,
            wheel_l_radps=float(self.wheels[i, 0]),
            wheel_r_radps=float(self.wheels[i, 1]),
            enc_l=int(enc[0]),
            enc_r=int(enc[1]),
            ranges_m=ranges,
            metal=metal,
            metal_level=1.0 if metal else 0.0,
            battery_v=p.battery_full_v,
        )

    def telemetries(self) -> list[Telemetry]:
        return [self.telemetry(r) for r in self.robots]

    def truth(self) -> SimTruth:
        return SimTruth(
            tick=self.tick,
            stamp_s=self.time_s,
            robots=tuple(
                RobotTruth(
                    robot=r, x=float(self.pose[i, 0]), y=float(self.pose[i, 1]), phi=float(self.pose[i, 2])
                )
                for i, r in enumerate(self.robots)
            ),
            collisions=self.collisions,
            mines_run_over=self.mines_run_over,
            rejected_commands=self.rejected_commands,
        )

    def world(self) -> SimWorld:
        return SimWorld(
            mines=tuple((m.x, m.y) for m in self.scenario.mines),
            obstacles=tuple(
                tuple((float(px), float(py)) for px, py in o.as_polygon()) for o in self.scenario.obstacles
            ),
        )

    def contacts(self) -> list[Contact]:
        return list(self._contacts)

    def state_digest(self) -> bytes:
        h = hashlib.sha256()
        h.update(self.pose.tobytes())
        h.update(self.enc_angle.tobytes())
        for t in self.telemetries():
            h.update(t.encode())
        return h.digest()
