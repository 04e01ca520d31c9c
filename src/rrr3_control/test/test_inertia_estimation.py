"""Estimated IN: the model-based and the model-free (RLS) laws, and the controller that uses them."""

from __future__ import annotations

import numpy as np
from rrr3_control.controller import ControllerConfig, JointController, JointMeasurement, JointSetpoint
from rrr3_control.inertia_estimation import EstimatedInertiaController, ModelInertia, RLSInertia

M = np.array([[0.30, 0.05, -0.02], [0.05, 0.25, 0.03], [-0.02, 0.03, 0.20]])


def _data(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Accelerometer readings and the torques that produce them through M, with a constant disturbance."""
    qdd = np.cumsum(rng.normal(0.0, 0.5, (n, 3)), axis=0)
    return qdd @ M.T - 2.0, qdd  # tau_m = M qdd - tau_d


def test_rls_recovers_the_full_mass_matrix_from_clean_data():
    rls = RLSInertia(initial=0.05)
    tau, qdd = _data(2000, np.random.default_rng(1))
    for k in range(2000):
        est = rls.update(np.zeros(3), tau[k], qdd[k])
    np.testing.assert_allclose(est, M, atol=1e-5)  # what remains of the prior (initial, p0)
    assert np.allclose(RLSInertia(initial=0.05, full=False).update(np.zeros(3), tau[0], qdd[0]), 0.05)


def test_rls_is_biased_low_by_accelerometer_noise():
    """Errors in variables: noise on the regressor attenuates the estimate (the robustness the studies show)."""
    rng = np.random.default_rng(2)
    tau, qdd = _data(3000, rng)
    clean, noisy = RLSInertia(), RLSInertia()
    noise = rng.normal(0.0, 1.0, qdd.shape)
    for k in range(3000):
        a = clean.update(np.zeros(3), tau[k], qdd[k])
        b = noisy.update(np.zeros(3), tau[k], qdd[k] + noise[k])
    assert np.all(np.diag(b) < np.diag(a) - 0.01)
    assert np.all(np.linalg.eigvalsh(b) >= 1e-3 - 1e-12)  # kept a physical inertia


def test_model_law_with_a_constant_diagonal_is_the_papers_controller():
    cfg = ControllerConfig.paper()
    paper = JointController(cfg)
    model = EstimatedInertiaController(cfg, ModelInertia(lambda q: 0.05 * np.eye(3), full=False))
    rng = np.random.default_rng(3)
    for _ in range(20):
        sp = JointSetpoint(*rng.normal(size=(3, 3)))
        meas = JointMeasurement(*rng.normal(size=(4, 3)))
        np.testing.assert_array_equal(paper.step(sp, meas).tau_cmd, model.step(sp, meas).tau_cmd)
    assert model.inertia_history.shape == (20, 3)


def test_full_model_law_cancels_the_coupling():
    """Q* = tau_m - M qdd_m: with the true M and tau_m = M qdd - tau_d, Q* is -tau_d exactly."""
    cfg = ControllerConfig.paper()
    ctrl = EstimatedInertiaController(cfg, ModelInertia(lambda q: M, full=True))
    qdd = np.array([0.3, -0.2, 0.5])
    d = np.array([1.0, -2.0, 0.5])
    out = ctrl.step(JointSetpoint(np.zeros(3), np.zeros(3), np.zeros(3)),
                    JointMeasurement(np.zeros(3), np.zeros(3), M @ qdd - d, qdd))
    np.testing.assert_allclose(out.q_star, -d, atol=1e-15)
    assert ctrl.inertia_history.shape == (1, 3, 3)
