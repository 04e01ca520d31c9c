"""The batched offline closed loop: many scenarios through one compiled loop, each equal to `run_offline`.

Why: `run_offline` calls the plant, sensor and controller cores in Python, sample by sample; a study of
thousands of runs needs the same arithmetic without the interpreter. Here every run of a batch is packed
into arrays along a leading batch axis (parameters, setpoints, pre-drawn sensor noise) and one numba kernel
closes the loop for all of them, run by run. Its sequence per control period is run_offline's:

    sample (disturbance, accelerometer, sensor pipeline) -> PID (+ AFC) -> saturations -> RK4 substeps

with the laws of `rrr3_control.pid` / `afc` / `controller` (conditional integration, D and Q* low-passes,
total-command limit) and `rrr3_sim.sensors` (lag, delay, bias, noise, quantisation) written out in scalar
loops, and the plant's own compiled step (`rrr3_sim.plant_kernels.physics_step`, which the numba Plant calls
too: saturation, disturbance, RK4, the next accelerometer reading). The kernels allocate nothing and run
without numba's reference counting (`rrr3_model.fast.kernel`). `test_batch.py` holds every run to the
single-run loop to 1e-12 (measured: bit for bit).

What it covers: every parameter of the node schemas. What it does not: `run_offline`'s `controller`
override (the estimated-IN laws of `rrr3_control.inertia_estimation`) and more than one payload change;
`batchable` says whether a setup fits.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit
from rrr3_ros.timebase import wire_time
from rrr3_sim.disturbances import TABLE_JOINTS, Disturbance, disturbance_table
from rrr3_sim.sensors import CHANNELS

from rrr3_bringup.offline import ScenarioSetup
from rrr3_bringup.run_data import RunData
from rrr3_model import fast
from rrr3_sim import disturbances, plant_kernels

# Per-run scalars: columns of `scalars` (B, N_SCALARS).
(_AFC, _D_MEASUREMENT, _D_FILTER_A, _INTEGRAL_LIMIT, _AFC_FILTER_A, _CTRL_LIMIT, _PLANT_LIMIT, _PERIOD, _SUBSTEPS,
 _H, _MARGIN, _PAYLOAD_TIME, _CTRL_DT) = range(13)
N_SCALARS = 13
# Disturbance parts: the rows of disturbances.disturbance_table, padded with unused rows (B, MAX_PARTS, N_PART).
N_PART = TABLE_JOINTS + 3
MAX_PARTS = 6
# Per-run, per-joint values: rows of `joint` (B, N_JOINT, 3).
_KP, _KI, _KD, _IN = range(4)
N_JOINT = 4
# Sensor spec per channel (CHANNELS order): columns of `sensors` (B, 4, N_SENSOR).
_NOISE, _BIAS, _RES, _LAG_A, _DELAY = range(5)
N_SENSOR = 5
# Logged per sample: the (N_LOG, B, n, 3) output, in this order (RunData field names).
LOGGED = ("q", "qd", "effort", "acceleration", "pose", "tau_cmd", "disturbance", "q_star", "q_true", "qd_true",
          "tau_applied")
N_LOG = len(LOGGED)
_SAMPLE_FAILED = -1  # status of a run whose accelerometer dynamics failed at a sample (Plant.sample raises)


def batchable(setup: ScenarioSetup) -> bool:
    """True when `run_batch` reproduces `run_offline(setup)` (at most one payload change)."""
    return len(setup.plant.config.payload_changes) <= 1


@fast.inline
def _sense(k: int, true: np.ndarray, spec: np.ndarray, lagged: np.ndarray, line: np.ndarray, noise: np.ndarray,
           out: np.ndarray) -> None:
    """One channel of rrr3_sim.sensors.SensorChannel.sample: lag, delay (ring `line`), bias, noise, quantise."""
    a, delay = spec[_LAG_A], int(spec[_DELAY])
    for j in range(3):
        x = true[j]
        if a > 0.0:
            x = a * lagged[j] + (1.0 - a) * x
            lagged[j] = x
        if delay:
            slot = k % delay  # the value pushed `delay` samples ago sits where this one goes
            x, line[slot, j] = line[slot, j], x
        if spec[_BIAS] != 0.0:
            x = x + spec[_BIAS]
        if spec[_NOISE] > 0.0:
            x = x + spec[_NOISE] * noise[k, j]
        if spec[_RES] > 0.0:
            x = spec[_RES] * np.rint(x / spec[_RES])
        out[j] = x


# Rows of a run's state `st` (N_ST, 3): the true state, the torques, the sensed truth and the controller's memory.
(_THETA, _THETA_DOT, _POSE, _APPLIED, _D, _QDD, _TOT, _INTEGRAL, _PREV_E, _D_STATE, _Q_FILT, _LAST_DIR) = range(12)
N_ST = 12


@fast.kernel
def _run(b: int, n: int, s: np.ndarray, joint: np.ndarray, parts: np.ndarray, sens: np.ndarray, consts: np.ndarray,
         theta0: np.ndarray, pose0: np.ndarray, sp_q: np.ndarray, sp_qd: np.ndarray, noise: np.ndarray,
         logs: np.ndarray, t_log: np.ndarray, fail: np.ndarray, rw: fast.RK4Work, st: np.ndarray, ch: np.ndarray,
         lines: np.ndarray, out: np.ndarray) -> int:
    """Close the loop of run b for n samples; returns the number of samples logged.

    rw, st (N_ST, 3), ch (4, 4, 3: reading, true, stage torques, lag state), the delay lines (4, >= max delay, 3)
    and out (plant_kernels.N_OUT, 3) are scratch that `_closed_loop` allocates once for the batch (this kernel
    allocates nothing: fast.kernel)."""
    st[:] = 0.0
    theta, theta_dot, pose = st[_THETA], st[_THETA_DOT], st[_POSE]
    applied, d, qdd, tot = st[_APPLIED], st[_D], st[_QDD], st[_TOT]
    integral, prev_e, d_state, q_filt, last_dir = st[_INTEGRAL], st[_PREV_E], st[_D_STATE], st[_Q_FILT], st[_LAST_DIR]
    reading, true, stage, lagged = ch[0], ch[1], ch[2], ch[3]
    lagged[:] = 0.0
    lines[:] = 0.0
    for j in range(3):  # element by element: copying a whole array may allocate (not in a fast.kernel)
        theta[j], pose[j] = theta0[j], pose0[j]
        lagged[0, j] = theta0[j]  # SensorSuite.reset: position at theta0, the rest at rest (zero)
        for slot in range(lines.shape[1]):
            lines[0, slot, j] = theta0[j]
    period, h, substeps, margin = s[_PERIOD], s[_H], int(s[_SUBSTEPS]), s[_MARGIN]
    sensed = False  # d and qdd at t hold the reading the last step left (Plant.sample's cached reading)
    for k in range(n):
        t = k * period  # Plant: steps * control_period, never accumulated
        # ---- Plant.sample
        if not sensed:
            plant_kernels.disturbance_into(t, parts, d)
            for j in range(3):
                tot[j] = applied[j] + d[j]
            p = consts[1] if s[_PAYLOAD_TIME] <= t else consts[0]
            if fast.forward_dynamics_into(p, theta, theta_dot, tot, pose, qdd, rw[0]) != fast.OK:
                fail[0], fail[3] = _SAMPLE_FAILED, t
                return k
        for j in range(3):
            true[0, j], true[1, j], true[2, j], true[3, j] = theta[j], theta_dot[j], applied[j], qdd[j]
        for c in range(4):
            _sense(k, true[c], sens[c], lagged[c], lines[c], noise[c], reading[c])
        # ---- JointController.step (pid.PID.update, afc.AFC.estimate, the cascade's limit)
        afc = s[_AFC] != 0.0
        for j in range(3):
            e = sp_q[k, j] - reading[0, j]
            if k > 0:
                integral[j] = integral[j] + (0.0 if last_dir[j] * prev_e[j] > 0.0 else s[_CTRL_DT] * prev_e[j])
                integral[j] = min(max(integral[j], -s[_INTEGRAL_LIMIT]), s[_INTEGRAL_LIMIT])
            prev_e[j] = e
            if s[_D_MEASUREMENT] != 0.0:
                raw_d = -joint[_KD, j] * reading[1, j]
            else:
                raw_d = joint[_KD, j] * (sp_qd[k, j] - reading[1, j])
            fa = s[_D_FILTER_A]
            d_state[j] = raw_d if (k == 0 or fa == 0.0) else fa * d_state[j] + (1.0 - fa) * raw_d
            u = joint[_KP, j] * e + joint[_KI, j] * integral[j] + d_state[j]
            q_star = 0.0
            if afc:
                x = reading[2, j] - joint[_IN, j] * reading[3, j]
                qa = s[_AFC_FILTER_A]
                q_filt[j] = x if (k == 0 or qa == 0.0) else qa * q_filt[j] + (1.0 - qa) * x
                q_star = q_filt[j]
            total = u + q_star if afc else u
            lim = s[_CTRL_LIMIT]
            last_dir[j] = (1.0 if total > 0.0 else -1.0) if abs(total) > lim else 0.0
            tau_cmd = min(max(total, -lim), lim)
            applied[j] = min(max(tau_cmd, -s[_PLANT_LIMIT]), s[_PLANT_LIMIT])
            logs[5, b, k, j], logs[7, b, k, j], logs[10, b, k, j] = tau_cmd, q_star, applied[j]
        t_log[b, k] = t
        for j in range(3):
            for c in range(4):
                logs[c, b, k, j] = reading[c, j]
            logs[4, b, k, j], logs[6, b, k, j] = pose[j], d[j]
            logs[8, b, k, j], logs[9, b, k, j] = theta[j], theta_dot[j]
        # ---- Plant.step: the command held over the period, RK4 substeps with the disturbance at each stage,
        # and the next sample's reading from the last one
        k0 = k * substeps
        t_next = (k + 1) * period
        p_next = consts[1] if s[_PAYLOAD_TIME] <= t_next else consts[0]
        for sub in range(substeps):
            t0 = (k0 + sub) * h
            p = consts[1] if s[_PAYLOAD_TIME] <= t0 else consts[0]
            # `applied` is saturated already: the kernel's saturation leaves it as it is
            status = plant_kernels.physics_step(p, theta, theta_dot, pose, applied, s[_PLANT_LIMIT], parts, t0, h,
                                                margin, rw, stage, out, p_next, t_next if sub == substeps - 1 else -1.0)
            if status != fast.OK:
                m = out[plant_kernels.OUT_MEASURES]
                fail[0], fail[1], fail[2], fail[3] = status, m[0], m[1], t0
                return k + 1
            for j in range(3):
                theta[j], theta_dot[j], pose[j] = out[0, j], out[1, j], out[2, j]
        sensed = out[plant_kernels.OUT_MEASURES, plant_kernels.SENSED] == 1.0
        if sensed:
            for j in range(3):
                d[j], qdd[j] = out[plant_kernels.OUT_DISTURBANCE, j], out[plant_kernels.OUT_ACCELERATION, j]
    return n


@njit(cache=True, error_model="numpy")
def _closed_loop(n: np.ndarray, s: np.ndarray, joint: np.ndarray, parts: np.ndarray, sens: np.ndarray,
                 consts: np.ndarray, theta0: np.ndarray, pose0: np.ndarray, path: np.ndarray, sp_q: np.ndarray,
                 sp_qd: np.ndarray, noise: np.ndarray, logs: np.ndarray, t_log: np.ndarray, last: np.ndarray,
                 fail: np.ndarray) -> None:
    """Every run b of the batch: its setpoints are row path[b] of sp_q, sp_qd (the runs of a path share them)."""
    max_delay = 1
    for b in range(n.shape[0]):
        for c in range(4):
            max_delay = max(max_delay, int(sens[b, c, _DELAY]))
    rw, st, ch, lines = fast.rk4_workspace(), np.empty((N_ST, 3)), np.empty((4, 4, 3)), np.empty((4, max_delay, 3))
    out = np.empty((plant_kernels.N_OUT, 3))
    for b in range(n.shape[0]):
        last[b] = _run(b, n[b], s[b], joint[b], parts[b], sens[b], consts[b], theta0[b], pose0[b], sp_q[path[b]],
                       sp_qd[path[b]], noise[b], logs, t_log, fail[b], rw, st, ch, lines, out)


fast.refresh_caches(__file__, (_sense, _run, _closed_loop), (fast, plant_kernels, disturbances))


@dataclass(frozen=True)
class _Packed:
    """A run's inputs to the kernel (one row of each batch array)."""

    n: int
    scalars: np.ndarray
    joint: np.ndarray
    parts: np.ndarray
    sensors: np.ndarray
    consts: np.ndarray
    theta0: np.ndarray
    pose0: np.ndarray
    setpoints: tuple[np.ndarray, ...]  # q, qd, qdd, pose (n, 3)
    noise: np.ndarray | None  # (4, n, 3); None when no channel is noisy


