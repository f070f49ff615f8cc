"""The fused mine map: a log-odds grid over the field updated by every detector reading, mine candidates and
their confirmation, and obstacle records merged from range-sensor reports.

Pure numpy/scipy (no I/O, no clock). Sensor model (SPEC 1): the detector sees a mine under its footprint with
probability pd per pass and raises false alarms at `false_alarm_per_m` per metre swept. A reading taken after the
detector moved `step_m` is one of k = 2r / step readings of a pass over a point, so per reading
    pd_r = 1 - (1 - pd)^(step / 2r)          (k readings together detect with probability pd)
    pf_r = 1 - exp(-false_alarm_per_m * step)
and every cell in the footprint gets log(pd_r / pf_r) on a hit (`add_detection`), log((1 - pd_r) / (1 - pf_r))
on a miss (`add_miss`, `add_readings`). The mission's misses (`add_miss_pass`) count passes instead: a cell gets
a whole pass's miss as it comes under the footprint, and nothing while it stays there, as the simulator's
detector draws pd once per pass; a pass that reached a cell at the footprint's rim counts as one over its
middle (with a share per reading, a false alarm's own looks, which stop short of it, left it a candidate).

Channels, so no evidence counts twice: misses come from the pose stream (`add_miss_pass`, lossy and frequent),
hits come from Detection messages (`add_detection`, reliable, idempotent on (robot, seq)).

Candidate lifecycle: cells above candidate_p cluster (scipy.ndimage.label) into a candidate at the weighted
centroid; a candidate seen by one look needs a second look; it is confirmed when two looks hit it and its
probability is at least confirm_p, rejected when its probability falls below reject_p (a second look that saw
nothing), and a rejected one that is hit again is a candidate again. Confirmed is final. A hit where the map
holds no candidate (the misses of the passes over it before outweigh it) is recorded as rejected at once, so the
robot that reported it knows the fleet weighed it. A look is a pass of a
detector over the candidate, and each detection is one: an agent reports metal once per pass (it stops at the
first reading and backs off, reporting nothing while it does), so a robot's pass again over a mine it has just
found (services/robot_agent/agent.py, `_start_own_look`) is a look as another robot's would be.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import msgpack
import numpy as np
from scipy import ndimage

from shared import _cells
from shared.geometry import Circle
from shared.kinematics import RobotProfile
from shared.messages import MineRecord, ObstacleRecord


@dataclass(frozen=True)
class DetectorModel:
    """The metal detector: probability of detection per pass, false alarms per metre, footprint radius (m)."""

    pd: float = 0.9
    false_alarm_per_m: float = 0.05
    radius_m: float = 0.025
    step_m: float = 0.0122  # nominal distance between readings: safe sweep speed x control period

    @classmethod
    def from_profile(cls, profile: RobotProfile, step_m: float | None = None) -> DetectorModel:
        step = step_m if step_m is not None else profile.safe_sweep_speed_mps() * profile.control_period_s
        return cls(profile.detector_pd, profile.detector_false_alarm_per_m, profile.detector_radius_m, step)

    def reading_probs(self, step_m: float | None = None) -> tuple[float, float]:
        """(pd_r, pf_r) of one reading after the detector moved step_m metres."""
        step = self.step_m if step_m is None else step_m
        frac = min(1.0, max(step, 0.0) / (2.0 * self.radius_m))
        pd_r = 1.0 - (1.0 - self.pd) ** frac
        pf_r = 1.0 - math.exp(-self.false_alarm_per_m * max(step, 0.0))
        return pd_r, pf_r

    def hit_logodds(self, step_m: float | None = None) -> float:
        pd_r, pf_r = self.reading_probs(step_m)
        if pd_r <= 0.0:
            return 0.0
        return math.log(pd_r / max(pf_r, 1e-12))

    def miss_logodds(self, step_m: float | None = None) -> float:
        pd_r, pf_r = self.reading_probs(step_m)
        return math.log((1.0 - pd_r) / (1.0 - pf_r))

    def pass_miss_logodds(self) -> float:
        """A whole pass that saw nothing: log((1 - pd) / (1 - pf)), pf the false alarms' probability over the
        footprint's length (`MineMap.add_miss_pass`)."""
        pf = 1.0 - math.exp(-self.false_alarm_per_m * 2.0 * self.radius_m)
        return math.log((1.0 - self.pd) / (1.0 - pf))


