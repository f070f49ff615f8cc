"""Boustrophedon lanes of the detector point h over the free field, and work packages made of them.

Pure numpy. A lane is a straight segment that point h (the detector, `a` metres ahead of the axle) follows with the
robot heading along the lane, so the detector leads and the body trails over ground already swept. A lane is
feasible where the body disc (radius body_radius_m + margin_m around the axle h - a*dir) keeps clear of every
known obstacle and inside the field border.

Coverage choice (stated, see docs): lanes run along the longer side of the field. Because the detector leads the
body by `a`, a lane swept in +x reaches the right border but starts `a + c` from the left one; the piece that only
the opposite heading reaches is covered by short "cap" lanes in the opposite direction (the greedy filler below),
so both side borders are swept with the detector leading toward them. The bands along the two borders parallel
to the lanes (and the slivers beside obstacles) that no lane heading reaches with the body clear are unreachable:
`LanePlanner.reachable_mask()` excludes them from the coverage denominator and `report()` states their area.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from shared.geometry import Shape
from shared.kinematics import RobotProfile


@dataclass(frozen=True)
class Lane:
    """A straight path of point h, from (x0, y0) to (x1, y1), metres; the robot heads from start to end."""

    x0: float
    y0: float
    x1: float
    y1: float

    @property
    def length_m(self) -> float:
        return math.hypot(self.x1 - self.x0, self.y1 - self.y0)

    @property
    def start(self) -> tuple[float, float]:
        return (self.x0, self.y0)

    @property
    def end(self) -> tuple[float, float]:
        return (self.x1, self.y1)

    @property
    def heading_rad(self) -> float:
        return math.atan2(self.y1 - self.y0, self.x1 - self.x0)

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.x0, self.y0, self.x1, self.y1)


@dataclass(frozen=True)
class LaneParams:
    """Geometry of the sweep, metres: all from the robot profile and the mission."""

    spacing_m: float  # distance between neighbouring lanes = (swath - overlap) / passes
    detector_radius_m: float
    detector_offset_m: float  # a
    body_radius_m: float
    margin_m: float = 0.022  # extra clearance of the body beyond its radius
    confirm_margin_m: float = 0.005  # a confirm look's half pass stops the body's front this short of the candidate
    look_coast_m: float = 0.005  # and allows for this much coasting after the stop
    step_m: float = 0.0025  # sampling step along a lane for the clearance checks (< margin_m)
    sweep_radius_m: float = 0.0  # half the band a lane sweeps whole (0: the detector's radius; wider with a
    # swing, RobotProfile.lane_swath_m)

    @property
    def band_m(self) -> float:
        """Half the band one lane sweeps: what reach, end caps and slivers are planned with."""
        return self.sweep_radius_m if self.sweep_radius_m > 0 else self.detector_radius_m

    @classmethod
    def from_profile(
        cls, profile: RobotProfile, lane_overlap_m: float, margin_m: float = 0.022, *, passes: int = 1
    ) -> LaneParams:
        """Lanes the lane swath less the overlap apart, divided by `passes` (the mission's detector passes over
        each point: two puts every point under two lanes' footprints)."""
        spacing = (profile.lane_swath_m - lane_overlap_m) / max(1, passes)
        if spacing <= 0:
            raise ValueError(
                f"lane overlap {lane_overlap_m} m must be less than the swath {profile.lane_swath_m} m"
            )
        return cls(
            spacing_m=spacing,
            detector_radius_m=profile.detector_radius_m,
            detector_offset_m=profile.detector_offset_m,
            body_radius_m=profile.body_radius_m,
            margin_m=margin_m,
            confirm_margin_m=profile.confirm_margin_m,
            look_coast_m=profile.look_coast_m,
            step_m=min(margin_m / 2, profile.detector_radius_m / 4),
            sweep_radius_m=profile.lane_swath_m / 2.0,
        )

    @property
    def clearance_m(self) -> float:
        """Distance the axle must keep from obstacles and the border."""
        return self.body_radius_m + self.margin_m


@dataclass(frozen=True)
class WorkPackage:
    """A few adjacent lanes swept in order by one robot."""

    package_id: int
    lanes: tuple[Lane, ...]

    @property
    def start(self) -> tuple[float, float]:
        return self.lanes[0].start

    @property
    def end(self) -> tuple[float, float]:
        return self.lanes[-1].end

    @property
    def sweep_length_m(self) -> float:
        return float(sum(ln.length_m for ln in self.lanes))

    @property
    def length_m(self) -> float:
        """Lanes plus the straight transits between them."""
        transit = sum(
            math.hypot(b.x0 - a.x1, b.y0 - a.y1) for a, b in zip(self.lanes[:-1], self.lanes[1:], strict=True)
        )
        return self.sweep_length_m + transit


@dataclass
class LanePlan:
    """The result of planning: packages, plus what is and is not reachable."""

    packages: list[WorkPackage]
    reachable: np.ndarray  # bool (rows, cols), row 0 = lowest y: free cells some lane heading can sweep
    free: np.ndarray  # bool (rows, cols): cells not in a known obstacle
    unreachable_m2: float
    uncoverable_cells: int  # reachable cells the greedy filler could not cover (0 normally)
    report: dict = field(default_factory=dict)

    @property
    def lanes(self) -> list[Lane]:
        return [ln for p in self.packages for ln in p.lanes]


class LanePlanner:
    """Lanes over one field with its known obstacles, for one robot geometry.

    Grid convention (shared with CoverageGrid and MineMap): cell (i, j) has its centre at
    (x0 + (j + 0.5) cell, y0 + (i + 0.5) cell); row 0 is the lowest y.
    """

    def __init__(
        self,
        bounds: tuple[float, float, float, float],
        cell_m: float,
        obstacles: Sequence[Shape],
        params: LaneParams,
        axis: str | None = None,
    ):
        self.bounds = tuple(float(b) for b in bounds)
        self.cell_m = float(cell_m)
        self.obstacles = tuple(obstacles)
        self.params = params
        x0, y0, x1, y1 = self.bounds
        self.axis = axis or ("x" if (x1 - x0) >= (y1 - y0) else "y")
        if self.axis not in ("x", "y"):
            raise ValueError(f"axis must be 'x' or 'y', got {axis!r}")
        self.cols = int(round((x1 - x0) / cell_m))
        self.rows = int(round((y1 - y0) / cell_m))
        self.xc = x0 + (np.arange(self.cols) + 0.5) * cell_m
        self.yc = y0 + (np.arange(self.rows) + 0.5) * cell_m
        self._grids: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._reach: np.ndarray | None = None

    # ---- geometry -------------------------------------------------------------------------------------------

    def with_obstacle(self, shape: Shape) -> LanePlanner:
        """The same planner with one more (discovered) obstacle."""
        return self.with_obstacles([shape])

    def with_obstacles(self, shapes: Sequence[Shape]) -> LanePlanner:
        """The same planner with more obstacles (discovered ones, or detected mines' keep-outs)."""
        return LanePlanner(self.bounds, self.cell_m, (*self.obstacles, *shapes), self.params, self.axis)

    def clearance(self, x, y) -> np.ndarray:
        """Distance (m) from axle positions to the nearest obstacle or the field border (<= 0 outside)."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        x0, y0, x1, y1 = self.bounds
        d = np.minimum(np.minimum(x - x0, x1 - x), np.minimum(y - y0, y1 - y))
        for o in self.obstacles:
            d = np.minimum(d, o.distance(x, y))
        return d

    def h_feasible(self, hx, hy, dx: float, dy: float) -> np.ndarray:
        """True where point h can be with the robot heading (dx, dy) (unit) and its body clear."""
        a = self.params.detector_offset_m
        return (
            self.clearance(np.asarray(hx) - a * dx, np.asarray(hy) - a * dy) >= self.params.clearance_m - 1e-9
        )

    def _dirs(self) -> tuple[tuple[float, float], tuple[float, float]]:
        return ((1.0, 0.0), (-1.0, 0.0)) if self.axis == "x" else ((0.0, 1.0), (0.0, -1.0))

    def grids(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(free, feasible_forward, feasible_backward) bool grids at the cell centres (h positions)."""
        if self._grids is None:
            gx, gy = np.meshgrid(self.xc, self.yc)
            free = np.ones(gx.shape, dtype=bool)
            for o in self.obstacles:
                free &= ~o.contains(gx, gy)
            (fx, fy), (bx, by) = self._dirs()
            self._grids = (free, self.h_feasible(gx, gy, fx, fy), self.h_feasible(gx, gy, bx, by))
        return self._grids

    def reachable_with(self, keepouts: Sequence[Shape]) -> np.ndarray:
        """`reachable_mask`, less the cells beside `keepouts` (detected mines) that no lane along either axis
        reaches with the body clear of them (cells the lanes along the sweep's axis do not reach stay out)."""
        base = self.reachable_mask()
        if not keepouts:
            return base
        along = self.with_obstacles(keepouts)
        return base & (along.reachable_mask() | along.across().reachable_mask())

    def reachable_mask(self) -> np.ndarray:
        """Free cells within the detector radius of some h a lane (either heading) can put there (computed
        once per planner, whose obstacles do not change; read-only)."""
        if self._reach is None:
            free, hf, hb = self.grids()
            h = _with_neighbour(hf, self.axis) | _with_neighbour(hb, self.axis)
            if h.any():
                dist = ndimage.distance_transform_edt(~h) * self.cell_m
                reach = free & (dist <= self.params.band_m + 1e-9)
            else:
                reach = np.zeros_like(free)
            reach.setflags(write=False)
            self._reach = reach
        return self._reach

    # ---- lanes ----------------------------------------------------------------------------------------------

    def _lane(self, u0: float, u1: float, v: float) -> Lane:
        return Lane(u0, v, u1, v) if self.axis == "x" else Lane(v, u0, v, u1)

    def _frame(self) -> tuple[float, float, float, float]:
        """(u_lo, u_hi, v_lo, v_hi): along-lane and across-lane extents of the field."""
        x0, y0, x1, y1 = self.bounds
        return (x0, x1, y0, y1) if self.axis == "x" else (y0, y1, x0, x1)

    def row_positions(self) -> np.ndarray:
        """Across-lane coordinates of the regular rows, evenly spread with spacing <= params.spacing_m."""
        _, _, v0, v1 = self._frame()
        c = self.params.clearance_m
        lo, hi = v0 + c, v1 - c
        if hi < lo:
            return np.zeros(0)
        n = int(math.ceil((hi - lo) / self.params.spacing_m - 1e-9)) + 1
        return np.linspace(lo, hi, n) if n > 1 else np.array([(lo + hi) / 2])

    def row_segments(self, v: float, forward: bool) -> list[tuple[float, float]]:
        """Feasible intervals (u_start, u_end) along the row at v, ordered in the heading's direction."""
        u0, u1, _, _ = self._frame()
        n = int(math.ceil((u1 - u0) / self.params.step_m)) + 1
        us = np.linspace(u0, u1, n)
        (fx, fy), (bx, by) = self._dirs()
        dx, dy = (fx, fy) if forward else (bx, by)
        if self.axis == "x":
            ok = self.h_feasible(us, np.full_like(us, v), dx, dy)
        else:
            ok = self.h_feasible(np.full_like(us, v), us, dx, dy)
        segs = [(float(us[a]), float(us[b - 1])) for a, b in _runs(ok)]
        segs = [(a, b) for a, b in segs if b > a]
        if forward:
            return segs
        return [(b, a) for a, b in reversed(segs)]

    def regular_rows(self) -> list[list[Lane]]:
        """One list of lanes per regular row, headings alternating (row 0 forward)."""
        rows = []
        for k, v in enumerate(self.row_positions()):
            rows.append(
                [self._lane(a, b, float(v)) for a, b in self.row_segments(float(v), forward=k % 2 == 0)]
            )
        return rows

    def fill(
        self, target: np.ndarray, *, min_gain_cells: int = 1, max_lanes: int = 10_000
    ) -> tuple[list[Lane], int]:
        """Greedy cover of the `target` cells (bool grid) by lanes on cell-centre rows, either heading.

        Each step takes the feasible run (row, heading) whose footprint covers most still-uncovered target
        cells, trimmed to the cells it covers. Returns (lanes, target cells left uncovered).
        """
        lanes, left = self.fill_mask(target, min_gain_cells=min_gain_cells, max_lanes=max_lanes)
        return lanes, int(left.sum())

    def across(self) -> LanePlanner:
        """The same field with lanes along the other axis."""
        return LanePlanner(self.bounds, self.cell_m, self.obstacles, self.params, "y" if self.axis == "x" else "x")

    def fill_mask(
        self, target: np.ndarray, *, min_gain_cells: int = 1, max_lanes: int = 10_000
    ) -> tuple[list[Lane], np.ndarray]:
        """`fill`, returning the target cells left uncovered as a grid."""
        free, hf, hb = self.grids()
        tgt = target.copy() if self.axis == "x" else target.T.copy()
        feas = [hf, hb] if self.axis == "x" else [hf.T, hb.T]
        nv, nu = tgt.shape
        r_cells = self.params.band_m / self.cell_m
        kr = int(math.floor(r_cells + 1e-9))
        dvs = np.arange(-kr, kr + 1)
        widths = np.floor(np.sqrt(np.maximum(r_cells**2 - dvs.astype(float) ** 2, 0.0)) + 1e-9).astype(int)
        # candidates: maximal feasible runs on rows near target cells
        rows_near = np.flatnonzero(
            ndimage.binary_dilation(tgt.any(axis=1), iterations=kr) if kr > 0 else tgt.any(1)
        )
        cand = []  # (v index, a, b, forward)
        for fwd, fm in ((True, feas[0]), (False, feas[1])):
            for vi in rows_near:
                for a, b in _runs(fm[vi]):
                    if b - a >= 2:  # a lane needs a length to have a heading
                        cand.append((vi, a, b - 1, fwd))
        if not cand:
            return [], (tgt if self.axis == "x" else tgt.T).copy()
        c = np.array([(v, a, b) for v, a, b, _ in cand], dtype=np.int64)
        fwd_arr = np.array([f for *_, f in cand], dtype=bool)
        lanes: list[Lane] = []
        u_lo, _, v_lo, _ = self._frame()
        while len(lanes) < max_lanes:
            pref = np.zeros((nv + 2 * kr, nu + 1), dtype=np.int64)
            pref[kr : kr + nv, 1:] = np.cumsum(tgt, axis=1)
            vv = c[:, 0:1] + dvs[None, :] + kr  # padded row index
            lo = np.clip(c[:, 1:2] - widths[None, :], 0, nu)
            hi = np.clip(c[:, 2:3] + widths[None, :] + 1, 0, nu)
            score = (pref[vv, hi] - pref[vv, lo]).sum(axis=1)
            best = int(np.argmax(score))
            if score[best] < max(min_gain_cells, 1):
                break
            vi, a, b = (int(t) for t in c[best])
            # cells covered by this run: trim the run to their along-lane extent
            umin, umax = nu, -1
            covered = []
            for dv, w in zip(dvs, widths, strict=True):
                r = vi + dv
                if not 0 <= r < nv:
                    continue
                lo_u, hi_u = max(a - w, 0), min(b + w, nu - 1)
                idx = np.flatnonzero(tgt[r, lo_u : hi_u + 1]) + lo_u
                if idx.size:
                    umin, umax = min(umin, int(idx[0])), max(umax, int(idx[-1]))
                    covered.append((r, idx))
            ta, tb = min(max(a, umin), b), max(min(b, umax), a)
            if tb <= ta:  # a one-cell lane: widen within the run (at least two cells) so it has a heading
                ta, tb = (ta, ta + 1) if ta < b else (ta - 1, ta)
            for r, idx in covered:
                tgt[r, idx] = False
            ua = u_lo + (ta + 0.5) * self.cell_m
            ub = u_lo + (tb + 0.5) * self.cell_m
            v = v_lo + (vi + 0.5) * self.cell_m
            lanes.append(self._lane(ua, ub, v) if fwd_arr[best] else self._lane(ub, ua, v))
        return lanes, (tgt if self.axis == "x" else tgt.T).copy()

    def split(self, lanes: Sequence[Lane], shape: Shape) -> list[Lane]:
        """The lanes with the pieces removed where the body would touch `shape` (an obstacle found in the sweep)."""
        return split_lanes(lanes, shape, self.params)

    # ---- the plan -------------------------------------------------------------------------------------------

    def plan(
        self, n_robots: int = 1, *, packages_per_robot: int = 3, fill_gaps: bool = True, first_id: int = 0
    ) -> LanePlan:
        """Regular rows, grouped into packages, plus filler lanes (end caps, slivers) in their packages."""
        free, _, _ = self.grids()
        reachable = self.reachable_mask()
        rows = self.regular_rows()
        main = [ln for row in rows for ln in row]
        uncovered = 0
        fill_lanes: list[Lane] = []
        if fill_gaps:
            swept = footprint_mask(main, self.bounds, self.cell_m, self.params.band_m)
            fill_lanes, uncovered = self.fill(reachable & ~swept)
        packages = group_packages(
            rows,
            fill_lanes,
            n_packages=max(1, n_robots * packages_per_robot),
            axis=self.axis,
            first_id=first_id,
        )
        unreach = float((free & ~reachable).sum()) * self.cell_m**2
        report = {
            "axis": self.axis,
            "rows": len(rows),
            "lanes": len(main) + len(fill_lanes),
            "fill_lanes": len(fill_lanes),
            "sweep_length_m": float(sum(ln.length_m for ln in main + fill_lanes)),
            "free_m2": float(free.sum()) * self.cell_m**2,
            "reachable_m2": float(reachable.sum()) * self.cell_m**2,
            "unreachable_m2": unreach,
            "unreachable_reason": "border bands parallel to the lanes and slivers beside obstacles where no lane "
            "heading puts the detector with the body clear",
            "uncoverable_cells": uncovered,
            "packages": len(packages),
        }
        return LanePlan(packages, reachable, free, unreach, uncovered, report)

    def gap_packages(
        self, target: np.ndarray, *, first_id: int, max_length_m: float = 3.0, min_gain_cells: int = 1,
        parts: int = 1, keepouts: Sequence[Shape] = (),
    ):
        """Work packages that sweep the `target` cells (coverage gaps): (packages, cells left uncoverable).

        The lanes keep the body clear of `keepouts` (detected mines) as of obstacles, and what no lane along
        the sweep's axis reaches is tried across it (the ground beside a mine, seen from the side). With `parts`
        robots to share them, packages are at most 1/parts of the whole (not under 0.5 m), so that one robot
        does not sweep every gap alone."""
        along = self.with_obstacles(keepouts)
        lanes, rest = along.fill_mask(target, min_gain_cells=min_gain_cells)
        more, rest = along.across().fill_mask(rest, min_gain_cells=min_gain_cells)
        lanes, left = lanes + more, int(rest.sum())
        total = sum(ln.length_m for ln in lanes)
        limit = min(max_length_m, max(0.5, total / max(1, parts)))
        return chain_packages(lanes, first_id=first_id, max_length_m=limit), left


def _with_neighbour(m: np.ndarray, axis: str) -> np.ndarray:
    """Feasible cells with a feasible neighbour along the lanes (a lane needs two cells to have a heading)."""
    ax = 1 if axis == "x" else 0
    nb = np.zeros_like(m)
    sl_a = [slice(None)] * 2
    sl_b = [slice(None)] * 2
    sl_a[ax], sl_b[ax] = slice(1, None), slice(None, -1)
    nb[tuple(sl_a)] |= m[tuple(sl_b)]
    nb[tuple(sl_b)] |= m[tuple(sl_a)]
    return m & nb


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open index ranges [a, b) of the True runs of a 1-D bool array."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    d = np.flatnonzero(np.diff(m.astype(np.int8)))
    return list(zip(d[0::2].tolist(), d[1::2].tolist(), strict=True))


def split_lanes(lanes: Sequence[Lane], shape: Shape, params: LaneParams) -> list[Lane]:
    """Cut each lane where its body (axle = h - a*dir) would come within clearance_m of `shape`."""
    out: list[Lane] = []
    a = params.detector_offset_m
    for ln in lanes:
        length = ln.length_m
        if length == 0:
            continue
        dx, dy = (ln.x1 - ln.x0) / length, (ln.y1 - ln.y0) / length
        n = int(math.ceil(length / params.step_m)) + 1
        t = np.linspace(0.0, length, n)
        hx, hy = ln.x0 + t * dx, ln.y0 + t * dy
        ok = shape.distance(hx - a * dx, hy - a * dy) >= params.clearance_m
        if ok.all():
            out.append(ln)
            continue
        for s, e in _runs(ok):
            if t[e - 1] > t[s]:
                out.append(Lane(float(hx[s]), float(hy[s]), float(hx[e - 1]), float(hy[e - 1])))
    return out


def footprint_mask(
    lanes: Sequence[Lane], bounds: tuple[float, float, float, float], cell_m: float, radius_m: float
) -> np.ndarray:
    """Cells (row 0 = lowest y) whose centre lies within radius_m of some lane."""
    from services.coordinator.coverage import mark_segments  # one rasteriser for lanes and coverage

    x0, y0, x1, y1 = bounds
    grid = np.zeros((int(round((y1 - y0) / cell_m)), int(round((x1 - x0) / cell_m))), dtype=bool)
    if lanes:
        seg = np.array([ln.as_tuple() for ln in lanes], dtype=float)
        mark_segments(grid, (x0, y0), cell_m, seg, radius_m)
    return grid


def _order_nearest(start: tuple[float, float], lanes: list[Lane]) -> list[Lane]:
    """Lanes in nearest-next order from `start` (Euclidean from the current end to the next start)."""
    left = list(lanes)
    out = []
    px, py = start
    while left:
        k = min(range(len(left)), key=lambda i: math.hypot(left[i].x0 - px, left[i].y0 - py))
        ln = left.pop(k)
        out.append(ln)
        px, py = ln.x1, ln.y1
    return out


def group_packages(
    rows: list[list[Lane]], fill: Sequence[Lane], *, n_packages: int, axis: str, first_id: int = 0
) -> list[WorkPackage]:
    """Consecutive rows (boustrophedon, as planned) in about `n_packages` packages; filler lanes join the
    package whose rows are nearest across the lanes, appended in nearest-next order."""
    rows = [r for r in rows if r]
    if not rows and not fill:
        return []
    if not rows:
        return chain_packages(list(fill), first_id=first_id)
    per = max(1, len(rows) // max(1, n_packages))
    groups = [rows[i : i + per] for i in range(0, len(rows), per)]
    # a short remainder joins the previous package
    if len(groups) > 1 and len(groups[-1]) < max(1, per // 2):
        groups[-2] = groups[-2] + groups[-1]
        groups.pop()

    def across(ln: Lane) -> float:
        return ln.y0 if axis == "x" else ln.x0

    centres = np.array([np.mean([across(r[0]) for r in g]) for g in groups])
    extra: list[list[Lane]] = [[] for _ in groups]
    for ln in fill:
        extra[int(np.argmin(np.abs(centres - across(ln))))].append(ln)
    out = []
    for k, (g, ex) in enumerate(zip(groups, extra, strict=True)):
        out.append(WorkPackage(first_id + k, tuple(insert_cheapest([ln for r in g for ln in r], ex))))
    return out


def _hop(a: tuple[float, float], b: tuple[float, float]) -> float:
    return math.hypot(b[0] - a[0], b[1] - a[1])


def insert_cheapest(route: Sequence[Lane], extra: Sequence[Lane]) -> list[Lane]:
    """Each extra lane (an end cap, a sliver) put where it adds the least travel to the route (cheapest
    insertion): a row's end cap lands next to its row instead of after the package's last row, which would
    send the robot back across the whole field for it."""
    out = list(route)
    # the longest first: they constrain the route most
    for ln in sorted(extra, key=lambda e: -e.length_m):
        if not out:
            out.append(ln)
            continue
        best_k, best = 0, _hop(ln.end, out[0].start)  # before the first lane
        for k in range(1, len(out) + 1):
            prev = out[k - 1]
            if k == len(out):
                add = _hop(prev.end, ln.start)
            else:
                nxt = out[k]
                add = _hop(prev.end, ln.start) + _hop(ln.end, nxt.start) - _hop(prev.end, nxt.start)
            if add < best:
                best_k, best = k, add
        out.insert(best_k, ln)
    return out


def chain_packages(lanes: Sequence[Lane], *, first_id: int, max_length_m: float = 3.0) -> list[WorkPackage]:
    """Loose lanes (gap fillers) chained nearest-next and cut into packages of at most max_length_m each."""
    left = list(lanes)
    out: list[WorkPackage] = []
    while left:
        ordered = _order_nearest(left[0].start, left)
        cur: list[Lane] = []
        for ln in ordered:
            if cur and WorkPackage(0, (*cur, ln)).length_m > max_length_m:
                break
            cur.append(ln)
        out.append(WorkPackage(first_id + len(out), tuple(cur)))
        taken = set(map(id, cur))
        left = [ln for ln in ordered if id(ln) not in taken]
    return out


def look_overshoot_m(p: LaneParams, uncertainty_m: float = 0.0) -> float:
    """How far past the candidate a half pass may bring point h: the body's front then stops the margin short
    of a mine `uncertainty_m` nearer than the candidate, after coasting (negative: h stops short of it). The
    footprint reaches past the candidate by this plus its radius."""
    return min(p.detector_radius_m,
               p.detector_offset_m - p.body_radius_m - p.confirm_margin_m - p.look_coast_m - uncertainty_m)


def confirm_lane(
    planner: LanePlanner,
    x: float,
    y: float,
    heading_rad: float,
    *,
    approach_m: float | None = None,
    uncertainty_m: float = 0.0,
) -> Lane | None:
    """A short lane that brings the detector up to (x, y) heading `heading_rad` and stops there (a half pass:
    the body must never cross a suspected mine, so no look can pass fully over one).

    It ends with h at the candidate plus (a - body_radius - margin - coast - uncertainty_m), so the body's front
    stops the margin short of a mine `uncertainty_m` nearer than the candidate, after coasting, even if the
    detector misses it. None if the body cannot approach from there.
    """
    p = planner.params
    length = approach_m if approach_m is not None else 2.0 * p.detector_radius_m + p.spacing_m
    dx, dy = math.cos(heading_rad), math.sin(heading_rad)
    overshoot = look_overshoot_m(p, uncertainty_m)
    t = np.linspace(-length, overshoot, max(2, int(math.ceil(abs(length + overshoot) / p.step_m)) + 1))
    hx, hy = x + t * dx, y + t * dy
    if not planner.h_feasible(hx, hy, dx, dy).all():
        return None
    return Lane(float(hx[0]), float(hy[0]), float(hx[-1]), float(hy[-1]))
