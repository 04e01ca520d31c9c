"""Compiled (numba) twins of `dynamics.forward_dynamics` and `integrate.rk4_step`, one state at a time.

Why: on 3x3 arrays numpy spends its time in per-call overhead (about 200 us per forward-dynamics
evaluation, 1.2 ms per RK4 step), so 1 kHz simulation ran slower than real time. The numpy modules
stay the reference; these kernels do the same arithmetic in scalar loops (test_fast.py checks them to
round-off) and report failures as a status code that the wrappers turn into the numpy path's errors.

Same equations as dynamics.py, summed body by body instead of through the 21 x 3 matrices: with T_j the
three rows (omega, v_x, v_y) of body j in the twist-shape matrix T, M = sum_j T_j^T M_j T_j,
C thetadot = sum_j T_j^T M_j (Tdot_j thetadot) and G = -sum_j T_j^T W_j^g (eq. 22), then
M thetaddot = tau + tau_f - C thetadot - G (eq. 23). Only the product Tdot thetadot is formed, never Tdot.
Division follows IEEE rules as in numpy (error_model="numpy"): NaN and inf end in a status code, not an exception.

JIT cache (`cache=True`): the first call in a fresh checkout compiles (seconds, see bench/bench_model.py)
and writes the machine code to `__pycache__` beside this file (through the colcon symlink install that is
src/rrr3_model/rrr3_model/__pycache__); when that is not writable numba uses ~/.cache/numba
($XDG_CACHE_HOME/numba), and $NUMBA_CACHE_DIR overrides both. Entries are keyed by a hash of this file,
so an edit recompiles. With no writable location at all the kernels compile in every process (a warning).
Kernels in other files that call these (rrr3_sim.plant_kernels, rrr3_bringup.batch) hold a copy of their
machine code, which numba does not recompile when only this file changes: `refresh_caches` does.
"""

from __future__ import annotations

import hashlib
import math
import os
import warnings
import weakref
from collections.abc import Callable, Sequence
from pathlib import Path
from types import ModuleType

import numpy as np
from numba import njit

from rrr3_model.dynamics import gravity_wrench, mass_matrix_total
from rrr3_model.kinematics import SingularityError
from rrr3_model.params import RobotParams

# Layout of the packed robot constants (`robot_constants`), indices into one float64 vector.
_O = 0  # base joints O_i, (3, 2) row-major, eq. 7
_L1, _L2, _L3 = 6, 7, 8  # link lengths
_COS_PJA, _SIN_PJA = 9, 12  # cos and sin of platform_joint_angles phi_i - phi (3 each), eq. 6
_MT = 15  # diagonal of M_total (21), eq. 19 and 21
_WG = 36  # gravity wrench W^g (21), eq. 18
_CP, _CD = 57, 58  # CoM distance / link length, proximal and distal
_AV, _AC, _PV, _PC, _SMOOTH = 59, 60, 61, 62, 63  # friction coefficients (params.Friction)
_FRICTION_ON = 64  # 1.0 when any friction coefficient is non-zero
_N_CONSTANTS = 65

# Kernel status codes (0 is success).
OK = 0
FK_SINGULAR = 1  # Newton met an exactly singular parallel Jacobian
FK_DIVERGED = 2  # Newton did not converge from the previous pose
PARALLEL_SINGULAR = 3  # A singular to round-off (measure < _PARALLEL_TOL) in the velocity map / dynamics
NON_FINITE = 4  # the RK4 update produced NaN or inf
BAD_TORQUE = 5  # a stage torque is NaN or inf
PARALLEL_MARGIN = 6  # the step ends closer to a parallel singularity than the margin
SERIAL_MARGIN = 7  # ... or to a serial one
BAD_STATE = 8  # theta, theta_dot or pose holds NaN or inf

_FK_TOL, _FK_ITERS = 1e-14, 30  # kinematics.forward_kinematics defaults
_PARALLEL_TOL = 1e-12  # jacobians._PARALLEL_TOL: below this parallel measure A counts as singular
# Columns whose cosine is below the tolerance count as orthogonal; singular values are then exact to
# O(tol^2) relative where they are well separated (only there does the ratio approach the margin).
_JACOBI_TOL, _JACOBI_SWEEPS = 1e-10, 30


def _jit(func: Callable, inline: str = "never", refcounts: bool = True) -> Callable:
    """njit with the on-disk cache (module docstring); if no cache directory is writable, numba refuses
    cache=True at decoration, so compile in every process instead of failing the import."""
    options: dict[str, object] = {"error_model": "numpy", "inline": inline}
    if not refcounts:
        options["_nrt"] = False  # `kernel`'s docstring
    try:
        return njit(cache=True, **options)(func)
    except RuntimeError:  # "cannot cache function ...: no locator available for file ..."
        # Raised here, not at the decorator: one location, so the warning filter shows it once for all kernels.
        warnings.warn("rrr3_model.fast: no writable numba cache directory; the kernels compile in every process "
                      "(set NUMBA_CACHE_DIR to a writable directory to keep the compiled code)", stacklevel=1)
        return njit(**options)(func)


