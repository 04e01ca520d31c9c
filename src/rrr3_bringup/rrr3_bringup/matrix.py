"""The paper's scenario matrix: {triangle, rectangle} x {none, constant, harmonic} x {PID, PID+AFC},
each a stack of ROS parameter files from config/paper (plus gravity.yaml for the second set)."""

from __future__ import annotations

import itertools
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

from rrr3_bringup.offline import Scenario

PATHS = ("triangle", "rectangle")
DISTURBANCES = ("none", "constant", "harmonic")
CONTROLLERS = ("pid", "pid_afc")


def config_dir() -> Path:
    """config/paper in rrr3_bringup's installed share directory, found through the ament index (so the
    scenarios resolve from any working directory, as `ros2 launch` finds them)."""
    try:
        share = get_package_share_directory("rrr3_bringup")
    except PackageNotFoundError:
        raise ValueError("rrr3_bringup is not in the ament index (AMENT_PREFIX_PATH): source the workspace "
                         "first (. scripts/env.sh, or source install/setup.bash)") from None
    return Path(share) / "config" / "paper"


def scenario(path: str, disturbance: str, controller: str, gravity: bool = False,
             directory: Path | None = None) -> Scenario:
    """One paper scenario, named '<path>-<disturbance>-<controller>[-gravity]'."""
    for value, allowed, what in ((path, PATHS, "path"), (disturbance, DISTURBANCES, "disturbance"),
                                 (controller, CONTROLLERS, "controller")):
        if value not in allowed:
            raise ValueError(f"unknown {what} '{value}' (one of {', '.join(allowed)})")
    d = directory or config_dir()
    files = [d / "common.yaml", d / f"path_{path}.yaml", d / f"dist_{disturbance}.yaml", d / f"ctrl_{controller}.yaml"]
    if gravity:
        files.append(d / "gravity.yaml")
    name = f"{path}-{disturbance}-{controller}" + ("-gravity" if gravity else "")
    return Scenario(name, tuple(files))


def paper_matrix(gravity: bool = False, directory: Path | None = None) -> list[Scenario]:
    return [scenario(p, d, c, gravity, directory) for p, d, c in itertools.product(PATHS, DISTURBANCES, CONTROLLERS)]


def parse_scenario_name(name: str, directory: Path | None = None) -> Scenario:
    """'triangle-constant-pid_afc[-gravity]' -> Scenario."""
    parts = name.split("-")
    gravity = parts[-1] == "gravity"
    if gravity:
        parts = parts[:-1]
    if len(parts) != 3:
        raise ValueError(f"scenario name '{name}' is not <path>-<disturbance>-<controller>[-gravity]")
    return scenario(*parts, gravity=gravity, directory=directory)
