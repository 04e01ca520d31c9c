"""Benchmark of the robot model's integration: the numpy reference against the numba kernels (rrr3_model.fast).

Prints, for each backend: the cost of one forward-dynamics evaluation and of one RK4 step, and the real-time
factor (simulated seconds per wall second) of a 1 kHz RK4 integration of free motion (tau = 0); a cProfile
breakdown of the numpy RK4 step; the per-state cost of a batch of 1000 forward-dynamics evaluations; and the
numba first-call times: compiling from scratch (a fresh NUMBA_CACHE_DIR) and loading the on-disk cache.

Run from the repository root after `. scripts/env.sh`:  python bench/bench_model.py
The machine is shared, so each figure is the best of several repeats, with the median in brackets.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from rrr3_model.integrate import State, make_state, rk4_step
from rrr3_model.kinematics import inverse_kinematics
from rrr3_model.params import RobotParams, paper_robot

from rrr3_model import dynamics

DT = 1e-3  # 1 kHz
REPEATS = 5
BATCH = 1000
TOP = 12  # profile lines shown


def start_state(robot: RobotParams) -> State:
    """Platform at the workspace centre, phi = 0, drifting slowly: free motion meets the margin only at t = 10.4 s."""
    pose = np.append(robot.base_joints.mean(axis=0), 0.0)
    return make_state(robot, 0.0, inverse_kinematics(robot, pose), np.array([0.1, -0.05, 0.025]), pose)


def per_call(fn: Callable[[], object], number: int, repeats: int = REPEATS) -> tuple[float, float]:
    """(best, median) seconds per call over `repeats` timings of `number` calls."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return min(times), statistics.median(times)


def integrate(robot: RobotParams, s: State, steps: int, backend: str) -> State:
    zero = np.zeros(3)
    for _ in range(steps):
        s = rk4_step(robot, s, zero, DT, backend=backend)
    return s


def realtime_factor(robot: RobotParams, s: State, steps: int, backend: str) -> tuple[float, float]:
    """(best, median) simulated seconds per wall second of `steps` 1 kHz steps of free motion."""
    best, median = per_call(lambda: integrate(robot, s, steps, backend), 1)
    return steps * DT / best, steps * DT / median


def us(t: tuple[float, float]) -> str:
    return f"{t[0] * 1e6:9.2f} us  [{t[1] * 1e6:.2f}]"


def factor(f: tuple[float, float]) -> str:
    return f"{f[0]:9.1f} x   [{f[1]:.1f}]"


def profile_numpy_step(robot: RobotParams, s: State, steps: int) -> None:
    """cProfile of `steps` numpy RK4 steps: the functions with the most own time, per step."""
    prof = cProfile.Profile()
    prof.runcall(integrate, robot, s, steps, "numpy")
    stats = pstats.Stats(prof).stats  # {(file, line, name): (prim calls, calls, tottime, cumtime, callers)}
    total = sum(v[2] for v in stats.values())
    calls = sum(v[1] for v in stats.values())
    print(f"  cProfile, {steps} steps: {calls / steps:.0f} function calls per step, {total / calls * 1e6:.2f} us each "
          f"on average (profiling inflates the step to {total / steps * 1e6:.0f} us); top {TOP} by own time:")
    print(f"  {'own us/step':>11} {'share':>6} {'calls/step':>10} {'cum us/step':>11}  function")
    for (file, line, name), (_, calls, tot, cum, _) in sorted(stats.items(), key=lambda kv: -kv[1][2])[:TOP]:
        where = name if file == "~" else f"{name} ({Path(file).parent.name}/{Path(file).name}:{line})"
        per_step = f"{tot / steps * 1e6:11.1f} {tot / total:6.1%} {calls / steps:10.1f} {cum / steps * 1e6:11.1f}"
        print(f"  {per_step}  {where}")


def first_calls() -> dict[str, float | str | None]:
    """Wall times of importing rrr3_model.fast and of the first calls of its kernels in this process."""
    t0 = time.perf_counter()
    from rrr3_model import fast

    t1 = time.perf_counter()
    robot = paper_robot()
    s = start_state(robot)
    fast.forward_dynamics(robot, s.theta, s.theta_dot, np.zeros(3), s.pose)
    t2 = time.perf_counter()
    rk4_step(robot, s, np.zeros(3), DT, backend="numba")
    t3 = time.perf_counter()
    stats = fast.rk4_step_kernel.stats
    return {"import_s": t1 - t0, "forward_dynamics_s": t2 - t1, "rk4_step_s": t3 - t2,
            "cache_path": stats.cache_path, "cache_hits": sum(stats.cache_hits.values())}


