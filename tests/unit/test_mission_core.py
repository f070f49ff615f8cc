"""The coordinator's pure Mission (services/coordinator/mission.py) with a real SQLite store: a robot lost
mid-sweep leaves its body in the field."""

from __future__ import annotations

import tomllib

import numpy as np

from services.coordinator.allocation import box_gap, package_box
from services.coordinator.mission import Mission
from services.coordinator.store import Store
from shared.geometry import segment_point_distance
from shared.messages import Pose, Status, SweptTrack
from shared.scenario import parse_scenario

SCENARIO = """
name = "lost-body"
[field]
width = 1.2
height = 0.8
[[robots]]
id = "r1"
start = [0.1, 0.1, 0.0]
[[robots]]
id = "r2"
start = [0.1, 0.7, 0.0]
[mission]
kind = "sweep"
"""


def _cell_free(m: Mission, x: float, y: float) -> bool:
    c = m.cov
    col, row = int((x - c.origin[0]) / c.cell_m), int((y - c.origin[1]) / c.cell_m)
    return bool(c.free[row, col])


def _lanes_near(m: Mission, x: float, y: float, r: float) -> list:
    return [ln for pid in m.alloc.open_ids() for ln in m.alloc.packages[pid].lanes
            if segment_point_distance((ln.x0, ln.y0), (ln.x1, ln.y1), (x, y)) < r]


def test_a_robot_lost_mid_sweep_is_an_obstacle_where_it_stands_until_it_comes_back(tmp_path):
    sc = parse_scenario(tomllib.loads(SCENARIO)).resolved()
    db = tmp_path / "mission.sqlite"
    m = Mission(sc, Store(db))
    for rid in ("r1", "r2"):
        m.on_alive(rid, True)
    m.tick(0.0)
    x, y = 0.6, 0.42
    m.on_pose(Pose(robot="r2", tick=10, stamp_s=1.0, x=x, y=y, phi=0.0, sweeping=True))
    assert _cell_free(m, x, y)
    m.on_alive("r2", False)
    body = m.profile.body_radius_m
    assert not _cell_free(m, x, y), "the ground under the lost robot is still counted"
    assert not _lanes_near(m, x, y, body), "an open lane still runs under the lost robot"
    assert any(e.kind == "robot_obstacle" and e.robot == "r2" for e in m.drain().events)
    m.checkpoint()
    m.store.close()
    again = Mission(sc, Store(db))  # restarted: the lost robot's body is restored with the other obstacles
    assert not _cell_free(again, x, y)
    again.on_alive("r2", True)
    assert _cell_free(again, x, y), "the robot is back: its old place is free ground again"


def test_a_robot_lost_while_moving_is_an_obstacle_where_its_watchdog_stops_it(tmp_path):
    """Its last command runs on until the firmware's watchdog trips: the body stands past its last pose, along
    its velocity (in-process, a robot killed at 10 s stood 3.8 cm past it, and another drove into it)."""
    sc = parse_scenario(tomllib.loads(SCENARIO)).resolved()
    m = Mission(sc, Store(tmp_path / "mission.sqlite"))
    for rid in ("r1", "r2"):
        m.on_alive(rid, True)
    m.tick(0.0)
    m.on_pose(Pose(robot="r2", tick=10, stamp_s=1.0, x=0.6, y=0.42, phi=0.0, sweeping=True))
    m.on_pose(Pose(robot="r2", tick=11, stamp_s=1.1, x=0.61, y=0.42, phi=0.0, sweeping=True))
    m.on_alive("r2", False)
    x, y, _r = m._lost_bodies["r2"]
    coast = 0.1 * m.profile.coast_time_s
    assert coast > 0.04
    assert abs(x - (0.61 + coast)) < 1e-9 and abs(y - 0.42) < 1e-9, f"the body is at ({x:.3f}, {y:.3f})"
    assert not _cell_free(m, 0.61 + coast + 0.9 * m.profile.body_radius_m, 0.42), "the ground it coasted onto"

