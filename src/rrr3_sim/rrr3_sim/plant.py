"""The emulated robot: dynamics integrated at the physics step, a zero-order-held actuator torque,
disturbances, payload changes and the sensors, sampled once per control period (no rclpy import).

Timing of one control period [t_k, t_k+1):
- `sample()` at t_k returns what the sensors read: encoder angle and velocity at t_k, the actuator
  torque being applied at t_k (the command held since t_k-1: a force/current sensor does not see the
  disturbance) and the accelerometer's thetaddot(t_k) under that torque plus the disturbance at t_k.
- `step(tau_cmd)` saturates the command, holds it over the period and integrates RK4 substeps of
  `physics_dt`, the disturbance evaluated at every RK4 stage time. With the numba backend each substep is
  one call of `plant_kernels.physics_step`, which also leaves the next sample's accelerometer reading.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from types import ModuleType

import numpy as np
from rrr3_model.dynamics import forward_dynamics
from rrr3_model.integrate import (
    DEFAULT_MARGIN,
    BackendError,
    State,
    check_margin,
    make_state,
    resolve_backend,
    rk4_step,
)
from rrr3_model.kinematics import DEFAULT_MODE, inverse_kinematics
from rrr3_model.params import RobotParams

from rrr3_sim.disturbances import Disturbance, NoDisturbance, disturbance_table
from rrr3_sim.sensors import CHANNELS, SensorSuite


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
    (numba where installed, unless the disturbance is of a kind the compiled step cannot evaluate: numpy then).
    Refused here, the one rule no single parameter's range can state: physics_dt must divide control_period."""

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


@functools.cache
def _kernels() -> ModuleType:
    from rrr3_sim import plant_kernels

    return plant_kernels


