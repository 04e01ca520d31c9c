"""The workspace as the README sets it up: `rrr3` on PATH after `. scripts/env.sh`, working from any
directory, with the scenario files found in the installed share directory through the ament index."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _shell(script: str, cwd: Path, timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    """`script` in a fresh bash that sourced scripts/env.sh, as a user's new terminal would."""
    env = {k: v for k, v in os.environ.items() if k in ("HOME", "LANG", "TMPDIR", "ROS_DOMAIN_ID")}
    env["PATH"] = "/usr/local/bin:/usr/bin:/bin"
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return subprocess.run(["bash", "-c", f". {REPO}/scripts/env.sh && {script}"], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def test_rrr3_is_on_path_from_the_workspace(tmp_path):
    run = _shell("command -v rrr3", tmp_path)
    assert run.returncode == 0, run.stderr
    assert Path(run.stdout.strip()) == REPO / "install" / "rrr3_bringup" / "bin" / "rrr3"


def test_rrr3_offline_runs_from_any_directory(tmp_path):
    run = _shell("rrr3 offline triangle-none-pid --jobs 1 --out here", tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "| triangle-none-pid |" in (tmp_path / "here" / "metrics.md").read_text()


def test_rrr3_paper_runs_from_any_directory(tmp_path):
    run = _shell("rrr3 paper triangle-none-pid --duration 0.2 --out here", tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    folder = tmp_path / "here" / "runs" / "triangle-none-pid"
    assert (folder / "run.mcap").stat().st_size > 0
    assert "| triangle-none-pid | completed |" in run.stdout


def test_without_the_workspace_the_error_says_what_to_source(tmp_path):
    run = _shell("export AMENT_PREFIX_PATH=$VIRTUAL_ENV && rrr3 offline triangle-none-pid", tmp_path)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        "rrr3 offline: error: rrr3_bringup is not in the ament index (AMENT_PREFIX_PATH): source the workspace "
        "first (. scripts/env.sh, or source install/setup.bash)"]
