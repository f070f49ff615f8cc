"""Work packages to robots by travel cost: one optimal batch (scipy's linear_sum_assignment), then incremental.

Pure functions on arrays plus `Allocator`, a small in-memory record of who has which package (the service
persists it through the store). Costs are metres (or seconds: any additive unit, as long as it is consistent).
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from services.coordinator.lanes import WorkPackage

CostFn = Callable[[np.ndarray, Sequence[WorkPackage]], np.ndarray]
"""cost(robot_xy (R, 2), packages) -> (R, P) array; the lead passes planner estimates here."""


def euclidean_cost(robot_xy: np.ndarray, packages: Sequence[WorkPackage]) -> np.ndarray:
    """Default cost: straight line from the robot to the package start, plus the package's own length."""
    r = np.asarray(robot_xy, dtype=float).reshape(-1, 2)
    if not packages:
        return np.zeros((len(r), 0))
    starts = np.array([p.start for p in packages], dtype=float)
    own = np.array([p.length_m for p in packages], dtype=float)
    return np.hypot(r[:, None, 0] - starts[None, :, 0], r[:, None, 1] - starts[None, :, 1]) + own[None, :]


def assign_batch(cost: np.ndarray) -> dict[int, int]:
    """Minimum-total-cost assignment of at most one package per robot: {robot index: package index}.

    With fewer packages than robots, some robots get none; infinite costs mean "impossible" and are never used.
    """
    c = np.asarray(cost, dtype=float)
    if c.size == 0:
        return {}
    finite = np.isfinite(c)
    big = (np.abs(c[finite]).max() + 1.0) * (c.shape[0] + c.shape[1]) if finite.any() else 1.0
    rows, cols = linear_sum_assignment(np.where(finite, c, big))
    return {int(r): int(k) for r, k in zip(rows, cols, strict=True) if finite[r, k]}


def cheapest(cost_row: np.ndarray, available: np.ndarray | None = None) -> int | None:
    """Index of the cheapest available package for one robot, None if there is none."""
    c = np.asarray(cost_row, dtype=float).copy()
    if available is not None:
        c[~np.asarray(available, dtype=bool)] = np.inf
    if c.size == 0 or not np.isfinite(c).any():
        return None
    return int(np.argmin(c))


def balanced_groups(packages: Sequence[WorkPackage], n: int) -> list[list[int]]:
    """The packages, in their order, cut into `n` consecutive groups of about equal length (package ids)."""
    if not packages or n <= 0:
        return []
    lengths = np.array([p.length_m for p in packages], dtype=float)
    ends = np.cumsum(lengths)
    # each group ends at the package whose cumulative length first passes its share
    cuts = [int(np.searchsorted(ends, ends[-1] * k / n - 1e-9)) + 1 for k in range(1, n)]
    out, lo = [], 0
    for c in [*cuts, len(packages)]:
        c = max(c, lo + 1) if lo < len(packages) else lo
        out.append([p.package_id for p in packages[lo:c]])
        lo = c
    return [g for g in out if g]


