import dataclasses
import math

import numpy as np
import pytest
from rrr3_control.controller import (
    ControllerConfig,
    JointController,
    JointMeasurement,
    JointSetpoint,
    Mode,
)
from rrr3_control.pid import PID, PIDGains

ZERO = np.zeros(3)


def config(**overrides):
    base = {
        "gains": PIDGains(kp=30.0, ki=0.0, kd=5.0),
        "inertia_estimate": 0.05,
        "afc_filter_tau": 0.0,
        "torque_limit": None,
        "mode": Mode.PID_AFC,
        "dt": 1e-3,
    }
    return ControllerConfig(**{**base, **overrides})


def arrays(*values):
    return (np.array(v, dtype=float) for v in values)


def setpoint(q=ZERO, qd=ZERO):
    return JointSetpoint(*arrays(q, qd, ZERO))


def measurement(q=ZERO, qd=ZERO, tau=ZERO, qdd=ZERO):
    return JointMeasurement(*arrays(q, qd, tau, qdd))


SP = setpoint(q=[0.1, -0.2, 0.3], qd=[0.5, 0.0, -0.1])
MEAS = measurement(q=[0.0, 0.1, 0.2], qd=[0.1, 0.2, 0.3], tau=[1.0, -2.0, 0.5], qdd=[10, 4, -3])


def test_paper_config():
    cfg = ControllerConfig.paper()
    assert cfg.mode is Mode.PID_AFC and cfg.dt == 1e-3 and cfg.torque_limit is None
    assert float(cfg.gains.kp) == 30.0 and float(cfg.gains.ki) == 0.0
    assert float(cfg.gains.kd) == 5.0 and float(cfg.inertia_estimate) == 0.05
    assert ControllerConfig.paper(dt=2e-3, mode="pid").mode is Mode.PID


def test_mode_values_and_string_coercion():
    assert Mode("pid") is Mode.PID and Mode("pid_afc") is Mode.PID_AFC
    assert config(mode="pid").mode is Mode.PID
    with pytest.raises(ValueError, match=r"mode must be one of \['pid', 'pid_afc'\], got 'afc'"):
        config(mode="afc")


def test_pid_mode_is_the_pid_alone():
    out = JointController(config(mode=Mode.PID)).step(SP, MEAS)
    expected = PID(PIDGains(kp=30.0, ki=0.0, kd=5.0), dt=1e-3).update(
        SP.q, SP.qd, MEAS.q, MEAS.qd
    )
    np.testing.assert_array_equal(out.u_pid, expected)
    np.testing.assert_array_equal(out.tau_cmd, expected)
    assert np.all(out.q_star == 0.0) and not np.any(out.saturated)


def test_pid_afc_adds_the_eq_27_estimate():
    out = JointController(config(inertia_estimate=[0.05, 0.1, 0.2])).step(SP, MEAS)
    q_star = MEAS.tau - np.array([0.05, 0.1, 0.2]) * MEAS.qdd
    np.testing.assert_allclose(out.q_star, q_star)
    np.testing.assert_allclose(out.tau_cmd, out.u_pid + q_star)


def test_saturation_of_the_total_command():
    ctrl = JointController(config(gains=PIDGains(kp=10.0, ki=0.0, kd=0.0), torque_limit=2.0))
    # u_pid = [3, -5, 1], Q* = [0.5, 0, -0.6]: totals 3.5, -5, 0.4
    out = ctrl.step(setpoint(q=[0.3, -0.5, 0.1]), measurement(tau=[0.5, 0.0, -0.6]))
    np.testing.assert_allclose(out.u_pid, [3.0, -5.0, 1.0])
    np.testing.assert_allclose(out.tau_cmd, [2.0, -2.0, 0.4])
    np.testing.assert_array_equal(out.saturated, [True, True, False])


@pytest.mark.parametrize("totals", [
    [2.0, -2.0, 1.999], [2.0000001, 0.0, -2.0], [np.nan, 3.0, 0.0], [0.0, np.nan, 5.0], [np.inf, -np.inf, np.nan],
    [-0.0, 1e300, -1e-300],
])
def test_the_limit_gives_np_clip_and_its_direction_on_every_total(totals):
    """Within the limit the controller skips the clip (a check on floats first): the same result as clipping."""
    ctrl = JointController(config(gains=PIDGains(kp=1.0, ki=0.0, kd=0.0), torque_limit=2.0, mode="pid"))
    total = np.array(totals)
    out = ctrl.step(setpoint(q=total), measurement())
    np.testing.assert_array_equal(out.u_pid, total)
    np.testing.assert_array_equal(out.tau_cmd, np.clip(total, -2.0, 2.0))
    np.testing.assert_array_equal(out.saturated, np.abs(total) > 2.0)
    assert not (out.tau_cmd.flags.writeable or out.saturated.flags.writeable)


