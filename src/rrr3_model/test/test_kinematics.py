"""Inverse and forward kinematics (paper Section II): round trips, assembly and working modes, bad input."""

import numpy as np
import pytest
from model_cases import centre, leg_reach, reachable, workspace_grid, wrap
from rrr3_model.kinematics import (
    DEFAULT_MODE,
    WORKING_MODES,
    UnreachablePoseError,
    distal_angles,
    forward_kinematics,
    forward_kinematics_all,
    inverse_kinematics,
    loop_closure,
    passive_angles,
)


def pose_error(found: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Max-norm distance of poses, the angle compared modulo 2 pi."""
    d = np.abs(found - pose)
    d[..., 2] = np.abs(wrap(found[..., 2] - pose[..., 2]))
    return d.max(axis=-1)


def test_grid_covers_the_workspace(robot, grid):
    # the round trip below is only as good as its grid: thousands of poses at each phi, spread over the workspace
    for phi in (-0.3, 0.0, 0.3):
        at = grid[grid[:, 2] == phi]
        assert len(at) > 1500
        assert np.ptp(at[:, 0]) > 0.8 and np.ptp(at[:, 1]) > 0.6
        assert np.any(np.linalg.norm(at[:, :2] - centre(robot), axis=-1) < 0.02)


def test_ik_then_all_assembly_modes_contain_the_pose(robot, grid):
    theta = inverse_kinematics(robot, grid)
    worst_miss, worst_closure, counts = 0.0, 0.0, set()
    for pose, th in zip(grid, theta, strict=True):
        modes = forward_kinematics_all(robot, th)
        counts.add(len(modes))
        worst_miss = max(worst_miss, float(pose_error(modes, pose).min()))
        closure = loop_closure(robot, modes, np.broadcast_to(th, modes.shape))
        worst_closure = max(worst_closure, float(np.abs(closure).max()))
    assert worst_miss < 1e-10
    assert worst_closure < 1e-10
    assert counts <= {1, 2, 3, 4, 5, 6} and max(counts) > 2  # at most six modes (Gosselin & Angeles)


def test_assembly_modes_are_distinct_and_close(robot):
    theta = inverse_kinematics(robot, np.array([*centre(robot), 0.1]))
    modes = forward_kinematics_all(robot, theta)
    assert 2 <= len(modes) <= 6
    for i in range(len(modes)):
        for j in range(i):
            assert pose_error(modes[i], modes[j]) > 1e-6
    # each mode is a genuine assembly: IK in the working mode its elbows show gives back theta
    for pose in modes:
        assert np.abs(loop_closure(robot, pose, theta)).max() < 1e-12
        elbow, _ = passive_angles(robot, pose, theta)
        mode = tuple(int(s) for s in -np.sign(np.sin(elbow)))
        np.testing.assert_allclose(wrap(inverse_kinematics(robot, pose, mode) - theta), 0.0, atol=1e-10)


def test_branch_tracking_from_perturbed_guess(robot, grid):
    theta = inverse_kinematics(robot, grid)
    rng = np.random.default_rng(7)
    guess = grid + rng.uniform(-1.0, 1.0, grid.shape) * np.array([0.01, 0.01, 0.02])
    found = forward_kinematics(robot, theta, guess)
    assert found.shape == grid.shape
    assert pose_error(found, grid).max() < 1e-10


@pytest.mark.parametrize("mode", WORKING_MODES)
def test_every_working_mode_round_trips(robot, mode):
    poses = workspace_grid(robot, step=0.05, phis=(-0.3, 0.0, 0.3), margin=0.05, mode=mode)
    assert len(poses) > 200
    theta = inverse_kinematics(robot, poses, mode)
    # the sign convention: s_i = +1 puts the elbow A_i counter-clockwise of the line O_i -> B_i
    a = robot.l1 * np.stack((np.cos(theta), np.sin(theta)), axis=-1)
    ang = poses[:, None, 2] + robot.platform_joint_angles
    b = poses[:, None, :2] - robot.l3 * np.stack((np.cos(ang), np.sin(ang)), axis=-1) - robot.base_joints
    side = np.sign(b[..., 0] * a[..., 1] - b[..., 1] * a[..., 0])
    np.testing.assert_array_equal(side, np.broadcast_to(mode, side.shape))
    assert np.abs(loop_closure(robot, poses, theta)).max() < 1e-12
    found = forward_kinematics(robot, theta, poses + 0.005)
    assert pose_error(found, poses).max() < 1e-10
    for k in range(0, len(poses), 23):
        assert pose_error(forward_kinematics_all(robot, theta[k]), poses[k]).min() < 1e-10


def test_working_modes_differ(robot):
    pose = np.array([*centre(robot), 0.0])
    thetas = np.array([inverse_kinematics(robot, pose, m) for m in WORKING_MODES])
    for i in range(len(thetas)):
        for j in range(i):
            assert np.abs(wrap(thetas[i] - thetas[j])).max() > 0.1


def test_ik_is_continuous_over_the_workspace(robot):
    # neighbouring poses 1 cm apart inside the singularity-free disc have nearby angles: no 2 pi jumps
    c = centre(robot)
    xs = np.arange(c[0] - 0.25, c[0] + 0.25, 0.01)
    ys = np.arange(c[1] - 0.25, c[1] + 0.25, 0.01)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    p = np.stack((gx, gy, np.full(gx.shape, 0.2)), axis=-1)
    assert reachable(robot, p).all()
    th = inverse_kinematics(robot, p)
    inside = np.hypot(gx - c[0], gy - c[1]) <= 0.25
    for axis in (0, 1):
        both = inside[1:] & inside[:-1] if axis == 0 else inside[:, 1:] & inside[:, :-1]
        assert np.abs(np.diff(th, axis=axis))[both].max() < 0.2


def test_alpha_within_pi_of_the_centre_direction(robot, grid):
    # documented branch of eq. 2: alpha_i = theta_i - s_i psi_i lies within pi of the direction O_i -> centre
    theta = inverse_kinematics(robot, grid)
    r = leg_reach(robot, grid)
    psi = np.arccos((robot.l1**2 - robot.l2**2 + r**2) / (2.0 * robot.l1 * r))  # eq. 3
    alpha = theta - np.asarray(DEFAULT_MODE) * psi
    to_centre = centre(robot) - robot.base_joints
    nominal = np.arctan2(to_centre[:, 1], to_centre[:, 0])
    assert np.all(np.abs(alpha - nominal) <= np.pi)


def test_passive_angles_consistent_with_geometry(robot, grid):
    poses = grid[::37]
    theta = inverse_kinematics(robot, poses)
    elbow, wrist = passive_angles(robot, poses, theta)
    beta = distal_angles(robot, poses, theta)
    np.testing.assert_allclose(wrap(theta + elbow - beta), 0.0, atol=1e-12)
    # walking the chain O_i -> A_i -> B_i -> C with the relative angles lands on the platform centre
    phi_i = poses[:, None, 2] + robot.platform_joint_angles
    angle = theta + elbow
    chain = (
        robot.base_joints
        + robot.l1 * np.stack((np.cos(theta), np.sin(theta)), axis=-1)
        + robot.l2 * np.stack((np.cos(angle), np.sin(angle)), axis=-1)
        + robot.l3 * np.stack((np.cos(angle + wrist), np.sin(angle + wrist)), axis=-1)
    )
    np.testing.assert_allclose(chain, np.broadcast_to(poses[:, None, :2], chain.shape), atol=1e-12)
    np.testing.assert_allclose(wrap(theta + elbow + wrist - phi_i), 0.0, atol=1e-12)
    assert np.all(np.abs(elbow) <= np.pi) and np.all(np.abs(wrist) <= np.pi)
    # the default mode bends every elbow the same way: sin(beta_i - theta_i) < 0 for s_i = +1
    assert np.all(np.sin(elbow) < 0.0)


@pytest.mark.parametrize("leg", [0, 1, 2])
def test_unreachable_pose_names_the_leg(robot, leg):
    # push the platform straight away from O_leg until only that leg falls short (checked from geometry)
    direction = centre(robot) - robot.base_joints[leg]
    direction /= np.linalg.norm(direction)
    for s in np.arange(0.0, 1.0, 0.01):
        pose = np.array([*(centre(robot) + s * direction), 0.0])
        r = leg_reach(robot, pose)
        if r[leg] > robot.l1 + robot.l2:
            break
    others = np.delete(r, leg)
    assert r[leg] > robot.l1 + robot.l2 and np.all(others < robot.l1 + robot.l2)
    with pytest.raises(UnreachablePoseError, match=f"leg {leg + 1} cannot reach"):
        inverse_kinematics(robot, pose)
    with pytest.raises(UnreachablePoseError, match=f"leg {leg + 1}"):
        inverse_kinematics(robot, np.stack((np.array([*centre(robot), 0.0]), pose)))  # in a batch too


def test_unreachable_error_is_a_value_error():
    assert issubclass(UnreachablePoseError, ValueError)


GOOD_POSE = np.array([0.5, 0.3, 0.1])


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda r, th: inverse_kinematics(r, [0.5, np.nan, 0.0]), "pose"),
        (lambda r, th: inverse_kinematics(r, [0.5, 0.3]), "pose"),
        (lambda r, th: inverse_kinematics(r, 0.5), "pose"),
        (lambda r, th: forward_kinematics(r, [th[0], np.inf, th[2]], GOOD_POSE), "theta"),
        (lambda r, th: forward_kinematics(r, th, [0.5, 0.3]), "guess"),
        (lambda r, th: forward_kinematics(r, th, [np.nan, 0.3, 0.0]), "guess"),
        (lambda r, th: forward_kinematics_all(r, th[:2]), "theta"),
        (lambda r, th: forward_kinematics_all(r, np.stack((th, th))), "theta"),
        (lambda r, th: forward_kinematics_all(r, [np.nan, 0.0, 0.0]), "theta"),
        (lambda r, th: loop_closure(r, GOOD_POSE, th[:2]), "theta"),
        (lambda r, th: loop_closure(r, [np.nan, 0.3, 0.0], th), "pose"),
        (lambda r, th: distal_angles(r, GOOD_POSE[:2], th), "pose"),
        (lambda r, th: passive_angles(r, GOOD_POSE, [np.nan, 0.0, 0.0]), "theta"),
    ],
)
def test_bad_arrays_raise_value_error_naming_argument(robot, call, name):
    theta = inverse_kinematics(robot, GOOD_POSE)
    with pytest.raises(ValueError, match=f"'{name}'"):
        call(robot, theta)


@pytest.mark.parametrize("mode", [(1, 1), (1, 0, 1), (1.5, 1, 1), (2, 1, 1), 1, None, "+++"])
def test_bad_working_mode_refused(robot, mode):
    with pytest.raises(ValueError, match="working mode"):
        inverse_kinematics(robot, GOOD_POSE, mode)


def test_default_mode_is_all_positive():
    assert DEFAULT_MODE == (1, 1, 1)
    assert len(set(WORKING_MODES)) == 8
