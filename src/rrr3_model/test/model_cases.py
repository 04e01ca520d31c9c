"""Test configurations of the 3-RRR model: workspace grids, random safe poses, constructed singularities.

Reachability is decided here from the geometry (|O_i B_i| <= l1 + l2), not by calling the model.
"""

from __future__ import annotations

import numpy as np
from rrr3_model.jacobians import SingularityMeasures, singularity_measures
from rrr3_model.kinematics import DEFAULT_MODE, WorkingMode, inverse_kinematics
from rrr3_model.params import RobotParams


def wrap(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to (-pi, pi]."""
    return np.angle(np.exp(1j * np.asarray(a)))


def centre(robot: RobotParams) -> np.ndarray:
    """Centroid of the base joints, the middle of the workspace."""
    return robot.base_joints.mean(axis=0)


def leg_reach(robot: RobotParams, poses: np.ndarray) -> np.ndarray:
    """|O_i B_i| (..., 3) with B_i = C - l3 u(phi + platform_joint_angles[i]), from eq. 4-6."""
    ang = poses[..., None, 2] + robot.platform_joint_angles
    bx = poses[..., None, 0] - robot.l3 * np.cos(ang) - robot.base_joints[:, 0]
    by = poses[..., None, 1] - robot.l3 * np.sin(ang) - robot.base_joints[:, 1]
    return np.hypot(bx, by)


def reachable(robot: RobotParams, poses: np.ndarray) -> np.ndarray:
    """True where every leg reaches its platform joint (strictly, so the IK is not at a stretched leg)."""
    r = leg_reach(robot, poses)
    return np.all((r > abs(robot.l1 - robot.l2)) & (r < robot.l1 + robot.l2), axis=-1)


def workspace_grid(
    robot: RobotParams, step: float, phis: tuple[float, ...], margin: float, mode: WorkingMode = DEFAULT_MODE
) -> np.ndarray:
    """Poses (n, 3) of an x-y grid at each phi where `mode` is reachable with both singularity measures >= margin."""
    lo = robot.base_joints.min(axis=0) - robot.l3
    hi = robot.base_joints.max(axis=0) + robot.l3
    xs, ys = np.arange(lo[0], hi[0], step), np.arange(lo[1], hi[1], step)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    out = []
    for phi in phis:
        p = np.stack((gx.ravel(), gy.ravel(), np.full(gx.size, phi)), axis=-1)
        p = p[reachable(robot, p)]
        m = singularity_measures(robot, p, inverse_kinematics(robot, p, mode))
        out.append(p[m.worst >= margin])
    return np.concatenate(out)


def safe_poses(robot: RobotParams, n: int, rng: np.random.Generator, margin: float) -> np.ndarray:
    """n random poses within 0.25 m of the centre, |phi| <= 0.3, default mode, both measures >= margin."""
    found: list[np.ndarray] = []
    while len(found) < n:
        p = np.concatenate((centre(robot) + rng.uniform(-0.25, 0.25, 2), rng.uniform(-0.3, 0.3, 1)))
        if reachable(robot, p[None])[0]:
            m = singularity_measures(robot, p, inverse_kinematics(robot, p))
            if m.worst >= margin:
                found.append(p)
    return np.array(found)


def stretched_leg_pose(robot: RobotParams, stretch: float) -> np.ndarray:
    """Pose with |O_1 B_1| = stretch (l1 + l2), leg 1 pointing at the workspace centre, phi = 0.

    stretch = 1 is a serial singularity of leg 1 (B_11 = 0); legs 2 and 3 stay well inside their reach.
    """
    c = centre(robot) - robot.base_joints[0]
    gamma = np.arctan2(c[1], c[0])
    b1 = robot.base_joints[0] + stretch * (robot.l1 + robot.l2) * np.array([np.cos(gamma), np.sin(gamma)])
    a1 = robot.platform_joint_angles[0]
    return np.array([b1[0] + robot.l3 * np.cos(a1), b1[1] + robot.l3 * np.sin(a1), 0.0])


def parallel_singular_phi(robot: RobotParams, lo: float = -0.79, hi: float = -0.78) -> float:
    """phi at the workspace centre where det A changes sign between lo and hi (default mode), by bisection."""

    def det_a(phi: float) -> float:
        p = np.array([*centre(robot), phi])
        return float(singularity_measures(robot, p, inverse_kinematics(robot, p)).det_a)

    f_lo = det_a(lo)
    if f_lo * det_a(hi) >= 0.0:
        raise AssertionError(f"det A does not change sign between phi = {lo} and {hi}")
    while True:
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            return mid
        f_mid = det_a(mid)
        if f_mid == 0.0:
            return mid
        if (f_mid < 0.0) == (f_lo < 0.0):
            lo, f_lo = mid, f_mid
        else:
            hi = mid


def singularity_free_radius(
    robot: RobotParams, phi: float, margin: float, mode: WorkingMode, step: float = 0.005
) -> float:
    """Radius of the largest disc about the workspace centre (at platform angle phi) in which `mode` is
    reachable and both singularity measures stay >= margin (sampled every `step` m, 2 degrees)."""
    radii = np.arange(0.0, robot.l1 + robot.l2, step)
    ang = np.linspace(0.0, 2.0 * np.pi, 180, endpoint=False)
    rr, aa = np.meshgrid(radii, ang, indexing="ij")
    c = centre(robot)
    p = np.stack((c[0] + rr * np.cos(aa), c[1] + rr * np.sin(aa), np.full(rr.shape, phi)), axis=-1).reshape(-1, 3)
    worst = np.zeros(len(p))
    ok = reachable(robot, p)
    worst[ok] = singularity_measures(robot, p[ok], inverse_kinematics(robot, p[ok], mode)).worst
    bad_circle = np.flatnonzero(worst.reshape(rr.shape).min(axis=1) < margin)
    first_bad = int(bad_circle[0]) if bad_circle.size else len(radii)
    return float(radii[first_bad - 1]) if first_bad > 0 else 0.0


def measures_at(robot: RobotParams, pose: np.ndarray, mode: WorkingMode = DEFAULT_MODE) -> SingularityMeasures:
    """Singularity measures at a pose in a working mode (the IK supplies theta)."""
    pose = np.asarray(pose, dtype=float)
    return singularity_measures(robot, pose, inverse_kinematics(robot, pose, mode))


def stretched_configuration(robot: RobotParams) -> tuple[np.ndarray, np.ndarray]:
    """(pose, theta) with leg 1 exactly stretched (theta_1 along O_1 B_1, a serial singularity), legs 2, 3 by IK.

    The IK itself refuses |O_1 B_1| = l1 + l2 to round-off, so theta_1 is set from the geometry.
    """
    pose = stretched_leg_pose(robot, 1.0)
    theta = inverse_kinematics(robot, stretched_leg_pose(robot, 1.0 - 1e-12))
    a1 = robot.platform_joint_angles[0]
    b1 = pose[:2] - robot.l3 * np.array([np.cos(a1), np.sin(a1)]) - robot.base_joints[0]
    theta[0] = np.arctan2(b1[1], b1[0])
    return pose, theta
