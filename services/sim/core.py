"""The simulator's pure core: every robot's physics and sensors stepped together, contacts and score counters.

No Zenoh, no clock, no sleeps: the service (services/sim/service.py) calls `set_command` and `step`, and
publishes `telemetries()`, `truth()` and `world()`. One tick is one control period (the profile's
`control_period_s`), integrated on `sim_substeps` sub-steps. Randomness comes from one numpy Generator per
robot, seeded from (seed, robot id), and a fixed number of draws per robot and tick, so the same scenario, seed
and commands give the same telemetry byte for byte, and adding a robot does not change the others' noise.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtri

from services.sim.physics import Drive, DriveParams, arc_step, body_move, sinc_half
from services.sim.sensors import MetalDetector, cone_ranges, measured_ranges, true_ranges
from services.sim.world import World, points_to_chords
from shared.messages import RobotTruth, SimTruth, SimWorld, Telemetry
from shared.scenario import Scenario

DEEPER_M = 1e-5  # a contact blocks a sub-step only if it cuts deeper than this (so a body placed overlapping can part)

# a command beyond this many times the robot's top speed is garbage: refused, not clamped
ABSURD_FACTOR = 10.0
_UNIT_OPEN = (1e-16, 1.0 - 1e-16)  # keeps inverse-CDF normals finite
CONTACT_KINDS = ("obstacle", "robot", "mine")


@dataclass(frozen=True)
class Contact:
    """One contact event: a collision (kind "obstacle" or "robot") or a mine run over (kind "mine").

    (x, y) is where the robot stopped for a collision, the mine's position for a run-over; `other` names the
    obstacle ("obstacle:K", index in the scenario), the other robot's id, or the mine ("mine:K").
    """

    robot: str
    kind: str
    x: float
    y: float
    tick: int
    other: str = ""


def _robot_seed(seed: int, robot_id: str) -> np.random.SeedSequence:
    digest = hashlib.sha256(robot_id.encode()).digest()
    return np.random.SeedSequence([seed & 0xFFFFFFFF, int.from_bytes(digest[:8], "little")])


class SimCore:
    """Every robot of a resolved scenario, stepped together one control period at a time."""

    def __init__(self, scenario: Scenario, *, seed: int = 0):
        self.scenario = scenario
        self.seed = seed
        self.world_model = World.from_scenario(scenario)
        self.robots: list[str] = [r.id for r in scenario.robots]
        self.profiles = [scenario.profile(r) for r in scenario.robots]
        self.params = DriveParams.from_profiles(self.profiles)
        self.ts = self.profiles[0].control_period_s
        self.tick = 0
        self.collisions = 0
        self.mines_run_over = 0
        self.rejected_commands = 0
        self.clamped_commands = 0
        self.late_commands = 0  # kept by the service (lockstep deadline), reported in truth()
        self._contacts: list[Contact] = []
        n = len(self.robots)
        self.n = n
        self._index = {rid: i for i, rid in enumerate(self.robots)}
        profs = self.profiles

        def col(name: str) -> np.ndarray:
            return np.asarray([getattr(p, name) for p in profs], dtype=float)

        self.pose = np.array([r.start for r in scenario.robots], dtype=float).reshape(n, 3)
        self.cmd = np.zeros((n, 2))
        # the firmware's command watchdog: a robot whose agent stops answering (dead, cut off) stops after
        # command_watchdog_s of simulated time, as the real one does, and reports it in its telemetry
        self._watchdog_s = col("command_watchdog_s")
        self._cmd_age_s = np.zeros(n)
        self._tripped = np.zeros(n, dtype=bool)
        self.drive = Drive(self.params)
        self.body_radius_m = col("body_radius_m")
        self.detector_offset_m = col("detector_offset_m")
        self.wheel_half_width_m = col("wheel_width_m") / 2.0
        self.contact_release_m = col("contact_release_m")
        self.slip = col("wheel_slip")
        self.max_u_mps = col("max_wheel_speed_radps") * col("wheel_radius_m")
        self.max_w_radps = 2.0 * self.max_u_mps / col("wheel_separation_m")

        # range sensors, flattened: sensor k belongs to robot sens_robot[k]
        rob, mount, slot = [], [], []
        for i, p in enumerate(profs):
            for k, a in enumerate(p.range_mount_angles_rad):
                rob.append(i)
                mount.append(a)
                slot.append(k)
        self.sens_robot = np.asarray(rob, dtype=np.int64)
        self.sens_mount = np.asarray(mount, dtype=float)
        self.sens_slot = np.asarray(slot, dtype=np.int64)
        per = self.sens_robot
        self.sens_half = (col("range_cone_rad") / 2.0)[per]
        self.sens_min = col("range_min_m")[per]
        self.sens_max = col("range_max_m")[per]
        self.sens_noise = col("range_noise_m")[per]
        self.sens_dropout = col("range_dropout")[per]
        self._sens_first = np.searchsorted(self.sens_robot, np.arange(n + 1))
        circles_obs = self.world_model.circle_xyr
        self._n_obs_circles = len(circles_obs)
        mask = np.ones((len(per), self._n_obs_circles + n), dtype=bool)
        mask[np.arange(len(per)), self._n_obs_circles + per] = False  # a sensor does not see its own body
        self._circle_mask = mask

        self.detector = MetalDetector(
            self.world_model.mine_xy,
            self.world_model.mine_signature,
            radius_m=col("detector_radius_m"),
            pd=col("detector_pd"),
            false_alarm_per_m=col("detector_false_alarm_per_m"),
            false_alarm_level=col("detector_false_alarm_level"),
        )
        m = len(self.world_model.mine_xy)
        self._under_robot = np.zeros((n, m), dtype=bool)
        self._obs_contact = np.zeros((n, self.world_model.n_obstacles), dtype=bool)
        self._robot_contact = np.zeros((n, n), dtype=bool)

        seqs = [_robot_seed(seed, rid) for rid in self.robots]
        self._rng = [np.random.Generator(np.random.PCG64(s)) for s in seqs]
        self._rng_pd = [np.random.Generator(np.random.PCG64(s.spawn(1)[0])) for s in seqs]
        # each robot's draws per tick: slip L, slip R, false alarm, then a dropout and a noise uniform per sensor
        sensors_of = np.asarray([len(p.range_mount_angles_rad) for p in profs], dtype=np.int64)
        self._draws_of = [3 + 2 * int(k) for k in sensors_of]
        self._drop_col = 3 + self.sens_slot
        self._noise_col = 3 + sensors_of[per] + self.sens_slot

        self._counts_tick_start = self.drive.counts.copy()
        self._gap_obs = np.zeros((n, self.world_model.n_obstacles))
        self._dist_rr = np.zeros((n, n))
        self._update_gaps()
        self._wheel_meas = np.zeros((n, 2))
        self._collided = np.zeros(n, dtype=bool)
        self._metal = np.zeros(n, dtype=bool)
        self._level = np.zeros(n)
        self._true_ranges = np.zeros(len(per))
        self._ranges = np.zeros(len(per))
        draws = self._draw()
        self._sense(draws)
        self._battery = self.drive.battery_v()
        self._telemetry_cache: dict[int, Telemetry] = {}
        self._always_check = False  # tests: take the sub-step-by-sub-step path even when nothing is near
        self.moves = {"free": 0, "near": 0, "checked": 0}  # ticks by path (see step)

    # ----------------------------------------------------------------------------------------------------------
    # inputs

    @property
    def time_s(self) -> float:
        """Simulated seconds since the start: tick * control period."""
        return self.tick * self.ts

    def set_command(self, robot: str, u_mps: float, w_radps: float) -> bool:
        """Store (u m/s, w rad/s) for the next step. Garbage (unknown robot, not a finite number, beyond
        ABSURD_FACTOR times the top speed) is refused and counted; a command a wheel cannot follow is scaled
        down (u and w together, keeping the curvature) and counted as clamped. Never raises."""
        i = self._index.get(robot) if isinstance(robot, str) else None
        try:
            u, w = float(u_mps), float(w_radps)
        except (TypeError, ValueError):
            i = None
            u = w = math.nan
        if i is None or not (math.isfinite(u) and math.isfinite(w)):
            self.rejected_commands += 1
            return False
        if abs(u) > ABSURD_FACTOR * self.max_u_mps[i] or abs(w) > ABSURD_FACTOR * self.max_w_radps[i]:
            self.rejected_commands += 1
            return False
        p = self.profiles[i]
        half = p.wheel_separation_m * w / 2.0
        peak = max(abs(u + half), abs(u - half)) / p.wheel_radius_m
        if peak > p.max_wheel_speed_radps * (1.0 + 1e-9):  # not an agent's own limit_wheels, re-rounded
            k = p.max_wheel_speed_radps / peak
            u, w = u * k, w * k
            self.clamped_commands += 1
        self.cmd[i] = (u, w)
        self._cmd_age_s[i] = 0.0
        self._tripped[i] = False
        return True

    def set_wheel_override(self, robot: str, wl_radps: float | None, wr_radps: float | None) -> None:
        """Move this robot's body from these wheel speeds (rad/s; from the firmware in simavr) instead of its
        simulated PID and motors; None clears it. Non-finite speeds are refused and counted."""
        i = self._index.get(robot) if isinstance(robot, str) else None
        if i is None:
            self.rejected_commands += 1
            return
        if wl_radps is None or wr_radps is None:
            self.drive.set_override(i, None)
            return
        try:
            wl, wr = float(wl_radps), float(wr_radps)
        except (TypeError, ValueError):
            wl = wr = math.nan
        if not (math.isfinite(wl) and math.isfinite(wr)):
            self.rejected_commands += 1
            return
        lim = ABSURD_FACTOR * self.params.max_wheel_speed_radps[i]
        self.drive.set_override(i, (float(np.clip(wl, -lim, lim)), float(np.clip(wr, -lim, lim))))

    # ----------------------------------------------------------------------------------------------------------
    # the step

    def _draw(self) -> np.ndarray:
        """This tick's uniforms, a row per robot from its own generator (padded with zeros to one width)."""
        width = max(self._draws_of, default=3)
        out = np.zeros((self.n, width))
        for i, (g, k) in enumerate(zip(self._rng, self._draws_of, strict=True)):
            out[i, :k] = g.random(k)
        return out

    def _draw_pd(self, rows: np.ndarray) -> np.ndarray:
        return np.array([self._rng_pd[r].random() for r in rows])

    def step(self) -> None:
        """Advance every robot by one control period."""
        n = self.n
        p = self.params
        self._telemetry_cache.clear()
        trip = (self._cmd_age_s >= self._watchdog_s - 1e-9) & ~self.drive.override & ~self._tripped
        if trip.any():
            self.cmd[trip] = 0.0
            self._tripped |= trip
        self._cmd_age_s += self.ts
        u, w = self.cmd[:, 0], self.cmd[:, 1]
        half = p.wheel_separation_m * w / 2.0
        self.drive.set_wheel_setpoints((u - half) / p.wheel_radius_m, (u + half) / p.wheel_radius_m)
        draws = self._draw()
        slip = draws[:, 0:2] * (2.0 * self.slip[:, None]) if self.slip.any() else None
        x0, y0, phi0 = self.pose[:, 0].copy(), self.pose[:, 1].copy(), self.pose[:, 2].copy()
        a = self.detector_offset_m
        hx0, hy0 = x0 + a * np.cos(phi0), y0 + a * np.sin(phi0)
        near_obs, near_robots = self._broad_phase()
        moved = None
        if self._always_check:
            pass
        elif near_obs is None and near_robots is None:
            moved = self._move_free(x0, y0, phi0, slip)
            self.moves["free"] += 1
        else:  # something near: the free motion, kept if none of its sub-steps touches anything
            saved = self.drive.save()
            moved = self._move_free(x0, y0, phi0, slip)
            if self._touches(moved[6], moved[7], near_obs, near_robots):
                self.drive.restore(saved)
                moved = None
            else:
                self.moves["near"] += 1
        if moved is not None:
            x, y, phi, hx, hy, h_path = moved[:6]
            collided = np.zeros(n, dtype=bool)
        else:
            self.moves["checked"] += 1
            x, y, phi, hx, hy, h_path, collided = self._move_checked(
                x0, y0, phi0, slip, near_obs, near_robots
            )
        self.pose = np.column_stack([x, y, phi])
        self.tick += 1
        self._update_gaps()
        self._run_overs(x0, y0, phi0)
        self._metal, self._level = self.detector.update(
            (hx0, hy0), (hx, hy), h_path, draws[:, 2], self._draw_pd
        )
        self._sense(draws)
        counts = self.drive.counts
        self._wheel_meas = (counts - self._counts_tick_start) * (
            2 * math.pi / (p.counts_per_rev[:, None] * self.ts)
        )
        self._counts_tick_start = counts.copy()
        self._collided = collided
        self._battery = self.drive.battery_v()

    def _move_free(self, x0, y0, phi0, slip):
        """The tick's motion when no contact is possible: the motors sub-step by sub-step, then every body's
        path at once (the same operations, in the same order, as `_move_checked`, so the same bits). Also
        returns the centres before and after each sub-step, (substeps + 1, n) each, for `_touches`."""
        p = self.params
        turns = self.drive.substeps(0, p.substeps)  # (substeps, n, 2)
        ds, dphi = body_move(turns, p, slip)
        half = 0.5 * dphi
        phis = np.cumsum(
            np.concatenate([phi0[None, :], dphi]), axis=0
        )  # heading before / after each sub-step
        mid = phis[:-1] + half
        chord = ds * sinc_half(half)
        xs = np.cumsum(np.concatenate([x0[None, :], chord * np.cos(mid)]), axis=0)
        ys = np.cumsum(np.concatenate([y0[None, :], chord * np.sin(mid)]), axis=0)
        a = self.detector_offset_m
        hxs, hys = xs + a * np.cos(phis), ys + a * np.sin(phis)
        steps = np.hypot(np.diff(hxs, axis=0), np.diff(hys, axis=0))
        h_path = np.cumsum(np.concatenate([np.zeros((1, self.n)), steps]), axis=0)[-1]
        return xs[-1], ys[-1], phis[-1], hxs[-1], hys[-1], h_path, xs, ys

    def _touches(self, xs: np.ndarray, ys: np.ndarray, near_obs, near_robots) -> bool:
        """Would the bodies' free paths (centres before and after each sub-step, (substeps + 1, n)) make a
        contact that `_move_checked` blocks on some sub-step: a body cutting deeper into an obstacle, or two
        bodies overlapping and closer than before? The same tests on the same numbers, every sub-step at once."""
        radius = self.body_radius_m
        if near_obs is not None:
            rows, cols = near_obs
            k = xs.shape[0]
            gap = self.world_model.clearance(xs[:, rows].ravel(), ys[:, rows].ravel(), np.tile(radius[rows], k))
            gap = gap.reshape(k, len(rows), -1)[:, :, cols]
            if ((gap[1:] < 0.0) & (gap[1:] < gap[:-1] - DEEPER_M)).any():
                return True
        if near_robots is not None:
            px, py = xs[:, near_robots], ys[:, near_robots]
            dist = np.hypot(px[:, :, None] - px[:, None, :], py[:, :, None] - py[:, None, :])
            r = radius[near_robots]
            limit = r[:, None] + r[None, :]
            np.fill_diagonal(limit, -1.0)
            if ((dist[1:] < limit) & (dist[1:] < dist[:-1] - DEEPER_M)).any():
                return True
        return False

    def _move_checked(self, x0, y0, phi0, slip, near_obs, near_robots):
        """The tick's motion sub-step by sub-step, stopping bodies at contacts (see `_broad_phase`)."""
        n = self.n
        p = self.params
        x, y, phi = x0, y0, phi0
        a = self.detector_offset_m
        hx, hy = x + a * np.cos(phi), y + a * np.sin(phi)
        h_path = np.zeros(n)
        collided = np.zeros(n, dtype=bool)
        radius = self.body_radius_m
        for j in range(p.substeps):
            turn = self.drive.substep(j)
            ds, dphi = body_move(turn, p, slip)
            nx, ny, nphi = arc_step(x, y, phi, ds, dphi)
            blocked = None
            if near_obs is not None:
                rows, cols = near_obs
                gap = self.world_model.clearance(nx[rows], ny[rows], radius[rows])[:, cols]
                hit = gap < 0.0
                if hit.any():
                    # only a move that cuts deeper is blocked: a body placed overlapping can still back out
                    old_gap = self.world_model.clearance(x[rows], y[rows], radius[rows])[:, cols]
                    # (a turn on the spot moves the centre by slip-sized noise only: not "deeper")
                    hit &= gap < old_gap - DEEPER_M
                if hit.any():
                    blocked = np.zeros(n, dtype=bool)
                    blocked[rows] = hit.any(axis=1)
                    self._start_obstacle_contacts(rows, cols, hit, x, y)
            if near_robots is not None:
                blocked = self._robot_contacts(near_robots, nx, ny, x, y, blocked)
            if blocked is not None and blocked.any():
                self.drive.undo_turn(blocked, turn)
                nx = np.where(blocked, x, nx)
                ny = np.where(blocked, y, ny)
                nphi = np.where(blocked, phi, nphi)
                collided |= blocked
            x, y, phi = nx, ny, nphi
            hx1, hy1 = x + a * np.cos(phi), y + a * np.sin(phi)
            h_path = h_path + np.hypot(hx1 - hx, hy1 - hy)
            hx, hy = hx1, hy1
        return x, y, phi, hx, hy, h_path, collided

    def _broad_phase(self):
        """Which robots can touch which obstacles, and which robots each other, within this tick.

        A body moves at most `_reach_m` in a tick (its motors' top speed at full PWM, or its wheel override), so
        only pairs closer than that at the tick's start are checked on every sub-step. Returns (rows, columns) of
        robots and obstacles to check, or None, and the robots near another robot, or None.
        """
        p = self.params
        top = np.maximum(p.motor_gain * p.max_wheel_speed_radps, np.abs(self.drive.wheel_radps()).max(axis=1))
        top = np.where(
            self.drive.override, np.maximum(top, np.abs(self.drive.override_radps).max(axis=1)), top
        )
        reach = 1.05 * self.ts * p.wheel_radius_m * top + 1e-3
        near_obs = None
        if self.world_model.n_obstacles:
            near = self._gap_obs < reach[:, None]
            if near.any():
                near_obs = (np.nonzero(near.any(axis=1))[0], np.nonzero(near.any(axis=0))[0])
        near_robots = None
        if self.n > 1:
            r = self.body_radius_m
            close = self._dist_rr < r[:, None] + r[None, :] + reach[:, None] + reach[None, :]
            np.fill_diagonal(close, False)
            if close.any():
                near_robots = np.nonzero(close.any(axis=1))[0]
        return near_obs, near_robots

    def _start_obstacle_contacts(self, rows, cols, hit: np.ndarray, x: np.ndarray, y: np.ndarray) -> None:
        sub = self._obs_contact[np.ix_(rows, cols)]
        new = hit & ~sub
        if new.any():
            for a, b in zip(*np.nonzero(new), strict=True):
                i, k = int(rows[a]), int(cols[b])
                self.collisions += 1
                self._contacts.append(
                    Contact(self.robots[i], "obstacle", float(x[i]), float(y[i]), self.tick, f"obstacle:{k}")
                )
                self._obs_contact[i, k] = True

    def _robot_contacts(self, idx: np.ndarray, nx, ny, x, y, blocked) -> np.ndarray | None:
        """Block every robot (of those in `idx`) that would overlap another, both of a pair, until no overlap
        is left (a blocked robot stays where it was, which overlapped nobody)."""
        r = self.body_radius_m[idx]
        limit = r[:, None] + r[None, :]
        np.fill_diagonal(limit, -1.0)
        sub_blocked = np.zeros(len(idx), dtype=bool) if blocked is None else blocked[idx]
        sx, sy, snx, sny = x[idx], y[idx], nx[idx], ny[idx]
        before = np.hypot(sx[:, None] - sx[None, :], sy[:, None] - sy[None, :])
        for _ in range(len(idx)):
            cx = np.where(sub_blocked, sx, snx)
            cy = np.where(sub_blocked, sy, sny)
            dist = np.hypot(cx[:, None] - cx[None, :], cy[:, None] - cy[None, :])
            # overlapping and closer than before (robots placed overlapping can still part)
            touching = (dist < limit) & (dist < before - DEEPER_M) & ~(sub_blocked[:, None] & sub_blocked[None, :])
            if not touching.any():
                break
            for a, b in zip(*np.nonzero(np.triu(touching, 1)), strict=True):
                i, k = int(idx[a]), int(idx[b])
                if not self._robot_contact[i, k]:
                    self.collisions += 1
                    self._contacts.append(
                        Contact(self.robots[i], "robot", float(x[i]), float(y[i]), self.tick, self.robots[k])
                    )
                    self._robot_contact[i, k] = self._robot_contact[k, i] = True
            sub_blocked = sub_blocked | touching.any(axis=1)
        if not sub_blocked.any():
            return blocked
        out = np.zeros(self.n, dtype=bool) if blocked is None else blocked.copy()
        out[idx] = sub_blocked
        return out

    def _update_gaps(self) -> None:
        """Clearances at the current poses: they end contact events and feed the next tick's broad phase."""
        x, y = self.pose[:, 0], self.pose[:, 1]
        if self.world_model.n_obstacles:
            self._gap_obs = self.world_model.clearance(x, y, self.body_radius_m)
            self._obs_contact &= self._gap_obs <= self.contact_release_m[:, None]
        if self.n > 1:
            self._dist_rr = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
            r = self.body_radius_m
            self._robot_contact &= self._dist_rr <= r[:, None] + r[None, :] + self.contact_release_m[:, None]

    def _run_overs(self, x0: np.ndarray, y0: np.ndarray, phi0: np.ndarray) -> None:
        mines = self.world_model.mine_xy
        if not len(mines):
            return
        x1, y1, phi1 = self.pose[:, 0], self.pose[:, 1], self.pose[:, 2]
        mx, my = mines[:, 0], mines[:, 1]
        # a mine counts once per pass: it stays under a robot until it is `contact_release_m` clear of the body
        # and wheels (a body standing at a mine's edge and turning moves by a fraction of a millimetre, and each
        # such wobble over the edge counted as another run-over)
        release = self.contact_release_m[:, None]
        d_body = points_to_chords(mx, my, x0, y0, x1, y1)
        under = d_body <= self.body_radius_m[:, None]
        near = d_body <= self.body_radius_m[:, None] + release
        half_axle = self.params.wheel_separation_m / 2.0
        if np.all(half_axle + self.wheel_half_width_m <= self.body_radius_m):
            sides: tuple[float, ...] = ()  # the wheels are inside the body's disc: it covers them
        else:
            sides = (1.0, -1.0)
        for side in sides:  # the wheels' contact points, +-d/2 along the axle
            ox0, oy0 = -np.sin(phi0) * half_axle * side, np.cos(phi0) * half_axle * side
            ox1, oy1 = -np.sin(phi1) * half_axle * side, np.cos(phi1) * half_axle * side
            d = points_to_chords(mx, my, x0 + ox0, y0 + oy0, x1 + ox1, y1 + oy1)
            under |= d <= self.wheel_half_width_m[:, None]
            near |= d <= self.wheel_half_width_m[:, None] + release
        new = under & ~self._under_robot
        if new.any():
            for i, k in zip(*np.nonzero(new), strict=True):
                self.mines_run_over += 1
                self._contacts.append(
                    Contact(self.robots[i], "mine", float(mx[k]), float(my[k]), self.tick, f"mine:{k}")
                )
        self._under_robot = under | (self._under_robot & near)

    def _sense(self, draws: np.ndarray) -> None:
        """Every range sensor, from the body's edge (body_radius_m) at its mount angle, and its faults."""
        if not len(self.sens_robot):
            return
        r = self.sens_robot
        x, y, phi = self.pose[r, 0], self.pose[r, 1], self.pose[r, 2]
        theta = phi + self.sens_mount
        rad = self.body_radius_m[r]
        ox, oy = x + rad * np.cos(theta), y + rad * np.sin(theta)
        bodies = np.column_stack([self.pose[:, 0], self.pose[:, 1], self.body_radius_m])
        circles = np.vstack([self.world_model.circle_xyr, bodies])
        true = cone_ranges(
            ox, oy, theta, self.sens_half, circles, self.world_model.seg_ab, self._circle_mask, self.sens_max
        )
        self._true_ranges = true_ranges(true, self.sens_min, self.sens_max)
        uniform = draws[r, self._drop_col]
        normal = ndtri(np.clip(draws[r, self._noise_col], *_UNIT_OPEN))
        self._ranges = measured_ranges(
            true,
            range_min_m=self.sens_min,
            range_max_m=self.sens_max,
            noise_m=self.sens_noise,
            dropout=self.sens_dropout,
            normal=normal,
            uniform=uniform,
        )

    # ----------------------------------------------------------------------------------------------------------
    # outputs

    def sensor_inputs(self, robot: str) -> tuple[tuple[float, ...], bool]:
        """True ranges (m, 0 = no echo) and whether a mine is under the detector's footprint now (the simavr
        bridge turns these into the firmware's sensor pins)."""
        i = self._index[robot]
        lo, hi = self._sens_first[i], self._sens_first[i + 1]
        ranges = tuple(float(v) for v in self._true_ranges[lo:hi])
        metal = False
        mines = self.world_model.mine_xy
        if len(mines):
            a = self.detector_offset_m[i]
            hx = self.pose[i, 0] + a * math.cos(self.pose[i, 2])
            hy = self.pose[i, 1] + a * math.sin(self.pose[i, 2])
            metal = bool((np.hypot(mines[:, 0] - hx, mines[:, 1] - hy) <= self.detector.radius_m[i]).any())
        return ranges, metal

    def telemetry(self, robot: str) -> Telemetry:
        """What this robot's firmware would report for the tick just done."""
        i = self._index[robot]
        cached = self._telemetry_cache.get(i)
        if cached is not None:
            return cached
        lo, hi = self._sens_first[i], self._sens_first[i + 1]
        counts = self.drive.counts[i]
        t = Telemetry(
            robot=robot,
            tick=self.tick,
            stamp_s=self.time_s,
            wheel_l_radps=float(self._wheel_meas[i, 0]),
            wheel_r_radps=float(self._wheel_meas[i, 1]),
            enc_l=int(counts[0]),
            enc_r=int(counts[1]),
            enc_errors=0,
            ranges_m=tuple(float(v) for v in self._ranges[lo:hi]),
            metal=bool(self._metal[i]),
            metal_level=float(self._level[i]),
            battery_v=float(self._battery[i]),
            watchdog_tripped=bool(self._tripped[i]),
            rejected_lines=0,
            collided=bool(self._collided[i]),
        )
        self._telemetry_cache[i] = t
        return t

    def telemetries(self) -> list[Telemetry]:
        """Every robot's telemetry for the tick just done, in scenario order."""
        return [self.telemetry(r) for r in self.robots]

    def truth(self) -> SimTruth:
        """Ground truth for the viewer and the score (never for the agents)."""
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
            late_commands=self.late_commands,
            rejected_commands=self.rejected_commands,
        )

    def world(self) -> SimWorld:
        """The true mines and obstacle outlines (static)."""
        return SimWorld(
            mines=tuple((float(mx), float(my)) for mx, my in self.world_model.mine_xy),
            obstacles=self.world_model.outlines(),
        )

    def contacts(self) -> list[Contact]:
        """Every collision and run-over so far, in the order they happened."""
        return list(self._contacts)

    def state_digest(self) -> bytes:
        """A hash of the whole state and every robot's telemetry, for determinism tests."""
        h = hashlib.sha256()
        h.update(self.tick.to_bytes(8, "little"))
        for arr in (
            self.pose,
            self.drive.speed_pct,
            self.drive.angle_rad,
            self.drive.integral,
            self.drive.history,
            self.drive.charge_used_ah,
            self.detector.detected,
            self._under_robot,
        ):
            h.update(np.ascontiguousarray(arr).tobytes())
        h.update(repr((self.collisions, self.mines_run_over, self.rejected_commands)).encode())
        for t in self.telemetries():
            h.update(t.encode())
        return h.digest()
