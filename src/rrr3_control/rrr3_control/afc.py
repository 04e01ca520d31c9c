"""Active Force Control disturbance estimate (paper eq. 25-27).

Newton for a joint under a disturbance (eq. 26):  tau + tau_d = I qdd.
The AFC estimate (eq. 27) uses only what the sensors give:

    Q*_k = tau_m,k - IN qdd_m,k

tau_m is the actuator torque a force/current sensor reads (it does not contain tau_d) and
qdd_m the accelerometer reading. With IN = I, Q* = tau - (tau + tau_d) = -tau_d: ADDING Q* to
the command cancels the disturbance. Optionally Q* passes through the first-order low-pass of
pid.LowPass (y_k = a y_{k-1} + (1 - a) x_k, a = exp(-dt / filter_tau)). The stability
condition on IN with the one-sample sensor delay is derived in the package README.

Input contract (checked once, by controller_params and the node's message parsing): IN > 0 kg m^2,
a number or one per joint; dt > 0 s; filter_tau >= 0 s; the measurements float arrays of shape (n,).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from rrr3_control.pid import FloatArray, LowPass


class AFC:
    """Per-joint AFC estimator Q* = tau_m - IN qdd_m (eq. 27), optionally low-passed."""

    def __init__(
        self, inertia_estimate: ArrayLike, dt: float, filter_tau: float = 0.0, n: int = 3
    ) -> None:
        self._n = n
        self._dt = dt
        self._filter_tau = filter_tau
        self._inertia = np.broadcast_to(np.asarray(inertia_estimate, dtype=float), (n,)).astype(float)
        self._filter = LowPass(filter_tau, dt)

    @property
    def inertia_estimate(self) -> FloatArray:
        """IN per joint, kg m^2 (a copy)."""
        return self._inertia.copy()

    @property
    def filter_tau(self) -> float:
        return self._filter_tau

    @property
    def n(self) -> int:
        return self._n

    def reset(self) -> None:
        """Forget the filter state; the next estimate starts the filter at its raw value."""
        self._filter.reset()

    def estimate(self, tau_measured: FloatArray, qdd_measured: FloatArray) -> FloatArray:
        """Q*_k (Nm) from the sensed actuator torque (Nm) and sensed acceleration (rad/s^2)."""
        return self._filter(tau_measured - self._inertia * qdd_measured)  # eq. 27
