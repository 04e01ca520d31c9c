"""Compiled (numba) kernels of the plant: the disturbance table and one physics step with the next accelerometer
reading, shared by `Plant` (numba backend) and rrr3_bringup.batch, so both loops run one copy of the arithmetic.

Why: the numba backend's step from Python paid, per sample, for evaluating the disturbance at the three RK4
stage times in Python, two kernel calls (the step, then the accelerometer's dynamics at the next sample) and the
arrays passed to them: about as much as the physics itself. `physics_step` does all of it in one call and
reuses the legs the step's forward kinematics leaves for the accelerometer (as rrr3_bringup.batch did alone).

The arithmetic is the numpy backend's: stage torques tau + d(t) at t0, t0 + h/2, t0 + h, the accelerometer's
thetaddot under the held torque plus d(t_next); `disturbance_into` sums a `disturbances.CompositeDisturbance`'s
parts in their order (leaving out the zeros of the joints a part does not act on: adding them changes nothing).
Imported only with the numba backend (numba's import and the JIT cache load happen on first use).
"""

from __future__ import annotations

import math

import numpy as np

from rrr3_model import fast
from rrr3_sim import disturbances
from rrr3_sim.disturbances import (
    TABLE_HARMONIC,
    TABLE_JOINTS,
    TABLE_KIND,
    TABLE_OMEGA,
    TABLE_PHASE,
    TABLE_START,
    TABLE_STOP,
    TABLE_VALUE,
)

# Rows of `physics_step`'s output (N_OUT, 3).
OUT_THETA, OUT_THETA_DOT, OUT_POSE, OUT_DISTURBANCE, OUT_ACCELERATION, OUT_MEASURES, OUT_APPLIED = range(7)
N_OUT = 7
SENSED = 2  # column of the OUT_MEASURES row: 1.0 when rows OUT_DISTURBANCE, OUT_ACCELERATION hold the next reading


@fast.inline
def disturbance_into(t: float, table: np.ndarray, out: np.ndarray) -> None:
    """The disturbance of `table` (disturbances.disturbance_table) at time t into out (n,)."""
    for j in range(out.shape[0]):
        out[j] = 0.0
    for i in range(table.shape[0]):
        row = table[i]
        if row[TABLE_KIND] == 0.0 or not row[TABLE_START] <= t < row[TABLE_STOP]:
            continue
        value = row[TABLE_VALUE]
        if row[TABLE_KIND] == TABLE_HARMONIC:
            value = row[TABLE_VALUE] * math.sin(row[TABLE_OMEGA] * (t - row[TABLE_START]) + row[TABLE_PHASE])
        for j in range(out.shape[0]):
            if row[TABLE_JOINTS + j] != 0.0:
                out[j] = out[j] + value


@fast.kernel
def physics_step(p: np.ndarray, theta: np.ndarray, theta_dot: np.ndarray, pose: np.ndarray, tau_cmd: np.ndarray,
                 limit: float, table: np.ndarray, t0: float, h: float, margin: float, rw: fast.RK4Work,
                 stages: np.ndarray, out: np.ndarray, p_next: np.ndarray, t_next: float) -> int:
    """One RK4 step of `h` from t0 (fast.rk4_into's status): the command saturated at +-limit (np.clip's result,
    NaN included; into row OUT_APPLIED first) and held, plus the disturbance at the stage times. Rows
    OUT_THETA..OUT_POSE of `out` (N_OUT, 3) get the state at t0 + h, OUT_MEASURES the (parallel, serial) measures.
    `stages` (3, 3) is scratch.

    With t_next >= 0 (the last substep of a control period) and a good step, also the next sample's true
    disturbance d(t_next) and accelerometer reading thetaddot (robot `p_next`, torque tau + d(t_next)) into rows
    OUT_DISTURBANCE and OUT_ACCELERATION; OUT_MEASURES' third entry is then 1.0 (0.0 where those dynamics fail:
    the sample computes them again and reports the failure itself).
    """
    tau = out[OUT_APPLIED]
    for j in range(3):
        v = tau_cmd[j]
        tau[j] = -limit if v < -limit else (limit if v > limit else v)
    for r in range(3):
        disturbance_into(t0 + (0.0 if r == 0 else (0.5 * h if r == 1 else h)), table, stages[r])
        for j in range(3):
            stages[r, j] = tau[j] + stages[r, j]
    out[OUT_MEASURES, SENSED] = 0.0
    status = fast.rk4_into(p, theta, theta_dot, pose, stages, h, margin, rw, out[OUT_THETA], out[OUT_THETA_DOT],
                           out[OUT_POSE], out[OUT_MEASURES])
    if status != fast.OK or t_next < 0.0:
        return status
    d, total = out[OUT_DISTURBANCE], stages[0]
    disturbance_into(t_next, table, d)
    for j in range(3):
        total[j] = tau[j] + d[j]
    if fast.dynamics_from_legs(p_next, out[OUT_THETA_DOT], total, out[OUT_ACCELERATION], rw[0]) == fast.OK:
        out[OUT_MEASURES, SENSED] = 1.0
    return fast.OK


fast.refresh_caches(__file__, (disturbance_into, physics_step), (fast, disturbances))
