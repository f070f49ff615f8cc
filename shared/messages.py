"""Every message the services exchange, as frozen dataclasses, with one msgpack codec and its validation.

Wire form: a msgpack array [SCHEMA_VERSION, KIND, [field values in declaration order]]; a nested record is an
array of its own fields. Decoding checks the schema version, the kind, every field's type, finiteness, range and
enum value, and raises `MessageError` (naming message, field and problem) for anything else, never another type.
"""

from __future__ import annotations

import math
import types
import typing
from dataclasses import MISSING, dataclass, field, fields
from typing import Any, ClassVar, get_type_hints

import msgpack

SCHEMA_VERSION = 1


class MessageError(ValueError):
    """A payload that is not a valid message: names the message, the field and the problem."""

    def __init__(self, message: str, field_name: str, problem: str):
        self.message = message
        self.field = field_name
        self.problem = problem
        super().__init__(f"{message}.{field_name}: {problem}" if field_name else f"{message}: {problem}")


def f(default: Any = MISSING, *, lo: float | None = None, hi: float | None = None, choices=None, maxlen=None):
    """A message field with its valid range (lo..hi), enum values, or maximum length."""
    meta = {"lo": lo, "hi": hi, "choices": tuple(choices) if choices else None, "maxlen": maxlen}
    if default is MISSING:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


ROBOT_STATES = ("idle", "planning", "moving", "stopped", "link_lost", "done", "failed")
TASK_KINDS = ("navigate", "explore", "sweep", "confirm", "home", "stop")
TASK_STATES = ("none", "accepted", "active", "done", "failed", "preempted")
DETECTION_KINDS = ("metal", "obstacle")
MINE_STATES = ("candidate", "confirmed", "rejected")
ID_MAX = 64
BIG = 1e6  # metres, m/s, seconds: anything beyond this is garbage, not data


class Message:
    """Base of all messages: `encode()` and the class method `decode(payload)`."""

    KIND: ClassVar[str]
    _spec: ClassVar[list[tuple[str, Any]]]

    def encode(self) -> bytes:
        return msgpack.packb([SCHEMA_VERSION, self.KIND, _to_wire(self)], use_bin_type=True)

    @classmethod
    def decode(cls, payload: bytes | bytearray | memoryview):
        try:
            obj = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=True, use_list=True)
        except Exception as e:  # msgpack raises many types (ExtraData, FormatError, ValueError, ...)
            raise MessageError(cls.__name__, "", f"not msgpack: {type(e).__name__}") from None
        if not isinstance(obj, list) or len(obj) != 3:
            raise MessageError(cls.__name__, "", "expected [version, kind, fields]")
        version, kind, values = obj
        if version != SCHEMA_VERSION:
            raise MessageError(cls.__name__, "", f"unknown schema version {version!r} (expected {SCHEMA_VERSION})")
        if kind != cls.KIND:
            raise MessageError(cls.__name__, "", f"expected kind {cls.KIND!r}, got {kind!r}")
        return _from_wire(cls, values, cls.__name__)


def _to_wire(obj) -> list:
    return obj._fast_to_wire(obj)


def _slow_to_wire(obj) -> list:
    out = []
    for name, conv in obj._spec:
        v = getattr(obj, name)
        out.append(conv.to_wire(v))
    return out


def _from_wire(cls, values, where: str):
    if type(values) is list and len(values) == len(cls._spec):
        try:
            got = cls._fast_from_wire(values)
        except MessageError:  # a nested record's: the slow path names it from here
            got = None
        if got is not None:
            return got
    return _slow_from_wire(cls, values, where)


def _slow_from_wire(cls, values, where: str):
    """Every field checked by its converter: the reference, and the path that names what is wrong."""
    spec = cls._spec
    if not isinstance(values, list):
        raise MessageError(where, "", f"expected a list of {len(spec)} fields")
    if len(values) != len(spec):
        raise MessageError(where, "", f"expected {len(spec)} fields, got {len(values)}")
    kwargs = {}
    for (name, conv), v in zip(spec, values, strict=True):
        kwargs[name] = conv.check(v, where, name)
    return cls(**kwargs)


class _Conv:
    def to_wire(self, v):
        return v

    def check(self, v, where, name):  # pragma: no cover - abstract
        raise NotImplementedError


