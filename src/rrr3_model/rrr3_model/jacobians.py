"""Velocity and acceleration maps of the 3-RRR manipulator and its singularity measures.

Differentiating the loop closure |B_i - A_i|^2 = l2^2 gives A xdot = B thetadot with
xdot = (xdot, ydot, phidot), d_i = B_i - A_i and
    A_i. = [d_i^T, (B_i - C) x d_i],   B = diag((A_i - O_i) x d_i)
(Gosselin & Angeles' parallel and serial Jacobians). det B = 0 is a serial singularity (a leg
stretched or folded), det A = 0 a parallel one (the platform gains a freedom).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from rrr3_model.kinematics import (
    DEFAULT_MODE,
    SingularityError,
    as_array,
    cross2,
    elbows,
    inverse_kinematics,
    perp,
    platform_joints,
)
from rrr3_model.params import RobotParams


@dataclass(frozen=True)
class LegGeometry:
    """Vectors of one configuration that every map below is built from (arrays (..., 3, 2))."""

    a: np.ndarray  # A_i - O_i, proximal link vector
    d: np.ndarray  # B_i - A_i, distal link vector
    b: np.ndarray  # B_i - C, platform centre to platform joint


def leg_geometry(robot: RobotParams, pose: np.ndarray, theta: np.ndarray) -> LegGeometry:
    a_pts = elbows(robot, theta)
    b_pts = platform_joints(robot, pose)
    return LegGeometry(a=a_pts - robot.base_joints, d=b_pts - a_pts, b=b_pts - pose[..., None, :2])


def jacobians(robot: RobotParams, pose: Any, theta: Any) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) with A xdot = B thetadot; A (..., 3, 3), B (..., 3, 3) diagonal."""
    pose = as_array("pose", pose, 3)
    theta = as_array("theta", theta, 3)
    g = leg_geometry(robot, pose, theta)
    return _a_matrix(g), _diag(cross2(g.a, g.d))


def _a_matrix(g: LegGeometry) -> np.ndarray:
    return np.concatenate((g.d, cross2(g.b, g.d)[..., None]), axis=-1)


def _diag(v: np.ndarray) -> np.ndarray:
    return v[..., :, None] * np.eye(3)


_PARALLEL_TOL = 1e-12  # homogeneous inverse condition number of A at which it is singular to round-off


def parallel_measure(robot: RobotParams, am: np.ndarray) -> np.ndarray:
    """sigma_min / sigma_max of A with rows scaled to unit distal links, rotation column / l3."""
    sv = np.linalg.svd(am / robot.l2 * np.array([1.0, 1.0, 1.0 / robot.l3]), compute_uv=False)
    return sv[..., -1] / sv[..., 0]


def check_parallel(robot: RobotParams, am: np.ndarray) -> None:
    if np.any(parallel_measure(robot, am) < _PARALLEL_TOL):
        raise SingularityError("parallel singularity: the parallel Jacobian A is singular at this configuration")


def _solve(m: np.ndarray, rhs: np.ndarray, what: str) -> np.ndarray:
    try:
        return np.linalg.solve(m, rhs)
    except np.linalg.LinAlgError:
        raise SingularityError(f"{what} is singular at this configuration") from None


def task_velocity(robot: RobotParams, pose: Any, theta: Any, theta_dot: Any) -> np.ndarray:
    """xdot = A^-1 B thetadot (forward velocity map)."""
    a, b = jacobians(robot, pose, theta)
    td = as_array("theta_dot", theta_dot, 3)
    check_parallel(robot, a)
    return _solve(a, (b @ td[..., None]), "the parallel Jacobian A")[..., 0]


def joint_velocity(robot: RobotParams, pose: Any, theta: Any, pose_dot: Any) -> np.ndarray:
    """thetadot = B^-1 A xdot (inverse velocity map)."""
    pose = as_array("pose", pose, 3)
    theta = as_array("theta", theta, 3)
    xd = as_array("pose_dot", pose_dot, 3)
    g = leg_geometry(robot, pose, theta)
    bd = cross2(g.a, g.d)
    _check_serial(bd, robot)
    return np.einsum("...ij,...j->...i", _a_matrix(g), xd) / bd


def _check_serial(bd: np.ndarray, robot: RobotParams) -> None:
    if np.any(np.abs(bd) < 1e-12 * robot.l1 * robot.l2):
        raise SingularityError("serial singularity: a leg is fully stretched or folded (det B = 0)")