@dataclass
class Allocator:
    """Packages and their owners. States: open, assigned, done, dropped (replaced by split packages).

    With `set_regions`, each robot owns a region: consecutive packages it takes in their order, so that robots
    that all start at their regions' first packages stay a region apart as they go. A robot whose region has no
    open package left takes the far end of the region with the most open work (the end its owner reaches
    last), and works back toward it: no robot idles while work is open, and none starts next to another."""

    packages: dict[int, WorkPackage] = field(default_factory=dict)
    state: dict[int, str] = field(default_factory=dict)
    owner: dict[int, str] = field(default_factory=dict)
    cost_fn: CostFn = euclidean_cost
    regions: list[list[int]] = field(default_factory=list)  # package ids, in the order they are swept
    region_of_robot: dict[str, int] = field(default_factory=dict)
    replaced_by: dict[int, list[int]] = field(default_factory=dict)  # a split package -> what it became
    refused: dict[int, set[str]] = field(default_factory=dict)  # package -> robots that could not sweep it

    def set_regions(self, regions: Sequence[Sequence[int]], robots: dict[str, tuple[float, float]]) -> None:
        """Regions of package ids; robots (id -> where they start) matched to them by travel cost to each
        region's first package (linear_sum_assignment)."""
        self.regions = [list(r) for r in regions if r]
        ids = sorted(robots)
        if not ids or not self.regions:
            self.region_of_robot = {}
            return
        xy = np.array([robots[r] for r in ids], dtype=float)
        firsts = [self.packages[g[0]] for g in self.regions]
        got = assign_batch(self.cost_fn(xy, firsts))
        self.region_of_robot = {ids[ri]: gi for ri, gi in got.items()}

    def refuse(self, package_id: int, robot: str) -> None:
        """The robot could not sweep this package (none of its lanes reachable from where it is): back to the
        pool, and never given to that robot again."""
        self.refused.setdefault(package_id, set()).add(robot)
        if self.owner.get(package_id) == robot:
            del self.owner[package_id]
        if self.state.get(package_id) == "assigned":
            self.state[package_id] = "open"

    def add(self, packages: Sequence[WorkPackage]) -> None:
        for p in packages:
            if p.package_id in self.packages:
                raise ValueError(f"duplicate package id {p.package_id}")
            self.packages[p.package_id] = p
            self.state[p.package_id] = "open"

    def next_id(self) -> int:
        return max(self.packages, default=-1) + 1

    def open_ids(self, robot: str | None = None) -> list[int]:
        """Open packages (with `robot`: those it has not refused)."""
        return sorted(k for k, s in self.state.items()
                      if s == "open" and (robot is None or robot not in self.refused.get(k, ())))

    def held_by(self, robot: str) -> int | None:
        for k, r in self.owner.items():
            if r == robot and self.state[k] == "assigned":
                return k
        return None

    def remaining(self) -> int:
        """Packages not done (open or assigned)."""
        return sum(1 for s in self.state.values() if s in ("open", "assigned"))

    def assign_all(self, robots: dict[str, tuple[float, float]]) -> dict[str, int]:
        """Batch: every idle robot (holding nothing) gets one open package, minimum total cost."""
        idle = [r for r in sorted(robots) if self.held_by(r) is None]
        ids = self.open_ids()
        if not idle or not ids:
            return {}
        xy = np.array([robots[r] for r in idle], dtype=float)
        pk = [self.packages[k] for k in ids]
        got = assign_batch(self.cost_fn(xy, pk))
        out = {}
        for ri, ki in got.items():
            out[idle[ri]] = ids[ki]
            self._give(idle[ri], ids[ki])
        return out

    def on_finished(self, robot: str, xy: tuple[float, float], package_id: int | None = None) -> int | None:
        """The robot finished its package (or asks for work): mark it done, give it the cheapest open one."""
        pid = package_id if package_id is not None else self.held_by(robot)
        if pid is not None and self.owner.get(pid) == robot:
            self.state[pid] = "done"
        return self.give_next(robot, xy)

    def give_next(self, robot: str, xy: tuple[float, float], *, avoid: Sequence[tuple[float, float, float, float]] = (),
                  keep_m: float = 0.0, exclude: Sequence[tuple[float, float, float, float]] = (),
                  alive: Collection[str] | None = None, loose: Collection[int] = ()) -> int | None:
        """The cheapest open package for the robot. With `avoid` (boxes x0, y0, x1, y1: where the other robots
        are), packages nearer than keep_m to one of them cost more, steeply, so robots spread over the field
        instead of working side by side and meeting at every lane end. Packages nearer than keep_m to a box
        in `exclude` (the other robots' packages) are not given at all: when the work left is all beside
        someone else's, fewer robots do it rather than jam each other in one corner. Packages in `loose`
        (gap work: short lanes scattered over a box that says little about where they lie) are exempt: beside
        someone else's they only cost more (on trial field-3, two of four robots stood parked for 100 s beside
        three open gap packages)."""
        held = self.held_by(robot)
        if held is not None:
            return held
        ids = self.open_ids(robot)
        if not ids:
            return None
        pid = self._region_next(robot, xy, exclude, keep_m, alive)
        if pid is not None:
            self._give(robot, pid)
            return pid
        pk = [self.packages[k] for k in ids]
        cost = self.cost_fn(np.array([xy], dtype=float), pk)[0]
        if len(avoid) and keep_m > 0:
            near = keep_m - np.array([[box_gap(package_box(p), b) for b in avoid] for p in pk]).min(axis=1)
            scale = float(np.abs(cost).max()) + 1.0
            cost = cost + scale * np.clip(near / keep_m, 0.0, None)
        if len(exclude) and keep_m > 0:
            gap = np.array([[box_gap(package_box(p), b) for b in exclude] for p in pk]).min(axis=1)
            fixed = np.array([k not in loose for k in ids])
            cost = np.where((gap < keep_m) & fixed, np.inf, cost)
        k = cheapest(cost)
        if k is None:
            return None
        self._give(robot, ids[k])
        return ids[k]

    def _region_next(self, robot: str, xy: tuple[float, float], exclude: Sequence[tuple[float, float, float, float]],
                     keep_m: float, alive: Collection[str] | None) -> int | None:
        """The next open package of the robot's own region; else the far end of the region with the most open
        work (either end, the nearer first, of a region whose robot is gone: two robots then work it from both
        ends); None to fall back on the cheapest package (gap work, or every region's open end taken)."""
        if not self.regions:
            return None

        def clear(pid: int) -> bool:
            box = package_box(self.packages[pid])
            return keep_m <= 0 or all(box_gap(box, b) >= keep_m for b in exclude)

        def open_in(region: list[int]) -> list[int]:
            return [k for k in region if self.state.get(k) == "open" and robot not in self.refused.get(k, ())]

        own = self.region_of_robot.get(robot)
        if own is not None:
            for k in open_in(self.regions[own]):
                if clear(k):
                    return k
                break  # its next one is beside someone else's work: take work elsewhere for now
        others = sorted(
            (g for g in range(len(self.regions)) if g != own and open_in(self.regions[g])),
            key=lambda g: -sum(self.packages[k].length_m for k in open_in(self.regions[g])),
        )
        owned = {g for r, g in self.region_of_robot.items() if alive is None or r in alive}
        for g in others:
            left = open_in(self.regions[g])
            ends = [left[-1]] if g in owned else sorted(
                {left[0], left[-1]}, key=lambda k: float(self.cost_fn(np.array([xy], dtype=float),
                                                                       [self.packages[k]])[0, 0]))
            for k in ends:
                if clear(k):
                    return k
        return None

    def on_lost(self, robot: str) -> list[int]:
        """A robot gone: its unfinished package goes back to the pool (returned ids)."""
        back = [k for k, r in self.owner.items() if r == robot and self.state[k] == "assigned"]
        for k in back:
            self.state[k] = "open"
            del self.owner[k]
        return back

    def replace(self, package_id: int, new: Sequence[WorkPackage]) -> None:
        """Swap one package for others (its lanes were split by an obstacle); the old one is dropped."""
        self.state[package_id] = "dropped"
        self.owner.pop(package_id, None)
        self.add(new)
        self.replaced_by[package_id] = [p.package_id for p in new]
        for region in self.regions:  # the new packages take the old one's place in its region
            if package_id in region:
                k = region.index(package_id)
                region[k : k + 1] = [p.package_id for p in new]

    def restore(self, package_id: int) -> list[int] | None:
        """Undo the splits of a package, if nothing it became has been given out: what it became is dropped
        (the ids returned) and it is open again (in its region's place). None, and nothing changed, otherwise."""
        def leaves(k: int) -> list[int]:
            if k not in self.replaced_by:
                return [k]
            return [v for c in self.replaced_by[k] for v in leaves(c)]

        if self.state.get(package_id) == "open":
            return []
        if package_id not in self.replaced_by:
            return None
        now = leaves(package_id)
        if any(self.state.get(k) != "open" for k in now):
            return None
        for k in now:
            self.state[k] = "dropped"
        for region in self.regions:
            at = [i for i, k in enumerate(region) if k in now]
            if at:
                region[at[0] : at[0] + 1] = [package_id]
                region[:] = [k for k in region if k not in now]
        self.state[package_id] = "open"
        return now

    def take(self, robot: str, pid: int) -> None:
        """The robot holds this open package again (it came back with the task it had when it went)."""
        if self.state.get(pid) != "open":
            raise ValueError(f"package {pid} is {self.state.get(pid, 'unknown')}, not open")
        self._give(robot, pid)

    def _give(self, robot: str, pid: int) -> None:
        self.state[pid] = "assigned"
        self.owner[pid] = robot


def package_box(p: WorkPackage) -> tuple[float, float, float, float]:
    """The package's lanes' bounding box (x0, y0, x1, y1) of point h."""
    xs = [v for ln in p.lanes for v in (ln.x0, ln.x1)]
    ys = [v for ln in p.lanes for v in (ln.y0, ln.y1)]
    return (min(xs), min(ys), max(xs), max(ys))


def box_gap(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> float:
    """Distance between two axis-aligned boxes (0 when they overlap)."""
    dx = max(a[0] - b[2], b[0] - a[2], 0.0)
    dy = max(a[1] - b[3], b[1] - a[3], 0.0)
    return float(np.hypot(dx, dy))
