"""Reference dynamics of the 3-RRR manipulator by Lagrange multipliers, written apart from dynamics.py.

Nine absolute coordinates q = (theta_1..3, beta_1..3, x, y, phi): theta_i the proximal links, beta_i the
distal links (both from the world x axis), (x, y, phi) the platform. Each body's CoM velocity is
J_v(q) qdot and its angular velocity J_w qdot, so the unconstrained mass matrix is
    Mq = sum_j m_j J_v,j^T J_v,j + I_j J_w,j^T J_w,j
and the velocity-product force is h = sum_j m_j J_v,j^T (Jdot_v,j qdot). The six loop-closure equations
    Phi_i(q) = O_i + l1 u(theta_i) + l2 u(beta_i) - (C - l3 u(phi_i)) = 0        (paper eq. 4-6)
enter through the KKT system
    [[Mq, Phi_q^T], [Phi_q, 0]] [qdd; lambda] = [Q - h; -(Phi_q_dot qdot)]
with Q the actuator torques on the theta's, gravity and joint friction. Only RobotParams is shared with
the model; the kinematics here (elbows, platform joints, the velocity solve) is recomputed from scratch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from rrr3_model.params import RobotParams

N_Q = 9
_THETA = slice(0, 3)
_BETA = slice(3, 6)
_X, _Y, _PHI = 6, 7, 8


@dataclass(frozen=True)
class AbsoluteState:
    """Positions and rates of the nine absolute coordinates."""

    q: np.ndarray  # (9,)
    q_dot: np.ndarray  # (9,)


def _u(a: float) -> np.ndarray:
    return np.array([np.cos(a), np.sin(a)])


def _e_u(a: float) -> np.ndarray:
    """d u(a) / da = (-sin a, cos a)."""
    return np.array([-np.sin(a), np.cos(a)])


def constraint_jacobian(robot: RobotParams, q: np.ndarray) -> np.ndarray:
    """Phi_q (6, 9): rows 2i, 2i+1 are the x, y closure of leg i."""
    phi_q = np.zeros((6, N_Q))
    for i in range(3):
        rows = slice(2 * i, 2 * i + 2)
        phi_i = q[_PHI] + robot.platform_joint_angles[i]
        phi_q[rows, i] = robot.l1 * _e_u(q[i])
        phi_q[rows, 3 + i] = robot.l2 * _e_u(q[3 + i])
        phi_q[rows, _X:_Y + 1] = -np.eye(2)
        phi_q[rows, _PHI] = robot.l3 * _e_u(phi_i)
    return phi_q


def constraint_bias(robot: RobotParams, q: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
    """Phi_q_dot qdot (6,): the velocity-squared part of the closure's second time derivative."""
    out = np.zeros(6)
    for i in range(3):
        phi_i = q[_PHI] + robot.platform_joint_angles[i]
        out[2 * i:2 * i + 2] = -(
            robot.l1 * _u(q[i]) * q_dot[i] ** 2
            + robot.l2 * _u(q[3 + i]) * q_dot[3 + i] ** 2
            + robot.l3 * _u(phi_i) * q_dot[_PHI] ** 2
        )
    return out


def closure_residual(robot: RobotParams, q: np.ndarray) -> np.ndarray:
    """Phi(q) (6,), zero on an assembled mechanism."""
    res = np.zeros(6)
    for i in range(3):
        phi_i = q[_PHI] + robot.platform_joint_angles[i]
        chain = robot.base_joints[i] + robot.l1 * _u(q[i]) + robot.l2 * _u(q[3 + i])
        res[2 * i:2 * i + 2] = chain - (q[_X:_Y + 1] - robot.l3 * _u(phi_i))
    return res


def absolute_state(robot: RobotParams, theta: np.ndarray, theta_dot: np.ndarray, pose: np.ndarray) -> AbsoluteState:
    """q, qdot from the actuated state: beta_i from the geometry, the dependent rates from Phi_q qdot = 0."""
    q = np.zeros(N_Q)
    q[_THETA] = theta
    q[_X:] = pose
    for i in range(3):
        elbow = robot.base_joints[i] + robot.l1 * _u(theta[i])
        joint = pose[:2] - robot.l3 * _u(pose[2] + robot.platform_joint_angles[i])
        q[3 + i] = np.arctan2(joint[1] - elbow[1], joint[0] - elbow[0])
    phi_q = constraint_jacobian(robot, q)
    q_dot = np.zeros(N_Q)
    q_dot[_THETA] = theta_dot
    q_dot[3:] = np.linalg.solve(phi_q[:, 3:], -phi_q[:, :3] @ theta_dot)
    return AbsoluteState(q=q, q_dot=q_dot)


@dataclass(frozen=True)
class _Body:
    """One rigid body: mass, inertia about its CoM, CoM Jacobian J_v (2, 9), angular Jacobian J_w (9,),
    and the CoM's velocity-product acceleration Jdot_v qdot (2,)."""

    mass: float
    inertia: float
    j_v: np.ndarray
    j_w: np.ndarray
    a_bias: np.ndarray