def test_regions_allocation_gives_each_robot_its_own_region_and_survives_a_restart(tmp_path):
    """`mission.allocation = "regions"`: each robot's first package is its region's first, the regions are
    saved, and a restarted coordinator has the same regions and owners."""
    sc = parse_scenario(tomllib.loads(SCENARIO + 'allocation = "regions"\n'), "regions.toml")
    db = tmp_path / "m.sqlite"
    m = Mission(sc, Store(db))
    assert sc.mission.allocation == "regions"
    assert len(m.alloc.regions) == 2 and sorted(m.alloc.region_of_robot.values()) == [0, 1]
    for rid in ("r1", "r2"):
        m.on_alive(rid, True)
    m.tick(0.0)
    firsts = {rid: m.alloc.held_by(rid) for rid in ("r1", "r2")}
    assert firsts == {rid: m.alloc.regions[g][0] for rid, g in m.alloc.region_of_robot.items()}
    m.checkpoint()
    regions, owners = m.alloc.regions, dict(m.alloc.region_of_robot)
    m.store.close()
    m2 = Mission(sc, Store(db))
    assert m2.alloc.regions == regions and m2.alloc.region_of_robot == owners



def _started(tmp_path, name: str = "m.sqlite", profile: str | None = None) -> Mission:
    text = SCENARIO if profile is None else SCENARIO.replace('start = [', f'profile = "{profile}"\nstart = [')
    sc = parse_scenario(tomllib.loads(text)).resolved()
    m = Mission(sc, Store(tmp_path / name))
    for rid in ("r1", "r2"):
        m.on_alive(rid, True)
    m.tick(0.0)
    return m


def test_a_robot_back_from_a_partition_goes_on_with_its_task_when_nobody_took_its_package(tmp_path):
    """Lost (the lease expired) and back: its package was returned to the pool, but nobody took it meanwhile,
    so it keeps it, with the same task (the agent, which swept on, takes it as a repeat); its status then says
    the package is done, and it is done."""
    m = _started(tmp_path)
    task, pid = m.robots["r1"].task, m.alloc.held_by("r1")
    assert task is not None and pid is not None
    m.on_status(Status(robot="r2", stamp_s=1.0, state="moving", task_id=m.robots["r2"].task.task_id,
                       task_state="active"))  # r2 busy: nobody to take r1's package
    m.on_alive("r1", False)
    assert m.alloc.held_by("r1") is None  # back in the pool (split round r1's body, which stands on it)
    m.on_alive("r1", True)
    assert m.robots["r1"].task == task and m.alloc.held_by("r1") == pid
    assert any("goes on with task" in e.text for e in m.drain().events)
    m.on_status(Status(robot="r1", stamp_s=30.0, state="done", task_id=task.task_id, task_state="done"))
    assert m.alloc.state[pid] == "done"


def test_a_robot_back_from_a_partition_gets_new_work_when_its_package_was_taken(tmp_path):
    m = _started(tmp_path)
    t1, p1 = m.robots["r1"].task, m.alloc.held_by("r1")
    m.on_alive("r1", False)
    r2 = m.robots["r2"]
    parts = {p1, *m.alloc.replaced_by.get(p1, [])}  # r1's body, an obstacle now, split its package
    # r2, done, takes work; sooner or later a part of r1's package (finish the others it gets first)
    for _ in range(len(m.alloc.packages)):
        m.on_status(Status(robot="r2", stamp_s=5.0, state="done", task_id=r2.task.task_id, task_state="done"))
        if m.alloc.held_by("r2") in parts or r2.task is None or r2.task.kind != "sweep":
            break
    assert m.alloc.held_by("r2") in parts
    m.on_alive("r1", True)
    assert m.robots["r1"].task is not None and m.robots["r1"].task.task_id != t1.task_id
    assert m.alloc.held_by("r1") != p1