def refresh_caches(module: str, dispatchers: Sequence[Callable], dependencies: Sequence[ModuleType]) -> None:
    """Recompile the cached `dispatchers` of `module` (their file's name) when a dependency's source changed.

    Why: numba keys a function's cache by its own file only (a documented limitation: changes in functions
    defined in another file are not detected), and a kernel holds the machine code of the kernels it calls; after
    an edit of those it would go on running their old code. The stamp, a hash of the dependencies' sources, is
    kept beside the cache; call this at import, before the first call loads the cache.
    """
    paths = [d.stats.cache_path for d in dispatchers]
    if not paths or paths[0] is None:  # no cache: every process compiles anyway
        return
    digest = hashlib.sha256(b"".join(Path(str(m.__file__)).read_bytes() for m in dependencies)).hexdigest()
    stamp = Path(paths[0]) / f"{Path(module).stem}.dependencies"
    try:
        if stamp.read_text() == digest:
            return
    except OSError:
        pass  # none yet: whatever is cached may predate the dependencies
    for d in dispatchers:
        d.recompile()  # numba's own: drops the cache index; with nothing compiled yet, compiles nothing now
    tmp = stamp.with_name(f"{stamp.name}.{os.getpid()}")
    try:
        tmp.write_text(digest)
        tmp.replace(stamp)  # atomic: processes importing at once each write the same digest
    except OSError:
        pass  # not writable: the caches are then not written either


def kernel(func: Callable) -> Callable:
    """_jit without numba's reference counting, for the functions that only read and write arrays they are given.

    Why: numba increments and decrements the reference count of every array argument (and of every array of a
    workspace tuple) at the entry and the exits of a compiled function, atomic operations of a few ns each; its
    pruning pass removes the pairs only where the function has a single exit, and these kernels return a status
    code from many places. In a perf profile of the batched loop that bookkeeping took more than half of its
    compiled time.
    The caller holds every array for the duration of the call, so the counts are not needed here. numba's
    `_nrt=False` (the NRT-free mode of its own test suite) leaves them out; an allocation inside such a function
    is a compile error, so nothing can rely on the missing counts. Public for rrr3_bringup.batch's loop.
    """
    return _jit(func, refcounts=False)


def _jit_inline(func: Callable) -> Callable:
    """_jit for the small helpers, inlined into their callers: calls passing arrays cost more than their bodies
    (rk4_step_kernel 6.7 -> 5.5 us), while inlining the big ones as well tripled the first compile."""
    return _jit(func, inline="always")


def _pack(robot: RobotParams) -> np.ndarray:
    p = np.zeros(_N_CONSTANTS)
    p[_O:_O + 6] = robot.base_joints.ravel()
    p[_L1], p[_L2], p[_L3] = robot.l1, robot.l2, robot.l3
    p[_COS_PJA:_COS_PJA + 3] = np.cos(robot.platform_joint_angles)
    p[_SIN_PJA:_SIN_PJA + 3] = np.sin(robot.platform_joint_angles)
    p[_MT:_MT + 21] = mass_matrix_total(robot)
    p[_WG:_WG + 21] = gravity_wrench(robot)
    p[_CP], p[_CD] = robot.proximal.com / robot.l1, robot.distal.com / robot.l2
    f = robot.friction
    p[[_AV, _AC, _PV, _PC, _SMOOTH]] = (
        f.active_viscous, f.active_coulomb, f.passive_viscous, f.passive_coulomb, f.coulomb_smoothing
    )
    p[_FRICTION_ON] = 1.0 if f.any else 0.0
    p.setflags(write=False)
    return p


_CONSTANTS: dict[int, tuple[weakref.ref, np.ndarray]] = {}


def robot_constants(robot: RobotParams) -> np.ndarray:
    """The robot packed into the float vector the kernels read; packed once per (immutable) RobotParams object."""
    key = id(robot)
    hit = _CONSTANTS.get(key)
    if hit is not None and hit[0]() is robot:
        return hit[1]
    packed = _pack(robot)
    # The callback holds the dict itself: at interpreter exit the module global may already be None.
    _CONSTANTS[key] = (weakref.ref(robot, lambda _ref, k=key, d=_CONSTANTS: d.pop(k, None)), packed)
    return packed


# ---------------------------------------------------------------- small dense algebra (3 x 3)

Work = tuple  # the scratch arrays of `_workspace`


@_jit
def _workspace() -> Work:
    """Scratch arrays of the helpers below, allocated once per kernel call (or once per plant) and shared by them.

    Five arrays whose rows the kernels name (a call from Python unboxes each array of a tuple, so fewer and
    larger arrays make the plant's per-sample calls cheaper):
      legs (4, 3, 2): a_i, d_i, b_i, d_dot_i;  mats (5, 3, 3): LU factors of A (or of M, the Newton Jacobian),
      J = A^-1 B, beta rows, M, friction rows;  rel (3, 2, 3): Rel_i;
      vecs (5, 3): xdot, Jdot thetadot, rhs / residual, the v_x and v_y rows of a distal link's T_j;  pivots (3,).
    """
    return np.empty((4, 3, 2)), np.empty((5, 3, 3)), np.empty((3, 2, 3)), np.empty((5, 3)), np.empty(3, np.int64)