def first_calls_subprocess(cache_dir: str) -> dict[str, float | str | None]:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    out = subprocess.run([sys.executable, __file__, "--first-calls"], env=env, check=True, capture_output=True,
                         text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def report_compile() -> None:
    print("numba JIT, first calls in a new process (import of rrr3_model.fast, forward_dynamics, rk4_step):")
    with tempfile.TemporaryDirectory(prefix="rrr3_numba_cache_") as tmp:
        for label in ("cold (compile, empty NUMBA_CACHE_DIR)", "warm (load the cache just written)"):
            r = first_calls_subprocess(tmp)
            print(f"  {label:40s} import {r['import_s']:.2f} s, forward_dynamics {r['forward_dynamics_s']:.2f} s, "
                  f"rk4_step {r['rk4_step_s']:.2f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--first-calls", action="store_true", help=argparse.SUPPRESS)  # the subprocess's job
    parser.add_argument("--no-compile", action="store_true", help="skip the two compile-time subprocesses")
    args = parser.parse_args()
    if args.first_calls:
        print(json.dumps(first_calls()))
        return

    robot = paper_robot()
    s = start_state(robot)
    zero = np.zeros(3)
    th, thd, pose = s.theta, s.theta_dot, s.pose
    print(f"rrr3 model benchmark: paper robot, 1 kHz RK4, free motion from pose {np.round(pose, 4).tolist()}, "
          f"theta_dot {thd.tolist()} rad/s; best of {REPEATS} [median]\n")

    print("numpy (reference):")
    fd_np = per_call(lambda: dynamics.forward_dynamics(robot, th, thd, zero, pose), 200)
    step_np = per_call(lambda: rk4_step(robot, s, zero, DT, backend="numpy"), 50)
    print(f"  forward_dynamics, one state        {us(fd_np)}")
    print(f"  rk4_step                           {us(step_np)}")
    print(f"  real-time factor, 1 kHz, 0.3 s     {factor(realtime_factor(robot, s, 300, 'numpy'))}")
    profile_numpy_step(robot, s, 200)

    first = first_calls()
    from rrr3_model import fast

    print(f"\nnumba (rrr3_model.fast); first calls in this process: forward_dynamics "
          f"{first['forward_dynamics_s']:.2f} s, rk4_step {first['rk4_step_s']:.2f} s "
          f"(import {first['import_s']:.2f} s; {first['cache_hits']} cache hit(s) in {first['cache_path']})")
    p = fast.robot_constants(robot)
    rows = [v[None].copy() for v in (th, thd, zero, pose)]
    out = np.empty((1, 3))
    tau3 = fast.stage_torques(zero, 0.0, DT)
    fd_nb = per_call(lambda: fast.forward_dynamics(robot, th, thd, zero, pose), 20000)
    fd_kernel = per_call(lambda: fast.forward_dynamics_kernel(p, *rows, out), 50000)
    step_nb = per_call(lambda: rk4_step(robot, s, zero, DT, backend="numba"), 20000)
    step_kernel = per_call(lambda: fast.rk4_step_kernel(p, th, thd, pose, tau3, DT, 0.02), 20000)
    print(f"  forward_dynamics, one state        {us(fd_nb)}   (the kernel call alone {us(fd_kernel)})")
    print(f"  rk4_step                           {us(step_nb)}   (the kernel call alone {us(step_kernel)})")
    rtf = realtime_factor(robot, s, 5000, "numba")
    print(f"  real-time factor, 1 kHz, 5 s       {factor(rtf)}")
    print(f"  speed-up of rk4_step over numpy    {step_np[0] / step_nb[0]:9.0f} x")

    print(f"\nbatch of {BATCH} states, forward_dynamics per state:")
    rng = np.random.default_rng(0)
    poses = pose + rng.uniform([-0.1, -0.1, -0.2], [0.1, 0.1, 0.2], (BATCH, 3))
    batch = (inverse_kinematics(robot, poses), rng.normal(0.0, 1.0, (BATCH, 3)), rng.normal(0.0, 1.0, (BATCH, 3)))
    b_np = per_call(lambda: dynamics.forward_dynamics(robot, *batch, poses), 5)
    b_nb = per_call(lambda: fast.forward_dynamics(robot, *batch, poses), 200)
    print(f"  numpy                              {us((b_np[0] / BATCH, b_np[1] / BATCH))}")
    print(f"  numba                              {us((b_nb[0] / BATCH, b_nb[1] / BATCH))}\n")

    if not args.no_compile:
        report_compile()


if __name__ == "__main__":
    main()
