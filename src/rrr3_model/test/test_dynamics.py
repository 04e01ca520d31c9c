"""NOC dynamics (paper eq. 17-23): structure of M and C, energy balance of RK4 runs, payload, batching."""

from dataclasses import replace

import numpy as np
import pytest
from model_cases import centre, measures_at
from rrr3_model.dynamics import (
    body_positions,
    forward_dynamics,
    inverse_dynamics,
    kinetic_energy,
    mass_matrix_total,
    noc_dynamics,
    omega_matrix,
    potential_energy,
    twist_shape,
    twist_shape_dot,
)
from rrr3_model.integrate import make_state, rk4_step
from rrr3_model.jacobians import joint_velocity, singularity_measures, task_velocity
from rrr3_model.kinematics import SingularityError, distal_angles, forward_kinematics, inverse_kinematics
from rrr3_model.params import Friction

H = 1e-6
DT = 1e-3
GRAVITY = (0.0, -9.81)
BACKEND = "numpy"  # the reference integrator; test_fast.py ties the compiled kernel to it


def states(robot, poses, seed: int, speed: float = 1.0):
    rng = np.random.default_rng(seed)
    theta = inverse_kinematics(robot, poses)
    return theta, rng.uniform(-speed, speed, poses.shape)


def moved(robot, theta, theta_dot, pose, h):
    """theta + h thetadot and its pose on the same assembly mode."""
    th = theta + h * theta_dot
    return th, forward_kinematics(robot, th, pose)


def test_mass_matrix_symmetric_positive_definite_over_the_grid(robot, grid):
    theta = inverse_kinematics(robot, grid)
    m = noc_dynamics(robot, theta, np.zeros_like(theta), grid).M
    np.testing.assert_allclose(m, np.swapaxes(m, -1, -2), rtol=0, atol=1e-12 * np.abs(m).max())
    eig = np.linalg.eigvalsh(m)
    # every proximal link turns with its own theta_i alone, so M >= (I_p + m_p c_p^2) 1 (its inertia about O_i)
    floor = robot.proximal.inertia + robot.proximal.mass * robot.proximal.com**2
    assert eig.min() >= floor * (1 - 1e-9)
    assert np.all(np.isfinite(eig))


def test_twist_shape_matches_finite_differences_of_body_motion(robot, poses):
    theta, td = states(robot, poses, 1)
    t = np.einsum("nij,nj->ni", twist_shape(robot, theta, poses), td).reshape(len(poses), 7, 3)
    th_p, p_p = moved(robot, theta, td, poses, H)
    th_m, p_m = moved(robot, theta, td, poses, -H)
    v = (body_positions(robot, th_p, p_p) - body_positions(robot, th_m, p_m)) / (2 * H)
    beta_dot = (distal_angles(robot, p_p, th_p) - distal_angles(robot, p_m, th_m)) / (2 * H)
    omega = np.concatenate((td, beta_dot, task_velocity(robot, poses, theta, td)[:, 2:]), axis=-1)
    scale = np.abs(t).max()
    np.testing.assert_allclose(t[..., 1:], v, rtol=0, atol=1e-7 * scale)
    np.testing.assert_allclose(t[..., 0], omega, rtol=0, atol=1e-7 * scale)


def test_twist_shape_dot_matches_finite_differences(robot, poses):
    theta, td = states(robot, poses, 2)
    t_dot = twist_shape_dot(robot, theta, td, poses)
    plus, minus = moved(robot, theta, td, poses, H), moved(robot, theta, td, poses, -H)
    fd = (twist_shape(robot, *plus) - twist_shape(robot, *minus)) / (2 * H)
    for k in range(len(poses)):
        assert np.linalg.norm(t_dot[k] - fd[k]) < 1e-6 * np.linalg.norm(fd[k])


def mass_matrix_fd(robot, theta, direction, pose):
    """dM/dtheta . direction by central differences (Mdot when direction = thetadot)."""
    th_p, p_p = moved(robot, theta, direction, pose, H)
    th_m, p_m = moved(robot, theta, direction, pose, -H)
    zero = np.zeros_like(theta)
    return (noc_dynamics(robot, th_p, zero, p_p).M - noc_dynamics(robot, th_m, zero, p_m).M) / (2 * H)


def test_mdot_minus_2c_is_skew_symmetric(robot, poses):
    theta, td = states(robot, poses, 4, speed=2.0)
    c = noc_dynamics(robot, theta, td, poses).C
    n = mass_matrix_fd(robot, theta, td, poses) - 2 * c
    for k in range(len(poses)):
        assert np.abs(n[k] + n[k].T).max() < 1e-6 * np.abs(c[k]).max()
        assert np.abs(n[k]).max() > 1e-3 * np.abs(c[k]).max()  # not trivially zero


