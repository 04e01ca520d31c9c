"""trajectory_node's parameters (one schema: ROS names, defaults, ranges, meaning), the node's own and the
path's, and their mapping onto the trajectory core."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from rrr3_model.kinematics import DEFAULT_MODE
from rrr3_model.params import RobotParams, RobotParamsError, load_robot
from rrr3_ros.param_spec import (
    DEFAULT_PERIOD,
    ParamError,
    ParamGroup,
    ParamSpec,
    joint_names_param,
    param,
    timing_mode_param,
)

from rrr3_trajectory.config import PATHS, trajectory_from_config
from rrr3_trajectory.setpoints import TrajectoryGenerator
from rrr3_trajectory.timing import DEFAULT_SPEED, TIMING_LAWS

MAX_SPEED = 1.0  # m/s: a sanity bound, 20x the default
MAX_REPETITIONS = 1000
MAX_HOLD = 3600.0  # s
# The path's parameters, handed to trajectory_from_config.
PATH_KEYS = ("path", "vertices", "phi", "timing", "speed", "edge_durations", "repetitions", "hold", "margin",
             "working_mode")


@dataclass(frozen=True)
class TrajectoryParams(ParamGroup):
    joint_names: tuple[str, ...] = joint_names_param("setpoint")
    timing_mode: str = timing_mode_param("path time = the sample's stamp (sim time)",
                                         "path time from the first sample received")
    publish_period: float = param(DEFAULT_PERIOD, "sample period, s: for sample k the setpoint of k+1 is sent, "
                                  "stamped s_k + publish_period (must equal the plant's control_period)",
                                  min=1e-5, max=1.0)
    stats_file: str = param("", "write a JSON summary (messages published) here at exit", path="write")
    min_subscribers: int = param(1, "publish no setpoint before joint_setpoint has this many readers "
                                 "(the controller, and a recorder that must not miss the first ones)", min=0,
                                 max=100)
    robot_file: str = param("", "robot YAML file; empty = the paper's robot", path="read")
    path: str = param("triangle", "shape traced by the platform centre", choices=PATHS)
    vertices: tuple[float, ...] = param([], "flat list [x1, y1, x2, y2, ...] in m: 6 numbers for a triangle, 8 "
                                        "for a rectangle (right angles); empty = the default shape around the "
                                        "base centroid (see README)", min=-10.0, max=10.0)
    phi: float = param(0.0, "constant platform orientation, rad", min=-math.pi, max=math.pi)
    timing: str = param("constant_speed", "timing law along each edge", choices=TIMING_LAWS)
    speed: float = param(DEFAULT_SPEED, "m/s: edge k takes length_k / speed (ignored when edge_durations is set)",
                         min=1e-4, max=MAX_SPEED)
    edge_durations: tuple[float, ...] = param([], "s per edge, one per edge (3 or 4); empty = derived from speed",
                                              min=1e-3, max=MAX_HOLD)
    repetitions: int = param(1, "number of laps", min=1, max=MAX_REPETITIONS)
    hold: float = param(0.0, "s at rest on vertex 1 before the first lap", min=0.0, max=MAX_HOLD)
    margin: float = param(0.1, "least parallel and serial singularity measure allowed along the path", min=0.0,
                          max=0.99)
    working_mode: tuple[int, ...] = param(list(DEFAULT_MODE), "elbow sign per leg (theta_i = alpha_i + s_i psi_i)",
                                          length=3, choices=(-1, 1))


TRAJECTORY_PARAMS: tuple[ParamSpec, ...] = TrajectoryParams.specs()


def path_config(values: Mapping[str, Any]) -> dict[str, Any]:
    """The path's parameters of checked trajectory_node values (what trajectory_from_config takes)."""
    return {k: values[k] for k in PATH_KEYS}


def trajectory_setup(values: Mapping[str, Any], robot: RobotParams | None = None) -> TrajectoryGenerator:
    """Check trajectory_node parameters (a TrajectoryParams, or a mapping of ROS names; ParamError naming the
    parameter) and build the checked generator, for ``robot`` (None: the one of the robot_file parameter)."""
    p = values if isinstance(values, TrajectoryParams) else TrajectoryParams.from_values(values, "trajectory_node")
    if robot is None:
        try:
            robot = load_robot(p.robot_file or None)
        except RobotParamsError as exc:
            raise ParamError(f"parameter 'trajectory_node.robot_file': {exc}") from None
    return trajectory_from_config(p, robot)
