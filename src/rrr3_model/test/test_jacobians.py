"""Velocity and acceleration maps against finite differences of IK/FK; singularities and path checks."""

import numpy as np
import pytest
from model_cases import (
    centre,
    measures_at,
    parallel_singular_phi,
    singularity_free_radius,
    stretched_configuration,
    stretched_leg_pose,
)
from rrr3_model.jacobians import (
    SingularPathError,
    check_path,
    jacobians,
    joint_acceleration,
    joint_velocity,
    singularity_measures,
    task_acceleration,
    task_velocity,
)
from rrr3_model.kinematics import (
    DEFAULT_MODE,
    WORKING_MODES,
    UnreachablePoseError,
    forward_kinematics,
    inverse_kinematics,
)

H = 1e-6  # central-difference step (rad or m): truncation ~1e-12, round-off ~1e-10


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def fd_pose_wrt_theta(robot, theta, pose):
    """d pose / d theta (n, 3, 3) by central differences of branch-tracking FK."""
    cols = []
    for k in range(3):
        e = np.zeros(3)
        e[k] = H
        cols.append((forward_kinematics(robot, theta + e, pose) - forward_kinematics(robot, theta - e, pose)) / (2 * H))
    return np.stack(cols, axis=-1)


def fd_theta_wrt_pose(robot, pose):
    cols = []
    for k in range(3):
        e = np.zeros(3)
        e[k] = H
        cols.append((inverse_kinematics(robot, pose + e) - inverse_kinematics(robot, pose - e)) / (2 * H))
    return np.stack(cols, axis=-1)


def test_parallel_and_serial_jacobians_match_finite_differences(robot, poses):
    theta = inverse_kinematics(robot, poses)
    a, b = jacobians(robot, poses, theta)
    assert a.shape == b.shape == (len(poses), 3, 3)
    np.testing.assert_array_equal(b, b * np.eye(3))  # B is diagonal: leg i only sees theta_i
    dp_dth = fd_pose_wrt_theta(robot, theta, poses)
    dth_dp = fd_theta_wrt_pose(robot, poses)
    for k in range(len(poses)):
        assert rel_err(np.linalg.solve(a[k], b[k]), dp_dth[k]) < 1e-6
        assert rel_err(a[k] @ dp_dth[k], b[k]) < 1e-6  # A xdot = B thetadot
        assert rel_err(b[k] @ dth_dp[k], a[k]) < 1e-6


def test_velocity_maps_match_finite_differences(robot, poses):
    rng = np.random.default_rng(3)
    theta = inverse_kinematics(robot, poses)
    td = rng.uniform(-1.0, 1.0, poses.shape)
    xd = task_velocity(robot, poses, theta, td)
    fd_x = (forward_kinematics(robot, theta + H * td, poses) - forward_kinematics(robot, theta - H * td, poses)) / (
        2 * H
    )
    pd = rng.uniform(-0.3, 0.3, poses.shape)
    th_d = joint_velocity(robot, poses, theta, pd)
    fd_th = (inverse_kinematics(robot, poses + H * pd) - inverse_kinematics(robot, poses - H * pd)) / (2 * H)
    for k in range(len(poses)):
        assert rel_err(xd[k], fd_x[k]) < 1e-6
        assert rel_err(th_d[k], fd_th[k]) < 1e-6
    # the two maps are inverse to each other
    np.testing.assert_allclose(joint_velocity(robot, poses, theta, xd), td, rtol=1e-10, atol=1e-12)


