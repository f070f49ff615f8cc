"""The lockstep simulator as a process on the test router, steered by this test as its one robot's agent."""

from __future__ import annotations

import threading

from shared.bus import Bus
from shared.messages import Command, Event, Telemetry
from tests.recorder import Recorder

ONE_ROBOT = """
name = "lockstep-one"
[field]
width = 0.7
height = 0.45
[[robots]]
id = "r1"
start = [0.08, 0.08, 0.0]
[mission]
kind = "sweep"
time_limit_s = 400.0
"""


def test_lockstep_waits_for_its_robots_when_every_one_is_gone(services, bus: Bus, tmp_path):
    """Every robot's token gone at once (the simulator's own router killed, as in a fault run): the world waits
    for one to come back instead of running on with nobody steering (it ran 200 s of simulated time in a second,
    and the agents came back to a world they had not seen). Its one robot's agent here is this test: it answers
    each tick, withdraws its token, waits for the simulator to say it waits, and declares the token again; the
    next tick it is sent is the one after the last it answered, or the one after that."""
    scn = tmp_path / "one.toml"
    scn.write_text(ONE_ROBOT)
    k = bus.keys
    events = Recorder(bus, k.event, Event)
    answered: list[int] = []
    seen: list[int] = []
    lock = threading.Lock()
    answering = threading.Event()
    answering.set()

    def on_tel(tel: Telemetry, key: str) -> None:
        with lock:
            seen.append(tel.tick)
        if answering.is_set():
            bus.put(k.robot("r1", "cmd"), Command(robot="r1", tick=tel.tick, u_mps=0.05, w_radps=0.5))
            with lock:
                answered.append(tel.tick)

    ticks = Recorder(bus, k.robot("r1", "telemetry"), Telemetry)
    bus.subscribe(k.robot("r1", "telemetry"), Telemetry, on_tel)
    token = bus.token(k.alive_robot("r1"))
    services("sim", "sim", "--scenario", str(scn))
    ticks.wait(lambda t: t.tick >= 20, 60.0, "tick 20 in lockstep")
    answering.clear()
    token.undeclare()
    _, gone = events.wait(lambda e: e.source == "sim" and e.kind == "robots_gone", 15.0, "the simulator waiting")
    with lock:
        last = max(answered)
        since = [t for t in seen if t > last]
        n_before = len(seen)
    assert len(since) <= 1, f"ticks {since} were sent after the token went ({gone.text}): the world ran on"
    answering.set()
    token = bus.token(k.alive_robot("r1"))
    _, back = events.wait(lambda e: e.source == "sim" and e.kind == "robots_back", 15.0, "the simulator going on")
    assert "r1 back" in back.text
    ticks.wait(lambda t: t.tick >= last + 20, 30.0, "lockstep going on after the return")
    with lock:
        first = seen[n_before]
    assert first <= last + 2, f"the first tick after the return was {first}, the last answered {last}"
    token.undeclare()
