"""messages.py: values and stamps survive construction and the wire bit for bit; bad fields are named."""

from __future__ import annotations

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import deserialize_message, serialize_message
from rrr3_ros.launch import isolated_env
from rrr3_ros.messages import (
    MAX_INPUT_BYTES,
    JointOrder,
    JointPointOut,
    JointStateOut,
    MarkersOut,
    PoseOut,
    WireReader,
    decode,
    from_stamp,
    joint_point,
    joint_state,
    mechanism_markers,
    planar_pose,
    pose_stamped,
    stamp_ns,
    to_stamp,
)
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

NAMES = ("joint1", "joint2", "joint3")
RNG = np.random.default_rng(7)
STAMPS = (0, 1, 999_999_999, 1_000_000_000, 7_500_000_001, 2**40 + 12345)


def _vec() -> np.ndarray:
    # Values with full 53-bit mantissas and mixed exponents: any rounding on the way shows.
    return RNG.standard_normal(3) * 10.0 ** RNG.integers(-8, 8, 3)


def _wire(msg: object) -> object:
    return deserialize_message(serialize_message(msg), type(msg))


@pytest.mark.parametrize("ns", STAMPS)
def test_stamp_round_trip_matches_to_stamp(ns: int) -> None:
    msg = joint_state(ns, NAMES, effort=_vec())
    assert from_stamp(msg.header.stamp) == ns
    assert msg.header.stamp == to_stamp(ns)
    assert from_stamp(_wire(msg).header.stamp) == ns


def test_joint_state_fields_are_the_same_doubles_after_the_wire() -> None:
    q, qd, tau = _vec(), _vec(), _vec()
    msg = _wire(joint_state(123, NAMES, q, qd, tau))
    assert isinstance(msg, JointState)
    assert list(msg.name) == list(NAMES)
    for field, ref in ((msg.position, q), (msg.velocity, qd), (msg.effort, tau)):
        assert np.array_equal(np.asarray(field), ref)


def test_joint_state_leaves_unset_fields_empty() -> None:
    msg = joint_state(5, NAMES, effort=_vec())
    assert len(msg.position) == 0 and len(msg.velocity) == 0 and len(msg.effort) == 3


def test_joint_state_accepts_plain_sequences() -> None:
    msg = joint_state(5, list(NAMES), position=[1, 2, 3])
    assert list(msg.position) == [1.0, 2.0, 3.0]


def test_joint_point_has_one_point_with_exact_values() -> None:
    q, qd, qdd = _vec(), _vec(), _vec()
    msg = _wire(joint_point(42, NAMES, q, qd, qdd))
    assert isinstance(msg, JointTrajectory)
    assert list(msg.joint_names) == list(NAMES) and len(msg.points) == 1
    pt = msg.points[0]
    for field, ref in ((pt.positions, q), (pt.velocities, qd), (pt.accelerations, qdd)):
        assert np.array_equal(np.asarray(field), ref)


def test_joint_point_accelerations_only() -> None:
    qdd = _vec()
    pt = joint_point(1, NAMES, accelerations=qdd).points[0]
    assert len(pt.positions) == 0 and len(pt.velocities) == 0
    assert np.array_equal(np.asarray(pt.accelerations), qdd)


@pytest.mark.parametrize("phi", [0.0, 0.3, -2.9, np.pi - 1e-9])
def test_pose_round_trip(phi: float) -> None:
    pose = np.array([0.41, 0.27, phi])
    msg = _wire(pose_stamped(9, pose))
    assert msg.header.frame_id == "world" and from_stamp(msg.header.stamp) == 9
    assert np.allclose(planar_pose(msg), pose, rtol=0.0, atol=1e-12)


def test_joint_order_maps_any_permutation_and_names_the_bad_field() -> None:
    order = JointOrder(NAMES)
    assert order.order(list(NAMES)) is None
    perm = order.order(["joint3", "joint1", "joint2"])
    assert order.values([3.0, 1.0, 2.0], perm, "effort") == (1.0, 2.0, 3.0)
    with pytest.raises(ValueError, match=r"joint names \['joint1', 'joint1', 'joint3'\] are not"):
        order.order(["joint1", "joint1", "joint3"])
    with pytest.raises(ValueError, match="are not"):
        order.order([f"j{i}" for i in range(10**5)])  # refused on its length, listing a few names only


