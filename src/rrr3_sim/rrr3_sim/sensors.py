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
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

# Channel names follow the ros2_control state interfaces ("effort" = force/current sensor).
CHANNELS = ("position", "velocity", "effort", "acceleration")


@dataclass(frozen=True)
class SensorSpec:
    """One sensor's imperfections (units of the measured quantity; lag_tau in s).

    All defaults: an ideal sensor. Contract (plant_params checks it): noise_std, resolution, lag_tau
    finite and >= 0, bias finite, delay_samples an int >= 0.
    """

    noise_std: float = 0.0
    bias: float = 0.0
    resolution: float = 0.0
    lag_tau: float = 0.0
    delay_samples: int = 0

    @property
    def ideal(self) -> bool:
        return self == SensorSpec()


class SensorChannel:
    """One sensed quantity on n joints, sampled every dt > 0 s (pipeline in the module docstring).

    ``rng`` (a numpy Generator) is required when the spec has noise. ``sample`` takes the true value
    as n floats.
    """

    def __init__(
        self,
        spec: SensorSpec,
        dt: float,
        n: int = 3,
        rng: np.random.Generator | None = None,
    ) -> None:
        self._spec = spec
        self._n = n
        self._rng = rng
        self._a = math.exp(-dt / spec.lag_tau) if spec.lag_tau > 0.0 else 0.0
        self._ideal = spec.ideal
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
        x = np.array(initial, dtype=float)
        self._lagged = x
        self._history.extend(x.copy() for _ in range(self._spec.delay_samples))

    def sample(self, true_value: ArrayLike) -> FloatArray:
        """The reading for this period's true value (a fresh array: it never aliases the input or the state)."""
        spec = self._spec
        x = np.array(true_value, dtype=float)
        if self._ideal:  # every stage off: the copy is the reading (the four checks below cost more than it)
            return x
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
            x = x + spec.noise_std * self._rng.standard_normal(self._n)  # type: ignore[union-attr]
        if spec.resolution > 0.0:
            x = spec.resolution * np.round(x / spec.resolution)
        return x


class SensorSuite:
    """The four channels of CHANNELS, each with its own rng stream spawned from one seed (an int >= 0).

    Channels missing from ``specs`` are ideal; ``specs`` and ``initial`` are keyed by CHANNELS names. The
    streams are assigned in CHANNELS order, so a channel's noise does not depend on which other channels
    are noisy.
    """

    def __init__(self, specs: Mapping[str, SensorSpec], dt: float, seed: int, n: int = 3) -> None:
        streams = np.random.SeedSequence(seed).spawn(len(CHANNELS))
        self._channels = {
            name: SensorChannel(specs.get(name, SensorSpec()), dt, n, np.random.default_rng(stream))
            for name, stream in zip(CHANNELS, streams, strict=True)
        }
        self._ideal = all(channel.spec.ideal for channel in self._channels.values())

    @property
    def ideal(self) -> bool:
        """Every channel ideal: each reading is a copy of its true value."""
        return self._ideal

    @property
    def specs(self) -> dict[str, SensorSpec]:
        return {name: channel.spec for name, channel in self._channels.items()}

    def reset(self, initial: Mapping[str, ArrayLike] | None = None) -> None:
        """Restart every channel; those named in ``initial`` start at the given value."""
        initial = {} if initial is None else initial
        for name, channel in self._channels.items():
            channel.reset(initial.get(name))

    def sample(self, true: Mapping[str, ArrayLike]) -> dict[str, FloatArray]:
        """Readings for all four channels from the true values (one per CHANNELS name)."""
        if self._ideal:  # the readings are copies of the true values (SensorChannel.sample), without four calls
            return {name: np.array(true[name], dtype=float) for name in CHANNELS}
        return {name: channel.sample(true[name]) for name, channel in self._channels.items()}
