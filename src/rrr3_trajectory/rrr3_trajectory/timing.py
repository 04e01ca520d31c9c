"""Timing laws that move the platform centre along a `Polygon`, edge by edge.

Edge k runs from waypoint P_k to P_{k+1} (D_k = P_{k+1} - P_k) in T_k seconds, T_k = L_k / speed or a
given duration. With u = (t - t_k) / T_k in [0, 1] and a scaling s(u):
    p(t) = P_k + s(u) D_k,   pdot = s'(u) D_k / T_k,   pddot = s''(u) D_k / T_k^2.
- "constant_speed": s(u) = u. The speed along each edge is constant (the paper's straight-line
  segments); the velocity jumps at vertices and the acceleration is zero on the edges.
- "smooth": s(u) = 10u^3 - 15u^4 + 6u^5 (quintic, minimum jerk): each edge is rest-to-rest, so
  position, velocity and acceleration are continuous; the peak speed is 15/8 of L_k / T_k.
The platform waits `hold` seconds at vertex 1, runs `repetitions` laps, then holds the last waypoint
with zero velocity. Before t = 0 it is at vertex 1 at rest too. phi is constant throughout.

A TimingLaw takes its fields as documented (trajectory_params checks them for the node and the offline
runner); the functions below refuse only what a TimingLaw alone cannot know (a law that does not fit the
path, a time that is not finite).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rrr3_trajectory.paths import Polygon

TIMING_LAWS: tuple[str, ...] = ("constant_speed", "smooth")
DEFAULT_SPEED = 0.05  # m/s: one lap of the default triangle (0.75 m) in 15 s


class TimingError(ValueError):
    """A timing law is invalid or does not fit the path (the message names the argument)."""


@dataclass(frozen=True)
class TimingLaw:
    """How a path is timed. Give `speed` (m/s, > 0) or `duration` (s per edge, > 0: one value, or one per
    edge; it wins over `speed`). With neither, speed = DEFAULT_SPEED. `kind` is one of TIMING_LAWS;
    `repetitions` (an int >= 1) laps, > 1 only on a closed path, after a `hold` (s, >= 0) at vertex 1.
    """

    kind: str = "constant_speed"
    speed: float | None = None
    duration: float | tuple[float, ...] | None = None
    repetitions: int = 1
    hold: float = 0.0

    def __post_init__(self) -> None:
        if self.duration is None:
            object.__setattr__(self, "speed", DEFAULT_SPEED if self.speed is None else float(self.speed))
        elif isinstance(self.duration, Sequence | np.ndarray):
            object.__setattr__(self, "duration", tuple(float(d) for d in self.duration))
        else:
            object.__setattr__(self, "duration", float(self.duration))


def edge_durations(path: Polygon, law: TimingLaw) -> np.ndarray:
    """T_k of each edge of one lap, (n_edges,) in s."""
    if law.repetitions > 1 and not path.closed:
        raise TimingError(
            f"'repetitions' = {law.repetitions} needs a closed path: an open one would jump from its last "
            "vertex back to its first"
        )
    if law.duration is None:
        return path.edge_lengths / law.speed
    if isinstance(law.duration, tuple):
        if len(law.duration) != path.n_edges:
            raise TimingError(f"'duration' has {len(law.duration)} values but the path has {path.n_edges} edges")
        return np.array(law.duration)
    return np.full(path.n_edges, law.duration)


def total_duration(path: Polygon, law: TimingLaw) -> float:
    """hold + repetitions x lap time, s: from then on the platform holds the last waypoint."""
    return law.hold + law.repetitions * float(np.sum(edge_durations(path, law)))


def vertex_times(path: Polygon, law: TimingLaw) -> np.ndarray:
    """Times at which the waypoints are reached, (repetitions x n_edges + 1,): hold, ..., total duration."""
    starts = np.concatenate(([0.0], np.cumsum(edge_durations(path, law))))
    laps = law.hold + starts[-1] * np.arange(law.repetitions)[:, None] + starts[None, :-1]
    return np.append(laps.ravel(), law.hold + law.repetitions * starts[-1])


def time_scaling(kind: str, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(s, ds/du, d2s/du2) of the law `kind` at the normalised edge time u in [0, 1]."""
    if kind == "constant_speed":
        return u, np.ones_like(u), np.zeros_like(u)
    if kind == "smooth":
        return (
            u**3 * (10.0 - 15.0 * u + 6.0 * u**2),
            30.0 * u**2 * (1.0 - u) ** 2,
            60.0 * u * (1.0 - u) * (1.0 - 2.0 * u),
        )
    raise TimingError(f"'kind' must be one of {list(TIMING_LAWS)}, got {kind!r}")


def platform_motion(path: Polygon, law: TimingLaw, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(pose, pose_dot, pose_ddot), each t.shape + (3,), of the platform at time(s) t (s)."""
    t = np.asarray(t, dtype=float)
    if not np.all(np.isfinite(t)):
        raise TimingError(f"'t' must be finite, got {t!r}")
    durations = edge_durations(path, law)
    starts = np.concatenate(([0.0], np.cumsum(durations)))
    lap = starts[-1]
    end = law.repetitions * lap
    tau = t - law.hold
    moving = ((tau >= 0.0) & (tau < end))[..., None]
    tau = np.clip(tau, 0.0, end)
    tl = tau - lap * np.minimum(np.floor(tau / lap), law.repetitions - 1)  # time into the current lap
    k = np.clip(np.searchsorted(starts, tl, side="right") - 1, 0, path.n_edges - 1)
    tk = durations[k]
    s, ds, dds = time_scaling(law.kind, np.clip((tl - starts[k]) / tk, 0.0, 1.0))
    d = path.edge_vectors[k]
    xy = path.waypoints[k] + s[..., None] * d
    zero = np.zeros((*t.shape, 1))
    pose = np.concatenate((xy, np.full_like(zero, path.phi)), axis=-1)
    pose_dot = np.concatenate((np.where(moving, (ds / tk)[..., None] * d, 0.0), zero), axis=-1)
    pose_ddot = np.concatenate((np.where(moving, (dds / tk**2)[..., None] * d, 0.0), zero), axis=-1)
    return pose, pose_dot, pose_ddot
