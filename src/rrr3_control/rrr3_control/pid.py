"""Discrete per-joint PID controller (paper eq. 24), plus the small helpers afc.py shares.

Paper eq. 24:  u_i = Kp e_i + Ki ∫ e_i dt + Kd de_i/dt,  paper gains Kp = 30, Ki = 0, Kd = 5.

Discrete recurrences, evaluated once per control period dt at sample k (vectors over joints):

    e_k  = q*_k - q_k                                        position error
    I_0  = 0,
    I_k  = clip(I_{k-1} + dt * e_{k-1} * w_k, -L, L)         forward Euler, anti-windup
    w_k  = 0 on a joint where s_{k-1} * e_{k-1} > 0, else 1  conditional integration
    r_k  = Kd (qd*_k - qd_k)    (derivative="error")         D term from the sensed velocity,
    r_k  = -Kd qd_k             (derivative="measurement")   never a difference of noisy q
    D_k  = a D_{k-1} + (1 - a) r_k,  D_0 = r_0,  a = exp(-dt / tau_D)   (a = 0: D_k = r_k)
    u_k  = Kp e_k + Ki I_k + D_k

s_{k-1} is the saturation direction of the previous total command (+1 at the upper limit,
-1 at the lower, 0 free): with Ki >= 0, integrating an error of the same sign would only push
the command further into the limit, so that joint holds its integral. L is
``integral_limit`` (rad s); without it the clip is skipped.

Input contract, checked once where the values enter (controller_params for the gains, the node's
message parsing for the signals) and trusted here: gains finite and >= 0, a number or one per joint;
dt > 0 s; tau_D >= 0 s; L > 0 or None; every signal a float array of shape (n,).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

DERIVATIVE_MODES = ("error", "measurement")


def read_only_array(value: ArrayLike) -> FloatArray:
    """A fresh read-only float array (0-d for one value shared by all joints, 1-d per joint)."""
    arr = np.array(value, dtype=float)
    arr.setflags(write=False)
    return arr


class LowPass:
    """First-order low-pass  tau y' = x - y, sampled every dt (tau >= 0 s, dt > 0 s).

        y_k = a y_{k-1} + (1 - a) x_k,   a = exp(-dt / tau)   (tau = 0: a = 0, y_k = x_k)

    This is the exact solution over one period for the input held at its newest sample x_k,
    so the filter adds its lag but no extra sample of delay. The state starts at the first
    input after construction or reset: a reset adds no start-up transient.
    """

    def __init__(self, tau: float, dt: float) -> None:
        self.a = math.exp(-dt / tau) if tau > 0.0 else 0.0
        self._y: FloatArray | None = None

    def reset(self) -> None:
        """Forget the state; the next input initialises it."""
        self._y = None

    def __call__(self, x: FloatArray) -> FloatArray:
        """Filter one sample and return the new output: ``x`` itself when tau = 0, else a fresh array."""
        if self.a == 0.0:
            return x
        self._y = x.copy() if self._y is None else self.a * self._y + (1.0 - self.a) * x
        return self._y.copy()


@dataclass(frozen=True, eq=False)
class PIDGains:
    """PID gains of eq. 24 and the discrete options (see the module docstring).

    ``kp``, ``ki``, ``kd`` accept a number (all joints) or one value per joint and are stored
    as read-only float arrays (so equality is identity). Units: Nm/rad, Nm/(rad s), Nm s/rad.
    ``derivative``: "error" uses Kd (qd* - qd), "measurement" uses -Kd qd (no kick from the
    setpoint velocity). ``derivative_filter_tau`` (s, 0 = off) low-passes the D term.
    ``integral_limit`` (rad s, None = off) clamps the integral state |I| <= L.
    """

    kp: ArrayLike
    ki: ArrayLike
    kd: ArrayLike
    derivative: str = "error"
    derivative_filter_tau: float = 0.0
    integral_limit: float | None = None

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            object.__setattr__(self, name, read_only_array(getattr(self, name)))

    @classmethod
    def paper(cls) -> PIDGains:
        """The paper's gains (Section VI): Kp = 30, Ki = 0, Kd = 5."""
        return cls(kp=30.0, ki=0.0, kd=5.0)


class PID:
    """Per-joint discrete PID of eq. 24; the recurrences are in the module docstring."""

    def __init__(self, gains: PIDGains, dt: float, n: int = 3) -> None:
        self._n = n
        self._dt = dt
        self._gains = gains
        self._kp, self._ki, self._kd = (np.broadcast_to(g, (n,)).astype(float) for g in (gains.kp, gains.ki, gains.kd))
        self._uses_ki = bool(np.any(self._ki != 0.0))  # Ki = 0 (the paper's): the I term adds zeros, left out
        self._d_filter = LowPass(gains.derivative_filter_tau, dt)
        self._integral = np.zeros(n)
        self._prev_error: FloatArray | None = None

    @property
    def gains(self) -> PIDGains:
        return self._gains

    @property
    def dt(self) -> float:
        return self._dt

    @property
    def n(self) -> int:
        return self._n

    @property
    def integral(self) -> FloatArray:
        """The integral state I_k (rad s) used by the last update (a copy)."""
        return self._integral.copy()

    def reset(self) -> None:
        """Zero the integral and forget the previous error and the D-filter state."""
        self._integral = np.zeros(self._n)
        self._prev_error = None
        self._d_filter.reset()

    def update(
        self,
        q_des: FloatArray,
        qd_des: FloatArray,
        q: FloatArray,
        qd: FloatArray,
        saturated: FloatArray | None = None,
    ) -> FloatArray:
        """One control period: return u_k (Nm) from the setpoint and the sensed q, qd (float arrays (n,)).

        ``saturated`` is the saturation direction s_{k-1} of the previous total command, a float
        array of +1 (upper), -1 (lower), 0 (none); None = none saturated. It gates the integration
        of e_{k-1} (conditional integration, module docstring).
        """
        e = q_des - q
        if self._prev_error is not None:
            integrate = self._dt * self._prev_error
            if saturated is not None:
                # Integrating e_{k-1} where it has the sign of the saturation would only wind up.
                integrate = np.where(saturated * self._prev_error > 0.0, 0.0, integrate)
            self._integral = self._integral + integrate
            if self._gains.integral_limit is not None:
                limit = self._gains.integral_limit
                self._integral = np.clip(self._integral, -limit, limit)
        self._prev_error = e
        if self._gains.derivative == "error":
            raw_d = self._kd * (qd_des - qd)
        else:
            raw_d = -self._kd * qd
        if self._uses_ki:
            return self._kp * e + self._ki * self._integral + self._d_filter(raw_d)
        return self._kp * e + self._d_filter(raw_d)
