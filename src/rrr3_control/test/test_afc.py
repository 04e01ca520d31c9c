import math

import numpy as np
from rrr3_control.afc import AFC


def test_estimate_is_eq_27():
    afc = AFC(inertia_estimate=[0.05, 0.1, 0.2], dt=1e-3)
    tau = np.array([1.0, -2.0, 0.5])
    qdd = np.array([10.0, 4.0, -3.0])
    np.testing.assert_allclose(afc.estimate(tau, qdd), tau - np.array([0.05, 0.1, 0.2]) * qdd)


def test_exact_inertia_recovers_minus_the_disturbance():
    inertia = 0.05
    tau = np.array([1.5, -0.3, 0.0])
    d = np.array([5.0, -2.0, 0.7])
    qdd = (tau + d) / inertia  # eq. 26, the accelerometer's reading
    np.testing.assert_allclose(AFC(inertia, dt=1e-3).estimate(tau, qdd), -d)


def test_filter_is_first_order_and_starts_at_the_first_estimate():
    dt, tau_f, inertia = 1e-3, 4e-3, 0.05
    a = math.exp(-dt / tau_f)
    afc = AFC(inertia, dt=dt, filter_tau=tau_f)
    x0 = np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(afc.estimate(x0, np.zeros(3)), x0)
    qdd = np.array([2.0, -4.0, 0.0])
    x1 = -inertia * qdd
    for k in range(1, 8):
        y = afc.estimate(np.zeros(3), qdd)
        np.testing.assert_allclose(y, x1 + (x0 - x1) * a**k)
    afc.reset()
    np.testing.assert_allclose(afc.estimate(x0, np.zeros(3)), x0)


def test_properties():
    afc = AFC(0.05, dt=1e-3, filter_tau=0.01, n=2)
    np.testing.assert_array_equal(afc.inertia_estimate, [0.05, 0.05])
    assert afc.filter_tau == 0.01 and afc.n == 2
