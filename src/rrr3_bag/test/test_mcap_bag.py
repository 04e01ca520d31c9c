"""mcap_bag and recover without ROS processes: format, flush bound, reader errors, salvage."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap.writer import Writer
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosHistory
from rosbags.typesys import Stores, get_typestore
from rrr3_bag.mcap_bag import (
    INFINITE_NS,
    LATE_FACTOR,
    BagWriteError,
    MissingTopicError,
    OfferedQos,
    RecordingError,
    Rosbag2McapWriter,
    emit_yaml,
    open_recording,
    parse_qos_profiles,
    qos_profiles_yaml,
)
from rrr3_bag.recover import main as recover_main
from rrr3_bag.recover import recover, salvage

TS = get_typestore(Stores.ROS2_JAZZY)
ARRAY = "std_msgs/msg/Float64MultiArray"
JOINTS = "sensor_msgs/msg/JointState"
GRAPH_QOS = OfferedQos(history="unknown", depth=0)  # what Fast DDS reports for a publisher


def array_cdr(k: float) -> bytes:
    t = TS.types
    msg = t[ARRAY](layout=t["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0),
                   data=np.array([k, 2.0 * k]))
    return bytes(TS.serialize_cdr(msg, ARRAY))


def joints_cdr(k: int) -> bytes:
    t = TS.types
    header = t["std_msgs/msg/Header"](
        stamp=t["builtin_interfaces/msg/Time"](sec=k, nanosec=7), frame_id="base")
    msg = t[JOINTS](header=header, name=["j1", "j2", "j3"], position=np.array([k, 0.5, -k]),
                    velocity=np.zeros(3), effort=np.array([1.0, 2.0, 3.0]))
    return bytes(TS.serialize_cdr(msg, JOINTS))


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def write_sample(path: Path, n: int = 20, **kwargs) -> Path:
    """n messages on /cmd (log time 1000+k) and n on /joint_states (log time 1000+k+0.5 µs)."""
    with Rosbag2McapWriter(path, **kwargs) as w:
        w.add_topic("/cmd", ARRAY, [GRAPH_QOS])
        w.add_topic("/joint_states", JOINTS, [GRAPH_QOS, OfferedQos()])
        for k in range(n):
            w.write("/cmd", array_cdr(k), 1_000_000 + 1000 * k, 999_000 + 1000 * k)
            w.write("/joint_states", joints_cdr(k), 1_000_500 + 1000 * k, 1_000_000 + 1000 * k)
    return path


def test_round_trip_keeps_counts_times_and_values(tmp_path):
    path = write_sample(tmp_path / "run.mcap", n=20)
    with open_recording(path) as rec:
        assert rec.topics() == {"/cmd": ARRAY, "/joint_states": JOINTS}
        assert rec.counts() == {"/cmd": 20, "/joint_states": 20} and rec.message_count == 40
        cmd = list(rec.messages("/cmd"))
        assert [(lt, pt) for lt, pt, _ in cmd] == [
            (1_000_000 + 1000 * k, 999_000 + 1000 * k) for k in range(20)]
        assert [list(m.data) for _, _, m in cmd] == [[k, 2.0 * k] for k in range(20)]
        js = [m for _, _, m in rec.messages("/joint_states")]
        assert [m.header.stamp.sec for m in js] == list(range(20))
        assert js[3].name == ["j1", "j2", "j3"] and list(js[3].position) == [3.0, 0.5, -3.0]
        raw = list(rec.raw_messages())
        assert [r.log_time_ns for r in raw] == sorted(r.log_time_ns for r in raw)
        assert raw[1].topic == "/joint_states" and raw[1].data == joints_cdr(0)
        assert rec.offered_qos("/joint_states") == [GRAPH_QOS, OfferedQos()]


def test_rosbags_reads_types_counts_qos_and_values(tmp_path):
    path = write_sample(tmp_path / "run.mcap", n=12)
    with AnyReader([path]) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert {t: (c.msgtype, c.msgcount) for t, c in conns.items()} == {
            "/cmd": (ARRAY, 12), "/joint_states": (JOINTS, 12)}
        qos = conns["/joint_states"].ext.offered_qos_profiles
        assert [q.history for q in qos] == [QosHistory.UNKNOWN, QosHistory.KEEP_LAST]
        assert qos[1].depth == 10 and qos[1].deadline.sec == 9223372036
        values = [list(reader.deserialize(raw, c.msgtype).data)
                  for c, _, raw in reader.messages(connections=[conns["/cmd"]])]
        assert values == [[k, 2.0 * k] for k in range(12)]


# Channel metadata of a real rosbag2 recording (`mcap list channels` of a /chatter bag).
REAL_CHANNEL_QOS = (
    "- history: keep_last\n  depth: 7\n  reliability: reliable\n  durability: volatile\n"
    "  deadline:\n    sec: 9223372036\n    nsec: 854775807\n"
    "  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n"
    "  liveliness: automatic\n"
    "  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n"
    "  avoid_ros_namespace_conventions: false"
)
# The metadata record rosbag2 writes when it opens a bag (`mcap list metadata` of that bag).
REAL_OPEN_METADATA = (
    "version: 9\nstorage_identifier: mcap\nduration:\n  nanoseconds: 0\nstarting_time:\n"
    "  nanoseconds_since_epoch: 9223372036854775807\nmessage_count: 0\n"
    "topics_with_message_count:\n  []\ncompression_format: \"\"\ncompression_mode: \"\"\n"
    "relative_file_paths:\n  - rosbag2_2025_10_08-11_53_47_0.mcap\nfiles:\n"
    "  - path: rosbag2_2025_10_08-11_53_47_0.mcap\n    starting_time:\n"
    "      nanoseconds_since_epoch: 9223372036854775807\n    duration:\n      nanoseconds: 0\n"
    "    message_count: 0\ncustom_data: ~\nros_distro: rolling"
)


def test_qos_yaml_is_byte_identical_to_rosbag2s():
    assert qos_profiles_yaml([OfferedQos(depth=7)]) == REAL_CHANNEL_QOS
    assert parse_qos_profiles(REAL_CHANNEL_QOS) == [OfferedQos(depth=7)]
    assert qos_profiles_yaml([]) == "[]" and parse_qos_profiles("[]") == []
    # Pre-Jazzy bags stored the policies as integers.
    old = REAL_CHANNEL_QOS.replace("keep_last", "1").replace("reliable", "1")
    assert parse_qos_profiles(old)[0].history == "keep_last"


def test_metadata_at_open_is_byte_identical_to_rosbag2s(tmp_path):
    path = tmp_path / "rosbag2_2025_10_08-11_53_47_0.mcap"
    with Rosbag2McapWriter(path, ros_distro="rolling") as w:
        assert w.bag_metadata_yaml() == REAL_OPEN_METADATA
    records = list(make_reader(open(path, "rb")).iter_metadata())
    assert [r.name for r in records] == ["rosbag2", "rosbag2"]
    assert records[0].metadata == {"serialized_metadata": REAL_OPEN_METADATA}


def test_final_metadata_has_counts_times_topics_and_custom_data(tmp_path):
    path = write_sample(tmp_path / "run.mcap", n=5, custom_data={"scenario": "triangle pid"})
    with open_recording(path) as rec:
        meta = rec.bag_metadata()
        text = list(make_reader(open(path, "rb")).iter_metadata())[-1].metadata[
            "serialized_metadata"]
    assert meta["message_count"] == 10
    assert meta["starting_time"]["nanoseconds_since_epoch"] == 1_000_000
    assert meta["duration"]["nanoseconds"] == 4500
    assert meta["files"][0] == {"path": "run.mcap", "starting_time": meta["starting_time"],
                                "duration": meta["duration"], "message_count": 10}
    assert meta["custom_data"] == {"scenario": "triangle pid"}
    assert [(t["topic_metadata"]["name"], t["message_count"])
            for t in meta["topics_with_message_count"]] == [("/cmd", 5), ("/joint_states", 5)]
    # Same nesting as a Jazzy metadata.yaml entry (there one level deeper).
    assert ("  - topic_metadata:\n      name: /cmd\n      type: std_msgs/msg/Float64MultiArray\n"
            "      serialization_format: cdr\n      offered_qos_profiles:\n"
            "        - history: unknown\n          depth: 0\n") in text
    assert '\ncustom_data:\n  scenario: "triangle pid"\nros_distro: jazzy' in text


def test_file_layout_is_rosbag2s(tmp_path):
    path = write_sample(tmp_path / "run.mcap", n=3)
    reader = make_reader(open(path, "rb"))
    header, summary = reader.get_header(), reader.get_summary()
    assert header.profile == "ros2"
    assert {s.name: s.encoding for s in summary.schemas.values()} == {
        ARRAY: "ros2msg", JOINTS: "ros2msg"}
    channels = {c.topic: c for c in summary.channels.values()}
    assert {c.message_encoding for c in channels.values()} == {"cdr"}
    assert set(channels["/cmd"].metadata) == {"offered_qos_profiles", "topic_type_hash"}
    assert channels["/cmd"].metadata["topic_type_hash"].startswith("RIHS01_")
    assert summary.statistics.message_count == 6
    assert all(c.compression == "" for c in summary.chunk_indexes)


def test_yaml_emitter_quotes_what_plain_yaml_would_misread():
    text = emit_yaml({"a": "", "b": "true", "c": "1.5", "d": "/x_y", "e": None, "f": [1, "x y"]})
    assert yaml.safe_load(text) == {"a": "", "b": "true", "c": "1.5", "d": "/x_y", "e": None,
                                    "f": [1, "x y"]}
    assert "d: /x_y" in text and "e: ~" in text


def _snapshot(path: Path, tmp_path: Path, tag: str) -> dict[str, int]:
    """What `recover` gets from the file as it is on disk now (a SIGKILL at this instant)."""
    copy = tmp_path / f"snap_{tag}.mcap"
    shutil.copyfile(path, copy)
    return recover(copy, tmp_path / f"snap_{tag}_rec.mcap")


def test_flush_bound_by_age_and_by_size(tmp_path):
    clock = FakeClock()
    path = tmp_path / "live.mcap"
    w = Rosbag2McapWriter(path, chunk_size=10 * len(array_cdr(0)), flush_period_s=0.5,
                          clock=clock)
    w.add_topic("/cmd", ARRAY, [GRAPH_QOS])
    for k in range(3):
        w.write("/cmd", array_cdr(k), 1000 + k, 1000 + k)
        clock.now += 0.1
    assert _snapshot(path, tmp_path, "young") == {}  # open chunk 0.3 s old: not on disk yet
    assert not w.flush_if_due()
    clock.now += 0.25
    assert w.flush_if_due()  # first message 0.55 s old
    assert _snapshot(path, tmp_path, "aged") == {"/cmd": 3}
    for k in range(3, 12):  # nine messages: 90 % of chunk_size, no time passes
        w.write("/cmd", array_cdr(k), 1000 + k, 1000 + k)
    assert _snapshot(path, tmp_path, "almost") == {"/cmd": 3}
    w.write("/cmd", array_cdr(12), 2000, 2000)  # the tenth fills the chunk: closed by size
    assert _snapshot(path, tmp_path, "sized") == {"/cmd": 13}
    w.write("/cmd", array_cdr(13), 2001, 2001)
    assert _snapshot(path, tmp_path, "open") == {"/cmd": 13}
    assert w.close() == {"/cmd": 14}


def test_deferred_flushes_close_the_chunk_only_within_the_budget(tmp_path):
    """A writer with a time budget (a recorder in a realtime loop's process): inside deferred_flushes a full
    chunk stays open; flush_if_due(until) closes it when the close fits before `until`, and at LATE_FACTOR
    times the bound whatever the budget."""
    path = tmp_path / "live.mcap"
    w = Rosbag2McapWriter(path, chunk_size=10 * len(array_cdr(0)), flush_period_s=1e6)
    w.add_topic("/cmd", ARRAY, [GRAPH_QOS])
    with w.deferred_flushes():
        for k in range(12):  # more than a chunk
            w.write("/cmd", array_cdr(k), 1000 + k, 1000 + k)
    assert _snapshot(path, tmp_path, "deferred") == {}
    assert w.flush_cost_s() > 0.0
    assert not w.flush_if_due(time.monotonic())  # no time left: stays open
    assert w.flush_if_due(time.monotonic() + 1.0)  # a second is plenty
    assert _snapshot(path, tmp_path, "budget") == {"/cmd": 12}
    with w.deferred_flushes():
        for k in range(12, 12 + 10 * LATE_FACTOR):
            w.write("/cmd", array_cdr(k), 1000 + k, 1000 + k)
    assert w.flush_if_due(time.monotonic())  # LATE_FACTOR chunks' worth: closed without a budget
    assert _snapshot(path, tmp_path, "late") == {"/cmd": 12 + 10 * LATE_FACTOR}
    w.close()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"chunk_size": 0}, "chunk_size must be >= 1"),
        ({"flush_period_s": 0.0}, "flush_period_s must be > 0"),
    ],
)
def test_writer_settings_are_checked(tmp_path, kwargs, match):
    with pytest.raises(BagWriteError, match=match):
        Rosbag2McapWriter(tmp_path / "x.mcap", **kwargs)


def test_writer_refuses_misuse_with_named_errors(tmp_path):
    with pytest.raises(BagWriteError, match=r"must end in \.mcap"):
        Rosbag2McapWriter(tmp_path / "x.bag")
    (tmp_path / "old.mcap").write_bytes(b"precious")
    with pytest.raises(BagWriteError, match="already exists"):
        Rosbag2McapWriter(tmp_path / "old.mcap")
    assert (tmp_path / "old.mcap").read_bytes() == b"precious"
    w = Rosbag2McapWriter(tmp_path / "x.mcap")
    with pytest.raises(BagWriteError, match="fully qualified"):
        w.add_topic("cmd", ARRAY)
    w.add_topic("/cmd", ARRAY)
    w.add_topic("/cmd", ARRAY)  # the same declaration again is harmless
    with pytest.raises(BagWriteError, match="already recorded as std_msgs/msg/Float64MultiArray"):
        w.add_topic("/cmd", JOINTS)
    with pytest.raises(BagWriteError, match="before add_topic"):
        w.write("/other", b"", 0, 0)
    with pytest.raises(BagWriteError, match="log_time_ns must be an int"):
        w.write("/cmd", array_cdr(1), -5, 0)
    with pytest.raises(BagWriteError, match="QoS reliability 'sometimes'"):
        OfferedQos(reliability="sometimes")
    with pytest.raises(BagWriteError, match="QoS depth must be an int >= 0"):
        OfferedQos(depth=-1)
    assert w.close() == {"/cmd": 0}
    with pytest.raises(BagWriteError, match="already closed"):
        w.write("/cmd", array_cdr(1), 0, 0)


def test_reader_errors_say_what_is_wrong(tmp_path):
    with pytest.raises(RecordingError, match="recording not found"):
        open_recording(tmp_path / "nope.mcap")
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(RecordingError, match="not an MCAP file: it is empty"):
        open_recording(tmp_path / "empty.mcap")
    rng = np.random.default_rng(3)
    (tmp_path / "garbage.mcap").write_bytes(rng.bytes(5000))
    with pytest.raises(RecordingError, match="does not start with the MCAP magic"):
        open_recording(tmp_path / "garbage.mcap")
    good = write_sample(tmp_path / "good.mcap", n=30, chunk_size=2000)
    data = good.read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(RecordingError, match=r"truncated.*python -m rrr3_bag.recover"):
        open_recording(tmp_path / "cut.mcap")
    with open_recording(good) as rec, pytest.raises(MissingTopicError) as err:
        rec.count("/nope")
    assert "'/nope'" in str(err.value) and "/cmd, /joint_states" in str(err.value)
    other = tmp_path / "plain.mcap"
    with open(other, "wb") as f:
        plain = Writer(f)
        plain.start(profile="", library="test")
        plain.finish()
    with pytest.raises(RecordingError, match="profile '', not 'ros2'"):
        open_recording(other)


def _damage_chunk(path: Path, which: int) -> Path:
    summary = make_reader(open(path, "rb")).get_summary()
    chunk = summary.chunk_indexes[which]
    data = bytearray(path.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length - 30] ^= 0xFF  # inside its records
    bad = path.with_name(f"bad{which}.mcap")
    bad.write_bytes(bytes(data))
    return bad


def test_a_damaged_chunk_is_an_error_when_read_and_skipped_by_recover(tmp_path):
    good = write_sample(tmp_path / "good.mcap", n=30, chunk_size=1500)
    summary = make_reader(open(good, "rb")).get_summary()
    assert len(summary.chunk_indexes) >= 3
    bad = _damage_chunk(good, 1)
    with open_recording(bad) as rec, pytest.raises(RecordingError, match="corrupt"):
        list(rec.messages("/cmd"))
    counts, report = salvage(bad, tmp_path / "fixed.mcap")
    assert report.damaged_chunks == 1 and report.footer
    hit = summary.chunk_indexes[1]
    with open_recording(good) as rec:
        expected = [r for r in rec.raw_messages()
                    if not hit.message_start_time <= r.log_time_ns <= hit.message_end_time]
    with open_recording(tmp_path / "fixed.mcap") as rec:
        assert list(rec.raw_messages()) == expected
    assert 0 < len(expected) < 60 and sum(counts.values()) == len(expected)


def test_recover_salvages_the_complete_part_of_a_cut_last_chunk(tmp_path):
    good = write_sample(tmp_path / "good.mcap", n=40, chunk_size=1500)
    summary = make_reader(open(good, "rb")).get_summary()
    assert len(summary.chunk_indexes) >= 3
    last = summary.chunk_indexes[-1]
    data = good.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: last.chunk_start_offset + last.chunk_length * 3 // 4])
    with open_recording(good) as rec:
        in_complete_chunks = sum(
            1 for r in rec.raw_messages() if r.log_time_ns < last.message_start_time)
    counts, report = salvage(cut, tmp_path / "rec.mcap")
    assert not report.footer and report.stop_reason == "end of file inside a chunk"
    assert report.partial_chunk_messages > 0
    assert sum(counts.values()) == in_complete_chunks + report.partial_chunk_messages
    assert sum(counts.values()) < 80
    with open_recording(tmp_path / "rec.mcap") as rec, open_recording(good) as orig:
        assert list(rec.raw_messages()) == list(orig.raw_messages())[: sum(counts.values())]
        assert rec.bag_metadata()["custom_data"] == {"recovered_from": "cut.mcap"}


def test_recover_from_any_cut_gives_an_ordered_prefix(tmp_path):
    good = write_sample(tmp_path / "good.mcap", n=25, chunk_size=800)
    with open_recording(good) as rec:
        original = list(rec.raw_messages())
    data = good.read_bytes()
    previous = 0
    for i, size in enumerate(range(200, len(data) + 1, 397)):
        cut = tmp_path / f"cut{i}.mcap"
        cut.write_bytes(data[:size])
        counts = recover(cut, tmp_path / f"rec{i}.mcap")
        with open_recording(tmp_path / f"rec{i}.mcap") as rec:
            got = list(rec.raw_messages())
        assert got == original[: len(got)] and sum(counts.values()) == len(got)
        assert len(got) >= previous
        previous = len(got)
    assert recover(good, tmp_path / "whole.mcap") == {"/cmd": 25, "/joint_states": 25}


def test_recover_refuses_bad_input_and_output(tmp_path, capsys):
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        recover(tmp_path / "junk.mcap", tmp_path / "out.mcap")
    good = write_sample(tmp_path / "good.mcap", n=2)
    with pytest.raises(RecordingError, match="different from its input"):
        recover(good, good)
    with pytest.raises(BagWriteError, match="already exists"):
        recover(good, tmp_path / "junk.mcap")
    assert recover_main([str(tmp_path / "junk.mcap"), str(tmp_path / "o.mcap")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not an MCAP file" in err
    assert recover_main([str(good), str(tmp_path / "o.mcap")]) == 0
    out = capsys.readouterr().out
    assert "/cmd: 2" in out and "wrote" in out


def test_infinite_durations_are_rmw_infinite():
    d = OfferedQos().to_yaml_dict()
    assert d["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    assert INFINITE_NS == 9223372036 * 10**9 + 854775807


def _read_everything(path: Path) -> None:
    with open_recording(path) as rec:
        topics = list(rec.topics())
        rec.counts()
        rec.custom_data()
        for topic in topics:
            list(rec.messages(topic))
            rec.offered_qos(topic)
        list(rec.decoded(topics))
        list(rec.raw_messages())


def test_a_flipped_byte_anywhere_is_a_one_line_recording_error_naming_the_file_or_harmless(tmp_path):
    """Fuzz: one byte flipped at a time. Reading may only succeed or raise RecordingError (one line, the
    file named); a byte of the summary section (schemas, channels, indexes) is always detected (CRC)."""
    good = write_sample(tmp_path / "good.mcap", n=12, chunk_size=600)
    data = good.read_bytes()
    summary_start = int.from_bytes(data[-37 + 9:-37 + 17], "little")  # the footer's first field
    positions = [*range(0, summary_start, 97), *range(summary_start, len(data), 23)]
    caught = 0
    for pos in positions:
        bad = tmp_path / "bad.mcap"
        bad.write_bytes(data[:pos] + bytes([data[pos] ^ 0x5A]) + data[pos + 1:])
        try:
            _read_everything(bad)
        except RecordingError as exc:
            caught += 1
            assert str(bad) in str(exc) and "\n" not in str(exc), (pos, exc)
        else:
            assert pos < summary_start, f"byte {pos} of the summary flipped unnoticed"
    assert caught > len(positions) // 2