def test_saturation_holds_the_integral_of_the_saturated_joints():
    dt, ki = 0.01, 100.0
    ctrl = JointController(
        config(gains=PIDGains(kp=0.0, ki=ki, kd=0.0), torque_limit=0.5, mode="pid", dt=dt)
    )
    e = np.array([1.0, -1.0, 0.1])
    sp = setpoint(q=e)
    assert np.all(ctrl.step(sp, measurement()).u_pid == 0.0)  # I_0 = 0
    out = ctrl.step(sp, measurement())
    np.testing.assert_allclose(out.u_pid, ki * dt * e)  # [1, -1, 0.1]: joints 0, 1 saturate
    np.testing.assert_array_equal(out.saturated, [True, True, False])
    out = ctrl.step(sp, measurement())
    np.testing.assert_allclose(out.u_pid, ki * dt * e * [1.0, 1.0, 2.0])
    np.testing.assert_allclose(out.tau_cmd, [0.5, -0.5, 0.2])


def test_switching_into_afc_restarts_its_filter():
    tau_f, dt = 5e-3, 1e-3
    a = math.exp(-dt / tau_f)
    ctrl = JointController(config(afc_filter_tau=tau_f, mode=Mode.PID))
    first, second = measurement(tau=[1.0, 1.0, 1.0]), measurement(tau=[3.0, 3.0, 3.0])
    assert np.all(ctrl.step(SP, first).q_star == 0.0)
    ctrl.set_mode("pid_afc")
    assert ctrl.mode is Mode.PID_AFC
    np.testing.assert_allclose(ctrl.step(SP, first).q_star, 1.0)  # raw eq. 27, no stale state
    ctrl.set_mode(Mode.PID_AFC)  # same mode: nothing is reset
    np.testing.assert_allclose(ctrl.step(SP, second).q_star, a * 1.0 + (1 - a) * 3.0)
    ctrl.set_mode(Mode.PID)
    assert np.all(ctrl.step(SP, second).q_star == 0.0)
    ctrl.set_mode(Mode.PID_AFC)
    np.testing.assert_allclose(ctrl.step(SP, second).q_star, 3.0)
    with pytest.raises(ValueError, match=r"mode must be one of"):
        ctrl.set_mode("pd")


def test_mode_switch_keeps_the_pid_state():
    gains = PIDGains(kp=0.0, ki=1.0, kd=0.0)
    ctrl = JointController(config(gains=gains, mode=Mode.PID, dt=0.1))
    sp = setpoint(q=np.ones(3))
    ctrl.step(sp, measurement())
    ctrl.set_mode(Mode.PID_AFC)
    np.testing.assert_allclose(ctrl.step(sp, measurement()).u_pid, 0.1)


def test_reset_returns_to_the_initial_state():
    ctrl = JointController(config(gains=PIDGains(kp=1.0, ki=5.0, kd=1.0), afc_filter_tau=0.01))
    fresh = JointController(ctrl.config)
    for _ in range(5):
        ctrl.step(SP, MEAS)
    ctrl.reset()
    a, b = ctrl.step(SP, MEAS), fresh.step(SP, MEAS)
    np.testing.assert_array_equal(a.tau_cmd, b.tau_cmd)
    np.testing.assert_array_equal(a.q_star, b.q_star)


def test_outputs_are_read_only_and_frozen():
    out = JointController(config()).step(SP, MEAS)
    for arr in (out.tau_cmd, out.u_pid, out.q_star, out.saturated):
        with pytest.raises(ValueError, match=r"read-only"):
            arr[0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        out.q_star = ZERO
    with pytest.raises(dataclasses.FrozenInstanceError):
        SP.q = ZERO


def test_step_trusts_its_inputs_and_keeps_no_reference_to_them():
    """No copy is taken of the inputs (the caller builds them per period), yet the controller keeps no
    view of them either: changing an input array afterwards does not change the next command."""
    a, b = JointController(config(gains=PIDGains(kp=1.0, ki=10.0, kd=1.0))), JointController(
        config(gains=PIDGains(kp=1.0, ki=10.0, kd=1.0)))
    sp, meas = setpoint(q=[0.1, 0.2, 0.3]), measurement(tau=[1.0, 2.0, 3.0])
    a.step(sp, meas)
    b.step(setpoint(q=[0.1, 0.2, 0.3]), measurement(tau=[1.0, 2.0, 3.0]))
    sp.q[:] = 99.0
    meas.tau[:] = 99.0
    np.testing.assert_array_equal(a.step(SP, MEAS).tau_cmd, b.step(SP, MEAS).tau_cmd)


def test_general_joint_count():
    ctrl = JointController(config(inertia_estimate=[0.05, 0.1]), n=2)
    z = np.zeros(2)
    out = ctrl.step(JointSetpoint(z, z, z), JointMeasurement(z, z, np.ones(2), np.full(2, 2.0)))
    np.testing.assert_allclose(out.q_star, [1.0 - 0.1, 1.0 - 0.2])
