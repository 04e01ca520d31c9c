"""controller_node's parameters (one schema: ROS names, defaults, ranges, meaning) and their mapping onto
the control core."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from rrr3_ros.param_spec import DEFAULT_PERIOD, ParamGroup, ParamSpec, joint_names_param, param, timing_mode_param

from rrr3_control.controller import ControllerConfig, Mode
from rrr3_control.pid import DERIVATIVE_MODES, PIDGains

GAIN_MAX = 1e4


@dataclass(frozen=True)
class ControllerParams(ParamGroup):
    joint_names: tuple[str, ...] = joint_names_param("command")
    timing_mode: str = timing_mode_param("answer each sample in order with the setpoint of its stamp",
                                         "answer the newest sample with the setpoint in force")
    control_period: float = param(DEFAULT_PERIOD, "control period, s (1 kHz default)", min=1e-5, max=1.0)
    mode: str = param("pid_afc", "control law: PID alone (eq. 24) or PID plus AFC (eq. 24 + 27)",
                      choices=tuple(m.value for m in Mode), read_only=False)
    kp: tuple[float, ...] = param([30.0, 30.0, 30.0], "proportional gain per joint, N m/rad (eq. 24)", length=3,
                                  min=0.0, max=GAIN_MAX, read_only=False)
    ki: tuple[float, ...] = param([0.0, 0.0, 0.0], "integral gain per joint, N m/(rad s) (eq. 24)", length=3,
                                  min=0.0, max=GAIN_MAX, read_only=False)
    kd: tuple[float, ...] = param([5.0, 5.0, 5.0], "derivative gain per joint, N m s/rad (eq. 24)", length=3,
                                  min=0.0, max=GAIN_MAX, read_only=False)
    derivative: str = param("error", "D term on the velocity error or on the measured velocity only",
                            choices=DERIVATIVE_MODES)
    derivative_filter_tau: float = param(0.0, "first-order filter on the D term, s (0 = off)", min=0.0, max=10.0)
    integral_limit: float = param(0.0, "clamp on the integral state, rad s (0 = none)", min=0.0, max=1e6)
    inertia_estimate: tuple[float, ...] = param([0.05, 0.05, 0.05], "AFC estimated inertia IN per joint, kg m^2 "
                                                "(eq. 27)", length=3, min=1e-6, max=100.0, read_only=False)
    afc_filter_tau: float = param(0.0, "first-order filter on the AFC estimate Q*, s (0 = off)", min=0.0, max=10.0)
    torque_limit: float = param(100.0, "saturation of the total command per joint, N m", min=1e-6, max=1e4)
    min_subscribers: int = param(1, "answer no sample before joint_commands has this many readers (the "
                                 "plant, and a recorder that must not miss the first commands)", min=0, max=100)
    stats_file: str = param("", "write a JSON summary (loop timing, messages published) here at exit",
                            path="write")
    stale_timeout: float = param(0.05, "realtime: no sensor sample for this long (wall s) is reported as stale "
                                 "(diagnostics ERROR)", min=1e-4, max=3600.0)


CONTROLLER_PARAMS: tuple[ParamSpec, ...] = ControllerParams.specs()


def controller_config(values: Mapping[str, Any]) -> tuple[ControllerParams, ControllerConfig]:
    """Check controller_node parameters (ParamError naming the parameter) and build the `ControllerConfig`."""
    p = values if isinstance(values, ControllerParams) else ControllerParams.from_values(values, "controller_node")
    return p, config_from_params(p)


def config_from_params(p: Mapping[str, Any]) -> ControllerConfig:
    """The `ControllerConfig` of checked parameters: a ControllerParams, or {name: value} of every parameter
    (the node's values with a run-time change applied)."""
    q = p if isinstance(p, ControllerParams) else ControllerParams.from_checked(p)
    gains = PIDGains(kp=q.kp, ki=q.ki, kd=q.kd, derivative=q.derivative,
                     derivative_filter_tau=q.derivative_filter_tau,
                     integral_limit=q.integral_limit if q.integral_limit > 0 else None)
    return ControllerConfig(gains=gains, inertia_estimate=q.inertia_estimate, afc_filter_tau=q.afc_filter_tau,
                            torque_limit=q.torque_limit, mode=Mode(q.mode), dt=q.control_period)