def _backend(name: str, table: np.ndarray | None, disturbance: Disturbance) -> str:
    """The backend of `name` for this disturbance: the compiled step evaluates the disturbance from its table."""
    backend = resolve_backend(name)
    if backend == "numba" and table is None:
        if name == "numba":
            raise BackendError(
                f"backend 'numba' takes the constant, harmonic and summed disturbances of rrr3_sim.disturbances, "
                f"not {disturbance!r}; use backend 'numpy'"
            )
        return "numpy"
    return backend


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
        # One backend for the integrator and the accelerometer's dynamics, chosen once, by the configuration.
        # The numba one steps through plant_kernels.physics_step: the disturbance from its table, the next
        # sample's accelerometer reading from the same call, the scratch allocated here once.
        self._table = disturbance_table(self.disturbance)
        self.backend = _backend(config.backend, self._table, self.disturbance)
        self._rw = _fast().rk4_workspace() if self.backend == "numba" else None
        self._kernels = _kernels() if self._rw is not None else None
        self._stages = np.empty((3, 3))
        self._substeps = config.substeps
        # Read every step: attributes of their own, one lookup instead of two.
        self._h, self._period = config.physics_dt, config.control_period
        self._margin, self._limit = config.singularity_margin, config.torque_limit
        pose = np.asarray(config.initial_pose, dtype=float)
        theta = inverse_kinematics(robot, pose, config.working_mode)
        self.robot = self._robot_at(0.0)
        self._p = self._constants(self.robot)
        self.state: State = make_state(self.robot, 0.0, theta, np.zeros(3), pose)
        self.applied = np.zeros(3)  # actuator torque held since the last command
        self.steps = 0
        # (state, applied, disturbance, thetaddot) that the last step computed for the next sample; used while the
        # state and the torque are still those objects (hold, safe_stop or an assignment replace them).
        self._sensed: tuple[State, np.ndarray, np.ndarray, np.ndarray] | None = None
        self.sensors.reset({"position": theta, "velocity": np.zeros(3), "effort": np.zeros(3),
                            "acceleration": np.zeros(3)})

    def _robot_at(self, t: float) -> RobotParams:
        robot = self._base_robot
        for time, loaded in self._loaded:
            if time <= t:
                robot = loaded
        return robot

    def _constants(self, robot: RobotParams) -> np.ndarray | None:
        return _fast().robot_constants(robot) if self._kernels is not None else None

    def _load(self, t: float) -> None:
        """`robot` and its packed constants as loaded at time t (only called when payloads change)."""
        robot = self._robot_at(t)
        if robot is not self.robot:
            self.robot, self._p = robot, self._constants(robot)

    @property
    def time(self) -> float:
        return self.state.t

    def sample(self) -> PlantSample:
        """Read the sensors at the current time (call once per control period, before `step`)."""
        s = self.state
        sensed = self._sensed
        if sensed is not None and sensed[0] is s and sensed[1] is self.applied:
            d, qdd = sensed[2], sensed[3]
        else:
            d = self.disturbance(s.t)
            qdd = self._acceleration(self.applied + d)
        if self.sensors.ideal:  # SensorSuite.sample's result (copies of the truth) without its two dicts
            position, velocity, effort, acceleration = (a.copy() for a in (s.theta, s.theta_dot, self.applied, qdd))
        else:
            meas = self.sensors.sample({"position": s.theta, "velocity": s.theta_dot, "effort": self.applied,
                                        "acceleration": qdd})
            position, velocity, effort, acceleration = (meas[c] for c in CHANNELS)
        return PlantSample(
            t=s.t, position=position, velocity=velocity, effort=effort, acceleration=acceleration,
            true_position=s.theta.copy(), true_velocity=s.theta_dot.copy(), true_effort=self.applied.copy(),
            true_acceleration=qdd, disturbance=d, pose=s.pose.copy(),
        )

    def saturate(self, tau_cmd: np.ndarray) -> np.ndarray:
        lim = self.config.torque_limit
        return np.minimum(np.maximum(tau_cmd, -lim), lim)  # np.clip's arithmetic, without its wrapper's cost

    def step(self, tau_cmd: np.ndarray) -> State:
        """Hold `tau_cmd` (float64 (3,), finite: the caller's contract, checked where it entered) saturated for
        one control period; raises SingularityError at the margin."""
        k0 = self.steps * self._substeps
        t_next = (self.steps + 1) * self._period
        theta, theta_dot, pose = self.state.theta, self.state.theta_dot, self.state.pose
        if self._kernels is None:
            tau = self.applied = self.saturate(tau_cmd)
        out, last = None, self._substeps - 1
        for j in range(self._substeps):
            # Time from the step count, not by accumulation, so ROS and offline runs agree exactly.
            t0 = (k0 + j) * self._h
            if self._loaded:
                self._load(t0)
            if self._kernels is not None:
                out = self._compiled_step(tau_cmd, t0, theta, theta_dot, pose, t_next if j == last else -1.0)
                theta, theta_dot, pose = out[0], out[1], out[2]
            else:
                def total(t: float, _tau: np.ndarray = tau) -> np.ndarray:
                    return _tau + self.disturbance(t)

                s = rk4_step(self.robot, State(t0, theta, theta_dot, pose), total, self._h, self._margin, self.backend)
                theta, theta_dot, pose = s.theta, s.theta_dot, s.pose
        self.steps += 1
        self.state = State(t_next, theta, theta_dot, pose)
        if self._loaded:
            self._load(t_next)
        k = self._kernels
        self._sensed = None
        if out is not None and out[k.OUT_MEASURES, k.SENSED] == 1.0:
            self._sensed = (self.state, self.applied, out[k.OUT_DISTURBANCE], out[k.OUT_ACCELERATION])
        return self.state

    def _compiled_step(self, tau_cmd: np.ndarray, t0: float, theta: np.ndarray, theta_dot: np.ndarray,
                       pose: np.ndarray, t_next: float) -> np.ndarray:
        """plant_kernels.physics_step's output for one substep from t0 (integrate.rk4_step's numba path without its
        per-call checks: the config was checked once), `applied` set from it; with t_next >= 0 the next sample's
        reading as well. The saturation happens there too (np.clip's result, without a numpy call)."""
        k = self._kernels
        p_next = self._constants(self._robot_at(t_next)) if t_next >= 0.0 and self._loaded else self._p
        out = np.empty((k.N_OUT, 3))
        status = k.physics_step(self._p, theta, theta_dot, pose, tau_cmd, self._limit, self._table, t0, self._h,
                                self._margin, self._rw, self._stages, out, p_next, t_next)
        self.applied = out[k.OUT_APPLIED]  # set before the integration: held even when the step fails
        if status != 0:  # fast.OK (a constant here: this runs every step)
            m = out[k.OUT_MEASURES]
            raise _fast().step_error(status, t0, theta, theta_dot, pose, self._stages, self._h, m[0], m[1],
                                     self._margin)
        return out

    def _acceleration(self, tau: np.ndarray) -> np.ndarray:
        """thetaddot under the total torque `tau`, by the integrator's backend."""
        s = self.state
        if self._kernels is not None:  # the integrator's compiled dynamics: 200 us of numpy overhead saved
            fast = _fast()
            out = np.empty(3)
            if fast.forward_dynamics_checked(self._p, s.theta, s.theta_dot, tau, s.pose, out, self._rw[0]) == fast.OK:
                return out
            return fast.forward_dynamics(self.robot, s.theta, s.theta_dot, tau, s.pose)  # raises the general error
        return forward_dynamics(self.robot, s.theta, s.theta_dot, tau, s.pose)

    def warm_up(self) -> None:
        """Throw-away calls of the integrator and the accelerometer's dynamics, so that JIT compilation
        (or loading its cache) happens here and not inside the first control period. State is untouched."""
        s, applied = self.state, self.applied
        if self._kernels is not None:
            # numba compiles one variant for writable commands (a node's parsed message) and one for read-only
            # ones (a ControlOutput's, offline): both now.
            read_only = np.zeros(3)
            read_only.setflags(write=False)
            for tau in (np.zeros(3), read_only):
                self._compiled_step(tau, s.t, s.theta, s.theta_dot, s.pose, s.t + self._h)
            self.applied = applied
        else:
            rk4_step(self.robot, s, np.zeros(3), self._h, self._margin, self.backend)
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
