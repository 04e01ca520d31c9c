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
import subprocess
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
from rrr3_bringup.offline import Scenario, load_scenario, run_offline
from rrr3_bringup.run_data import RunData
from rrr3_ros.launch import DOMAIN_ID_RANGE, NodeProcess, isolated_env
from rrr3_ros.messages import from_stamp, planar_pose
from rrr3_ros.node_main import READY_TEXT
from rrr3_ros.qos import data_qos
from rrr3_ros.timebase import seconds_to_ns
from sensor_msgs.msg import JointState

# Reader-side queue of the probe: deep, so a burst of a fast lockstep run is never overwritten.
PROBE_DEPTH = 5000
NODES = {  # node name -> (package, executable)
    "plant_node": ("rrr3_sim", "plant_node"),
    "controller_node": ("rrr3_control", "controller_node"),
    "trajectory_node": ("rrr3_trajectory", "trajectory_node"),
}
# frame_id of messages a test injects itself; the probe's recorders skip them.
INJECTED_FRAME = "rrr3_test_injected"
# Comparison runs: a node stalled > 0.1 s on a loaded 2-core machine would trip the default
# command_timeout, and the safe stop's brakes change the motion; the fault tests check 0.1 s.
LOCKSTEP_COMMAND_TIMEOUT = 2.0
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


def stop_together(procs: Sequence[NodeProcess], timeout: float = 5.0) -> list[int]:
    """One SIGINT to each process at once, then wait; a process still running after `timeout`
    gets NodeProcess.stop's escalation (SIGINT, SIGTERM, SIGKILL). Exit statuses, in order.

    Never a second SIGINT right away: one arriving while rclpy shuts down kills the process (-2).
    """
    for proc in procs:
        proc.send_signal(signal.SIGINT)
    codes = []
    for proc in procs:
        try:
            codes.append(proc.wait(timeout))
        except subprocess.TimeoutExpired:
            codes.append(proc.stop())
    return codes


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
        stop_together(self.procs)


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
            if msg.header.frame_id == INJECTED_FRAME:
                return  # the test's own garbage, not data of the run
            row = (from_stamp(msg.header.stamp), fn(msg))
            with self.lock:
                out.rows.append(row)

        self.node.create_subscription(msg_type, topic, cb, data_qos(PROBE_DEPTH))
        return out

    def publishes(self, topic: str, node: str) -> bool:
        """Whether the probe has discovered `node` publishing on `topic` (relative to the root)."""
        infos = self.node.get_publishers_info_by_topic(f"/{topic.lstrip('/')}")
        return any(i.node_name == node for i in infos)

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
        self.js_readers = 0  # the probe's joint_states subscriptions so far (they outlive a run)

    def start(self, sc: Scenario, duration: float, tag: str = "", min_subscribers: int = 2,
              plant_parameters: dict[str, Any] | None = None) -> dict[str, NodeProcess]:
        """Controller, trajectory, then the plant of `sc`; the plant waits for `min_subscribers`
        joint_states readers (default: the controller and the probe) before its first sample."""
        files = sc.param_files
        sim = {"use_sim_time": True}
        # start_delay: the plant seeing a reader does not mean that reader has matched the plant's
        # writers yet; a second of settling lets every endpoint pair match (the runner does the same).
        plant = {"duration": duration, "min_subscribers": min_subscribers, "start_delay": 1.0,
                 **(plant_parameters or {})}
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
        cmd = self.probe.record(JointState, "joint_commands")
        pose = self.probe.record(PoseStamped, "platform_pose")
        # The plant waits for the controller and every probe joint_states reader, this run's included:
        # a second run in the same test must not start on the first run's reader alone.
        self.js_readers += 1
        procs = self.start(sc, duration, tag, min_subscribers=1 + self.js_readers,
                           plant_parameters={"command_timeout": LOCKSTEP_COMMAND_TIMEOUT})
        # The plant starts once the probe reads joint_states too, so subscribe to that last, when
        # the probe already hears the controller's commands and the plant's poses.
        self.probe.wait_for(lambda: self.probe.publishes("joint_commands", "controller_node")
                            and self.probe.publishes("platform_pose", "plant_node"), 30.0,
                            "the probe to match the controller's and the plant's publishers")
        js = self.probe.record(JointState, "joint_states")
        if during is not None:
            self.probe.wait_for(lambda: bool(js.rows), 30.0, "the first joint_states sample")
            during(js)
        plant = procs["plant_node"]
        assert plant.wait(timeout=60.0) == 0, plant.log_tail()
        others = [procs["controller_node"], procs["trajectory_node"]]
        for proc, code in zip(others, stop_together(others), strict=True):
            assert code == 0, proc.log_tail()
        safe_stops = self.nodes.stats(f"plant_node{tag}")["safe_stops"]
        assert safe_stops == 0, f"{safe_stops} safe stop(s) braked the motion: a node stalled on this machine"
        with self.probe.lock:
            return LoopRun(js.by_stamp(), cmd.by_stamp(), pose.by_stamp(),
                           self.nodes.stats(f"plant_node{tag}"), self.nodes.stats(f"controller_node{tag}"))


@pytest.fixture
def loop(nodes: Nodes, probe: Probe) -> Loop:
    return Loop(nodes, probe)


@dataclass
class Reference:
    """The offline run of a scenario over samples k = 0..N, with their stamps k * control_period (ns)."""

    run: RunData
    stamps: list[int]

    def deviations(self, ros: LoopRun) -> dict[str, float]:
        """Max |ROS - offline| per channel over every sample; the ROS run must hold each sample."""
        stamps, ref = self.stamps, self.run
        assert sorted(ros.joint_states) == stamps, "joint_states must carry exactly the stamps k * period"
        assert sorted(ros.platform_pose) == stamps
        # The last sample's command may be cut off by the plant exiting; every earlier one must be there.
        assert set(stamps[:-1]) <= set(ros.joint_commands)
        js = [ros.joint_states[s] for s in stamps]
        assert all(names == ["joint1", "joint2", "joint3"] for names, *_ in js)
        cmd = np.array([ros.joint_commands[s][3] for s in stamps[:-1]])
        got = {"q": np.array([r[1] for r in js]), "qd": np.array([r[2] for r in js]),
               "effort": np.array([r[3] for r in js]),
               "pose": np.array([ros.platform_pose[s] for s in stamps])}
        out = {k: float(np.max(np.abs(v - getattr(ref, k)))) for k, v in got.items()}
        out["tau_cmd"] = float(np.max(np.abs(cmd - ref.tau_cmd[:-1])))
        return out


def offline_reference(sc: Scenario, duration: float) -> Reference:
    setup = load_scenario(sc)
    period = setup.plant.config.control_period
    n = round(duration / period)
    ref = run_offline(setup, n + 1)
    assert ref.status == "completed", ref.message
    return Reference(ref, [seconds_to_ns(k * period) for k in range(n + 1)])


@pytest.fixture
def reference() -> Callable[[Scenario, float], Reference]:
    """`reference(scenario, duration)`: the offline runner's samples for a lockstep run of that length."""
    return offline_reference
