"""Inverse and forward kinematics of the 3-RRR manipulator (paper Section II).

Conventions (see the package README):
- pose = (x, y, phi): platform centre C and orientation; theta = the three actuated angles, each
  measured from the world x axis, counter-clockwise positive.
- Leg i: base joint O_i, elbow A_i = O_i + l1 u(theta_i), platform joint B_i = C - l3 u(phi_i) with
  phi_i = phi + platform_joint_angles[i] (eq. 4-6); |B_i - A_i| = l2 closes the loop.
- Working mode: a sign per leg, theta_i = alpha_i + s_i psi_i (eq. 1, with the printed '=' read as '+/-').
All functions accept a leading batch axis: pose (..., 3) -> theta (..., 3).
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np

from rrr3_model.params import RobotParams

WorkingMode = tuple[int, int, int]
WORKING_MODES: tuple[WorkingMode, ...] = tuple(itertools.product((1, -1), repeat=3))  # type: ignore[assignment]
# All elbows on the counter-clockwise side of O_i -> B_i: far from both singularity types over the
# paper's paths (see README "working mode").
DEFAULT_MODE: WorkingMode = (1, 1, 1)

_LOOP_TOL = 1e-12  # m^2, residual of |B_i - A_i|^2 - l2^2 accepted as closed


class KinematicsError(ValueError):
    """Base class of the kinematics errors."""


class UnreachablePoseError(KinematicsError):
    """A leg cannot reach the platform joint asked of it."""


class SingularityError(KinematicsError):
    """A configuration at (or too close to) a serial or parallel singularity."""


def as_array(name: str, value: Any, last: int) -> np.ndarray:
    """A float array whose last axis has length `last`, all finite; else a ValueError naming `name`."""
    a = np.asarray(value, dtype=float)
    if a.ndim == 0 or a.shape[-1] != last:
        raise ValueError(f"'{name}' must have shape (..., {last}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"'{name}' contains NaN or infinite values: {value!r}")
    return a


def check_mode(mode: Any) -> np.ndarray:
    """The working mode as a float array of three signs."""
    m = tuple(np.ravel(mode).tolist()) if np.size(mode) == 3 else ()  # floats too: 1.5 must not pass as 1
    if m not in WORKING_MODES:
        raise ValueError(f"working mode must be three signs +1/-1, got {mode!r}")
    return np.asarray(m, dtype=float)


def unit(angle: np.ndarray) -> np.ndarray:
    """u(a) = (cos a, sin a) on a new last axis."""
    return np.stack((np.cos(angle), np.sin(angle)), axis=-1)


def cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z component of the planar cross product a x b."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def perp(a: np.ndarray) -> np.ndarray:
    """E a: a rotated by +90 degrees (d/dt u(a) = a_dot E u(a))."""
    return np.stack((-a[..., 1], a[..., 0]), axis=-1)


def platform_joints(robot: RobotParams, pose: np.ndarray) -> np.ndarray:
    """B_i = C - l3 u(phi + platform_joint_angles[i]) (eq. 4-6), shape (..., 3, 2)."""
    phi_i = pose[..., 2:3] + robot.platform_joint_angles
    return pose[..., None, :2] - robot.l3 * unit(phi_i)


def elbows(robot: RobotParams, theta: np.ndarray) -> np.ndarray:
    """A_i = O_i + l1 u(theta_i), shape (..., 3, 2)."""
    return robot.base_joints + robot.l1 * unit(theta)


def _nominal_directions(robot: RobotParams) -> np.ndarray:
    """Angle of O_i -> base centroid: the branch cut of alpha_i points away from the workspace."""
    v = robot.base_joints.mean(axis=0) - robot.base_joints
    return np.arctan2(v[:, 1], v[:, 0])


def inverse_kinematics(robot: RobotParams, pose: Any, mode: Any = DEFAULT_MODE) -> np.ndarray:
    """Actuated angles theta (..., 3) for a platform pose (..., 3) in a working mode (eq. 1-7).

    alpha_i is the direction of O_i -> B_i (eq. 2, printed with atan2's arguments swapped) and
    psi_i the elbow angle from the cosine rule (eq. 3). Angles are continuous across the workspace:
    alpha_i lies within pi of the direction from O_i to the base centroid.
    Raises UnreachablePoseError naming the leg when |l1 - l2| <= |O_i B_i| <= l1 + l2 fails.
    """
    pose = as_array("pose", pose, 3)
    signs = check_mode(mode)
    v = platform_joints(robot, pose) - robot.base_joints  # (x_2i, y_2i), eq. 4-5
    r = np.hypot(v[..., 0], v[..., 1])
    nom = _nominal_directions(robot)
    n = unit(nom)
    alpha = nom + np.arctan2(cross2(n, v), np.sum(n * v, axis=-1))  # eq. 2
    with np.errstate(divide="ignore", invalid="ignore"):
        c = (robot.l1**2 - robot.l2**2 + r**2) / (2.0 * robot.l1 * r)  # eq. 3
    bad = ~(np.abs(c) <= 1.0)
    if np.any(bad):
        idx = np.argwhere(bad)[0]
        leg = int(idx[-1])
        p = pose[tuple(idx[:-1])]
        raise UnreachablePoseError(
            f"leg {leg + 1} cannot reach pose (x={p[0]:.6g}, y={p[1]:.6g}, phi={p[2]:.6g}): "
            f"|O{leg + 1}B{leg + 1}| = {r[tuple(idx)]:.6g} m is outside "
            f"[{abs(robot.l1 - robot.l2):.6g}, {robot.l1 + robot.l2:.6g}] m"
        )
    return alpha + signs * np.arccos(c)  # eq. 1


def distal_angles(robot: RobotParams, pose: Any, theta: Any) -> np.ndarray:
    """Absolute angles beta_i of the distal links (A_i -> B_i), shape (..., 3)."""
    pose = as_array("pose", pose, 3)
    theta = as_array("theta", theta, 3)
    d = platform_joints(robot, pose) - elbows(robot, theta)
    return np.arctan2(d[..., 1], d[..., 0])


def passive_angles(robot: RobotParams, pose: Any, theta: Any) -> tuple[np.ndarray, np.ndarray]:
    """Relative passive joint angles (elbow beta_i - theta_i, platform joint phi_i - beta_i), wrapped to (-pi, pi]."""
    pose = as_array("pose", pose, 3)
    theta = as_array("theta", theta, 3)
    beta = distal_angles(robot, pose, theta)
    phi_i = pose[..., 2:3] + robot.platform_joint_angles
    return _wrap(beta - theta), _wrap(phi_i - beta)


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * a))


def loop_closure(robot: RobotParams, pose: Any, theta: Any) -> np.ndarray:
    """Residuals |B_i - A_i|^2 - l2^2 (m^2), shape (..., 3); zero on an assembled mechanism."""
    pose = as_array("pose", pose, 3)
    theta = as_array("theta", theta, 3)
    d = platform_joints(robot, pose) - elbows(robot, theta)
    return np.sum(d * d, axis=-1) - robot.l2**2


def _newton_pose(robot: RobotParams, theta: np.ndarray, guess: np.ndarray, tol: float, iters: int) -> np.ndarray:
    """Newton on the loop closure in the pose: dF/dpose = 2 A (the parallel Jacobian)."""
    a_pts = elbows(robot, theta)
    pose = guess.copy()
    for _ in range(iters):
        b_pts = platform_joints(robot, pose)
        d = b_pts - a_pts
        f = 0.5 * (np.sum(d * d, axis=-1) - robot.l2**2)
        if np.all(np.abs(f) < tol):
            return pose
        jac = np.concatenate((d, cross2(b_pts - pose[..., None, :2], d)[..., None]), axis=-1)
        pose = pose - np.linalg.solve(jac, f[..., None])[..., 0]
    b_pts = platform_joints(robot, pose)
    d = b_pts - a_pts
    if np.all(np.abs(0.5 * (np.sum(d * d, axis=-1) - robot.l2**2)) < tol):
        return pose
    raise SingularityError(
        "forward kinematics did not converge from the previous pose: the mechanism is at or near a "
        "parallel singularity (or the step was too large to track its assembly mode)"
    )


def forward_kinematics(
    robot: RobotParams, theta: Any, guess: Any, tol: float = 1e-14, iters: int = 30
) -> np.ndarray:
    """The pose of the assembly mode nearest `guess` (branch tracking for simulation), shape like theta.

    Newton's method on the loop closure equations started at `guess` (eq. 16 in the pose).
    Raises SingularityError when it does not converge.
    """
    theta = as_array("theta", theta, 3)
    guess = as_array("guess", guess, 3)
    try:
        return _newton_pose(robot, theta, np.broadcast_to(guess, theta.shape).astype(float), tol, iters)
    except np.linalg.LinAlgError:
        raise SingularityError("forward kinematics met a singular parallel Jacobian") from None


def _circumcentre_terms(robot: RobotParams, theta: np.ndarray, phi: np.ndarray) -> tuple[np.ndarray, ...]:
    """For platform angles phi: P_i = A_i + l3 u(phi_i), C = N / D (Cramer) equidistant from the P_i."""
    p = elbows(robot, theta)[None] + robot.l3 * unit(phi[:, None] + robot.platform_joint_angles)
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    sq = np.sum(p * p, axis=-1)
    r1, r2 = 0.5 * (sq[:, 1] - sq[:, 0]), 0.5 * (sq[:, 2] - sq[:, 0])
    den = cross2(e1, e2)
    num = np.stack((r1 * e2[:, 1] - r2 * e1[:, 1], e1[:, 0] * r2 - e2[:, 0] * r1), axis=-1)
    return num, den, p


def forward_kinematics_all(robot: RobotParams, theta: Any) -> np.ndarray:
    """Every assembly mode for one theta (3,): an array (k, 3) of poses, k <= 6 (Gosselin & Angeles).

    For a platform angle phi the centre C is the circumcentre of P_i = A_i + l3 u(phi_i), and the
    mechanism closes when that circumradius equals l2. Clearing the denominator gives
    g(phi) = |N - D P_1|^2 - l2^2 D^2, a trigonometric polynomial of order 6 in phi: its roots are the
    unit-circle roots of a degree-12 polynomial in z = exp(i phi). Each root is polished by Newton on
    the full loop closure and kept when it closes to 1e-12 m^2; duplicates are merged.
    """
    theta = as_array("theta", theta, 3)
    if theta.shape != (3,):
        raise ValueError(f"'theta' must have shape (3,), got {theta.shape}")
    n = 32  # samples of an order-6 trigonometric polynomial: exact Fourier coefficients
    phi = 2.0 * np.pi * np.arange(n) / n
    num, den, p = _circumcentre_terms(robot, theta, phi)
    g = np.sum((num - den[:, None] * p[:, 0]) ** 2, axis=-1) - robot.l2**2 * den**2
    c = np.fft.fft(g) / n  # g(phi) = sum_k c_k exp(i k phi)
    order = 6
    coeffs = np.array([c[k % n] for k in range(order, -order - 1, -1)])  # z^6 g(z), highest power first
    scale = np.max(np.abs(coeffs))
    if scale == 0.0:
        return np.zeros((0, 3))
    roots = np.roots(coeffs / scale)
    cand = np.angle(roots[np.abs(np.abs(roots) - 1.0) < 1e-4])
    poses: list[np.ndarray] = []
    for ph in cand:
        nm, dn, _ = _circumcentre_terms(robot, theta, np.array([ph]))
        if abs(dn[0]) < 1e-12:
            continue
        guess = np.array([nm[0, 0] / dn[0], nm[0, 1] / dn[0], ph])
        try:
            pose = _newton_pose(robot, theta, guess, 1e-15, 30)
        except (SingularityError, np.linalg.LinAlgError):
            continue
        if np.max(np.abs(loop_closure(robot, pose, theta))) > _LOOP_TOL:
            continue
        pose[2] = _wrap(pose[2])
        if all(np.max(np.abs(pose - q)) > 1e-7 for q in poses):
            poses.append(pose)
    return np.array(poses).reshape(-1, 3)
