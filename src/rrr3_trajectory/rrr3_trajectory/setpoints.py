"""Joint setpoints (q, qd, qdd) of the actuated joints for a timed platform path.

q = IK(pose) (eq. 1-7) in a fixed working mode; qd, qdd from the differentiated loop closure
(B qd = A pose_dot, B qdd = A pose_ddot + b), so the setpoints are exact, not finite differences.
The whole path is checked once, at construction, against reachability and the singularity margin.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from rrr3_model.jacobians import SingularityMeasures, check_path, joint_acceleration
from rrr3_model.kinematics import (
    DEFAULT_MODE,
    SingularityError,
    UnreachablePoseError,
    check_mode,
    inverse_kinematics,
)
from rrr3_model.params import RobotParams

from rrr3_trajectory.paths import Polygon
from rrr3_trajectory.timing import TimingLaw, platform_motion, total_duration

CHECK_STEP = 1e-3  # m, spacing of the poses checked along the path


class PathRejectedError(ValueError):
    """The path leaves the workspace or comes too close to a singularity.

    Attributes: `check` ("reachability", "parallel singularity margin" or "serial singularity margin"),
    `sample` (index of the first offending pose in the dense check), `pose` (x, y, phi) and `arc`
    (its distance along the path from vertex 1, m).
    """

    def __init__(self, message: str, check: str, sample: int, pose: np.ndarray, arc: float) -> None:
        super().__init__(message)
        self.check = check
        self.sample = sample
        self.pose = pose
        self.arc = arc


class UnreachablePathError(PathRejectedError, UnreachablePoseError):
    """A pose of the path is outside the workspace of some leg."""


class SingularPathError(PathRejectedError, SingularityError):
    """A pose of the path has a singularity measure below the margin."""


@dataclass(frozen=True)
class JointSetpoints:
    """Setpoints at time(s) t: arrays (3,) for one time, (k, 3) for k times (t then (k,)).

    q (rad), qd (rad/s), qdd (rad/s^2) of the actuated joints; pose = (x, y, phi), pose_dot of the platform.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    pose: np.ndarray
    pose_dot: np.ndarray


class TrajectoryGenerator:
    """Joint setpoints for `path` timed by `timing`, in working `mode`, refused unless safe at construction.

    Raises UnreachablePathError or SingularPathError (both PathRejectedError, a ValueError) naming the
    first pose of the path, sampled every `check_step` m, that is out of reach or has a parallel or serial
    singularity measure (rrr3_model.jacobians.singularity_measures) below `margin`.
    """

    def __init__(
        self,
        robot: RobotParams,
        path: Polygon,
        timing: TimingLaw,
        mode: Any = DEFAULT_MODE,
        margin: float = 0.1,
        check_step: float = CHECK_STEP,
    ) -> None:
        if not isinstance(path, Polygon):
            raise TypeError(f"'path' must be a Polygon, got {type(path).__name__}")
        if not isinstance(timing, TimingLaw):
            raise TypeError(f"'timing' must be a TimingLaw, got {type(timing).__name__}")
        self.robot = robot
        self.path = path
        self.timing = timing
        self.mode: tuple[int, int, int] = tuple(int(s) for s in check_mode(mode))  # type: ignore[assignment]
        self.margin = _margin(margin)
        self.duration = total_duration(path, timing)
        self.measures = _check(robot, path, self.mode, self.margin, check_step)

    def done(self, t: float) -> bool:
        """True from the end of the last lap on (the setpoints then hold the last waypoint)."""
        return bool(t >= self.duration)

    def sample(self, t: float) -> JointSetpoints:
        """Setpoints at one time t (s); arrays (3,)."""
        ts = np.asarray(t, dtype=float)
        if ts.ndim != 0:
            raise ValueError(f"'t' must be a scalar time, got shape {ts.shape} (use sample_many)")
        return self._at(ts)

    def sample_many(self, ts: Any) -> JointSetpoints:
        """Setpoints at times ts (k,) in s; arrays (k, 3)."""
        ts = np.asarray(ts, dtype=float)
        if ts.ndim != 1:
            raise ValueError(f"'ts' must be a 1-D array of times, got shape {ts.shape}")
        return self._at(ts)

    def _at(self, ts: np.ndarray) -> JointSetpoints:
        pose, pose_dot, pose_ddot = platform_motion(self.path, self.timing, ts)
        q = inverse_kinematics(self.robot, pose, self.mode)
        qd, qdd = joint_acceleration(self.robot, pose, q, pose_dot, pose_ddot)
        return JointSetpoints(t=ts, q=q, qd=qd, qdd=qdd, pose=pose, pose_dot=pose_dot)


def _check(
    robot: RobotParams, path: Polygon, mode: tuple[int, int, int], margin: float, step: float
) -> SingularityMeasures:
    """Measures along the path sampled every `step` m; raises PathRejectedError at the first bad pose."""
    poses, arcs = path.sample(step)
    try:
        measures = check_path(robot, poses, 0.0, mode)  # margin 0: only reachability; the margin is applied below
    except UnreachablePoseError as exc:
        k = next(k for k, pose in enumerate(poses) if not _reachable(robot, pose, mode))
        raise UnreachablePathError(
            f"path refused (reachability): {_where(path, poses, arcs, k)} is out of reach: {exc}",
            "reachability",
            k,
            poses[k],
            float(arcs[k]),
        ) from None
    for name, values in (("parallel", measures.parallel), ("serial", measures.serial)):
        low = np.flatnonzero(values < margin)
        if low.size:
            k = int(low[0])
            raise SingularPathError(
                f"path refused ({name} singularity margin): {_where(path, poses, arcs, k)} has {name} "
                f"singularity measure {values[k]:.3g} < margin {margin:.3g} (working mode {mode})",
                f"{name} singularity margin",
                k,
                poses[k],
                float(arcs[k]),
            )
    return measures


def _margin(margin: Any) -> float:
    if isinstance(margin, bool) or not isinstance(margin, (int, float, np.integer, np.floating)):
        raise ValueError(f"'margin' must be a number in [0, 1), got {margin!r}")
    if not (0.0 <= margin < 1.0):
        raise ValueError(f"'margin' must lie in [0, 1), got {margin!r}")
    return float(margin)


def _reachable(robot: RobotParams, pose: np.ndarray, mode: tuple[int, int, int]) -> bool:
    try:
        inverse_kinematics(robot, pose, mode)
    except UnreachablePoseError:
        return False
    return True


def _where(path: Polygon, poses: np.ndarray, arcs: np.ndarray, k: int) -> str:
    edge = min(int(np.searchsorted(np.cumsum(path.edge_lengths), arcs[k], side="right")), path.n_edges - 1)
    x, y, phi = poses[k]
    end = (edge + 1) % len(path.vertices) + 1
    return (
        f"sample {k} (x={x:.4g} m, y={y:.4g} m, phi={phi:.4g} rad) on edge {edge + 1} "
        f"(vertex {edge + 1} -> vertex {end}, {arcs[k]:.4g} m along the path)"
    )