def _lowpass_a(tau: float, dt: float) -> float:
    """pid.LowPass and the sensor lag: a = exp(-dt / tau), 0 when off."""
    return math.exp(-dt / tau) if tau > 0.0 else 0.0


_SETPOINTS: dict[tuple[int, int, float], tuple[object, tuple[np.ndarray, ...]]] = {}


def _setpoints(setup: ScenarioSetup, n: int) -> tuple[np.ndarray, ...]:
    """run_offline's setpoints (sample_many at the wire times), cached per generator object: the runs of a
    study that share a path share one generator (study.py), and sampling it costs more than a run's packing."""
    period = setup.plant.config.control_period
    key = (id(setup.trajectory), n, period)
    hit = _SETPOINTS.get(key)
    if hit is None or hit[0] is not setup.trajectory:
        sps = setup.trajectory.sample_many(np.array([wire_time(k * period) for k in range(n)]))
        if len(_SETPOINTS) >= 32:
            _SETPOINTS.clear()
        arrays = tuple(np.ascontiguousarray(a) for a in (sps.q, sps.qd, sps.qdd, sps.pose))
        for a in arrays:
            a.setflags(write=False)  # shared by every run of the path
        hit = _SETPOINTS[key] = (setup.trajectory, arrays)
    return hit[1]


