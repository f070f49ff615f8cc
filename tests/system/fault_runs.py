"""N seeded fault runs across the netns hosts with the field config, and the figure for the README.

    sudo .venv/bin/python -m tests.system.fault_runs --runs 20 --out deploy/fault-runs
Run k uses simulator seed k and fault k % 7 (FAULTS):
- clean: no fault;
- partition: the base station cut from the field for PARTITION_S mid-sweep (the robot hosts keep their link to
  the simulator host, which stands in for each robot's own serial link: the agents sweep on);
- host-cut: one robot host's link cut for PARTITION_S (its radio and, here, its robot: the robot's watchdog
  stops it, its agent waits for telemetry);
- loss10, loss30: 50 ms delay and 10 % or 30 % loss on the base station's link, the radio every robot talks to
  it over, for the whole mission;
- router-kill: kill -9 of a router (rob1, rob2, sim, base in turn), restarted at once (systemd's Restart=always;
  the simulator host's takes every robot's token from the simulator, which waits for them to come back);
- coordinator-kill: kill -9 of the coordinator, restarted on the same database.
Each run records whether the mission completed and how many detections were seen on the bus, acknowledged,
fused by the coordinator and left in the agents' outboxes. Writes fault-runs.json and fault-runs.png into --out.
tests/system/test_field_mission.py runs these runs in the system suite (`make test`).
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
import uuid
from pathlib import Path

from tests.system.netns_harness import NETNS, FieldMission, Topology, sh

PLACEMENT = {"r1": "rob1", "r2": "rob2"}
# 0.7 x 0.5 m: in the 0.6 x 0.4 m field of the first runs a detected mine's keep-out (0.23 m across for the body
# centre) all but closed the 0.26 m band the centre may use, and half the seeds boxed a robot in for good
# whatever the network did (in-process, no fault: seeds 7 and 8 ended at 0.22 and 0.58 coverage). Straight
# lanes (`thesis-robot-straight`): the runs are about the links and the processes, and 20 of them weaving (the
# default profile) took 715 s of the test against 429 s; in-process, no fault, the weave on this field took
# 163-328 s of mission on seeds 0-5 but 1269 s on seed 3 (six keep-outs, four of them false alarms, boxed r2
# in a pocket over and over), past the runs' 150 s wall-clock deadline
SCENARIO = """
name = "field-sweep"
[field]
width = 0.7
height = 0.5
[[mines]]
x = 0.3
y = 0.25
[[mines]]
x = 0.5
y = 0.2
[[robots]]
id = "r1"
start = [0.08, 0.08, 0.0]
profile = "thesis-robot-straight"
[[robots]]
id = "r2"
start = [0.08, 0.42, 0.0]
profile = "thesis-robot-straight"
[mission]
kind = "sweep"
planner = "astar"
"""

FAULTS = ("clean", "partition", "host-cut", "loss10", "loss30", "router-kill", "coordinator-kill")
LOSS = {"loss10": "10", "loss30": "30"}
ROUTER_ORDER = ("rob1", "rob2", "sim", "base")
PARTITION_S = 10.0
UNDER_WAY_COVERAGE = 0.2
COMPLETE_COVERAGE = 0.95  # a mission that ended short of this did not complete (its target is 0.99)
# wall seconds after the mission's end for the acks of detections made as it ended (a robot driving to park
# when the mission was declared done; a CI run read the acks 0 s after and found one missing, fused meanwhile)
# and for the outboxes to empty (a CI run at 30 % loss read one unacked: the watcher had heard the ack, the
# robot had not yet, its next try up to 5 s away); the wait ends as soon as both are so
ACK_SETTLE_S = 30.0


def one_run(k: int, work: Path, *, mission_s: float, fault: str | None = None, target: str | None = None) -> dict:
    fault = fault or FAULTS[k % len(FAULTS)]
    scenario = work / "scenario.toml"
    scenario.write_text(SCENARIO)
    topo = Topology(f"f{uuid.uuid4().hex[:6]}", work)
    m = FieldMission(topo, str(scenario), PLACEMENT, seed=k)
    t0 = time.monotonic()
    out: dict = {"run": k, "seed": k, "fault": fault, "completed": False}
    try:
        topo.create()
        if fault in LOSS:
            topo.start_router("base")
            sh(NETNS / "impair.sh", topo.prefix, "base", "50", LOSS[fault], str(k))
        m.start()
        assert m.watch is not None
        if fault not in LOSS and fault != "clean":
            m.watch.wait(lambda e: e.get("state", {}).get("coverage", 0.0) > UNDER_WAY_COVERAGE, mission_s)
        cut_at = healed_at = None
        if fault in ("partition", "host-cut"):
            host = target or ("base" if fault == "partition" else ("rob1", "rob2")[k // len(FAULTS) % 2])
            cut_at = topo.cut(host)
            time.sleep(PARTITION_S)  # the partition's length is the fault itself
            healed_at = topo.heal(host)
            out["target"] = host
        elif fault == "router-kill":
            host = target or ROUTER_ORDER[k // len(FAULTS) % len(ROUTER_ORDER)]
            topo.routers[host].kill9()
            topo.start_router(host)
            out["target"] = host
        elif fault == "coordinator-kill":
            coord = m.services["coordinator"]
            coord.kill9()
            m.services["coordinator"] = coord.restart()
        try:
            state = m.wait_done(mission_s)
            out["completed"] = True
            out["coverage"] = state["coverage"]
            out["fused"] = state["detections"]
            out["mission_s"] = round(float(state.get("stamp_s", 0.0)), 1)
        except AssertionError as e:
            out["error"] = str(e)[:500]
        if cut_at is not None and healed_at is not None:
            out.update(partition_policy(m, cut_at, healed_at))
        m.wait_acked(ACK_SETTLE_S)
        if out["completed"]:
            out["fused"] = m.last_state()["detections"]  # with any detection fused since the done state
        seen, acked = m.detections_seen(), m.acks_seen()
        out.update(
            seen=len(seen),
            acked=len(seen & acked),
            unacked=len(seen - acked),
            outbox_pending=sum(m.outbox_pending().values()),
        )
        out["nothing_lost"] = (
            out["completed"]
            and out["unacked"] == 0
            and out["outbox_pending"] == 0
            and out.get("fused") == len(seen)
        )
        if not (out["nothing_lost"] and out.get("coverage", 0.0) >= COMPLETE_COVERAGE):
            out["last_events"] = last_events(m)  # CI shows the assertion, not the logs: what the coordinator said
    finally:
        m.stop()
        topo.close()
    out["wall_s"] = round(time.monotonic() - t0, 1)
    return out


def last_events(m: FieldMission, n: int = 25) -> list[str]:
    """The coordinator's last `n` events (mission time, text), seen by the watcher on the base station."""
    assert m.watch is not None
    with m.watch.cond:
        evs = [e["event"] for e in m.watch.events if "event" in e]
    return [f"{ev.get('stamp_s', 0.0):.0f} {ev['text']}" for ev in evs[-n:]]


