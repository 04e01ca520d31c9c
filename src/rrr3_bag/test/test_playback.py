"""The player in real processes: a recording played back and recorded again is the same."""

from __future__ import annotations

import dataclasses
import signal
from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore
from rrr3_bag.mcap_bag import OfferedQos, Rosbag2McapWriter, open_recording
from rrr3_ros.launch import NodeProcess, find_executable, isolated_env
from rrr3_ros.node_main import READY_TEXT
from scipy.stats import theilslopes

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
SPACING_NS = 40_000_000  # 25 Hz per topic in the original: 0.96 s, played in 0.48 s
START_NS = 1_700_000_000_000_000_000
N = 25
RATE = 2.0


def _msg(type_name: str, k: int) -> object:
    stamp = T["builtin_interfaces/msg/Time"](sec=k, nanosec=k * 1000)
    header = T["std_msgs/msg/Header"](stamp=stamp, frame_id=f"f{k}")
    if type_name == "sensor_msgs/msg/JointState":
        return T[type_name](header=header, name=["j1", "j2", "j3"],
                            position=np.array([k, -k, 0.5]), velocity=np.zeros(3),
                            effort=np.array([k * 0.1, 0.0, 1.0]))
    if type_name == "std_msgs/msg/Float64MultiArray":
        return T[type_name](layout=T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0),
                            data=np.array([k, 2.0 * k, 3.0 * k]))
    if type_name == "geometry_msgs/msg/PoseStamped":
        pose = T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=k / 100.0, y=0.4, z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
        return T[type_name](header=header, pose=pose)
    return T[type_name](clock=stamp)


TOPICS = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/effort_controller/commands": "std_msgs/msg/Float64MultiArray",
    "/platform_pose": "geometry_msgs/msg/PoseStamped",
    "/clock": "rosgraph_msgs/msg/Clock",
}


def original(path: Path) -> Path:
    """N messages per topic, topic i offset by i ms, SPACING_NS apart."""
    with Rosbag2McapWriter(path) as w:
        for name, type_name in TOPICS.items():
            w.add_topic(name, type_name, [OfferedQos(history="unknown", depth=0)])
        for k in range(N):
            for i, (name, type_name) in enumerate(TOPICS.items()):
                t = START_NS + k * SPACING_NS + i * 1_000_000
                w.write(name, bytes(TS.serialize_cdr(_msg(type_name, k), type_name)), t, t)
    return path


def plain(value: object) -> object:
    """Decoded message as nested dicts and lists, for comparing values."""
    if dataclasses.is_dataclass(value):
        return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, list | tuple | np.ndarray):
        return [plain(v) for v in value]
    return value


@pytest.fixture(scope="module")
def env() -> dict[str, str]:
    return isolated_env()


def _node(exe: str, tmp_path: Path, env: dict[str, str], tag: str, **params) -> NodeProcess:
    return NodeProcess(find_executable("rrr3_bag", exe, env), tmp_path / f"{tag}.log",
                       parameters=params, env=env)


def play_and_record(tmp_path: Path, env: dict[str, str], record_topics: list[str],
                    **player_params) -> Path:
    again = tmp_path / "again.mcap"
    with _node("recorder_node", tmp_path, env, "recorder", output=str(again),
               topics=record_topics, discovery_period_s=0.2) as rec:
        rec.wait_for_log(READY_TEXT)
        with _node("playback_node", tmp_path, env, "player", wait_for_subscribers=1,
                   **player_params) as player:
            assert player.wait(timeout=30.0) == 0, player.log_tail()
        rec.send_signal(signal.SIGINT)
        assert rec.wait(timeout=5.0) == 0, rec.log_tail()
    return again


def test_played_back_recording_is_recorded_again_identically_at_rate(tmp_path, env):
    src = original(tmp_path / "original.mcap")
    again = play_and_record(tmp_path, env, list(TOPICS), input=str(src), rate=RATE)
    with open_recording(src) as a, open_recording(again) as b:
        assert b.topics() == a.topics() == TOPICS
        assert b.counts() == a.counts() == dict.fromkeys(TOPICS, N)
        old_t, new_t = [], []
        for topic in TOPICS:
            old, new = list(a.messages(topic)), list(b.messages(topic))
            assert [plain(m) for _, _, m in new] == [plain(m) for _, _, m in old]
            old_t += [t for t, _, _ in old]
            new_t += [t for t, _, _ in new]
    # Receive time against recorded time is a line of slope 1/RATE. The fit is Theil-Sen and
    # the residual a median: the player starved for 50-100 ms by the other loads of this shared
    # 2-core machine then sends the overdue messages at once, which shifts a few of them.
    x, y = np.array(old_t) - START_NS, np.array(new_t) - START_NS
    slope, offset, _, _ = theilslopes(y, x)
    assert abs(slope * RATE - 1.0) < 0.05, slope
    assert np.median(np.abs(y - (slope * x + offset))) < 5e6


def test_publish_clock_gives_the_recorded_log_times(tmp_path, env):
    src = original(tmp_path / "original.mcap")
    again = play_and_record(tmp_path, env, ["/joint_states", "/clock"], input=str(src),
                            rate=4.0, topics=["joint_states"], publish_clock=True)
    with open_recording(src) as a, open_recording(again) as b:
        played = [t for t, _, _ in a.messages("/joint_states")]
        clocks = [m.clock.sec * 10**9 + m.clock.nanosec for _, _, m in b.messages("/clock")]
        assert clocks == played
        assert b.count("/joint_states") == N


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({}, "parameter 'input' is required"),
        ({"input": "SRC", "rate": 0.0}, "'player.rate' = 0.0 is below its minimum"),
        ({"input": "SRC", "rtae": 2.0}, "unknown parameter 'player.rtae'"),
        ({"input": "SRC", "topics": ["/nope"]}, "topic '/nope' is not in"),
        ({"input": "SRC", "publish_clock": True}, "the recording has /clock"),
        ({"input": "CUT"}, "truncated"),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, env, params, message):
    src = original(tmp_path / "original.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(src.read_bytes()[:3000])
    params = {k: {"SRC": str(src), "CUT": str(cut)}.get(v, v) if isinstance(v, str) else v
              for k, v in params.items()}
    with _node("playback_node", tmp_path, env, "bad", **params) as player:
        assert player.wait(timeout=10.0) == 2
    lines = [ln for ln in player.log_text().splitlines() if ln.strip()]
    assert len(lines) == 1 and message in lines[0], player.log_text()
