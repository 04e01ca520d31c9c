"""Fixtures: recordings of a run written with the rosbag2 MCAP writer, message by message as the loop publishes
them (rrr3 topic contract), so that analysis can be tested on exact, tampered and realtime recordings."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore
from rrr3_bag.mcap_bag import Rosbag2McapWriter
from rrr3_bringup.run_data import RunData

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
TYPES = {
    "/joint_states": "sensor_msgs/msg/JointState", "/joint_states_true": "sensor_msgs/msg/JointState",
    "/joint_commands": "sensor_msgs/msg/JointState", "/disturbance": "sensor_msgs/msg/JointState",
    "/afc_estimate": "sensor_msgs/msg/JointState", "/joint_accelerations": "trajectory_msgs/msg/JointTrajectory",
    "/joint_setpoint": "trajectory_msgs/msg/JointTrajectory", "/platform_pose": "geometry_msgs/msg/PoseStamped",
    "/desired_pose": "geometry_msgs/msg/PoseStamped", "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}
NAMES = ("joint1", "joint2", "joint3")


def header(ns: int) -> Any:
    sec, nanosec = divmod(ns, 1_000_000_000)
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id="world")


def joint_state(ns: int, names: Sequence[str] = NAMES, position: Any = (), velocity: Any = (),
                effort: Any = ()) -> Any:
    return T["sensor_msgs/msg/JointState"](header=header(ns), name=list(names), position=np.array(position, float),
                                           velocity=np.array(velocity, float), effort=np.array(effort, float))


def trajectory(ns: int, names: Sequence[str] = NAMES, points: int = 1, positions: Any = (), velocities: Any = (),
               accelerations: Any = ()) -> Any:
    duration = T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0)
    point = T["trajectory_msgs/msg/JointTrajectoryPoint"](
        positions=np.array(positions, float), velocities=np.array(velocities, float),
        accelerations=np.array(accelerations, float), effort=np.array([], float), time_from_start=duration)
    return T["trajectory_msgs/msg/JointTrajectory"](header=header(ns), joint_names=list(names), points=[point] * points)


def pose(ns: int, xyphi: Sequence[float]) -> Any:
    x, y, phi = (float(v) for v in xyphi)
    return T["geometry_msgs/msg/PoseStamped"](header=header(ns), pose=T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(phi / 2), w=math.cos(phi / 2))))


def diagnostics(ns: int, name: str, values: dict[str, str]) -> Any:
    kvs = [T["diagnostic_msgs/msg/KeyValue"](key=k, value=v) for k, v in values.items()]
    status = T["diagnostic_msgs/msg/DiagnosticStatus"](level=0, name=name, message="", hardware_id="x",
                                                     values=kvs)
    return T["diagnostic_msgs/msg/DiagnosticArray"](header=header(ns), status=[status])


@dataclass
class RunRecording:
    """The messages of a run, sample by sample as the nodes publish them; tests add, drop or change some,
    then `write` the file. Stamps s_k = s0 + k * period_ns; log (receive) times on a wall clock."""

    run: RunData
    s0: int = 0
    period_ns: int = 1_000_000
    wall0: int = 1_750_000_000_000_000_000
    messages: list[tuple[int, str, Any]] = field(default_factory=list)

    def __post_init__(self) -> None:
        r = self.run
        for k in range(len(r)):
            s = self.stamp(k)
            for topic, msg in (
                ("/joint_setpoint", trajectory(s, positions=r.q_des[k], velocities=r.qd_des[k],
                                               accelerations=np.zeros(3))),
                ("/joint_states", joint_state(s, position=r.q[k], velocity=r.qd[k], effort=r.effort[k])),
                ("/joint_accelerations", trajectory(s, accelerations=r.acceleration[k])),
                ("/platform_pose", pose(s, r.pose[k])),
                ("/desired_pose", pose(s, r.pose_des[k])),
                ("/disturbance", joint_state(s, effort=r.disturbance[k])),
                ("/joint_commands", joint_state(s, effort=r.tau_cmd[k])),
                ("/afc_estimate", joint_state(s, effort=r.q_star[k])),
                ("/joint_states_true", joint_state(s, position=r.q_true[k], velocity=r.qd_true[k],
                                                   effort=r.tau_applied[k])),
            ):
                self.add(k, topic, msg)

    def stamp(self, k: int) -> int:
        return self.s0 + k * self.period_ns

    def add(self, k: int, topic: str, msg: Any) -> None:
        """`msg` received on `topic` during sample k (after what is there already)."""
        self.messages.append((self.wall0 + k * self.period_ns + len(self.messages), topic, msg))

    def drop(self, topic: str, k: int) -> None:
        stamp = self.stamp(k)
        self.messages = [m for m in self.messages if not (m[1] == topic and _stamp(m[2]) == stamp)]

    def write(self, path: Path, custom_data: dict[str, str] | None = None, skip: set[str] = frozenset()) -> Path:
        """The recording: every run topic declared (those in `skip` left out) and the messages in log order."""
        with Rosbag2McapWriter(path, custom_data=custom_data) as w:
            for topic in sorted(({t for _, t, _ in self.messages} | set(TYPES) - {"/diagnostics"}) - skip):
                w.add_topic(topic, TYPES[topic])
            for log_ns, topic, msg in sorted(self.messages, key=lambda m: m[0]):
                w.write(topic, bytes(TS.serialize_cdr(msg, TYPES[topic])), log_ns, log_ns)
        return path


def _stamp(msg: Any) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


@pytest.fixture
def run_recording() -> type[RunRecording]:
    """The RunRecording class (test modules cannot import conftest under --import-mode=importlib)."""
    return RunRecording


@pytest.fixture
def msgs() -> SimpleNamespace:
    """Message builders: joint_state, trajectory, pose, diagnostics."""
    return SimpleNamespace(joint_state=joint_state, trajectory=trajectory, pose=pose, diagnostics=diagnostics)


@pytest.fixture(scope="session")
def offline_runs() -> dict[str, RunData]:
    """Short offline runs of the pair triangle-harmonic pid / pid_afc (300 samples), computed once."""
    from rrr3_bringup.matrix import scenario
    from rrr3_bringup.offline import load_scenario, run_offline

    return {c: run_offline(load_scenario(scenario("triangle", "harmonic", c)), n_samples=300)
            for c in ("pid", "pid_afc")}
