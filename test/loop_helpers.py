"""Helpers of the system tests (imported by conftest.py and the test modules): node processes that are
always stopped, an in-process rclpy probe that records and publishes on the nodes' topics, CPU hogs, and
the comparison of a recorded run with the offline runner."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rrr3_bringup.analysis import compare, load_run
from rrr3_bringup.experiment import RunResult
from rrr3_bringup.matrix import config_dir
from rrr3_bringup.offline import Scenario, load_scenario, run_offline
from rrr3_ros.launch import DOMAIN_ID_RANGE, NodeProcess
from rrr3_ros.messages import stamp_ns
from rrr3_ros.qos import data_qos
from sensor_msgs.msg import JointState

# Reader-side queue of the probe: deep, so a burst of a fast lockstep run is never overwritten.
PROBE_DEPTH = 20000
NODES = {  # node name -> (package, executable)
    "plant_node": ("rrr3_sim", "plant_node"),
    "controller_node": ("rrr3_control", "controller_node"),
    "trajectory_node": ("rrr3_trajectory", "trajectory_node"),
    "recorder": ("rrr3_bag", "recorder_node"),
}
_used_domains: set[int] = set()


def fresh_domain() -> int:
    low, high = DOMAIN_ID_RANGE
    free = [d for d in range(low, high + 1) if d not in _used_domains]
    domain = random.Random(os.getpid() ^ time.monotonic_ns()).choice(free)
    _used_domains.add(domain)
    return domain


def stop_together(procs: Sequence[NodeProcess], timeout: float = 5.0) -> list[int]:
    """One SIGINT to each process at once, then wait; a process still running after `timeout`
    gets NodeProcess.stop's escalation (SIGINT, SIGTERM, SIGKILL). Exit statuses, in order."""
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
              tag: str = "", remappings: dict[str, str] | None = None) -> NodeProcess:
        """Start `node` (its stats_file beside its log, unless it is the recorder)."""
        package, exe = NODES[node]
        name = f"{node}{tag}"
        params = dict(parameters or {})
        if node != "recorder":
            params.setdefault("stats_file", str(self.stats_path(name)))
        proc = NodeProcess.from_package(package, exe, self.folder / f"{name}.log", env=self.env,
                                        params_files=params_files, parameters=params, remappings=remappings)
        self.procs.append(proc)
        return proc

    def stats_path(self, name: str) -> Path:
        return self.folder / f"{name}.json"

    def stats(self, name: str) -> dict[str, Any]:
        return json.loads(self.stats_path(name).read_text())

    def stop_all(self) -> None:
        stop_together([p for p in self.procs if p.poll() is None])


@dataclass
class Topic:
    """Decoded messages of one topic, in arrival order: (stamp ns, value)."""

    rows: list[tuple[int, Any]] = field(default_factory=list)

    def by_stamp(self) -> dict[int, Any]:
        """The first message per stamp (a resend repeats the same values)."""
        out: dict[int, Any] = {}
        for stamp, value in self.rows:
            out.setdefault(stamp, value)
        return out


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
        fn = decode or (lambda m: m)

        def cb(msg: Any) -> None:
            row = (stamp_ns(msg) if hasattr(msg, "header") else 0, fn(msg))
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


def joint_state_values(msg: JointState) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    return list(msg.name), np.array(msg.position), np.array(msg.velocity), np.array(msg.effort)


def paper_files(*layers: str) -> list[Path]:
    """The installed paper layers, as the README's manual example passes them."""
    return [config_dir() / f"{layer}.yaml" for layer in ("common", *layers)]


def offline_for(sc: Scenario, n_samples: int):
    ref = run_offline(load_scenario(sc), n_samples=n_samples)
    assert ref.status == "completed", ref.message
    return ref


def assert_equals_offline(res: RunResult, sc: Scenario) -> dict[str, float]:
    """The recorded run equals the offline run of its scenario bit for bit, over every sample it holds."""
    run = load_run(res.mcap, sc.name)
    assert len(run) == res.n_samples, (len(run), res.n_samples)
    diff = compare(run, offline_for(sc, len(run)))
    assert diff["samples"] == res.n_samples
    assert diff["max_abs_diff_q"] == 0.0 and diff["max_abs_diff_qd"] == 0.0, diff
    assert diff["max_abs_diff_tau_cmd"] == 0.0 and diff["max_abs_diff_q_star"] == 0.0, diff
    assert np.max(np.abs(run.q[-1] - run.q[0])) > 1e-4, "the robot must move, or equality proves nothing"
    return diff


class CpuHogs:
    """`n` busy processes (pure spinning Python), stopped on exit."""

    def __init__(self, n: int) -> None:
        self.procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]

    def __enter__(self) -> CpuHogs:
        return self

    def __exit__(self, *_exc: object) -> None:
        for p in self.procs:
            p.kill()
            p.wait()
