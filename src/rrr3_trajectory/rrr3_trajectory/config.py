"""Build a `TrajectoryGenerator` from trajectory_node's checked parameters (flat lists, as ROS delivers them).

The values come checked from the one schema (`trajectory_params.TrajectoryParams`); here only what needs
two of them is refused: the number of vertices for the shape, one duration per edge (ParamError naming
the parameter), then the path's own geometry (paths.PathError, reported as a 'vertices' error) and its
reachability and singularity margin (PathRejectedError).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from rrr3_model.params import RobotParams
from rrr3_ros.param_spec import ParamError

from rrr3_trajectory.paths import PathError, Polygon, rectangle, triangle
from rrr3_trajectory.setpoints import TrajectoryGenerator
from rrr3_trajectory.timing import TimingLaw

PATHS: tuple[str, ...] = ("triangle", "rectangle")
_N_VERTICES = {"triangle": 3, "rectangle": 4}


def _path(shape: str, flat: tuple[float, ...], phi: float) -> Polygon:
    n = _N_VERTICES[shape]
    if flat and len(flat) != 2 * n:
        raise ParamError(f"parameter 'trajectory_node.vertices': a {shape} needs {2 * n} numbers (x, y per "
                         f"vertex), got {len(flat)}")
    vertices = np.reshape(flat, (n, 2)) if flat else None
    try:
        return triangle(vertices, phi) if shape == "triangle" else rectangle(vertices=vertices, phi=phi)
    except PathError as exc:
        raise ParamError(f"parameter 'trajectory_node.vertices': {exc}") from None


def trajectory_from_config(p: Mapping[str, Any], robot: RobotParams) -> TrajectoryGenerator:
    """The checked TrajectoryGenerator of checked parameters: a TrajectoryParams, or {name: value} of its
    path keys (path, vertices, phi, timing, speed, edge_durations, repetitions, hold, margin, working_mode).

    Raises ParamError for a wrong number of vertices or durations or a degenerate shape, and
    PathRejectedError when the path is unreachable or too close to a singularity.
    """
    path = _path(p["path"], tuple(p["vertices"]), p["phi"])
    durations = tuple(p["edge_durations"])
    if durations and len(durations) != path.n_edges:
        raise ParamError(f"parameter 'trajectory_node.edge_durations' needs one value per edge ({path.n_edges}), "
                         f"got {len(durations)}")
    timing = TimingLaw(p["timing"], None if durations else p["speed"], durations or None, p["repetitions"],
                       p["hold"])
    return TrajectoryGenerator(robot, path, timing, mode=tuple(p["working_mode"]), margin=p["margin"])
