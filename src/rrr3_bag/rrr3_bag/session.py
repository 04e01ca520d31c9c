"""The recorder's core without rclpy: what it writes, and what it received but could not record.

A :class:`RecordingSession` owns the writer and one :class:`TopicTally` per topic. The node hands
it every message it takes from DDS with the message info (reception and source time, the
publisher's sequence number); the session decides what is written and counts the rest:

* ``too_large``: messages above ``max_message_size`` bytes, taken but not written (a flood of huge
  arrays must not fill the disk);
* ``missed``: gaps in the publisher's sequence numbers, i.e. messages DDS never delivered (the
  recorder was stopped or too slow for the publishers' keep-last history). Counted only where the
  topic has one publisher: with several, rmw gives no publisher id to tell their numbers apart,
  and the topic is listed as untracked instead;
* ``before_first``: the sequence number of the first message taken, minus one: what the publisher
  sent before it. Loss if the publisher waited for the recorder (as the experiment runner's nodes
  do); a recorder started late simply joined then.

At close the counts go into the file's rosbag2 ``custom_data`` (keys :data:`MISSED_KEY`,
:data:`BEFORE_FIRST_KEY`, :data:`TOO_LARGE_KEY`, :data:`UNTRACKED_KEY`), so a recording says what
it lacks. Messages dropped after the last one taken (a recorder stopped for good) leave no gap:
only the publishers' own counts show them.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from rrr3_bag.mcap_bag import OfferedQos, Rosbag2McapWriter

MISSED_KEY = "rrr3_bag.missed"
BEFORE_FIRST_KEY = "rrr3_bag.before_first"
TOO_LARGE_KEY = "rrr3_bag.too_large"
UNTRACKED_KEY = "rrr3_bag.untracked"
PUBLISH_TIMES = ("source", "receive")


@dataclass
class TopicTally:
    """Per-topic counts; ``tracks_sequence`` while the topic's sequence numbers come from one writer."""

    tracks_sequence: bool
    recorded: int = 0
    too_large: int = 0
    missed: int = 0
    before_first: int = 0
    next_seq: int | None = None

    def saw(self, seq: int | None) -> None:
        """Account for publication sequence number ``seq`` (gaps before it were never delivered)."""
        if not self.tracks_sequence or seq is None:
            return
        if self.next_seq is None:
            self.before_first = seq - 1
        elif seq < self.next_seq:  # a second or restarted publisher: gaps no longer mean loss
            self.tracks_sequence = False
            return
        else:
            self.missed += seq - self.next_seq
        self.next_seq = seq + 1


@dataclass
class RecordingSession:
    """Writes what the node takes; ``publish_time`` 'source' (DDS source stamp) or 'receive' (= log time)."""

    writer: Rosbag2McapWriter
    max_message_size: int
    publish_time: str = "source"
    tallies: dict[str, TopicTally] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.publish_time not in PUBLISH_TIMES:
            raise ValueError(f"publish_time must be one of {', '.join(PUBLISH_TIMES)}, got {self.publish_time!r}")
        self._use_source = self.publish_time == "source"

    def add_topic(self, name: str, type_name: str, offers: list[OfferedQos], publishers: int,
                  type_hash: str | None = None) -> None:
        """Declare ``name`` in the file; its loss is tracked by sequence number if it has one publisher."""
        self.writer.add_topic(name, type_name, offers, type_hash=type_hash)
        self.tallies[name] = TopicTally(tracks_sequence=publishers == 1)

    def record(self, topic: str, data: bytes, received_ns: int, source_ns: int, seq: int | None) -> bool:
        """Write one message taken from DDS (log time = its reception time); False if only counted."""
        tally = self.tallies[topic]
        tally.saw(seq)
        if len(data) > self.max_message_size:
            tally.too_large += 1
            return False
        self.writer.write(topic, data, received_ns, source_ns if self._use_source else received_ns)
        tally.recorded += 1
        return True

    def loss(self) -> dict[str, str]:
        """The ``custom_data`` entries of the loss accounting (JSON objects topic -> count)."""
        return {
            MISSED_KEY: json.dumps({t: c.missed for t, c in self.tallies.items() if c.tracks_sequence}),
            BEFORE_FIRST_KEY: json.dumps({t: c.before_first for t, c in self.tallies.items() if c.tracks_sequence}),
            TOO_LARGE_KEY: json.dumps({t: c.too_large for t, c in self.tallies.items() if c.too_large}),
            UNTRACKED_KEY: ",".join(t for t, c in self.tallies.items() if not c.tracks_sequence),
        }

    def close(self) -> dict[str, int]:
        """Store the loss accounting and finish the file (a no-op after a write error); counts per topic."""
        if not self.writer.closed:
            self.writer.set_custom_data(self.loss())
        return self.writer.close()


LOSS_KINDS = {"missed": MISSED_KEY, "before_first": BEFORE_FIRST_KEY, "too_large": TOO_LARGE_KEY}


def read_loss(custom_data: dict[str, str]) -> dict[str, dict[str, int]]:
    """{topic: {'missed': n, 'before_first': b, 'too_large': m}} from a recording's custom_data
    (empty if rrr3_bag did not record it; malformed entries are skipped)."""
    out: dict[str, dict[str, int]] = {}
    for what, key in LOSS_KINDS.items():
        try:
            counts = json.loads(custom_data.get(key, "{}"))
            items = [(str(t), int(n)) for t, n in counts.items()]
        except (ValueError, TypeError, AttributeError):
            continue
        for topic, n in items:
            out.setdefault(topic, dict.fromkeys(LOSS_KINDS, 0))[what] = n
    return out
