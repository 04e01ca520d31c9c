"""trajectory_node's parameters: the path keys of `config.DEFAULTS` plus the node's own, as ParamSpecs."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rrr3_model.params import RobotParams
from rrr3_ros.param_spec import ParamSpec, validate_params

from rrr3_trajectory.config import DEFAULTS, DESCRIPTIONS, trajectory_from_config
from rrr3_trajectory.setpoints import TrajectoryGenerator

NODE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("joint_names", ["joint1", "joint2", "joint3"], "actuated joints, in setpoint order", length=3),
    ParamSpec("timing_mode", "lockstep", "lockstep: one setpoint per /clock tick; realtime: wall-clock timer",
              choices=("lockstep", "realtime")),
    ParamSpec("publish_period", 0.001, "setpoint period, s: the realtime timer's period; in lockstep the "
              "look-ahead (must equal the plant's control_period)", min=1e-5, max=1.0),
    ParamSpec("stats_file", "", "write a JSON summary (messages published) here at exit"),
    ParamSpec("min_subscribers", 1, "lockstep: publish no setpoint before joint_setpoint has this many readers "
              "(the controller, and a recorder that must not miss the first ones)", min=0),
    ParamSpec("robot_file", "", "robot YAML file; empty = the paper's robot"),
)
PATH_PARAMS: tuple[ParamSpec, ...] = tuple(
    ParamSpec(k, [float(x) for x in v] if k in ("vertices", "edge_durations") else v, DESCRIPTIONS[k])
    for k, v in DEFAULTS.items()
)
TRAJECTORY_PARAMS = NODE_PARAMS + PATH_PARAMS


def path_config(values: Mapping[str, Any]) -> dict[str, Any]:
    return {s.name: values[s.name] for s in PATH_PARAMS}


def trajectory_setup(values: Mapping[str, Any], robot: RobotParams) -> TrajectoryGenerator:
    """Validate trajectory_node parameters and build the (checked) generator; errors name the key."""
    p = validate_params(TRAJECTORY_PARAMS, values, "trajectory_node")
    return trajectory_from_config(path_config(p), robot)