@_jit_inline
def _lu3(m: np.ndarray, piv: np.ndarray) -> bool:
    """LU with partial pivoting in place (LAPACK getrf); False on an exactly zero pivot, as numpy's solve raises."""
    for k in range(3):
        r = k
        for i in range(k + 1, 3):
            if abs(m[i, k]) > abs(m[r, k]):
                r = i
        piv[k] = r
        if m[r, k] == 0.0:
            return False
        if r != k:
            for j in range(3):
                m[k, j], m[r, j] = m[r, j], m[k, j]
        for i in range(k + 1, 3):
            m[i, k] /= m[k, k]
            for j in range(k + 1, 3):
                m[i, j] -= m[i, k] * m[k, j]
    return True


@_jit_inline
def _lu_solve3(lu: np.ndarray, piv: np.ndarray, x: np.ndarray) -> None:
    """x <- A^-1 x for the factors of `_lu3`."""
    for k in range(3):
        r = piv[k]
        x[k], x[r] = x[r], x[k]
    for i in range(1, 3):
        for j in range(i):
            x[i] -= lu[i, j] * x[j]
    for i in range(2, -1, -1):
        for j in range(i + 1, 3):
            x[i] -= lu[i, j] * x[j]
        x[i] /= lu[i, i]


@kernel
def _singular_value_ratio(m: np.ndarray) -> float:
    """sigma_min / sigma_max of a 3x3 matrix (overwritten) by one-sided Jacobi: rotate columns until orthogonal."""
    for _ in range(_JACOBI_SWEEPS):
        rotated = False
        for p in range(2):
            for q in range(p + 1, 3):
                alpha = m[0, p] ** 2 + m[1, p] ** 2 + m[2, p] ** 2
                beta = m[0, q] ** 2 + m[1, q] ** 2 + m[2, q] ** 2
                gamma = m[0, p] * m[0, q] + m[1, p] * m[1, q] + m[2, p] * m[2, q]
                if abs(gamma) <= _JACOBI_TOL * math.sqrt(alpha * beta):
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                t = math.copysign(1.0, zeta) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                s = c * t
                for i in range(3):
                    mp, mq = m[i, p], m[i, q]
                    m[i, p] = c * mp - s * mq
                    m[i, q] = s * mp + c * mq
        if not rotated:
            break
    lo, hi = math.inf, 0.0
    for j in range(3):
        n = math.sqrt(m[0, j] ** 2 + m[1, j] ** 2 + m[2, j] ** 2)
        lo, hi = min(lo, n), max(hi, n)
    return lo / hi


# ---------------------------------------------------------------- kinematics

@_jit_inline
def _proximal(p: np.ndarray, theta: np.ndarray, a: np.ndarray) -> None:
    """a_i = A_i - O_i = l1 u(theta_i), (3, 2)."""
    for i in range(3):
        a[i, 0], a[i, 1] = p[_L1] * math.cos(theta[i]), p[_L1] * math.sin(theta[i])


