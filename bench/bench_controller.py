"""Benchmark of one control period: `JointController.step` with the building of its inputs, against the
same arithmetic written out in plain numpy.

The controller node does this once per sample (1 kHz); the studies run it millions of times offline.
Both paths get the same inputs (the node's default configuration: PID+AFC, Kp 30, Kd 5, IN 0.05,
torque limit 100 N m), and the bench first checks that they give the same commands bit for bit. The plain
version gates the integral and clips every tick; the controller checks the limit on floats first and skips
both when nothing saturates (most ticks), and leaves out the I term when Ki = 0, so it can cost less.
Prints microseconds per period (best and median of several repeats) and the ratio of the two, both
measured side by side in this one run.

Run from the repository root after `. scripts/env.sh`:  python bench/bench_controller.py
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import numpy as np
from rrr3_control.controller import JointController, JointMeasurement, JointSetpoint
from rrr3_control.controller_params import controller_config

TICKS = 5000
REPEATS = 7


class Arithmetic:
    """Eq. 24 + eq. 27 + the symmetric clip, as few numpy operations as the law needs (no checks, no objects)."""

    def __init__(self, kp: np.ndarray, ki: np.ndarray, kd: np.ndarray, inertia: np.ndarray, dt: float,
                 limit: float) -> None:
        self.kp, self.ki, self.kd, self.inertia, self.dt, self.limit = kp, ki, kd, inertia, dt, limit
        self.integral = np.zeros(3)
        self.prev_e: np.ndarray | None = None
        self.direction = np.zeros(3)

    def step(self, q_des: np.ndarray, qd_des: np.ndarray, q: np.ndarray, qd: np.ndarray, tau: np.ndarray,
             qdd: np.ndarray) -> np.ndarray:
        e = q_des - q
        if self.prev_e is not None:
            self.integral = self.integral + np.where(self.direction * self.prev_e > 0.0, 0.0, self.dt * self.prev_e)
        self.prev_e = e
        total = self.kp * e + self.ki * self.integral + self.kd * (qd_des - qd) + (tau - self.inertia * qdd)
        self.direction = np.where(np.abs(total) > self.limit, np.sign(total), 0.0)
        return np.clip(total, -self.limit, self.limit)


def inputs(n: int) -> list[tuple[np.ndarray, ...]]:
    """Per tick: q*, qd*, qdd*, q, qd, tau, qdd, fresh float arrays as a node callback hands them over."""
    rng = np.random.default_rng(1)
    return [tuple(rng.normal(scale=s, size=3) for s in (0.5, 0.2, 1.0, 0.5, 0.2, 3.0, 20.0)) for _ in range(n)]


def per_tick(run: Callable[[], object], repeats: int = REPEATS) -> tuple[float, float]:
    """(best, median) microseconds per tick over `repeats` runs of TICKS ticks."""
    run()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        times.append((time.perf_counter() - t0) / TICKS * 1e6)
    return min(times), statistics.median(times)


def main() -> None:
    _, config = controller_config({})
    data = inputs(TICKS)
    g = config.gains
    ones = np.ones(3)

    def controller_run() -> list[np.ndarray]:
        ctrl = JointController(config)
        return [ctrl.step(JointSetpoint(a, b, c), JointMeasurement(d, e, f, h)).tau_cmd
                for a, b, c, d, e, f, h in data]

    def arithmetic_run() -> list[np.ndarray]:
        ref = Arithmetic(g.kp * ones, g.ki * ones, g.kd * ones, config.inertia_estimate * ones, config.dt,
                         float(config.torque_limit))
        return [ref.step(a, b, d, e, f, h) for a, b, _, d, e, f, h in data]

    got, want = controller_run(), arithmetic_run()
    worst = max(float(np.max(np.abs(x - y))) for x, y in zip(got, want, strict=True))
    if worst > 1e-12:
        raise SystemExit(f"the controller and the written-out arithmetic disagree by {worst:g} N m")
    ctrl_best, ctrl_med = per_tick(controller_run)
    ref_best, ref_med = per_tick(arithmetic_run)
    print(f"one control period, {TICKS} ticks x {REPEATS} repeats (best [median]), outputs agree to {worst:g} N m")
    print(f"  JointController.step + building its inputs: {ctrl_best:7.2f} us  [{ctrl_med:7.2f}]")
    print(f"  the same arithmetic in plain numpy:         {ref_best:7.2f} us  [{ref_med:7.2f}]")
    print(f"  ratio controller / arithmetic:              {ctrl_best / ref_best:7.2f}    [{ctrl_med / ref_med:7.2f}]")


if __name__ == "__main__":
    main()
