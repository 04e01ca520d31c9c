"""plant_node's parameters (one schema: ROS names, defaults, ranges, meaning) and their mapping onto the plant core."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from rrr3_model.params import RobotParams, RobotParamsError, load_robot
from rrr3_ros.param_spec import (
    DEFAULT_PERIOD,
    ParamError,
    ParamGroup,
    ParamSpec,
    group,
    joint_names_param,
    param,
    timing_mode_param,
)

from rrr3_sim.disturbances import (
    CompositeDisturbance,
    ConstantDisturbance,
    Disturbance,
    HarmonicDisturbance,
    NoDisturbance,
)
from rrr3_sim.plant import PayloadChange, Plant, PlantConfig
from rrr3_sim.sensors import CHANNELS, SensorSpec, SensorSuite

TAU_MAX = 1e4  # N m: bound of every torque parameter
T_MAX = 1e6  # s: bound of every simulated time
BACKENDS = ("numba", "numpy")


@dataclass(frozen=True)
class DisturbanceParams(ParamGroup):
    constant: tuple[float, ...] = param([0.0, 0.0, 0.0], "constant disturbance torque per joint, N m", length=3,
                                        min=-TAU_MAX, max=TAU_MAX)
    harmonic_amplitude: tuple[float, ...] = param([0.0, 0.0, 0.0], "harmonic disturbance amplitude per joint, N m",
                                                  length=3, min=-TAU_MAX, max=TAU_MAX)
    harmonic_omega: float = param(5.0, "harmonic disturbance angular frequency, rad/s", min=0.0, max=1e4)
    harmonic_phase: float = param(0.0, "harmonic disturbance phase, rad", min=-2 * math.pi, max=2 * math.pi)
    start: float = param(0.0, "disturbances act from this time, s", min=0.0, max=T_MAX)
    stop: float = param(-1.0, "disturbances stop at this time, s (-1 = never; else after start)", min=-1.0,
                        max=T_MAX)


@dataclass(frozen=True)
class PayloadParams(ParamGroup):
    mass: float = param(0.0, "payload on the platform centre, kg", min=0.0, max=1e3)
    inertia: float = param(0.0, "payload inertia about the platform centre, kg m^2", min=0.0, max=1e3)
    time: float = param(0.0, "time at which the payload is put on, s", min=0.0, max=T_MAX)


@dataclass(frozen=True)
class SensorChannelParams(ParamGroup):
    noise_std: float = param(0.0, "white noise standard deviation (SI unit of the channel)", min=0.0, max=1e6)
    bias: float = param(0.0, "constant offset", min=-1e6, max=1e6)
    resolution: float = param(0.0, "quantisation step (0 = off)", min=0.0, max=1e3)
    lag_tau: float = param(0.0, "first-order lag time constant, s (0 = off)", min=0.0, max=10.0)

    def spec(self, delay_samples: int) -> SensorSpec:
        return SensorSpec(self.noise_std, self.bias, self.resolution, self.lag_tau, delay_samples)


@dataclass(frozen=True)
class SensorsParams(ParamGroup):
    seed: int = param(0, "seed of every sensor noise stream", min=0, max=2**63 - 1)
    delay_samples: tuple[int, ...] = param([0, 0, 0, 0], "delay in samples of position, velocity, effort, "
                                           "acceleration", length=4, min=0, max=1000)
    position: SensorChannelParams = group(SensorChannelParams, "position sensor: ")
    velocity: SensorChannelParams = group(SensorChannelParams, "velocity sensor: ")
    effort: SensorChannelParams = group(SensorChannelParams, "effort sensor: ")
    acceleration: SensorChannelParams = group(SensorChannelParams, "acceleration sensor: ")

    def specs_by_channel(self) -> dict[str, SensorSpec]:
        return {ch: getattr(self, ch).spec(self.delay_samples[i]) for i, ch in enumerate(CHANNELS)}


@dataclass(frozen=True)
class PlantParams(ParamGroup):
    BUILTINS = (ParamSpec("use_sim_time", False, "plant_node owns the clock (it publishes /clock in lockstep and "
                          "keeps wall time in realtime), so it never runs on sim time", choices=(False,),
                          builtin=True),)

    robot_file: str = param("", "robot YAML file; empty = the paper's robot (rrr3_model/robot.yaml)", path="read")
    joint_names: tuple[str, ...] = joint_names_param("joint_states")
    gravity: tuple[float, ...] = param([0.0, 0.0], "in-plane gravity vector, m/s^2 (paper scenarios: horizontal "
                                       "plane)", length=2, min=-100.0, max=100.0)
    timing_mode: str = timing_mode_param("integrate a period only with the command answering its sample, own /clock",
                                         "tick on absolute wall-clock deadlines, the last command held when none came")
    control_period: float = param(DEFAULT_PERIOD, "sample/command period, s", min=1e-5, max=1.0)
    physics_dt: float = param(0.001, "RK4 physics step, s; must divide control_period", min=1e-6, max=1.0)
    torque_limit: float = param(100.0, "actuator saturation per joint, N m", min=1e-6, max=TAU_MAX)
    initial_pose: tuple[float, ...] = param([0.5, 0.2887, 0.0], "platform pose (x, y, phi) at t = 0, m and rad",
                                            length=3, min=-10.0, max=10.0)
    working_mode: tuple[int, ...] = param([1, 1, 1], "elbow sign per leg (theta = alpha + s psi)", length=3,
                                          choices=(-1, 1))
    singularity_margin: float = param(0.02, "stop when a singularity measure falls below this (>= 0.005: below 0.002 "
                                      "the 1 ms step runs past where a finer step stops)", min=0.005, max=0.99)
    command_timeout: float = param(0.1, "realtime: wall s without a fresh command before SAFE_STOP (zero torque, "
                                   "brakes on; lockstep waits instead, see peer_timeout)", min=1e-3, max=3600.0)
    min_subscribers: int = param(1, "joint_states readers to wait for before the first sample",
                                 min=0, max=100)
    start_delay: float = param(0.5, "wall seconds to wait once the loop is wired before the first sample: every "
                               "endpoint of a slower participant (a recorder) matches, and another run already on "
                               "this domain is discovered, so the start is refused", min=0.0, max=60.0)
    stats_file: str = param("", "write a JSON summary (messages published per topic) here at exit", path="write")
    resend_period: float = param(0.05, "lockstep: a sample nobody answered is resent after this much wall time, "
                                 "s (loss recovery; never changes the physics)", min=0.001, max=10.0)
    peer_timeout: float = param(10.0, "lockstep: the run fails (exit 4) when one sample stays unanswered this "
                                "long, wall s", min=0.1, max=3600.0)
    realtime_priority: int = param(0, "realtime: SCHED_FIFO priority of the plant's tick loop (0 = normal "
                                   "scheduling)", min=0, max=99)
    realtime_poll: float = param(0.0, "realtime: the tick loop polls instead of sleeping this long before each "
                                 "tick, s (>= the period: it never sleeps and keeps a core busy; for a composed "
                                 "loop, where the answer then comes about twice as fast)", min=0.0, max=1.0)
    backend: str = param("numba", "dynamics backend: numba (compiled) or numpy (the reference)", choices=BACKENDS)
    duration: float = param(0.0, "stop the simulation at this time, s (0 = run until stopped)", min=0.0, max=T_MAX)
    disturbance: DisturbanceParams = group(DisturbanceParams)
    payload: PayloadParams = group(PayloadParams)
    sensors: SensorsParams = group(SensorsParams)


PLANT_PARAMS: tuple[ParamSpec, ...] = PlantParams.specs()


@dataclass(frozen=True)
class PlantSetup:
    """Everything plant_node (or the offline runner) builds from its parameters."""

    params: PlantParams
    robot: RobotParams
    config: PlantConfig
    disturbance: Disturbance
    sensor_specs: dict[str, SensorSpec]

    def make_plant(self) -> Plant:
        sensors = SensorSuite(self.sensor_specs, self.config.control_period, seed=self.params.sensors.seed)
        return Plant(self.robot, self.config, self.disturbance, sensors)


def _disturbance(d: DisturbanceParams) -> Disturbance:
    """One part per distinct non-zero magnitude, on the joints that share it ([5, 5, 5]: one part, all joints)."""
    if d.stop != -1.0 and not d.stop > d.start:
        raise ParamError(f"parameter 'plant_node.disturbance.stop' = {d.stop} must be -1 (never) or above "
                         f"'plant_node.disturbance.start' = {d.start}")
    stop = math.inf if d.stop == -1.0 else d.stop
    parts: list[Disturbance] = []
    for value in dict.fromkeys(v for v in d.constant if v != 0.0):
        joints = tuple(j for j, v in enumerate(d.constant) if v == value)
        parts.append(ConstantDisturbance(value, joints=joints, start=d.start, stop=stop))
    for value in dict.fromkeys(v for v in d.harmonic_amplitude if v != 0.0):
        joints = tuple(j for j, v in enumerate(d.harmonic_amplitude) if v == value)
        parts.append(HarmonicDisturbance(value, d.harmonic_omega, d.harmonic_phase, joints=joints, start=d.start,
                                         stop=stop))
    if not parts:
        return NoDisturbance()
    return parts[0] if len(parts) == 1 else CompositeDisturbance(tuple(parts))


def plant_setup(values: Mapping[str, Any]) -> PlantSetup:
    """Build the plant's parts from its parameters: a PlantParams, or a mapping of ROS names (checked here;
    ParamError naming the parameter)."""
    p = values if isinstance(values, PlantParams) else PlantParams.from_values(values, "plant_node")
    if p.realtime_priority and p.realtime_poll:
        raise ParamError("parameters 'plant_node.realtime_priority' and 'plant_node.realtime_poll' are both > 0: the "
                         "kernel throttles a SCHED_FIFO thread that polls (50 ms of every second); use one of them")
    try:
        robot = load_robot(p.robot_file or None).with_gravity(p.gravity)
    except RobotParamsError as exc:
        raise ParamError(f"parameter 'plant_node.robot_file': {exc}") from None
    changes = (PayloadChange(p.payload.time, p.payload.mass, p.payload.inertia),) \
        if p.payload.mass > 0 or p.payload.inertia > 0 else ()
    try:
        config = PlantConfig(p.control_period, p.physics_dt, p.torque_limit, p.initial_pose, p.working_mode,
                             p.singularity_margin, changes, p.backend)
    except ValueError as exc:
        raise ParamError(f"parameter 'plant_node.physics_dt': {exc}") from None
    return PlantSetup(p, robot, config, _disturbance(p.disturbance), p.sensors.specs_by_channel())
