"""Only the compiled extensions live here; every other piece of metadata is in pyproject.toml."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "services.robot_agent.planning._astar",
            sources=["services/robot_agent/planning/_astar.c"],
            extra_compile_args=["-O3", "-std=c99", "-Wall", "-Wextra", "-Wno-unused-parameter"],
        ),
        # no fused multiply-adds: the same bits as the numpy code it stands in for (services/sim/physics.py)
        Extension(
            "services.sim._drive",
            sources=["services/sim/_drive.c"],
            extra_compile_args=["-O2", "-std=c99", "-ffp-contract=off", "-fno-fast-math", "-Wall", "-Wextra",
                                "-Wno-unused-parameter"],
        ),
        # the same: the numpy code of the coverage grid, the mine map and the agent's swept record (shared/_cells.c)
        Extension(
            "shared._cells",
            sources=["shared/_cells.c"],
            extra_compile_args=["-O2", "-std=c99", "-ffp-contract=off", "-fno-fast-math", "-Wall", "-Wextra",
                                "-Wno-unused-parameter"],
        ),
        Extension(
            "services.robot_agent.control._track",
            sources=["services/robot_agent/control/_track.c"],
            extra_compile_args=["-O2", "-std=c99", "-ffp-contract=off", "-fno-fast-math", "-Wall", "-Wextra",
                                "-Wno-unused-parameter"],
        ),
    ]
)
