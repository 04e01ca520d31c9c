"""The offline closed-loop simulator: the plant, controller and trajectory cores without ROS.

It runs exactly the sequence a lockstep ROS run performs, sample by sample:
    sample_k = plant.sample();  setpoint_k = trajectory(t_k);  out_k = controller.step(setpoint_k, sample_k)
    plant.step(out_k.tau_cmd)   # held over [t_k, t_k+1)
so the ROS run can be checked against it to 1e-9 rad.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rrr3_control.controller import ControllerConfig, JointController, JointMeasurement, JointSetpoint
from rrr3_control.controller_params import controller_config
from rrr3_model.kinematics import SingularityError
from rrr3_ros.param_spec import check_scenario_files, load_param_files, validate_params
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


NODES = ("plant_node", "controller_node", "trajectory_node")


def load_scenario(scenario: Scenario) -> ScenarioSetup:
    """Validate every node's parameters of a scenario (errors name the file's key) and build the cores.

    The files are read and layered as the nodes read them (rrr3_ros.param_spec), with the same refusals,
    the loop period agreeing across the nodes' sections included: offline and ROS accept the same files.
    """
    check_scenario_files(scenario.param_files)
    return setup_from_params(scenario, {node: load_param_files(scenario.param_files, node) for node in NODES})


def _trajectory_key(values: Mapping[str, Any], robot_file: object) -> str:
    return repr((sorted(values.items()), robot_file))


def setup_from_params(scenario: Scenario, params: Mapping[str, Mapping[str, Any]],
                      trajectories: dict[str, TrajectoryGenerator] | None = None) -> ScenarioSetup:
    """`load_scenario` from the raw values each node gets ({node: {param: value}}, as read from the files).

    `trajectories`, a dict the caller keeps, reuses the generator of runs with the same trajectory parameters
    (a study's runs mostly share their path: building and checking it costs more than packing a run).
    """
    plant = plant_setup(params.get("plant_node", {}))
    _, ctrl = controller_config(params.get("controller_node", {}))
    traj_values = params.get("trajectory_node", {})
    key = _trajectory_key(traj_values, plant.params["robot_file"])
    traj = trajectories.get(key) if trajectories is not None else None
    if traj is None:
        traj = trajectory_setup(traj_values, plant.robot)
        if trajectories is not None:
            trajectories[key] = traj
    period = float(validate_params(TRAJECTORY_PARAMS, traj_values)["publish_period"])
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


_SAMPLED = ("q", "qd", "effort", "acceleration", "pose", "tau_cmd", "disturbance", "q_star", "q_true", "qd_true",
            "tau_applied")


def run_offline(setup: ScenarioSetup, n_samples: int | None = None,
                controller: Callable[[ControllerConfig], Any] | None = None) -> RunData:
    """Close the loop for `n_samples` control periods (default: the whole trajectory).

    A run that reaches the singularity margin stops there: status 'singular', the message names the time.
    `controller` builds another control law from the config (JointController's `step` interface): the
    estimated-IN laws of rrr3_control.inertia_estimation, offline only.
    """
    n = setup.n_samples if n_samples is None else n_samples
    plant = setup.plant.make_plant()
    ctrl = JointController(setup.controller) if controller is None else controller(setup.controller)
    period = setup.plant.config.control_period
    # Setpoints for every sample in one vectorised call, at the times trajectory_node reads from the
    # /clock stamps (t_k = k * period, through the nanosecond wire format).
    sps = setup.trajectory.sample_many(np.array([wire_time(k * period) for k in range(n)]))
    # Each sample's arrays copied into its row at once, while in cache: stacking 11 lists of n small arrays
    # at the end cost about twice as much.
    logs = np.empty((n, len(_SAMPLED) * 3))
    t: list[float] = []
    status, message = "completed", ""
    for k in range(n):
        s = plant.sample()
        out = ctrl.step(JointSetpoint(sps.q[k], sps.qd[k], sps.qdd[k]),
                        JointMeasurement(s.position, s.velocity, s.effort, s.acceleration))
        t.append(s.t)
        try:
            plant.step(out.tau_cmd)
        except SingularityError as exc:
            status, message = "singular", str(exc)
        # plant.applied: the command as saturated and held over [t_k, t_k+1), set before integrating
        np.concatenate((s.position, s.velocity, s.effort, s.acceleration, s.pose, out.tau_cmd, s.disturbance,
                        out.q_star, s.true_position, s.true_velocity, plant.applied), out=logs[k])
        if status != "completed":
            break
    last = len(t)
    rows = logs[:last].reshape(last, len(_SAMPLED), 3)
    logged = {key: np.ascontiguousarray(rows[:, i]) for i, key in enumerate(_SAMPLED)}
    return RunData(name=setup.scenario.name, t=np.array(t), status=status, message=message,
                   q_des=sps.q[:last].copy(), qd_des=sps.qd[:last].copy(), pose_des=sps.pose[:last].copy(), **logged)