@pytest.mark.parametrize(("values", "match"), [
    ([1.0, 2.0], r"joint_states.effort has 2 values for 3 joints"),
    ([1.0, float("nan"), 3.0], r"joint_states.effort is not finite"),
    ([1.0, 2.0, float("inf")], r"joint_states.effort is not finite"),
    ([1e308, 1e308, 0.0], r"joint_states.effort is not finite"),
])
def test_joint_order_refuses_bad_values(values: list[float], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        JointOrder(NAMES).values(values, None, "joint_states.effort")


def _published_bytes(msgs: list[object]) -> list[bytes]:
    """What a subscriber takes off the wire for each message published normally (rclpy's conversion)."""
    context = Context()
    rclpy.init(context=context, domain_id=int(isolated_env()["ROS_DOMAIN_ID"]))
    try:
        node = rclpy.create_node("wire_probe", context=context)
        got: list[bytes] = []
        for i, msg in enumerate(msgs):
            topic = f"probe{i}"
            node.create_subscription(type(msg), topic, got.append, 10, raw=True)
            pub = node.create_publisher(type(msg), topic, 10)
            pub.publish(msg)
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(node)
            while len(got) <= i:
                executor.spin_once(timeout_sec=1.0)
            executor.remove_node(node)
        return got
    finally:
        rclpy.shutdown(context=context)


def test_prebuilt_messages_are_the_bytes_a_publisher_sends_and_update_in_place() -> None:
    a, b, c = _vec(), _vec(), _vec()
    ns = 1_700_000_000 * 1_000_000_000 + 123_456_789  # a wall-clock stamp (realtime)
    pose = np.array([0.4, 0.3, -0.7])
    legs = RNG.standard_normal((3, 3, 2))  # base joints, elbows, platform joints: (x, y) per leg
    js = JointStateOut(NAMES)
    first = js.fill(5, a, b, c)
    built = [first, js.fill(ns, c, a, b), JointStateOut(NAMES, ("effort",)).fill(7, a),
             JointPointOut(NAMES, ("accelerations",)).fill(7, a),
             JointPointOut(NAMES, ("positions", "velocities", "accelerations")).fill(9, a, b, c),
             MarkersOut().fill(ns, *legs), PoseOut().fill(8, pose)]
    wire = _published_bytes([joint_state(5, NAMES, a, b, c), joint_state(ns, NAMES, c, a, b),
                             joint_state(7, NAMES, effort=a), joint_point(7, NAMES, accelerations=a),
                             joint_point(9, NAMES, a, b, c), mechanism_markers(ns, *legs), pose_stamped(8, pose)])
    assert built == wire  # byte for byte, the padding and the length too
    msg = deserialize_message(first, JointState)  # the first bytes are untouched by the later fill
    assert list(msg.name) == list(NAMES) and stamp_ns(msg) == 5 and np.array_equal(msg.effort, c)
    assert np.allclose(planar_pose(deserialize_message(built[-1], PoseStamped)), pose, rtol=0.0, atol=1e-12)


SP = ("positions", "velocities", "accelerations")
LAYOUTS = [  # what each loop input carries: (message type, template, values read through the joint order)
    (JointState, lambda: JointStateOut(NAMES), lambda m: [(m.name, f) for f in (m.position, m.velocity, m.effort)]),
    (JointState, lambda: JointStateOut(NAMES, ("effort",)), lambda m: [(m.name, m.effort)]),
    (JointTrajectory, lambda: JointPointOut(NAMES, ("accelerations",)),
     lambda m: [(m.joint_names, m.points[0].accelerations)]),
    (JointTrajectory, lambda: JointPointOut(NAMES, SP),
     lambda m: [(m.joint_names, getattr(m.points[0], f)) for f in SP]),
]


def _slow(data: bytes, msg_type: type, fields) -> tuple[int, tuple[tuple[float, ...], ...]]:
    """What the slow path makes of `data`: decoded, then every field through the joint order."""
    msg = decode(data, msg_type, "/probe")
    order = JointOrder(NAMES)
    return stamp_ns(msg), tuple(order.values(v, order.order(list(n)), "field") for n, v in fields(msg))


@pytest.mark.parametrize(("msg_type", "template", "fields"), LAYOUTS)
def test_wire_reader_reads_what_decoding_gives_on_every_byte_flip(msg_type, template, fields) -> None:
    """A canonical message is read as decoding reads it, bit for bit; a message with any one byte changed is
    either still read exactly as decoding reads it (a stamp or value byte) or left to the slow path."""
    out, reader = template(), WireReader(template())
    good = out.fill(2**40 + 12345, *(_vec() for _ in out.views))
    assert reader.read(good) == _slow(good, msg_type, fields)
    read = left = 0
    for i in range(len(good)):
        for flip in (0x01, 0x80, 0xFF):
            data = bytearray(good)
            data[i] ^= flip
            got = reader.read(bytes(data))
            if got is None:
                left += 1
                continue
            read += 1
            assert got == _slow(bytes(data), msg_type, fields), (i, flip)
    assert read >= 3 * (8 + 8 * sum(len(v) for v in out.views)) - 30 and left > 3 * 40  # both paths taken


def test_wire_reader_leaves_every_other_layout_to_the_slow_path() -> None:
    reader = WireReader(JointStateOut(NAMES, ("effort",)))
    a = _vec()
    other = [JointStateOut(["joint3", "joint1", "joint2"], ("effort",)).fill(7, a),  # another joint order
             JointStateOut(NAMES, ("effort", "position")).fill(7, a, a),  # another field too
             JointStateOut(NAMES[:2], ("effort",)).fill(7, a[:2]),  # fewer joints
             JointStateOut(NAMES, ("effort",)).fill(7, [1.0, float("nan"), 0.0]),
             JointStateOut(NAMES, ("effort",)).fill(7, [float("inf"), 0.0, 0.0]),
             JointStateOut(NAMES, ("effort",)).fill(7, [1e308, 1e308, 0.0]),  # finite, its sum is not
             JointStateOut(NAMES, ("effort",)).fill(7, a) + b"\0\0\0\0",  # spare bytes at the end
             JointStateOut(NAMES, ("effort",)).fill(7, a)[:-1]]
    msg = joint_state(7, NAMES, effort=a)
    msg.header.frame_id = "base"
    other.append(serialize_message(msg))
    assert all(reader.read(data) is None for data in other)
    perm = decode(other[0], JointState, "/joint_commands")
    assert JointOrder(NAMES).values(perm.effort, JointOrder(NAMES).order(perm.name), "e") == tuple(a[[1, 2, 0]])
    # read_or_decode: the slow path for these, its errors naming the topic
    order = JointOrder(NAMES)

    def parse(m: JointState) -> tuple[tuple[float, ...]]:
        return (order.values(m.effort, order.order(m.name), "effort"),)

    assert reader.read_or_decode(other[0], JointState, "/joint_commands", parse) == (7, (tuple(a[[1, 2, 0]]),))
    with pytest.raises(ValueError, match="effort"):
        reader.read_or_decode(other[3], JointState, "/joint_commands", parse)
    with pytest.raises(ValueError, match="/joint_commands message does not decode"):
        reader.read_or_decode(other[-2], JointState, "/joint_commands", parse)


def test_decode_refuses_oversized_and_undecodable_bytes_naming_the_topic() -> None:
    huge = serialize_message(joint_state(7, [f"j{i}" for i in range(10**4)], effort=np.ones(10**4)))
    with pytest.raises(ValueError, match=rf"/joint_commands message of {len(huge)} bytes \(limit {MAX_INPUT_BYTES}\)"):
        decode(huge, JointState, "/joint_commands")
    with pytest.raises(ValueError, match="/joint_setpoint message does not decode as JointTrajectory"):
        decode(b"\x00\x01\x00\x00" + b"\xff" * 40, JointTrajectory, "/joint_setpoint")