def test_ground_swept_out_of_reach_is_counted_when_the_track_comes(tmp_path):
    m = _started(tmp_path)
    before = m.cov.coverage()
    segs = tuple((0.2 + 0.01 * i, 0.4, 0.21 + 0.01 * i, 0.4) for i in range(60))
    n = m.on_track(SweptTrack(robot="r1", stamp_s=10.0, segments=segs))
    assert n > 0 and m.cov.coverage() > before
    x, y = 0.5, 0.4
    c = m.cov
    assert c.swept[int((y - c.origin[1]) / c.cell_m), int((x - c.origin[0]) / c.cell_m)]
    # a jump (two points further apart than the pose gap) is not swept ground; an unknown robot's track is refused
    far = m.on_track(SweptTrack(robot="r1", stamp_s=11.0, segments=((0.2, 0.2, 1.0, 0.2),)))
    assert far == 0
    assert m.on_track(SweptTrack(robot="r9", stamp_s=11.0, segments=segs)) == 0


def test_coverage_gaps_wait_for_a_robot_lost_recently_and_not_for_ever(tmp_path):
    """The packages are done but a robot went a moment ago (a partition, say): no gap round is spent and the
    mission does not end while it may come back with its track and its detections; after LOST_GRACE_S of
    mission time (from the first report of any robot since) it is counted out and the others sweep the gaps."""
    m = _started(tmp_path)
    m.on_alive("r1", False)
    for pid in list(m.alloc.packages):  # every package swept (by r2, say): only the gaps are left
        if m.alloc.state[pid] in ("open", "assigned"):
            m.alloc.state[pid] = "done"
    m.robots["r2"].task = None
    m.tick(1.0)
    assert m.gap_rounds == 0 and not m.done  # nobody has reported since r1 went: its grace has not started
    # a lockstep simulation's mission time jumps after a partition: the grace counts from the first report
    m.on_pose(Pose(robot="r2", tick=1, stamp_s=m.stamp_s + 10 * m.LOST_GRACE_S, x=0.6, y=0.4, phi=0.0))
    m.tick(2.0)
    assert m.gap_rounds == 0 and not m.done
    m.on_pose(Pose(robot="r2", tick=2, stamp_s=m.stamp_s + m.LOST_GRACE_S + 1.0, x=0.6, y=0.4, phi=0.0))
    m.tick(3.0)
    assert m.gap_rounds == 1 and m.robots["r2"].task is not None