def _disturbance_parts(name: str, disturbance: Disturbance) -> np.ndarray:
    """The disturbance's table (disturbances.disturbance_table) padded to MAX_PARTS rows."""
    table = disturbance_table(disturbance)
    if table is None or len(table) > MAX_PARTS or table.shape[1] != N_PART:
        raise ValueError(f"scenario '{name}': disturbance {disturbance.describe()!r} is not one run_batch can take")
    rows = np.zeros((MAX_PARTS, N_PART))
    rows[:len(table)] = table
    return rows


def _pack(setup: ScenarioSetup, n: int) -> _Packed:
    if not batchable(setup):
        raise ValueError(f"scenario '{setup.scenario.name}': more than one payload change; use run_offline")
    cfg, ctrl = setup.plant.config, setup.controller
    gains = ctrl.gains
    s = np.zeros(N_SCALARS)
    s[_AFC] = 1.0 if ctrl.mode.value == "pid_afc" else 0.0
    s[_D_MEASUREMENT] = 1.0 if gains.derivative == "measurement" else 0.0
    s[_D_FILTER_A] = _lowpass_a(gains.derivative_filter_tau, ctrl.dt)
    s[_INTEGRAL_LIMIT] = math.inf if gains.integral_limit is None else gains.integral_limit
    s[_AFC_FILTER_A] = _lowpass_a(ctrl.afc_filter_tau, ctrl.dt)
    s[_CTRL_DT] = ctrl.dt
    s[_CTRL_LIMIT] = math.inf if ctrl.torque_limit is None else ctrl.torque_limit
    s[_PLANT_LIMIT] = cfg.torque_limit
    s[_PERIOD], s[_SUBSTEPS], s[_H] = cfg.control_period, cfg.substeps, cfg.physics_dt
    s[_MARGIN] = cfg.singularity_margin
    joint = np.zeros((N_JOINT, 3))
    joint[_KP], joint[_KI], joint[_KD] = (np.broadcast_to(g, 3) for g in (gains.kp, gains.ki, gains.kd))
    joint[_IN] = np.broadcast_to(ctrl.inertia_estimate, 3)
    parts = _disturbance_parts(setup.scenario.name, setup.plant.disturbance)
    specs = setup.plant.sensor_specs
    sensors = np.zeros((4, N_SENSOR))
    streams = np.random.SeedSequence(int(setup.plant.params["sensors.seed"])).spawn(len(CHANNELS))
    noise = None
    for c, name in enumerate(CHANNELS):
        spec = specs.get(name)
        if spec is None:
            continue
        sensors[c] = (spec.noise_std, spec.bias, spec.resolution, _lowpass_a(spec.lag_tau, cfg.control_period),
                      spec.delay_samples)
        if spec.noise_std > 0.0:  # SensorSuite's stream of this channel, drawn ahead (same numbers, same order)
            noise = np.zeros((4, n, 3)) if noise is None else noise
            noise[c] = np.random.default_rng(streams[c]).standard_normal((n, 3))
    robot = setup.plant.robot
    consts = np.stack([fast.robot_constants(robot)] * 2)
    s[_PAYLOAD_TIME] = math.inf
    for change in cfg.payload_changes:
        consts[1] = fast.robot_constants(robot.with_payload(change.mass, change.inertia))
        s[_PAYLOAD_TIME] = change.time
    plant = setup.plant.make_plant()  # its initial state: IK, then the pose refined by FK, as run_offline starts
    return _Packed(n, s, joint, parts, sensors, consts, plant.state.theta.copy(), plant.state.pose.copy(),
                   _setpoints(setup, n), noise)


