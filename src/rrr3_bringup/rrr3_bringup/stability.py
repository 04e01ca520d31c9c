"""The AFC stability bound on IN for the whole robot, along a scenario's path (beyond the single joint).

With the one-sample delay of the force and acceleration sensors, the AFC loop on the robot
M(q) qdd + C qdot + G = tau + tau_d is the matrix recursion tau_k = u_k + (1 - IN M^-1) tau_{k-1} + ...,
and with the PID's D term (the single-joint characteristic polynomial at z = -1, rrr3_control's README)
it stays stable while

    2 M(q) - IN - Kd dt / 2  is positive definite,

i.e. for a uniform IN = c (and uniform Kd):  c < 2 lambda_min(M(q)) - Kd dt / 2  at every q of the path.
In general c < 2 lambda_min(M(q) - diag(Kd) dt / 4). q is frozen over a sample: M changes over the path
in seconds, the instability grows in milliseconds.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from rrr3_model.dynamics import noc_dynamics
from rrr3_model.kinematics import forward_kinematics
from rrr3_model.params import RobotParams

from rrr3_bringup.offline import ScenarioSetup


@dataclass(frozen=True)
class PathBound:
    """The bound c_max(t) = 2 lambda_min(M(q(t)) - diag(Kd) dt / 4) along the desired path (t in s)."""

    t: np.ndarray
    lambda_min: np.ndarray  # kg m^2, of M(q(t)) itself
    bound: np.ndarray  # kg m^2, the largest stable uniform IN at t

    @property
    def worst(self) -> float:
        """The path's bound: the smallest over the path."""
        return float(np.min(self.bound))

    @property
    def t_worst(self) -> float:
        return float(self.t[int(np.argmin(self.bound))])


def afc_bound(setup: ScenarioSetup, samples: int = 2001) -> PathBound:
    """The bound along the setup's desired path, at `samples` times over its duration (setpoints q*(t), pose*(t))."""
    t = np.linspace(0.0, setup.trajectory.duration, samples)
    sps = setup.trajectory.sample_many(t)
    m = noc_dynamics(setup.plant.robot, sps.q, np.zeros_like(sps.q), sps.pose).M
    kd = np.broadcast_to(setup.controller.gains.kd, 3)
    shifted = m - np.diag(kd * setup.controller.dt / 4.0)
    return PathBound(t=t, lambda_min=np.linalg.eigvalsh(m)[:, 0], bound=2.0 * np.linalg.eigvalsh(shifted)[:, 0])


def mass_matrix_tracker(robot: RobotParams, initial_pose: Sequence[float]) -> Callable[[np.ndarray], np.ndarray]:
    """q -> M(q) for a controller that reads joint angles only: the pose (the assembly mode) is tracked by
    forward kinematics from the previous call's, starting at the plant's initial pose."""
    pose = np.asarray(initial_pose, dtype=float)

    def mass_matrix(q: np.ndarray) -> np.ndarray:
        nonlocal pose
        pose = forward_kinematics(robot, q, pose)
        return noc_dynamics(robot, q, np.zeros(3), pose).M

    return mass_matrix
