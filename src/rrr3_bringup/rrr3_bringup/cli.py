"""`rrr3` command line: run the paper matrix offline or through ROS, analyse recordings."""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from rrr3_bringup.matrix import paper_matrix, parse_scenario_name
from rrr3_bringup.metrics import markdown_table
from rrr3_bringup.offline import Scenario, load_scenario, run_offline
from rrr3_bringup.report import write_report
from rrr3_bringup.run_data import RunData


def _run_one(sc: Scenario) -> RunData:
    return run_offline(load_scenario(sc))


def run_parallel(scenarios: Sequence[Scenario], jobs: int) -> list[RunData]:
    """Offline runs on `jobs` processes (each run is deterministic, so the order of completion is irrelevant)."""
    runs: dict[str, RunData] = {}
    with ProcessPoolExecutor(max_workers=max(1, jobs)) as pool:
        futures = {pool.submit(_run_one, sc): sc for sc in scenarios}
        for i, fut in enumerate(as_completed(futures), 1):
            run = fut.result()
            runs[run.name] = run
            print(f"[{i}/{len(scenarios)}] {run.name}: {run.status} ({len(run)} samples)", file=sys.stderr, flush=True)
    return [runs[sc.name] for sc in scenarios]


def _offline(args: argparse.Namespace) -> int:
    scenarios = [parse_scenario_name(n) for n in args.scenario] if args.scenario else paper_matrix(False)
    if args.gravity and not args.scenario:
        scenarios += paper_matrix(True)
    for sc in scenarios:
        load_scenario(sc)  # refuse a bad file before any run starts
    t0 = time.perf_counter()
    runs = run_parallel(scenarios, args.jobs)
    elapsed = time.perf_counter() - t0
    out = Path(args.out)
    metrics = write_report([r for r in runs if "gravity" not in r.name], out, "rrr3 offline: paper matrix, g = 0")
    text = markdown_table(metrics)
    grav = [r for r in runs if "gravity" in r.name]
    if grav:
        gm = write_report(grav, out / "gravity", "rrr3 offline: paper matrix, gravity -y")
        text += "\nWith gravity (0, -9.81) m/s^2:\n\n" + markdown_table(gm)
    print(text)
    print(f"offline: {len(runs)} runs in {elapsed:.1f} s; report in {out}/metrics.md", file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="rrr3", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    off = sub.add_parser("offline", help="run the paper matrix (or given scenarios) without ROS and write the report")
    off.add_argument("scenario", nargs="*", help="names like triangle-constant-pid_afc[-gravity]; default: all")
    off.add_argument("--gravity", action="store_true", help="also run the second set with gravity along -y")
    off.add_argument("--out", default="results/offline", help="results folder (default results/offline)")
    off.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="parallel runs (default: cores)")
    off.set_defaults(func=_offline)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, OSError) as exc:
        print(f"rrr3 {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
