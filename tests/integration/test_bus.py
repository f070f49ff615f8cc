"""The typed bus over a real router: publish/subscribe, queries with errors, liveliness, garbage at the edge."""

from __future__ import annotations

import threading
import time

import pytest

from shared.bus import Bus, BusError, QueryRefused
from shared.messages import Command, MissionState, Pose


def _collector():
    got: list = []
    cond = threading.Condition()

    def cb(msg, key):
        with cond:
            got.append((msg, key))
            cond.notify_all()

    def wait(n: int, timeout_s: float = 5.0):
        with cond:
            assert cond.wait_for(lambda: len(got) >= n, timeout=timeout_s), f"got {len(got)} of {n}"
        return got

    return cb, wait, got, cond


def test_typed_put_subscribe_and_rejects(bus: Bus, zopts):
    cb, wait, got, _ = _collector()
    key = bus.keys.robot("r1", "cmd")
    bus.subscribe(bus.keys.all_robots("cmd"), Command, cb)
    with Bus(zopts, name="other") as other:
        # the subscription needs a moment to reach the router: publish until the first message arrives
        arrived = threading.Event()
        for i in range(100):
            other.put(key, Command(robot="r1", tick=i, u_mps=0.1, w_radps=0.0))
            if arrived.wait(0.05) or got:
                break
        n0 = len(wait(1))
        other.put_raw(key, b"\x00garbage")
        other.put_raw(key, Pose(robot="r1", tick=1, stamp_s=0.0, x=0, y=0, phi=0).encode())  # wrong kind
        other.put(key, Command(robot="r1", tick=999, u_mps=0.2, w_radps=0.1))
        msgs = wait(n0 + 1)
    assert msgs[-1][0].tick == 999 and msgs[-1][1] == key
    assert bus.stats.rejected[bus.keys.all_robots("cmd")] == 2, bus.stats.rejected


def test_queryable_answers_and_refuses(bus: Bus, zopts):
    state = MissionState(stamp_s=1.0, scenario="s", kind="sweep", done=False)

    def handler(key, params):
        if params:
            raise QueryRefused(f"no parameters expected, got {sorted(params)}")
        return state

    bus.queryable(bus.keys.mission_state, handler)
    with Bus(zopts, name="asker") as asker:
        assert asker.get_one(asker.keys.mission_state, MissionState, timeout_s=5.0) == state
        with pytest.raises(BusError, match="no parameters expected"):
            asker.get(asker.keys.mission_state + "?x=1", MissionState, timeout_s=5.0)


def test_liveliness_history_and_delete(bus: Bus, zopts):
    events: list = []
    cond = threading.Condition()

    def on_change(key, up):
        with cond:
            events.append((key.rsplit("/", 1)[-1], up))
            cond.notify_all()

    with Bus(zopts, name="robot") as robot:
        tok = robot.token(robot.keys.alive_robot("r7"))
        bus.wait_alive(bus.keys.alive_robots, count=1, timeout_s=5.0)
        bus.watch(bus.keys.alive_robots, on_change, history=True)
        with cond:
            assert cond.wait_for(lambda: ("r7", True) in events, timeout=5.0)  # from history
        tok.undeclare()
        with cond:
            assert cond.wait_for(lambda: ("r7", False) in events, timeout=5.0)


def _state(tasks_open: int, stamp_s: float = 0.0) -> MissionState:
    return MissionState(stamp_s=stamp_s, scenario="s", kind="sweep", done=False, tasks_open=tasks_open)


def test_redeclared_subscriptions_and_queryables_go_on_exactly_once(bus: Bus, zopts):
    """`redeclare` (the agents' and the coordinator's remedy for declarations a healed partition left unknown
    beyond their router): every subscriber and queryable is declared anew, each message still comes once."""
    got: list[int] = []
    cond = threading.Condition()

    def on_state(msg: MissionState, key: str) -> None:
        with cond:
            got.append(msg.tasks_open)
            cond.notify_all()

    with Bus(zopts, name="listener") as listener:
        listener.subscribe(listener.keys.mission_state, MissionState, on_state)
        listener.queryable(listener.keys.map_snapshot + "x", lambda k, p: _state(0, 1.0))

        def put_until_one_comes(k: int) -> int:
            """Publish k, k+1, ... until one arrives: the subscriber's declaration has reached the router
            (those published before it went nowhere). Returns the one that came."""
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline:
                bus.put(bus.keys.mission_state, _state(k))
                with cond:
                    if cond.wait_for(lambda k=k: k in got, timeout=0.2):
                        return k
                k += 1
            raise AssertionError(f"nothing came on {bus.keys.mission_state} in 5 s (published up to {k - 1})")

        put_until_one_comes(1)
        assert listener.redeclare() == 2 and listener.stats.redeclared == 2
        put_until_one_comes(1 + max(got))
        bus.put(bus.keys.mission_state, _state(1000))
        with cond:
            assert cond.wait_for(lambda: 1000 in got, timeout=5.0)
        assert got.count(1000) == 1, f"a message came {got.count(1000)} times after the redeclaration"
        assert bus.get_one(bus.keys.map_snapshot + "x", MissionState, timeout_s=5.0).stamp_s == 1.0