class _Float(_Conv):
    def __init__(self, lo, hi):
        self.lo = -BIG if lo is None else lo
        self.hi = BIG if hi is None else hi

    def check(self, v, where, name):
        if type(v) is not float:
            if type(v) is int:
                v = float(v)
            else:
                raise MessageError(where, name, f"expected a number, got {type(v).__name__}")
        if not math.isfinite(v):
            raise MessageError(where, name, f"expected a finite number, got {v}")
        if v < self.lo or v > self.hi:
            raise MessageError(where, name, f"{v} out of range [{self.lo}, {self.hi}]")
        return v

    def to_wire(self, v):
        return float(v)


class _Int(_Conv):
    def __init__(self, lo, hi):
        self.lo = -(2**63) if lo is None else lo
        self.hi = 2**63 - 1 if hi is None else hi

    def check(self, v, where, name):
        if type(v) is not int:
            raise MessageError(where, name, f"expected an integer, got {type(v).__name__}")
        if v < self.lo or v > self.hi:
            raise MessageError(where, name, f"{v} out of range [{self.lo}, {self.hi}]")
        return v

    def to_wire(self, v):
        return int(v)


class _Bool(_Conv):
    def check(self, v, where, name):
        if type(v) is not bool:
            raise MessageError(where, name, f"expected true or false, got {type(v).__name__}")
        return v


class _Str(_Conv):
    def __init__(self, choices, maxlen):
        self.choices = choices
        self.maxlen = maxlen or 4096

    def check(self, v, where, name):
        if type(v) is not str:
            raise MessageError(where, name, f"expected a string, got {type(v).__name__}")
        if len(v) > self.maxlen:
            raise MessageError(where, name, f"string longer than {self.maxlen}")
        if self.choices is not None and v not in self.choices:
            raise MessageError(where, name, f"unknown value {v!r} (known: {', '.join(self.choices)})")
        return v


class _Bytes(_Conv):
    def __init__(self, maxlen):
        self.maxlen = maxlen or 64 * 1024 * 1024

    def check(self, v, where, name):
        if type(v) is not bytes:
            raise MessageError(where, name, f"expected bytes, got {type(v).__name__}")
        if len(v) > self.maxlen:
            raise MessageError(where, name, f"longer than {self.maxlen} bytes")
        return v

    def to_wire(self, v):
        return bytes(v)


class _Optional(_Conv):
    def __init__(self, inner):
        self.inner = inner

    def check(self, v, where, name):
        return None if v is None else self.inner.check(v, where, name)

    def to_wire(self, v):
        return None if v is None else self.inner.to_wire(v)


class _Tuple(_Conv):
    """tuple[X, ...] (variable) or tuple[X, Y] (fixed)."""

    def __init__(self, items: list[_Conv], variable: bool, maxlen):
        self.items = items
        self.variable = variable
        self.maxlen = maxlen or 1_000_000

    def check(self, v, where, name):
        if type(v) is not list:
            raise MessageError(where, name, f"expected an array, got {type(v).__name__}")
        if self.variable:
            if len(v) > self.maxlen:
                raise MessageError(where, name, f"more than {self.maxlen} items")
            c = self.items[0]
            return tuple(c.check(x, where, f"{name}[{i}]") for i, x in enumerate(v))
        if len(v) != len(self.items):
            raise MessageError(where, name, f"expected {len(self.items)} items, got {len(v)}")
        return tuple(c.check(x, where, f"{name}[{i}]") for i, (c, x) in enumerate(zip(self.items, v, strict=True)))

    def to_wire(self, v):
        if self.variable:
            c = self.items[0]
            return [c.to_wire(x) for x in v]
        return [c.to_wire(x) for c, x in zip(self.items, v, strict=True)]


class _Record(_Conv):
    def __init__(self, cls):
        self.cls = cls

    def check(self, v, where, name):
        return _from_wire(self.cls, v, f"{where}.{name}")

    def to_wire(self, v):
        return _to_wire(v)


def _conv_for(tp, meta) -> _Conv:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return _Optional(_conv_for(args[0], meta))
    if origin is tuple:
        args = typing.get_args(tp)
        inner_meta = {"lo": meta.get("lo"), "hi": meta.get("hi"), "choices": meta.get("choices"), "maxlen": None}
        if len(args) == 2 and args[1] is Ellipsis:
            return _Tuple([_conv_for(args[0], inner_meta)], True, meta.get("maxlen"))
        return _Tuple([_conv_for(a, inner_meta) for a in args], False, None)
    if tp is float:
        return _Float(meta.get("lo"), meta.get("hi"))
    if tp is bool:
        return _Bool()
    if tp is int:
        return _Int(meta.get("lo"), meta.get("hi"))
    if tp is str:
        return _Str(meta.get("choices"), meta.get("maxlen"))
    if tp is bytes:
        return _Bytes(meta.get("maxlen"))
    if isinstance(tp, type) and hasattr(tp, "_spec"):
        return _Record(tp)
    raise TypeError(f"unsupported message field type {tp!r}")