def _bias(g: LegGeometry, pose_dot: np.ndarray, theta_dot: np.ndarray) -> np.ndarray:
    """b_i in B thetaddot = A xddot + b, from the second derivative of the loop closure."""
    phid = pose_dot[..., 2:3]
    bdot = pose_dot[..., None, :2] + phid[..., None] * perp(g.b)  # dB_i/dt
    adot = theta_dot[..., None] * perp(g.a)  # dA_i/dt
    ddot = bdot - adot
    return (
        -(phid**2) * np.sum(g.d * g.b, axis=-1)
        + theta_dot**2 * np.sum(g.d * g.a, axis=-1)
        + np.sum(ddot * ddot, axis=-1)
    )


def _motion(robot: RobotParams, pose: Any, theta: Any, rates: dict[str, Any]) -> tuple[LegGeometry, ...]:
    """The leg geometry at (pose, theta) and the checked rate arrays (the entry check of the two maps below)."""
    g = leg_geometry(robot, as_array("pose", pose, 3), as_array("theta", theta, 3))
    return (g, *(as_array(name, value, 3) for name, value in rates.items()))


def joint_acceleration(
    robot: RobotParams, pose: Any, theta: Any, pose_dot: Any, pose_ddot: Any
) -> tuple[np.ndarray, np.ndarray]:
    """(thetadot, thetaddot) for a task motion: B thetaddot = A xddot + b(x, xdot, thetadot)."""
    g, xd, xdd = _motion(robot, pose, theta, {"pose_dot": pose_dot, "pose_ddot": pose_ddot})
    bd = cross2(g.a, g.d)
    _check_serial(bd, robot)
    am = _a_matrix(g)
    td = np.einsum("...ij,...j->...i", am, xd) / bd
    tdd = (np.einsum("...ij,...j->...i", am, xdd) + _bias(g, xd, td)) / bd
    return td, tdd


def task_acceleration(
    robot: RobotParams, pose: Any, theta: Any, theta_dot: Any, theta_ddot: Any
) -> tuple[np.ndarray, np.ndarray]:
    """(xdot, xddot) for a joint motion: A xddot = B thetaddot - b."""
    g, td, tdd = _motion(robot, pose, theta, {"theta_dot": theta_dot, "theta_ddot": theta_ddot})
    am = _a_matrix(g)
    bd = cross2(g.a, g.d)
    check_parallel(robot, am)
    xd = _solve(am, (bd * td)[..., None], "the parallel Jacobian A")[..., 0]
    xdd = _solve(am, (bd * tdd - _bias(g, xd, td))[..., None], "the parallel Jacobian A")[..., 0]
    return xd, xdd


@dataclass(frozen=True)
class SingularityMeasures:
    """Both measures lie in [0, 1]; 0 is singular.

    parallel: inverse condition number sigma_min/sigma_max of A with rows scaled to unit distal
        links and the rotation column divided by l3 (dimensionally homogeneous).
    serial: min_i |sin(beta_i - theta_i)| = min_i |B_ii| / (l1 l2).
    """

    parallel: np.ndarray
    serial: np.ndarray
    det_a: np.ndarray
    det_b: np.ndarray

    @property
    def worst(self) -> np.ndarray:
        return np.minimum(self.parallel, self.serial)


def singularity_measures(robot: RobotParams, pose: Any, theta: Any) -> SingularityMeasures:
    pose = as_array("pose", pose, 3)
    theta = as_array("theta", theta, 3)
    g = leg_geometry(robot, pose, theta)
    am = _a_matrix(g)
    bd = cross2(g.a, g.d)
    return SingularityMeasures(
        parallel=parallel_measure(robot, am),
        serial=np.min(np.abs(bd), axis=-1) / (robot.l1 * robot.l2),
        det_a=np.linalg.det(am),
        det_b=np.prod(bd, axis=-1),
    )


class SingularPathError(SingularityError):
    """A path comes closer to a singularity than the margin allows."""


def check_path(
    robot: RobotParams, poses: Any, margin: float, mode: Any = DEFAULT_MODE
) -> SingularityMeasures:
    """Check every pose (n, 3) of a path: reachable (else UnreachablePoseError) and both measures >= margin.

    Returns the measures along the path; raises SingularPathError naming the first offending sample.
    """
    if not (0.0 <= margin < 1.0):
        raise ValueError(f"'margin' must lie in [0, 1), got {margin!r}")
    poses = as_array("poses", poses, 3).reshape(-1, 3)
    theta = inverse_kinematics(robot, poses, mode)
    m = singularity_measures(robot, poses, theta)
    for name, values in (("parallel", m.parallel), ("serial", m.serial)):
        low = np.flatnonzero(values < margin)
        if low.size:
            k = int(low[0])
            p = poses[k]
            raise SingularPathError(
                f"path sample {k} (x={p[0]:.4g}, y={p[1]:.4g}, phi={p[2]:.4g}) is too close to a {name} "
                f"singularity: measure {values[k]:.3g} < margin {margin:.3g}"
            )
    return m