def task_path(p0: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A smooth platform motion about p0: pose, velocity, acceleration at time t."""
    amp, w, ph = np.array([0.05, 0.04, 0.2]), np.array([3.0, 5.0, 2.0]), np.array([0.3, 1.1, -0.4])
    return (
        p0 + amp * np.sin(w * t + ph),
        amp * w * np.cos(w * t + ph),
        -amp * w**2 * np.sin(w * t + ph),
    )


def joint_rates_on_task_path(robot, p0: np.ndarray, t: float) -> np.ndarray:
    pose, xd, _ = task_path(p0, t)
    return joint_velocity(robot, pose, inverse_kinematics(robot, pose), xd)


def test_joint_acceleration_matches_finite_differences_of_velocity(robot, poses):
    h = 1e-5
    for p0 in poses:
        for t in (0.0, 0.4):
            pose, xd, xdd = task_path(p0, t)
            theta = inverse_kinematics(robot, pose)
            td, tdd = joint_acceleration(robot, pose, theta, xd, xdd)
            np.testing.assert_allclose(td, joint_velocity(robot, pose, theta, xd), rtol=1e-12, atol=1e-14)
            fd = (joint_rates_on_task_path(robot, p0, t + h) - joint_rates_on_task_path(robot, p0, t - h)) / (2 * h)
            assert rel_err(tdd, fd) < 1e-6


def joint_path(th0: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A smooth joint motion about th0: theta, thetadot, thetaddot at time t."""
    amp, w = np.array([0.1, -0.08, 0.12]), np.array([4.0, 3.0, 5.0])
    return th0 + amp * np.sin(w * t), amp * w * np.cos(w * t), -amp * w**2 * np.sin(w * t)


def pose_rates_on_joint_path(robot, p0: np.ndarray, t: float) -> np.ndarray:
    th, thd, _ = joint_path(inverse_kinematics(robot, p0), t)
    return task_velocity(robot, forward_kinematics(robot, th, p0), th, thd)


def test_task_acceleration_matches_finite_differences_of_velocity(robot, poses):
    h, t = 1e-5, 0.3
    for p0 in poses:
        th, thd, thdd = joint_path(inverse_kinematics(robot, p0), t)
        pose = forward_kinematics(robot, th, p0)
        xd, xdd = task_acceleration(robot, pose, th, thd, thdd)
        np.testing.assert_allclose(xd, pose_rates_on_joint_path(robot, p0, t), rtol=1e-12, atol=1e-14)
        fd = (pose_rates_on_joint_path(robot, p0, t + h) - pose_rates_on_joint_path(robot, p0, t - h)) / (2 * h)
        assert rel_err(xdd, fd) < 1e-6
        # joint_acceleration inverts it
        np.testing.assert_allclose(joint_acceleration(robot, pose, th, xd, xdd)[1], thdd, rtol=1e-9, atol=1e-10)


def test_measures_in_unit_interval_and_large_at_the_centre(robot, grid):
    theta = inverse_kinematics(robot, grid)
    m = singularity_measures(robot, grid, theta)
    for v in (m.parallel, m.serial, m.worst):
        assert v.shape == (len(grid),)
        assert np.all((v >= 0.0) & (v <= 1.0))
    at_centre = measures_at(robot, [*centre(robot), 0.0])
    assert at_centre.worst > 10 * 0.05  # far from both singularities at the middle of the workspace


def test_serial_measure_vanishes_at_a_stretched_leg(robot):
    stretches = 1.0 - np.logspace(-2, -10, 9)
    p = np.array([stretched_leg_pose(robot, s) for s in stretches])
    m = singularity_measures(robot, p, inverse_kinematics(robot, p))
    assert np.all(np.diff(m.serial) < 0.0)  # monotonically towards zero
    assert m.serial[-1] < 1e-4 and np.all(m.parallel > 0.05)
    assert np.all(np.diff(np.abs(m.det_b)) < 0.0)
    pose, theta = stretched_configuration(robot)
    exact = singularity_measures(robot, pose, theta)
    assert exact.serial < 1e-12 and abs(exact.det_b) < 1e-12
    assert exact.parallel > 0.05


def distal_lines_miss(robot, pose, theta):
    """Distance of distal line 3 from the intersection of distal lines 1 and 2, and that intersection."""
    a = robot.base_joints + robot.l1 * np.stack((np.cos(theta), np.sin(theta)), axis=-1)
    ang = pose[2] + robot.platform_joint_angles
    b = pose[:2] - robot.l3 * np.stack((np.cos(ang), np.sin(ang)), axis=-1)
    n = np.stack((-(b - a)[:, 1], (b - a)[:, 0]), axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    point = np.linalg.solve(n[:2], np.sum(n[:2] * a[:2], axis=-1))
    return abs(float(n[2] @ (point - a[2]))), point


def test_parallel_measure_vanishes_where_distal_links_meet(robot):
    phi_s = parallel_singular_phi(robot)
    pose = np.array([*centre(robot), phi_s])
    theta = inverse_kinematics(robot, pose)
    m = singularity_measures(robot, pose, theta)
    assert m.parallel < 1e-12 and m.serial > 0.05
    a, _ = jacobians(robot, pose, theta)
    assert abs(m.det_a) < 1e-12 * np.prod(np.linalg.norm(a, axis=-1))
    # Gosselin & Angeles: at a parallel singularity the three distal link lines are concurrent
    miss, point = distal_lines_miss(robot, pose, theta)
    assert miss < 1e-12
    np.testing.assert_allclose(point, pose[:2], atol=1e-9)  # here they meet at the platform centre
    # away from it the lines miss each other and the measure grows linearly with the distance
    off = pose + np.array([0.0, 0.0, 0.05])
    assert distal_lines_miss(robot, off, inverse_kinematics(robot, off))[0] > 1e-3
    near = [measures_at(robot, pose + np.array([0.0, 0.0, d])).parallel for d in (1e-3, 1e-4, -1e-4)]
    assert near[1] / near[0] == pytest.approx(0.1, rel=0.05)
    assert near[2] == pytest.approx(near[1], rel=0.05)


def test_check_path_refuses_a_path_through_a_parallel_singularity(robot):
    phi_s = parallel_singular_phi(robot)
    phis = np.linspace(phi_s + 0.3, phi_s - 0.3, 61)
    path = np.stack((np.full_like(phis, centre(robot)[0]), np.full_like(phis, centre(robot)[1]), phis), axis=-1)
    with pytest.raises(SingularPathError, match="parallel singularity") as err:
        check_path(robot, path, margin=0.05)
    k = int(str(err.value).split("path sample ")[1].split(" ")[0])
    assert 0 < k < 30  # the first sample below the margin, before the crossing at index 30
    assert measures_at(robot, path[k]).parallel < 0.05 <= measures_at(robot, path[k - 1]).parallel


def test_check_path_refuses_a_path_to_a_stretched_leg(robot):
    path = np.array([stretched_leg_pose(robot, s) for s in np.linspace(0.9, 1.0 - 1e-9, 30)])
    with pytest.raises(SingularPathError, match="serial singularity"):
        check_path(robot, path, margin=0.05)


def test_check_path_passes_a_safe_triangle(robot):
    c = centre(robot)
    corners = c + 0.12 * np.array([[np.cos(a), np.sin(a)] for a in (-np.pi / 2, np.pi / 6, 5 * np.pi / 6)])
    s = np.linspace(0.0, 1.0, 50)[:, None]
    xy = np.concatenate([corners[i] + s * (corners[(i + 1) % 3] - corners[i]) for i in range(3)])
    path = np.concatenate((xy, np.zeros((len(xy), 1))), axis=-1)
    m = check_path(robot, path, margin=0.2)
    assert m.worst.shape == (len(path),)
    assert np.all(m.worst >= 0.2)
    with pytest.raises(SingularPathError):  # the same path with a demand it cannot meet
        check_path(robot, path, margin=0.99)


def test_check_path_bad_input(robot):
    path = np.array([[*centre(robot), 0.0]])
    for margin in (-0.1, 1.0, np.nan):
        with pytest.raises(ValueError, match="'margin'"):
            check_path(robot, path, margin=margin)
    with pytest.raises(ValueError, match="'poses'"):
        check_path(robot, path[:, :2], margin=0.1)
    with pytest.raises(UnreachablePoseError, match="leg"):
        check_path(robot, np.array([[*centre(robot), 0.0], [2.0, 2.0, 0.0]]), margin=0.1)


@pytest.mark.parametrize("phi", [-0.3, 0.0, 0.3])
def test_default_mode_has_the_largest_singularity_free_disc(robot, phi):
    # README claim: DEFAULT_MODE keeps the largest disc about the workspace centre free of both singularities
    radius = {m: singularity_free_radius(robot, phi, 0.1, m, step=0.01) for m in WORKING_MODES}
    mirror = tuple(-s for s in DEFAULT_MODE)
    mixed = [m for m in WORKING_MODES if m not in (DEFAULT_MODE, mirror)]
    assert radius[DEFAULT_MODE] > max(radius[m] for m in mixed) + 0.05
    assert radius[DEFAULT_MODE] >= 0.25  # room for the paper's paths about the centre
