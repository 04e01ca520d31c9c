"""plant_node's parameters (ROS names, defaults, ranges) and their mapping onto the plant core."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from rrr3_model.params import RobotParams, load_robot
from rrr3_ros.param_spec import ParamSpec, ParamValue, validate_params

from rrr3_sim.disturbances import Disturbance, disturbance_from_config
from rrr3_sim.plant import PayloadChange, Plant, PlantConfig
from rrr3_sim.sensors import SensorSpec, SensorSuite

JOINT_NAMES = ["joint1", "joint2", "joint3"]
SENSOR_CHANNELS = ("position", "velocity", "effort", "acceleration")
_SENSOR_FIELDS = {
    "noise_std": "white noise standard deviation (SI unit of the channel)",
    "bias": "constant offset",
    "resolution": "quantisation step (0 = off)",
    "lag_tau": "first-order lag time constant, s (0 = off)",
}

PLANT_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("robot_file", "", "robot YAML file; empty = the paper's robot (rrr3_model/robot.yaml)"),
    ParamSpec("joint_names", list(JOINT_NAMES), "names of the actuated joints, in order", length=3),
    ParamSpec("gravity", [0.0, 0.0], "in-plane gravity vector, m/s^2 (paper scenarios: horizontal plane)", length=2),
    ParamSpec("timing_mode", "lockstep", "lockstep: advance one period per command and own /clock; "
              "realtime: wall-clock timer", choices=("lockstep", "realtime")),
    ParamSpec("control_period", 0.001, "sample/command period, s", min=1e-5, max=1.0),
    ParamSpec("physics_dt", 0.001, "RK4 physics step, s; must divide control_period", min=1e-6, max=1.0),
    ParamSpec("torque_limit", 100.0, "actuator saturation per joint, N m", min=1e-6),
    ParamSpec("initial_pose", [0.5, 0.2887, 0.0], "platform pose (x, y, phi) at t = 0, m and rad", length=3),
    ParamSpec("working_mode", [1, 1, 1], "elbow sign per leg (theta = alpha + s psi)", length=3, min=-1, max=1),
    ParamSpec("singularity_margin", 0.02, "stop when a singularity measure falls below this", min=0.0, max=0.99),
    ParamSpec("command_timeout", 0.1, "s without a valid command before the safe state (zero torque); "
              "wall time in realtime mode", min=1e-3),
    ParamSpec("min_subscribers", 1, "lockstep: joint_states readers to wait for before the first sample", min=0),
    ParamSpec("start_delay", 0.0, "lockstep: wall seconds to wait once the readers are there, so that every "
              "endpoint of a slower participant (the recorder) has matched too", min=0.0, max=60.0),
    ParamSpec("stats_file", "", "write a JSON summary (messages published per topic) here at exit"),
    ParamSpec("duration", 0.0, "stop the simulation at this time, s (0 = run until stopped)", min=0.0),
    ParamSpec("disturbance.constant", [0.0, 0.0, 0.0], "constant disturbance torque per joint, N m", length=3),
    ParamSpec("disturbance.harmonic_amplitude", [0.0, 0.0, 0.0], "harmonic disturbance amplitude per joint, N m",
              length=3),
    ParamSpec("disturbance.harmonic_omega", 5.0, "harmonic disturbance angular frequency, rad/s", min=0.0),
    ParamSpec("disturbance.harmonic_phase", 0.0, "harmonic disturbance phase, rad"),
    ParamSpec("disturbance.start", 0.0, "disturbances act from this time, s", min=0.0),
    ParamSpec("disturbance.stop", -1.0, "disturbances stop at this time, s (-1 = never)", min=-1.0),
    ParamSpec("payload.mass", 0.0, "payload on the platform centre, kg", min=0.0),
    ParamSpec("payload.inertia", 0.0, "payload inertia about the platform centre, kg m^2", min=0.0),
    ParamSpec("payload.time", 0.0, "time at which the payload is put on, s", min=0.0),
    ParamSpec("sensors.seed", 0, "seed of every sensor noise stream", min=0),
    ParamSpec("sensors.delay_samples", [0, 0, 0, 0],
              "delay in samples of position, velocity, effort, acceleration", length=4, min=0, max=1000),
    *(
        ParamSpec(f"sensors.{ch}.{f}", 0.0, f"{ch} sensor: {desc}", min=None if f == "bias" else 0.0)
        for ch in SENSOR_CHANNELS
        for f, desc in _SENSOR_FIELDS.items()
    ),
)


@dataclass(frozen=True)
class PlantSetup:
    """Everything plant_node (or the offline runner) builds from its parameters."""

    params: dict[str, ParamValue]
    robot: RobotParams
    config: PlantConfig
    disturbance: Disturbance
    sensor_specs: dict[str, SensorSpec]

    def make_plant(self) -> Plant:
        sensors = SensorSuite(self.sensor_specs, self.config.control_period, seed=int(self.params["sensors.seed"]))
        return Plant(self.robot, self.config, self.disturbance, sensors)


def disturbance_config(p: Mapping[str, Any]) -> dict[str, Any]:
    """The disturbance parameters as a `disturbance_from_config` mapping: one part per distinct magnitude,
    acting on the joints that share it (so [5, 5, 5] is a single part on all three joints)."""
    stop = float(p["disturbance.stop"])
    window = {"start": float(p["disturbance.start"]), "stop": math.inf if stop < 0 else stop}
    parts: list[dict[str, Any]] = []
    for key, kind in (("disturbance.constant", "constant"), ("disturbance.harmonic_amplitude", "harmonic")):
        values = [float(v) for v in p[key]]
        for value in dict.fromkeys(v for v in values if v != 0.0):
            joints = [j for j, v in enumerate(values) if v == value]
            if kind == "constant":
                parts.append({"type": "constant", "magnitude": value, "joints": joints, **window})
            else:
                parts.append({"type": "harmonic", "amplitude": value, "omega": float(p["disturbance.harmonic_omega"]),
                              "phase": float(p["disturbance.harmonic_phase"]), "joints": joints, **window})
    if not parts:
        return {"type": "none"}
    return parts[0] if len(parts) == 1 else {"type": "sum", "parts": parts}


def plant_setup(values: Mapping[str, Any]) -> PlantSetup:
    """Validate plant_node parameters and build the plant's parts; errors name the parameter."""
    p = validate_params(PLANT_PARAMS, values, "plant_node")
    robot = load_robot(str(p["robot_file"]) or None).with_gravity(p["gravity"])
    changes = ()
    if float(p["payload.mass"]) > 0 or float(p["payload.inertia"]) > 0:
        changes = (PayloadChange(float(p["payload.time"]), float(p["payload.mass"]), float(p["payload.inertia"])),)
    config = PlantConfig(
        control_period=float(p["control_period"]),
        physics_dt=float(p["physics_dt"]),
        torque_limit=float(p["torque_limit"]),
        initial_pose=tuple(float(v) for v in p["initial_pose"]),  # type: ignore[arg-type]
        working_mode=tuple(int(v) for v in p["working_mode"]),  # type: ignore[arg-type]
        singularity_margin=float(p["singularity_margin"]),
        payload_changes=changes,
    )
    delays = p["sensors.delay_samples"]
    specs = {
        ch: SensorSpec(**{f: float(p[f"sensors.{ch}.{f}"]) for f in _SENSOR_FIELDS},
                       delay_samples=int(delays[i]))  # type: ignore[index]
        for i, ch in enumerate(SENSOR_CHANNELS)
    }
    return PlantSetup(p, robot, config, disturbance_from_config(disturbance_config(p)), specs)
