"""ros_schema: rosbag2's ros2msg definitions and RIHS01 hashes from the installed interfaces."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from mcap_ros2._dynamic import generate_dynamic
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rrr3_bag.ros_schema import (
    DELIMITER,
    InterfaceNotFoundError,
    SchemaError,
    msg_dependencies,
    ros2msg_schema,
    split_type_name,
    type_hash,
)

from rrr3_bag import ros_schema

TYPES = (
    "sensor_msgs/msg/JointState",
    "std_msgs/msg/Float64MultiArray",
    "geometry_msgs/msg/PoseStamped",
    "rosgraph_msgs/msg/Clock",
)
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def _fake_prefix(root: Path, files: dict[str, str]) -> Path:
    """An ament prefix holding ``{"pkg/Type": msg text}`` as share/pkg/msg/Type.msg."""
    for name, text in files.items():
        package, type_name = name.split("/")
        index = root / "share/ament_index/resource_index/packages" / package
        index.parent.mkdir(parents=True, exist_ok=True)
        index.write_text("")
        msg = root / "share" / package / "msg" / f"{type_name}.msg"
        msg.parent.mkdir(parents=True, exist_ok=True)
        msg.write_text(text)
    return root


def _sections(schema: str) -> list[tuple[str | None, str]]:
    """(MSG name or None for the root, text) of each part of a ros2msg definition."""
    parts = schema.split("\n" + DELIMITER)
    out: list[tuple[str | None, str]] = [(None, parts[0])]
    for part in parts[1:]:
        head, _, text = part.partition("\n")
        assert head.startswith("MSG: "), part[:40]
        out.append((head[len("MSG: "):], text))
    return out


def test_matches_rosbag2s_own_expected_output(tmp_path):
    # rosbag2_cpp test_local_message_definition_source.cpp, can_find_msg_deps (Jazzy), with the
    # two rosbag2_test_msgdefs files it reads.
    prefix = _fake_prefix(tmp_path, {
        "rosbag2_test_msgdefs/ComplexMsg": "rosbag2_test_msgdefs/BasicMsg b\n",
        "rosbag2_test_msgdefs/BasicMsg": "float32 c\n",
    })
    assert ros2msg_schema("rosbag2_test_msgdefs/ComplexMsg", [prefix]) == (
        "rosbag2_test_msgdefs/BasicMsg b\n"
        "\n"
        "================================================================================\n"
        "MSG: rosbag2_test_msgdefs/BasicMsg\n"
        "float32 c\n"
    )


def test_dependencies_are_depth_first_sorted_and_written_once(tmp_path):
    prefix = _fake_prefix(tmp_path, {
        "p/Top": "# p/Ignored in a comment\nuint8 KIND=1\nZed z\np/Mid[3] mids\nq/Leaf[<=2] l\n",
        "p/Mid": "q/Leaf leaf\nstring<=8 name\n",
        "p/Zed": "q/Leaf again\nint32[] values\n",
        "q/Leaf": "float64 x 0.5\n",
    })
    schema = ros2msg_schema("p/msg/Top", [prefix])
    assert [name for name, _ in _sections(schema)] == [None, "p/Mid", "q/Leaf", "p/Zed"]
    assert _sections(schema)[0][1] == "# p/Ignored in a comment\nuint8 KIND=1\nZed z\np/Mid[3] mids\nq/Leaf[<=2] l\n"
    assert schema.count("MSG: q/Leaf") == 1


def test_msg_dependencies_follow_rosbag2s_field_regex():
    text = "std_msgs/Header header\n  Point   p\n# Pose not this\nfloat64[9] cov\nwstring w\n"
    assert msg_dependencies(text, "geometry_msgs") == [
        "geometry_msgs/Point", "geometry_msgs/wstring", "std_msgs/Header",
    ]  # rosbag2's primitive list lacks wstring; reproduced, not fixed


def test_joint_state_is_its_msg_then_header_then_time():
    share = ros_schema.package_share("sensor_msgs", ros_schema.ament_prefixes()).parent
    files = {
        None: share / "sensor_msgs/msg/JointState.msg",
        "std_msgs/Header": share / "std_msgs/msg/Header.msg",
        "builtin_interfaces/Time": share / "builtin_interfaces/msg/Time.msg",
    }
    sections = _sections(ros2msg_schema("sensor_msgs/msg/JointState"))
    assert [name for name, _ in sections] == list(files)
    for name, text in sections:
        assert text == files[name].read_text()


def test_pose_stamped_resolves_package_relative_names():
    names = [n for n, _ in _sections(ros2msg_schema("geometry_msgs/msg/PoseStamped"))]
    assert names == [
        None, "geometry_msgs/Pose", "geometry_msgs/Point", "geometry_msgs/Quaternion",
        "std_msgs/Header", "builtin_interfaces/Time",
    ]


def _cdr(type_name: str) -> tuple[bytes, dict]:
    """A populated message of ``type_name`` as CDR (rosbags' serializer) and its field values."""
    t = TYPESTORE.types
    stamp = t["builtin_interfaces/msg/Time"](sec=12, nanosec=345)
    header = t["std_msgs/msg/Header"](stamp=stamp, frame_id="base")
    if type_name == "sensor_msgs/msg/JointState":
        values = {"name": ["j1", "j2", "j3"], "position": [0.1, -0.2, 0.3]}
        msg = t[type_name](header=header, name=values["name"], position=np.array(values["position"]),
                           velocity=np.zeros(3), effort=np.array([1.0, 2.0, 3.0]))
    elif type_name == "std_msgs/msg/Float64MultiArray":
        values = {"data": [4.0, 5.5, -6.0]}
        layout = t["std_msgs/msg/MultiArrayLayout"](
            dim=[t["std_msgs/msg/MultiArrayDimension"](label="joint", size=3, stride=3)],
            data_offset=0)
        msg = t[type_name](layout=layout, data=np.array(values["data"]))
    elif type_name == "geometry_msgs/msg/PoseStamped":
        values = {"x": 0.45}
        pose = t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=0.45, y=0.3, z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
        msg = t[type_name](header=header, pose=pose)
    else:
        values = {"sec": 12}
        msg = t[type_name](clock=stamp)
    return bytes(TYPESTORE.serialize_cdr(msg, type_name)), values


@pytest.mark.parametrize("type_name", TYPES)
def test_mcap_ros2_decodes_with_the_schema(type_name):
    data, values = _cdr(type_name)
    decode = generate_dynamic(type_name, ros2msg_schema(type_name))[type_name]
    msg = decode(data)
    if type_name == "sensor_msgs/msg/JointState":
        assert msg.name == values["name"] and list(msg.position) == values["position"]
        assert msg.header.frame_id == "base" and msg.header.stamp.nanosec == 345
    elif type_name == "std_msgs/msg/Float64MultiArray":
        assert list(msg.data) == values["data"] and msg.layout.dim[0].label == "joint"
    elif type_name == "geometry_msgs/msg/PoseStamped":
        assert msg.pose.position.x == values["x"] and msg.pose.orientation.w == 1.0
    else:
        assert msg.clock.sec == values["sec"]


@pytest.mark.parametrize("type_name", TYPES)
def test_rosbags_parses_every_section(type_name):
    parsed = get_types_from_msg(ros2msg_schema(type_name), type_name)
    names = {type_name} | {
        ros_schema.full_type_name(n) for n, _ in _sections(ros2msg_schema(type_name)) if n
    }
    assert set(parsed) == names


def test_type_hash_is_rosidls_rihs01_and_differs_per_type():
    hashes = {t: type_hash(t) for t in TYPES}
    for value in hashes.values():
        assert re.fullmatch(r"RIHS01_[0-9a-f]{64}", value)
    assert len(set(hashes.values())) == len(TYPES)
    assert type_hash("sensor_msgs/JointState") == hashes["sensor_msgs/msg/JointState"]


@pytest.mark.parametrize("bad", ["JointState", "sensor_msgs/srv/Foo", "a/b/c/d", "", "pkg/"])
def test_malformed_type_names_are_refused(bad):
    with pytest.raises(SchemaError, match="not of the form"):
        split_type_name(bad)


def test_missing_package_or_type_names_what_is_missing(tmp_path):
    with pytest.raises(InterfaceNotFoundError, match="package 'no_such_msgs' not found"):
        ros2msg_schema("no_such_msgs/msg/Thing")
    with pytest.raises(InterfaceNotFoundError, match=r"no \.msg file for 'std_msgs/msg/Nope'"):
        ros2msg_schema("std_msgs/msg/Nope")
    prefix = _fake_prefix(tmp_path, {"p/Top": "p/Gone g\n"})
    with pytest.raises(InterfaceNotFoundError, match="'p/Gone'"):
        ros2msg_schema("p/Top", [prefix])
    with pytest.raises(InterfaceNotFoundError, match=r"no \.json file"):
        type_hash("p/Top", [prefix])
    assert issubclass(InterfaceNotFoundError, ValueError)


def test_a_runaway_chain_of_definitions_is_refused(tmp_path):
    chain = {f"p/T{i}": f"p/T{i + 1} next\n" for i in range(ros_schema.MAX_DEPTH + 1)}
    chain[f"p/T{ros_schema.MAX_DEPTH + 1}"] = "int8 end\n"
    prefix = _fake_prefix(tmp_path, chain)
    with pytest.raises(SchemaError, match="nests deeper than"):
        ros2msg_schema("p/T0", [prefix])
