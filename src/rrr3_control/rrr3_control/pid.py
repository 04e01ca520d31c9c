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
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Integral, Real

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

DERIVATIVE_MODES = ("error", "measurement")


def check_real(name: str, value: object) -> float:
    """``value`` as a finite float; ValueError naming ``name`` otherwise (bools refused)."""
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def check_positive(name: str, value: object) -> float:
    """``value`` as a finite float > 0; ValueError naming ``name`` otherwise."""
    x = check_real(name, value)
    if x <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return x


def check_nonnegative(name: str, value: object) -> float:
    """``value`` as a finite float >= 0; ValueError naming ``name`` otherwise."""
    x = check_real(name, value)
    if x < 0.0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return x


def check_joint_count(n: object) -> int:
    """The number of joints as a positive int; ValueError otherwise."""
    if isinstance(n, bool) or not isinstance(n, Integral) or n < 1:
        raise ValueError(f"n (number of joints) must be an integer >= 1, got {n!r}")
    return int(n)


def finite_vector(name: str, value: ArrayLike) -> FloatArray:
    """``value`` as a fresh, finite, one-dimensional float array; ValueError naming ``name``."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a sequence of numbers, got {value!r}") from exc
    if arr.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {arr.shape}: {value!r}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def joint_vector(name: str, value: ArrayLike, n: int) -> FloatArray:
    """``value`` as a fresh finite float array of shape (n,); ValueError naming ``name``."""
    arr = finite_vector(name, value)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have {n} entries (one per joint), got {arr.size}")
    return arr


def parameter_array(name: str, value: ArrayLike, *, positive: bool) -> FloatArray:
    """A read-only float parameter: 0-d for one value shared by all joints, 1-d per joint.

    Entries must be finite and > 0 (``positive``) or >= 0.
    """
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a number or a sequence, got {value!r}") from exc
    if arr.ndim > 1 or arr.size == 0:
        raise ValueError(f"{name} must be a number or a non-empty sequence, got {value!r}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if positive and np.any(arr <= 0.0):
        raise ValueError(f"{name} must be > 0, got {value!r}")
    if not positive and np.any(arr < 0.0):
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    arr.setflags(write=False)
    return arr


def broadcast_parameter(name: str, value: FloatArray, n: int) -> FloatArray:
    """A 0-d or (n,) parameter array as a fresh (n,) array; ValueError on a length mismatch."""
    if value.ndim == 1 and value.shape != (n,):
        raise ValueError(f"{name} has {value.size} entries but the controller has n={n} joints")
    return np.broadcast_to(value, (n,)).astype(float)


class LowPass:
    """First-order low-pass  tau y' = x - y, sampled every dt.

        y_k = a y_{k-1} + (1 - a) x_k,   a = exp(-dt / tau)   (tau = 0: a = 0, y_k = x_k)

    This is the exact solution over one period for the input held at its newest sample x_k,
    so the filter adds its lag but no extra sample of delay. The state starts at the first
    input after construction or reset: a reset adds no start-up transient.
    """

    def __init__(self, tau: float, dt: float) -> None:
        tau = check_nonnegative("tau", tau)
        dt = check_positive("dt", dt)
        self.a = math.exp(-dt / tau) if tau > 0.0 else 0.0
        self._y: FloatArray | None = None

    def reset(self) -> None:
        """Forget the state; the next input initialises it."""
        self._y = None

    def __call__(self, x: FloatArray) -> FloatArray:
        """Filter one sample and return the new output (a fresh array)."""
        if self._y is None or self.a == 0.0:
            self._y = x.copy()
        else:
            self._y = self.a * self._y + (1.0 - self.a) * x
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
            arr = parameter_array(f"PIDGains.{name}", getattr(self, name), positive=False)
            object.__setattr__(self, name, arr)
        if self.derivative not in DERIVATIVE_MODES:
            raise ValueError(
                f"PIDGains.derivative must be one of {DERIVATIVE_MODES}, got {self.derivative!r}"
            )
        tau = check_nonnegative("PIDGains.derivative_filter_tau", self.derivative_filter_tau)
        object.__setattr__(self, "derivative_filter_tau", tau)
        if self.integral_limit is not None:
            limit = check_positive("PIDGains.integral_limit", self.integral_limit)
            object.__setattr__(self, "integral_limit", limit)

    @classmethod
    def paper(cls) -> PIDGains:
        """The paper's gains (Section VI): Kp = 30, Ki = 0, Kd = 5."""
        return cls(kp=30.0, ki=0.0, kd=5.0)


def saturation_direction(saturated: ArrayLike | None, n: int) -> FloatArray:
    """Validate the per-joint saturation direction (+1, -1 or 0) of the last command."""
    if saturated is None:
        return np.zeros(n)
    if np.asarray(saturated).dtype == bool:
        raise ValueError(
            "saturated must give the direction of the last saturation per joint "
            "(+1 upper limit, -1 lower limit, 0 none), not bool flags"
        )
    s = joint_vector("saturated", saturated, n)
    if not np.all(np.isin(s, (-1.0, 0.0, 1.0))):
        raise ValueError(f"saturated entries must be -1, 0 or +1, got {s.tolist()}")
    return s


class PID:
    """Per-joint discrete PID of eq. 24; the recurrences are in the module docstring."""

    def __init__(self, gains: PIDGains, dt: float, n: int = 3) -> None:
        if not isinstance(gains, PIDGains):
            raise ValueError(f"gains must be a PIDGains, got {type(gains).__name__}")
        self._n = check_joint_count(n)
        self._dt = check_positive("dt", dt)
        self._gains = gains
        self._kp = broadcast_parameter("gains.kp", gains.kp, self._n)
        self._ki = broadcast_parameter("gains.ki", gains.ki, self._n)
        self._kd = broadcast_parameter("gains.kd", gains.kd, self._n)
        self._d_filter = LowPass(gains.derivative_filter_tau, self._dt)
        self._integral = np.zeros(self._n)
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
        q_des: ArrayLike,
        qd_des: ArrayLike,
        q: ArrayLike,
        qd: ArrayLike,
        saturated: ArrayLike | None = None,
    ) -> FloatArray:
        """One control period: return u_k (Nm) from the setpoint and the sensed q, qd.

        ``saturated`` is the saturation direction s_{k-1} of the previous total command
        (+1 upper, -1 lower, 0 none; None = none saturated): it gates the integration of
        e_{k-1} (conditional integration, module docstring).
        """
        n = self._n
        e = joint_vector("q_des", q_des, n) - joint_vector("q", q, n)
        qd_des_v = joint_vector("qd_des", qd_des, n)
        qd_v = joint_vector("qd", qd, n)
        s = saturation_direction(saturated, n)
        if self._prev_error is not None:
            # Integrating e_{k-1} where it has the sign of the saturation would only wind up.
            grows = s * self._prev_error > 0.0
            self._integral = self._integral + np.where(grows, 0.0, self._dt * self._prev_error)
            if self._gains.integral_limit is not None:
                limit = self._gains.integral_limit
                self._integral = np.clip(self._integral, -limit, limit)
        self._prev_error = e
        if self._gains.derivative == "error":
            raw_d = self._kd * (qd_des_v - qd_v)
        else:
            raw_d = -self._kd * qd_v
        return self._kp * e + self._ki * self._integral + self._d_filter(raw_d)