def _bodies(robot: RobotParams, s: AbsoluteState) -> list[_Body]:
    q, qd = s.q, s.q_dot
    c1, c2 = robot.proximal.com, robot.distal.com
    out: list[_Body] = []
    for i in range(3):
        th = q[i]
        jv = np.zeros((2, N_Q))
        jv[:, i] = c1 * _e_u(th)  # CoM at O_i + c1 u(theta_i)
        jw = np.zeros(N_Q)
        jw[i] = 1.0
        out.append(_Body(robot.proximal.mass, robot.proximal.inertia, jv, jw, -c1 * _u(th) * qd[i] ** 2))
    for i in range(3):
        th, be = q[i], q[3 + i]
        jv = np.zeros((2, N_Q))
        jv[:, i] = robot.l1 * _e_u(th)  # CoM at O_i + l1 u(theta_i) + c2 u(beta_i)
        jv[:, 3 + i] = c2 * _e_u(be)
        jw = np.zeros(N_Q)
        jw[3 + i] = 1.0
        bias = -robot.l1 * _u(th) * qd[i] ** 2 - c2 * _u(be) * qd[3 + i] ** 2
        out.append(_Body(robot.distal.mass, robot.distal.inertia, jv, jw, bias))
    jv = np.zeros((2, N_Q))
    jv[:, _X:_Y + 1] = np.eye(2)  # platform (and payload) CoM at C
    jw = np.zeros(N_Q)
    jw[_PHI] = 1.0
    out.append(_Body(robot.platform_total_mass, robot.platform_total_inertia, jv, jw, np.zeros(2)))
    return out


def mass_matrix(robot: RobotParams, s: AbsoluteState) -> np.ndarray:
    """Mq (9, 9) of the unconstrained bodies."""
    return sum(
        (b.mass * b.j_v.T @ b.j_v + b.inertia * np.outer(b.j_w, b.j_w) for b in _bodies(robot, s)),
        start=np.zeros((N_Q, N_Q)),
    )


def kinetic_energy(robot: RobotParams, s: AbsoluteState) -> float:
    return float(0.5 * s.q_dot @ mass_matrix(robot, s) @ s.q_dot)


def _friction_force(robot: RobotParams, q_dot: np.ndarray) -> np.ndarray:
    """Q of the joint friction -(viscous w + coulomb tanh(w / smoothing)), w each joint's relative rate."""
    f = robot.friction
    joints: list[tuple[np.ndarray, float, float]] = []  # (dw/dqdot, viscous, coulomb)
    for i in range(3):
        active = np.zeros(N_Q)
        active[i] = 1.0
        elbow = np.zeros(N_Q)
        elbow[3 + i], elbow[i] = 1.0, -1.0  # beta_i - theta_i
        wrist = np.zeros(N_Q)
        wrist[_PHI], wrist[3 + i] = 1.0, -1.0  # phi - beta_i
        joints += [
            (active, f.active_viscous, f.active_coulomb),
            (elbow, f.passive_viscous, f.passive_coulomb),
            (wrist, f.passive_viscous, f.passive_coulomb),
        ]
    q_f = np.zeros(N_Q)
    for grad, viscous, coulomb in joints:
        w = grad @ q_dot
        q_f -= grad * (viscous * w + coulomb * np.tanh(w / f.coulomb_smoothing))
    return q_f


def generalised_force(robot: RobotParams, s: AbsoluteState, tau: np.ndarray) -> np.ndarray:
    """Q - h: actuator torques on the theta's, weights, friction, minus the velocity-product force."""
    force = np.zeros(N_Q)
    force[_THETA] = tau
    for b in _bodies(robot, s):
        force += b.mass * b.j_v.T @ (robot.gravity - b.a_bias)
    return force + _friction_force(robot, s.q_dot)


def kkt_accelerations(robot: RobotParams, s: AbsoluteState, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(qdd (9,), lambda (6,)) from the KKT system of the constrained Lagrange equations."""
    mq = mass_matrix(robot, s)
    phi_q = constraint_jacobian(robot, s.q)
    kkt = np.block([[mq, phi_q.T], [phi_q, np.zeros((6, 6))]])
    rhs = np.concatenate((generalised_force(robot, s, tau), -constraint_bias(robot, s.q, s.q_dot)))
    sol = np.linalg.solve(kkt, rhs)
    return sol[:N_Q], sol[N_Q:]


def reference_forward_dynamics(
    robot: RobotParams, theta: np.ndarray, theta_dot: np.ndarray, tau: np.ndarray, pose: np.ndarray
) -> np.ndarray:
    """thetaddot (3,) of the constrained system at an actuated state (one pose, no batch axis)."""
    qdd, _ = kkt_accelerations(robot, absolute_state(robot, theta, theta_dot, pose), tau)
    return qdd[_THETA]


def reduced_mass_matrix(robot: RobotParams, theta: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """S^T Mq S with S = dq/dthetadot (9, 3): the generalised inertia in the actuated coordinates."""
    cols = [absolute_state(robot, theta, e, pose).q_dot for e in np.eye(3)]
    s_mat = np.stack(cols, axis=-1)
    mq = mass_matrix(robot, absolute_state(robot, theta, np.zeros(3), pose))
    return s_mat.T @ mq @ s_mat