REGISTRY: dict[str, type] = {}


def _fast_codec(cls) -> None:
    """Compile the class's codec into two functions of straight-line code (a message a tick per robot made the
    converters' calls per field a good part of every service's time):

    `_fast_from_wire(values)`: the message, or None when any field is not plainly valid (an int where a float
    goes, a NaN, anything out of range): `_slow_from_wire` then decides, with its converters (the reference:
    it accepts what they accept and names what is wrong). `_fast_to_wire(obj)`: the field values as the
    converters' `to_wire` would give them."""
    env: dict[str, Any] = {"cls": cls}
    checks: list[str] = []
    args: list[str] = []  # the constructor's arguments, in field order
    wire: list[str] = []
    for i, (name, conv) in enumerate(cls._spec):
        v = f"v{i}"
        env[f"c{i}"] = conv
        if type(conv) is _Float:
            checks.append(f"type({v}) is float and {conv.lo!r} <= {v} <= {conv.hi!r}")
            wire.append(f"float(o.{name})")
        elif type(conv) is _Int:
            checks.append(f"type({v}) is int and {conv.lo!r} <= {v} <= {conv.hi!r}")
            wire.append(f"int(o.{name})")
        elif type(conv) is _Bool:
            checks.append(f"type({v}) is bool")
            wire.append(f"o.{name}")
        elif type(conv) is _Str:
            test = f"type({v}) is str and len({v}) <= {conv.maxlen!r}"
            if conv.choices is not None:
                env[f"k{i}"] = frozenset(conv.choices)
                test += f" and {v} in k{i}"
            checks.append(test)
            wire.append(f"o.{name}")
        elif (type(conv) is _Tuple and conv.variable and type(conv.items[0]) is _Float):
            x = conv.items[0]
            checks.append(f"type({v}) is list and len({v}) <= {conv.maxlen!r} and "
                          f"all(type(x) is float and {x.lo!r} <= x <= {x.hi!r} for x in {v})")
            args.append(f"tuple({v})")
            wire.append(f"[float(x) for x in o.{name}]")
            continue
        else:  # records, optionals, fixed tuples, bytes: their converter (which raises on anything wrong)
            args.append(f"c{i}.check({v}, {cls.__name__!r}, {name!r})")
            wire.append(f"c{i}.to_wire(o.{name})")
            continue
        args.append(v)
    unpack = "".join(f"v{i}, " for i in range(len(cls._spec))) + "= values" if cls._spec else "pass"
    test = " and ".join(checks) or "True"
    build = ", ".join(args)
    src = (f"def _fast_from_wire(values):\n"
           f"    {unpack}\n"
           f"    if not ({test}):\n"
           f"        return None\n"
           f"    return cls({build})\n"
           f"def _fast_to_wire(o):\n"
           f"    return [{', '.join(wire)}]\n")
    exec(compile(src, f"<codec {cls.__name__}>", "exec"), env)
    cls._fast_from_wire = staticmethod(env["_fast_from_wire"])
    cls._fast_to_wire = staticmethod(env["_fast_to_wire"])


def message(kind: str | None = None):
    """Class decorator: a frozen dataclass with its wire spec; `kind` registers a top-level message."""

    def wrap(cls):
        cls = dataclass(frozen=True, slots=True)(cls)
        hints = get_type_hints(cls)
        cls._spec = [(fl.name, _conv_for(hints[fl.name], dict(fl.metadata))) for fl in fields(cls)]
        _fast_codec(cls)
        if kind is not None:
            cls.KIND = kind
            if kind in REGISTRY:
                raise TypeError(f"duplicate message kind {kind!r}")
            REGISTRY[kind] = cls
        return cls

    return wrap


ROBOT_ID = {"maxlen": ID_MAX}

# --------------------------------------------------------------------------------------------------------------
# robot <-> agent


