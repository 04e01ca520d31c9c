"""The recorder in real processes on an isolated graph (interoperability, signals, SIGKILL, SIGSTOP, full disk)
and in-process under both executors."""

from __future__ import annotations

import array
import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from rosbags.highlevel import AnyReader
from rrr3_bag.mcap_bag import (
    OfferedQos,
    RecordingError,
    check_mcap_file,
    open_recording,
)
from rrr3_bag.recorder_node import RecorderNode
from rrr3_bag.recover import salvage
from rrr3_bag.ros_schema import ros2msg_schema, type_hash
from rrr3_ros.launch import NodeProcess, find_executable, isolated_env
from rrr3_ros.node_main import READY_TEXT
from rrr3_ros.qos import data_qos
from sensor_msgs.msg import JointState

PUBLISHER = [sys.executable, str(Path(__file__).with_name("sample_publisher.py"))]
TYPES = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/effort_controller/commands": "std_msgs/msg/Float64MultiArray",
    "/platform_pose": "geometry_msgs/msg/PoseStamped",
    "/clock": "rosgraph_msgs/msg/Clock",
}
N = 40


@pytest.fixture
def env() -> dict[str, str]:
    # A domain per test: a recorder killed in one test stays discovered (its lease) and must not count
    # as the next test's subscriber.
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
    ("sig", "mode"), [(signal.SIGINT, "all topics"), (signal.SIGTERM, "listed, use_sim_time, receive time")])
def test_recording_is_complete_and_opens_in_standard_readers(tmp_path, env, sig, mode):
    out = tmp_path / "run.mcap"
    rec_params: dict = {"output": str(out)}
    pub_params: dict = {"count": N, "rate_hz": 200.0}
    if mode != "all topics":
        # Relative names are resolved; the time source's /clock subscription is a second one.
        rec_params |= {"topics": ["joint_states", "/effort_controller/commands", "platform_pose", "clock"],
                       "use_sim_time": True, "publish_time": "receive"}
        pub_params["clock_subscribers"] = 2
    with recorder(tmp_path, env, "r", **rec_params) as rec:
        rec.wait_for_log(READY_TEXT)
        with publisher(tmp_path, env, "p", **pub_params) as pub:
            assert pub.wait(timeout=30.0) == 0, pub.log_tail()
        t0 = time.monotonic()
        rec.send_signal(sig)
        status = rec.wait(timeout=5.0)  # TimeoutExpired (the test fails) if one signal does not end it
        elapsed = time.monotonic() - t0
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
            # Log time is the wall-clock reception time, also under use_sim_time (viewers show the date).
            for k, (log_ns, publish_ns, _) in enumerate(decoded):
                assert abs(log_ns - sent[k]) < 500_000_000
                if mode == "all topics":  # DDS source stamp, taken in publish(), before reception
                    assert 0 <= log_ns - publish_ns < 500_000_000 and abs(publish_ns - sent[k]) < 50_000_000
                else:
                    assert publish_ns == log_ns
        missed = json.loads(bag.custom_data()["rrr3_bag.missed"])
        assert set(TYPES) <= set(missed) and not any(missed.values())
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
    flush_period_s, drain_period_s = 0.2, 0.005
    out = tmp_path / "killed.mcap"
    with recorder(tmp_path, env, "k", output=str(out), flush_period_s=flush_period_s,
                  drain_period_s=drain_period_s) as rec:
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
    # Receive-to-disk: a flush period and a drain period (module docstring), plus delivery and scheduling slack.
    bound_ns = int((flush_period_s + drain_period_s + 0.25) * 1e9)
    with open_recording(tmp_path / "saved.mcap") as bag:
        for topic in TYPES:
            ks = [round(m.position[0]) if topic == "/joint_states" else None
                  for _, _, m in bag.messages(topic)]
            must_have = [k for k, t in published[topic] if t < t_kill_ns - bound_ns]
            assert counts[topic] >= len(must_have) > 100
            assert counts[topic] <= len(published[topic])
            if topic == "/joint_states":
                assert ks == list(range(len(ks)))  # in order, no gap, no duplicate


