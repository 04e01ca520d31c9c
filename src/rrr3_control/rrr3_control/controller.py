"""The PID / PID+AFC cascade (paper Fig. 3-4) that the controller node and the offline runner call.

Per control period k:

    u_k      = PID(q*_k, qd*_k, q_m,k, qd_m,k; s_{k-1})          eq. 24 (pid.py)
    Q*_k     = tau_m,k - IN qdd_m,k   (PID_AFC mode; 0 in PID)    eq. 27 (afc.py)
    tau_cmd  = clip(u_k + Q*_k, -tau_max, tau_max)                symmetric, per joint
    s_k      = sign(u_k + Q*_k) where |u_k + Q*_k| > tau_max, else 0

s_k feeds the PID's conditional integration at the next period. Everything the controller
reads comes from sensors (JointMeasurement); it never sees the true disturbance.

Nothing is checked per period: the configuration comes checked from controller_params (or from the
caller, who keeps the contract in ControllerConfig's docstring), and the node checks every signal as
it parses the message. ``step`` costs about what its arithmetic costs (bench/bench_controller.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rrr3_control.afc import AFC
from rrr3_control.pid import PID, FloatArray, PIDGains, read_only_array

PAPER_INERTIA_ESTIMATE = 0.05  # IN per joint, kg m^2 (paper Section VI)


class Mode(StrEnum):
    """Control law: PID alone (eq. 24) or PID plus the AFC estimate (eq. 24 + eq. 27)."""

    PID = "pid"
    PID_AFC = "pid_afc"


def parse_mode(mode: Mode | str) -> Mode:
    """A Mode from a Mode or its value ("pid", "pid_afc"); ValueError naming the bad value."""
    try:
        return Mode(mode)
    except ValueError:
        allowed = [m.value for m in Mode]
        raise ValueError(f"mode must be one of {allowed}, got {mode!r}") from None


@dataclass(frozen=True, eq=False)
class ControllerConfig:
    """Everything a JointController needs (the contract; controller_params checks it for the node).

    gains: a PIDGains. inertia_estimate: IN (kg m^2, > 0), a number or one per joint (stored read-only).
    afc_filter_tau: time constant of the low-pass on Q* (s, >= 0, 0 = off).
    torque_limit: symmetric per-joint limit on the TOTAL command (Nm, > 0), None = none.
    mode: Mode or its string value. dt: control period (s, > 0).
    """

    gains: PIDGains
    inertia_estimate: ArrayLike
    afc_filter_tau: float
    torque_limit: float | None
    mode: Mode
    dt: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "inertia_estimate", read_only_array(self.inertia_estimate))
        object.__setattr__(self, "mode", parse_mode(self.mode))

    @classmethod
    def paper(cls, dt: float = 1e-3, mode: Mode | str = Mode.PID_AFC) -> ControllerConfig:
        """The paper's controller: Kp = 30, Ki = 0, Kd = 5, IN = 0.05 kg m^2, no filter/limit."""
        return cls(
            gains=PIDGains.paper(),
            inertia_estimate=PAPER_INERTIA_ESTIMATE,
            afc_filter_tau=0.0,
            torque_limit=None,
            mode=mode,
            dt=dt,
        )


@dataclass(frozen=True, eq=False, slots=True)
class JointSetpoint:
    """Desired joint position (rad), velocity (rad/s) and acceleration (rad/s^2): float arrays (n,).

    qdd is carried for recording; neither eq. 24 nor eq. 27 uses it.
    """

    q: FloatArray
    qd: FloatArray
    qdd: FloatArray


@dataclass(frozen=True, eq=False, slots=True)
class JointMeasurement:
    """Sensed joint state, float arrays (n,): encoder q (rad), velocity qd (rad/s), force/current-sensor
    torque tau (Nm, the actuator torque only) and accelerometer qdd (rad/s^2)."""

    q: FloatArray
    qd: FloatArray
    tau: FloatArray
    qdd: FloatArray


@dataclass(frozen=True, eq=False, slots=True)
class ControlOutput:
    """One period's result: tau_cmd after saturation, the PID part u_pid, the AFC estimate
    q_star (zeros in PID mode) and which joints saturated (bool); all read-only."""

    tau_cmd: FloatArray
    u_pid: FloatArray
    q_star: FloatArray
    saturated: NDArray[np.bool_]


class JointController:
    """PID or PID+AFC per actuated joint; see the module docstring for the law.

    Mode switches (set_mode) reset the AFC estimator whenever the mode changes, so on entering
    PID_AFC the first Q* is the raw eq. 27 value from the current measurement, with no filter
    state left from before; the PID state (integral, D filter, last saturation) is kept, as the
    PID loop is the same in both modes. The command jumps by Q* at the switch (not bumpless).
    """

    def __init__(self, config: ControllerConfig, n: int = 3) -> None:
        self._config = config
        self._n = n
        self._pid = PID(config.gains, config.dt, n)
        self._afc = AFC(config.inertia_estimate, config.dt, config.afc_filter_tau, n)
        self._mode = config.mode
        # s_{k-1}, None while no joint saturated (the PID's cue to skip the gate); limit as a float for the check
        self._last_direction: FloatArray | None = None
        self._limit = None if config.torque_limit is None else float(config.torque_limit)
        self._none_saturated = np.zeros(n, dtype=bool)
        self._none_saturated.setflags(write=False)
        self._zeros = np.zeros(n)
        self._zeros.setflags(write=False)

    @property
    def config(self) -> ControllerConfig:
        return self._config

    @property
    def n(self) -> int:
        return self._n

    @property
    def mode(self) -> Mode:
        return self._mode

    def set_mode(self, mode: Mode | str) -> None:
        """Switch between PID and PID_AFC at run time (see the class docstring)."""
        new = parse_mode(mode)
        if new is not self._mode:
            self._afc.reset()
            self._mode = new

    def reset(self) -> None:
        """Back to the state after construction (mode kept)."""
        self._pid.reset()
        self._afc.reset()
        self._last_direction = None

    def step(self, setpoint: JointSetpoint, measurement: JointMeasurement) -> ControlOutput:
        """One control period: the saturated torque command and its parts."""
        u_pid = self._pid.update(
            setpoint.q, setpoint.qd, measurement.q, measurement.qd, self._last_direction
        )
        if self._mode is Mode.PID_AFC:
            q_star = self._afc.estimate(measurement.tau, measurement.qdd)
            total = u_pid + q_star
            q_star.setflags(write=False)
        else:
            q_star = self._zeros
            total = u_pid.copy()
        limit = self._limit
        # Checked on Python floats (cheaper than numpy's reductions on 3 values): most periods saturate nothing.
        # `<=` sends a NaN maximum to the general branch.
        if limit is None or max(map(abs, total.tolist())) <= limit:
            self._last_direction = None
            tau_cmd, saturated = total, self._none_saturated
        else:
            direction = np.where(np.abs(total) > limit, np.sign(total), 0.0)
            tau_cmd = np.minimum(np.maximum(total, -limit), limit)  # np.clip's arithmetic without its wrapper
            self._last_direction = direction
            saturated = direction != 0.0
            saturated.setflags(write=False)
        tau_cmd.setflags(write=False)
        u_pid.setflags(write=False)
        return ControlOutput(tau_cmd, u_pid, q_star, saturated)
