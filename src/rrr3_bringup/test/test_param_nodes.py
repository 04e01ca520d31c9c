"""Parameters on the real node processes: bad start-up files refused (exit 2, one line naming the parameter,
nothing spun up), and typing through rclpy's parameter service as ``ros2 param set``/``describe`` use it.

Each test runs on a fresh domain (localhost discovery) and stops every process it starts. Set values are
built with rclpy.parameter.get_parameter_value, the function ros2cli turns its command-line text with:
"[30, 30, 30]" arrives as an integer array, "[1e9, 0.0, 0.0]" (YAML 1.1 reads 1e9 as text) as a string.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import pytest
import rclpy
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import get_parameter_value
from rclpy.parameter_client import AsyncParameterClient
from rrr3_bringup.matrix import scenario
from rrr3_ros.launch import NodeProcess, isolated_env
from rrr3_ros.node_main import READY_TEXT

PACKAGES = {"plant_node": "rrr3_sim", "controller_node": "rrr3_control", "trajectory_node": "rrr3_trajectory"}
BASE = scenario("triangle", "constant", "pid_afc").param_files


def section(node: str, lines: str) -> str:
    return f"{node}:\n  ros__parameters:\n" + "".join(f"    {line}\n" for line in lines.split("\n"))


# (node, extra file text or None, -p rules, what the one error line names)
BAD_STARTS = [
    ("plant_node", section("plant_node", 'control_period: "fast"'), {},
     r"'plant_node.control_period': .* sets 'fast', but rcl would silently keep 0.001"),
    ("controller_node", section("controller_node", "kp: []"), {}, r"'controller_node.kp': .*an empty list"),
    ("trajectory_node", section("trajectory_node", "repetitions: 1.5"), {},
     r"'trajectory_node.repetitions': .* sets 1.5, but rcl would silently keep 1"),
    ("plant_node", section("plant_node", "joint_names: [j1, j1, j3]"), {}, r"'plant_node.joint_names' lists 'j1'"),
    ("controller_node", section("controller_node", "min_subscribers: 4e12"), {},
     r"'controller_node.min_subscribers' must be an integer"),
    ("controller_node", section("controller_node", "stats_file: /no/such/folder/c.json"), {},
     r"'controller_node.stats_file': folder '/no/such/folder' does not exist"),
    ("trajectory_node", section("trajectory_node", "publish_period: 0.002"), {},
     r"different periods: .*'trajectory_node.publish_period' = 0.002"),
    ("plant_node", None, {"use_sim_time": True}, r"'plant_node.use_sim_time' must be false"),
    ("plant_node", section("/**", "duration: 1.0") + section("plant_node", "duration: 2.0"), {},
     r"'plant_node.duration': .* '/\*\*' overrides 'plant_node'"),
    ("controller_node", section("controller_node", "kp: [1e9, 0.0, 0.0]"), {},
     r"'controller_node.kp\[0\]' = 1000000000.0 is above its maximum"),
    ("plant_node", None, {"frictoin": 0.1}, r"unknown parameter 'plant_node.frictoin'"),
]


@pytest.fixture
def env() -> dict[str, str]:
    return isolated_env()


def start(node: str, env: dict[str, str], folder: Path, tag: str, text: str | None = None,
          parameters: dict | None = None) -> NodeProcess:
    files = list(BASE)
    if text is not None:
        extra = folder / f"{tag}.yaml"
        extra.write_text(text)
        files.append(extra)
    return NodeProcess.from_package(PACKAGES[node], node, folder / f"{tag}.log", env=env, params_files=files,
                                    parameters=parameters or {})


def test_bad_start_up_exits_2_with_one_line_naming_the_parameter(env, tmp_path):
    procs = [start(node, env, tmp_path, f"bad{i}", text, params) for i, (node, text, params, _) in
             enumerate(BAD_STARTS)]
    try:
        for proc, (node, _, _, named) in zip(procs, BAD_STARTS, strict=True):
            assert proc.wait(60.0) == 2, proc.log_tail()
            lines = [ln for ln in proc.log_text().splitlines() if ln.strip()]
            assert len(lines) == 1, lines  # nothing else: the node never spun
            assert lines[0].startswith(f"{node}: error: ParamError: "), lines[0]
            assert re.search(named, lines[0]), (named, lines[0])
            assert READY_TEXT not in proc.log_text()
    finally:
        for proc in procs:
            proc.stop()


def test_a_list_rcl_cannot_parse_still_exits_2(env, tmp_path):
    """rcl itself refuses `[30, 30.5, 30]` in rclpy.init, before any node exists: exit 2, the error line names
    the file (rrr3_ros.rcl_params, which the offline runner uses, names the parameter: test_param_startup)."""
    proc = start("controller_node", env, tmp_path, "mixed", section("controller_node", "kp: [30, 30.5, 30]"))
    try:
        assert proc.wait(60.0) == 2, proc.log_tail()
        last = [ln for ln in proc.log_text().splitlines() if ln.strip()][-1]
        assert last.startswith("controller_node: error: ") and "mixed.yaml" in last, last
    finally:
        proc.stop()


class Client:
    """A test node on the same private domain, calling one node's parameter services."""

    def __init__(self, env: dict[str, str], remote: str) -> None:
        self.context = Context()
        rclpy.init(args=[], context=self.context, domain_id=int(env["ROS_DOMAIN_ID"]))
        self.node = Node("param_test_client", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.params = AsyncParameterClient(self.node, remote)
        assert self.params.wait_for_services(timeout_sec=30.0), f"no parameter services of {remote}"

    def wait(self, future):
        self.executor.spin_until_future_complete(future, timeout_sec=10.0)
        assert future.done(), "no answer from the parameter service"
        return future.result()

    def set(self, name: str, text: str):
        """As `ros2 param set <node> name text` does it."""
        msg = ParameterMsg(name=name, value=get_parameter_value(text))
        return self.wait(self.params.set_parameters([msg])).results[0]

    def get(self, name: str):
        return self.wait(self.params.get_parameters([name])).values[0]

    def describe(self, name: str):
        return self.wait(self.params.describe_parameters([name])).descriptors[0]

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def controller(env, tmp_path) -> Iterator[Client]:
    """A controller_node started with `kp: [30, 30, 30]` (integers) in its last file."""
    proc = start("controller_node", env, tmp_path, "ctrl", section("controller_node", "kp: [30, 31, 32]"))
    client = None
    try:
        proc.wait_for_log(READY_TEXT, timeout=60.0)
        client = Client(env, "controller_node")
        yield client
    finally:
        if client is not None:
            client.close()
        assert proc.stop() == 0, proc.log_tail()


def test_integers_in_a_file_and_set_at_run_time_become_doubles(controller):
    kp = controller.get("kp")
    assert kp.type == ParameterType.PARAMETER_DOUBLE_ARRAY and list(kp.double_array_value) == [30.0, 31.0, 32.0]
    r = controller.set("kp", "[30, 30, 30]")  # ros2cli sends an integer array
    assert r.successful, r.reason
    kp = controller.get("kp")
    assert kp.type == ParameterType.PARAMETER_DOUBLE_ARRAY and list(kp.double_array_value) == [30.0, 30.0, 30.0]
    assert controller.describe("kp").type == ParameterType.PARAMETER_DOUBLE_ARRAY


def test_text_that_is_numbers_gets_the_range_message(controller):
    r = controller.set("kp", "[1e9, 0.0, 0.0]")  # ros2cli sends this as a string
    assert not r.successful and "'controller_node.kp[0]' = 1000000000.0 is above its maximum" in r.reason, r.reason
    assert list(controller.get("kp").double_array_value) == [30.0, 31.0, 32.0]  # the old value stays
    r = controller.set("kp", "thirty")
    assert not r.successful, r.reason
    r = controller.set("mode", "pd")
    assert not r.successful and "must be one of ['pid', 'pid_afc']" in r.reason, r.reason
    r = controller.set("control_period", "0.002")
    assert not r.successful and "read-only" in r.reason, r.reason


def test_descriptors_carry_ranges_and_choices(controller):
    mode = controller.describe("mode")
    assert mode.additional_constraints == "one of: pid, pid_afc" and not mode.read_only
    kp = controller.describe("kp")
    assert kp.floating_point_range[0].from_value == 0.0 and kp.floating_point_range[0].to_value == 1e4
    assert kp.additional_constraints == "3 elements; each in [0, 10000]"
    period = controller.describe("control_period")
    assert period.read_only and period.type == ParameterType.PARAMETER_DOUBLE
    assert (period.floating_point_range[0].from_value, period.floating_point_range[0].to_value) == (1e-5, 1.0)
    subs = controller.describe("min_subscribers")
    assert subs.integer_range[0].from_value == 0 and subs.integer_range[0].to_value == 100


def test_plant_refuses_sim_time_at_run_time(env, tmp_path):
    proc = start("plant_node", env, tmp_path, "plant", None, {"min_subscribers": 9})
    client = None
    try:
        proc.wait_for_log(READY_TEXT, timeout=60.0)
        client = Client(env, "plant_node")
        r = client.set("use_sim_time", "true")
        assert not r.successful and "'plant_node.use_sim_time' must be false" in r.reason, r.reason
        assert client.get("use_sim_time").bool_value is False
        assert client.describe("backend").additional_constraints == "one of: numba, numpy"
        vertices = client.describe("disturbance.constant")
        assert vertices.type == ParameterType.PARAMETER_DOUBLE_ARRAY
    finally:
        if client is not None:
            client.close()
        assert proc.stop() == 0, proc.log_tail()


def test_empty_list_parameter_is_typed(env, tmp_path):
    """trajectory_node's vertices default to [] (the default shape): declared as a double array all the same."""
    proc = start("trajectory_node", env, tmp_path, "traj", section("trajectory_node", "edge_durations: []"))
    client = None
    try:
        proc.wait_for_log(READY_TEXT, timeout=60.0)
        client = Client(env, "trajectory_node")
        assert client.describe("edge_durations").type == ParameterType.PARAMETER_DOUBLE_ARRAY
        assert client.describe("working_mode").additional_constraints == "3 elements; one of: -1, 1"
    finally:
        if client is not None:
            client.close()
        assert proc.stop() == 0, proc.log_tail()
