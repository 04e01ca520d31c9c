"""Conversions between rrr3's numpy arrays and common_interfaces messages (the topic contract)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, PoseStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

WORLD_FRAME = "world"


def to_stamp(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def from_stamp(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def vector(values: Sequence[float], n: int, what: str) -> np.ndarray:
    """A finite float vector of length n from a message field (a copy), else ValueError naming the field."""
    a = np.array(values, dtype=float)  # np.asarray would alias the message's array.array buffer
    if a.shape != (n,):
        raise ValueError(f"{what} has {a.size} values, expected {n}")
    if not np.isfinite(a).all():  # the method skips np.all's dispatch: 1.5 us of 3.8 per call
        raise ValueError(f"{what} contains NaN or infinite values")
    return a


def _floats(values: Sequence[float] | np.ndarray) -> list[float]:
    """Python floats for a float64[] field; ndarray.tolist() is one C call, the same doubles as float(v)."""
    return np.asarray(values, dtype=float).tolist()


def _stamp(msg: JointState | JointTrajectory | PoseStamped, ns: int) -> None:
    """Fill the header stamp in place: cheaper than building and assigning a new Time (hot path)."""
    stamp = msg.header.stamp
    stamp.sec, stamp.nanosec = divmod(ns, 1_000_000_000)


def joint_state(ns: int, names: Sequence[str], position: np.ndarray | None = None,
                velocity: np.ndarray | None = None, effort: np.ndarray | None = None) -> JointState:
    msg = JointState()
    _stamp(msg, ns)
    msg.name = list(names)
    if position is not None:
        msg.position = _floats(position)
    if velocity is not None:
        msg.velocity = _floats(velocity)
    if effort is not None:
        msg.effort = _floats(effort)
    return msg


def joint_point(ns: int, names: Sequence[str], positions: np.ndarray | None = None,
                velocities: np.ndarray | None = None, accelerations: np.ndarray | None = None) -> JointTrajectory:
    """A one-point JointTrajectory stamped at `ns`: setpoints, and the accelerometer reading."""
    msg = JointTrajectory()
    _stamp(msg, ns)
    msg.joint_names = list(names)
    pt = JointTrajectoryPoint()
    if positions is not None:
        pt.positions = _floats(positions)
    if velocities is not None:
        pt.velocities = _floats(velocities)
    if accelerations is not None:
        pt.accelerations = _floats(accelerations)
    msg.points = [pt]
    return msg


def pose_stamped(ns: int, pose: np.ndarray, frame: str = WORLD_FRAME) -> PoseStamped:
    """Platform pose (x, y, phi) as a PoseStamped (rotation phi about z)."""
    msg = PoseStamped()
    _stamp(msg, ns)
    msg.header.frame_id = frame
    msg.pose.position.x = float(pose[0])
    msg.pose.position.y = float(pose[1])
    msg.pose.orientation.z = math.sin(0.5 * float(pose[2]))
    msg.pose.orientation.w = math.cos(0.5 * float(pose[2]))
    return msg


def planar_pose(msg: PoseStamped) -> np.ndarray:
    o = msg.pose.orientation
    return np.array([msg.pose.position.x, msg.pose.position.y, 2.0 * math.atan2(o.z, o.w)])


def mechanism_markers(ns: int, base: np.ndarray, elbows: np.ndarray, platform_joints: np.ndarray,
                      frame: str = WORLD_FRAME) -> MarkerArray:
    """The mechanism as line markers for a viewer: legs O_i-A_i-B_i (id 0) and the platform B1-B2-B3 (id 1)."""
    legs = Marker(type=Marker.LINE_LIST, action=Marker.ADD, id=0, ns="rrr3")
    legs.points = [Point(x=float(p[0]), y=float(p[1]))
                   for i in range(3) for p in (base[i], elbows[i], elbows[i], platform_joints[i])]
    legs.color = ColorRGBA(r=0.2, g=0.4, b=0.9, a=1.0)
    plate = Marker(type=Marker.LINE_STRIP, action=Marker.ADD, id=1, ns="rrr3")
    plate.points = [Point(x=float(p[0]), y=float(p[1])) for p in (*platform_joints, platform_joints[0])]
    plate.color = ColorRGBA(r=0.9, g=0.3, b=0.2, a=1.0)
    for m in (legs, plate):
        m.header.stamp = to_stamp(ns)
        m.header.frame_id = frame
        m.scale.x = 0.01  # line width, m
        m.pose.orientation.w = 1.0
    return MarkerArray(markers=[legs, plate])
