"""Conversions between rrr3's numpy arrays and common_interfaces messages (the topic contract)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

WORLD_FRAME = "world"


def to_stamp(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def from_stamp(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def vector(values: Sequence[float], n: int, what: str) -> np.ndarray:
    """A finite float vector of length n from a message field, else ValueError naming the field."""
    a = np.asarray(values, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{what} has {a.size} values, expected {n}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} contains NaN or infinite values")
    return a


def joint_state(ns: int, names: Sequence[str], position: np.ndarray | None = None,
                velocity: np.ndarray | None = None, effort: np.ndarray | None = None) -> JointState:
    msg = JointState()
    msg.header.stamp = to_stamp(ns)
    msg.name = list(names)
    msg.position = [] if position is None else [float(v) for v in position]
    msg.velocity = [] if velocity is None else [float(v) for v in velocity]
    msg.effort = [] if effort is None else [float(v) for v in effort]
    return msg


def joint_point(ns: int, names: Sequence[str], positions: np.ndarray | None = None,
                velocities: np.ndarray | None = None, accelerations: np.ndarray | None = None) -> JointTrajectory:
    """A one-point JointTrajectory stamped at `ns`: setpoints, and the accelerometer reading."""
    msg = JointTrajectory()
    msg.header.stamp = to_stamp(ns)
    msg.joint_names = list(names)
    pt = JointTrajectoryPoint()
    if positions is not None:
        pt.positions = [float(v) for v in positions]
    if velocities is not None:
        pt.velocities = [float(v) for v in velocities]
    if accelerations is not None:
        pt.accelerations = [float(v) for v in accelerations]
    msg.points = [pt]
    return msg


def pose_stamped(ns: int, pose: np.ndarray, frame: str = WORLD_FRAME) -> PoseStamped:
    """Platform pose (x, y, phi) as a PoseStamped (rotation phi about z)."""
    msg = PoseStamped()
    msg.header.stamp = to_stamp(ns)
    msg.header.frame_id = frame
    msg.pose.position.x = float(pose[0])
    msg.pose.position.y = float(pose[1])
    msg.pose.orientation.z = math.sin(0.5 * float(pose[2]))
    msg.pose.orientation.w = math.cos(0.5 * float(pose[2]))
    return msg


def planar_pose(msg: PoseStamped) -> np.ndarray:
    o = msg.pose.orientation
    return np.array([msg.pose.position.x, msg.pose.position.y, 2.0 * math.atan2(o.z, o.w)])
