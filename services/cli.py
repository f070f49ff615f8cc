"""The `swarm` command line (typer). Each command parses its options and calls a service's `run(...)`."""

from __future__ import annotations

import gc

# A service's start-up makes some 50,000 objects that live as long as its process (numpy, scipy, zenoh, its own
# modules), and the cyclic collector went over them again and again while they were being made: 0.25 of the
# 1.6 s of CPU an agent took to start. It is off until a command has imported what it needs (`_started`).
gc.disable()

import json
import logging
import os
import sys
from pathlib import Path
from typing import Annotated

import typer

from shared.bus import ZenohOptions
from shared.scenario import ScenarioError, load_scenario

app = typer.Typer(no_args_is_help=True, add_completion=False, help="Demining Swarm: sweep a mine field with robots.")
plan_app = typer.Typer(help="Plan paths on a scenario (SPEC section 4).", invoke_without_command=True)
app.add_typer(plan_app, name="plan")

Connect = Annotated[list[str] | None, typer.Option("--connect", "-e", help="Zenoh endpoint to connect to (repeatable)")]
Listen = Annotated[list[str] | None, typer.Option("--listen", "-l", help="Zenoh endpoint to listen on (repeatable)")]
Mode = Annotated[str | None, typer.Option("--mode", "-m", help="Zenoh mode: client, peer or router")]
ZConfig = Annotated[Path | None, typer.Option("--zenoh-config", help="Zenoh JSON5 config file, applied first")]
Cfg = Annotated[list[str] | None, typer.Option("--cfg", help="Zenoh config override KEY:VALUE (JSON5), repeatable")]
Fleet = Annotated[str, typer.Option("--fleet", help="Key prefix of the fleet (two fleets can share a router)")]
ScenarioOpt = Annotated[Path | None, typer.Option("--scenario", "-s", help="Scenario TOML (default: the thesis arena)")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON document on stdout and nothing else there")]


def _zopts(connect, listen, mode, zenoh_config, cfg, fleet) -> ZenohOptions:
    return ZenohOptions(
        connect=tuple(connect or ()), listen=tuple(listen or ()), mode=mode,
        config_file=str(zenoh_config) if zenoh_config else None, cfg=tuple(cfg or ()), fleet=fleet,
    )


def _started(quiet: bool = False) -> None:
    """A command has imported what it needs: logging set up, and the collector on again, with what start-up
    made frozen out of its way (gc.freeze: never collected, never traversed)."""
    gc.freeze()
    gc.enable()
    level = os.environ.get("SWARM_LOG", "WARNING" if quiet else "INFO").upper()
    logging.basicConfig(level=level, stream=sys.stderr, format="%(asctime)s %(name)s %(levelname)s %(message)s")


def _scenario(path: Path | None, robots: int | None = None):
    """The scenario (the embedded default without a path), with `robots` robots when given; errors exit 2."""
    try:
        scn = load_scenario(path)
        return scn.with_robots(robots) if robots else scn
    except ScenarioError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(2) from None


def _fail(msg: str, code: int = 2):
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(code)


@app.command()
def router(connect: Connect = None, listen: Listen = None, mode: Mode = None, zenoh_config: ZConfig = None,
           cfg: Cfg = None, fleet: Fleet = "swarm") -> None:
    """The embedded Zenoh router (router mode, multicast scouting off, tcp/127.0.0.1:7447 by default)."""
    from services.router.service import run

    _started()
    raise typer.Exit(run(_zopts(connect, listen, mode, zenoh_config, cfg, fleet)))


@app.command()
def sim(scenario: ScenarioOpt = None, realtime: Annotated[bool, typer.Option(help="Keep the wall clock")] = False,
        speed: Annotated[float, typer.Option(help="Real-time mode: simulated s per wall s")] = 1.0,
        seed: Annotated[int, typer.Option(help="Seed of the sensors' noise and faults")] = 0,
        robots: Annotated[int | None, typer.Option(help="Use N robots of (or added to) the scenario")] = None,
        hil: Annotated[list[str] | None, typer.Option(help="ROBOT=ELF: run that robot's firmware in simavr "
                                                      "(repeatable; its pty is logged and on FLEET/sim/hil/ID)")] = None,
        connect: Connect = None, listen: Listen = None, mode: Mode = None, zenoh_config: ZConfig = None,
        cfg: Cfg = None, fleet: Fleet = "swarm") -> None:
    """The simulator: world, robot physics and sensors (lockstep by default)."""
    from services.sim.hil_bridge import HilError, parse_hil_option
    from services.sim.service import SimOptions, run

    _started()
    scn = _scenario(scenario, robots)
    try:
        hil_robots = dict(parse_hil_option(h) for h in hil or ())
    except ValueError as e:
        _fail(str(e))
    opts = SimOptions(lockstep=not realtime, speed=speed, seed=seed, hil_robots=hil_robots)
    try:
        code = run(_zopts(connect, listen, mode, zenoh_config, cfg, fleet), scn, opts)
    except HilError as e:
        _fail(str(e))
    raise typer.Exit(code)


@app.command()
def agent(robot: Annotated[str, typer.Option("--robot", "-r", help="Robot id in the scenario")],
          scenario: ScenarioOpt = None,
          robots: Annotated[int | None, typer.Option(help="Use N robots of (or added to) the scenario")] = None,
          state_dir: Annotated[Path | None, typer.Option(help="Where the agent keeps its outbox")] = None,
          link: Annotated[str | None, typer.Option(help="Override the scenario's link: sim, serial:PORT, ...")] = None,
          connect: Connect = None, listen: Listen = None, mode: Mode = None, zenoh_config: ZConfig = None,
          cfg: Cfg = None, fleet: Fleet = "swarm") -> None:
    """One robot's agent: odometry, planning, control, detections."""
    from dataclasses import replace

    from services.robot_agent.service import run

    _started()
    scn = _scenario(scenario, robots)
    try:
        scn.robot(robot)
    except KeyError as e:
        _fail(str(e).strip("'\""))
    if link is not None:
        scn = replace(scn, robots=tuple(replace(r, link=link) if r.id == robot else r for r in scn.robots))
    raise typer.Exit(run(_zopts(connect, listen, mode, zenoh_config, cfg, fleet), scn, robot,
                         **({"state_dir": state_dir} if state_dir else {})))


@app.command()
def coordinator(scenario: ScenarioOpt = None,
                robots: Annotated[int | None, typer.Option(help="Use N robots of (or added to) the scenario")] = None,
                db: Annotated[Path | None, typer.Option(help="SQLite file of the mission's state")] = None,
                connect: Connect = None, listen: Listen = None, mode: Mode = None, zenoh_config: ZConfig = None,
                cfg: Cfg = None, fleet: Fleet = "swarm") -> None:
    """The coordinator: splits the work, fuses the map, tracks coverage and robots."""
    from services.coordinator.service import run

    _started()
    scn = _scenario(scenario, robots)
    raise typer.Exit(run(_zopts(connect, listen, mode, zenoh_config, cfg, fleet), scn,
                         **({"db": db} if db else {})))


@app.command()
def viewer(scenario: ScenarioOpt = None,
           spawn: Annotated[bool, typer.Option("--spawn", help="Open the native Rerun viewer")] = False,
           web: Annotated[bool, typer.Option("--web", help="Serve the Rerun web viewer on localhost")] = False,
           save: Annotated[Path | None, typer.Option("--save", help="Write a .rrd file")] = None,
           rerun_url: Annotated[str | None, typer.Option("--rerun-url", help="A Rerun viewer already running")] = None,
           connect: Connect = None, listen: Listen = None, mode: Mode = None, zenoh_config: ZConfig = None,
           cfg: Cfg = None, fleet: Fleet = "swarm") -> None:
    """The viewer: the sweep live in Rerun (it only listens)."""
    from services.viewer.service import run

    _started()
    chosen = [m for m, on in (("spawn", spawn), ("web", web), (f"save:{save}", save is not None)) if on]
    if len(chosen) > 1:
        _fail("choose one of --spawn, --web, --save")
    vmode = chosen[0] if chosen else ("none" if rerun_url else "spawn")
    scn = _scenario(scenario)
    raise typer.Exit(run(_zopts(connect, listen, mode, zenoh_config, cfg, fleet), scn, mode=vmode,
                         rerun_url=rerun_url))


@app.command()
def up(scenario: ScenarioOpt = None,
       robots: Annotated[int | None, typer.Option(help="Number of robots (default: the scenario's)")] = None,
       viewer: Annotated[str, typer.Option("--viewer", help="spawn | web | save:FILE | none (no display: spawn saves a .rrd in the run dir)")] = "spawn",
       seed: Annotated[int, typer.Option(help="Seed of the simulator's noise")] = 0,
       db: Annotated[Path | None, typer.Option(help="Coordinator's SQLite file (default: a temporary one)")] = None,
       json_out: JsonOpt = False,
       connect: Connect = None, listen: Listen = None, mode: Mode = None, zenoh_config: ZConfig = None,
       cfg: Cfg = None, fleet: Fleet = "swarm") -> None:
    """A whole simulated mission: router, simulator, coordinator, agents and viewer; prints the summary."""
    from services.up import UpOptions, run

    _started(quiet=json_out)
    if not (viewer in ("spawn", "web", "none") or viewer.startswith("save:")):
        _fail(f"--viewer: expected spawn, web, save:FILE or none, got {viewer!r}")
    scn = _scenario(scenario, robots)
    opts = UpOptions(scenario_path=str(scenario) if scenario else None, robots=robots, viewer=viewer, seed=seed,
                     db=str(db) if db else None)
    summary = run(_zopts(connect, listen, mode, zenoh_config, cfg, fleet), scn, opts)
    if json_out:
        sys.stdout.write(json.dumps(summary) + "\n")
    else:
        for k, v in summary.items():
            typer.echo(f"{k:>24}: {v}")
    # 0 when the mission ran to its end (done, or its time limit): `completed` says whether the work was all done
    raise typer.Exit(0 if summary.get("ran_to_end") else 1)


@plan_app.callback()
def plan(ctx: typer.Context, scenario: ScenarioOpt = None,
         planner: Annotated[str, typer.Option(help="astar | potential | visibility")] = "astar",
         start: Annotated[str | None, typer.Option(help="X,Y in metres")] = None,
         goal: Annotated[str | None, typer.Option(help="X,Y in metres")] = None,
         json_out: JsonOpt = False,
         png: Annotated[Path | None, typer.Option(help="Draw the field and the path")] = None) -> None:
    """Plan a path (or one per robot of the scenario when --start/--goal are not given)."""
    if ctx.invoked_subcommand is not None:
        return
    from services.robot_agent.planning.plan_cmd import run_plan

    _started(quiet=True)
    try:
        s = _xy(start, "--start")
        g = _xy(goal, "--goal")
        result = run_plan(str(scenario) if scenario else None, planner, s, g, str(png) if png else None)
    except (ScenarioError, KeyError, ValueError) as e:
        _fail(str(e).strip("'\""))
    _print_plan(result, json_out)


@plan_app.command("compare")
def plan_compare(scenario: ScenarioOpt = None, json_out: JsonOpt = False,
                 png: Annotated[Path | None, typer.Option(help="Draw every planner's path")] = None) -> None:
    """Every planner on every robot of the scenario, side by side (the thesis's comparison)."""
    from services.robot_agent.planning.plan_cmd import run_compare

    _started(quiet=True)
    try:
        result = run_compare(str(scenario) if scenario else None, str(png) if png else None)
    except (ScenarioError, KeyError, ValueError) as e:
        _fail(str(e).strip("'\""))
    _print_plan(result, json_out)


def _xy(text: str | None, name: str) -> tuple[float, float] | None:
    if text is None:
        return None
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"{name}: expected X,Y in metres, got {text!r}") from None
    return (x, y)