def partition_policy(m: FieldMission, cut_at: float, healed_at: float) -> dict:
    """What the coordinator did about a cut (its events, seen by the watcher on the base station): which robots
    it lost, whether it handed work to another robot before a robot's lease expired (`early`: must be empty),
    and the SweptTracks and the robots back on their own tasks after the heal."""
    assert m.watch is not None
    with m.watch.cond:
        coord = [(e["t"], e["event"]) for e in m.watch.events if "event" in e]
    lost: dict[str, float] = {}  # each robot's first loss after the cut (it may be lost again after the heal)
    for t, ev in coord:
        if ev["kind"] == "robot_lost" and cut_at <= t:
            lost.setdefault(ev["robot"], t)
    # a robot back from the cut that goes on with its own task (`Mission._readopt`) is given nobody's work: a CI
    # run of 2026-12-21 had r2 back on its own package before another robot of the cut was declared lost
    early = [ev["text"] for robot, t_lost in lost.items() for t, ev in coord
             if ev["kind"] == "task_assigned" and cut_at <= t < t_lost and ev["robot"] != robot
             and "goes on with task" not in ev["text"]]
    return {
        "lost": sorted(lost),
        "early": early,
        "tracks": sum(1 for t, ev in coord if ev["kind"] == "track" and t >= healed_at),
        "back_on_task": sum(1 for t, ev in coord if "goes on with task" in ev["text"] and t >= healed_at),
        "heard_without_token": sorted({ev["robot"] for t, ev in coord if ev["kind"] == "robot_heard"}),
    }