@message("telemetry")
class Telemetry(Message):
    """What a robot reports every tick (100 ms): the firmware's telemetry, or the simulator's in its units."""

    robot: str = f(maxlen=ID_MAX)
    tick: int = f(lo=0)
    stamp_s: float = f(lo=0.0)
    wheel_l_radps: float = f(lo=-1000.0, hi=1000.0)
    wheel_r_radps: float = f(lo=-1000.0, hi=1000.0)
    enc_l: int = f(0)
    enc_r: int = f(0)
    enc_errors: int = f(0, lo=0)
    ranges_m: tuple[float, ...] = f((), lo=0.0, hi=1000.0, maxlen=64)  # 0 = no echo
    metal: bool = f(False)
    metal_level: float = f(0.0, lo=0.0, hi=1.0)
    battery_v: float = f(12.0, lo=0.0, hi=60.0)
    watchdog_tripped: bool = f(False)
    rejected_lines: int = f(0, lo=0)
    collided: bool = f(False)  # the simulator's bumper: a contact stopped the robot


@message("command")
class Command(Message):
    """The agent's answer to one tick: body speeds for the wheels' controllers."""

    robot: str = f(maxlen=ID_MAX)
    tick: int = f(lo=0)
    u_mps: float = f(lo=-100.0, hi=100.0)
    w_radps: float = f(lo=-1000.0, hi=1000.0)


# --------------------------------------------------------------------------------------------------------------
# agent -> fleet


@message("pose")
class Pose(Message):
    """The agent's estimate of its robot's pose (odometry), with how far it trusts it (sigma_m)."""

    robot: str = f(maxlen=ID_MAX)
    tick: int = f(lo=0)
    stamp_s: float = f(lo=0.0)
    x: float = f()
    y: float = f()
    phi: float = f(lo=-100.0, hi=100.0)
    sigma_m: float = f(0.0, lo=0.0)
    metal: bool = f(False)  # the detector's reading at h on this tick (hit or miss, for the mine map)
    sweeping: bool = f(False)  # the detector is counted as sweeping (on a lane, at a safe speed)


@message("trace")
class Trace(Message):
    """The controller's internals for one tick, for the thesis's plots."""

    robot: str = f(maxlen=ID_MAX)
    tick: int = f(lo=0)
    stamp_s: float = f(lo=0.0)
    u_cmd: float = f()
    w_cmd: float = f()
    u_meas: float = f()
    w_meas: float = f()
    gain: float = f(0.0)
    ex_m: float = f(0.0)
    ey_m: float = f(0.0)
    wheel_l_radps: float = f(0.0)
    wheel_r_radps: float = f(0.0)


@message("status")
class Status(Message):
    """A robot agent's state, at 1 Hz and on every change."""

    robot: str = f(maxlen=ID_MAX)
    stamp_s: float = f(lo=0.0)
    state: str = f(choices=ROBOT_STATES)
    task_id: str = f("", maxlen=ID_MAX)
    task_state: str = f("none", choices=TASK_STATES)
    battery_v: float = f(0.0, lo=0.0, hi=60.0)
    link_ok: bool = f(True)
    goals_reached: int = f(0, lo=0)
    outbox: int = f(0, lo=0)
    detail: str = f("", maxlen=1024)


@message("detection")
class Detection(Message):
    """Something a robot found, kept in its outbox until acknowledged; fusion is idempotent on (robot, seq)."""

    robot: str = f(maxlen=ID_MAX)
    seq: int = f(lo=0)
    stamp_s: float = f(lo=0.0)
    kind: str = f(choices=DETECTION_KINDS)
    x: float = f()
    y: float = f()
    size_m: float = f(0.0, lo=0.0, hi=100.0)  # obstacle extent seen (0 for metal)
    sigma_m: float = f(0.0, lo=0.0)


@message("detection_ack")
class DetectionAck(Message):
    robot: str = f(maxlen=ID_MAX)
    seq: int = f(lo=0)


@message("path")
class PathMsg(Message):
    robot: str = f(maxlen=ID_MAX)
    stamp_s: float = f(lo=0.0)
    task_id: str = f("", maxlen=ID_MAX)
    points: tuple[tuple[float, float], ...] = f((), maxlen=200_000)


@message("track")
class SweptTrack(Message):
    """Where the detector swept while the coordinator could not be reached (a radio partition, a coordinator
    restart): point h's segments, sent once when it is heard from again, so the ground is counted as
    swept instead of being swept again. The poses of that time were published and lost; the misses they would
    have added to the mine map are not replayed (fewer misses only keep a candidate's probability higher)."""

    robot: str = f(maxlen=ID_MAX)
    stamp_s: float = f(lo=0.0)
    segments: tuple[tuple[float, float, float, float], ...] = f((), maxlen=200_000)  # (x0, y0, x1, y1) of h


# --------------------------------------------------------------------------------------------------------------
# coordinator -> fleet