def _print_plan(result, json_out: bool) -> None:
    if json_out:
        sys.stdout.write(json.dumps(result) + "\n")
        return
    for r in result if isinstance(result, list) else [result]:
        who = f"{r.get('robot', '')} " if r.get("robot") else ""
        typer.echo(f"{who}{r['planner']:>10}: {r['outcome']:<14} length {r['length_m']:.3f} m  {r['time_ms']:.1f} ms"
                   f"  {len(r['path'])} points")


@app.command()
def status(json_out: JsonOpt = False, timeout: Annotated[float, typer.Option(help="Seconds to wait")] = 3.0,
           connect: Connect = None, listen: Listen = None, mode: Mode = None, zenoh_config: ZConfig = None,
           cfg: Cfg = None, fleet: Fleet = "swarm") -> None:
    """The mission's state from the coordinator: robots, tasks, coverage, candidate mines."""
    from services.coordinator.query import run_status

    _started(quiet=True)
    try:
        doc = run_status(_zopts(connect, listen, mode, zenoh_config, cfg, fleet), timeout_s=timeout)
    except (TimeoutError, RuntimeError) as e:
        _fail(str(e), 1)
    if json_out:
        sys.stdout.write(json.dumps(doc) + "\n")
    else:
        for k, v in doc.items():
            typer.echo(f"{k:>16}: {v}")