def test_coriolis_term_is_the_lagrangian_one_so_omega_term_vanishes(robot, poses):
    # Euler-Lagrange with L = 1/2 thetadot^T M(theta) thetadot: C thetadot = Mdot thetadot - 1/2 d/dtheta(td^T M td)
    theta, td = states(robot, poses, 5, speed=2.0)
    n = noc_dynamics(robot, theta, td, poses)
    grad = np.stack(
        [np.einsum("ni,nij,nj->n", td, mass_matrix_fd(robot, theta, np.broadcast_to(e, theta.shape), poses), td)
         for e in np.eye(3)],
        axis=-1,
    )
    lagrange = np.einsum("nij,nj->ni", mass_matrix_fd(robot, theta, td, poses), td) - 0.5 * grad
    c_td = np.einsum("nij,nj->ni", n.C, td)
    np.testing.assert_allclose(c_td, lagrange, rtol=0, atol=1e-6 * np.abs(c_td).max())
    # and the Omega term of eq. 22 is identically zero in the plane
    twists = np.einsum("nij,nj->ni", n.T, td)
    omega = omega_matrix(twists)
    assert omega.shape == (len(poses), 21, 21)
    term = np.einsum("nki,nkl,l,nlj,nj->ni", n.T, omega, mass_matrix_total(robot), n.T, td)
    np.testing.assert_array_equal(term, 0.0)


START = np.array([0.0, 0.0, 0.1])  # offset from the workspace centre
START_RATE = np.array([0.3, -0.2, 0.8])  # m/s, m/s, rad/s
THROW = np.array([0.3, 1.5, 0.8])  # thrown upwards: under gravity it rises and falls back within 0.5 s


def energy(robot, s) -> float:
    return float(kinetic_energy(robot, s.theta, s.theta_dot, s.pose) + potential_energy(robot, s.theta, s.pose))


def run(robot, pose_dot, steps, tau=(0.0, 0.0, 0.0)):
    """RK4 from START moving at pose_dot; returns the states and the lowest singularity measure met."""
    pose = START + np.array([*centre(robot), 0.0])
    theta = inverse_kinematics(robot, pose)
    s = make_state(robot, 0.0, theta, joint_velocity(robot, pose, theta, pose_dot), pose)
    out, lowest = [s], 1.0
    for _ in range(steps):
        s = rk4_step(robot, s, tau, DT, backend=BACKEND)
        out.append(s)
        lowest = min(lowest, float(singularity_measures(robot, s.pose, s.theta).worst))
    return out, lowest


@pytest.mark.parametrize("pose_dot", [START_RATE, (0.5, 0.4, 1.5)])
def test_free_motion_conserves_kinetic_energy(robot, pose_dot):
    path, lowest = run(robot, np.asarray(pose_dot), 500)
    assert lowest > 0.2  # the run stayed clear of singularities
    e = np.array([energy(robot, s) for s in path])
    assert np.ptp([s.pose[2] for s in path]) > 0.2  # and did move
    assert np.abs(e - e[0]).max() < 1e-6 * e[0]
    ke = [0.5 * s.theta_dot @ noc_dynamics(robot, s.theta, s.theta_dot, s.pose).M @ s.theta_dot for s in path[::100]]
    np.testing.assert_allclose(ke, e[::100], rtol=1e-12)


def test_motion_under_gravity_conserves_total_energy(robot):
    heavy = robot.with_gravity(GRAVITY)
    path, lowest = run(heavy, THROW, 500)
    assert lowest > 0.1
    e = np.array([energy(heavy, s) for s in path])
    pe = np.array([float(potential_energy(heavy, s.theta, s.pose)) for s in path])
    assert np.ptp(pe) > 0.05 * np.abs(e).max()  # gravity did work back and forth
    assert np.abs(e - e[0]).max() < 1e-6 * np.abs(pe).max()


def test_energy_change_equals_actuator_work(robot):
    heavy = robot.with_gravity(GRAVITY).with_payload(0.5, 0.02)

    def tau(t: float) -> np.ndarray:
        return np.array([np.sin(7 * t), -0.5 + t, np.cos(5 * t)])  # N m

    steps = 500  # even: composite Simpson over the step end points
    path, lowest = run(heavy, THROW, steps, tau)
    assert lowest > 0.1
    power = np.array([tau(s.t) @ s.theta_dot for s in path])
    weights = np.ones(steps + 1)
    weights[1:-1:2], weights[2:-1:2] = 4.0, 2.0
    work = DT / 3.0 * weights @ power
    gained = energy(heavy, path[-1]) - energy(heavy, path[0])
    s0 = path[0]
    assert abs(work) > 0.05 * float(kinetic_energy(heavy, s0.theta, s0.theta_dot, s0.pose))  # a real exchange
    assert abs(gained - work) < 1e-6 * abs(work)


