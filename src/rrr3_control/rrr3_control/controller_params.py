"""controller_node's parameters (ROS names, defaults, ranges) and their mapping onto the control core."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rrr3_ros.param_spec import ParamSpec, ParamValue, validate_params

from rrr3_control.controller import ControllerConfig, Mode
from rrr3_control.pid import PIDGains

GAIN_MAX = 1e4

CONTROLLER_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("joint_names", ["joint1", "joint2", "joint3"], "actuated joints, in command order", length=3),
    ParamSpec("timing_mode", "lockstep", "lockstep: one command per sensor sample; realtime: wall-clock timer",
              choices=("lockstep", "realtime")),
    ParamSpec("control_period", 0.001, "control period, s (1 kHz default)", min=1e-5, max=1.0),
    ParamSpec("mode", "pid_afc", "control law: pid or pid_afc (switchable at run time)",
              choices=tuple(m.value for m in Mode), read_only=False),
    ParamSpec("kp", [30.0, 30.0, 30.0], "proportional gain per joint, N m/rad (eq. 24)", length=3,
              min=0.0, max=GAIN_MAX, read_only=False),
    ParamSpec("ki", [0.0, 0.0, 0.0], "integral gain per joint, N m/(rad s) (eq. 24)", length=3,
              min=0.0, max=GAIN_MAX, read_only=False),
    ParamSpec("kd", [5.0, 5.0, 5.0], "derivative gain per joint, N m s/rad (eq. 24)", length=3,
              min=0.0, max=GAIN_MAX, read_only=False),
    ParamSpec("derivative", "error", "D term on the velocity error or on the measured velocity only",
              choices=("error", "measurement")),
    ParamSpec("derivative_filter_tau", 0.0, "first-order filter on the D term, s (0 = off)", min=0.0, max=10.0),
    ParamSpec("integral_limit", 0.0, "clamp on the integral state, rad s (0 = none)", min=0.0),
    ParamSpec("inertia_estimate", [0.05, 0.05, 0.05], "AFC estimated inertia IN per joint, kg m^2 (eq. 27)",
              length=3, min=1e-6, max=100.0, read_only=False),
    ParamSpec("afc_filter_tau", 0.0, "first-order filter on the AFC estimate Q*, s (0 = off)", min=0.0, max=10.0),
    ParamSpec("torque_limit", 100.0, "saturation of the total command per joint, N m", min=1e-6),
    ParamSpec("min_subscribers", 1, "lockstep: answer no sample before joint_commands has this many readers "
              "(the plant, and a recorder that must not miss the first commands)", min=0),
    ParamSpec("stats_file", "", "write a JSON summary (loop timing, messages published) here at exit"),
    ParamSpec("stale_timeout", 0.05, "sensor data older than this (s) stop the commands", min=1e-4),
)


def controller_config(values: Mapping[str, Any]) -> tuple[dict[str, ParamValue], ControllerConfig]:
    """Validate controller_node parameters and build the `ControllerConfig`; errors name the parameter."""
    p = validate_params(CONTROLLER_PARAMS, values, "controller_node")
    return p, config_from_params(p)


def config_from_params(p: Mapping[str, Any]) -> ControllerConfig:
    limit = float(p["integral_limit"])
    gains = PIDGains(
        kp=list(p["kp"]), ki=list(p["ki"]), kd=list(p["kd"]), derivative=str(p["derivative"]),
        derivative_filter_tau=float(p["derivative_filter_tau"]), integral_limit=limit if limit > 0 else None,
    )
    return ControllerConfig(
        gains=gains, inertia_estimate=list(p["inertia_estimate"]), afc_filter_tau=float(p["afc_filter_tau"]),
        torque_limit=float(p["torque_limit"]), mode=Mode(p["mode"]), dt=float(p["control_period"]),
    )
