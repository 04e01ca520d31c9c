"""Disturbance torques tau_d on the actuated joints (paper eq. 26), unknown to the controller.

Each disturbance is a frozen value object, callable as ``d(t) -> ndarray (n,)`` in Nm, zero on
the joints it does not act on and outside its window start <= t < stop. The paper's cases are
a constant 5 Nm and a harmonic 2 sin(5 t) Nm on the actuated joints.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from numbers import Integral, Real
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class Disturbance(Protocol):
    """What the plant calls: joint torques at time t, and a one-line description."""

    @property
    def n(self) -> int: ...

    def __call__(self, t: float) -> FloatArray: ...

    def describe(self) -> str: ...


def _real(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def _joint_count(name: str, n: object) -> int:
    if isinstance(n, bool) or not isinstance(n, Integral) or n < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {n!r}")
    return int(n)


def _joints(name: str, joints: object, n: int) -> tuple[int, ...]:
    """A non-empty tuple of distinct joint indices in [0, n)."""
    if isinstance(joints, str | bytes) or not isinstance(joints, Sequence) or not joints:
        raise ValueError(f"{name} must be a non-empty list of joint indices, got {joints!r}")
    out: list[int] = []
    for j in joints:
        if isinstance(j, bool) or not isinstance(j, Integral) or not 0 <= j < n:
            raise ValueError(f"{name} entries must be joint indices in 0..{n - 1}, got {j!r}")
        if int(j) in out:
            raise ValueError(f"{name} lists joint {j} twice: {list(joints)!r}")
        out.append(int(j))
    return tuple(out)


def _window(owner: str, start: object, stop: object) -> tuple[float, float]:
    """(start, stop) with start finite and stop > start (stop may be +inf)."""
    t0 = _real(f"{owner}.start", start)
    if isinstance(stop, bool) or not isinstance(stop, Real) or math.isnan(stop):
        raise ValueError(f"{owner}.stop must be a number (inf for never), got {stop!r}")
    if not stop > t0:
        raise ValueError(f"{owner}.stop must be greater than start={t0!r}, got {stop!r}")
    return t0, float(stop)


def _window_text(start: float, stop: float) -> str:
    if math.isinf(stop):
        return "" if start == 0.0 else f" from t = {start:g} s"
    return f" for {start:g} <= t < {stop:g} s"


def _joints_text(joints: tuple[int, ...]) -> str:
    return f"on joints {list(joints)}"


@dataclass(frozen=True)
class NoDisturbance:
    """tau_d = 0."""

    n: int = 3

    def __post_init__(self) -> None:
        object.__setattr__(self, "n", _joint_count("NoDisturbance.n", self.n))

    def __call__(self, t: float) -> FloatArray:
        _real("t", t)
        return np.zeros(self.n)

    def describe(self) -> str:
        return "no disturbance"


@dataclass(frozen=True)
class ConstantDisturbance:
    """tau_d,j = magnitude (Nm) on each listed joint j while start <= t < stop."""

    magnitude: float
    joints: tuple[int, ...] = (0, 1, 2)
    start: float = 0.0
    stop: float = math.inf
    n: int = 3

    def __post_init__(self) -> None:
        owner = "ConstantDisturbance"
        object.__setattr__(self, "n", _joint_count(f"{owner}.n", self.n))
        object.__setattr__(self, "magnitude", _real(f"{owner}.magnitude", self.magnitude))
        object.__setattr__(self, "joints", _joints(f"{owner}.joints", self.joints, self.n))
        start, stop = _window(owner, self.start, self.stop)
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "stop", stop)

    def __call__(self, t: float) -> FloatArray:
        t = _real("t", t)
        out = np.zeros(self.n)
        if self.start <= t < self.stop:
            out[list(self.joints)] = self.magnitude
        return out

    def describe(self) -> str:
        text = f"constant {self.magnitude:g} Nm {_joints_text(self.joints)}"
        return text + _window_text(self.start, self.stop)


@dataclass(frozen=True)
class HarmonicDisturbance:
    """tau_d,j = amplitude sin(omega (t - start) + phase) (Nm, rad/s, rad) on each listed
    joint j while start <= t < stop; the paper's case is amplitude 2, omega 5."""

    amplitude: float
    omega: float
    phase: float = 0.0
    joints: tuple[int, ...] = (0, 1, 2)
    start: float = 0.0
    stop: float = math.inf
    n: int = 3

    def __post_init__(self) -> None:
        owner = "HarmonicDisturbance"
        object.__setattr__(self, "n", _joint_count(f"{owner}.n", self.n))
        for name in ("amplitude", "omega", "phase"):
            object.__setattr__(self, name, _real(f"{owner}.{name}", getattr(self, name)))
        object.__setattr__(self, "joints", _joints(f"{owner}.joints", self.joints, self.n))
        start, stop = _window(owner, self.start, self.stop)
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "stop", stop)

    def __call__(self, t: float) -> FloatArray:
        t = _real("t", t)
        out = np.zeros(self.n)
        if self.start <= t < self.stop:
            out[list(self.joints)] = self.amplitude * math.sin(
                self.omega * (t - self.start) + self.phase
            )
        return out

    def describe(self) -> str:
        arg = "t" if self.start == 0.0 else f"(t - {self.start:g})"
        phase = "" if self.phase == 0.0 else f" {'+' if self.phase > 0 else '-'} {abs(self.phase):g}"
        text = f"harmonic {self.amplitude:g} sin({self.omega:g} {arg}{phase}) Nm"
        return f"{text} {_joints_text(self.joints)}{_window_text(self.start, self.stop)}"


