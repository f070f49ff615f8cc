"""Only the compiled extensions live here; every other piece of metadata is in pyproject.toml."""

from setuptools import Extension, setup

# no fused multiply-adds: the kernels give the same bits as the numpy code they stand in for (each has a test)
EXACT = ["-O2", "-std=c99", "-ffp-contract=off", "-fno-fast-math", "-Wall", "-Wextra", "-Wno-unused-parameter"]


def exact(name: str, source: str) -> Extension:
    return Extension(name, sources=[source], depends=["shared/cbuf.h"], extra_compile_args=EXACT)


setup(
    ext_modules=[
        Extension(
            "services.robot_agent.planning._astar",
            sources=["services/robot_agent/planning/_astar.c"],
            extra_compile_args=["-O3", "-std=c99", "-Wall", "-Wextra", "-Wno-unused-parameter"],
        ),
        exact("services.sim._drive", "services/sim/_drive.c"),  # services/sim/physics.py
        exact("shared._cells", "shared/_cells.c"),  # the coverage grid, the mine map, the agent's swept record
        exact("services.robot_agent.control._track", "services/robot_agent/control/_track.c"),  # PathTrack
    ]
)