def test_a_gap_round_that_sweeps_nothing_does_not_count_and_the_next_waits(tmp_path):
    """A walled-in robot reports each gap package in a second with nothing swept: that round is not one of the
    GAP_ROUNDS. The next waits GAP_RETRY_S of mission time (the robot may get out, a lost one come back), and
    after MAX_FUTILE_ROUNDS of them the gaps left are taken as unreachable and the mission ends."""
    m = _started(tmp_path)
    t = 1.0

    def fail_all() -> None:
        nonlocal t
        for _ in range(100):  # a package one robot failed goes to the other: until both have failed them all
            for rs in m.robots.values():
                while rs.task is not None and rs.task.kind == "sweep":
                    t += 0.1
                    m.on_status(Status(robot=rs.robot, stamp_s=m.stamp_s, state="done", task_id=rs.task.task_id,
                                       task_state="failed"))
            for rs in m.robots.values():
                if rs.task is not None and rs.task.kind == "home":
                    m.on_status(Status(robot=rs.robot, stamp_s=m.stamp_s, state="done", task_id=rs.task.task_id,
                                       task_state="done"))
            m._assign_idle()  # what the next tick does: idle robots take the packages the other failed
            if not any(rs.task is not None and rs.task.kind == "sweep" for rs in m.robots.values()):
                break

    def at(stamp: float) -> None:  # wall time as mission time, as in-process
        m.on_pose(Pose(robot="r2", tick=int(stamp * 10), stamp_s=stamp, x=0.1, y=0.7, phi=0.0))
        m.tick(stamp)

    for _ in range(20):  # the planned packages: every one failed by both robots, so dropped
        fail_all()
        at(m.stamp_s + 0.1)
        if m.gap_rounds:
            break
    assert m.gap_rounds == 1 and not m.done
    start = m.stamp_s
    fail_all()
    at(start + 1.0)
    assert m.gap_rounds == 1 and not m.done, "a round was spent at once after one that swept nothing"
    # a lockstep simulation runs GAP_RETRY_S of mission time in a second of wall time: it waits for both
    m.on_pose(Pose(robot="r2", tick=10**6, stamp_s=start + m.GAP_RETRY_S + 0.5, x=0.1, y=0.7, phi=0.0))
    m.tick(start + 2.0)
    assert m.futile_rounds == 0, "the retry came after a second of wall time"
    at(start + m.GAP_RETRY_S + 1.0)  # the retry: the futile round does not count
    assert m.futile_rounds == 1 and m.gap_rounds == 1 and not m.done
    assert any(e.kind == "gaps_futile" for e in m.drain().events)
    for k in range(2, 2 * m.MAX_FUTILE_ROUNDS + 2):
        fail_all()
        at(start + k * (m.GAP_RETRY_S + 1.0))
        if m.done:
            break
    assert m.done and m.futile_rounds == m.MAX_FUTILE_ROUNDS and m.gap_rounds == 1
    m.checkpoint()
    m.store.close()
    again = Mission(m.scenario, Store(tmp_path / "m.sqlite"))
    assert again.futile_rounds == m.MAX_FUTILE_ROUNDS and again.gap_mark == m.gap_mark


def test_poses_are_heartbeats_a_lost_robot_heard_is_alive_and_a_silent_one_is_lost_token_or_not(tmp_path):
    """Seen across the netns hosts: after a partition healed, zenoh brought one robot's poses back but never its
    token, and another partition went by without the tokens going. Poses make a lost robot alive after
    HEARD_ALIVE_S (it gets work again); a robot is lost when they stop for SILENT_S, token or not; one stray pose
    is no robot back."""
    m = _started(tmp_path)
    m.on_alive("r1", False)
    assert not m.robots["r1"].alive
    m.on_pose(Pose(robot="r1", tick=1, stamp_s=1.0, x=0.3, y=0.2, phi=0.0), wall_s=10.0)
    m.tick(10.5)
    assert not m.robots["r1"].alive
    m.tick(13.0)  # silent since: the stray pose is forgotten
    m.on_pose(Pose(robot="r1", tick=2, stamp_s=2.0, x=0.3, y=0.2, phi=0.0), wall_s=13.1)
    m.tick(13.2)
    assert not m.robots["r1"].alive, "one pose brought a lost robot back"
    for k in range(12):
        m.on_pose(Pose(robot="r1", tick=3 + k, stamp_s=3.0 + k, x=0.3, y=0.2, phi=0.0), wall_s=13.2 + 0.1 * k)
    m.tick(14.4)
    assert m.robots["r1"].alive and m.robots["r1"].task is not None, "heard for a second: alive, with work"
    assert any(e.kind == "robot_heard" for e in m.drain().events)
    m.tick(14.4 + m.SILENT_S + 0.1)
    assert not m.robots["r1"].alive, "its poses stopped: lost"
    # a robot whose token stays while its poses stop (a partition zenoh did not notice) is lost all the same
    m.on_pose(Pose(robot="r2", tick=1, stamp_s=20.0, x=0.1, y=0.7, phi=0.0), wall_s=20.0)
    m.tick(20.0 + m.SILENT_S - 0.1)
    assert m.robots["r2"].alive and m.robots["r2"].token
    m.tick(20.0 + m.SILENT_S + 0.1)
    assert not m.robots["r2"].alive, "silent for SILENT_S with its token: not lost"
    assert any(e.kind == "robot_silent" and e.robot == "r2" for e in m.drain().events)


