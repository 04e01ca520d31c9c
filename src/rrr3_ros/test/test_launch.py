"""launch.py: isolated environment, ros2run-style executable lookup, argument building, stop."""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import pytest
from rrr3_ros.launch import (
    DOMAIN_ID_RANGE,
    ExecutableNotFoundError,
    LaunchError,
    NodeProcess,
    find_executable,
    isolated_env,
    ros_arguments,
)


def _fake_prefix(root: Path, package: str, executables: list[str]) -> Path:
    marker = root / "share" / "ament_index" / "resource_index" / "packages" / package
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.write_text("")
    lib = root / "lib" / package
    lib.mkdir(parents=True, exist_ok=True)
    for name in executables:
        exe = lib / name
        exe.write_text("#!/bin/sh\n")
        exe.chmod(0o755)
    return root


def test_isolated_env_sets_a_private_graph_and_leaves_base_alone():
    base = {"ROS_DOMAIN_ID": "0", "ROS_STATIC_PEERS": "10.0.0.1", "KEEP": "x"}
    env = isolated_env(base=base)
    low, high = DOMAIN_ID_RANGE
    assert low <= int(env["ROS_DOMAIN_ID"]) <= high
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert env["PYTHONUNBUFFERED"] == "1"
    assert "ROS_STATIC_PEERS" not in env and env["KEEP"] == "x"
    assert base["ROS_DOMAIN_ID"] == "0" and "ROS_STATIC_PEERS" in base
    assert isolated_env(42, base=base)["ROS_DOMAIN_ID"] == "42"
    ids = {isolated_env(base=base)["ROS_DOMAIN_ID"] for _ in range(50)}
    assert len(ids) > 1  # fresh per call, not a constant


@pytest.mark.parametrize("bad", [0, 102, -3, 7.0])
def test_isolated_env_refuses_an_unsafe_domain_id(bad):
    with pytest.raises(LaunchError, match="domain_id"):
        isolated_env(bad, base={})


def test_find_executable_takes_the_first_prefix_with_the_package(tmp_path):
    first = _fake_prefix(tmp_path / "a", "pkg", ["node"])
    second = _fake_prefix(tmp_path / "b", "pkg", ["node", "other"])
    env = {"AMENT_PREFIX_PATH": os.pathsep.join([str(first), str(second)])}
    assert find_executable("pkg", "node", env) == first / "lib" / "pkg" / "node"
    # ros2run looks only in the package's own prefix, not in later ones.
    with pytest.raises(ExecutableNotFoundError, match=r"'other'.*it has: node"):
        find_executable("pkg", "other", env)


def test_find_executable_names_a_missing_package_and_an_empty_path(tmp_path):
    env = {"AMENT_PREFIX_PATH": str(_fake_prefix(tmp_path, "pkg", ["node"]))}
    with pytest.raises(ExecutableNotFoundError, match="package 'nope' not found"):
        find_executable("nope", "node", env)
    with pytest.raises(ExecutableNotFoundError, match="AMENT_PREFIX_PATH is empty"):
        find_executable("pkg", "node", {})


def test_find_executable_skips_a_file_that_is_not_executable(tmp_path):
    prefix = _fake_prefix(tmp_path, "pkg", ["node"])
    (prefix / "lib" / "pkg" / "node").chmod(0o644)
    with pytest.raises(ExecutableNotFoundError, match="no executable 'node'"):
        find_executable("pkg", "node", {"AMENT_PREFIX_PATH": str(prefix)})
    assert issubclass(ExecutableNotFoundError, ValueError)


def test_find_executable_finds_the_workspace_recorder():
    path = find_executable("rrr3_bag", "recorder_node")
    assert path.name == "recorder_node" and path.parent.name == "rrr3_bag"


def test_ros_arguments_render_each_parameter_type(tmp_path):
    params_file = tmp_path / "p.yaml"
    params_file.write_text("x: {ros__parameters: {}}\n")
    args = ros_arguments(
        "rec",
        [params_file],
        {"on": True, "n": 3, "rate": 0.5, "path": "/tmp/a b", "ver": "1.0", "t": ["/a", "/b"]},
        {"chatter": "talk"},
    )
    assert args[:3] == ["--ros-args", "-r", "__node:=rec"]
    assert args[3:5] == ["--params-file", str(params_file)]
    pairs = [args[i + 1] for i, a in enumerate(args) if a == "-p"]
    assert pairs == [
        "on:=true", "n:=3", "rate:=0.5", 'path:="/tmp/a b"', 'ver:="1.0"', 't:=["/a", "/b"]',
    ]
    assert args[-2:] == ["-r", "chatter:=talk"]


def test_ros_arguments_refuse_an_empty_list_and_a_missing_params_file(tmp_path):
    with pytest.raises(LaunchError, match=r"'topics'.*empty list"):
        ros_arguments(parameters={"topics": []})
    with pytest.raises(LaunchError, match="params file not found"):
        ros_arguments(params_files=[tmp_path / "missing.yaml"])


IGNORE = (
    "import signal, sys, time\n"
    "for s in sys.argv[1].split(','):\n"
    "    signal.signal(getattr(signal, s), signal.SIG_IGN)\n"
    "print('armed', flush=True)\n"
    "time.sleep(30)\n"
)


@pytest.mark.parametrize(
    ("ignored", "expected"),
    [("SIGINT", -signal.SIGTERM), ("SIGINT,SIGTERM", -signal.SIGKILL)],
)
def test_stop_escalates_when_a_signal_is_ignored(tmp_path, ignored, expected):
    proc = NodeProcess([sys.executable, "-c", IGNORE, ignored], tmp_path / "ign.log")
    with proc:
        proc.wait_for_log("armed", timeout=10.0)
        assert proc.poll() is None
        assert proc.stop(timeout=0.3) == expected
    assert proc.returncode == expected


def test_log_tail_and_an_early_exit_reported_with_the_output(tmp_path):
    script = "import sys\nfor i in range(30): print('line', i)\nsys.exit(4)\n"
    with NodeProcess([sys.executable, "-c", script], tmp_path / "x.log", name="talker") as proc:
        with pytest.raises(LaunchError, match=r"(?s)talker exited with status 4.*line 29"):
            proc.wait_for_log("never printed")
    assert proc.log_tail(2) == "line 28\nline 29"
    assert proc.returncode == 4


def test_a_missing_command_is_a_launch_error(tmp_path):
    with pytest.raises(LaunchError, match="cannot start"):
        NodeProcess(tmp_path / "no_such_program", tmp_path / "n.log")