@dataclass(frozen=True)
class CompositeDisturbance:
    """The sum of its parts (all with the same n)."""

    parts: tuple[Disturbance, ...]

    def __post_init__(self) -> None:
        parts = self.parts
        if isinstance(parts, str | bytes) or not isinstance(parts, Sequence) or not parts:
            raise ValueError(f"CompositeDisturbance.parts must be a non-empty list, got {parts!r}")
        for i, part in enumerate(parts):
            if not callable(part) or not hasattr(part, "describe") or not hasattr(part, "n"):
                raise ValueError(f"CompositeDisturbance.parts[{i}] is not a disturbance: {part!r}")
            if part.n != parts[0].n:
                raise ValueError(
                    f"CompositeDisturbance.parts[{i}] acts on {part.n} joints, parts[0] on "
                    f"{parts[0].n}"
                )
        object.__setattr__(self, "parts", tuple(parts))

    @property
    def n(self) -> int:
        return self.parts[0].n

    def __call__(self, t: float) -> FloatArray:
        total = np.zeros(self.n)
        for part in self.parts:
            total += part(t)
        return total

    def describe(self) -> str:
        return " + ".join(part.describe() for part in self.parts)


_KEYS: dict[str, tuple[frozenset[str], frozenset[str]]] = {
    # type: (required keys, optional keys), "type" itself excluded
    "none": (frozenset(), frozenset()),
    "constant": (frozenset({"magnitude"}), frozenset({"joints", "start", "stop"})),
    "harmonic": (
        frozenset({"amplitude", "omega"}),
        frozenset({"phase", "joints", "start", "stop"}),
    ),
    "sum": (frozenset({"parts"}), frozenset()),
}


def disturbance_from_config(cfg: Mapping[str, Any], n: int = 3) -> Disturbance:
    """Build a disturbance from a plain dict, e.g. ``{"type": "constant", "magnitude": 5.0,
    "joints": [0, 1, 2]}``, ``{"type": "harmonic", "amplitude": 2.0, "omega": 5.0}``,
    ``{"type": "none"}`` or ``{"type": "sum", "parts": [...]}``.

    ``stop`` may be omitted or None (never stops). Unknown types or keys, wrong value types,
    bad joint indices and stop <= start raise ValueError naming the key.
    """
    n = _joint_count("n", n)
    return _from_config(cfg, n, "disturbance")


def _from_config(cfg: object, n: int, path: str) -> Disturbance:
    if not isinstance(cfg, Mapping):
        raise ValueError(f"{path} must be a mapping with a 'type' key, got {cfg!r}")
    kind = cfg.get("type")
    if kind not in _KEYS:
        raise ValueError(f"{path}.type must be one of {sorted(_KEYS)}, got {kind!r}")
    required, optional = _KEYS[kind]
    keys = set(cfg) - {"type"}
    unknown = keys - required - optional
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {sorted(unknown)} for type {kind!r}")
    missing = required - keys
    if missing:
        raise ValueError(f"{path}: missing key(s) {sorted(missing)} for type {kind!r}")
    if kind == "none":
        return NoDisturbance(n=n)
    if kind == "sum":
        parts = cfg["parts"]
        if isinstance(parts, str | bytes) or not isinstance(parts, Sequence) or not parts:
            raise ValueError(f"{path}.parts must be a non-empty list, got {parts!r}")
        return CompositeDisturbance(
            tuple(_from_config(p, n, f"{path}.parts[{i}]") for i, p in enumerate(parts))
        )
    kwargs: dict[str, Any] = {}
    for key in keys:
        value = cfg[key]
        if key == "joints":
            kwargs[key] = _joints(f"{path}.joints", value, n)
        elif key == "stop" and value is None:
            kwargs[key] = math.inf
        elif key == "stop":
            kwargs[key] = _window(path, cfg.get("start", 0.0), value)[1]
        else:
            kwargs[key] = _real(f"{path}.{key}", value)
    cls = ConstantDisturbance if kind == "constant" else HarmonicDisturbance
    return cls(n=n, **kwargs)
