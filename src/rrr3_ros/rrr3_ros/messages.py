"""Conversions between rrr3's numpy arrays and common_interfaces messages (the topic contract)."""

from __future__ import annotations

import functools
import math
import struct
from collections.abc import Callable, Sequence
from operator import itemgetter
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, PoseStamped
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

WORLD_FRAME = "world"
Values = tuple[tuple[float, ...], ...]  # one message's float arrays, in the template's joint order
MAX_INPUT_BYTES = 65536  # an input message larger than this is refused before it is decoded (a few k joints)


def to_stamp(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def from_stamp(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class JointOrder:
    """The node's joint order; maps an incoming message's joint names and values onto it.

    The boundary check of every joint-indexed message: names (a permutation of the node's joints),
    array sizes and finiteness are checked here once, before any other work, so a wrong or oversized
    message costs no more than its length comparison. Values come back as a tuple of floats in the
    node's order (hashable and cheap to compare for duplicates).
    """

    def __init__(self, names: Sequence[str]) -> None:
        self.names = list(names)
        self.n = len(self.names)
        self._orders: dict[tuple[str, ...], tuple[int, ...]] = {}

    def order(self, names: Sequence[str]) -> tuple[int, ...] | None:
        """None when `names` is the node's order, else the index of each node joint in `names`."""
        if names == self.names:
            return None
        key = tuple(names)
        found = self._orders.get(key)
        if found is None:
            if len(key) != self.n or sorted(key) != sorted(self.names):
                raise ValueError(f"joint names {list(key)[:8]}{'...' if len(key) > 8 else ''} are not {self.names}")
            found = tuple(key.index(n) for n in self.names)
            if len(self._orders) < 64:  # a flood of permutations must not grow this without bound
                self._orders[key] = found
        return found

    def values(self, values: Sequence[float], order: tuple[int, ...] | None, what: str) -> tuple[float, ...]:
        """`values` (a message's float64[] field) in the node's order; ValueError naming `what`."""
        if len(values) != self.n:
            raise ValueError(f"{what} has {len(values)} values for {self.n} joints")
        out = tuple(values) if order is None else tuple(values[i] for i in order)
        if not math.isfinite(sum(out)):  # NaN, inf, or values so large that their sum overflows
            raise ValueError(f"{what} is not finite: {list(out)}")
        return out


def _floats(values: Sequence[float] | np.ndarray) -> list[float]:
    """Python floats for a float64[] field; ndarray.tolist() is one C call, the same doubles as float(v)."""
    return np.asarray(values, dtype=float).tolist()


def _set_floats(msg: Any, **fields: np.ndarray | None) -> None:
    """Set each float64[] field given (None: left empty)."""
    for name, values in fields.items():
        if values is not None:
            setattr(msg, name, _floats(values))


def stamp_ns(msg: JointState | JointTrajectory | PoseStamped) -> int:
    """A message's header stamp in integer nanoseconds."""
    stamp = msg.header.stamp
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _stamp(msg: JointState | JointTrajectory | PoseStamped, ns: int) -> None:
    """Fill the header stamp in place: cheaper than building and assigning a new Time (hot path)."""
    stamp = msg.header.stamp
    stamp.sec, stamp.nanosec = divmod(ns, 1_000_000_000)


def joint_state(ns: int, names: Sequence[str], position: np.ndarray | None = None,
                velocity: np.ndarray | None = None, effort: np.ndarray | None = None) -> JointState:
    msg = JointState()
    _stamp(msg, ns)
    msg.name = list(names)
    _set_floats(msg, position=position, velocity=velocity, effort=effort)
    return msg


def joint_point(ns: int, names: Sequence[str], positions: np.ndarray | None = None,
                velocities: np.ndarray | None = None, accelerations: np.ndarray | None = None) -> JointTrajectory:
    """A one-point JointTrajectory stamped at `ns`: setpoints, and the accelerometer reading."""
    msg = JointTrajectory()
    _stamp(msg, ns)
    msg.joint_names = list(names)
    pt = JointTrajectoryPoint()
    _set_floats(pt, positions=positions, velocities=velocities, accelerations=accelerations)
    msg.points = [pt]
    return msg


@functools.cache
def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _header(frame: str = "") -> Any:
    t = _typestore().types
    return t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=_SENTINEL_SEC, nanosec=_SENTINEL_NSEC),
                                    frame_id=frame)


