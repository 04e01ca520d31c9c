"""Fixtures of the system tests: an isolated ROS graph per test, node processes that are always
stopped, and an in-process rclpy probe that records and publishes on the nodes' topics.

Every test gets a fresh ROS_DOMAIN_ID (never reused within the session) with
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, set both for the node processes and for the probe.
"""

from __future__ import annotations

import json
import os
import random
import signal
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rrr3_bringup.offline import Scenario
from rrr3_ros.launch import DOMAIN_ID_RANGE, NodeProcess, isolated_env
from rrr3_ros.messages import from_stamp, planar_pose
from rrr3_ros.node_main import READY_TEXT
from rrr3_ros.qos import data_qos
from sensor_msgs.msg import JointState

# Reader-side queue of the probe: deep, so a burst of a fast lockstep run is never overwritten.
PROBE_DEPTH = 5000
NODES = {  # node name -> (package, executable)
    "plant_node": ("rrr3_sim", "plant_node"),
    "controller_node": ("rrr3_control", "controller_node"),
    "trajectory_node": ("rrr3_trajectory", "trajectory_node"),
}
_used_domains: set[int] = set()


def _fresh_domain() -> int:
    low, high = DOMAIN_ID_RANGE
    free = [d for d in range(low, high + 1) if d not in _used_domains]
    domain = random.Random(os.getpid() ^ time.monotonic_ns()).choice(free)
    _used_domains.add(domain)
    return domain


@pytest.fixture
def ros_env(monkeypatch: pytest.MonkeyPatch) -> dict[str, str]:
    """Environment of a private ROS graph; also applied to this process for the probe."""
    env = isolated_env(_fresh_domain())
    for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE"):
        monkeypatch.setenv(key, env[key])
    monkeypatch.delenv("ROS_STATIC_PEERS", raising=False)
    return env


class Nodes:
    """Starts rrr3 nodes as processes (logs and stats files under one folder); `stop_all` ends them."""

    def __init__(self, env: dict[str, str], folder: Path) -> None:
        self.env = env
        self.folder = folder
        self.procs: list[NodeProcess] = []

    def start(self, node: str, params_files: Sequence[Path] = (), parameters: dict[str, Any] | None = None,
              tag: str = "", ready: bool = True) -> NodeProcess:
        """Start `node` with a stats_file beside its log; wait until it spins unless `ready` is False."""
        package, exe = NODES[node]
        name = f"{node}{tag}"
        params = {"stats_file": str(self.stats_path(name)), **(parameters or {})}
        proc = NodeProcess.from_package(package, exe, self.folder / f"{name}.log", env=self.env,
                                        params_files=params_files, parameters=params)
        self.procs.append(proc)
        if ready:
            proc.wait_for_log(READY_TEXT, timeout=30.0)
        return proc

    def stats_path(self, name: str) -> Path:
        return self.folder / f"{name}.json"

    def stats(self, name: str) -> dict[str, Any]:
        return json.loads(self.stats_path(name).read_text())

    def stop_all(self) -> None:
        """Signal every node at once, then wait for each (escalating to SIGTERM, SIGKILL)."""
        for proc in self.procs:
            proc.send_signal(signal.SIGINT)
        for proc in reversed(self.procs):
            proc.stop()


@pytest.fixture
def nodes(ros_env: dict[str, str], tmp_path: Path) -> Iterator[Nodes]:
    """Node launcher for one test; every process it started is stopped at teardown, pass or fail."""
    launcher = Nodes(ros_env, tmp_path)
    try:
        yield launcher
    finally:
        launcher.stop_all()


@dataclass
class Topic:
    """Decoded messages of one topic, in arrival order: (stamp ns, value)."""

    rows: list[tuple[int, Any]] = field(default_factory=list)

    def by_stamp(self) -> dict[int, Any]:
        return dict(self.rows)


def _joint_state(msg: JointState) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    return (list(msg.name), np.array(msg.position), np.array(msg.velocity), np.array(msg.effort))


DECODERS: dict[type, Callable[[Any], Any]] = {JointState: _joint_state, PoseStamped: planar_pose}


