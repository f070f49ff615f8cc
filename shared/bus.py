"""A small typed wrapper over a zenoh.Session: typed put/subscribe, queryables and get, liveliness.

Every callback decodes at the edge: a payload that does not validate is counted and logged (rate-limited) and
never raises into zenoh. Zenoh options are applied in one fixed order (STYLE.md): config file, mode, connect,
listen, multicast scouting, then the repeatable `--cfg KEY:VALUE` JSON5 overrides.
"""

from __future__ import annotations

import contextlib
import json
import logging
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import zenoh

from shared.keys import DEFAULT_FLEET, Keys
from shared.messages import Message, MessageError

log = logging.getLogger("swarm.bus")
M = TypeVar("M", bound=Message)

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


class QueryRefused(Exception):
    """Raised by a queryable handler to answer the query with `reply_err` and this message."""


class BusError(RuntimeError):
    """A failed request on the bus (no reply, an error reply, a reply that does not validate)."""


@dataclass(frozen=True)
class ZenohOptions:
    """The common Zenoh options of every service command (SPEC section 8)."""

    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    mode: str | None = None
    config_file: str | None = None
    cfg: tuple[str, ...] = ()  # "KEY:VALUE" with VALUE in JSON5
    fleet: str = DEFAULT_FLEET
    multicast_scouting: bool = False

    def to_config(self, *, default_mode: str = "client", default_connect: Iterable[str] = (DEFAULT_ENDPOINT,)):
        """Build the zenoh.Config in the fixed order: file, mode, connect, listen, scouting, --cfg overrides."""
        conf = zenoh.Config.from_file(self.config_file) if self.config_file else zenoh.Config()
        mode = self.mode or (None if self.config_file else default_mode)
        if mode is not None:
            if mode not in ("client", "peer", "router"):
                raise ValueError(f"--mode: expected client, peer or router, got {mode!r}")
            conf.insert_json5("mode", json.dumps(mode))
        connect = list(self.connect) or ([] if self.config_file else list(default_connect))
        if connect:
            conf.insert_json5("connect/endpoints", json.dumps(connect))
        if self.listen:
            conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        for item in self.cfg:
            key, sep, value = item.partition(":")
            if not sep or not key:
                raise ValueError(f"--cfg {item!r}: expected KEY:VALUE with VALUE in JSON5")
            try:
                conf.insert_json5(key, value)
            except Exception as e:  # zenoh raises ZError with the reason
                raise ValueError(f"--cfg {item!r}: {e}") from None
        return conf

    def connected_to(self, endpoint: str) -> ZenohOptions:
        return ZenohOptions(
            connect=(endpoint,),
            listen=(),
            mode=self.mode,
            config_file=self.config_file,
            cfg=self.cfg,
            fleet=self.fleet,
            multicast_scouting=self.multicast_scouting,
        )

    def as_args(self) -> list[str]:
        """The same options as command-line arguments for a child service."""
        args: list[str] = []
        for c in self.connect:
            args += ["--connect", c]
        for item in self.listen:
            args += ["--listen", item]
        if self.mode:
            args += ["--mode", self.mode]
        if self.config_file:
            args += ["--zenoh-config", self.config_file]
        for c in self.cfg:
            args += ["--cfg", c]
        args += ["--fleet", self.fleet]
        return args


@dataclass
class BusStats:
    received: Counter = field(default_factory=Counter)
    rejected: Counter = field(default_factory=Counter)
    callback_errors: Counter = field(default_factory=Counter)
    sent: Counter = field(default_factory=Counter)
    redeclared: int = 0  # declarations made anew (redeclare())

    def total_rejected(self) -> int:
        return sum(self.rejected.values())


class Polled(Generic[M]):
    """The reading end of Bus.subscribe_polled: `drain()` gives every valid message received since the last
    call, oldest first, as (message, key); invalid payloads are counted and logged like a subscriber's."""

    def __init__(self, bus: Bus, key: str, cls: type[M]):
        self.bus = bus
        self.key = key
        self.cls = cls
        self.subscriber: Any = None  # the zenoh subscriber now declared (a new one after Bus.redeclare)

    def drain(self) -> list[tuple[M, str]]:
        out: list[tuple[M, str]] = []
        sub = self.subscriber
        if sub is None:
            return out
        while True:
            try:
                sample = sub.try_recv()
            except Exception:  # undeclared (closing, or declared anew meanwhile): nothing more from this one
                return out
            if sample is None:
                return out
            got = self.bus._accept(self.key, self.cls, sample)
            if got is not None:
                out.append(got)