def run_batch(setups: Sequence[ScenarioSetup], n_samples: int | None = None) -> list[RunData]:
    """`run_offline` for every setup, in one compiled loop; the runs in the order given.

    Each run's RunData is run_offline's (the same fields, status and message) to round-off.
    """
    if not setups:
        return []
    packed = [_pack(su, su.n_samples if n_samples is None else n_samples) for su in setups]
    big = max(p.n for p in packed)
    nb = len(packed)
    # One row of setpoints per path (the runs of a study share their generator's), noise only if a run has any:
    # the batch's inputs stay a few MB instead of tens, so a chunk spends its time in the loop, not in page faults.
    rows: dict[int, int] = {}
    path = np.array([rows.setdefault(id(p.setpoints), len(rows)) for p in packed], dtype=np.int64)
    sp = np.zeros((2, len(rows), big, 3))
    for p, row in zip(packed, path, strict=True):
        sp[0, row, :p.n], sp[1, row, :p.n] = p.setpoints[0], p.setpoints[1]
    noisy = any(p.noise is not None for p in packed)
    noise = np.zeros((nb, 4, big if noisy else 1, 3))  # read only where a channel's noise_std > 0
    for b, p in enumerate(packed):
        if p.noise is not None:
            noise[b, :, :p.n] = p.noise
    logs = np.empty((N_LOG, nb, big, 3))  # written up to each run's last sample, read only that far
    t_log = np.empty((nb, big))
    last = np.zeros(nb, dtype=np.int64)
    fail = np.zeros((nb, 4))
    _closed_loop(np.array([p.n for p in packed], dtype=np.int64), np.stack([p.scalars for p in packed]),
                 np.stack([p.joint for p in packed]), np.stack([p.parts for p in packed]),
                 np.stack([p.sensors for p in packed]),
                 np.stack([p.consts for p in packed]), np.stack([p.theta0 for p in packed]),
                 np.stack([p.pose0 for p in packed]), path, sp[0], sp[1], noise, logs, t_log, last, fail)
    return [_run_data(su, p, logs[:, b], t_log[b], int(last[b]), fail[b]) for b, (su, p) in
            enumerate(zip(setups, packed, strict=True))]