class _WireTemplate:
    """A message serialised once to CDR, then updated in its bytes: a sample costs a few stores and a raw
    publish (`Publisher.publish(bytes)`) instead of rclpy's Python-to-C conversion of the message (1.5-2x
    cheaper, bench/bench_messages.py). The stamp and the float64 slots are found once by serialising
    sentinel values. rosbags' serialiser makes the template: its CDR is exact (zero padding, no spare
    bytes), the same bytes a publisher of the message puts on the wire (tested)."""

    def __init__(self, msg: Any, typename: str, slots: Sequence[Sequence[float]], stamps: int = 1) -> None:
        self.buf = bytearray(_typestore().serialize_cdr(msg, typename))
        if self.buf[1] != 1:  # encapsulation CDR_LE: the offsets below are little-endian
            raise RuntimeError("prebuilt messages need little-endian CDR")
        self.stamps_at = _find(self.buf, struct.pack("<iI", _SENTINEL_SEC, _SENTINEL_NSEC), stamps)
        self.stamp_at = self.stamps_at[0]
        self.slots_at = [_find(self.buf, np.asarray(s, dtype="<f8").tobytes())[0] for s in slots]
        self.views = [np.frombuffer(self.buf, dtype="<f8", count=len(s), offset=at)
                      for s, at in zip(slots, self.slots_at, strict=True)]

    def fill(self, ns: int, *values: np.ndarray | Sequence[float]) -> bytes:
        """The message stamped `ns` with one value array per slot, as CDR bytes for Publisher.publish."""
        sec_nanosec = divmod(ns, 1_000_000_000)
        for at in self.stamps_at:
            struct.pack_into("<iI", self.buf, at, *sec_nanosec)
        for view, v in zip(self.views, values, strict=True):
            view[:] = v
        return bytes(self.buf)


_SENTINEL_SEC, _SENTINEL_NSEC = 0x5EC0_0DED, 987_654_321


class WireReader:
    """Reads, straight from its CDR bytes, a message in exactly the layout a peer's template sends.

    The inverse of a `_WireTemplate`: the bytes must equal the template's everywhere but the stamp and the
    float64 slots (same size, joint names, frame, array lengths and padding), and every value must be
    finite. Such bytes decode to that message whatever the decoder, so `read` gives what decoding and
    `JointOrder.values` would (the values in the template's joint order, as Python floats) at the cost
    of one struct call. Anything else (another order or frame, NaN, a foreign serialiser's padding) gives
    None: the caller decodes the message and checks it the slow way, which names what is wrong.
    """

    def __init__(self, template: _WireTemplate) -> None:
        if len(template.stamps_at) != 1:
            raise ValueError("a WireReader reads messages with one stamp")
        buf = bytes(template.buf)
        slots = zip(template.slots_at, template.views, strict=True)
        variable = sorted([(template.stamp_at, "iI", 2)] + [(at, f"{len(v)}d", len(v)) for at, v in slots])
        fmt, fixed, spans, at, field = "<", [], [], 0, 0
        for offset, code, count in variable:
            if offset > at:  # the bytes between two variable fields: compared whole
                fmt, fixed, field = fmt + f"{offset - at}s", [*fixed, field], field + 1
            spans.append(slice(field, field + count))
            fmt, field, at = fmt + code, field + count, offset + 4 * count * (1 if code == "iI" else 2)
        if at < len(buf):
            fmt, fixed = fmt + f"{len(buf) - at}s", [*fixed, field]
        self._struct = struct.Struct(fmt)
        self._fixed = itemgetter(*fixed)
        self._expected = self._fixed(self._struct.unpack(buf))
        self._stamp, *self._slots = spans

    def read(self, data: bytes) -> tuple[int, Values] | None:
        """(stamp ns, one tuple of floats per slot) when `data` is the template's layout with finite values."""
        if len(data) != self._struct.size:
            return None
        parts = self._struct.unpack(data)
        if self._fixed(parts) != self._expected:
            return None
        values = tuple(parts[s] for s in self._slots)
        if not math.isfinite(sum(map(sum, values))):  # NaN, inf, or a sum that overflows: the slow path says which
            return None
        sec, nanosec = parts[self._stamp]
        return sec * 1_000_000_000 + nanosec, values

    def read_or_decode(self, data: bytes, msg_type: type, topic: str,
                       parse: Callable[[Any], Values]) -> tuple[int, Values]:
        """A loop input's (stamp ns, values): `read` when `data` is the template's layout, else the slow path,
        the message decoded and `parse`d (ValueError naming `topic` and what is wrong)."""
        known = self.read(data)
        if known is not None:
            return known
        msg = decode(data, msg_type, topic)
        return stamp_ns(msg), parse(msg)


def decode(data: bytes, msg_type: type, topic: str) -> Any:
    """A message of `msg_type` from its CDR bytes; ValueError naming `topic` when it is too large to be one
    of the loop's (refused before any decoding work) or is not a valid `msg_type` at all."""
    if len(data) > MAX_INPUT_BYTES:
        raise ValueError(f"{topic} message of {len(data)} bytes (limit {MAX_INPUT_BYTES})")
    try:
        return deserialize_message(data, msg_type)
    except Exception as exc:  # the middleware's decoder raises its own error types
        raise ValueError(f"{topic} message does not decode as {msg_type.__name__}: {exc}") from None