def test_the_mission_does_not_end_while_a_robot_still_holds_detections_in_its_outbox(tmp_path):
    """Seen in a fault run under 30 % loss: the mission was declared done with three detections still in an
    agent's outbox (sent, lost, not yet re-sent). The end waits for the robots' statuses to show their outboxes
    empty, up to OUTBOX_WAIT_S of wall time."""
    m = _started(tmp_path)
    for pid in list(m.alloc.packages):
        m.alloc.state[pid] = "done"
    m.cov.swept[:] = True  # all swept: the end is due
    for rs in m.robots.values():
        rs.task = None
    m.on_status(Status(robot="r1", stamp_s=1.0, state="idle", outbox=3))
    m.tick(10.0)
    assert not m.done, "ended with 3 detections in r1's outbox"
    assert any(e.kind == "outbox_wait" for e in m.drain().events)
    m.tick(10.0 + m.OUTBOX_WAIT_S / 2)
    assert not m.done
    m.on_status(Status(robot="r1", stamp_s=2.0, state="idle", outbox=0))
    m.tick(10.0 + m.OUTBOX_WAIT_S / 2 + 0.2)
    assert m.done
    # and an outbox that never empties (a robot whose detections cannot get through) holds the end only so long
    m2 = _started(tmp_path, "m2.sqlite")
    for pid in list(m2.alloc.packages):
        m2.alloc.state[pid] = "done"
    m2.cov.swept[:] = True
    for rs in m2.robots.values():
        rs.task = None
    m2.on_status(Status(robot="r2", stamp_s=1.0, state="idle", outbox=1))
    m2.tick(10.0)
    assert not m2.done
    m2.tick(10.0 + m2.OUTBOX_WAIT_S + 0.1)
    assert m2.done and any(e.kind == "outbox_given_up" for e in m2.drain().events)


def test_a_package_one_robot_could_not_sweep_goes_to_another_and_is_never_counted_swept(tmp_path):
    """A seeded fault run: r1, boxed into its start corner by a false alarm, failed each package it was given;
    the package went back to it at once, it failed it again, and the package was counted swept ("robot r1
    swept package 38"): the mission ended at 0.78 coverage with r2 idle. A failed package now goes to a robot
    that has not failed it, never to the same one again, and is dropped only when every robot alive has."""
    m = _started(tmp_path)
    r1, r2 = m.robots["r1"], m.robots["r2"]
    pid = m.alloc.held_by("r1")
    m.on_status(Status(robot="r1", stamp_s=1.0, state="done", task_id=r1.task.task_id, task_state="failed"))
    assert m.alloc.state[pid] == "open", "a package nobody swept is not done"
    assert m.alloc.held_by("r1") != pid, "given back to the robot that could not sweep it"
    events = m.drain().events
    assert not any(e.kind == "package_done" for e in events)
    # r1, boxed in for good, fails every package it is given; r2 sweeps its own and, in turn, r1's
    stamp = 2.0
    for _ in range(4 * len(m.alloc.packages)):
        if m.alloc.held_by("r2") == pid:
            break
        stamp += 1.0
        if r1.task is not None and r1.task.kind == "sweep":
            m.on_status(Status(robot="r1", stamp_s=stamp, state="done", task_id=r1.task.task_id,
                               task_state="failed"))
        elif r2.task is not None:
            m.on_status(Status(robot="r2", stamp_s=stamp, state="done", task_id=r2.task.task_id, task_state="done"))
        else:
            m.tick(stamp)
    assert m.alloc.held_by("r2") == pid, "the package r1 could not sweep never went to r2"
    # r2 cannot either: nobody alive can, and it is dropped, not counted swept
    m.on_status(Status(robot="r2", stamp_s=3.0, state="done", task_id=r2.task.task_id, task_state="failed"))
    assert m.alloc.state[pid] == "dropped"
    assert any(e.kind == "package_unreachable" for e in m.drain().events)


