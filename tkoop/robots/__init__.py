"""Robot specs of the paper's five robots, model loading and terrain."""

from __future__ import annotations

from tkoop.errors import TkoopConfigError
from tkoop.robots.catalog import ROBOTS
from tkoop.robots.loading import PHYSICS_DT, RobotModel, build_spec, load_robot
from tkoop.robots.spec import FileSource, MenagerieSource, RobotSpec, StateLayout, UrdfSource
from tkoop.robots.terrain import TERRAINS, RoughTerrainConfig


def get_robot_spec(name: str) -> RobotSpec:
    """The registered spec called ``name`` (one of :data:`ROBOTS`)."""
    try:
        return ROBOTS[name]
    except KeyError:
        raise TkoopConfigError(
            f"unknown robot {name!r}; registered robots are {sorted(ROBOTS)}. "
            f"To add one, build a tkoop.robots.RobotSpec and call register_robot(spec)") from None


def register_robot(spec: RobotSpec, *, overwrite: bool = False) -> RobotSpec:
    """Adds ``spec`` to the registry so that ``LeggedEnv(robot=spec.name)`` finds it."""
    if spec.name in ROBOTS and not overwrite:
        raise TkoopConfigError(f"a robot called {spec.name!r} is already registered; pass "
                               f"overwrite=True to replace it")
    ROBOTS[spec.name] = spec
    return spec


__all__ = [
    "PHYSICS_DT", "ROBOTS", "TERRAINS", "FileSource", "MenagerieSource", "RobotModel", "RobotSpec",
    "RoughTerrainConfig", "StateLayout", "UrdfSource", "build_spec", "get_robot_spec",
    "load_robot", "register_robot",
]