def test_a_stopped_recorder_never_holds_the_publisher_and_its_loss_is_counted(tmp_path, env):
    """SIGSTOP of the recorder for 1.5 s beside a 1 kHz publisher (the loop's QoS: reliable, keep-last 100).

    The publisher keeps publishing through the stop (no publish() waits for the stopped reader), and every
    message is either in the recording or counted as missed from the publisher's sequence numbers.
    """
    out = tmp_path / "stopped.mcap"
    rate, stop_s = 1000.0, 1.5
    with recorder(tmp_path, env, "s", output=str(out)) as rec:
        rec.wait_for_log(READY_TEXT)
        with publisher(tmp_path, env, "s", count=int(4.0 * rate), rate_hz=rate) as pub:
            pub.wait_for_log("publishing")
            time.sleep(1.0)
            rec.send_signal(signal.SIGSTOP)
            t_stop = time.time_ns()
            time.sleep(stop_s)
            rec.send_signal(signal.SIGCONT)
            t_cont = time.time_ns()
            assert pub.wait(timeout=60.0) == 0, pub.log_tail()
        assert rec.stop() == 0, rec.log_tail()
    published = journal(tmp_path / "s_journal.csv")
    sent_while_stopped = [t for _, t in published["/joint_states"] if t_stop <= t < t_cont]
    # Blocked publishers would show a hole of the whole stop (or 100 ms per call: ~10/s); this one went on.
    assert len(sent_while_stopped) > 0.3 * rate * stop_s
    assert max(b - a for a, b in itertools.pairwise(sent_while_stopped)) < 0.3e9
    with open_recording(out) as bag:
        missed = json.loads(bag.custom_data()["rrr3_bag.missed"])
        for topic in TYPES:
            assert bag.count(topic) + missed[topic] == len(published[topic]), topic
            ks = [round(m.position[0]) for _, _, m in bag.messages(topic)] if topic == "/joint_states" else []
            assert ks == sorted(set(ks))
        assert missed["/joint_states"] > 0  # the stop outlasted the publisher's 100-message history
    assert "missed" in rec.log_text()


@pytest.fixture
def small_disk(request, tmp_path) -> Iterator[tuple[Path, list[str]]]:
    """A folder on a 160 kB filesystem and the command prefix that runs the recorder against it."""
    folder = tmp_path / "disk"
    folder.mkdir()
    if request.param == "tmpfs":
        if os.geteuid() != 0 or not shutil.which("mount"):
            pytest.skip("mounting a small tmpfs needs root")
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=160k", "tmpfs", str(folder)],
                              capture_output=True, text=True, check=False)
        if done.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
        try:
            yield folder, []
        finally:
            subprocess.run(["umount", str(folder)], check=False)
    else:
        if not shutil.which("prlimit"):
            pytest.skip("prlimit (util-linux) is not installed")
        yield folder, ["prlimit", f"--fsize={160 * 1024}"]


@pytest.mark.parametrize("small_disk", ["tmpfs", "rlimit"], indirect=True)
def test_a_full_disk_is_one_line_naming_the_file_and_the_written_chunks_are_recoverable(tmp_path, env, small_disk):
    folder, prefix = small_disk
    out = folder / "full.mcap"
    command = [*prefix, str(find_executable("rrr3_bag", "recorder_node", env))]
    with NodeProcess(command, tmp_path / "full_recorder.log", env=env,
                     parameters={"output": str(out), "flush_period_s": 0.05, "chunk_size": 4096,
                                 "discovery_period_s": 0.2}) as rec:
        rec.wait_for_log(READY_TEXT)
        with publisher(tmp_path, env, "f", count=0, rate_hz=500.0):
            status = rec.wait(timeout=60.0)  # ends by itself once the disk is full
    assert status == 1
    log = rec.log_text()
    errors = [ln for ln in log.splitlines() if "ERROR" in ln]
    assert len(errors) == 1 and str(out) in errors[0] and "rrr3_bag.recover" in errors[0], log
    assert "Traceback" not in log
    with pytest.raises(RecordingError, match="truncated"):
        open_recording(out)
    counts, report = salvage(out, tmp_path / "saved.mcap")
    assert counts["/joint_states"] > 50 and not report.footer
    with open_recording(tmp_path / "saved.mcap") as bag:
        ks = [round(m.position[0]) for _, _, m in bag.messages("/joint_states")]
    assert ks == list(range(len(ks)))


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({}, "parameter 'output' is required"),
        ({"output": "x.mcap", "outptu": "y.mcap"}, "unknown parameter 'recorder.outptu'"),
        ({"output": "x.mcap", "flush_period_s": 0.0}, "'recorder.flush_period_s' = 0.0 is below its minimum"),
        ({"output": "x.mcap", "queue_depth": 0}, "'recorder.queue_depth' = 0 is below its minimum"),
        ({"output": "x.mcap", "publish_time": "both"}, "'recorder.publish_time' must be one of"),
        ({"output": "x.mcap", "custom_data": ["novalue"]}, "'novalue' is not 'key=value'"),
        ({"output": "x.bag"}, "must end in .mcap"),
        ({"output": "nofolder/x.mcap"}, "does not exist"),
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
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in lines[0], lines
    assert existing.read_bytes() == b"keep me"
    assert not (tmp_path / "x.mcap").exists()


