import math

import numpy as np
import pytest
from rrr3_control.pid import PID, LowPass, PIDGains

ZERO = np.zeros(3)


def only(kp=0.0, ki=0.0, kd=0.0, **kwargs):
    return PIDGains(kp=kp, ki=ki, kd=kd, **kwargs)


def test_proportional_step():
    pid = PID(only(kp=30.0), dt=1e-3)
    q_des = np.array([0.1, 0.0, -0.2])
    q = np.array([0.0, 0.05, 0.1])
    u = pid.update(q_des, ZERO, q, ZERO)
    np.testing.assert_allclose(u, [30.0 * 0.1, 30.0 * -0.05, 30.0 * -0.3])


def test_per_joint_gains():
    pid = PID(only(kp=[1.0, 2.0, 3.0]), dt=1e-3)
    u = pid.update(np.ones(3), ZERO, ZERO, ZERO)
    np.testing.assert_allclose(u, [1.0, 2.0, 3.0])


def test_integral_accumulates_by_forward_euler():
    ki, dt, e = 2.0, 0.01, np.array([0.5, -1.0, 0.0])
    pid = PID(only(ki=ki), dt=dt)
    for k in range(5):
        u = pid.update(e, ZERO, ZERO, ZERO)
        # I_k = k dt e: the error of sample k enters the integral at sample k + 1
        np.testing.assert_allclose(u, ki * k * dt * e)
    np.testing.assert_allclose(pid.integral, 4 * dt * e)


def test_derivative_on_error_uses_sensed_velocity():
    pid = PID(only(kd=5.0), dt=1e-3)
    qd_des = np.array([1.0, 0.0, -0.5])
    qd = np.array([0.2, 0.3, -0.5])
    u = pid.update(ZERO, qd_des, ZERO, qd)
    np.testing.assert_allclose(u, [5.0 * 0.8, 5.0 * -0.3, 0.0], atol=1e-15)


def test_derivative_on_measurement_ignores_setpoint_velocity():
    pid = PID(only(kd=5.0, derivative="measurement"), dt=1e-3)
    qd = np.array([0.2, -0.3, 0.0])
    u = pid.update(ZERO, np.array([9.0, 9.0, 9.0]), ZERO, qd)
    np.testing.assert_allclose(u, -5.0 * qd)


def test_derivative_filter_step_response():
    kd, dt, tau = 5.0, 0.01, 0.02
    a = math.exp(-dt / tau)
    pid = PID(only(kd=kd, derivative_filter_tau=tau), dt=dt)
    assert np.all(pid.update(ZERO, ZERO, ZERO, ZERO) == 0.0)  # filter starts at r_0 = 0
    qd = np.array([-1.0, 0.0, 2.0])
    for k in range(1, 6):
        u = pid.update(ZERO, ZERO, ZERO, qd)
        np.testing.assert_allclose(u, -kd * qd * (1.0 - a**k), atol=1e-15)
    pid.reset()  # after a reset the filter starts at its first input: no transient
    np.testing.assert_allclose(pid.update(ZERO, ZERO, ZERO, qd), -kd * qd)


def test_integral_limit_clamps_the_state():
    pid = PID(only(ki=1.0, integral_limit=0.025), dt=0.01)
    e = np.array([1.0, -1.0, 0.5])
    for _ in range(10):
        u = pid.update(e, ZERO, ZERO, ZERO)
    np.testing.assert_allclose(pid.integral, [0.025, -0.025, 0.025])
    np.testing.assert_allclose(u, [0.025, -0.025, 0.025])


def test_conditional_integration_holds_only_the_winding_direction():
    dt = 0.01
    pid = PID(only(ki=1.0), dt=dt)
    e = np.array([1.0, -1.0, 1.0])
    pid.update(e, ZERO, ZERO, ZERO)
    # joint 0 saturated high with e > 0 and joint 1 low with e < 0: integrating would wind up;
    # joint 2 saturated low with e > 0: integrating moves it out of the limit, so it does
    pid.update(e, ZERO, ZERO, ZERO, saturated=np.array([1.0, -1.0, -1.0]))
    np.testing.assert_allclose(pid.integral, [0.0, 0.0, dt])
    # the flag gates the previous error (still e): joint 0 holds, the others integrate
    pid.update(-e, ZERO, ZERO, ZERO, saturated=np.array([1, 0, 0]))
    np.testing.assert_allclose(pid.integral, [0.0, -dt, 2 * dt])
    # now the previous error is -e, negative on joint 0: integrating unwinds, so it proceeds
    pid.update(-e, ZERO, ZERO, ZERO, saturated=np.array([1, 0, 0]))
    np.testing.assert_allclose(pid.integral, [-dt, 0.0, dt], atol=1e-15)


def test_reset_clears_the_state():
    pid = PID(only(ki=1.0), dt=0.01)
    for _ in range(3):
        pid.update(np.ones(3), ZERO, ZERO, ZERO)
    assert np.all(pid.integral > 0)
    pid.reset()
    assert np.all(pid.integral == 0)
    assert np.all(pid.update(np.ones(3), ZERO, ZERO, ZERO) == 0)


def test_any_joint_count():
    pid = PID(only(kp=2.0), dt=1e-3, n=1)
    z = np.zeros(1)
    np.testing.assert_allclose(pid.update(np.array([0.5]), z, z, z), [1.0])


def test_low_pass_is_exact_for_a_held_input():
    lp = LowPass(tau=0.1, dt=0.01)
    lp(np.zeros(1))
    out = [lp(np.ones(1))[0] for _ in range(10)]
    assert out[-1] == pytest.approx(1.0 - math.exp(-1.0))  # one time constant


def test_gains_are_read_only_arrays():
    g = PIDGains(kp=[1.0, 2.0, 3.0], ki=0, kd=5)
    assert g.kp.dtype == float and g.ki.shape == () and float(g.kd) == 5.0
    with pytest.raises(ValueError, match="read-only"):
        g.kp[0] = 9.0