class Bus:
    """One zenoh session with typed helpers. Use as a context manager so it closes on any exit."""

    def __init__(self, options: ZenohOptions | zenoh.Config, *, name: str = "swarm"):
        if isinstance(options, ZenohOptions):
            self.keys = Keys(options.fleet)
            conf = options.to_config()
        else:
            self.keys = Keys(DEFAULT_FLEET)
            conf = options
        self.name = name
        self.stats = BusStats()
        self._last_log: dict[str, float] = {}
        self._decls: list[Any] = []
        self._recipes: dict[int, Callable[[], Any]] = {}  # id(declaration) -> how to declare it again
        self._lock = threading.Lock()
        self._closing = threading.Event()  # set by close(): ends a get_one's asking again at once
        self.session = zenoh.open(conf)
        self._publishers: dict[str, zenoh.Publisher] = {}

    # -- lifecycle --------------------------------------------------------------------------------------------
    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._closing.set()
        with self._lock:
            decls, self._decls = self._decls, []
            self._recipes.clear()
            pubs, self._publishers = list(self._publishers.values()), {}
        for d in reversed(decls + pubs):
            with contextlib.suppress(Exception):  # already undeclared, or the session is gone: nothing to undo
                d.undeclare()
        if not self.session.is_closed():
            self.session.close()

    # -- publish ----------------------------------------------------------------------------------------------
    def put(self, key: str, msg: Message, *, express: bool = False, droppable: bool = False) -> None:
        """Publish one message on `key` (a declared publisher per key is reused).

        Congestion control is BLOCK unless `droppable`: zenoh's default (DROP) silently loses messages when a
        queue fills in a burst, and a lost command stalls a lockstep tick for its whole deadline."""
        pub = self._publishers.get(key)
        if pub is None:
            with self._lock:
                pub = self._publishers.get(key)
                if pub is None:
                    cc = zenoh.CongestionControl.DROP if droppable else zenoh.CongestionControl.BLOCK
                    pub = self.session.declare_publisher(key, express=express, congestion_control=cc)
                    self._publishers[key] = pub
        pub.put(msg.encode())
        self.stats.sent[key] += 1

    def put_raw(self, key: str, payload: bytes) -> None:
        self.session.put(key, payload)

    # -- subscribe --------------------------------------------------------------------------------------------
    def subscribe(self, key: str, cls: type[M], callback: Callable[[M, str], None]) -> Any:
        """Call `callback(msg, key)` for each valid `cls` message on `key`; invalid ones are counted, logged."""

        def on_sample(sample: zenoh.Sample) -> None:
            got = self._accept(key, cls, sample)
            if got is None:
                return
            msg, k = got
            try:
                callback(msg, k)
            except Exception:  # a handler bug must not kill zenoh's thread: log it and count it
                self.stats.callback_errors[key] += 1
                log.exception("%s: handler for %s failed", self.name, k)

        return self._declare(lambda: self.session.declare_subscriber(key, on_sample))

    def subscribe_polled(self, key: str, cls: type[M], *, capacity: int = 256, remote_only: bool = False) -> Polled[M]:
        """A subscription that runs no Python per message: zenoh keeps the last `capacity` samples on `key` in
        a ring (the oldest dropped when full, never blocking zenoh's thread), and `Polled.drain()` decodes
        and returns them when the owner asks. For a stream the owner reads at its own pace (each tick), where
        a callback per message would cost a thread wake-up and the GIL for every sample. `remote_only`: what
        this session publishes itself on `key` is not delivered to it (an agent's own pose among all robots')."""
        polled: Polled[M] = Polled(self, key, cls)
        origin = zenoh.Locality.REMOTE if remote_only else zenoh.Locality.ANY

        def make() -> Any:
            sub = self.session.declare_subscriber(key, zenoh.handlers.RingChannel(capacity), allowed_origin=origin)
            polled.subscriber = sub
            return sub

        self._declare(make)
        return polled

    def _declare(self, make: Callable[[], Any], *, again: bool = True) -> Any:
        """Declare with `make` and keep it (undeclared on close; declared anew by redeclare() if `again`)."""
        decl = make()
        with self._lock:
            self._decls.append(decl)
            if again:
                self._recipes[id(decl)] = make
        return decl

    def redeclare(self) -> int:
        """Declare every subscriber, queryable and liveliness subscriber anew, and undeclare the old ones;
        returns how many. Across the netns hosts (a mesh of four routers, zenoh 1.10.2) a healed partition has
        left a client's declarations unknown beyond its own router: its messages went out, none came in. A
        fresh declaration is propagated on the links as they are now. Tokens are left alone (a new one would
        read as the client leaving and coming back)."""
        with self._lock:
            old = [(d, self._recipes.pop(id(d))) for d in self._decls if id(d) in self._recipes]
        for d, make in old:
            with contextlib.suppress(Exception):
                d.undeclare()
            with self._lock:
                self._decls.remove(d)
            self._declare(make)
        self.stats.redeclared += len(old)
        return len(old)

    def _accept(self, key: str, cls: type[M], sample: zenoh.Sample) -> tuple[M, str] | None:
        """A PUT sample on subscription `key` decoded as `cls`, with the key it came on; None for a DELETE or
        a payload that does not validate (counted and logged)."""
        if sample.kind != zenoh.SampleKind.PUT:
            return None
        k = str(sample.key_expr)
        try:
            msg = cls.decode(sample.payload.to_bytes())
        except MessageError as e:
            self._reject(key, e, where=k)
            return None
        self.stats.received[key] += 1
        return msg, k

    def _reject(self, key: str, err: Exception, *, where: str | None = None) -> None:
        """Count a payload refused on subscription `key` (received on `where`) and log it, at most every 5 s."""
        self.stats.rejected[key] += 1
        now = time.monotonic()
        if now - self._last_log.get(key, -1e9) > 5.0:
            self._last_log[key] = now
            log.warning(
                "%s: rejected payload on %s: %s (%d rejected on %s)", self.name, where or key, err,
                self.stats.rejected[key], key,
            )

    # -- queries ----------------------------------------------------------------------------------------------
    def queryable(self, key: str, handler: Callable[[str, dict[str, str]], Message]) -> Any:
        """Answer queries on `key` with `handler(key, parameters) -> Message`; QueryRefused -> reply_err."""

        def on_query(query: zenoh.Query) -> None:
            params = {k: v for k, v in query.parameters}
            try:
                msg = handler(str(query.key_expr), params)
            except QueryRefused as e:
                self.stats.rejected[key] += 1
                query.reply_err(str(e).encode())
                return
            except Exception as e:  # answer, never leave the asker waiting for its timeout
                self.stats.callback_errors[key] += 1
                log.exception("%s: queryable %s failed", self.name, key)
                query.reply_err(f"internal error: {type(e).__name__}: {e}".encode())
                return
            query.reply(key, msg.encode())

        return self._declare(lambda: self.session.declare_queryable(key, on_query))

    def get(self, selector: str, cls: type[M], *, timeout_s: float = 2.0) -> list[M]:
        """Query and return every valid reply; error replies raise BusError."""
        out: list[M] = []
        errors: list[str] = []
        for reply in self.session.get(selector, timeout=timeout_s):
            if reply.ok is not None:
                try:
                    out.append(cls.decode(reply.ok.payload.to_bytes()))
                except MessageError as e:
                    self._reject(selector, e)
                    errors.append(str(e))
            else:
                errors.append(reply.err.payload.to_string())
        if not out and errors:
            raise BusError(f"query {selector}: {'; '.join(errors)}")
        return out

    def get_one(self, selector: str, cls: type[M], *, timeout_s: float = 2.0) -> M:
        """The first valid reply within `timeout_s`. A query that ends at once without a reply is asked again
        until then: for a moment after a queryable was declared anew (a restart, `redeclare`), the asker's
        session may close a query at once as having no queryable (eclipse-zenoh/zenoh#2767, zenoh 1.10)."""
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            replies = self.get(selector, cls, timeout_s=max(left, 0.05))
            if replies:
                return replies[0]
            if deadline - time.monotonic() <= 0.05 or self._closing.wait(0.05):  # paced, not a busy loop
                raise BusError(f"query {selector}: no reply within {timeout_s} s")

    # -- liveliness -------------------------------------------------------------------------------------------
    def token(self, key: str) -> zenoh.LivelinessToken:
        return self._declare(lambda: self.session.liveliness().declare_token(key), again=False)

    def watch(self, key: str, callback: Callable[[str, bool], None], *, history: bool = True) -> Any:
        """Call `callback(key, alive)` on each liveliness change under `key` (with the present ones first)."""

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                callback(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)
            except Exception:  # as for subscribers: never raise into zenoh
                self.stats.callback_errors[key] += 1
                log.exception("%s: liveliness handler for %s failed", self.name, key)

        return self._declare(lambda: self.session.liveliness().declare_subscriber(key, on_sample, history=history))

    def alive(self, key: str, *, timeout_s: float = 2.0) -> list[str]:
        """Keys of the liveliness tokens present now under `key`."""
        return [str(r.ok.key_expr) for r in self.session.liveliness().get(key, timeout=timeout_s) if r.ok]

    def wait_alive(self, key: str, *, count: int = 1, timeout_s: float = 10.0) -> list[str]:
        """Wait until at least `count` tokens are present under `key` (event-driven, with a deadline)."""
        seen: set[str] = set()
        cond = threading.Condition()

        def on_change(k: str, up: bool) -> None:
            with cond:
                if up:
                    seen.add(k)
                else:
                    seen.discard(k)
                cond.notify_all()

        sub = self.session.liveliness().declare_subscriber(
            key, lambda s: on_change(str(s.key_expr), s.kind == zenoh.SampleKind.PUT), history=True
        )
        try:
            with cond:
                ok = cond.wait_for(lambda: len(seen) >= count, timeout=timeout_s)
            if not ok:
                raise TimeoutError(f"{key}: {len(seen)} of {count} alive after {timeout_s} s: {sorted(seen)}")
            return sorted(seen)
        finally:
            sub.undeclare()
