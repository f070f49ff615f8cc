"""N seeded fault runs across the netns hosts with the field config, and the figure for the README.

    sudo .venv/bin/python -m tests.system.fault_runs --runs 20 --out deploy/fault-runs
Run k uses simulator seed k and fault k % 4: a 10 s partition of a robot host mid-sweep, 50 ms delay with 30 %
loss on both robot links, kill -9 of a router (rob1, rob2, sim, base in turn) or kill -9 and restart of the
coordinator. Each run records whether the mission completed and how many detections were seen on the bus,
acknowledged, fused by the coordinator and left in the agents' outboxes. Writes fault-runs.json and
fault-runs.png into --out. A mission takes about 30 s here, so 20 runs take about 12 minutes: more than the
system suite's budget, which runs one mission per fault kind (tests/system/test_field_mission.py).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
import uuid
from pathlib import Path

from tests.system.netns_harness import NETNS, FieldMission, Topology, sh
from tests.system.test_field_mission import PLACEMENT, SCENARIO

FAULTS = ("partition", "loss30", "router-kill", "coordinator-kill")
ROUTER_ORDER = ("rob1", "rob2", "sim", "base")
PARTITION_S = 10.0
UNDER_WAY_COVERAGE = 0.2


def one_run(k: int, work: Path, *, mission_s: float) -> dict:
    fault = FAULTS[k % len(FAULTS)]
    scenario = work / "scenario.toml"
    scenario.write_text(SCENARIO)
    topo = Topology(f"f{uuid.uuid4().hex[:6]}", work)
    m = FieldMission(topo, str(scenario), PLACEMENT, seed=k)
    t0 = time.monotonic()
    out: dict = {"run": k, "seed": k, "fault": fault, "completed": False}
    try:
        topo.create()
        if fault == "loss30":
            topo.start_router("base")
            for host in ("rob1", "rob2"):
                sh(NETNS / "impair.sh", topo.prefix, host, "50", "30", str(k))
        m.start()
        assert m.watch is not None
        if fault != "loss30":
            m.watch.wait(lambda e: e.get("state", {}).get("coverage", 0.0) > UNDER_WAY_COVERAGE, mission_s)
        if fault == "partition":
            host = ("rob1", "rob2")[k // len(FAULTS) % 2]
            topo.cut(host)
            time.sleep(PARTITION_S)  # the partition's length is the fault itself
            topo.heal(host)
            out["target"] = host
        elif fault == "router-kill":
            host = ROUTER_ORDER[k // len(FAULTS) % len(ROUTER_ORDER)]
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
        except AssertionError as e:
            out["error"] = str(e)[:500]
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
    finally:
        m.stop()
        topo.close()
    out["wall_s"] = round(time.monotonic() - t0, 1)
    return out


def figure(runs: list[dict], path: Path) -> None:
    """Per run: detections seen and acknowledged, and whether the mission completed with nothing lost."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 3.5))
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
    ax.set_xticks(xs, [f"{r['run']}\n{r['fault']}" for r in runs], fontsize=6)
    done = sum(r["completed"] for r in runs)
    clean = sum(r["nothing_lost"] for r in runs)
    ax.set_title(
        f"{len(runs)} seeded fault runs: {done} missions completed, {clean} with every detection "
        f"delivered exactly once"
    )
    ax.set_ylabel("detections")
    ax.legend(fontsize=8)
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
        with tempfile.TemporaryDirectory(prefix=f"fault-run-{k}-") as work:
            r = one_run(k, Path(work), mission_s=args.mission_s)
        print(json.dumps(r), flush=True)
        runs.append(r)
        (args.out / "fault-runs.json").write_text(json.dumps(runs, indent=1))
    figure(runs, args.out / "fault-runs.png")
    return 0 if all(r["nothing_lost"] for r in runs) else 1


if __name__ == "__main__":
    raise SystemExit(main())