def _plan_swept(m: Mission) -> None:
    """Every package of the plan done, every robot without a task."""
    for pid in list(m.alloc.packages):
        m.alloc.state[pid] = "done"
        m.alloc.owner.pop(pid, None)
        m.store.set_package(pid, "done", None)
    for rs in m.robots.values():
        rs.task = None


def test_gap_work_left_when_coverage_reaches_the_target_is_dropped_and_the_mission_ends(tmp_path):
    """Gap rounds are there to bring coverage up to the mission's target. Once it is there, the gap packages
    still open and the gap tasks robots are on are dropped and the robots park: the mission ends. (They used
    to be swept to the last: on trial field-3 one robot swept on from 717 to 940 s with coverage past 0.99.)"""
    m = _started(tmp_path)
    _plan_swept(m)
    m.cov.swept[:] = True
    m.cov.swept[20:40, :] = False  # a band the lanes missed
    m.tick(1.0)
    assert m.gap_rounds == 1 and not m.done
    gap_tasks = {r: rs.task.task_id for r, rs in m.robots.items() if rs.task is not None and rs.task.kind == "sweep"}
    assert gap_tasks, "no gap work was handed out"
    m.cov.swept[20:40, :] = True  # swept (by the gap lanes, say) before the gap packages are all done
    m.tick(2.0)
    assert m.alloc.remaining() == 0
    assert all(rs.task is None or rs.task.kind == "home" for rs in m.robots.values())
    events = [e.kind for e in m.drain().events]
    assert m.done and "gaps_done" in events, events[-5:]
    m.checkpoint()
    m.store.close()
    again = Mission(m.scenario, Store(tmp_path / "m.sqlite"))
    assert again.done and again.alloc.remaining() == 0


def _lanes_of(m: Mission, pids) -> list:
    return [ln for pid in pids for ln in m.alloc.packages[pid].lanes]


def test_a_mine_found_cuts_the_open_packages_lanes_and_a_failed_package_is_cut_before_it_goes_round(tmp_path):
    """Trial field-6: lane ends in a corner beside a mine found there lay inside its keep-out; each robot given
    that package crossed the field, could reach none of its lanes and failed it, and it went to the next (five
    robots in turn, 270 s of the mission). A confirmed mine now cuts the open packages' lanes where the body
    would come within the lanes' clearance of its keep-out, as a discovered obstacle does (a candidate not
    yet confirmed does not: the fleet may reject it); a failed package is cut by every keep-out known
    (candidates too) before it goes to another robot."""
    from shared.geometry import Circle
    from shared.messages import Detection

    m = _started(tmp_path)
    held = {m.alloc.held_by("r1"), m.alloc.held_by("r2")}
    open_before = m.alloc.open_ids()
    assert open_before, "the plan has open packages left"
    ln = max(_lanes_of(m, open_before), key=lambda ln: ln.length_m)
    x, y = (ln.x0 + ln.x1) / 2, ln.y0  # a mine on the middle of the longest open lane
    m.on_detection(Detection(robot="r1", seq=0, stamp_s=1.0, kind="metal", x=x, y=y))
    m.tick(1.0)
    cands = [c for c in m.map.candidates if c.status == "candidate"]
    assert cands, "one hit makes a candidate"
    assert m.alloc.open_ids() == open_before, "a candidate not confirmed cut the lanes"
    cands[0].status = "confirmed"  # as a second look would have it
    m.tick(1.5)
    reach = m.lanes.params.clearance_m
    keep = [Circle(c.x, c.y, m.profile.keepout_radius_m) for c in cands]
    a = m.lanes.params.detector_offset_m
    for lane in _lanes_of(m, m.alloc.open_ids()):
        n = max(2, int(lane.length_m / 0.002) + 1)
        for t in (i / (n - 1) for i in range(n)):
            hx, hy = lane.x0 + t * (lane.x1 - lane.x0), lane.y0 + t * (lane.y1 - lane.y0)
            dx, dy = ((lane.x1 - lane.x0) / lane.length_m, (lane.y1 - lane.y0) / lane.length_m)
            for k in keep:
                assert float(k.distance(hx - a * dx, hy - a * dy)) >= reach - 1e-6, "an open lane runs into a keep-out"
    assert any(e.kind == "package_trimmed" for e in m.drain().events)
    # what was cut is not lost: the rest of the lane is still there, either side of the mine
    assert _lanes_near(m, ln.x0, ln.y0, 0.01) or _lanes_near(m, ln.x1, ln.y1, 0.01)
    # the packages robots hold are theirs to go round (their agents skip and detour): not cut
    assert all(m.alloc.state[p] == "assigned" for p in held)

    # a package failed after a mine was found in it is cut before it goes to another robot
    pid = m.alloc.held_by("r2")
    lanes = m.alloc.packages[pid].lanes
    mid = lanes[0]
    m.on_detection(Detection(robot="r2", seq=0, stamp_s=2.0, kind="metal", x=(mid.x0 + mid.x1) / 2, y=mid.y0))
    m.map.refresh()
    m._trimmed.update(c.mine_id for c in m.map.candidates)  # seen as handled: only the failure path cuts it now
    r2 = m.robots["r2"]
    m.on_status(Status(robot="r2", stamp_s=3.0, state="done", task_id=r2.task.task_id, task_state="failed"))
    assert m.alloc.state[pid] == "dropped", "the failed package went round whole"
    new = m.alloc.replaced_by.get(pid)
    assert new, "what is left of it was lost"
    assert "r2" not in m.alloc.refused.get(new[0], set()), "what is left may be reachable to the robot that failed"