@_jit_inline
def _distal(p: np.ndarray, pose: np.ndarray, a: np.ndarray, d: np.ndarray, b: np.ndarray) -> None:
    """b_i = B_i - C = -l3 u(phi + phi_i - phi) (eq. 4-6) and d_i = B_i - A_i, (3, 2); u by the angle-sum rule."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    for i in range(3):
        ci, si = p[_COS_PJA + i], p[_SIN_PJA + i]
        b[i, 0], b[i, 1] = -p[_L3] * (c * ci - s * si), -p[_L3] * (s * ci + c * si)
        d[i, 0] = (pose[0] + b[i, 0]) - (p[_O + 2 * i] + a[i, 0])
        d[i, 1] = (pose[1] + b[i, 1]) - (p[_O + 2 * i + 1] + a[i, 1])


@_jit_inline
def _legs(p: np.ndarray, theta: np.ndarray, pose: np.ndarray, a: np.ndarray, d: np.ndarray, b: np.ndarray) -> None:
    """a_i = A_i - O_i, d_i = B_i - A_i, b_i = B_i - C (jacobians.leg_geometry), each (3, 2); eq. 4-7."""
    _proximal(p, theta, a)
    _distal(p, pose, a, d, b)


@_jit_inline
def _parallel_jacobian(d: np.ndarray, b: np.ndarray, am: np.ndarray) -> None:
    """Rows A_i. = [d_i^T, b_i x d_i] of A xdot = B thetadot."""
    for i in range(3):
        am[i, 0], am[i, 1] = d[i, 0], d[i, 1]
        am[i, 2] = b[i, 0] * d[i, 1] - b[i, 1] * d[i, 0]


@_jit_inline
def _scaled_parallel_jacobian(p: np.ndarray, d: np.ndarray, b: np.ndarray, m: np.ndarray) -> None:
    """A with rows scaled to unit distal links and the rotation column / l3 (jacobians.parallel_measure)."""
    for i in range(3):
        m[i, 0], m[i, 1] = d[i, 0] / p[_L2], d[i, 1] / p[_L2]
        m[i, 2] = (b[i, 0] * d[i, 1] - b[i, 1] * d[i, 0]) / p[_L2] * (1.0 / p[_L3])


@kernel
def _factor_parallel_jacobian(p: np.ndarray, d: np.ndarray, b: np.ndarray, lu: np.ndarray, piv: np.ndarray,
                              scratch: np.ndarray) -> bool:
    """LU of A into lu, piv; False where jacobians.check_parallel refuses A (parallel measure < _PARALLEL_TOL).

    The measure is bounded below by |det A_s| / |A_s|_F^3 (sigma_1 sigma_2 sigma_3 = |det|, sigma_max <= |A_s|_F,
    A_s the scaled A), nearly free from the LU; only when that bound is below the tolerance is the measure itself
    computed (in `scratch`).
    """
    _scaled_parallel_jacobian(p, d, b, scratch)
    fro2 = 0.0
    for i in range(3):
        fro2 += scratch[i, 0] ** 2 + scratch[i, 1] ** 2 + scratch[i, 2] ** 2
    _parallel_jacobian(d, b, lu)
    if not _lu3(lu, piv):
        return False
    det_scaled = abs(lu[0, 0] * lu[1, 1] * lu[2, 2]) / (p[_L2] ** 3 * p[_L3])
    if det_scaled >= _PARALLEL_TOL * fro2 * math.sqrt(fro2):
        return True
    return _singular_value_ratio(scratch) >= _PARALLEL_TOL


@kernel
def _forward_kinematics(p: np.ndarray, theta: np.ndarray, guess: np.ndarray, pose: np.ndarray, ws: Work) -> int:
    """Branch-tracking FK into `pose`: Newton on 1/2 (|d_i|^2 - l2^2) = 0 from `guess` (kinematics._newton_pose)."""
    legs, mats, _, vecs, piv = ws
    a, d, b, jac, f = legs[0], legs[1], legs[2], mats[0], vecs[2]
    for k in range(3):
        pose[k] = guess[k]
    _proximal(p, theta, a)
    for it in range(_FK_ITERS + 1):
        _distal(p, pose, a, d, b)
        closed = True
        for i in range(3):
            f[i] = 0.5 * (d[i, 0] ** 2 + d[i, 1] ** 2 - p[_L2] ** 2)
            closed = closed and abs(f[i]) < _FK_TOL
        if closed:
            return OK
        if it == _FK_ITERS:
            break
        _parallel_jacobian(d, b, jac)
        if not _lu3(jac, piv):
            return FK_SINGULAR
        _lu_solve3(jac, piv, f)
        for k in range(3):
            pose[k] -= f[k]
    return FK_DIVERGED


@kernel
def _task_velocity(p: np.ndarray, theta: np.ndarray, theta_dot: np.ndarray, pose: np.ndarray,
                   xd: np.ndarray, ws: Work) -> int:
    """xdot = A^-1 B thetadot (jacobians.task_velocity) into `xd`."""
    legs, mats, _, _, piv = ws
    a, d, b, am, scratch = legs[0], legs[1], legs[2], mats[0], mats[3]
    _legs(p, theta, pose, a, d, b)
    if not _factor_parallel_jacobian(p, d, b, am, piv, scratch):
        return PARALLEL_SINGULAR
    for i in range(3):
        xd[i] = (a[i, 0] * d[i, 1] - a[i, 1] * d[i, 0]) * theta_dot[i]
    _lu_solve3(am, piv, xd)
    return OK


# ---------------------------------------------------------------- dynamics

@_jit_inline
def _joint_friction(rows: np.ndarray, theta_dot: np.ndarray, viscous: float, coulomb: float, smooth: float,
                    tau_f: np.ndarray) -> None:
    """tau_f -= w_k (viscous w_k . thetadot + coulomb tanh(w_k . thetadot / smooth)) for the 3 joint-rate rows w_k."""
    for k in range(3):
        w = rows[k, 0] * theta_dot[0] + rows[k, 1] * theta_dot[1] + rows[k, 2] * theta_dot[2]
        t = viscous * w + coulomb * math.tanh(w / smooth)
        for j in range(3):
            tau_f[j] -= rows[k, j] * t


@_jit_inline
def _add_body(p: np.ndarray, j: int, w: np.ndarray, vx: np.ndarray, vy: np.ndarray, tdd_w: float, tdd_x: float,
              tdd_y: float, m: np.ndarray, rhs: np.ndarray) -> None:
    """Body j's share of eq. 22: m += T_j^T M_j T_j (upper triangle), rhs += T_j^T (W_j^g - M_j Tdot_j thetadot).

    w, vx, vy are the rows of T_j; tdd_* the entries of Tdot_j thetadot.
    """
    inertia, mass = p[_MT + 3 * j], p[_MT + 3 * j + 1]
    fw = p[_WG + 3 * j] - inertia * tdd_w
    fx, fy = p[_WG + 3 * j + 1] - mass * tdd_x, p[_WG + 3 * j + 2] - mass * tdd_y
    for r in range(3):
        rhs[r] += w[r] * fw + vx[r] * fx + vy[r] * fy
        for c in range(r, 3):
            m[r, c] += inertia * w[r] * w[c] + mass * (vx[r] * vx[c] + vy[r] * vy[c])


@kernel
def _forward_dynamics(p: np.ndarray, theta: np.ndarray, theta_dot: np.ndarray, tau: np.ndarray, pose: np.ndarray,
                      out: np.ndarray, ws: Work) -> int:
    """thetaddot = M^-1 (tau + tau_f - C thetadot - G) (eq. 22-23) into `out`; dynamics._rates/_assemble in loops."""
    legs = ws[0]
    _legs(p, theta, pose, legs[0], legs[1], legs[2])
    return _dynamics_from_legs(p, theta_dot, tau, out, ws)


@kernel
def _dynamics_from_legs(p: np.ndarray, theta_dot: np.ndarray, tau: np.ndarray, out: np.ndarray, ws: Work) -> int:
    """`_forward_dynamics` with the leg vectors a, d, b of the state already in ws: `_forward_kinematics`
    leaves them there at the pose it returns, so the integrator does not recompute their 8 sines and cosines."""
    legs, mats, rel, vecs, piv = ws
    a, d, b, dd = legs[0], legs[1], legs[2], legs[3]
    lu, jm, beta, m, rows = mats[0], mats[1], mats[2], mats[3], mats[4]
    xd, q, rhs, vx, vy = vecs[0], vecs[1], vecs[2], vecs[3], vecs[4]
    if not _factor_parallel_jacobian(p, d, b, lu, piv, m):  # m is scratch until M is summed
        return PARALLEL_SINGULAR
    # J = A^-1 B (xdot = J thetadot), column j solves A x = bd_j e_j.
    for j in range(3):
        for r in range(3):
            q[r] = 0.0
        q[j] = a[j, 0] * d[j, 1] - a[j, 1] * d[j, 0]
        _lu_solve3(lu, piv, q)
        for r in range(3):
            jm[r, j] = q[r]
    l2sq = p[_L2] ** 2
    cp, cd = p[_CP], p[_CD]
    # Rel_i: d(d_i)/dt = Rel_i thetadot = (v_C + phidot E b_i) - theta_i_dot E a_i; beta_i_dot = beta_i . thetadot.
    for i in range(3):
        for j in range(3):
            rx = jm[0, j] - b[i, 1] * jm[2, j]
            ry = jm[1, j] + b[i, 0] * jm[2, j]
            if j == i:
                rx += a[i, 1]
                ry -= a[i, 0]
            rel[i, 0, j], rel[i, 1, j] = rx, ry
            beta[i, j] = (-d[i, 1] * rx + d[i, 0] * ry) / l2sq
    # xdot, d_dot_i, and Jdot thetadot = A^-1 (Bdot thetadot - Adot xdot) (dynamics._twist_shape_dot).
    for r in range(3):
        xd[r] = jm[r, 0] * theta_dot[0] + jm[r, 1] * theta_dot[1] + jm[r, 2] * theta_dot[2]
    for i in range(3):
        for c in range(2):
            dd[i, c] = rel[i, c, 0] * theta_dot[0] + rel[i, c, 1] * theta_dot[1] + rel[i, c, 2] * theta_dot[2]
        adx, ady = -theta_dot[i] * a[i, 1], theta_dot[i] * a[i, 0]
        bdx, bdy = -xd[2] * b[i, 1], xd[2] * b[i, 0]
        am_dot_rot = bdx * d[i, 1] - bdy * d[i, 0] + b[i, 0] * dd[i, 1] - b[i, 1] * dd[i, 0]
        bd_dot = adx * d[i, 1] - ady * d[i, 0] + a[i, 0] * dd[i, 1] - a[i, 1] * dd[i, 0]
        q[i] = bd_dot * theta_dot[i] - (dd[i, 0] * xd[0] + dd[i, 1] * xd[1] + am_dot_rot * xd[2])
    _lu_solve3(lu, piv, q)
    # Body by body (dynamics._assemble order): M = sum_j T_j^T M_j T_j and
    # rhs = tau - sum_j T_j^T (M_j Tdot_j thetadot - W_j^g) (eq. 22), T_j the rows (omega, v_x, v_y) of body j.
    m[:] = 0.0
    for j in range(3):
        rhs[j] = tau[j]
    for i in range(3):
        # Proximal link i: T_j = [e_i; cp E a_i e_i^T], Tdot_j thetadot = (0, -cp theta_i_dot^2 a_i).
        w2 = theta_dot[i] ** 2
        tx, ty = -cp * a[i, 1], cp * a[i, 0]
        mass = p[_MT + 3 * i + 1]
        m[i, i] += p[_MT + 3 * i] + mass * (tx * tx + ty * ty)
        fx = p[_WG + 3 * i + 1] + mass * cp * w2 * a[i, 0]  # W^g - M_j Tdot_j thetadot
        fy = p[_WG + 3 * i + 2] + mass * cp * w2 * a[i, 1]
        rhs[i] += tx * fx + ty * fy
    for i in range(3):
        # Distal link i: omega row beta_i, v rows KA_i + cd E d_i beta_i^T; Tdot_j thetadot from
        # Rel_dot_i thetadot = (Jdot thetadot)[:2] + phidot E b_dot_i + (Jdot thetadot)[2] E b_i + theta_i_dot^2 a_i.
        w2 = theta_dot[i] ** 2
        for j in range(3):
            vx[j] = -cd * d[i, 1] * beta[i, j]
            vy[j] = cd * d[i, 0] * beta[i, j]
        vx[i] -= a[i, 1]
        vy[i] += a[i, 0]
        rdx = q[0] - xd[2] * xd[2] * b[i, 0] - b[i, 1] * q[2] + w2 * a[i, 0]
        rdy = q[1] - xd[2] * xd[2] * b[i, 1] + b[i, 0] * q[2] + w2 * a[i, 1]
        beta_ddot = (-d[i, 1] * rdx + d[i, 0] * rdy) / l2sq  # omega row of Tdot, times thetadot
        beta_dot = (-d[i, 1] * dd[i, 0] + d[i, 0] * dd[i, 1]) / l2sq
        tdx = -w2 * a[i, 0] - cd * d[i, 1] * beta_ddot - cd * dd[i, 1] * beta_dot
        tdy = -w2 * a[i, 1] + cd * d[i, 0] * beta_ddot + cd * dd[i, 0] * beta_dot
        _add_body(p, 3 + i, beta[i], vx, vy, beta_ddot, tdx, tdy, m, rhs)
    # Platform: T_j = [J_2; J_0; J_1], Tdot_j thetadot = Jdot thetadot.
    _add_body(p, 6, jm[2], jm[0], jm[1], q[2], q[0], q[1], m, rhs)
    m[1, 0], m[2, 0], m[2, 1] = m[0, 1], m[0, 2], m[1, 2]
    if p[_FRICTION_ON] != 0.0:
        rows[:] = 0.0
        for i in range(3):
            rows[i, i] = 1.0  # actuated joint rate theta_i
        _joint_friction(rows, theta_dot, p[_AV], p[_AC], p[_SMOOTH], rhs)
        for i in range(3):
            for j in range(3):
                rows[i, j] = beta[i, j] - (1.0 if i == j else 0.0)  # elbow rate beta_i - theta_i
        _joint_friction(rows, theta_dot, p[_PV], p[_PC], p[_SMOOTH], rhs)
        for i in range(3):
            for j in range(3):
                rows[i, j] = jm[2, j] - beta[i, j]  # platform joint rate phi - beta_i
        _joint_friction(rows, theta_dot, p[_PV], p[_PC], p[_SMOOTH], rhs)
    if not _lu3(m, piv):
        return PARALLEL_SINGULAR
    _lu_solve3(m, piv, rhs)
    for j in range(3):
        out[j] = rhs[j]
    return OK


@_jit
def forward_dynamics_kernel(p: np.ndarray, theta: np.ndarray, theta_dot: np.ndarray, tau: np.ndarray,
                            pose: np.ndarray, out: np.ndarray) -> tuple[int, int]:
    """thetaddot into `out` for n states, arrays (n, 3); returns (status, index of the failing state or -1)."""
    ws = _workspace()
    for n in range(theta.shape[0]):
        for j in range(3):
            if not (math.isfinite(theta[n, j]) and math.isfinite(theta_dot[n, j]) and math.isfinite(tau[n, j])
                    and math.isfinite(pose[n, j])):
                return BAD_STATE, n
        status = _forward_dynamics(p, theta[n], theta_dot[n], tau[n], pose[n], out[n], ws)
        if status != OK:
            return status, n
    return OK, -1


@kernel
def forward_dynamics_checked(p: np.ndarray, theta: np.ndarray, theta_dot: np.ndarray, tau: np.ndarray,
                             pose: np.ndarray, out: np.ndarray, ws: Work) -> int:
    """thetaddot of one state (arrays (3,)) into `out`, BAD_STATE where an input is NaN or inf."""
    for j in range(3):
        if not (math.isfinite(theta[j]) and math.isfinite(theta_dot[j]) and math.isfinite(tau[j])
                and math.isfinite(pose[j])):
            return BAD_STATE
    return _forward_dynamics(p, theta, theta_dot, tau, pose, out, ws)


@_jit_inline
def _det3(m: np.ndarray) -> float:
    return (m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1]) - m[0, 1] * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
            + m[0, 2] * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0]))


@kernel
def _parallel_measure(m: np.ndarray, margin: float) -> float:
    """sigma_min / sigma_max of the scaled A in `m` (overwritten), or the lower bound |det| / |m|_F^3 when that
    already clears `margin` (sigma_1 sigma_2 sigma_3 = |det|, sigma_max <= |m|_F): Jacobi only near the margin."""
    fro2 = 0.0
    for i in range(3):
        fro2 += m[i, 0] ** 2 + m[i, 1] ** 2 + m[i, 2] ** 2
    bound = abs(_det3(m)) / (fro2 * math.sqrt(fro2))
    if bound >= 2.0 * margin:  # a factor 2 of slack for the round-off of the determinant
        return bound
    return _singular_value_ratio(m)


RK4Work = tuple  # the scratch arrays of `rk4_workspace`


@_jit
def rk4_workspace() -> RK4Work:
    """Everything `rk4_into` writes besides its outputs, allocated once for many steps."""
    # _workspace; rows xdot, stage theta, thetadot, pose guess, pose; k_s = (thetadot, thetaddot) of stage s
    return _workspace(), np.empty((5, 3)), np.zeros((4, 3)), np.zeros((4, 3))


@kernel
def rk4_into(p: np.ndarray, theta: np.ndarray, theta_dot: np.ndarray, pose: np.ndarray, tau: np.ndarray,
             dt: float, margin: float, rw: RK4Work, th_n: np.ndarray, thd_n: np.ndarray, pose_n: np.ndarray,
             measures: np.ndarray) -> int:
    """One RK4 step (integrate.rk4_step) into th_n, thd_n, pose_n; tau (3, 3) holds the torque at t, t + dt/2,
    t + dt. Returns the status; `measures` gets (parallel, serial) at t + dt, the parallel one as in
    `_parallel_measure`."""
    measures[0], measures[1] = math.nan, math.nan
    for j in range(3):
        if not (math.isfinite(theta[j]) and math.isfinite(theta_dot[j]) and math.isfinite(pose[j])):
            return BAD_STATE
        for r in range(3):
            if not math.isfinite(tau[r, j]):
                return BAD_TORQUE
    ws, vecs, kv, ka = rw
    xd, th, thd, guess, pose_s = vecs[0], vecs[1], vecs[2], vecs[3], vecs[4]
    status = _task_velocity(p, theta, theta_dot, pose, xd, ws)
    if status != OK:
        return status
    for s in range(4):
        h = 0.0 if s == 0 else (dt if s == 3 else 0.5 * dt)
        prev = max(s - 1, 0)
        for j in range(3):
            th[j] = theta[j] + h * kv[prev, j] if s > 0 else theta[j]
            thd[j] = theta_dot[j] + h * ka[prev, j] if s > 0 else theta_dot[j]
            guess[j] = pose[j] + h * xd[j]
        status = _forward_kinematics(p, th, guess, pose_s, ws)
        if status == OK:  # the legs at (th, pose_s) are in ws
            status = _dynamics_from_legs(p, thd, tau[(s + 1) // 2], ka[s], ws)
        if status != OK:
            return status
        for j in range(3):
            kv[s, j] = thd[j]
    finite = True
    for j in range(3):
        th_n[j] = theta[j] + dt / 6.0 * (kv[0, j] + 2 * kv[1, j] + 2 * kv[2, j] + kv[3, j])
        thd_n[j] = theta_dot[j] + dt / 6.0 * (ka[0, j] + 2 * ka[1, j] + 2 * ka[2, j] + ka[3, j])
        guess[j] = pose[j] + dt * xd[j]
        finite = finite and math.isfinite(th_n[j]) and math.isfinite(thd_n[j])
    if not finite:
        return NON_FINITE
    status = _forward_kinematics(p, th_n, guess, pose_n, ws)
    if status != OK:
        return status
    # jacobians.singularity_measures: A scaled to unit distal rows and rotation column / l3; min |B_ii| / (l1 l2).
    legs, mats = ws[0], ws[1]
    a, d, b, am = legs[0], legs[1], legs[2], mats[0]  # the legs at (th_n, pose_n), left by _forward_kinematics
    _scaled_parallel_jacobian(p, d, b, am)
    serial = math.inf
    for i in range(3):
        serial = min(serial, abs(a[i, 0] * d[i, 1] - a[i, 1] * d[i, 0]) / (p[_L1] * p[_L2]))
    # The exact parallel measure whenever a message will quote it; the cheap bound otherwise.
    parallel = _parallel_measure(am, margin) if serial >= margin else _singular_value_ratio(am)
    measures[0], measures[1] = parallel, serial
    if parallel < margin:
        return PARALLEL_MARGIN
    if serial < margin:
        return SERIAL_MARGIN
    return OK


@_jit
def rk4_step_kernel(p: np.ndarray, theta: np.ndarray, theta_dot: np.ndarray, pose: np.ndarray, tau: np.ndarray,
                    dt: float, margin: float) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, float, float]:
    """One RK4 step (integrate.rk4_step); tau (3, 3) holds the torque at t, t + dt/2, t + dt.

    Returns (status, theta, theta_dot, pose, parallel measure, serial measure) at t + dt (`rk4_into`).
    """
    th_n, thd_n, pose_n, measures = np.empty(3), np.empty(3), np.empty(3), np.empty(2)
    status = rk4_into(p, theta, theta_dot, pose, tau, dt, margin, rk4_workspace(), th_n, thd_n, pose_n, measures)
    return status, th_n, thd_n, pose_n, measures[0], measures[1]


# Public names for compiled callers (rrr3_sim.plant_kernels, rrr3_bringup.batch): the same kernels, not copies.
inline = _jit_inline  # the decorator of their small helpers
workspace = _workspace
forward_dynamics_into = _forward_dynamics
dynamics_from_legs = _dynamics_from_legs  # ws of an `rk4_into` that returned OK holds the legs of its result


# ---------------------------------------------------------------- Python wrappers

_FK_DIVERGED_MSG = (
    "forward kinematics did not converge from the previous pose: the mechanism is at or near a "
    "parallel singularity (or the step was too large to track its assembly mode)"
)
_MESSAGES = {
    FK_SINGULAR: "forward kinematics met a singular parallel Jacobian",
    FK_DIVERGED: _FK_DIVERGED_MSG,
    PARALLEL_SINGULAR: "parallel singularity: the parallel Jacobian A is singular at this configuration",
}

TorqueInput = np.ndarray | Callable[[float], np.ndarray]


def _torque(value: object) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        v = None
    if v is None or v.shape != (3,):
        raise ValueError(f"'tau' must have shape (3,) (or be a function of t returning that), got {value!r}")
    return v


def stage_torques(tau: TorqueInput, t: float, dt: float) -> np.ndarray:
    """The (3, 3) torques at t, t + dt/2, t + dt that rk4_step_kernel takes: tau constant (3,) or a function of t."""
    out = np.empty((3, 3))
    if callable(tau):
        for k, h in enumerate((0.0, 0.5 * dt, dt)):
            out[k] = _torque(tau(t + h))
    else:
        out[:] = _torque(tau)
    return out


def _state_vector(name: str, value: np.ndarray) -> np.ndarray:
    """`value` as the float64 (3,) array the kernel is compiled for (as is, when it already is one)."""
    if type(value) is np.ndarray and value.dtype == np.float64 and value.shape == (3,):
        return value
    v = np.asarray(value, dtype=np.float64)
    if v.shape != (3,):
        raise ValueError(f"'{name}' must have shape (3,), got {v.shape}")
    return v


def integration_error(status: int, t: float, dt: float, parallel: float, serial: float,
                      margin: float) -> SingularityError:
    """The SingularityError of a failed `rk4_into` status (not BAD_STATE / BAD_TORQUE) for the step from t."""
    if status == NON_FINITE:
        return SingularityError(f"integration produced non-finite values at t = {t + dt:.6g} s")
    if status in (PARALLEL_MARGIN, SERIAL_MARGIN):
        kind = "parallel" if status == PARALLEL_MARGIN else "serial"
        return SingularityError(
            f"{kind} singularity reached at t = {t + dt:.6g} s: measures parallel {parallel:.3g}, "
            f"serial {serial:.3g} < margin {margin:.3g}; stopping instead of integrating on"
        )
    return SingularityError(_MESSAGES[status])


def step_error(status: int, t: float, theta: np.ndarray, theta_dot: np.ndarray, pose: np.ndarray, tau: np.ndarray,
                dt: float, parallel: float, serial: float, margin: float) -> Exception:
    """The error integrate.rk4_step raises for a failed `rk4_into` status (tau: the stage torques)."""
    if status == BAD_STATE:
        state = {"theta": theta, "theta_dot": theta_dot, "pose": pose}
        name = next(n for n, v in state.items() if not np.all(np.isfinite(v)))
        return ValueError(f"'{name}' contains NaN or infinite values: {state[name]!r}")
    if status == BAD_TORQUE:
        return ValueError(f"'tau' contains NaN or infinite values: {tau!r}")
    return integration_error(status, t, dt, parallel, serial, margin)


def rk4_step(robot: RobotParams, t: float, theta: np.ndarray, theta_dot: np.ndarray, pose: np.ndarray,
             tau: np.ndarray, dt: float, margin: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(theta, theta_dot, pose) one RK4 step after t; tau from `stage_torques`. Errors as integrate.rk4_step's."""
    theta, theta_dot, pose = (_state_vector(n, v) for n, v in (("theta", theta), ("theta_dot", theta_dot),
                                                                ("pose", pose)))
    status, th, thd, ps, par, ser = rk4_step_kernel(robot_constants(robot), theta, theta_dot, pose, tau, float(dt),
                                                    float(margin))
    if status != OK:
        raise step_error(status, t, theta, theta_dot, pose, tau, dt, par, ser, margin)
    return th, thd, ps


