"""Closed-chain dynamics by the Natural Orthogonal Complement in the actuated coordinates (paper eq. 17-23).

Seven rigid bodies (proximal links 1-3, distal links 1-3, platform), each with the planar twist
t_j = (omega_j, v_jx, v_jy) of its centre of mass. The twist-shape matrix T(theta) (21 x 3) maps the
actuated rates to all twists, t = T thetadot; it spans the null space of the loop-closure constraints,
so the constraint forces drop out of T^T (power balance):
    M = T^T M_total T,  C = T^T M_total Tdot + T^T Omega M_total T,  G = -T^T W^g          (eq. 22)
    M thetaddot + C thetadot + G = tau (+ friction)                                          (eq. 23)
with M_total = diag(I_j, m_j, m_j) (eq. 19, 21). In the plane omega_j is along z and I_j is a scalar,
so Omega_j M_j t_j = omega_j x (I_j omega_j) = 0: the Omega term of eq. 22 vanishes identically and is
not computed (`omega_matrix` returns it for checking). Ṁ - 2C = Tdot^T M_total T - T^T M_total Tdot is
then skew-symmetric.

All functions take a leading batch axis: theta, theta_dot, pose of shape (..., 3).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from rrr3_model.jacobians import LegGeometry, check_parallel, leg_geometry
from rrr3_model.kinematics import SingularityError, as_array, cross2, perp
from rrr3_model.params import RobotParams

N_BODIES = 7  # proximal 1-3, distal 1-3, platform
_EYE3 = np.eye(3)


@dataclass(frozen=True)
class NOCTerms:
    """Everything eq. 17-23 needs at one state (shapes with the batch axis first)."""

    T: np.ndarray  # (..., 21, 3) twist-shape matrix
    T_dot: np.ndarray  # (..., 21, 3) its time derivative
    M: np.ndarray  # (..., 3, 3) generalised inertia, eq. 22
    C: np.ndarray  # (..., 3, 3) Coriolis/centrifugal matrix, eq. 22
    G: np.ndarray  # (..., 3) gravity torque, eq. 22
    tau_friction: np.ndarray  # (..., 3) friction as generalised force (add it to tau)


def mass_matrix_total(robot: RobotParams) -> np.ndarray:
    """diag(M_1..M_7) with M_j = diag(I_j, m_j, m_j) (eq. 19, 21), as the 21 diagonal entries."""
    p, d = robot.proximal, robot.distal
    mp, ip = robot.platform_total_mass, robot.platform_total_inertia
    blocks = [(p.inertia, p.mass, p.mass)] * 3 + [(d.inertia, d.mass, d.mass)] * 3 + [(ip, mp, mp)]
    return np.array(blocks, dtype=float).ravel()


def gravity_wrench(robot: RobotParams) -> np.ndarray:
    """W^g: the weight of every body as (moment, force_x, force_y) at its centre of mass (eq. 18)."""
    m = mass_matrix_total(robot).reshape(N_BODIES, 3)[:, 1]
    w = np.zeros((N_BODIES, 3))
    w[:, 1:] = m[:, None] * robot.gravity
    return w.ravel()


def omega_matrix(twists: np.ndarray) -> np.ndarray:
    """Omega = diag(Omega_j) of eq. 20-21 for the planar twists (..., 21): omega_j x acts on z-moments only.

    In the plane the cross product of omega_j k with a moment about k is zero, so every block is zero;
    this function exists to state (and test) that Omega M_total T thetadot = 0.
    """
    return np.zeros((*twists.shape[:-1], twists.shape[-1], twists.shape[-1]))


@dataclass(frozen=True)
class _Rates:
    """Velocity-level quantities shared by T and Tdot."""

    g: LegGeometry
    J: np.ndarray  # (..., 3, 3) A^-1 B: xdot = J thetadot
    KA: np.ndarray  # (..., 3, 2, 3) dA_i/dt = KA_i thetadot
    Rel: np.ndarray  # (..., 3, 2, 3) d(d_i)/dt = Rel_i thetadot
    beta_rows: np.ndarray  # (..., 3, 3) betadot_i = beta_rows_i . thetadot


def _rates(robot: RobotParams, g: LegGeometry) -> _Rates:
    am = np.concatenate((g.d, cross2(g.b, g.d)[..., None]), axis=-1)
    bd = cross2(g.a, g.d)
    check_parallel(robot, am)
    try:
        J = np.linalg.solve(am, bd[..., None, :] * _EYE3)
    except np.linalg.LinAlgError:
        raise SingularityError("parallel singularity: the parallel Jacobian A is singular") from None
    KA = perp(g.a)[..., :, :, None] * _EYE3[:, None, :]
    KB = J[..., None, :2, :] + perp(g.b)[..., :, :, None] * J[..., None, 2:3, :]
    Rel = KB - KA
    beta_rows = np.einsum("...ik,...ikj->...ij", perp(g.d), Rel) / robot.l2**2
    return _Rates(g=g, J=J, KA=KA, Rel=Rel, beta_rows=beta_rows)


def _assemble(robot: RobotParams, J: np.ndarray, KA: np.ndarray, beta: np.ndarray, dvec: np.ndarray,
              extra_distal_v: np.ndarray | None, prox_w: np.ndarray) -> np.ndarray:
    """Stack body rows (omega, v_x, v_y) of the 7 bodies into (..., 21, 3)."""
    batch = J.shape[:-2]
    out = np.empty((*batch, N_BODIES, 3, 3))
    out[..., :3, 0, :] = prox_w
    out[..., :3, 1:, :] = (robot.proximal.com / robot.l1) * KA
    out[..., 3:6, 0, :] = beta
    dv = KA + (robot.distal.com / robot.l2) * perp(dvec)[..., :, :, None] * beta[..., :, None, :]
    if extra_distal_v is not None:
        dv = dv + extra_distal_v
    out[..., 3:6, 1:, :] = dv
    out[..., 6, 0, :] = J[..., 2, :]
    out[..., 6, 1:, :] = J[..., :2, :]
    return out.reshape(*batch, 3 * N_BODIES, 3)


def twist_shape(robot: RobotParams, theta: Any, pose: Any) -> np.ndarray:
    """T(theta) (..., 21, 3): all body twists are T thetadot (the NOC of the loop constraints)."""
    theta = as_array("theta", theta, 3)
    pose = as_array("pose", pose, 3)
    r = _rates(robot, leg_geometry(robot, pose, theta))
    return _twist_shape(robot, r)


def _twist_shape(robot: RobotParams, r: _Rates) -> np.ndarray:
    return _assemble(robot, r.J, r.KA, r.beta_rows, r.g.d, None, np.broadcast_to(_EYE3, r.J.shape))


def _twist_shape_dot(robot: RobotParams, r: _Rates, theta_dot: np.ndarray) -> np.ndarray:
    g = r.g
    xd = np.einsum("...ij,...j->...i", r.J, theta_dot)
    phid = xd[..., 2:3]
    a_dot = theta_dot[..., None] * perp(g.a)
    b_dot = phid[..., None] * perp(g.b)
    d_dot = np.einsum("...ikj,...j->...ik", r.Rel, theta_dot)
    am = np.concatenate((g.d, cross2(g.b, g.d)[..., None]), axis=-1)
    am_dot = np.concatenate((d_dot, (cross2(b_dot, g.d) + cross2(g.b, d_dot))[..., None]), axis=-1)
    bd_dot = cross2(a_dot, g.d) + cross2(g.a, d_dot)
    J_dot = np.linalg.solve(am, bd_dot[..., None, :] * _EYE3 - am_dot @ r.J)  # d/dt A^-1 B
    KA_dot = -(theta_dot[..., None] * g.a)[..., :, :, None] * _EYE3[:, None, :]
    KB_dot = (
        J_dot[..., None, :2, :]
        + perp(b_dot)[..., :, :, None] * r.J[..., None, 2:3, :]
        + perp(g.b)[..., :, :, None] * J_dot[..., None, 2:3, :]
    )
    Rel_dot = KB_dot - KA_dot
    beta_dot_rows = (
        np.einsum("...ik,...ikj->...ij", perp(d_dot), r.Rel)
        + np.einsum("...ik,...ikj->...ij", perp(g.d), Rel_dot)
    ) / robot.l2**2
    extra = (robot.distal.com / robot.l2) * perp(d_dot)[..., :, :, None] * r.beta_rows[..., :, None, :]
    zeros = np.zeros_like(r.J)
    return _assemble(robot, J_dot, KA_dot, beta_dot_rows, g.d, extra, zeros)


def twist_shape_dot(robot: RobotParams, theta: Any, theta_dot: Any, pose: Any) -> np.ndarray:
    """Tdot(theta, thetadot) (..., 21, 3), the time derivative of T along the motion."""
    theta = as_array("theta", theta, 3)
    theta_dot = as_array("theta_dot", theta_dot, 3)
    pose = as_array("pose", pose, 3)
    r = _rates(robot, leg_geometry(robot, pose, theta))
    return _twist_shape_dot(robot, r, theta_dot)


def _friction(robot: RobotParams, r: _Rates, theta_dot: np.ndarray) -> np.ndarray:
    """Generalised friction force: -sum_k w_k^T f(w_k . thetadot) over the 9 joints."""
    f = robot.friction
    eye = np.broadcast_to(_EYE3, r.J.shape)
    rows_active = eye
    rows_elbow = r.beta_rows - eye  # beta_i - theta_i
    rows_wrist = r.J[..., 2:3, :] - r.beta_rows  # phi - beta_i

    def joint_torque(rows: np.ndarray, viscous: float, coulomb: float) -> np.ndarray:
        w = np.einsum("...ij,...j->...i", rows, theta_dot)
        t = viscous * w + coulomb * np.tanh(w / f.coulomb_smoothing)
        return -np.einsum("...ij,...i->...j", rows, t)

    return (
        joint_torque(rows_active, f.active_viscous, f.active_coulomb)
        + joint_torque(rows_elbow, f.passive_viscous, f.passive_coulomb)
        + joint_torque(rows_wrist, f.passive_viscous, f.passive_coulomb)
    )


def noc_dynamics(robot: RobotParams, theta: Any, theta_dot: Any, pose: Any) -> NOCTerms:
    """M, C, G (eq. 22) and the friction force at a state; `pose` selects the assembly mode."""
    theta = as_array("theta", theta, 3)
    theta_dot = as_array("theta_dot", theta_dot, 3)
    pose = as_array("pose", pose, 3)
    r = _rates(robot, leg_geometry(robot, pose, theta))
    T = _twist_shape(robot, r)
    T_dot = _twist_shape_dot(robot, r, theta_dot)
    mt = mass_matrix_total(robot)
    TtM = np.swapaxes(T, -1, -2) * mt
    tau_f = _friction(robot, r, theta_dot) if robot.friction.any else np.zeros_like(theta_dot)
    G = -np.einsum("...ki,k->...i", T, gravity_wrench(robot))
    return NOCTerms(T=T, T_dot=T_dot, M=TtM @ T, C=TtM @ T_dot, G=G, tau_friction=tau_f)


def forward_dynamics(robot: RobotParams, theta: Any, theta_dot: Any, tau: Any, pose: Any) -> np.ndarray:
    """thetaddot = M^-1 (tau + tau_friction - C thetadot - G) (eq. 23)."""
    tau = as_array("tau", tau, 3)
    n = noc_dynamics(robot, theta, theta_dot, pose)
    rhs = tau + n.tau_friction - np.einsum("...ij,...j->...i", n.C, theta_dot) - n.G
    return np.linalg.solve(n.M, rhs[..., None])[..., 0]


def inverse_dynamics(robot: RobotParams, theta: Any, theta_dot: Any, theta_ddot: Any, pose: Any) -> np.ndarray:
    """tau = M thetaddot + C thetadot + G - tau_friction (eq. 23)."""
    theta_ddot = as_array("theta_ddot", theta_ddot, 3)
    theta_dot = as_array("theta_dot", theta_dot, 3)
    n = noc_dynamics(robot, theta, theta_dot, pose)
    return (
        np.einsum("...ij,...j->...i", n.M, theta_ddot)
        + np.einsum("...ij,...j->...i", n.C, theta_dot)
        + n.G
        - n.tau_friction
    )


def body_positions(robot: RobotParams, theta: Any, pose: Any) -> np.ndarray:
    """Centres of mass of the 7 bodies, (..., 7, 2), in the order of T's rows."""
    theta = as_array("theta", theta, 3)
    pose = as_array("pose", pose, 3)
    g = leg_geometry(robot, pose, theta)
    prox = robot.base_joints + (robot.proximal.com / robot.l1) * g.a
    dist = robot.base_joints + g.a + (robot.distal.com / robot.l2) * g.d
    return np.concatenate((prox, dist, pose[..., None, :2]), axis=-2)


def kinetic_energy(robot: RobotParams, theta: Any, theta_dot: Any, pose: Any) -> np.ndarray:
    """1/2 t^T M_total t with t = T thetadot (equals 1/2 thetadot^T M thetadot)."""
    theta_dot = as_array("theta_dot", theta_dot, 3)
    t = np.einsum("...ij,...j->...i", twist_shape(robot, theta, pose), theta_dot)
    return 0.5 * np.sum(mass_matrix_total(robot) * t * t, axis=-1)


def potential_energy(robot: RobotParams, theta: Any, pose: Any) -> np.ndarray:
    """-sum_j m_j g . p_j: the potential of W^g."""
    m = mass_matrix_total(robot).reshape(N_BODIES, 3)[:, 1]
    return -np.einsum("j,...jk,k->...", m, body_positions(robot, theta, pose), robot.gravity)
