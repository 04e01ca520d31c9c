"""Build a `TrajectoryGenerator` from a flat mapping, as ROS parameters deliver it (arrays are flat lists).

DEFAULTS holds every key with its default and DESCRIPTIONS says what it means and which values are
allowed; a missing key takes its default, an unknown key or a bad value raises ConfigError naming it.
"""

from __future__ import annotations

import array
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from rrr3_model.kinematics import DEFAULT_MODE
from rrr3_model.params import RobotParams

from rrr3_trajectory.paths import PathError, Polygon, rectangle, triangle
from rrr3_trajectory.setpoints import TrajectoryGenerator
from rrr3_trajectory.timing import DEFAULT_SPEED, TIMING_LAWS, TimingLaw

PATHS: tuple[str, ...] = ("triangle", "rectangle")
_N_VERTICES = {"triangle": 3, "rectangle": 4}
MAX_SPEED = 1.0  # m/s: a sanity bound, 20x the default
MAX_REPETITIONS = 1000
MAX_HOLD = 3600.0  # s

DEFAULTS: dict[str, Any] = {
    "path": "triangle",
    "vertices": [],
    "phi": 0.0,
    "timing": "constant_speed",
    "speed": DEFAULT_SPEED,
    "edge_durations": [],
    "repetitions": 1,
    "hold": 0.0,
    "margin": 0.1,
    "working_mode": list(DEFAULT_MODE),
}

DESCRIPTIONS: dict[str, str] = {
    "path": f"shape traced by the platform centre: one of {list(PATHS)}",
    "vertices": "flat list [x1, y1, x2, y2, ...] in m: 6 numbers for a triangle, 8 for a rectangle (right angles); "
    "empty = the default shape around the base centroid (see README)",
    "phi": "constant platform orientation, rad, in [-pi, pi]",
    "timing": f"timing law along each edge: one of {list(TIMING_LAWS)}",
    "speed": f"m/s, in (0, {MAX_SPEED}]: edge k takes length_k / speed (ignored when edge_durations is set)",
    "edge_durations": "s per edge, each > 0, one per edge (3 or 4); empty = derived from speed",
    "repetitions": f"number of laps, integer in [1, {MAX_REPETITIONS}]",
    "hold": f"s at rest on vertex 1 before the first lap, in [0, {MAX_HOLD}]",
    "margin": "least parallel and serial singularity measure allowed along the path, in [0, 1)",
    "working_mode": "elbow sign per leg (theta_i = alpha_i + s_i psi_i), three integers each +1 or -1",
}


class ConfigError(ValueError):
    """A trajectory configuration key is unknown or holds a bad value; `key` names it."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(f"trajectory parameter '{key}': {message}")
        self.key = key


def _choice(key: str, value: Any, choices: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in choices:
        raise ConfigError(key, f"must be one of {list(choices)}, got {value!r}")
    return value


def _number(key: str, value: Any, low: float, high: float, low_open: bool = False, high_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(key, f"must be a number, got {value!r}")
    v = float(value)
    below = v <= low if low_open else v < low
    above = v >= high if high_open else v > high
    if not math.isfinite(v) or below or above:
        interval = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
        raise ConfigError(key, f"must lie in {interval}, got {value!r}")
    return v


def _integer(key: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigError(key, f"must be an integer, got {value!r}")
    return int(value)


def _list(key: str, value: Any) -> list[Any]:
    if isinstance(value, str) or not isinstance(value, (Sequence, array.array, np.ndarray)):
        raise ConfigError(key, f"must be a list, got {value!r}")
    return list(value)


def _float_list(key: str, value: Any) -> list[float]:
    items = _list(key, value)
    for i, v in enumerate(items):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
            raise ConfigError(key, f"element {i} must be a finite number, got {v!r}")
    return [float(v) for v in items]


def _working_mode(value: Any) -> tuple[int, int, int]:
    items = _list("working_mode", value)
    if len(items) != 3:
        raise ConfigError("working_mode", f"must hold 3 signs, got {len(items)} values: {items!r}")
    signs = tuple(_integer("working_mode", s) for s in items)
    if any(s not in (1, -1) for s in signs):
        raise ConfigError("working_mode", f"each sign must be +1 or -1, got {list(signs)}")
    return signs  # type: ignore[return-value]


def _path(shape: str, flat: list[float], phi: float) -> Polygon:
    n = _N_VERTICES[shape]
    if flat and len(flat) != 2 * n:
        raise ConfigError("vertices", f"a {shape} needs {2 * n} numbers (x, y per vertex), got {len(flat)}")
    vertices = np.reshape(flat, (n, 2)) if flat else None
    try:
        return triangle(vertices, phi) if shape == "triangle" else rectangle(vertices=vertices, phi=phi)
    except PathError as exc:
        raise ConfigError("vertices", str(exc)) from None


def _timing(cfg: Mapping[str, Any], path: Polygon) -> TimingLaw:
    kind = _choice("timing", cfg["timing"], TIMING_LAWS)
    speed = _number("speed", cfg["speed"], 0.0, MAX_SPEED, low_open=True)
    durations = _float_list("edge_durations", cfg["edge_durations"])
    reps = _integer("repetitions", cfg["repetitions"])
    if not 1 <= reps <= MAX_REPETITIONS:
        raise ConfigError("repetitions", f"must lie in [1, {MAX_REPETITIONS}], got {reps}")
    hold = _number("hold", cfg["hold"], 0.0, MAX_HOLD)
    if durations and len(durations) != path.n_edges:
        raise ConfigError("edge_durations", f"needs one value per edge ({path.n_edges}), got {len(durations)}")
    bad = [i for i, d in enumerate(durations) if d <= 0.0]
    if bad:
        raise ConfigError("edge_durations", f"element {bad[0]} must be > 0, got {durations[bad[0]]!r}")
    return TimingLaw(kind, None if durations else speed, tuple(durations) or None, reps, hold)


def trajectory_from_config(cfg: Mapping[str, Any], robot: RobotParams) -> TrajectoryGenerator:
    """A checked TrajectoryGenerator from `cfg` (keys of DEFAULTS, missing ones defaulted).

    Raises ConfigError (a ValueError naming the key) for an unknown key or a bad value, and
    PathRejectedError when the path is unreachable or too close to a singularity.
    """
    if not isinstance(cfg, Mapping):
        raise ConfigError("<root>", f"the configuration must be a mapping, got {type(cfg).__name__}")
    unknown = sorted(set(cfg) - set(DEFAULTS))
    if unknown:
        raise ConfigError(str(unknown[0]), f"unknown key (allowed: {sorted(DEFAULTS)})")
    full = {**DEFAULTS, **cfg}
    shape = _choice("path", full["path"], PATHS)
    phi = _number("phi", full["phi"], -math.pi, math.pi)
    path = _path(shape, _float_list("vertices", full["vertices"]), phi)
    timing = _timing(full, path)
    mode = _working_mode(full["working_mode"])
    margin = _number("margin", full["margin"], 0.0, 1.0, high_open=True)
    return TrajectoryGenerator(robot, path, timing, mode=mode, margin=margin)