def _sentinels(n: int, field: int) -> np.ndarray:
    """n doubles no real sample carries, distinct per field (their bytes are searched for once)."""
    return -1.0e300 * (1.0 + 0.001 * (8 * field + np.arange(n)))


def _find(buf: bytearray, pattern: bytes, count: int = 1) -> list[int]:
    """The offsets of `pattern` in `buf`, which must hold it exactly `count` times."""
    found = [buf.find(pattern)]
    while found[-1] >= 0:
        found.append(buf.find(pattern, found[-1] + 1))
    if len(found) - 1 != count:
        raise RuntimeError("prebuilt message: a sentinel is not where exactly the fields it marks are")
    return found[:-1]


def _slots(names: Sequence[str], fields: Sequence[str], every: Sequence[str]) -> tuple[dict[str, np.ndarray], list]:
    """Each field of `every`: sentinels if in `fields` (in that order), else empty."""
    slots = [_sentinels(len(names), i) for i in range(len(fields))]
    values = {f: np.zeros(0) for f in every} | dict(zip(fields, slots, strict=True))
    return values, slots


class JointStateOut(_WireTemplate):
    """A JointState for fixed joints and fields; `fill(ns, *arrays)` gives its CDR bytes with new values."""

    def __init__(self, names: Sequence[str], fields: Sequence[str] = ("position", "velocity", "effort")) -> None:
        values, slots = _slots(names, fields, ("position", "velocity", "effort"))
        msg = _typestore().types["sensor_msgs/msg/JointState"](header=_header(), name=list(names), **values)
        super().__init__(msg, "sensor_msgs/msg/JointState", slots)


class JointPointOut(_WireTemplate):
    """A one-point JointTrajectory (setpoints, accelerometer); `fill(ns, *arrays)` gives its CDR bytes."""

    def __init__(self, names: Sequence[str], fields: Sequence[str]) -> None:
        t = _typestore().types
        values, slots = _slots(names, fields, ("positions", "velocities", "accelerations", "effort"))
        point = t["trajectory_msgs/msg/JointTrajectoryPoint"](
            **values, time_from_start=t["builtin_interfaces/msg/Duration"](sec=0, nanosec=0))
        msg = t["trajectory_msgs/msg/JointTrajectory"](header=_header(), joint_names=list(names), points=[point])
        super().__init__(msg, "trajectory_msgs/msg/JointTrajectory", slots)


class PoseOut(_WireTemplate):
    """A PoseStamped in `frame`; `fill(ns, pose)` writes a planar pose (x, y, rotation phi about z)."""

    def __init__(self, frame: str = WORLD_FRAME) -> None:
        t = _typestore().types
        (x, y), (z, w) = _sentinels(2, 0), _sentinels(2, 1)
        pose = t["geometry_msgs/msg/Pose"](position=t["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                                           orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=z, w=w))
        msg = t["geometry_msgs/msg/PoseStamped"](header=_header(frame), pose=pose)
        super().__init__(msg, "geometry_msgs/msg/PoseStamped", [[x, y], [z, w]])

    def fill(self, ns: int, *values: np.ndarray | Sequence[float]) -> bytes:
        (pose,) = values
        x, y, phi = (float(v) for v in pose)
        return super().fill(ns, (x, y), (math.sin(0.5 * phi), math.cos(0.5 * phi)))


class MarkersOut(_WireTemplate):
    """`mechanism_markers`' MarkerArray; `fill(ns, base, elbows, platform_joints)` gives its CDR bytes (a
    viewer's message, built at 30 Hz: as Python objects it cost half a realtime period)."""

    def __init__(self, frame: str = WORLD_FRAME) -> None:
        slots = [_sentinels(2, i) for i in range(len(_LEGS) + len(_PLATE))]
        msg = mechanism_markers(_SENTINEL_SEC * 1_000_000_000 + _SENTINEL_NSEC, *np.zeros((3, 3, 2)), frame)
        for marker, part in zip(msg.markers, (slots[:len(_LEGS)], slots[len(_LEGS):]), strict=True):
            marker.points = [Point(x=x, y=y) for x, y in part]
        typename = "visualization_msgs/msg/MarkerArray"
        store = _typestore()  # rclpy's own bytes carry stray padding: through rosbags for exact CDR
        super().__init__(store.deserialize_cdr(serialize_message(msg), typename), typename, slots, stamps=2)

    def fill(self, ns: int, *values: np.ndarray | Sequence[float]) -> bytes:
        points = np.stack(values)  # (base, elbows, platform joints) x leg x (x, y)
        return super().fill(ns, *(points[part, leg] for part, leg in (*_LEGS, *_PLATE)))


_LEGS = [(part, leg) for leg in range(3) for part in (0, 1, 1, 2)]  # O_i A_i, A_i B_i for each leg i
_PLATE = [(2, 0), (2, 1), (2, 2), (2, 0)]  # B1 B2 B3 B1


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
