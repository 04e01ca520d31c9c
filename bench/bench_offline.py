"""Offline loop speed: the single-run loop, the batched loop, and a study on one and on two Dask workers.

    python bench/bench_offline.py [--runs 500] [--seconds 8] [--repeats 3] [--skip-single]

1. The single-run loop (`run_offline`, the cores in Python) over the paper matrix, in one process, --repeats
   times: simulated seconds per wall second (x real time) of the best pass, every pass printed.
2. The batched loop (`run_batch`): --runs runs of --seconds each (rectangle, harmonic disturbance, PID+AFC,
   IN spread over [0.02, 0.3]) in chunks of 50, on one process and on two (spawned, warmed up first), in turns
   --repeats times: simulated run-seconds per wall second (the best turn of each, every turn printed), and the
   scaling efficiency rate(2) / (2 rate(1)).
3. The same runs as a study (setup, loop, metrics, CSV) on a local Dask cluster of one worker, then of two.
Every figure is measured in this run, side by side (the machine is shared: compare ratios); the load average
(/proc/loadavg: runnable processes over 1, 5 and 15 minutes) is printed at the start and at the end.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from rrr3_bringup.batch import run_batch
from rrr3_bringup.matrix import paper_matrix
from rrr3_bringup.offline import load_scenario, run_offline
from rrr3_bringup.study import RunSpec, build_setup, parse_study, run_study

CHUNK = 50
IN = "controller_node.inertia_estimate"


def single_run_loop(repeats: int) -> None:
    setups = [load_scenario(sc) for sc in paper_matrix(False)]
    run_offline(setups[0], 50)  # JIT cache load, first calls
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        samples = sum(len(run_offline(s)) for s in setups)
        walls.append(time.perf_counter() - t0)
    wall = min(walls)
    others = ", ".join(f"{samples * 1e-3 / w:.1f}x" for w in walls)
    print(f"single-run loop (run_offline), paper matrix: {len(setups)} runs, {samples} samples "
          f"({samples * 1e-3:.1f} s simulated) in {wall:.2f} s: {samples * 1e-3 / wall:.1f}x real time "
          f"({1e6 * wall / samples:.1f} us per sample; best of {repeats}: {others})")


def _specs(runs: int) -> list[RunSpec]:
    values = np.linspace(0.02, 0.3, runs)
    return [RunSpec(i, "rectangle-harmonic-pid_afc", "constant", 0, ((IN, [float(v)] * 3),))
            for i, v in enumerate(values)]


def _chunk(args: tuple[list[RunSpec], int]) -> int:
    """Build and run one chunk; returns the samples simulated (setup time included, as a study pays it)."""
    specs, n = args
    return sum(len(r) for r in run_batch([build_setup(s, {}) for s in specs], n))


def _warm(n: int) -> None:
    _chunk((_specs(1), n))


def batched_loop(runs: int, n: int, repeats: int) -> dict[int, float]:
    """The rates of one and of two processes, measured `repeats` times in turns (1, 2, 1, 2, ...): each figure is
    the best of its turns, the others printed beside it (the machine is shared and its speed drifts)."""
    specs = _specs(runs)
    chunks = [(specs[i:i + CHUNK], n) for i in range(0, runs, CHUNK)]
    ctx = mp.get_context("spawn")
    walls: dict[int, list[float]] = {1: [], 2: []}
    samples = 0
    with ctx.Pool(1, initializer=_warm, initargs=(10,)) as one, ctx.Pool(2, initializer=_warm, initargs=(10,)) as two:
        for procs, pool in ((1, one), (2, two)):
            pool.map(_warm, [10] * procs)
        for _ in range(repeats):
            for procs, pool in ((1, one), (2, two)):
                t0 = time.perf_counter()
                samples = sum(pool.map(_chunk, chunks, chunksize=1))
                walls[procs].append(time.perf_counter() - t0)
    rates = {}
    for procs, times in walls.items():
        rates[procs] = samples * 1e-3 / min(times)
        others = ", ".join(f"{samples * 1e-3 / w:.0f}" for w in times)
        print(f"batched loop (run_batch), {procs} process(es): {runs} runs x {n} samples "
              f"({samples * 1e-3:.0f} run-s simulated) in {min(times):.2f} s: {rates[procs]:.0f} run-s per wall s "
              f"(best of {len(times)}: {others})")
    print(f"  scaling 1 -> 2 processes: {rates[2] / rates[1]:.2f}x, efficiency {rates[2] / (2 * rates[1]):.0%}")
    return rates


def study_on_dask(runs: int, seconds: float) -> None:
    data = {"name": "bench", "scenarios": ["rectangle-harmonic-pid_afc"], "duration": seconds, "chunk": CHUNK,
            "axes": {IN: {"linspace": [0.02, 0.3, runs]}}}
    study = parse_study(data)
    rates = {}
    for workers in (1, 2):
        from distributed import Client, LocalCluster

        with tempfile.TemporaryDirectory() as tmp, \
                LocalCluster(n_workers=workers, threads_per_worker=1, dashboard_address=None) as lc, \
                Client(lc) as client:
            client.run(_warm, 10)
            t0 = time.perf_counter()
            run_study(study, Path(tmp) / "out", scheduler=lc.scheduler_address, progress=False)
            wall = time.perf_counter() - t0
        rates[workers] = runs * seconds / wall
        print(f"study on Dask, {workers} worker(s): {runs} runs of {seconds:g} s in {wall:.2f} s: "
              f"{rates[workers]:.0f} run-s per wall s")
    print(f"  scaling 1 -> 2 workers: {rates[2] / rates[1]:.2f}x, efficiency {rates[2] / (2 * rates[1]):.0%}")


def load_average() -> str:
    """The 1, 5 and 15 minute load averages (other processes on the machine compete for its cores)."""
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "unknown (no /proc/loadavg)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=500)
    ap.add_argument("--seconds", type=float, default=8.0, help="simulated seconds per run of the batched loop")
    ap.add_argument("--skip-single", action="store_true", help="skip the single-run loop")
    ap.add_argument("--repeats", type=int, default=3,
                    help="passes of the single-run loop; turns of the batched loop on one and on two processes")
    args = ap.parse_args()
    n = round(args.seconds / 1e-3) + 1
    print(f"load average at start: {load_average()} ({os.cpu_count()} cores)")
    if not args.skip_single:
        single_run_loop(args.repeats)
    batched_loop(args.runs, n, args.repeats)
    study_on_dask(args.runs, args.seconds)
    print(f"load average at end: {load_average()}")


if __name__ == "__main__":
    main()