@dataclass(frozen=True)
class MapParams:
    """Thresholds of the mine map (probabilities 0..1, distances in metres)."""

    prior_p: float = 0.01  # prior probability of a mine in a cell
    candidate_p: float = 0.5
    confirm_p: float = 0.95
    reject_p: float = 0.5
    looks_to_confirm: int = 2
    match_radius_m: float | None = (
        None  # a cluster within this of a candidate is that candidate (default 2 r)
    )
    obstacle_merge_m: float = 0.05  # reports this close to an obstacle record's edge join it


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


@dataclass
class Candidate:
    mine_id: int
    x: float
    y: float
    probability: float
    status: str = "candidate"
    hits: int = 0
    looks: list[tuple[str, float | None]] = field(default_factory=list)  # (robot, heading) per look (detection)

    def record(self) -> MineRecord:
        return MineRecord(
            self.mine_id, self.x, self.y, float(min(max(self.probability, 0.0), 1.0)), self.status, self.hits
        )


@dataclass
class _Obstacle:
    points: list[tuple[float, float, float]]  # (x, y, size_m) per report

    def circle(self) -> tuple[float, float, float]:
        p = np.array(self.points, dtype=float)
        cx, cy = float(p[:, 0].mean()), float(p[:, 1].mean())
        r = float((np.hypot(p[:, 0] - cx, p[:, 1] - cy) + p[:, 2] / 2).max())
        return cx, cy, r