def test_gaps_away_from_the_last_packages_go_to_robots_without_work_while_those_are_swept(tmp_path):
    """Trial field-6: three to four of six robots stood parked for over a minute while the plan's last
    packages were swept, the gap round waiting for the last one. With no package open and a robot without
    work, the gaps away from the packages still held are gap packages now; the ground near a held package
    is left to it; such a round is not one of GAP_ROUNDS; when coverage reaches the target its packages are
    dropped, and the plan's package still held is not."""
    m = _started(tmp_path)
    r1, r2 = m.robots["r1"], m.robots["r2"]
    held = m.alloc.held_by("r1")
    for pid in list(m.alloc.packages):
        if pid != held:
            m.alloc.state[pid] = "done"
            m.alloc.owner.pop(pid, None)
            m.store.set_package(pid, "done", None)
    r2.task = None
    box = package_box(m.alloc.packages[held])
    m.cov.swept[:] = True
    c = m.cov
    yc = c.origin[1] + (np.arange(c.rows) + 0.5) * c.cell_m
    near = (yc >= box[1] - 0.02) & (yc <= box[3] + 0.02)  # r1's own rows: not swept yet
    far_lo = box[3] + m.keep_m + 0.1 if box[3] + m.keep_m + 0.2 < c.origin[1] + c.rows * c.cell_m else None
    if far_lo is None:  # r1's package is at the top: the band far from it lies below
        far = (yc >= box[1] - m.keep_m - 0.2) & (yc <= box[1] - m.keep_m - 0.1)
    else:
        far = (yc >= far_lo) & (yc <= far_lo + 0.1)
    assert far.any() and not (far & near).any()
    m.cov.swept[near, :] = False
    m.cov.swept[far, :] = False
    m.tick(1.0)
    events = [e.kind for e in m.drain().events]
    assert "gaps_early" in events, events[-5:]
    assert m.gap_rounds == 0, "an early round counted as one of GAP_ROUNDS"
    assert r2.task is not None and r2.task.kind == "sweep", "the robot without work got none"
    margin = m.lanes.params.band_m + m.keep_m
    for pid in m._early_ids:
        for ln in m.alloc.packages[pid].lanes:
            for y in (ln.y0, ln.y1):
                assert not (box[1] - margin < y < box[3] + margin), "a gap lane beside the package r1 sweeps"
    assert m.alloc.state[held] == "assigned" and r1.task is not None
    # the far band swept: coverage at the target; the early gap packages go, r1's package stays
    m.cov.swept[far, :] = True
    m.cov.swept[near, :] = True
    m.tick(2.0)
    assert m.alloc.state[held] == "assigned" and r1.task is not None and r1.task.kind == "sweep"
    assert all(m.alloc.state[k] not in ("open", "assigned") for k in m._early_ids)
    assert "gaps_done" in [e.kind for e in m.drain().events]
    m.checkpoint()
    m.store.close()
    again = Mission(m.scenario, Store(tmp_path / "m.sqlite"))
    assert again._early_ids == m._early_ids


