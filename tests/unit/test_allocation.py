"""Allocation: the batch is optimal (checked by brute force), and no robot idles while work remains."""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from services.coordinator.allocation import (
    Allocator,
    assign_batch,
    balanced_groups,
    box_gap,
    cheapest,
    euclidean_cost,
    package_box,
)
from services.coordinator.lanes import Lane, WorkPackage


def brute_force(cost: np.ndarray) -> float:
    """Minimum total cost over every way to give min(R, P) robots distinct packages."""
    r, p = cost.shape
    best = np.inf
    if r <= p:
        for perm in itertools.permutations(range(p), r):
            best = min(best, sum(cost[i, perm[i]] for i in range(r)))
    else:
        for perm in itertools.permutations(range(r), p):
            best = min(best, sum(cost[perm[k], k] for k in range(p)))
    return best


@settings(max_examples=150, deadline=None)
@given(st.integers(1, 5), st.integers(1, 6), st.integers(0, 2**32 - 1))
def test_batch_is_optimal(n_robots, n_packages, seed):
    cost = np.random.default_rng(seed).uniform(0, 10, (n_robots, n_packages))
    got = assign_batch(cost)
    assert len(got) == min(n_robots, n_packages)
    assert len(set(got.values())) == len(got)  # each package at most once
    total = sum(cost[r, k] for r, k in got.items())
    assert abs(total - brute_force(cost)) < 1e-9


def test_infinite_cost_never_used():
    cost = np.array([[np.inf, 1.0], [np.inf, 2.0]])
    got = assign_batch(cost)
    assert got in ({0: 1}, {1: 1})
    assert cheapest(np.array([np.inf, np.inf])) is None


def package(pid, x, y, length=1.0):
    return WorkPackage(pid, (Lane(x, y, x + length, y),))


def test_default_cost_is_distance_plus_length():
    c = euclidean_cost(np.array([[0.0, 0.0]]), [package(0, 3.0, 4.0, length=2.0)])
    assert abs(c[0, 0] - 7.0) < 1e-12


def test_incremental_no_robot_idles_and_lost_work_returns():
    rng = np.random.default_rng(1)
    alloc = Allocator()
    alloc.add([package(k, *rng.uniform(0, 2, 2)) for k in range(9)])
    robots = {"r1": (0.0, 0.0), "r2": (1.0, 1.0), "r3": (2.0, 2.0)}
    first = alloc.assign_all(robots)
    assert set(first) == set(robots) and len(set(first.values())) == 3
    # r3 disappears: its package is open again, and the others take everything between them
    back = alloc.on_lost("r3")
    assert back == [first["r3"]]
    done: list[int] = []
    holders = {"r1": first["r1"], "r2": first["r2"]}
    while holders:
        robot = min(holders)  # whoever finishes first
        done.append(holders[robot])
        nxt = alloc.on_finished(robot, alloc.packages[holders[robot]].end)
        if nxt is None:
            del holders[robot]
            assert alloc.open_ids() == []  # a robot is left without work only when no open work remains
        else:
            holders[robot] = nxt
    assert sorted(done) == list(range(9))
    assert alloc.remaining() == 0


def test_replace_drops_split_package():
    alloc = Allocator()
    alloc.add([package(0, 0, 0)])
    alloc.replace(0, [package(1, 0, 0, 0.4), package(2, 0.6, 0, 0.4)])
    assert alloc.open_ids() == [1, 2] and alloc.remaining() == 2


def test_balanced_groups_are_consecutive_and_of_about_equal_length():
    pk = [package(k, 0.0, 0.1 * k, length=1.0 + (k % 3)) for k in range(13)]
    groups = balanced_groups(pk, 3)
    assert [k for g in groups for k in g] == list(range(13))  # every package once, in order
    lengths = [sum(pk[k].length_m for k in g) for g in groups]
    assert max(lengths) - min(lengths) <= 3.0  # within one package's length of each other
    assert balanced_groups(pk[:2], 3) == [[0], [1]]  # fewer packages than groups: no empty group


