"""The recorder's core without ROS: what is written, what is counted as missed, too large or untracked."""

from __future__ import annotations

import json

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore
from rrr3_bag.mcap_bag import Rosbag2McapWriter, open_recording
from rrr3_bag.session import RecordingSession, TopicTally, read_loss

TS = get_typestore(Stores.ROS2_JAZZY)
ARRAY = "std_msgs/msg/Float64MultiArray"


def array_cdr(k: float) -> bytes:
    msg = TS.types[ARRAY](layout=TS.types["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0),
                          data=np.array([k, 2.0 * k]))
    return bytes(TS.serialize_cdr(msg, ARRAY))


def test_gaps_in_the_sequence_numbers_are_missed_messages():
    tally = TopicTally(tracks_sequence=True)
    for seq in (4, 5, 6, 9, 10, 15):
        tally.saw(seq)
    assert (tally.before_first, tally.missed) == (3, 2 + 4)


def test_numbers_going_back_mean_a_second_publisher_and_stop_the_count():
    tally = TopicTally(tracks_sequence=True)
    for seq in (1, 2, 3, 1, 9):
        tally.saw(seq)
    assert not tally.tracks_sequence and tally.missed == 0
    untracked = TopicTally(tracks_sequence=False)
    untracked.saw(7)
    assert untracked.missed == untracked.before_first == 0


@pytest.mark.parametrize("publish_time", ["source", "receive"])
def test_session_writes_small_messages_counts_the_rest_and_stores_the_loss(tmp_path, publish_time):
    path = tmp_path / "s.mcap"
    session = RecordingSession(Rosbag2McapWriter(path), max_message_size=100, publish_time=publish_time)
    session.add_topic("/a", ARRAY, [], publishers=1)
    session.add_topic("/many", ARRAY, [], publishers=2)
    for seq in (1, 2, 5):
        assert session.record("/a", array_cdr(seq), 10_000 + seq, 5_000 + seq, seq)
    assert not session.record("/a", b"x" * 101, 20_000, 20_000, 6)
    assert session.record("/many", array_cdr(0), 30_000, 29_000, 1)
    assert session.close() == {"/a": 3, "/many": 1}
    with open_recording(path) as bag:
        times = [(log, pub) for log, pub, _ in bag.messages("/a")]
        custom = bag.custom_data()
    assert times == [(10_000 + s, (5_000 if publish_time == "source" else 10_000) + s) for s in (1, 2, 5)]
    assert json.loads(custom["rrr3_bag.missed"]) == {"/a": 2}
    assert json.loads(custom["rrr3_bag.too_large"]) == {"/a": 1}
    assert custom["rrr3_bag.untracked"] == "/many"
    assert read_loss(custom) == {"/a": {"missed": 2, "before_first": 0, "too_large": 1}}


def test_read_loss_skips_what_is_not_its_json():
    assert read_loss({}) == {}
    assert read_loss({"rrr3_bag.missed": "not json", "rrr3_bag.too_large": '{"/x": "many"}',
                      "rrr3_bag.before_first": '{"/y": 2}'}) == {
        "/y": {"missed": 0, "before_first": 2, "too_large": 0}}


def test_unknown_publish_time_is_refused(tmp_path):
    with pytest.raises(ValueError, match="publish_time must be one of source, receive"):
        RecordingSession(Rosbag2McapWriter(tmp_path / "x.mcap"), 10, "sometimes")
