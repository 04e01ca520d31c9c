"""controller_node's schema: the typed parameters, their mapping onto ControllerConfig, and every refusal of
the control core's inputs, made once at this boundary (the core checks nothing itself)."""

import math

import numpy as np
import pytest
from rrr3_control.controller import ControllerConfig, JointController, Mode
from rrr3_control.controller_params import CONTROLLER_PARAMS, ControllerParams, config_from_params, controller_config
from rrr3_ros.param_spec import ParamError


def test_defaults_are_the_node_defaults_and_map_onto_the_core():
    p, cfg = controller_config({})
    assert isinstance(p, ControllerParams) and p.kp == (30.0, 30.0, 30.0) and p["mode"] == "pid_afc"
    assert cfg.mode is Mode.PID_AFC and cfg.dt == 0.001 and cfg.torque_limit == 100.0
    np.testing.assert_array_equal(cfg.gains.kp, [30.0, 30.0, 30.0])
    assert cfg.gains.integral_limit is None  # 0 = none
    assert [s.name for s in CONTROLLER_PARAMS] == list(p)


def test_values_map_onto_the_config():
    p, cfg = controller_config({"kp": [30, 31, 32], "integral_limit": 0.5, "mode": "pid",
                                "derivative": "measurement", "inertia_estimate": [0.05, 0.06, 0.07],
                                "afc_filter_tau": 0.01, "control_period": 0.002})
    assert p.kp == (30.0, 31.0, 32.0) and all(type(v) is float for v in p.kp)  # integers become doubles
    assert cfg.gains.integral_limit == 0.5 and cfg.gains.derivative == "measurement" and cfg.mode is Mode.PID
    np.testing.assert_array_equal(cfg.inertia_estimate, [0.05, 0.06, 0.07])
    assert cfg.afc_filter_tau == 0.01 and cfg.dt == 0.002


def test_a_run_time_change_builds_the_same_config_as_the_typed_parameters():
    p, cfg = controller_config({"kd": [4.0, 5.0, 6.0]})
    again = config_from_params({**p, "mode": "pid"})
    np.testing.assert_array_equal(again.gains.kd, cfg.gains.kd)
    assert again.mode is Mode.PID and JointController(again).mode is Mode.PID


def test_paper_config_equals_the_schema_defaults_without_the_limit():
    _, cfg = controller_config({})
    paper = ControllerConfig.paper()
    for name in ("kp", "ki", "kd"):
        np.testing.assert_array_equal(np.broadcast_to(getattr(paper.gains, name), (3,)), getattr(cfg.gains, name))
    np.testing.assert_array_equal(np.broadcast_to(paper.inertia_estimate, (3,)), cfg.inertia_estimate)


# The refusals PIDGains, ControllerConfig, PID, AFC and JointController made themselves before: the same
# bad inputs, now refused here, once, naming the parameter.
BAD = [
    ({"kp": [-1.0, 30.0, 30.0]}, r"'controller_node.kp\[0\]' = -1.0 is below its minimum 0.0"),
    ({"ki": [0.0, math.nan, 0.0]}, r"'controller_node.ki\[1\]' must be finite"),
    ({"kd": [1.0, [2.0], 1.0]}, r"'controller_node.kd\[1\]' must be a number"),
    ({"kd": []}, r"'controller_node.kd' must have 3 elements, got 0"),
    ({"kp": [1.0, 2.0]}, r"'controller_node.kp' must have 3 elements, got 2"),
    ({"kp": 30.0}, r"'controller_node.kp' must be a list"),
    ({"derivative": "velocity"}, r"'controller_node.derivative' must be one of \['error', 'measurement'\]"),
    ({"derivative_filter_tau": -0.1}, r"'controller_node.derivative_filter_tau' = -0.1 is below its minimum"),
    ({"integral_limit": -1.0}, r"'controller_node.integral_limit' = -1.0 is below its minimum"),
    ({"integral_limit": True}, r"'controller_node.integral_limit' must be a number, got True"),
    ({"inertia_estimate": [0.0, 0.05, 0.05]}, r"'controller_node.inertia_estimate\[0\]' = 0.0 is below its minimum"),
    ({"inertia_estimate": [-0.05, 0.05, 0.05]}, r"inertia_estimate\[0\]' = -0.05 is below its minimum"),
    ({"inertia_estimate": [math.inf, 0.05, 0.05]}, r"'controller_node.inertia_estimate\[0\]' must be finite"),
    ({"inertia_estimate": [0.05, 0.05]}, r"'controller_node.inertia_estimate' must have 3 elements"),
    ({"afc_filter_tau": -1e-3}, r"'controller_node.afc_filter_tau' = -0.001 is below its minimum"),
    ({"torque_limit": 0.0}, r"'controller_node.torque_limit' = 0.0 is below its minimum"),
    ({"torque_limit": math.inf}, r"'controller_node.torque_limit' must be finite"),
    ({"control_period": 0.0}, r"'controller_node.control_period' = 0.0 is below its minimum"),
    ({"control_period": -1e-3}, r"'controller_node.control_period' = -0.001 is below its minimum"),
    ({"control_period": "1e-3"}, r"'controller_node.control_period' must be a number, got '1e-3'"),
    ({"mode": "afc"}, r"'controller_node.mode' must be one of \['pid', 'pid_afc'\], got 'afc'"),
    ({"gains": {"kp": 30.0}}, r"unknown parameter 'controller_node.gains'"),
    ({"min_subscribers": 4e12}, r"'controller_node.min_subscribers' must be an integer, got 4000000000000.0"),
    ({"min_subscribers": 4_000_000_000_000}, r"'controller_node.min_subscribers' = 4000000000000 is above its max"),
    ({"joint_names": ["a", "b", "a"]}, r"'controller_node.joint_names' lists 'a' twice"),
    ({"joint_names": ["a", "", "c"]}, r"'controller_node.joint_names\[1\]' must not be empty"),
    ({"stats_file": "/no/such/folder/s.json"}, r"'controller_node.stats_file': folder '/no/such/folder' does not"),
]


@pytest.mark.parametrize(("values", "match"), BAD)
def test_bad_values_are_refused_naming_the_parameter(values, match):
    with pytest.raises(ParamError, match=match):
        controller_config(values)
