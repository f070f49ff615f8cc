"""Only the compiled extension lives here; every other piece of metadata is in pyproject.toml."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "services.robot_agent.planning._astar",
            sources=["services/robot_agent/planning/_astar.c"],
            extra_compile_args=["-O3", "-std=c99", "-Wall", "-Wextra", "-Wno-unused-parameter"],
        )
    ]
)
