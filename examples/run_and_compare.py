#!/usr/bin/env python3
"""rrr3 from Python: run one paper scenario through the ROS nodes, load its recording, compare it with
the offline runner (the same closed loop without ROS) and plot the platform's path.

    . scripts/env.sh
    python examples/run_and_compare.py                                  # triangle-constant-pid_afc
    python examples/run_and_compare.py rectangle-harmonic-pid --duration 2 --out /tmp/rrr3_example
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from rrr3_bringup.analysis import compare, load_run
from rrr3_bringup.experiment import run_scenario
from rrr3_bringup.matrix import parse_scenario_name
from rrr3_bringup.metrics import run_metrics
from rrr3_bringup.offline import load_scenario, run_offline


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default="triangle-constant-pid_afc")
    parser.add_argument("--duration", type=float, default=0.0, help="s of sim time (0: the whole path)")
    parser.add_argument("--out", type=Path, default=Path("results/example"))
    args = parser.parse_args(argv)

    # The scenario: the paper's parameter layers (config/paper, found through the ament index).
    scenario = parse_scenario_name(args.scenario)
    # Through ROS: plant, controller, trajectory and recorder on a fresh ROS domain, lockstep.
    result = run_scenario(scenario, args.out, duration=args.duration)
    print(f"{scenario.name}: {result.status} in {result.wall_s:.1f} s {result.message}".rstrip())
    if result.status == "failed":
        return 1
    # The recording as arrays (one row per sample), and the offline runner over the same samples.
    ros = load_run(result.mcap, scenario.name)
    offline = run_offline(load_scenario(scenario), n_samples=len(ros))
    diff = compare(ros, offline)
    m = run_metrics(ros)
    print(f"{len(ros)} samples; position error RMS {m.pos_rms_mm:.3f} mm, max {m.pos_max_mm:.3f} mm")
    print(f"ROS vs offline: max |dq| {diff['max_abs_diff_q']:.3g} rad, "
          f"max |dtau| {diff['max_abs_diff_tau_cmd']:.3g} Nm")

    fig, (path, error) = plt.subplots(1, 2, figsize=(10, 4.5))
    path.plot(ros.pose_des[:, 0], ros.pose_des[:, 1], "k--", label="desired")
    for run, style, label in ((ros, "-", "through ROS"), (offline, ":", "offline")):
        path.plot(run.pose[:, 0], run.pose[:, 1], style, label=label)
        error.plot(run.t, 1e3 * np.hypot(*(run.pose[:, :2] - run.pose_des[:, :2]).T), style, label=label)
    path.set(xlabel="x (m)", ylabel="y (m)", title=f"{scenario.name}: platform centre")
    path.set_aspect("equal", adjustable="datalim")
    error.set(xlabel="t (s)", ylabel="position error (mm)", title="tracking error")
    path.legend()
    error.legend()
    fig.tight_layout()
    figure = Path(result.folder) / "path.png"
    fig.savefig(figure, dpi=100)
    print(f"figure {figure}, recording {result.mcap}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
