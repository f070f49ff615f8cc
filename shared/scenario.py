"""Scenario files (TOML, metres and radians) of SPEC section 8: field, obstacles, mines, robots, mission.

`load_scenario(path)` parses and validates; every refusal is a `ScenarioError` that names the file, the key
and what was expected. `Scenario.resolved()` adds the reproducible random obstacles and mines.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from shared.geometry import Circle, Polygon, Rect, Shape
from shared.kinematics import RobotProfile, load_profile

ALLOCATIONS = ("nearest", "regions")
MISSION_KINDS = ("navigate", "explore", "sweep")
PLANNERS = ("astar", "potential", "visibility")
DEFAULT_SCENARIO = "thesis-arena"


class ScenarioError(ValueError):
    """A scenario file that does not validate: the message names the file, the key and what was expected."""

    def __init__(self, source: str, key: str, problem: str):
        self.source = source
        self.key = key
        self.problem = problem
        super().__init__(f"{source}: {key}: {problem}")


@dataclass(frozen=True)
class Field:
    origin: tuple[float, float] = (0.0, 0.0)
    width: float = 1.8
    height: float = 1.5
    cell: float = 0.01
    geo_origin: tuple[float, float] | None = None  # (latitude, longitude) of `origin`, degrees

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        x0, y0 = self.origin
        return (x0, y0, x0 + self.width, y0 + self.height)

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        x0, y0, x1, y1 = self.bounds
        return x0 + margin <= x <= x1 - margin and y0 + margin <= y <= y1 - margin


@dataclass(frozen=True)
class Mine:
    x: float
    y: float
    signature: float = 1.0  # strength of its metal (0..1): scales the simulated detector's level


@dataclass(frozen=True)
class RandomSpec:
    seed: int = 0
    mines: int = 0
    obstacles: int = 0
    obstacle_radius: tuple[float, float] = (0.03, 0.08)
    min_spacing: float = 0.1  # between any two placed things, metres
    start_clearance: float = 0.15  # nothing placed this close to a robot's start
    mine_edge_clearance: float = 0.03  # no random mine nearer the field's edge than this
    known: bool = False  # are the random obstacles known to the planners beforehand


@dataclass(frozen=True)
class RobotSpec:
    id: str
    start: tuple[float, float, float]
    goal: tuple[float, float] | None = None
    link: str = "sim"
    profile: str = "thesis-robot"

    @property
    def link_kind(self) -> str:
        return self.link.split(":", 1)[0]

    @property
    def link_port(self) -> str | None:
        return self.link.split(":", 1)[1] if ":" in self.link else None


MAX_PASSES = 2  # mission.passes: lanes a third of the swath apart would cost three times the lanes for 0.999


@dataclass(frozen=True)
class MissionSpec:
    kind: str = "sweep"
    planner: str = "astar"
    coverage_target: float = 0.99
    lane_overlap: float = 0.005  # metres of overlap between neighbouring detector swaths
    # detector passes wanted over every point (1 or 2): with 2 the lanes are half as far apart, so each point
    # lies under two lanes' footprints, and the coverage target and the gaps count cells passed twice (a pass
    # finds a mine with probability 0.9, two with 0.99)
    passes: int = 1
    time_limit_s: float = 1800.0  # simulated seconds before the mission is ended unfinished
    goal_tolerance_m: float = 0.02
    # sweep: "regions" (one region of consecutive packages per robot, the far end of the biggest rest for
    # whoever runs out) or "nearest" (each robot the cheapest package away from the others' work); see
    # docs/architecture.md for what each does better
    allocation: str = "regions"


@dataclass(frozen=True)
class Scenario:
    name: str
    field: Field
    obstacles: tuple[Shape, ...]
    mines: tuple[Mine, ...]
    robots: tuple[RobotSpec, ...]
    mission: MissionSpec
    random: RandomSpec | None = None
    source: str = "<memory>"
    profiles: dict[str, RobotProfile] = field(default_factory=dict, compare=False)

    def profile(self, robot: RobotSpec | str) -> RobotProfile:
        name = robot if isinstance(robot, str) else robot.profile
        if isinstance(robot, str):
            name = self.robot(robot).profile
        if name not in self.profiles:
            self.profiles[name] = load_profile(name)
        return self.profiles[name]

    def robot(self, robot_id: str) -> RobotSpec:
        for r in self.robots:
            if r.id == robot_id:
                return r
        raise KeyError(f"scenario {self.name}: no robot {robot_id!r}; robots: {[r.id for r in self.robots]}")

    @property
    def known_obstacles(self) -> tuple[Shape, ...]:
        return tuple(o for o in self.obstacles if o.known)

    def with_robots(self, n: int, spacing_m: float = 0.2) -> Scenario:
        """The same scenario with n robots: the first n, or more placed in free columns from the left edge."""
        robots = list(self.robots[:n])
        x0, y0, x1, y1 = self.field.bounds
        margin = 0.1
        x = x0 + margin
        y = y0 + margin
        k = len(robots)
        while len(robots) < n:
            if y > y1 - margin:
                x, y = x + spacing_m, y0 + margin
                if x > x1 - margin:
                    raise ScenarioError(self.source, "robots", f"no room in the field for {n} robots")
            clear = all(math.hypot(x - r.start[0], y - r.start[1]) >= spacing_m for r in robots)
            clear = clear and not any(o.contains(x, y, margin=0.1) for o in self.obstacles)
            if clear:
                k += 1
                rid = f"r{k}"
                while any(r.id == rid for r in robots):
                    k += 1
                    rid = f"r{k}"
                robots.append(RobotSpec(id=rid, start=(x, y, 0.0), goal=(x1 - 0.15, y)))
            y += spacing_m
        return replace(self, robots=tuple(robots))

    def resolved(self) -> Scenario:
        """The scenario with its [random] obstacles and mines placed (same seed, same places)."""
        if self.random is None or (self.random.mines == 0 and self.random.obstacles == 0):
            return self
        spec = self.random
        rng = np.random.default_rng(spec.seed)
        x0, y0, x1, y1 = self.field.bounds
        placed: list[tuple[float, float, float]] = [(o_x, o_y, 0.0) for o_x, o_y in _centres(self.obstacles)]
        placed += [(m.x, m.y, 0.0) for m in self.mines]
        starts = [(r.start[0], r.start[1]) for r in self.robots]
        goals = [r.goal for r in self.robots if r.goal is not None]
        obstacles = list(self.obstacles)
        mines = list(self.mines)

        def free(x: float, y: float, radius: float) -> bool:
            for sx, sy in starts + goals:
                if math.hypot(x - sx, y - sy) < spec.start_clearance + radius:
                    return False
            for px, py, pr in placed:
                if math.hypot(x - px, y - py) < spec.min_spacing + radius + pr:
                    return False
            return not any(o.contains(x, y, margin=radius + spec.min_spacing) for o in obstacles)

        for _ in range(spec.obstacles):
            for _attempt in range(2000):
                r = float(rng.uniform(*spec.obstacle_radius))
                x = float(rng.uniform(x0 + r + 0.05, x1 - r - 0.05))
                y = float(rng.uniform(y0 + r + 0.05, y1 - r - 0.05))
                if free(x, y, r):
                    obstacles.append(Circle(x, y, r, known=spec.known))
                    placed.append((x, y, r))
                    break
        for _ in range(spec.mines):
            for _attempt in range(2000):
                e = spec.mine_edge_clearance
                x = float(rng.uniform(x0 + e, x1 - e))
                y = float(rng.uniform(y0 + e, y1 - e))
                if free(x, y, 0.0):
                    mines.append(Mine(x, y))
                    placed.append((x, y, 0.0))
                    break
        return replace(self, obstacles=tuple(obstacles), mines=tuple(mines), random=None)

    def free_area_m2(self, cell: float | None = None) -> float:
        """Area of the field not covered by obstacles, by rasterising at `cell` metres."""
        c = cell or self.field.cell
        x0, y0, x1, y1 = self.field.bounds
        xs = np.arange(x0 + c / 2, x1, c)
        ys = np.arange(y0 + c / 2, y1, c)
        gx, gy = np.meshgrid(xs, ys)
        blocked = np.zeros(gx.shape, dtype=bool)
        for o in self.obstacles:
            blocked |= o.contains(gx, gy)
        return float((~blocked).sum()) * c * c


def _centres(obstacles) -> list[tuple[float, float]]:
    out = []
    for o in obstacles:
        bx0, by0, bx1, by1 = o.bounds()
        out.append(((bx0 + bx1) / 2, (by0 + by1) / 2))
    return out


# --------------------------------------------------------------------------------------------------------------
# parsing


class _Reader:
    """Typed access to one TOML table, refusing unknown keys and wrong types with the key's full name."""

    def __init__(self, source: str, prefix: str, table: Any):
        self.source = source
        self.prefix = prefix
        if not isinstance(table, dict):
            raise ScenarioError(source, prefix, f"expected a table, got {type(table).__name__}")
        self.table = table
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def err(self, name: str, problem: str) -> ScenarioError:
        return ScenarioError(self.source, self.key(name), problem)

    def has(self, name: str) -> bool:
        return name in self.table

    def number(self, name: str, default: float | None = None, *, positive=False, minimum=None, maximum=None):
        self.used.add(name)
        if name not in self.table:
            if default is None:
                raise self.err(name, "missing (expected a number)")
            return default
        v = self.table[name]
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.err(name, f"expected a number, got {type(v).__name__} {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise self.err(name, f"expected a finite number, got {v}")
        if positive and v <= 0:
            raise self.err(name, f"expected a number > 0, got {v}")
        if minimum is not None and v < minimum:
            raise self.err(name, f"expected a number >= {minimum}, got {v}")
        if maximum is not None and v > maximum:
            raise self.err(name, f"expected a number <= {maximum}, got {v}")
        return v

    def integer(self, name: str, default: int, *, minimum: int = 0) -> int:
        self.used.add(name)
        if name not in self.table:
            return default
        v = self.table[name]
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.err(name, f"expected an integer, got {type(v).__name__} {v!r}")
        if v < minimum:
            raise self.err(name, f"expected an integer >= {minimum}, got {v}")
        return v

    def string(self, name: str, default: str | None = None, choices: tuple[str, ...] | None = None) -> str:
        self.used.add(name)
        if name not in self.table:
            if default is None:
                raise self.err(name, "missing (expected a string)")
            return default
        v = self.table[name]
        if not isinstance(v, str):
            raise self.err(name, f"expected a string, got {type(v).__name__} {v!r}")
        if choices is not None and v not in choices:
            raise self.err(name, f"expected one of {', '.join(repr(c) for c in choices)}, got {v!r}")
        return v

    def boolean(self, name: str, default: bool) -> bool:
        self.used.add(name)
        if name not in self.table:
            return default
        v = self.table[name]
        if not isinstance(v, bool):
            raise self.err(name, f"expected true or false, got {type(v).__name__} {v!r}")
        return v

    def vector(self, name: str, length: int, default=None) -> tuple[float, ...] | None:
        self.used.add(name)
        if name not in self.table:
            if default is None and length > 0:
                return None
            return default
        v = self.table[name]
        if not isinstance(v, list) or len(v) != length:
            raise self.err(name, f"expected an array of {length} numbers, got {v!r}")
        out = []
        for item in v:
            if isinstance(item, bool) or not isinstance(item, int | float) or not math.isfinite(item):
                raise self.err(name, f"expected an array of {length} finite numbers, got {v!r}")
            out.append(float(item))
        return tuple(out)

    def points(self, name: str) -> tuple[tuple[float, float], ...]:
        self.used.add(name)
        v = self.table.get(name)
        if not isinstance(v, list) or len(v) < 3:
            raise self.err(name, f"expected an array of at least 3 [x, y] points, got {v!r}")
        out = []
        for p in v:
            if (
                not isinstance(p, list)
                or len(p) != 2
                or any(isinstance(c, bool) or not isinstance(c, int | float) or not math.isfinite(c) for c in p)
            ):
                raise self.err(name, f"expected [x, y] points of finite numbers, got {p!r}")
            out.append((float(p[0]), float(p[1])))
        return tuple(out)

    def done(self) -> None:
        unknown = sorted(set(self.table) - self.used)
        if unknown:
            raise self.err(unknown[0], f"unknown key (known here: {', '.join(sorted(self.used))})")


_TOP_KEYS = ("name", "field", "obstacles", "mines", "random", "robots", "mission")


def parse_scenario(data: dict[str, Any], source: str = "<memory>") -> Scenario:
    """Validate a parsed TOML document into a Scenario."""
    for k in data:
        if k not in _TOP_KEYS:
            raise ScenarioError(source, k, f"unknown key (known: {', '.join(_TOP_KEYS)})")
    top = _Reader(source, "", data)
    name = top.string("name", Path(source).stem if source != "<memory>" else "scenario")

    f = _Reader(source, "field", data.get("field", {}))
    origin = f.vector("origin", 2, (0.0, 0.0))
    fld = Field(
        origin=(origin[0], origin[1]),
        width=f.number("width", positive=True),
        height=f.number("height", positive=True),
        cell=f.number("cell", 0.01, positive=True),
        geo_origin=f.vector("geo_origin", 2),  # type: ignore[arg-type]  # a 2-tuple by construction
    )
    f.done()
    if fld.cell > min(fld.width, fld.height) / 4:
        raise ScenarioError(source, "field.cell", f"expected a cell much smaller than the field, got {fld.cell}")

    obstacles: list[Shape] = []
    raw_obs = data.get("obstacles", [])
    if not isinstance(raw_obs, list):
        raise ScenarioError(source, "obstacles", "expected an array of tables ([[obstacles]])")
    for i, od in enumerate(raw_obs):
        r = _Reader(source, f"obstacles[{i}]", od)
        known = r.boolean("known", False)
        if r.has("polygon"):
            obstacles.append(Polygon(r.points("polygon"), known=known))
        elif r.has("radius"):
            obstacles.append(Circle(r.number("x"), r.number("y"), r.number("radius", positive=True), known=known))
        elif r.has("width") or r.has("height"):
            obstacles.append(
                Rect(
                    r.number("x"),
                    r.number("y"),
                    r.number("width", positive=True),
                    r.number("height", positive=True),
                    known=known,
                )
            )
        else:
            raise ScenarioError(
                source, f"obstacles[{i}]", "expected a circle (x, y, radius), a rectangle (x, y, width, height) "
                "or a polygon (polygon = [[x, y], ...])"
            )
        r.done()

    mines: list[Mine] = []
    raw_mines = data.get("mines", [])
    if not isinstance(raw_mines, list):
        raise ScenarioError(source, "mines", "expected an array of tables ([[mines]])")
    for i, md in enumerate(raw_mines):
        r = _Reader(source, f"mines[{i}]", md)
        m = Mine(r.number("x"), r.number("y"), r.number("signature", 1.0, minimum=0.0, maximum=1.0))
        r.done()
        if not fld.contains(m.x, m.y):
            raise ScenarioError(source, f"mines[{i}]", f"mine at ({m.x}, {m.y}) is outside the field {fld.bounds}")
        mines.append(m)

    rnd = None
    if "random" in data:
        r = _Reader(source, "random", data["random"])
        rr = r.vector("obstacle_radius", 2, (0.03, 0.08))
        rnd = RandomSpec(
            seed=r.integer("seed", 0),
            mines=r.integer("mines", 0),
            obstacles=r.integer("obstacles", 0),
            obstacle_radius=(rr[0], rr[1]),
            min_spacing=r.number("min_spacing", 0.1, minimum=0.0),
            start_clearance=r.number("start_clearance", 0.15, minimum=0.0),
            mine_edge_clearance=r.number("mine_edge_clearance", 0.03, minimum=0.0),
            known=r.boolean("known", False),
        )
        r.done()
        if not 0 < rnd.obstacle_radius[0] <= rnd.obstacle_radius[1]:
            raise ScenarioError(source, "random.obstacle_radius", f"expected [min, max] with 0 < min <= max, got {rr}")

    raw_robots = data.get("robots", [])
    if not isinstance(raw_robots, list) or not raw_robots:
        raise ScenarioError(source, "robots", "expected at least one [[robots]] table")
    robots: list[RobotSpec] = []
    profiles: dict[str, RobotProfile] = {}
    for i, rd in enumerate(raw_robots):
        r = _Reader(source, f"robots[{i}]", rd)
        rid = r.string("id", f"r{i + 1}")
        if not rid or not all(c.isalnum() or c in "-_" for c in rid):
            raise r.err("id", f"expected letters, digits, '-' or '_' (it becomes a Zenoh key), got {rid!r}")
        start = r.vector("start", 3)
        if start is None:
            raise r.err("start", "missing (expected [x, y, heading])")
        goal = r.vector("goal", 2)
        link = r.string("link", "sim")
        if not (link == "sim" or link.startswith("serial:") or link.startswith("serial+legacy:")):
            raise r.err("link", f"expected 'sim', 'serial:PORT' or 'serial+legacy:PORT', got {link!r}")
        pname = r.string("profile", "thesis-robot")
        r.done()
        try:
            profiles[pname] = profiles.get(pname) or load_profile(pname)
        except KeyError as e:
            raise ScenarioError(source, f"robots[{i}].profile", str(e).strip('"')) from None
        spec = RobotSpec(id=rid, start=(start[0], start[1], start[2]), goal=goal, link=link, profile=pname)  # type: ignore[arg-type]
        if any(o.id == rid for o in robots):
            raise r.err("id", f"duplicate robot id {rid!r}")
        _check_robot(source, i, spec, fld, obstacles, robots)
        robots.append(spec)

    m = _Reader(source, "mission", data.get("mission", {}))
    mission = MissionSpec(
        kind=m.string("kind", "sweep", MISSION_KINDS),
        planner=m.string("planner", "astar", PLANNERS),
        coverage_target=m.number("coverage_target", 0.99, minimum=0.0, maximum=1.0),
        lane_overlap=m.number("lane_overlap", 0.005, minimum=0.0),
        passes=m.integer("passes", 1, minimum=1),
        time_limit_s=m.number("time_limit_s", 1800.0, positive=True),
        goal_tolerance_m=m.number("goal_tolerance_m", 0.02, positive=True),
        allocation=m.string("allocation", "regions", ALLOCATIONS),
    )
    m.done()
    if mission.passes > MAX_PASSES:
        raise ScenarioError(source, "mission.passes", f"expected 1 to {MAX_PASSES}, got {mission.passes}")
    if mission.kind in ("navigate", "explore"):
        for i, rb in enumerate(robots):
            if rb.goal is None:
                raise ScenarioError(source, f"robots[{i}].goal", f"missing: a {mission.kind} mission needs a goal")
    for p in profiles.values():
        if mission.lane_overlap >= p.swath_m:
            raise ScenarioError(
                source, "mission.lane_overlap", f"expected less than the detector swath {p.swath_m} m, got "
                f"{mission.lane_overlap}"
            )
    return Scenario(
        name=name,
        field=fld,
        obstacles=tuple(obstacles),
        mines=tuple(mines),
        robots=tuple(robots),
        mission=mission,
        random=rnd,
        source=source,
        profiles=profiles,
    )


def _check_robot(source: str, i: int, spec: RobotSpec, fld: Field, obstacles: list[Shape], others) -> None:
    x, y, _ = spec.start
    if not fld.contains(x, y):
        raise ScenarioError(source, f"robots[{i}].start", f"({x}, {y}) is outside the field {fld.bounds}")
    for j, o in enumerate(obstacles):
        if o.contains(x, y):
            raise ScenarioError(source, f"robots[{i}].start", f"({x}, {y}) is inside obstacles[{j}]")
    if spec.goal is not None:
        gx, gy = spec.goal
        if not fld.contains(gx, gy):
            raise ScenarioError(source, f"robots[{i}].goal", f"({gx}, {gy}) is outside the field {fld.bounds}")
        for j, o in enumerate(obstacles):
            if o.contains(gx, gy):
                raise ScenarioError(source, f"robots[{i}].goal", f"({gx}, {gy}) is inside obstacles[{j}]")
        if math.hypot(gx - x, gy - y) < 0.1:
            raise ScenarioError(source, f"robots[{i}].goal", "expected at least 0.1 m from the start")
    for other in others:
        if math.hypot(other.start[0] - x, other.start[1] - y) < 0.1:
            raise ScenarioError(
                source, f"robots[{i}].start", f"expected at least 0.1 m from robot {other.id!r}'s start"
            )


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Load and validate a scenario file; None loads the embedded default (the thesis arena)."""
    if path is None:
        res = resources.files("shared").joinpath("scenarios", f"{DEFAULT_SCENARIO}.toml")
        return parse_scenario(tomllib.loads(res.read_text()), source=f"<embedded>/{DEFAULT_SCENARIO}.toml")
    p = Path(path)
    source = str(p)
    try:
        text = p.read_text()
    except OSError as e:
        raise ScenarioError(source, "(file)", f"cannot read: {e.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(source, "(syntax)", f"not valid TOML: {e}") from None
    return parse_scenario(data, source=source)