def test_polled_subscription_keeps_samples_for_drain_in_order_and_rejects(bus: Bus, zopts):
    """`subscribe_polled` (the agents' read of the others' poses at each tick): every valid sample since the
    last drain, oldest first; garbage counted; still one copy of each after `redeclare`. A callback
    subscription on the same robot's key is the event the test waits on (both are fed by one dispatch)."""
    polled = bus.subscribe_polled(bus.keys.all_robots("pose"), Pose)
    cb, wait, got, cond = _collector()
    key = bus.keys.robot("r1", "pose")
    bus.subscribe(key, Pose, cb)

    def pose(tick: int) -> Pose:
        return Pose(robot="r1", tick=tick, stamp_s=0.1 * tick, x=0.01 * tick, y=0.0, phi=0.0)

    with Bus(zopts, name="robot") as robot:
        for i in range(100):  # until both declarations have reached the router
            robot.put(key, pose(i))
            if got:
                break
            time.sleep(0.05)
        with cond:  # the last pose published has come (those before the declarations went nowhere)
            assert cond.wait_for(lambda: any(m.tick == i for m, _ in got), timeout=5.0)
        polled.drain()
        robot.put_raw(key, b"\x00garbage")
        robot.put_raw(key, Command(robot="r1", tick=1, u_mps=0.0, w_radps=0.0).encode())  # wrong kind
        for t in range(1000, 1010):
            robot.put(key, pose(t))
        with cond:
            assert cond.wait_for(lambda: any(m.tick == 1009 for m, _ in got), timeout=5.0)
        drained = polled.drain()
        assert [m.tick for m, _ in drained] == list(range(1000, 1010)), [m.tick for m, _ in drained]
        assert {k for _, k in drained} == {key}
        assert polled.drain() == []
        assert bus.stats.rejected[bus.keys.all_robots("pose")] == 2, bus.stats.rejected
        bus.redeclare()
        deadline = time.monotonic() + 5.0
        t = 2000
        while time.monotonic() < deadline:  # the new declarations reach the router
            robot.put(key, pose(t))
            if any(m.tick >= 2000 for m, _ in got) and any(m.tick >= 2000 for m, _ in polled.drain()):
                break
            time.sleep(0.05)
            t += 1
        else:
            raise AssertionError("nothing came to the polled subscription after the redeclaration")
        with cond:  # the last pose put in the loop has come too
            assert cond.wait_for(lambda: any(m.tick == t for m, _ in got), timeout=5.0)
        polled.drain()
        robot.put(key, pose(5000))
        with cond:
            assert cond.wait_for(lambda: any(m.tick == 5000 for m, _ in got), timeout=5.0)
        assert [m.tick for m, _ in polled.drain()] == [5000]


def test_a_remote_only_polled_subscription_gets_the_others_samples_not_its_own(bus: Bus, zopts):
    """An agent's read of every robot's pose (`remote_only`): what its own session publishes on the key is not
    delivered to it; what others publish is. A callback subscription of the same session, which gets both, is
    the event the test waits on."""
    k = bus.keys

    def pose(robot: str, tick: int) -> Pose:
        return Pose(robot=robot, tick=tick, stamp_s=0.1 * tick, x=0.01 * tick, y=0.0, phi=0.0)

    with Bus(zopts, name="agent-r1") as agent:
        polled = agent.subscribe_polled(k.all_robots("pose"), Pose, remote_only=True)
        cb, _wait, got, cond = _collector()
        agent.subscribe(k.all_robots("pose"), Pose, cb)
        for i in range(100):  # until the declarations have reached the router
            bus.put(k.robot("r2", "pose"), pose("r2", i))
            if got:
                break
            time.sleep(0.05)
        with cond:
            assert cond.wait_for(lambda: any(m.tick == i for m, _ in got), timeout=5.0)
        polled.drain()
        for t in range(1000, 1005):
            agent.put(k.robot("r1", "pose"), pose("r1", t))
            bus.put(k.robot("r2", "pose"), pose("r2", t))
        with cond:
            assert cond.wait_for(lambda: {(m.robot, m.tick) for m, _ in got} >= {("r1", 1004), ("r2", 1004)}, 5.0)
        drained = polled.drain()
        assert [(m.robot, m.tick) for m, _ in drained] == [("r2", t) for t in range(1000, 1005)], drained


def test_a_coordinator_started_while_robots_are_alive_takes_their_tokens_from_the_history(bus: Bus, zopts, tmp_path):
    """The liveliness history comes on zenoh's thread while the service is still being built: every handler
    must find what it uses (a fault run in CI lost r1's token to an AttributeError, the pose ring declared after
    the watch that reads it)."""
    from services.coordinator.service import CoordinatorService
    from services.coordinator.store import Store
    from shared.scenario import load_scenario

    states: list[MissionState] = []
    cond = threading.Condition()

    def on_state(msg: MissionState, key: str) -> None:
        with cond:
            states.append(msg)
            cond.notify_all()

    with Bus(zopts, name="robots") as robots:
        for rid in ("r1", "r2", "r3"):
            robots.token(robots.keys.alive_robot(rid))
        bus.wait_alive(bus.keys.alive_robots, count=3, timeout_s=5.0)
        with Bus(zopts, name="watcher") as watcher:
            watcher.subscribe(watcher.keys.mission_state, MissionState, on_state)
            store = Store(tmp_path / "mission.sqlite")
            try:
                svc = CoordinatorService(bus, load_scenario(None), store)
                with cond:
                    assert cond.wait_for(lambda: any(set(s.robots) >= {"r1", "r2", "r3"} for s in states),
                                         timeout=5.0), states
                assert not bus.stats.callback_errors, bus.stats.callback_errors
                assert all(svc.mission.robots[r].alive for r in ("r1", "r2", "r3"))
            finally:
                store.close()