def forward_dynamics(robot: RobotParams, theta: np.ndarray, theta_dot: np.ndarray, tau: np.ndarray,
                     pose: np.ndarray) -> np.ndarray:
    """thetaddot (..., 3) as dynamics.forward_dynamics (arguments broadcast), one compiled loop over the states."""
    named = {"theta": theta, "theta_dot": theta_dot, "tau": tau, "pose": pose}
    args = [np.asarray(v, dtype=np.float64) for v in named.values()]
    for name, a in zip(named, args, strict=True):
        if a.ndim == 0 or a.shape[-1] != 3:
            raise ValueError(f"'{name}' must have shape (..., 3), got {a.shape}")
    shape = args[0].shape
    if any(a.shape != shape for a in args):
        args = np.broadcast_arrays(*args)
        shape = args[0].shape
    flat = [np.ascontiguousarray(a).reshape(-1, 3) for a in args]
    out = np.empty_like(flat[0])
    status, n = forward_dynamics_kernel(robot_constants(robot), *flat, out)
    if status == BAD_STATE:
        name, row = next((k, a[n]) for k, a in zip(named, flat, strict=True) if not np.all(np.isfinite(a[n])))
        raise ValueError(f"'{name}' contains NaN or infinite values (state {n} of the batch): {row!r}")
    if status != OK:
        raise SingularityError(f"{_MESSAGES[status]} (state {n} of the batch)")
    return out.reshape(shape)
