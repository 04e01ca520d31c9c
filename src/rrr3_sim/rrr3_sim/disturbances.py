"""Disturbance torques tau_d on the actuated joints (paper eq. 26), unknown to the controller.

Each disturbance is a frozen value object, callable as ``d(t) -> ndarray (n,)`` in Nm, zero on
the joints it does not act on and outside its window start <= t < stop. The paper's cases are
a constant 5 Nm and a harmonic 2 sin(5 t) Nm on the actuated joints.

The classes take their fields as documented and trust them (plant_params builds them from checked
parameters; t is a float); ``disturbance_from_config`` is the boundary for a plain mapping and checks it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from rrr3_model import checks

FloatArray = NDArray[np.float64]


class Disturbance(Protocol):
    """What the plant calls: joint torques at time t, and a one-line description."""

    @property
    def n(self) -> int: ...

    def __call__(self, t: float) -> FloatArray: ...

    def describe(self) -> str: ...


def _window_text(start: float, stop: float) -> str:
    if math.isinf(stop):
        return "" if start == 0.0 else f" from t = {start:g} s"
    return f" for {start:g} <= t < {stop:g} s"


def _joints_text(joints: tuple[int, ...]) -> str:
    return f"on joints {list(joints)}"


@dataclass(frozen=True)
class NoDisturbance:
    """tau_d = 0 on n >= 1 joints."""

    n: int = 3

    def __call__(self, t: float) -> FloatArray:
        return np.zeros(self.n)

    def describe(self) -> str:
        return "no disturbance"


@dataclass(frozen=True, kw_only=True)
class _OnJoints:
    """What the constant and the harmonic disturbance share: they act on ``joints`` (distinct indices in
    [0, n)) while start <= t < stop (start finite, stop > start; inf: never stops), zero elsewhere."""

    joints: tuple[int, ...] = (0, 1, 2)
    start: float = 0.0
    stop: float = math.inf
    n: int = 3

    def __call__(self, t: float) -> FloatArray:
        out = np.zeros(self.n)
        if self.start <= t < self.stop:
            value = self.value(t)
            for j in self.joints:  # one by one: a fancy-index assignment costs several times these three
                out[j] = value
        return out

    def value(self, t: float) -> float:
        """The torque on each listed joint at a time t inside the window, Nm."""
        raise NotImplementedError

    def where(self) -> str:
        return f"{_joints_text(self.joints)}{_window_text(self.start, self.stop)}"


@dataclass(frozen=True)
class ConstantDisturbance(_OnJoints):
    """tau_d,j = magnitude (Nm) on each listed joint j while start <= t < stop."""

    magnitude: float

    def value(self, t: float) -> float:
        return self.magnitude

    def describe(self) -> str:
        return f"constant {self.magnitude:g} Nm {self.where()}"


@dataclass(frozen=True)
class HarmonicDisturbance(_OnJoints):
    """tau_d,j = amplitude sin(omega (t - start) + phase) (Nm, rad/s, rad) on each listed
    joint j while start <= t < stop; the paper's case is amplitude 2, omega 5."""

    amplitude: float
    omega: float
    phase: float = 0.0

    def value(self, t: float) -> float:
        return self.amplitude * math.sin(self.omega * (t - self.start) + self.phase)

    def describe(self) -> str:
        arg = "t" if self.start == 0.0 else f"(t - {self.start:g})"
        phase = "" if self.phase == 0.0 else f" {'+' if self.phase > 0 else '-'} {abs(self.phase):g}"
        return f"harmonic {self.amplitude:g} sin({self.omega:g} {arg}{phase}) Nm {self.where()}"


@dataclass(frozen=True)
class CompositeDisturbance:
    """The sum of its parts (a non-empty tuple, all with the same n)."""

    parts: tuple[Disturbance, ...]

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


