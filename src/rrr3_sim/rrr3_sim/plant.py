"""The emulated robot: dynamics integrated at the physics step, a zero-order-held actuator torque,
disturbances, payload changes and the sensors, sampled once per control period (no rclpy import).

Timing of one control period [t_k, t_k+1):
- `sample()` at t_k returns what the sensors read: encoder angle and velocity at t_k, the actuator
  torque being applied at t_k (the command held since t_k-1: a force/current sensor does not see the
  disturbance) and the accelerometer's thetaddot(t_k) under that torque plus the disturbance at t_k.
- `step(tau_cmd)` saturates the command, holds it over the period and integrates RK4 substeps of
  `physics_dt`, the disturbance evaluated at every RK4 stage time.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from types import ModuleType

import numpy as np
from rrr3_model.dynamics import forward_dynamics
from rrr3_model.integrate import DEFAULT_MARGIN, State, check_margin, make_state, resolve_backend, rk4_step
from rrr3_model.kinematics import DEFAULT_MODE, inverse_kinematics
from rrr3_model.params import RobotParams

from rrr3_sim.disturbances import Disturbance, NoDisturbance
from rrr3_sim.sensors import SensorSuite


@dataclass(frozen=True)
class PayloadChange:
    """At `time` the platform carries `mass`, `inertia` (replacing the previous payload)."""

    time: float
    mass: float
    inertia: float


@dataclass(frozen=True)
class PlantConfig:
    """The plant's settings (plant_params checks them: control_period and physics_dt > 0 s, torque_limit
    > 0 N m, working_mode signs +1/-1, margin in [0.005, 1)); ``backend`` is 'numba', 'numpy' or 'auto'
    (numba where installed). Refused here, the one rule no single parameter's range can state:
    physics_dt must divide control_period."""

    control_period: float = 1e-3  # s, one sample/command exchange
    physics_dt: float = 1e-3  # s, RK4 step; must divide control_period
    torque_limit: float = 100.0  # N m, actuator saturation per joint
    initial_pose: tuple[float, float, float] = (0.5, 0.2887, 0.0)
    working_mode: tuple[int, int, int] = DEFAULT_MODE
    singularity_margin: float = DEFAULT_MARGIN
    payload_changes: tuple[PayloadChange, ...] = field(default_factory=tuple)
    backend: str = "auto"

    def __post_init__(self) -> None:
        n = self.control_period / self.physics_dt
        if abs(n - round(n)) > 1e-9 or round(n) < 1:
            raise ValueError(
                f"'physics_dt' = {self.physics_dt} must divide 'control_period' = {self.control_period}"
            )

    @property
    def substeps(self) -> int:
        return round(self.control_period / self.physics_dt)


@dataclass(frozen=True)
class PlantSample:
    """One control-rate sample: what the sensors read and the truth beside it (for analysis only)."""

    t: float
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    acceleration: np.ndarray
    true_position: np.ndarray
    true_velocity: np.ndarray
    true_effort: np.ndarray
    true_acceleration: np.ndarray
    disturbance: np.ndarray
    pose: np.ndarray


@functools.cache
def _fast() -> ModuleType:
    from rrr3_model import fast  # on first use: numba's import only when the backend wants it

    return fast


class Plant:
    """The robot and its sensors; `state` is the true state."""

    def __init__(self, robot: RobotParams, config: PlantConfig, disturbance: Disturbance | None = None,
                 sensors: SensorSuite | None = None) -> None:
        self.config = config
        self._base_robot = robot
        self.disturbance = disturbance if disturbance is not None else NoDisturbance()
        self.sensors = sensors if sensors is not None else SensorSuite({}, config.control_period, seed=0)
        # Each payload's robot built once: the compiled kernels pack a robot's constants once per object.
        self._loaded = [(c.time, robot.with_payload(c.mass, c.inertia))
                        for c in sorted(config.payload_changes, key=lambda p: p.time)]
        check_margin(config.singularity_margin)  # `step` calls the kernel without integrate.rk4_step's checks
        # One backend for the integrator and the accelerometer's dynamics, chosen once, by the configuration;
        # the numba one through a Stepper (its scratch allocated once: the per-call wrappers cost more than the step).
        self.backend = resolve_backend(config.backend)
        self._stepper = _fast().Stepper() if self.backend == "numba" else None
        self._substeps = config.substeps
        pose = np.asarray(config.initial_pose, dtype=float)
        theta = inverse_kinematics(robot, pose, config.working_mode)
        self.robot = robot
        self._p = _fast().robot_constants(robot) if self._stepper is not None else None
        if self._loaded:
            self._load(0.0)
        self.state: State = make_state(self.robot, 0.0, theta, np.zeros(3), pose)
        self.applied = np.zeros(3)  # actuator torque held since the last command
        self.steps = 0
        self.sensors.reset({"position": theta, "velocity": np.zeros(3), "effort": np.zeros(3),
                            "acceleration": np.zeros(3)})

    def _load(self, t: float) -> None:
        """`robot` (and its constants packed for the kernels) as loaded at time t."""
        robot = self._base_robot
        for time, loaded in self._loaded:
            if time <= t:
                robot = loaded
        if robot is not self.robot:
            self.robot = robot
            self._p = _fast().robot_constants(robot) if self._stepper is not None else None

    @property
    def time(self) -> float:
        return self.state.t

    def sample(self) -> PlantSample:
        """Read the sensors at the current time (call once per control period, before `step`)."""
        s = self.state
        d = self.disturbance(s.t)
        qdd = self._acceleration(self.applied + d)
        true = {"position": s.theta, "velocity": s.theta_dot, "effort": self.applied, "acceleration": qdd}
        meas = self.sensors.sample(true)
        return PlantSample(
            t=s.t, position=meas["position"], velocity=meas["velocity"], effort=meas["effort"],
            acceleration=meas["acceleration"], true_position=s.theta.copy(), true_velocity=s.theta_dot.copy(),
            true_effort=self.applied.copy(), true_acceleration=qdd, disturbance=d, pose=s.pose.copy(),
        )

    def saturate(self, tau_cmd: np.ndarray) -> np.ndarray:
        lim = self.config.torque_limit
        return np.minimum(np.maximum(tau_cmd, -lim), lim)  # np.clip's arithmetic, without its wrapper's 1 us

    def step(self, tau_cmd: np.ndarray) -> State:
        """Hold `tau_cmd` (float64 (3,), finite: the caller's contract, checked where it entered) saturated for
        one control period; raises SingularityError at the margin."""
        tau = self.saturate(tau_cmd)
        self.applied = tau
        k0 = self.steps * self._substeps
        h = self.config.physics_dt
        margin = self.config.singularity_margin
        theta, theta_dot, pose = self.state.theta, self.state.theta_dot, self.state.pose
        for j in range(self._substeps):
            # Time from the step count, not by accumulation, so ROS and offline runs agree exactly.
            t0 = (k0 + j) * h
            if self._loaded:
                self._load(t0)
            if self._stepper is not None:
                # integrate.rk4_step's numba path without its per-call checks (the config was checked once):
                # the torque plus the disturbance at the RK4 stage times t0, t0 + h/2, t0 + h.
                stages = tau + self.disturbance.at_times((t0, t0 + 0.5 * h, t0 + h))
                theta, theta_dot, pose = self._stepper.rk4_step(self._p, t0, theta, theta_dot, pose, stages, h,
                                                                margin)
            else:
                def total(t: float, _tau: np.ndarray = tau) -> np.ndarray:
                    return _tau + self.disturbance(t)

                s = rk4_step(self.robot, State(t0, theta, theta_dot, pose), total, h, margin, self.backend)
                theta, theta_dot, pose = s.theta, s.theta_dot, s.pose
        self.steps += 1
        self.state = State(self.steps * self.config.control_period, theta, theta_dot, pose)
        if self._loaded:
            self._load(self.state.t)
        return self.state

    def _acceleration(self, tau: np.ndarray) -> np.ndarray:
        """thetaddot under the total torque `tau`, by the integrator's backend."""
        s = self.state
        if self._stepper is not None:  # the integrator's compiled dynamics: 200 us of numpy overhead saved
            return self._stepper.forward_dynamics(self.robot, self._p, s.theta, s.theta_dot, tau, s.pose)
        return forward_dynamics(self.robot, s.theta, s.theta_dot, tau, s.pose)

    def warm_up(self) -> None:
        """Throw-away calls of the integrator and the accelerometer's dynamics, so that JIT compilation
        (or loading its cache) happens here and not inside the first control period. State is untouched."""
        s, h, margin = self.state, self.config.physics_dt, self.config.singularity_margin
        if self._stepper is not None:
            self._stepper.rk4_step(self._p, s.t, s.theta, s.theta_dot, s.pose, np.zeros((3, 3)), h, margin)
        else:
            rk4_step(self.robot, s, np.zeros(3), h, margin, self.backend)
        self._acceleration(np.zeros(3))

    def safe_stop(self) -> None:
        """The documented safe state: drives off (zero actuator torque) and brakes on (the mechanism
        held still: velocity zero). `step` is not to be called while in it; a new command resumes."""
        self.applied = np.zeros(3)
        self.state = State(self.state.t, self.state.theta, np.zeros(3), self.state.pose)

    def hold(self) -> State:
        """One control period in the safe state: time goes on (a realtime plant's clock does not stop),
        the braked mechanism does not move and no torque is applied."""
        self.safe_stop()
        self.steps += 1
        self.state = State(self.steps * self.config.control_period, self.state.theta, self.state.theta_dot,
                           self.state.pose)
        if self._loaded:
            self._load(self.state.t)
        return self.state