class Probe:
    """An rclpy node in this test process, in its own context, spun by a background thread."""

    def __init__(self, domain_id: int) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node("rrr3_test_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self.running = True
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while self.running and self.context.ok():
            self.executor.spin_once(timeout_sec=0.02)

    def record(self, msg_type: type, topic: str, decode: Callable[[Any], Any] | None = None) -> Topic:
        """Subscribe (reliable, as the nodes publish) and keep (header stamp ns, decoded message)."""
        out = Topic()
        fn = decode or DECODERS.get(msg_type, lambda m: m)

        def cb(msg: Any) -> None:
            row = (from_stamp(msg.header.stamp), fn(msg))
            with self.lock:
                out.rows.append(row)

        self.node.create_subscription(msg_type, topic, cb, data_qos(PROBE_DEPTH))
        return out

    def wait_for(self, predicate: Callable[[], bool], timeout: float, what: str) -> float:
        """Poll until `predicate()` holds; the monotonic time it first did; AssertionError naming `what`."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                ok = predicate()
            if ok:
                return time.monotonic()
            time.sleep(0.005)
        raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def close(self) -> None:
        self.running = False
        self.thread.join(timeout=5.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def probe(ros_env: dict[str, str]) -> Iterator[Probe]:
    p = Probe(int(ros_env["ROS_DOMAIN_ID"]))
    try:
        yield p
    finally:
        p.close()


@dataclass
class LoopRun:
    """What the probe saw of one lockstep run, keyed by stamp (ns)."""

    joint_states: dict[int, Any]
    joint_commands: dict[int, Any]
    platform_pose: dict[int, Any]
    plant_stats: dict[str, Any]
    controller_stats: dict[str, Any]


class Loop:
    """Starts the three nodes of a scenario in lockstep and records a whole run with the probe."""

    def __init__(self, nodes: Nodes, probe: Probe) -> None:
        self.nodes = nodes
        self.probe = probe

    def start(self, sc: Scenario, duration: float, tag: str = "", min_subscribers: int = 2,
              plant_parameters: dict[str, Any] | None = None) -> dict[str, NodeProcess]:
        """Controller, trajectory, then the plant of `sc`; the plant waits for `min_subscribers`
        joint_states readers (default: the controller and the probe) before its first sample."""
        files = sc.param_files
        sim = {"use_sim_time": True}
        plant = {"duration": duration, "min_subscribers": min_subscribers, **(plant_parameters or {})}
        # Started together (start-up is mostly imports); the plant waits for its readers anyway.
        procs = {name: self.nodes.start(name, files, params, tag=tag, ready=False)
                 for name, params in (("controller_node", sim), ("trajectory_node", sim), ("plant_node", plant))}
        for proc in procs.values():
            proc.wait_for_log(READY_TEXT, timeout=60.0)
        return procs

    def run(self, sc: Scenario, duration: float, tag: str = "",
            during: Callable[[Topic], None] | None = None) -> LoopRun:
        """One whole lockstep run of `sc` for `duration` s of sim time; every node exits 0.

        `during(joint_states)` is called once the first sample arrived (e.g. to inject bad input).
        """
        js = self.probe.record(JointState, "joint_states")
        cmd = self.probe.record(JointState, "joint_commands")
        pose = self.probe.record(PoseStamped, "platform_pose")
        procs = self.start(sc, duration, tag)
        if during is not None:
            self.probe.wait_for(lambda: bool(js.rows), 30.0, "the first joint_states sample")
            during(js)
        plant = procs["plant_node"]
        assert plant.wait(timeout=60.0) == 0, plant.log_tail()
        for name in ("controller_node", "trajectory_node"):
            assert procs[name].stop() == 0, procs[name].log_tail()
        with self.probe.lock:
            return LoopRun(js.by_stamp(), cmd.by_stamp(), pose.by_stamp(),
                           self.nodes.stats(f"plant_node{tag}"), self.nodes.stats(f"controller_node{tag}"))


@pytest.fixture
def loop(nodes: Nodes, probe: Probe) -> Loop:
    return Loop(nodes, probe)