@message("task")
class Task(Message):
    """Work for one robot. A new task pre-empts the old one."""

    task_id: str = f(maxlen=ID_MAX)
    robot: str = f(maxlen=ID_MAX)
    kind: str = f(choices=TASK_KINDS)
    goal: tuple[float, float] | None = f(None)
    lanes: tuple[tuple[float, float, float, float], ...] = f((), maxlen=100_000)  # (x0, y0, x1, y1)
    planner: str = f("astar", maxlen=32)
    speed_mps: float = f(0.0, lo=0.0, hi=10.0)  # 0: the robot's own safe speed
    issued_s: float = f(0.0, lo=0.0)


@message()
class MineRecord(Message):
    mine_id: int = f(lo=0)
    x: float = f()
    y: float = f()
    probability: float = f(lo=0.0, hi=1.0)
    status: str = f(choices=MINE_STATES)
    hits: int = f(0, lo=0)


@message()
class ObstacleRecord(Message):
    x: float = f()
    y: float = f()
    radius_m: float = f(lo=0.0)


@message("map_update")
class MapUpdate(Message):
    """The fused map's objects, published on every change and at least every second (the agents take it as
    the coordinator's heartbeat)."""

    stamp_s: float = f(lo=0.0)
    coverage: float = f(lo=0.0, hi=1.0)
    mines: tuple[MineRecord, ...] = f((), maxlen=100_000)
    obstacles: tuple[ObstacleRecord, ...] = f((), maxlen=100_000)


@message("map_snapshot")
class MapSnapshot(Message):
    """The whole map for a late joiner: objects plus the coverage and probability grids (row 0 = lowest y)."""

    stamp_s: float = f(lo=0.0)
    origin: tuple[float, float] = f()
    cell_m: float = f(lo=1e-6)
    rows: int = f(lo=0, hi=100_000)
    cols: int = f(lo=0, hi=100_000)
    coverage_grid: bytes = f()  # uint8 per cell, 1 = swept
    probability_grid: bytes = f()  # uint8 per cell, mine probability * 255
    coverage: float = f(lo=0.0, hi=1.0)
    mines: tuple[MineRecord, ...] = f((), maxlen=100_000)
    obstacles: tuple[ObstacleRecord, ...] = f((), maxlen=100_000)


@message("event")
class Event(Message):
    """A line for the operators' log: task assigned, mine confirmed, robot lost."""

    stamp_s: float = f(lo=0.0)
    source: str = f(maxlen=ID_MAX)
    kind: str = f(maxlen=64)
    text: str = f(maxlen=4096)
    robot: str = f("", maxlen=ID_MAX)


@message("mission_state")
class MissionState(Message):
    """The coordinator's view of the mission, published on change and answered on query."""

    stamp_s: float = f(lo=0.0)
    scenario: str = f(maxlen=256)
    kind: str = f(maxlen=32)
    done: bool = f()
    robots: tuple[str, ...] = f((), maxlen=10_000)
    goals_reached: int = f(0, lo=0)
    coverage: float = f(0.0, lo=0.0, hi=1.0)
    tasks_open: int = f(0, lo=0)
    detections: int = f(0, lo=0)


# --------------------------------------------------------------------------------------------------------------
# simulator -> viewer, score (never to agents)


@message()
class RobotTruth(Message):
    robot: str = f(maxlen=ID_MAX)
    x: float = f()
    y: float = f()
    phi: float = f(lo=-1e4, hi=1e4)


@message("sim_truth")
class SimTruth(Message):
    tick: int = f(lo=0)
    stamp_s: float = f(lo=0.0)
    robots: tuple[RobotTruth, ...] = f((), maxlen=10_000)
    collisions: int = f(0, lo=0)
    mines_run_over: int = f(0, lo=0)
    late_commands: int = f(0, lo=0)
    rejected_commands: int = f(0, lo=0)


@message("sim_world")
class SimWorld(Message):
    """The simulator's ground truth objects (static)."""

    mines: tuple[tuple[float, float], ...] = f((), maxlen=100_000)
    obstacles: tuple[tuple[tuple[float, float], ...], ...] = f((), maxlen=100_000)  # polygons


def decode_any(payload: bytes) -> Message:
    """Decode a payload of any registered kind."""
    try:
        obj = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=True, use_list=True)
    except Exception as e:  # msgpack raises many types
        raise MessageError("Message", "", f"not msgpack: {type(e).__name__}") from None
    if not isinstance(obj, list) or len(obj) != 3 or not isinstance(obj[1], str) or obj[1] not in REGISTRY:
        raise MessageError("Message", "", "unknown or missing kind")
    return REGISTRY[obj[1]].decode(payload)
