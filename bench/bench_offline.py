"""Wall time of the paper matrix through the offline runner (python bench/bench_offline.py [--gravity])."""

from __future__ import annotations

import argparse
import time

from rrr3_bringup.cli import run_parallel
from rrr3_bringup.matrix import paper_matrix
from rrr3_bringup.offline import load_scenario, run_offline


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--gravity", action="store_true", help="also the second set with gravity")
    args = ap.parse_args()
    scenarios = paper_matrix(False) + (paper_matrix(True) if args.gravity else [])
    for jobs in (1, 2):
        t0 = time.perf_counter()
        samples = sum(len(r) for r in run_parallel(scenarios, jobs)) if jobs > 1 else sum(
            len(run_offline(load_scenario(sc))) for sc in scenarios)
        wall = time.perf_counter() - t0
        sim = samples * 1e-3
        print(f"offline matrix, {jobs} process(es): {len(scenarios)} runs, {samples} control samples "
              f"({sim:.1f} s simulated) in {wall:.1f} s wall: {sim / wall:.1f}x real time, "
              f"{1e6 * wall * jobs / samples:.0f} us per sample per process")


if __name__ == "__main__":
    main()
