"""The value checks of every rrr3 boundary: parameter schemas, the robot file, disturbance mappings, paths.

Each check takes the label its message starts with (``"parameter 'plant_node.kp[0]'"``, ``"robot
parameter 'l1'"``, ``"'side'"``) and the error type the caller raises (a ValueError subclass), returns
the value converted (float, int, list, ...) and otherwise raises one line that names the label:

    <label> must be a number, got 'fast'
    <label> = -1.0 is below its minimum 0.0

The cores that receive checked values (controller, sensors, disturbances, plant, timing law) do not
check again. This module sits in the lowest package (it needs only numpy) so that every package can use it.
"""

from __future__ import annotations

import array
import math
from collections.abc import Collection, Sequence
from numbers import Integral, Real
from typing import Any

import numpy as np

_SEQUENCES = (Sequence, array.array, np.ndarray)


def number(label: str, value: Any, *, integer: bool = False, low: float | None = None,
           high: float | None = None, above: float | None = None,
           error: type[ValueError] = ValueError) -> Any:
    """A finite float (an int with ``integer``) within [low, high] and > above (each bound optional)."""
    if isinstance(value, bool) or not isinstance(value, Integral if integer else Real):
        raise error(f"{label} must be {'an integer' if integer else 'a number'}, got {value!r}")
    v: Any = int(value) if integer else float(value)
    if not integer and not math.isfinite(v):
        raise error(f"{label} must be finite, got {value!r}")
    if low is not None and v < low:
        raise error(f"{label} = {v} is below its minimum {low}")
    if high is not None and v > high:
        raise error(f"{label} = {v} is above its maximum {high}")
    if above is not None and not v > above:
        raise error(f"{label} = {v} must be above {above}")
    return v


def flag(label: str, value: Any, error: type[ValueError] = ValueError) -> bool:
    """A bool (0/1 and strings are refused)."""
    if not isinstance(value, bool):
        raise error(f"{label} must be true or false, got {value!r}")
    return value


def text(label: str, value: Any, error: type[ValueError] = ValueError) -> str:
    if not isinstance(value, str):
        raise error(f"{label} must be a string, got {value!r}")
    return value


def one_of(label: str, value: Any, choices: Collection[Any], error: type[ValueError] = ValueError) -> Any:
    """``value`` if it equals one of ``choices`` (and is of the same type: True is not 1)."""
    if not any(type(value) is type(c) and value == c for c in choices):
        raise error(f"{label} must be one of {list(choices)}, got {value!r}")
    return value


def items(label: str, value: Any, length: int | None = None, error: type[ValueError] = ValueError) -> list[Any]:
    """The elements of a list, tuple or array (not of a string) as a list, of ``length`` if given."""
    if isinstance(value, str | bytes) or not isinstance(value, _SEQUENCES):
        raise error(f"{label} must be a list, got {value!r}")
    out = list(value)
    if length is not None and len(out) != length:
        raise error(f"{label} must have {length} elements, got {len(out)}")
    return out


def distinct(label: str, values: Sequence[Any], error: type[ValueError] = ValueError) -> None:
    """Refuse a value listed twice."""
    seen: list[Any] = []
    for v in values:
        if v in seen:
            raise error(f"{label} lists {v!r} twice: {list(values)!r}")
        seen.append(v)