@app.command()
def export(geojson: Annotated[Path, typer.Option("--geojson", help="Write the map as GeoJSON")],
           scenario: Annotated[Path | None, typer.Option("--scenario", "-s",
                                                         help="Its [field] geo_origin gives lon/lat")] = None,
           timeout: Annotated[float, typer.Option(help="Seconds to wait")] = 3.0,
           connect: Connect = None, listen: Listen = None, mode: Mode = None, zenoh_config: ZConfig = None,
           cfg: Cfg = None, fleet: Fleet = "swarm") -> None:
    """Export the fused map (mines, obstacles, swept area) as GeoJSON."""
    from services.coordinator.query import run_export

    _started(quiet=True)
    try:
        geo = _scenario(scenario).field.geo_origin if scenario else None
        run_export(_zopts(connect, listen, mode, zenoh_config, cfg, fleet), geojson, timeout_s=timeout,
                   geo_origin=geo)
    except (TimeoutError, RuntimeError) as e:
        _fail(str(e), 1)
    typer.echo(f"wrote {geojson}", err=True)


@app.command()
def bench(name: Annotated[str | None, typer.Argument(help="bus | planners | sim | agent | coordinator | viewer")] = None,
          json_out: JsonOpt = False) -> None:
    """Benchmarks that print ratios against baselines measured in the same run."""
    from bench import BENCHES, run_bench

    _started(quiet=True)
    names = [name] if name else list(BENCHES)
    for n in names:
        if n not in BENCHES:
            _fail(f"unknown bench {n!r}; known: {', '.join(BENCHES)}")
    docs = [run_bench(n) for n in names]
    if json_out:
        sys.stdout.write(json.dumps(docs[0] if name else docs) + "\n")
        return
    for doc in docs:
        typer.echo(f"== bench {doc['bench']}")
        for case in doc["cases"]:
            typer.echo(f"  {case['name']}: {case['metrics']}")
        for t in doc["targets"]:
            mark = "met" if t["met"] else "NOT MET"
            typer.echo(f"  target {t['name']}: {t['value']:.4g} {t['unit']} (target {t['target']}) {mark}")


@app.command()
def certs(out: Annotated[Path, typer.Option("--out", help="Directory for the CA, certificates and configs")],
          robots: Annotated[str, typer.Option(help="Robot ids, comma-separated")] = "r1,r2,r3,r4",
          host: Annotated[list[str] | None, typer.Option("--host", help="Router host name or IP (repeatable)")] = None,
          days: Annotated[int, typer.Option(help="Validity of the certificates")] = 365,
          overwrite: Annotated[bool, typer.Option(help="Replace an existing CA and passwords")] = False) -> None:
    """A development CA, per-role certificates and passwords, and the field router and client configs."""
    from services.certs import run as certs_run

    _started(quiet=True)
    ids = [r.strip() for r in robots.split(",") if r.strip()]
    summary = certs_run(out, robots=ids, hosts=tuple(host or ()), valid_days=days, overwrite=overwrite)
    sys.stdout.write(json.dumps(summary, default=str) + "\n")


def main() -> None:
    app()


if __name__ == "__main__":
    main()
