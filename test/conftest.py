"""Fixtures of the system tests: an isolated ROS graph per test, a node launcher that stops every process it
started, and the in-process probe (the helpers themselves are in loop_helpers.py).

Every test gets a fresh ROS_DOMAIN_ID (never reused within the session) with
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, set both for the node processes and for this process.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from loop_helpers import Nodes, Probe, fresh_domain
from rrr3_ros.launch import isolated_env


@pytest.fixture
def ros_env(monkeypatch: pytest.MonkeyPatch) -> dict[str, str]:
    """Environment of a private ROS graph; also applied to this process (the probe, the runner)."""
    env = isolated_env(fresh_domain())
    for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE"):
        monkeypatch.setenv(key, env[key])
    monkeypatch.delenv("ROS_STATIC_PEERS", raising=False)
    return env


@pytest.fixture
def nodes(ros_env: dict[str, str], tmp_path: Path) -> Iterator[Nodes]:
    """Node launcher for one test; every process it started is stopped at teardown, pass or fail."""
    launcher = Nodes(ros_env, tmp_path)
    try:
        yield launcher
    finally:
        launcher.stop_all()


@pytest.fixture
def probe(ros_env: dict[str, str]) -> Iterator[Probe]:
    p = Probe(int(ros_env["ROS_DOMAIN_ID"]))
    try:
        yield p
    finally:
        p.close()
