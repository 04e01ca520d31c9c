"""The examples run as a user runs them (a short duration keeps this quick)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from rrr3_ros.launch import isolated_env

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def test_run_and_compare_runs_through_ros_loads_compares_and_plots(tmp_path):
    run = subprocess.run([sys.executable, str(EXAMPLES / "run_and_compare.py"), "triangle-harmonic-pid",
                          "--duration", "0.2", "--out", str(tmp_path)], cwd=tmp_path, env=isolated_env(),
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr[-3000:]
    assert run.stdout.startswith("triangle-harmonic-pid: completed"), run.stdout
    assert "201 samples;" in run.stdout
    assert "ROS vs offline: max |dq| 0 rad, max |dtau| 0 Nm" in run.stdout  # lockstep = offline, bit for bit
    folder = tmp_path / "triangle-harmonic-pid"
    assert (folder / "path.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (folder / "run.mcap").stat().st_size > 0
