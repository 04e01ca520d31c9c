"""The NOC model against an independent Lagrange-multiplier formulation (lagrange_reference.py)."""

from dataclasses import replace

import numpy as np
import pytest
from lagrange_reference import (
    absolute_state,
    closure_residual,
    constraint_bias,
    constraint_jacobian,
    kinetic_energy,
    kkt_accelerations,
    reduced_mass_matrix,
    reference_forward_dynamics,
)
from rrr3_model.jacobians import task_acceleration
from rrr3_model.kinematics import inverse_kinematics
from rrr3_model.params import Friction, RobotParams

from rrr3_model import dynamics

FRICTION = Friction(active_viscous=0.05, active_coulomb=0.02, passive_viscous=0.03, passive_coulomb=0.01,
                    coulomb_smoothing=0.2)


def variants(robot: RobotParams) -> dict[str, RobotParams]:
    return {
        "paper": robot,
        "gravity": robot.with_gravity([0.0, -9.81]),
        "tilted gravity + payload": robot.with_gravity([3.0, -4.0]).with_payload(1.5, 0.04),
        "payload + friction": replace(robot.with_payload(0.8, 0.02), friction=FRICTION),
        "everything": replace(robot.with_gravity([0.0, -9.81]).with_payload(0.5, 0.01), friction=FRICTION),
    }


VARIANTS = ["paper", "gravity", "tilted gravity + payload", "payload + friction", "everything"]


def random_states(robot: RobotParams, grid: np.ndarray, seed: int, n: int = 16):
    rng = np.random.default_rng(seed)
    poses = grid[rng.choice(len(grid), n, replace=False)]  # anywhere the default mode is safely reachable
    theta = inverse_kinematics(robot, poses)
    return poses, theta, rng.uniform(-2.0, 2.0, poses.shape), rng.uniform(-3.0, 3.0, poses.shape)


def test_reference_state_is_assembled(robot, grid):
    poses, theta, td, _ = random_states(robot, grid, 1)
    for k in range(len(poses)):
        s = absolute_state(robot, theta[k], td[k], poses[k])
        assert np.abs(closure_residual(robot, s.q)).max() < 1e-12
        assert np.abs(constraint_jacobian(robot, s.q) @ s.q_dot).max() < 1e-10 * np.abs(s.q_dot).max()


@pytest.mark.parametrize("variant", VARIANTS)
def test_forward_dynamics_matches_lagrange_multipliers(robot, grid, variant):
    r = variants(robot)[variant]
    poses, theta, td, tau = random_states(r, grid, VARIANTS.index(variant) + 10)
    model = dynamics.forward_dynamics(r, theta, td, tau, poses)
    for k in range(len(poses)):
        ref = reference_forward_dynamics(r, theta[k], td[k], tau[k], poses[k])
        assert np.linalg.norm(model[k] - ref) < 1e-9 * max(np.linalg.norm(ref), 1.0), k


@pytest.mark.parametrize("variant", ["paper", "everything"])
def test_platform_acceleration_and_constraints_agree(robot, grid, variant):
    r = variants(robot)[variant]
    poses, theta, td, tau = random_states(r, grid, 30)
    for k in range(len(poses)):
        s = absolute_state(r, theta[k], td[k], poses[k])
        qdd, _ = kkt_accelerations(r, s, tau[k])
        # the KKT solution keeps the loops closed at acceleration level
        residual = constraint_jacobian(r, s.q) @ qdd + constraint_bias(r, s.q, s.q_dot)
        assert np.abs(residual).max() < 1e-9 * max(np.abs(qdd).max(), 1.0)
        # the model's task acceleration of the reference thetaddot is the reference platform acceleration
        _, xdd = task_acceleration(r, poses[k], theta[k], td[k], qdd[:3])
        np.testing.assert_allclose(xdd, qdd[6:], rtol=1e-9, atol=1e-9)


def test_mass_matrix_and_kinetic_energy_agree(robot, grid):
    r = robot.with_payload(0.7, 0.03)
    poses, theta, td, _ = random_states(r, grid, 40)
    n = dynamics.noc_dynamics(r, theta, td, poses)
    ke = dynamics.kinetic_energy(r, theta, td, poses)
    for k in range(len(poses)):
        np.testing.assert_allclose(n.M[k], reduced_mass_matrix(r, theta[k], poses[k]), rtol=1e-10, atol=1e-12)
        assert ke[k] == pytest.approx(kinetic_energy(r, absolute_state(r, theta[k], td[k], poses[k])), rel=1e-10)


@pytest.mark.parametrize("variant", ["paper", "everything"])
def test_inverse_dynamics_recovers_the_torque(robot, grid, variant):
    r = variants(robot)[variant]
    poses, theta, td, tau = random_states(r, grid, 50)
    fd = dynamics.forward_dynamics(r, theta, td, tau, poses)
    np.testing.assert_allclose(dynamics.inverse_dynamics(r, theta, td, fd, poses), tau, rtol=1e-9, atol=1e-9)
    for k in range(len(poses)):  # and from the reference's acceleration
        ref = reference_forward_dynamics(r, theta[k], td[k], tau[k], poses[k])
        np.testing.assert_allclose(dynamics.inverse_dynamics(r, theta[k], td[k], ref, poses[k]), tau[k],
                                   rtol=1e-9, atol=1e-9)


def test_reference_sees_a_different_robot(robot, grid):
    # the comparison is sensitive: a 1 % heavier distal link in the reference alone is detected
    heavier = replace(robot, distal=replace(robot.distal, mass=robot.distal.mass * 1.01))
    poses, theta, td, tau = random_states(robot, grid, 60, n=4)
    model = dynamics.forward_dynamics(robot, theta, td, tau, poses)
    ref = np.array([reference_forward_dynamics(heavier, theta[k], td[k], tau[k], poses[k]) for k in range(4)])
    assert np.abs(model - ref).max() > 1e-4 * np.abs(ref).max()