# A disturbance as a table for compiled code (rrr3_sim.plant_kernels.disturbance_into): one row per constant or
# harmonic part, summed in order; columns kind, value (magnitude or amplitude), omega, phase, start, stop, and
# from TABLE_JOINTS on, 1.0 on each joint the part acts on.
TABLE_KIND, TABLE_VALUE, TABLE_OMEGA, TABLE_PHASE, TABLE_START, TABLE_STOP, TABLE_JOINTS = range(7)
TABLE_CONSTANT, TABLE_HARMONIC = 1.0, 2.0  # kinds; 0.0: an unused row


def _flat_parts(d: Disturbance) -> list[Disturbance]:
    if isinstance(d, CompositeDisturbance):
        return [q for part in d.parts for q in _flat_parts(part)]
    return [] if isinstance(d, NoDisturbance) else [d]


def disturbance_table(d: Disturbance) -> FloatArray | None:
    """`d` as its table (above), shape (parts, TABLE_JOINTS + n); None when a part is of another kind than the
    constant and harmonic disturbances (nested sums are flattened, no disturbance has no rows)."""
    parts = _flat_parts(d)
    if not all(isinstance(q, ConstantDisturbance | HarmonicDisturbance) for q in parts):
        return None
    table = np.zeros((len(parts), TABLE_JOINTS + d.n))
    for row, q in zip(table, parts, strict=True):
        row[TABLE_START], row[TABLE_STOP] = q.start, q.stop
        if isinstance(q, HarmonicDisturbance):
            row[[TABLE_KIND, TABLE_VALUE, TABLE_OMEGA, TABLE_PHASE]] = TABLE_HARMONIC, q.amplitude, q.omega, q.phase
        else:
            row[[TABLE_KIND, TABLE_VALUE]] = TABLE_CONSTANT, q.magnitude
        row[[TABLE_JOINTS + j for j in q.joints]] = 1.0
    return table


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
    n = checks.number("'n' (number of joints)", n, integer=True, low=1)
    return _from_config(cfg, n, "disturbance")


def _from_config(cfg: object, n: int, path: str) -> Disturbance:
    if not isinstance(cfg, Mapping):
        raise ValueError(f"'{path}' must be a mapping with a 'type' key, got {cfg!r}")
    kind = cfg.get("type")
    if kind not in _KEYS:
        raise ValueError(f"'{path}.type' must be one of {sorted(_KEYS)}, got {kind!r}")
    required, optional = _KEYS[kind]
    keys = set(cfg) - {"type"}
    unknown = keys - required - optional
    if unknown:
        raise ValueError(f"'{path}': unknown key(s) {sorted(unknown)} for type {kind!r}")
    missing = required - keys
    if missing:
        raise ValueError(f"'{path}': missing key(s) {sorted(missing)} for type {kind!r}")
    if kind == "none":
        return NoDisturbance(n=n)
    if kind == "sum":
        parts = checks.items(f"'{path}.parts'", cfg["parts"])
        if not parts:
            raise ValueError(f"'{path}.parts' must be a non-empty list, got {cfg['parts']!r}")
        return CompositeDisturbance(tuple(_from_config(p, n, f"{path}.parts[{i}]") for i, p in enumerate(parts)))
    kwargs: dict[str, Any] = {key: checks.number(f"'{path}.{key}'", cfg[key])
                              for key in keys - {"joints", "stop"}}
    if "joints" in keys:
        joints = checks.items(f"'{path}.joints'", cfg["joints"])
        if not joints:
            raise ValueError(f"'{path}.joints' must be a non-empty list of joint indices, got {joints!r}")
        checks.distinct(f"'{path}.joints'", joints)
        kwargs["joints"] = tuple(checks.number(f"'{path}.joints[{i}]'", j, integer=True, low=0, high=n - 1)
                                 for i, j in enumerate(joints))
    stop = cfg.get("stop")
    if stop is not None:
        start = kwargs.get("start", 0.0)
        if isinstance(stop, float) and math.isinf(stop) and stop > 0:
            kwargs["stop"] = math.inf
        else:
            kwargs["stop"] = checks.number(f"'{path}.stop'", stop, above=start)
    cls = ConstantDisturbance if kind == "constant" else HarmonicDisturbance
    return cls(n=n, **kwargs)