def _run_data(setup: ScenarioSetup, p: _Packed, logs: np.ndarray, t: np.ndarray, last: int,
              fail: np.ndarray) -> RunData:
    status, message = "completed", ""
    code = int(fail[0])
    if code == _SAMPLE_FAILED:
        status, message = "failed", f"accelerometer dynamics failed at t = {float(fail[3]):.6g} s"
    elif code in (fast.BAD_STATE, fast.BAD_TORQUE):
        status, message = "failed", f"non-finite state or torque at t = {float(fail[3]):.6g} s"
    elif code != fast.OK:
        status = "singular"
        cfg = setup.plant.config
        message = str(fast.integration_error(code, float(fail[3]), cfg.physics_dt, float(fail[1]), float(fail[2]),
                                             cfg.singularity_margin))
    q_des, qd_des, qdd_des, pose_des = (a[:last] for a in p.setpoints)
    del qdd_des  # carried by the setpoint, logged by neither loop
    # Views into the batch's arrays (no copies: a study keeps only the metrics); setpoints are shared, read-only.
    arrays = {name: logs[i, :last] for i, name in enumerate(LOGGED)}
    return RunData(name=setup.scenario.name, t=t[:last], status=status, message=message,
                   q_des=q_des, qd_des=qd_des, pose_des=pose_des, **arrays)