def test_friction_dissipates(robot):
    lossy = replace(robot, friction=Friction(active_viscous=0.05, active_coulomb=0.01, passive_viscous=0.02,
                                             passive_coulomb=0.005, coulomb_smoothing=0.05))
    path, lowest = run(lossy, START_RATE, 400)
    assert lowest > 0.1
    e = np.array([energy(lossy, s) for s in path])
    assert np.all(np.diff(e) < 0.0)
    assert e[-1] < 0.9 * e[0]
    for s in path[::50]:
        f = noc_dynamics(lossy, s.theta, s.theta_dot, s.pose).tau_friction
        assert f @ s.theta_dot < 0.0


def test_run_into_a_parallel_singularity_stops_with_a_clear_error(robot):
    pose = np.array([*centre(robot), -0.4])  # rotating clockwise towards the singular phi = -0.782
    theta = inverse_kinematics(robot, pose)
    s = make_state(robot, 0.0, theta, joint_velocity(robot, pose, theta, [0.0, 0.0, -3.0]), pose)
    with pytest.raises(SingularityError, match=r"parallel singularity reached at t = [0-9.]+ s") as err:
        for _ in range(3000):
            s = rk4_step(robot, s, np.zeros(3), DT, backend=BACKEND)
    assert "stopping" in str(err.value)
    assert s.t < 1.0 and measures_at(robot, s.pose).parallel < 0.1  # it stopped near the singularity, early


def test_payload_increases_the_mass_matrix(robot, poses):
    theta, td = states(robot, poses, 6)
    mass, inertia = 2.0, 0.05
    m0 = noc_dynamics(robot, theta, td, poses).M
    m1 = noc_dynamics(robot.with_payload(mass, inertia), theta, td, poses).M
    # the payload at C adds J^T diag(m, m, I) J with J = A^-1 B, positive definite away from singularities
    for k in range(len(poses)):
        j = np.stack([task_velocity(robot, poses[k], theta[k], e) for e in np.eye(3)], axis=-1)
        np.testing.assert_allclose(m1[k] - m0[k], j.T @ np.diag([mass, mass, inertia]) @ j, rtol=1e-10, atol=1e-12)
        assert np.linalg.eigvalsh(m1[k] - m0[k]).min() > 0.0


def test_inverse_dynamics_inverts_forward_dynamics(robot, poses):
    heavy = replace(robot.with_gravity(GRAVITY), friction=Friction(0.05, 0.01, 0.02, 0.005, 0.05))
    theta, td = states(robot, poses, 7)
    tau = np.random.default_rng(8).uniform(-2.0, 2.0, theta.shape)
    tdd = forward_dynamics(heavy, theta, td, tau, poses)
    np.testing.assert_allclose(inverse_dynamics(heavy, theta, td, tdd, poses), tau, rtol=1e-10, atol=1e-10)


def test_batch_evaluation_equals_the_loop(robot, poses):
    heavy = replace(robot.with_gravity(GRAVITY).with_payload(0.4, 0.01), friction=Friction(0.05, 0.01, 0.02, 0.005))
    theta, td = states(robot, poses, 9)
    tau = np.random.default_rng(10).uniform(-1.0, 1.0, theta.shape)
    batch = noc_dynamics(heavy, theta, td, poses)
    fd_batch = forward_dynamics(heavy, theta, td, tau, poses)
    id_batch = inverse_dynamics(heavy, theta, td, fd_batch, poses)
    ke_batch = kinetic_energy(heavy, theta, td, poses)
    pe_batch = potential_energy(heavy, theta, poses)
    for k in range(len(poses)):
        one = noc_dynamics(heavy, theta[k], td[k], poses[k])
        for name in ("T", "T_dot", "M", "C", "G", "tau_friction"):
            np.testing.assert_allclose(getattr(batch, name)[k], getattr(one, name), rtol=1e-12, atol=1e-14,
                                       err_msg=name)
        np.testing.assert_allclose(fd_batch[k], forward_dynamics(heavy, theta[k], td[k], tau[k], poses[k]), rtol=1e-12)
        np.testing.assert_allclose(id_batch[k], inverse_dynamics(heavy, theta[k], td[k], fd_batch[k], poses[k]),
                                   rtol=1e-12, atol=1e-14)
        assert ke_batch[k] == pytest.approx(float(kinetic_energy(heavy, theta[k], td[k], poses[k])), rel=1e-12)
        assert pe_batch[k] == pytest.approx(float(potential_energy(heavy, theta[k], poses[k])), rel=1e-12)
    # a second leading axis works too
    two = noc_dynamics(heavy, theta.reshape(2, -1, 3), td.reshape(2, -1, 3), poses.reshape(2, -1, 3))
    np.testing.assert_allclose(two.M.reshape(-1, 3, 3), batch.M, rtol=1e-12)