def test_with_two_passes_ground_swept_once_is_gap_work_and_the_pass_counts_survive_a_restart(tmp_path):
    """mission.passes = 2: the plan's lanes are half as far apart, and when they are done the ground the
    detectors passed over only once goes out as gap lanes (the coverage reported still counts it swept); a
    coordinator restarted on the same SQLite file keeps the counts, so it does not hand that ground out twice
    or count it done."""
    sc = parse_scenario(tomllib.loads(SCENARIO.replace('kind = "sweep"', 'kind = "sweep"\npasses = 2'))).resolved()
    one = Mission(parse_scenario(tomllib.loads(SCENARIO)).resolved(), Store(tmp_path / "one.sqlite"))
    m = Mission(sc, Store(tmp_path / "m.sqlite"))
    assert m.lanes.params.spacing_m == one.lanes.params.spacing_m / 2
    assert len(m.alloc.packages) >= len(one.alloc.packages)
    for rid in ("r1", "r2"):
        m.on_alive(rid, True)
    m.tick(0.0)
    _plan_swept(m)
    m.cov.swept[:] = True
    m.cov.counts[:] = 2
    m.cov.counts[20:40, :] = 1  # a band one lane's pass missed
    assert m.cov.coverage() == 1.0 and m.cov.done() < 0.99
    m.tick(1.0)
    assert m.gap_rounds == 1 and not m.done
    gap = [ln for pid in m.alloc.packages if m.alloc.state[pid] in ("open", "assigned")
           for ln in m.alloc.packages[pid].lanes]
    c = m.cov
    band = (c.origin[1] + 20 * c.cell_m, c.origin[1] + 40 * c.cell_m)
    assert gap and all(band[0] - 0.03 <= (ln.y0 + ln.y1) / 2 <= band[1] + 0.03 for ln in gap), gap
    assert m.state().coverage == 1.0
    m.checkpoint()
    m.store.close()
    again = Mission(sc, Store(tmp_path / "m.sqlite"))
    assert np.array_equal(again.cov.counts, m.cov.counts)
    assert again.cov.done() == m.cov.done()


def test_gap_packages_side_by_side_go_to_both_robots(tmp_path):
    """A band of ground the lanes missed becomes gap packages next to each other: both robots get one (a gap
    package beside another robot's only costs more), where a plan's package beside another's is not given.
    On trial field-3 two of four robots stood parked for 100 s beside three open gap packages. (Straight lanes:
    the weave's lanes, 14 cm apart, put the band's two gap lanes' pieces at either end of the field.)"""
    m = _started(tmp_path, profile="thesis-robot-straight")
    _plan_swept(m)
    m.cov.swept[:] = True
    m.cov.swept[20:40, :] = False  # a band the lanes missed, the field's whole width
    m.tick(1.0)
    assert m.gap_rounds == 1
    held = {r: m.alloc.held_by(r) for r in m.robots}
    assert all(pid is not None for pid in held.values()), held
    a, b = (package_box(m.alloc.packages[pid]) for pid in held.values())
    assert box_gap(a, b) < m.keep_m  # side by side: the plan's rows would not both have been given