def summary(runs: list[dict]) -> dict[str, dict]:
    """Per fault kind: runs, completed with nothing lost, and the mean mission and wall times of the completed
    ones, with their ratio to the clean runs' means (the loss runs' "mission time against the clean run")."""
    out: dict[str, dict] = {}
    for kind in FAULTS:
        rs = [r for r in runs if r["fault"] == kind]
        ok = [r for r in rs if r["completed"]]
        out[kind] = {
            "runs": len(rs),
            "clean": sum(r["nothing_lost"] for r in rs),
            "mission_s": round(sum(r.get("mission_s", 0.0) for r in ok) / len(ok), 1) if ok else None,
            "wall_s": round(sum(r["wall_s"] for r in ok) / len(ok), 1) if ok else None,
        }
    base = out.get("clean", {})
    for v in out.values():
        for key in ("mission_s", "wall_s"):
            b = base.get(key)
            v[f"{key}_vs_clean"] = round(v[key] / b, 2) if v.get(key) and b else None
    return out


def figure(runs: list[dict], path: Path) -> None:
    """Per run: detections seen and acknowledged, and whether the mission completed with nothing lost; below,
    each run's mission and wall time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
    xs = [r["run"] for r in runs]
    ax.bar([x - 0.2 for x in xs], [r["seen"] for r in runs], width=0.4, label="detections seen")
    ax.bar([x + 0.2 for x in xs], [r["acked"] for r in runs], width=0.4, label="acknowledged (delivered)")
    for r in runs:
        ax.text(
            r["run"],
            max(r["seen"], r["acked"]) + 0.2,
            "ok" if r["nothing_lost"] else "LOST",
            ha="center",
            fontsize=7,
            color="green" if r["nothing_lost"] else "red",
        )
    done = sum(r["completed"] for r in runs)
    clean = sum(r["nothing_lost"] for r in runs)
    ax.set_title(
        f"{len(runs)} seeded fault runs: {done} missions completed, {clean} with every detection "
        f"delivered exactly once"
    )
    ax.set_ylabel("detections")
    ax.legend(fontsize=8)
    bx.bar([x - 0.2 for x in xs], [r.get("mission_s", 0.0) for r in runs], width=0.4, label="mission time (s)")
    bx.bar([x + 0.2 for x in xs], [r["wall_s"] for r in runs], width=0.4, label="wall time (s)")
    bx.set_ylabel("seconds")
    bx.legend(fontsize=8)
    bx.set_xticks(xs, [f"{r['run']}\n{r['fault']}" for r in runs], fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--out", type=Path, default=Path("deploy/fault-runs"))
    ap.add_argument("--mission-s", type=float, default=240.0, help="deadline of one mission (wall seconds)")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    runs = []
    for k in range(args.runs):
        work = Path(tempfile.mkdtemp(prefix=f"fault-run-{k}-"))
        r = one_run(k, work, mission_s=args.mission_s)
        if r["nothing_lost"] and r.get("coverage", 0.0) >= COMPLETE_COVERAGE:
            shutil.rmtree(work, ignore_errors=True)
        else:
            r["logs"] = str(work)  # kept, to be read
        print(json.dumps(r), flush=True)
        runs.append(r)
        (args.out / "fault-runs.json").write_text(json.dumps(runs, indent=1))
    figure(runs, args.out / "fault-runs.png")
    print(json.dumps(summary(runs), indent=1))
    (args.out / "fault-runs-summary.json").write_text(json.dumps(summary(runs), indent=1))
    return 0 if all(r["nothing_lost"] for r in runs) else 1


if __name__ == "__main__":
    raise SystemExit(main())