def test_regions_keep_robots_apart_and_the_first_done_takes_the_far_end_of_the_biggest_rest():
    """Rows of work stacked in y, three robots starting bottom left: each sweeps its own region upward (a
    region apart from the next robot all along); the robot that runs out takes the far end of the region with
    the most open work, never the package beside the robot working there."""
    alloc = Allocator()
    alloc.add([package(k, 0.0, 0.1 * k, length=1.0) for k in range(12)])
    starts = {"r1": (0.0, 0.0), "r2": (0.0, 0.2), "r3": (0.0, 0.4)}
    alloc.set_regions(balanced_groups(list(alloc.packages.values()), 3), starts)
    assert alloc.regions == [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11]]
    assert sorted(alloc.region_of_robot.values()) == [0, 1, 2]
    pos = dict(starts)

    def others(robot):
        return [package_box(alloc.packages[k]) for k, r in alloc.owner.items()
                if r != robot and alloc.state[k] == "assigned"]

    def next_for(robot):
        return alloc.give_next(robot, pos[robot], exclude=others(robot), keep_m=0.15)

    got = {r: next_for(r) for r in ("r1", "r2", "r3")}
    assert sorted(got.values()) == [0, 4, 8]  # each its region's first package
    by_region = {alloc.region_of_robot[r]: r for r in got}
    fast, slow = by_region[0], by_region[1]
    def finish(robot):
        alloc.state[alloc.held_by(robot)] = "done"
        pid = next_for(robot)
        if pid is not None:
            pos[robot] = alloc.packages[pid].start
        return pid

    third = by_region[2]
    assert finish(fast) == 1 and finish(slow) == 5  # each on in its own region, in order
    assert finish(fast) == 2 and finish(fast) == 3
    stolen = finish(fast)  # region 0 is done: the far end of the region with the most open work
    assert stolen == 11  # region 2 (9, 10, 11 open) before region 1 (6, 7)
    assert box_gap(package_box(alloc.packages[stolen]), package_box(alloc.packages[alloc.held_by(third)])) >= 0.15
    assert finish(slow) == 6 and finish(third) == 9  # the owners go on toward the stolen end
    assert finish(fast) is None  # 7 and 10 are each beside someone's work: not given yet


def test_a_lost_robots_region_is_worked_from_both_ends():
    alloc = Allocator()
    alloc.add([package(k, 0.0, 0.1 * k, length=1.0) for k in range(12)])
    alloc.set_regions([[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11]],
                      {"r1": (0.0, 0.0), "r2": (0.0, 0.4), "r3": (0.0, 0.8)})
    for k in (0, 1, 2, 3, 8, 9, 10, 11):
        alloc.state[k] = "done"
    alive = {"r1", "r3"}  # r2 is gone: region 1 (4-7) has no robot
    below = alloc.give_next("r1", (0.0, 0.3), alive=alive)
    above = alloc.give_next("r3", (0.0, 1.1), alive=alive, keep_m=0.15,
                            exclude=[package_box(alloc.packages[below])])
    assert (below, above) == (4, 7)  # each the end nearer to it
    # with r2 alive, its far end only: r1 takes 7, not 4 beside r2's start
    alloc2 = Allocator()
    alloc2.add([package(k, 0.0, 0.1 * k, length=1.0) for k in range(12)])
    alloc2.set_regions(alloc.regions, {"r1": (0.0, 0.0), "r2": (0.0, 0.4), "r3": (0.0, 0.8)})
    for k in (0, 1, 2, 3):
        alloc2.state[k] = "done"
    assert alloc2.give_next("r1", (0.0, 0.3), alive={"r1", "r2", "r3"}) == 7


def test_gap_work_beside_someone_elses_is_given_the_plans_rows_are_not():
    """A plan's package beside another robot's is not given (two robots on neighbouring full-width rows meet
    at every lane end); a gap package (`loose`: scattered short lanes, whose bounding box says little about
    where they lie) is, at a cost that still prefers work away from the others. On trial field-3 two of
    four robots stood parked for 100 s beside three open gap packages."""
    alloc = Allocator()
    alloc.add([package(k, 0.0, 0.1 * k, length=1.0) for k in range(3)])
    alloc.state[0] = "assigned"
    alloc.owner[0] = "r1"
    beside = [package_box(alloc.packages[0])]
    kw = dict(avoid=beside, exclude=beside, keep_m=0.15)
    assert alloc.give_next("r2", (0.0, 0.5), **kw) == 2  # the one a keep distance away
    alloc.state[2] = "done"
    del alloc.owner[2]
    assert alloc.give_next("r2", (0.0, 0.5), **kw) is None  # only 1 left, beside r1's rows
    assert alloc.give_next("r2", (0.0, 0.5), loose={1}, **kw) == 1
