"""`colcon test` runs each package's tests with pytest and `colcon test-result` reports them.

A package that declares no pytest dependency in its setup.py makes colcon fall back to unittest, which
finds none of these tests and still reports success; this test catches that. To stay cheap it runs one
test file per package (the whole suite is `bash scripts/test.sh`), on the workspace that
scripts/setup.sh built, with results and logs in a temporary folder.
"""

from __future__ import annotations

import os
import re
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
# One quick test file per package (any file would do: the point is that pytest, not unittest, runs it).
ONE_FILE = {
    "rrr3_bag": "test/test_schema.py",
    "rrr3_bringup": "test/test_metrics_report.py",
    "rrr3_control": "test/test_pid.py",
    "rrr3_model": "test/test_params.py",
    "rrr3_ros": "test/test_qos.py",
    "rrr3_sim": "test/test_disturbances.py",
    "rrr3_trajectory": "test/test_timing.py",
}


def _colcon(*args: str, log_base: Path) -> subprocess.CompletedProcess[str]:
    cmd = ["colcon", "--log-base", str(log_base), *args]
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300, env=os.environ.copy())


def test_every_package_has_a_file_here():
    packages = {p.parent.name for p in (REPO / "src").glob("*/package.xml")}
    assert packages == set(ONE_FILE)
    for pkg, f in ONE_FILE.items():
        assert (REPO / "src" / pkg / f).is_file(), f"{pkg}: {f} is gone; name another of its test files here"


def test_colcon_test_runs_pytest_in_every_package(tmp_path):
    results = tmp_path / "results"
    for pkg, f in ONE_FILE.items():
        run = _colcon("test", "--base-paths", "src", "--build-base", "build", "--install-base", "install",
                      "--test-result-base", str(results), "--packages-select", pkg,
                      "--event-handlers", "console_direct-", "--pytest-args", f, log_base=tmp_path / "log")
        assert run.returncode == 0, f"colcon test {pkg}: {run.stdout[-2000:]}{run.stderr[-2000:]}"
    counts = {}
    for pkg in ONE_FILE:
        suite = ET.parse(results / pkg / "pytest.xml").getroot()
        suite = suite if suite.tag == "testsuite" else suite.find("testsuite")
        counts[pkg] = int(suite.get("tests"))
        assert counts[pkg] >= 1, f"{pkg}: colcon ran no test"
        assert suite.get("failures") == "0" and suite.get("errors") == "0", f"{pkg}: {ET.tostring(suite)[:500]}"
        assert suite.get("name") == "pytest", f"{pkg}: not run by pytest"

    report = _colcon("test-result", "--test-result-base", str(results), "--all", "--verbose",
                     log_base=tmp_path / "log")
    assert report.returncode == 0, report.stdout + report.stderr
    summary = re.search(r"^Summary: (\d+) tests, 0 errors, 0 failures, (\d+) skipped$", report.stdout, re.M)
    assert summary, report.stdout
    assert int(summary.group(1)) == sum(counts.values())
    for pkg, n in counts.items():
        assert re.search(rf"{pkg}/pytest\.xml: {n} tests, 0 errors, 0 failures", report.stdout), report.stdout
