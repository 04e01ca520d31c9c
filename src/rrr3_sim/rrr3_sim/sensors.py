"""Sensor models sampled at the control rate: encoder, velocity, force/current, accelerometer.

One SensorChannel turns the true joint quantity x_k into the reading m_k in this order:

    lag:       y_k = a y_{k-1} + (1 - a) x_k,  a = exp(-dt / lag_tau)   (lag_tau = 0: y_k = x_k)
    delay:     z_k = y_{k-D}                    (D = delay_samples; older than the start: the start value)
    bias:      b_k = z_k + bias
    noise:     w_k = b_k + noise_std * N(0, 1)  (one draw per joint per sample, own rng)
    quantise:  m_k = resolution * round(w_k / resolution)   (resolution = 0: off; ties to even)

The lag is the exact first-order response over one period to the input held at x_k.
The state starts at ``reset(initial)`` (as if the joint had rested there) or, if none was
given, at the first sample. Stages whose parameter is zero are skipped, so an ideal spec
returns the true value bit for bit (a ROS run must reproduce an offline run exactly).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, fields
from numbers import Integral, Real
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

# Channel names follow the ros2_control state interfaces ("effort" = force/current sensor).
CHANNELS = ("position", "velocity", "effort", "acceleration")


def _real(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def _nonnegative(name: str, value: object) -> float:
    x = _real(name, value)
    if x < 0.0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return x


def _count(name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, Integral) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _vector(name: str, value: ArrayLike, n: int) -> FloatArray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a sequence of {n} numbers, got {value!r}") from exc
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


@dataclass(frozen=True)
class SensorSpec:
    """One sensor's imperfections (units of the measured quantity; lag_tau in s).

    All defaults: an ideal sensor.
    """

    noise_std: float = 0.0
    bias: float = 0.0
    resolution: float = 0.0
    lag_tau: float = 0.0
    delay_samples: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "noise_std", _nonnegative("SensorSpec.noise_std", self.noise_std)
        )
        object.__setattr__(self, "bias", _real("SensorSpec.bias", self.bias))
        object.__setattr__(
            self, "resolution", _nonnegative("SensorSpec.resolution", self.resolution)
        )
        object.__setattr__(self, "lag_tau", _nonnegative("SensorSpec.lag_tau", self.lag_tau))
        object.__setattr__(
            self, "delay_samples", _count("SensorSpec.delay_samples", self.delay_samples, 0)
        )

    @property
    def ideal(self) -> bool:
        return self == SensorSpec()


class SensorChannel:
    """One sensed quantity on n joints, sampled every dt (pipeline in the module docstring).

    ``rng`` is required when the spec has noise. ``name`` only labels error messages.
    """

    def __init__(
        self,
        spec: SensorSpec,
        dt: float,
        n: int = 3,
        rng: np.random.Generator | None = None,
        name: str = "sensor",
    ) -> None:
        if not isinstance(spec, SensorSpec):
            raise ValueError(f"{name}: spec must be a SensorSpec, got {type(spec).__name__}")
        dt = _real(f"{name}: dt", dt)
        if dt <= 0.0:
            raise ValueError(f"{name}: dt must be > 0, got {dt!r}")
        if spec.noise_std > 0.0 and not isinstance(rng, np.random.Generator):
            raise ValueError(f"{name}: rng (a numpy Generator) is required when noise_std > 0")
        self._spec = spec
        self._n = _count(f"{name}: n", n, 1)
        self._rng = rng
        self._name = name
        self._a = math.exp(-dt / spec.lag_tau) if spec.lag_tau > 0.0 else 0.0
        self._lagged: FloatArray | None = None
        self._history: deque[FloatArray] = deque()

    @property
    def spec(self) -> SensorSpec:
        return self._spec

    def reset(self, initial: ArrayLike | None = None) -> None:
        """Start the lag and delay line at ``initial``; None: at the next true value."""
        self._history.clear()
        if initial is None:
            self._lagged = None
            return
        x = _vector(f"{self._name}: initial", initial, self._n)
        self._lagged = x
        self._history.extend(x.copy() for _ in range(self._spec.delay_samples))

    def sample(self, true_value: ArrayLike) -> FloatArray:
        """The reading for this period's true value (a fresh array)."""
        spec = self._spec
        x = _vector(f"{self._name}: true value", true_value, self._n)
        if self._lagged is None:
            self.reset(x)
        if self._a > 0.0:
            x = self._a * self._lagged + (1.0 - self._a) * x
            self._lagged = x.copy()  # the reading returned below must not alias the state
        if spec.delay_samples:
            self._history.append(x)
            x = self._history.popleft()
        if spec.bias != 0.0:
            x = x + spec.bias
        if spec.noise_std > 0.0:
            x = x + spec.noise_std * self._rng.standard_normal(self._n)
        if spec.resolution > 0.0:
            x = spec.resolution * np.round(x / spec.resolution)
        return x


