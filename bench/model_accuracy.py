"""Print the model's accuracy figures quoted in the notes (python bench/model_accuracy.py).

IK -> FK over the test grid (worst pose miss, worst loop closure, how many assembly modes), the energy
drift of the tests' RK4 runs, and the NOC forward dynamics against the independent Lagrange-multiplier
formulation of the tests (their helpers are imported from src/rrr3_model/test).
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "src" / "rrr3_model" / "test"))

import test_dynamics as dyn_tests
from lagrange_reference import reference_forward_dynamics
from model_cases import workspace_grid, wrap
from rrr3_model.dynamics import forward_dynamics
from rrr3_model.kinematics import forward_kinematics_all, inverse_kinematics, loop_closure
from rrr3_model.params import Friction, paper_robot


def main() -> None:
    robot = paper_robot()
    grid = workspace_grid(robot, 0.02, (-0.3, 0.0, 0.3), 0.05)
    theta = inverse_kinematics(robot, grid)
    miss = closure = 0.0
    counts = []
    for pose, th in zip(grid, theta, strict=True):
        modes = forward_kinematics_all(robot, th)
        counts.append(len(modes))
        d = np.abs(modes - pose)
        d[:, 2] = np.abs(wrap(modes[:, 2] - pose[2]))
        miss = max(miss, float(d.max(axis=1).min()))
        closure = max(closure, float(np.abs(loop_closure(robot, modes, np.broadcast_to(th, modes.shape))).max()))
    n_modes = {k: int(v) for k, v in enumerate(np.bincount(counts)) if v}
    print(f"IK -> FK over {len(grid)} poses: worst pose miss {miss:.2g}, worst loop closure {closure:.2g} m^2; "
          f"assembly modes found: {n_modes} (count: poses)")
    rng = np.random.default_rng(0)
    friction = Friction(0.05, 0.02, 0.03, 0.01, 0.2)
    robots = (robot, robot.with_gravity([0.0, -9.81]),
              replace(robot.with_gravity([0.0, -9.81]).with_payload(0.5, 0.01), friction=friction))
    worst = 0.0
    for rb in robots:
        idx = rng.choice(len(grid), 200, replace=False)
        poses, th = grid[idx], theta[idx]
        td = rng.uniform(-2.0, 2.0, poses.shape)
        tau = rng.uniform(-3.0, 3.0, poses.shape)
        noc = forward_dynamics(rb, th, td, tau, poses)
        for k in range(len(poses)):
            ref = reference_forward_dynamics(rb, th[k], td[k], tau[k], poses[k])
            worst = max(worst, float(np.linalg.norm(noc[k] - ref) / max(np.linalg.norm(ref), 1.0)))
    free, lowest = dyn_tests.run(robot, np.asarray(dyn_tests.START_RATE), 500)
    e = np.array([dyn_tests.energy(robot, s) for s in free])
    print(f"RK4 1 ms, 0.5 s free motion: kinetic energy drift {np.abs(e - e[0]).max() / e[0]:.2g} relative "
          f"(lowest singularity measure {lowest:.2f})")
    heavy = robot.with_gravity(dyn_tests.GRAVITY)
    path, lowest = dyn_tests.run(heavy, dyn_tests.THROW, 500)
    e = np.array([dyn_tests.energy(heavy, s) for s in path])
    pe = max(abs(float(dyn_tests.potential_energy(heavy, s.theta, s.pose))) for s in path)
    print(f"RK4 1 ms, 0.5 s under gravity: total energy drift {np.abs(e - e[0]).max() / pe:.2g} of max |V| "
          f"(lowest measure {lowest:.2f})")
    print(f"NOC vs Lagrange forward dynamics, 600 random states (plain, gravity, gravity+payload+friction): "
          f"worst relative difference {worst:.2g}")


if __name__ == "__main__":
    main()