class MineMap:
    """Log-odds mine grid over the field (cell (i, j) centred at (x0 + (j + .5) cell, y0 + (i + .5) cell))."""

    def __init__(
        self,
        bounds: tuple[float, float, float, float],
        cell_m: float,
        detector: DetectorModel,
        params: MapParams | None = None,
    ):
        self.bounds = tuple(float(b) for b in bounds)
        self.cell_m = float(cell_m)
        self.detector = detector
        self.params = params or MapParams()
        x0, y0, x1, y1 = self.bounds
        self.rows = int(round((y1 - y0) / cell_m))
        self.cols = int(round((x1 - x0) / cell_m))
        self.l0 = math.log(self.params.prior_p / (1.0 - self.params.prior_p))
        self.logodds = np.full((self.rows, self.cols), self.l0, dtype=np.float64)
        self.xc = x0 + (np.arange(self.cols) + 0.5) * cell_m
        self.yc = y0 + (np.arange(self.rows) + 0.5) * cell_m
        self.seen: set[tuple[str, int]] = set()
        self.candidates: list[Candidate] = []
        self.obstacles: list[_Obstacle] = []
        self._pending: list[tuple[str, float, float, float | None]] = []  # hits not yet tied to a candidate
        self._changed_obstacles: list[int] = []
        self._dirty = False
        k = int(math.ceil(detector.radius_m / cell_m + 0.5))  # reaches every centre within r of any point
        off = np.arange(-k, k + 1)
        self._sti, self._stj = (a.ravel() for a in np.meshgrid(off, off, indexing="ij"))
        self._miss_cache: dict[float | None, float] = {}
        self._miss_pass = detector.pass_miss_logodds()

    # ---- readings -------------------------------------------------------------------------------------------

    def _disc_box(self, x: float, y: float) -> tuple[int, int, int, int] | None:
        """Rows i0:i1 and columns j0:j1 of the cells the footprint at (x, y) may reach; None off the grid."""
        r = self.detector.radius_m
        c = self.cell_m
        x0, y0 = self.bounds[0], self.bounds[1]
        i0 = max(0, int((y - r - y0) / c))
        i1 = min(self.rows, int((y + r - y0) / c) + 2)
        j0 = max(0, int((x - r - x0) / c))
        j1 = min(self.cols, int((x + r - x0) / c) + 2)
        return None if i0 >= i1 or j0 >= j1 else (i0, i1, j0, j1)

    def _apply_disc(self, x: float, y: float, value: float) -> None:
        box = self._disc_box(x, y)
        if box is None:
            return
        r = self.detector.radius_m
        i0, i1, j0, j1 = box
        dy = self.yc[i0:i1] - y
        dx = self.xc[j0:j1] - x
        inside = (dy * dy)[:, None] + (dx * dx)[None, :] <= r * r + 1e-12
        self.logodds[i0:i1, j0:j1][inside] += value

    def add_miss(self, x: float, y: float, step_m: float | None = None) -> None:
        """One reading without metal with h at (x, y), the detector having moved step_m since the last one."""
        v = self._miss_cache.get(step_m)
        if v is None:
            v = self._miss_cache[step_m] = self.detector.miss_logodds(step_m)
        if v != 0.0:
            self._apply_disc(x, y, v)

    def add_miss_pass(self, x0: float, y0: float, x: float, y: float) -> int:
        """h moved from (x0, y0) to (x, y) and read no metal: every cell that came under the footprint with this
        reading (within r of (x, y), not of (x0, y0)) had a pass over it that saw nothing, and gets a whole
        pass's miss (`DetectorModel.pass_miss_logodds`). That is the simulator's detector and SPEC 1's (the probability of detection is per pass: a mine
        is seen or not as it comes under the footprint). The readings after that, while the cell stays under,
        add nothing: a pass that reached a cell only at the footprint's rim counts as much as one over its
        middle (with `add_miss`'s share per reading the last cells a half pass reaches got a fifth of a pass,
        and a false alarm's looks left it a candidate). Returns the cells updated."""
        box = self._disc_box(x, y)
        if box is None:
            return 0
        i0, i1, j0, j1 = box
        r = self.detector.radius_m
        r2 = r * r + 1e-12
        if self.logodds.flags.c_contiguous and self.logodds.flags.writeable:
            # compiled (shared/_cells.c: these operations, the same bits): one a pose, a coordinator's most
            # frequent call after the coverage's
            return _cells.miss_pass(self.logodds, self.yc, self.xc, i0, i1, j0, j1, float(x0), float(y0), float(x),
                                    float(y), r2, float(self._miss_pass))
        dy, dx = self.yc[i0:i1] - y, self.xc[j0:j1] - x
        dy0, dx0 = self.yc[i0:i1] - y0, self.xc[j0:j1] - x0
        new = ((dy * dy)[:, None] + (dx * dx)[None, :] <= r2) & ((dy0 * dy0)[:, None] + (dx0 * dx0)[None, :] > r2)
        self.logodds[i0:i1, j0:j1][new] += self._miss_pass
        return int(new.sum())

    def add_readings(self, xs, ys, hits, steps_m=None) -> None:
        """Many readings at once (vectorised); hits given here update the grid directly (no Detection record)."""
        xs = np.asarray(xs, dtype=float).ravel()
        ys = np.asarray(ys, dtype=float).ravel()
        hits = np.broadcast_to(np.asarray(hits, dtype=bool), xs.shape)
        if steps_m is None:
            vals = np.where(hits, self.detector.hit_logodds(), self.detector.miss_logodds())
        else:
            steps = np.broadcast_to(np.asarray(steps_m, dtype=float), xs.shape)
            frac = np.clip(steps / (2 * self.detector.radius_m), 0.0, 1.0)
            pd_r = 1.0 - (1.0 - self.detector.pd) ** frac
            pf_r = 1.0 - np.exp(-self.detector.false_alarm_per_m * np.maximum(steps, 0.0))
            with np.errstate(divide="ignore", invalid="ignore"):
                hit_v = np.where(pd_r > 0, np.log(pd_r / np.maximum(pf_r, 1e-12)), 0.0)
            vals = np.where(hits, hit_v, np.log((1.0 - pd_r) / (1.0 - pf_r)))
        self._add_discs(xs, ys, vals)
        if hits.any():
            self._dirty = True

    def _add_discs(self, xs: np.ndarray, ys: np.ndarray, vals: np.ndarray) -> None:
        c = self.cell_m
        x0, y0 = self.bounds[0], self.bounds[1]
        r2 = self.detector.radius_m**2 + 1e-12
        chunk = max(1, 1_000_000 // self._sti.size)
        flat_l = self.logodds.reshape(-1)
        for s in range(0, xs.size, chunk):
            x, y, v = xs[s : s + chunk], ys[s : s + chunk], vals[s : s + chunk]
            ci = np.floor((y - y0) / c).astype(np.int64)[:, None] + self._sti[None, :]
            cj = np.floor((x - x0) / c).astype(np.int64)[:, None] + self._stj[None, :]
            dy = y0 + (ci + 0.5) * c - y[:, None]
            dx = x0 + (cj + 0.5) * c - x[:, None]
            ok = (dx * dx + dy * dy <= r2) & (ci >= 0) & (ci < self.rows) & (cj >= 0) & (cj < self.cols)
            flat = (ci * self.cols + cj)[ok]
            w = np.broadcast_to(v[:, None], ok.shape)[ok]
            flat_l += np.bincount(flat, weights=w, minlength=flat_l.size)

    # ---- detections -----------------------------------------------------------------------------------------

    def add_detection(
        self,
        robot: str,
        seq: int,
        kind: str,
        x: float,
        y: float,
        size_m: float = 0.0,
        *,
        heading_rad: float | None = None,
        step_m: float | None = None,
    ) -> bool:
        """A Detection message; a duplicate (robot, seq) changes nothing and returns False."""
        key = (robot, int(seq))
        if key in self.seen:
            return False
        self.seen.add(key)
        if kind == "metal":
            self._apply_disc(x, y, self.detector.hit_logodds(step_m))
            self._pending.append((robot, float(x), float(y), heading_rad))
            self._dirty = True
        elif kind == "obstacle":
            self._add_obstacle(float(x), float(y), float(size_m))
        else:
            raise ValueError(f"unknown detection kind {kind!r} (known: metal, obstacle)")
        return True

    def _add_obstacle(self, x: float, y: float, size_m: float) -> None:
        gap = self.params.obstacle_merge_m
        near = []
        for k, ob in enumerate(self.obstacles):
            cx, cy, r = ob.circle()
            if math.hypot(x - cx, y - cy) - r - size_m / 2 <= gap:
                near.append(k)
        if not near:
            self.obstacles.append(_Obstacle([(x, y, size_m)]))
            self._changed_obstacles.append(len(self.obstacles) - 1)
            return
        keep = near[0]
        self.obstacles[keep].points.append((x, y, size_m))
        for k in reversed(near[1:]):  # the report joined several records: they are one obstacle
            self.obstacles[keep].points.extend(self.obstacles[k].points)
            del self.obstacles[k]
        self._changed_obstacles = [i for i in self._changed_obstacles if i < len(self.obstacles)]
        self._changed_obstacles.append(keep)

    def pop_changed_obstacles(self) -> list[Circle]:
        """Obstacle records created or grown since the last call, as known circles (to split lanes with)."""
        out = []
        for k in sorted(set(self._changed_obstacles)):
            if k < len(self.obstacles):
                cx, cy, r = self.obstacles[k].circle()
                out.append(Circle(cx, cy, max(r, 1e-3), known=True))
        self._changed_obstacles = []
        return out

    # ---- candidates -----------------------------------------------------------------------------------------

    def _prob_at(self, x: float, y: float) -> float:
        i = min(max(int((y - self.bounds[1]) / self.cell_m), 0), self.rows - 1)
        j = min(max(int((x - self.bounds[0]) / self.cell_m), 0), self.cols - 1)
        w = self.logodds[max(i - 1, 0) : i + 2, max(j - 1, 0) : j + 2]
        return float(_sigmoid(w.mean()))

    def refresh(self) -> None:
        """Recluster after hits, tie new hits to candidates, and move every candidate along its lifecycle."""
        p = self.params
        match = p.match_radius_m if p.match_radius_m is not None else 2.0 * self.detector.radius_m
        if self._dirty:
            thr = math.log(p.candidate_p / (1.0 - p.candidate_p))
            lab, n = ndimage.label(self.logodds > thr, structure=np.ones((3, 3), dtype=bool))
            if n:
                for _, (ii, jj) in sorted(ndimage.value_indices(lab, ignore_value=0).items()):
                    lv = self.logodds[ii, jj]
                    w = np.exp(lv - lv.max())
                    cx = float((self.xc[jj] * w).sum() / w.sum())
                    cy = float((self.yc[ii] * w).sum() / w.sum())
                    cand = self._nearest(cx, cy, match)
                    if cand is None:
                        self.candidates.append(Candidate(self._next_id(), cx, cy, 0.0))
                    else:  # the same candidate, moved to its best estimate
                        cand.x, cand.y = cx, cy
            for robot, x, y, heading in self._pending:
                cand = self._nearest(x, y, match + self.detector.radius_m)
                if cand is None:
                    # a hit the map does not hold a mine for (the misses of the passes over it before outweigh
                    # it): a record of it, rejected, so its finder knows the fleet weighed it (a robot boxed in
                    # by its own keep-out there lifts it after a look again, agent.py); hit again, a candidate
                    cand = Candidate(self._next_id(), x, y, 0.0, status="rejected")
                    self.candidates.append(cand)
                cand.hits += 1
                cand.looks.append((robot, heading))
            self._pending = []
            self._dirty = False
        for cand in self.candidates:
            cand.probability = self._prob_at(cand.x, cand.y)
            if cand.status == "confirmed":
                continue
            if cand.status == "rejected":
                if cand.probability >= p.candidate_p:
                    cand.status = "candidate"
                continue
            if len(cand.looks) >= p.looks_to_confirm and cand.probability >= p.confirm_p:
                cand.status = "confirmed"
            elif cand.probability < p.reject_p:
                cand.status = "rejected"

    def _nearest(self, x: float, y: float, within: float) -> Candidate | None:
        best, bd = None, within
        for c in self.candidates:
            d = math.hypot(c.x - x, c.y - y)
            if d <= bd:
                best, bd = c, d
        return best

    def _next_id(self) -> int:
        return max((c.mine_id for c in self.candidates), default=-1) + 1

    def needs_look(self) -> list[Candidate]:
        """Candidates still open (neither confirmed nor rejected): each wants a confirm pass, ideally by a robot
        not in its `looks` and from another heading."""
        self.refresh()
        return [c for c in self.candidates if c.status == "candidate"]

    def mine_records(self) -> list[MineRecord]:
        self.refresh()
        return [c.record() for c in self.candidates]

    def obstacle_records(self) -> list[ObstacleRecord]:
        out = []
        for ob in self.obstacles:
            cx, cy, r = ob.circle()
            out.append(ObstacleRecord(cx, cy, r))
        return out

    def probability(self) -> np.ndarray:
        return _sigmoid(self.logodds)

    def probability_bytes(self) -> bytes:
        """Mine probability per cell as uint8 (p * 255), row 0 = lowest y, for MapSnapshot.probability_grid."""
        return np.round(self.probability() * 255.0).astype(np.uint8).tobytes()

    # ---- persistence ----------------------------------------------------------------------------------------

    def to_bytes(self) -> bytes:
        """Everything needed to resume: the grid, the (robot, seq) seen, candidates, obstacles, pending hits."""
        return msgpack.packb(
            {
                "shape": [self.rows, self.cols],
                "logodds": self.logodds.astype(np.float64).tobytes(),
                "seen": [[r, s] for r, s in sorted(self.seen)],
                "candidates": [
                    [c.mine_id, c.x, c.y, c.probability, c.status, c.hits, [[r, h] for r, h in c.looks]]
                    for c in self.candidates
                ],
                "obstacles": [[list(p) for p in ob.points] for ob in self.obstacles],
                "pending": [list(p) for p in self._pending],
            },
            use_bin_type=True,
        )

    @classmethod
    def from_bytes(
        cls,
        data: bytes,
        bounds: tuple[float, float, float, float],
        cell_m: float,
        detector: DetectorModel,
        params: MapParams | None = None,
    ) -> MineMap:
        m = cls(bounds, cell_m, detector, params)
        d = msgpack.unpackb(data, raw=False)
        if list(d["shape"]) != [m.rows, m.cols]:
            raise ValueError(f"mine map blob is {d['shape']}, grid is {[m.rows, m.cols]}")
        m.logodds = np.frombuffer(d["logodds"], dtype=np.float64).reshape(m.rows, m.cols).copy()
        m.seen = {(r, int(s)) for r, s in d["seen"]}
        m.candidates = [
            Candidate(int(i), float(x), float(y), float(p), st, int(h), [(r, hd) for r, hd in looks])
            for i, x, y, p, st, h, looks in d["candidates"]
        ]
        m.obstacles = [_Obstacle([tuple(p) for p in pts]) for pts in d["obstacles"]]
        m._pending = [tuple(p) for p in d["pending"]]
        m._dirty = bool(m._pending)
        return m
