"""The recorder in real processes on an isolated graph: interoperability, signals, SIGKILL."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader
from rrr3_bag.mcap_bag import (
    OfferedQos,
    RecordingError,
    check_mcap_file,
    open_recording,
)
from rrr3_bag.recover import salvage
from rrr3_bag.ros_schema import ros2msg_schema, type_hash
from rrr3_ros.launch import NodeProcess, find_executable, isolated_env
from rrr3_ros.node_main import READY_TEXT

PUBLISHER = [sys.executable, str(Path(__file__).with_name("sample_publisher.py"))]
TYPES = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/effort_controller/commands": "std_msgs/msg/Float64MultiArray",
    "/platform_pose": "geometry_msgs/msg/PoseStamped",
    "/clock": "rosgraph_msgs/msg/Clock",
}
N = 40


@pytest.fixture(scope="module")
def env() -> dict[str, str]:
    return isolated_env()


def recorder(tmp_path: Path, env: dict[str, str], tag: str, **params) -> NodeProcess:
    params.setdefault("discovery_period_s", 0.2)
    return NodeProcess(find_executable("rrr3_bag", "recorder_node", env),
                       tmp_path / f"{tag}_recorder.log", parameters=params, env=env)


def publisher(tmp_path: Path, env: dict[str, str], tag: str, **params) -> NodeProcess:
    params.setdefault("journal", str(tmp_path / f"{tag}_journal.csv"))
    return NodeProcess(PUBLISHER, tmp_path / f"{tag}_publisher.log", parameters=params, env=env)


def journal(path: Path) -> dict[str, list[tuple[int, int]]]:
    out: dict[str, list[tuple[int, int]]] = {t: [] for t in TYPES}
    for line in path.read_text().splitlines():
        topic, k, t = line.split(",")
        out[topic].append((int(k), int(t)))
    return out


def stop_timed(node: NodeProcess, sig: int) -> tuple[int | None, float]:
    t0 = time.monotonic()
    node.send_signal(sig)
    try:
        status = node.wait(timeout=5.0)
    except subprocess.TimeoutExpired:
        status = None
    return status, time.monotonic() - t0


def check_values(topic: str, msg: object, k: int) -> None:
    if topic == "/joint_states":
        assert list(msg.position) == [k, k + 0.5, -k] and list(msg.name) == ["j1", "j2", "j3"]
    elif topic == "/effort_controller/commands":
        assert list(msg.data) == [k, 2.0 * k]
    elif topic == "/platform_pose":
        assert msg.pose.position.x == k / 1000.0 and msg.header.frame_id == "base"
    else:
        assert msg.clock.sec * 10**9 + msg.clock.nanosec == (k + 1) * 10_000_000


@pytest.mark.parametrize(
    ("sig", "mode"), [(signal.SIGINT, "all topics"), (signal.SIGTERM, "listed, sim time")])
def test_recording_is_complete_and_opens_in_standard_readers(tmp_path, env, sig, mode):
    out = tmp_path / "run.mcap"
    rec_params: dict = {"output": str(out)}
    pub_params: dict = {"count": N, "rate_hz": 200.0}
    if mode != "all topics":
        # Relative names are resolved; the time source's /clock subscription is a second one.
        rec_params |= {"topics": ["joint_states", "/effort_controller/commands",
                                  "platform_pose", "clock"], "use_sim_time": True}
        pub_params["clock_subscribers"] = 2
    with recorder(tmp_path, env, "r", **rec_params) as rec:
        rec.wait_for_log(READY_TEXT)
        with publisher(tmp_path, env, "p", **pub_params) as pub:
            assert pub.wait(timeout=30.0) == 0, pub.log_tail()
        status, elapsed = stop_timed(rec, sig)
    assert status == 0 and elapsed < 1.0, rec.log_tail()
    published = journal(tmp_path / "p_journal.csv")
    assert all(len(v) == N for v in published.values())

    check_mcap_file(out)  # footer present
    with open_recording(out) as bag:
        topics = bag.topics()
        if mode == "all topics":
            assert "/rosout" in topics
        else:
            assert set(topics) == set(TYPES)
        for topic, type_name in TYPES.items():
            assert topics[topic] == type_name
            assert bag.count(topic) == N
            assert bag.schema_text(topic) == ros2msg_schema(type_name)
            assert bag.type_hash(topic) == type_hash(type_name)
            (offer,) = bag.offered_qos(topic)
            assert (offer.reliability, offer.durability) == ("reliable", "volatile")
            assert offer == OfferedQos(history=offer.history, depth=offer.depth)
            decoded = list(bag.messages(topic))
            for k, (_, _, msg) in enumerate(decoded):
                check_values(topic, msg, k)
            sent = dict(published[topic])
            for _, publish_ns, _ in decoded[:1]:
                assert abs(publish_ns - sent[0]) < 50_000_000  # DDS source stamp ~ publish()
            if mode == "all topics":  # log time = wall receive time, after publishing
                assert all(0 <= lt - pt < 1_000_000_000 for lt, pt, _ in decoded)
            else:  # log time = sim time from /clock, far from the wall-clock publish time
                assert all(lt <= (N + 1) * 10_000_000 < pt for lt, pt, _ in decoded)
    with AnyReader([out]) as reader:
        conns = {c.topic: c for c in reader.connections}
        for topic, type_name in TYPES.items():
            assert (conns[topic].msgtype, conns[topic].msgcount) == (type_name, N)
            msgs = [reader.deserialize(raw, type_name)
                    for _, _, raw in reader.messages(connections=[conns[topic]])]
            for k, msg in enumerate(msgs):
                check_values(topic, msg, k)
    assert f"/joint_states {N}" in rec.log_text()


def test_sigkill_loses_only_the_documented_bound_and_recover_restores_the_rest(tmp_path, env):
    flush_period_s = 0.2
    out = tmp_path / "killed.mcap"
    with recorder(tmp_path, env, "k", output=str(out), flush_period_s=flush_period_s) as rec:
        rec.wait_for_log(READY_TEXT)
        with publisher(tmp_path, env, "k", count=0, rate_hz=200.0) as pub:
            pub.wait_for_log("publishing")
            time.sleep(1.2)
            rec.send_signal(signal.SIGKILL)
            t_kill_ns = time.time_ns()
            assert rec.wait(timeout=5.0) == -signal.SIGKILL
            time.sleep(0.2)
            assert pub.stop() == 0
    with pytest.raises(RecordingError, match="truncated"):
        open_recording(out)
    counts, report = salvage(out, tmp_path / "saved.mcap")
    assert not report.footer
    published = journal(tmp_path / "k_journal.csv")
    # Receive-to-disk: 1.5 flush periods (module docstring), plus delivery and scheduling slack.
    bound_ns = int((1.5 * flush_period_s + 0.25) * 1e9)
    with open_recording(tmp_path / "saved.mcap") as bag:
        for topic in TYPES:
            ks = [round(m.position[0]) if topic == "/joint_states" else None
                  for _, _, m in bag.messages(topic)]
            must_have = [k for k, t in published[topic] if t < t_kill_ns - bound_ns]
            assert counts[topic] >= len(must_have) > 100
            assert counts[topic] <= len(published[topic])
            if topic == "/joint_states":
                assert ks == list(range(len(ks)))  # in order, no gap, no duplicate


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({}, "parameter 'output' is required"),
        ({"output": "x.mcap", "flush_period_s": 0.0}, "'flush_period_s' must be > 0"),
        ({"output": "x.mcap", "custom_data": ["novalue"]}, "'novalue' is not 'key=value'"),
        ({"output": "x.bag"}, "must end in .mcap"),
        ({"output": "EXISTING"}, "already exists"),
    ],
)
def test_bad_parameters_exit_2_with_one_line(tmp_path, env, params, message):
    existing = tmp_path / "old.mcap"
    existing.write_bytes(b"keep me")
    params = {k: (str(existing) if v == "EXISTING" else
                  str(tmp_path / v) if k == "output" else v) for k, v in params.items()}
    with recorder(tmp_path, env, "bad", **params) as rec:
        assert rec.wait(timeout=10.0) == 2
    lines = [ln for ln in rec.log_text().splitlines() if ln.strip()]
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in lines[0]
    assert existing.read_bytes() == b"keep me"
    assert not (tmp_path / "x.mcap").exists()
