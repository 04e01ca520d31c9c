"""The offline closed-loop simulator: the plant, controller and trajectory cores without ROS.

It runs exactly the sequence a lockstep ROS run performs, sample by sample:
    sample_k = plant.sample();  setpoint_k = trajectory(t_k);  out_k = controller.step(setpoint_k, sample_k)
    plant.step(out_k.tau_cmd)   # held over [t_k, t_k+1)
so the ROS run can be checked against it to 1e-9 rad.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rrr3_control.controller import ControllerConfig, JointController, JointMeasurement, JointSetpoint
from rrr3_control.controller_params import controller_config
from rrr3_model.kinematics import SingularityError
from rrr3_ros.param_spec import load_param_files, validate_params
from rrr3_ros.timebase import wire_time
from rrr3_sim.plant_params import PlantSetup, plant_setup
from rrr3_trajectory.setpoints import TrajectoryGenerator
from rrr3_trajectory.trajectory_params import TRAJECTORY_PARAMS, trajectory_setup

from rrr3_bringup.run_data import RunData


@dataclass(frozen=True)
class Scenario:
    """A named run: ROS parameter files layered in order (later files win), as the nodes get them."""

    name: str
    param_files: tuple[Path, ...]


@dataclass(frozen=True)
class ScenarioSetup:
    scenario: Scenario
    plant: PlantSetup
    controller: ControllerConfig
    trajectory: TrajectoryGenerator

    @property
    def n_samples(self) -> int:
        """Samples k = 0..n-1 cover the trajectory's duration (t_k = k * control_period)."""
        dt = self.plant.config.control_period
        return int(np.floor(self.trajectory.duration / dt + 1e-9)) + 1


def load_scenario(scenario: Scenario) -> ScenarioSetup:
    """Validate every node's parameters of a scenario (errors name the file's key) and build the cores."""
    files = scenario.param_files
    plant = plant_setup(load_param_files(files, "plant_node"))
    _, ctrl = controller_config(load_param_files(files, "controller_node"))
    traj = trajectory_setup(load_param_files(files, "trajectory_node"), plant.robot)
    period = float(validate_params(TRAJECTORY_PARAMS, load_param_files(files, "trajectory_node"))["publish_period"])
    if abs(period - plant.config.control_period) > 1e-15:
        raise ValueError(
            f"scenario '{scenario.name}': trajectory_node.publish_period {period} differs from "
            f"plant_node.control_period {plant.config.control_period}"
        )
    if abs(ctrl.dt - plant.config.control_period) > 1e-15:
        raise ValueError(
            f"scenario '{scenario.name}': controller_node.control_period {ctrl.dt} differs from "
            f"plant_node.control_period {plant.config.control_period}"
        )
    return ScenarioSetup(scenario, plant, ctrl, traj)


def run_offline(setup: ScenarioSetup, n_samples: int | None = None) -> RunData:
    """Close the loop for `n_samples` control periods (default: the whole trajectory).

    A run that reaches the singularity margin stops there: status 'singular', the message names the time.
    """
    n = setup.n_samples if n_samples is None else n_samples
    plant = setup.plant.make_plant()
    ctrl = JointController(setup.controller)
    traj = setup.trajectory
    log = {k: np.full((n, 3), np.nan) for k in (
        "q_des", "qd_des", "q", "qd", "effort", "acceleration", "pose_des", "pose", "tau_cmd",
        "disturbance", "q_star", "q_true", "qd_true", "tau_applied")}
    t = np.full(n, np.nan)
    status, message, last = "completed", "", n
    # Setpoints for every sample in one vectorised call, at the times trajectory_node reads from the
    # /clock stamps (t_k = k * period, through the nanosecond wire format).
    period = setup.plant.config.control_period
    sps = traj.sample_many(np.array([wire_time(k * period) for k in range(n)]))
    for k in range(n):
        s = plant.sample()
        sp = JointSetpoint(sps.q[k], sps.qd[k], sps.qdd[k])
        out = ctrl.step(sp, JointMeasurement(s.position, s.velocity, s.effort, s.acceleration))
        t[k] = s.t
        row = {"q_des": sps.q[k], "qd_des": sps.qd[k], "q": s.position, "qd": s.velocity, "effort": s.effort,
               "acceleration": s.acceleration, "pose_des": sps.pose[k], "pose": s.pose, "tau_cmd": out.tau_cmd,
               "disturbance": s.disturbance, "q_star": out.q_star, "q_true": s.true_position,
               "qd_true": s.true_velocity, "tau_applied": plant.saturate(out.tau_cmd)}
        for key, v in row.items():
            log[key][k] = v
        try:
            plant.step(out.tau_cmd)
        except SingularityError as exc:
            status, message, last = "singular", str(exc), k + 1
            break
    return RunData(name=setup.scenario.name, t=t[:last], status=status, message=message,
                   **{k: v[:last] for k, v in log.items()})


def run_scenarios(scenarios: Sequence[Scenario]) -> list[RunData]:
    return [run_offline(load_scenario(s)) for s in scenarios]