# --- in one process, as the composed loop runs it ------------------------------------------------

IN_TOPICS = ("/a", "/b", "/c")


@pytest.mark.parametrize("executor", ["single", "events"])
def test_in_process_recording_under_either_executor(tmp_path, executor):
    """RecorderNode built with Node kwargs beside publishers under one executor records everything in
    order with the DDS source stamps (the EventsExecutor too), and a 10^6-element message is counted, not
    written."""
    out = tmp_path / "inproc.mcap"
    n = 3000
    context = Context()
    rclpy.init(context=context, domain_id=int(isolated_env()["ROS_DOMAIN_ID"]))
    try:
        rec = RecorderNode(context=context, parameter_overrides=[
            Parameter("output", value=str(out)), Parameter("topics", value=[*IN_TOPICS, "/big"]),
            Parameter("discovery_period_s", value=0.05)])
        source = rclpy.create_node("source", context=context)
        pubs = {t: source.create_publisher(JointState, t, data_qos()) for t in (*IN_TOPICS, "/big")}
        spinner = (EventsExecutor if executor == "events" else SingleThreadedExecutor)(context=context)
        spinner.add_node(rec)
        spinner.add_node(source)
        deadline = time.monotonic() + 20.0
        while not all(p.get_subscription_count() for p in pubs.values()) and time.monotonic() < deadline:
            spinner.spin_once(timeout_sec=0.01)
        msg = JointState(name=["j1", "j2", "j3"], position=[0.0] * 3)
        sent: dict[str, list[int]] = {t: [] for t in IN_TOPICS}
        for k in range(n):
            msg.position[0] = float(k)
            for topic in IN_TOPICS:
                pubs[topic].publish(msg)
                sent[topic].append(time.time_ns())
            if k % 50 == 0:
                spinner.spin_once(timeout_sec=0.0)
        pubs["/big"].publish(JointState(position=array.array("d", bytes(8 * 10**6))))
        for _ in range(40):
            spinner.spin_once(timeout_sec=0.005)
        rec.on_shutdown()
        spinner.shutdown(timeout_sec=1.0)
        rec.destroy_node()
        source.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    assert out.stat().st_size < 4_000_000  # 9000 small messages; the 8 MB one is not in it
    with open_recording(out) as bag:
        assert bag.counts() == {**dict.fromkeys(IN_TOPICS, n), "/big": 0}
        custom = bag.custom_data()
        assert json.loads(custom["rrr3_bag.too_large"]) == {"/big": 1}
        assert json.loads(custom["rrr3_bag.missed"]) == {**dict.fromkeys(IN_TOPICS, 0), "/big": 0}
        for topic in IN_TOPICS:
            rows = list(bag.messages(topic))
            assert [m.position[0] for _, _, m in rows] == list(range(n))
            # publish time = DDS source stamp: after the call began, before reception and our clock read
            assert all(0 <= log - pub < 1_000_000_000 for log, pub, _ in rows)
            assert all(pub <= t for (_, pub, _), t in zip(rows, sent[topic], strict=True))
