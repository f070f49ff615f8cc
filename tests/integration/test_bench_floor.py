"""The lockstep bench's bus floor (bench/lockstep_floor.py) as it runs in `swarm bench sim`: its own router, the
product's simulator and coordinator, stand-in agents, every one a process; each tick answered by every robot."""

from __future__ import annotations

from bench.lockstep_floor import bus_floor
from bench.sim import _CpuSampler, lockstep_scenario_text
from shared.scenario import load_scenario


def test_bus_floor_runs_its_ticks_with_every_command_on_time(tmp_path):
    path = tmp_path / "floor.toml"
    path.write_text(lockstep_scenario_text(3))
    scn = load_scenario(path).resolved()
    with _CpuSampler() as cpu:
        res = bus_floor(path, scn, ticks=300, fleet="testfloor", timeout_s=120.0, cpu=cpu)
    assert res["ticks"] == 300
    # a stand-in that missed a tick would leave the simulator waiting out its 2 s deadline: counted late
    assert res["late_commands"] == 0, res
    assert 0.0 < res["wall_s"] < 300 * 2.0, res
    assert res["real_time_factor"] > 0.0
    # every role of the floor ran as a process of its own and spent CPU in the window measured
    assert {"agent", "sim", "coordinator", "router"} <= set(res["cpu_ms_per_tick"]), res
    assert all(v > 0.0 for k, v in res["cpu_ms_per_tick"].items() if k != "other"), res