class SensorSuite:
    """The four channels of CHANNELS, each with its own rng stream spawned from one seed.

    Channels missing from ``specs`` are ideal. The streams are assigned in CHANNELS order, so
    a channel's noise does not depend on which other channels are noisy.
    """

    def __init__(
        self, specs: Mapping[str, SensorSpec], dt: float, seed: int, n: int = 3
    ) -> None:
        if not isinstance(specs, Mapping):
            raise ValueError(f"specs must be a mapping of channel name to SensorSpec, got {specs!r}")
        _check_channel_names("specs", specs)
        seed = _count("seed", seed, 0)
        streams = np.random.SeedSequence(seed).spawn(len(CHANNELS))
        self._channels = {
            name: SensorChannel(
                specs.get(name, SensorSpec()), dt, n, np.random.default_rng(stream), name
            )
            for name, stream in zip(CHANNELS, streams, strict=True)
        }

    @property
    def specs(self) -> dict[str, SensorSpec]:
        return {name: channel.spec for name, channel in self._channels.items()}

    def reset(self, initial: Mapping[str, ArrayLike] | None = None) -> None:
        """Restart every channel; those named in ``initial`` start at the given value."""
        initial = {} if initial is None else initial
        _check_channel_names("initial", initial)
        for name, channel in self._channels.items():
            channel.reset(initial.get(name))

    def sample(self, true: Mapping[str, ArrayLike]) -> dict[str, FloatArray]:
        """Readings for all four channels from the true values (all four required)."""
        _check_channel_names("true", true)
        missing = [name for name in CHANNELS if name not in true]
        if missing:
            raise ValueError(f"true values missing for channel(s) {missing}")
        return {name: channel.sample(true[name]) for name, channel in self._channels.items()}


def _check_channel_names(what: str, mapping: Mapping[str, Any]) -> None:
    unknown = [key for key in mapping if key not in CHANNELS]
    if unknown:
        raise ValueError(f"{what}: unknown sensor channel(s) {unknown}; known: {list(CHANNELS)}")


_SPEC_FIELDS = tuple(f.name for f in fields(SensorSpec))


def sensor_specs_from_config(cfg: Mapping[str, Any]) -> dict[str, SensorSpec]:
    """Specs for all four channels from e.g. ``{"position": {"resolution": 1e-4},
    "effort": {"noise_std": 0.01}}``; channels left out are ideal. Unknown channels or spec
    keys and bad values raise ValueError naming them.
    """
    if not isinstance(cfg, Mapping):
        raise ValueError(f"sensors config must be a mapping of channel name, got {cfg!r}")
    _check_channel_names("sensors", cfg)
    specs: dict[str, SensorSpec] = {}
    for name in CHANNELS:
        entry = cfg.get(name, {})
        if not isinstance(entry, Mapping):
            raise ValueError(f"sensors.{name} must be a mapping of spec fields, got {entry!r}")
        unknown = [key for key in entry if key not in _SPEC_FIELDS]
        if unknown:
            raise ValueError(
                f"sensors.{name}: unknown key(s) {unknown}; known: {list(_SPEC_FIELDS)}"
            )
        try:
            specs[name] = SensorSpec(**entry)
        except ValueError as exc:
            raise ValueError(f"sensors.{name}: {exc}") from exc
    return specs
