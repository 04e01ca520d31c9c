"""Fixed-step RK4 integration of the actuated-coordinate dynamics, tracking the assembly mode.

The state is (t, theta, thetadot) plus the platform pose, which fixes the assembly mode: at every
stage the pose is found by Newton from the previous one (`forward_kinematics`), so the actuated
coordinates are a valid chart only away from parallel singularities. A step that ends with a
singularity measure below the margin raises `SingularityError` instead of integrating on.

Backends: `rk4_step` runs the compiled kernel of `rrr3_model.fast` (numba, same results to round-off)
when numba is importable, else this module's numpy code, which stays the reference. Choose with the
`backend` argument: numpy | numba | auto (the default: numba when installed). No environment variable
chooses it: the plant takes it from its configuration (`PlantConfig.backend`).
"""

from __future__ import annotations

import functools
import importlib.util
import math
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from rrr3_model.dynamics import forward_dynamics
from rrr3_model.jacobians import singularity_measures, task_velocity
from rrr3_model.kinematics import SingularityError, as_array, forward_kinematics
from rrr3_model.params import RobotParams

TorqueInput = np.ndarray | Callable[[float], np.ndarray]
DEFAULT_MARGIN = 0.02  # singularity measure (0 singular, 1 isotropic) at which integration stops
# The smallest margin allowed. Near a parallel singularity two assembly modes of the platform come together;
# with margin 0 only the failure of Newton's forward kinematics stops a run, at a point that depends on the
# step. Measured by bench/singularity_margin.py (the six PID falls of the gravity set, the 1 ms step against a
# 10 us reference, closed loop): from margin 0.002 on both stop in the same period with |theta| agreeing to 1e-7
# rad; below it the 1 ms step crosses a dip the reference stops at and goes on (up to 564 periods, 0.17 rad).
# 0.005 keeps 2.5x.
MIN_MARGIN = 0.005
BACKENDS = ("auto", "numpy", "numba")


class BackendError(ValueError):
    """An unknown integration backend, or 'numba' asked for without numba installed."""


@functools.cache
def _numba_available() -> bool:
    return importlib.util.find_spec("numba") is not None


def resolve_backend(backend: str = "auto") -> str:
    """'numpy' or 'numba' for a `backend` name ('auto': numba if installed)."""
    if backend not in BACKENDS:
        raise BackendError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "auto":
        return "numba" if _numba_available() else "numpy"
    if backend == "numba" and not _numba_available():
        raise BackendError("backend = 'numba' but numba is not installed (pip install numba, see requirements.txt)")
    return backend


@functools.cache
def _fast() -> ModuleType:
    from rrr3_model import fast  # on first use: numba's import and JIT cost only when wanted

    return fast


def check_margin(margin: float) -> None:
    """The singularity margin of `rk4_step`: in [MIN_MARGIN, 1) (a measure is 0 at a singularity, 1 at best)."""
    if not (MIN_MARGIN <= margin < 1.0):
        raise ValueError(
            f"'margin' must lie in [{MIN_MARGIN}, 1), got {margin!r}: below it a 1 ms step can run past the point near "
            "a singularity where a finer step stops, and where it stops then depends on the step"
        )


@dataclass(frozen=True)
class State:
    t: float
    theta: np.ndarray
    theta_dot: np.ndarray
    pose: np.ndarray  # platform (x, y, phi) of the tracked assembly mode


def make_state(robot: RobotParams, t: float, theta: np.ndarray, theta_dot: np.ndarray, pose: np.ndarray) -> State:
    """A validated state; `pose` is refined onto the loop closure of `theta`."""
    if not math.isfinite(t):
        raise ValueError(f"'t' must be a finite time in s, got {t!r}")
    theta = as_array("theta", theta, 3)
    theta_dot = as_array("theta_dot", theta_dot, 3)
    pose = as_array("pose", pose, 3)
    return State(float(t), theta.copy(), theta_dot.copy(), forward_kinematics(robot, theta, pose))


def rk4_step(robot: RobotParams, s: State, tau: TorqueInput, dt: float,
             margin: float = DEFAULT_MARGIN, backend: str = "auto") -> State:
    """One classical RK4 step of thetaddot = f(theta, thetadot, tau(t)); tau constant or a function of t.

    A function tau is evaluated at t, t + dt/2 and t + dt. `backend` is 'numba', 'numpy' or 'auto'.
    """
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"'dt' must be a finite time step > 0 s, got {dt!r}")
    check_margin(margin)
    if resolve_backend(backend) == "numba":
        fast = _fast()
        theta, theta_dot, pose = fast.rk4_step(
            robot, s.t, s.theta, s.theta_dot, s.pose, fast.stage_torques(tau, s.t, dt), dt, margin
        )
        return State(s.t + dt, theta, theta_dot, pose)
    if callable(tau):
        torque = tau
    else:
        tau_const = as_array("tau", tau, 3)

        def torque(_t: float) -> np.ndarray:
            return tau_const

    xd = task_velocity(robot, s.pose, s.theta, s.theta_dot)

    def stage(h: float, dth: np.ndarray, dthd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        th, thd = s.theta + h * dth, s.theta_dot + h * dthd
        pose = forward_kinematics(robot, th, s.pose + h * xd)
        return thd, forward_dynamics(robot, th, thd, torque(s.t + h), pose)

    k1 = stage(0.0, np.zeros(3), np.zeros(3))
    k2 = stage(0.5 * dt, *k1)
    k3 = stage(0.5 * dt, *k2)
    k4 = stage(dt, *k3)
    theta = s.theta + dt / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
    theta_dot = s.theta_dot + dt / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(theta_dot))):
        raise SingularityError(f"integration produced non-finite values at t = {s.t + dt:.6g} s")
    pose = forward_kinematics(robot, theta, s.pose + dt * xd)
    m = singularity_measures(robot, pose, theta)
    if m.parallel < margin or m.serial < margin:
        kind = "parallel" if m.parallel < margin else "serial"
        raise SingularityError(
            f"{kind} singularity reached at t = {s.t + dt:.6g} s: measures parallel {float(m.parallel):.3g}, "
            f"serial {float(m.serial):.3g} < margin {margin:.3g}; stopping instead of integrating on"
        )
    return State(s.t + dt, theta, theta_dot, pose)
