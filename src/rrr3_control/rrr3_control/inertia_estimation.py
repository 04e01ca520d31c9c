"""Estimated IN for AFC: beyond the paper, which names "intelligent" estimation of IN as future work.

The paper's AFC uses a crude constant IN (eq. 27: Q* = tau_m - IN qdd_m). Two estimators replace it here:

- `ModelInertia` (model-based): IN from the robot's own mass matrix M(q) at the measured joint angles,
  either its diagonal (IN_i = M_ii) or the full matrix (Q* = tau_m - M(q) qdd_m, which also cancels the
  coupling of eq. 23: the PID then sees M qdd = u). The caller supplies q -> M(q) (rrr3_model), so this
  module stays free of the robot model.
- `RLSInertia` (model-free, online): recursive least squares on the sensor data the AFC already reads.
  From M qdd = tau + tau_d - h (eq. 23) at two successive samples, with tau_d and h changing slowly,
      Delta tau_m,k = M Delta qdd_m,k   (Delta x_k = x_k - x_{k-1}),
  so the full matrix M-hat is regressed on Delta qdd with exponential forgetting (factor `forgetting`),
  starting at the paper's IN. Noise on qdd_m enters the regressor (errors in variables): the estimate is
  biased low as the accelerometer gets noisier, which a study shows (rrr3_bringup/config/studies).

`EstimatedInertiaController` is the paper's cascade (JointController) with its AFC estimate taken from one
of these; everything else (PID, filter on Q*, saturation) is JointController's.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from rrr3_control.controller import ControllerConfig, ControlOutput, JointController, JointMeasurement, JointSetpoint
from rrr3_control.pid import FloatArray, LowPass


class ModelInertia:
    """IN_k from M(q_m,k): `full` gives the matrix, else its diagonal."""

    def __init__(self, mass_matrix: Callable[[FloatArray], FloatArray], full: bool) -> None:
        self._mass_matrix = mass_matrix
        self.full = full

    def update(self, q: FloatArray, tau_m: FloatArray, qdd_m: FloatArray) -> FloatArray:
        del tau_m, qdd_m  # the model needs only where the robot is
        m = self._mass_matrix(q)
        return m if self.full else np.diag(m).copy()


class RLSInertia:
    """Model-free M-hat by recursive least squares of Delta tau_m = M-hat Delta qdd_m (module docstring).

    initial: the starting IN (kg m^2, the paper's 0.05) as M-hat = initial * 1; p0: the initial covariance;
    forgetting: lambda in (0, 1], memory of about 1 / (1 - lambda) samples; bounds: the eigenvalues of the
    symmetrised M-hat are kept in [low, high] kg m^2 (a physical inertia, never negative).
    """

    def __init__(self, initial: float = 0.05, p0: float = 100.0, forgetting: float = 0.999,
                 bounds: tuple[float, float] = (1e-3, 1.0), full: bool = True) -> None:
        self.estimate = initial * np.eye(3)
        self._p = p0 * np.eye(3)
        self._p_max = 10.0 * p0  # no forgetting beyond this: a quiet signal must not blow P up
        self._lam = forgetting
        self._bounds = bounds
        self.full = full
        self._last: tuple[FloatArray, FloatArray] | None = None

    def update(self, q: FloatArray, tau_m: FloatArray, qdd_m: FloatArray) -> FloatArray:
        del q  # model-free
        if self._last is not None:
            phi = qdd_m - self._last[1]
            y = tau_m - self._last[0]
            p_phi = self._p @ phi
            gain = p_phi / (self._lam + phi @ p_phi)
            self.estimate = self.estimate + np.outer(y - self.estimate @ phi, gain)
            lam = self._lam if np.trace(self._p) < self._p_max else 1.0
            self._p = (self._p - np.outer(gain, p_phi)) / lam
            w, v = np.linalg.eigh(0.5 * (self.estimate + self.estimate.T))
            self.estimate = (v * np.clip(w, *self._bounds)) @ v.T
        self._last = (tau_m.copy(), qdd_m.copy())
        return self.estimate.copy() if self.full else np.diag(self.estimate).copy()


Estimator = ModelInertia | RLSInertia


class _EstimatedAFC:
    """AFC's estimate (eq. 27) with IN from an estimator: Q* = tau_m - IN_k qdd_m, IN_k a vector or a matrix."""

    def __init__(self, estimator: Estimator, config: ControllerConfig) -> None:
        self._estimator = estimator
        self._filter = LowPass(config.afc_filter_tau, config.dt)
        self._q: FloatArray = np.zeros(3)
        self.history: list[FloatArray] = []  # IN_k per sample (the estimator's convergence)

    def observe(self, q: FloatArray) -> None:
        self._q = q

    def reset(self) -> None:
        self._filter.reset()

    def estimate(self, tau_measured: FloatArray, qdd_measured: FloatArray) -> FloatArray:
        inertia = self._estimator.update(self._q, tau_measured, qdd_measured)
        self.history.append(inertia)
        applied = inertia @ qdd_measured if inertia.ndim == 2 else inertia * qdd_measured
        return self._filter(tau_measured - applied)


class EstimatedInertiaController(JointController):
    """JointController whose AFC takes IN from `estimator` at every sample (config.mode must be pid_afc)."""

    def __init__(self, config: ControllerConfig, estimator: Estimator) -> None:
        super().__init__(config)
        self.afc = _EstimatedAFC(estimator, config)
        self._afc = self.afc  # JointController.step calls self._afc.estimate(tau, qdd): the one hook used

    def step(self, setpoint: JointSetpoint, measurement: JointMeasurement) -> ControlOutput:
        self.afc.observe(measurement.q)
        return super().step(setpoint, measurement)

    @property
    def inertia_history(self) -> np.ndarray:
        """IN_k of every sample so far: (k, 3) for a diagonal law, (k, 3, 3) for a full one."""
        return np.array(self.afc.history)
