"""Replay an MCAP recording onto its topics, as ``ros2 bag play`` does (node ``player``).

``ros2 run rrr3_bag playback_node --ros-args -p input:=run.mcap [-p rate:=2.0]``

Parameters (:class:`PlayerParams`, with ranges; an unknown one or a bad value exits 2 naming it):
``input`` (recording); ``rate`` (2.0 plays twice as fast); ``topics`` (names to play; empty = all);
``publish_clock`` (publish ``/clock`` with the recorded log time of each
message, for nodes with use_sim_time; refused if the recording has its own ``/clock`` among the
played topics); ``wait_for_subscribers`` (start once every played topic has that many
subscribers, so that nothing is published into the void; 0 = start at once);
``start_timeout_s`` (give up waiting after that long, exit 1); ``queue_depth``.

Messages go out as the recorded raw CDR bytes, each at its recorded log time relative to the
first one, divided by ``rate``, on a steady clock (a 1 ms timer publishes what is due). Every
topic is offered with the reliability and durability its publishers offered when recorded (if
they agreed; else rosbag2's default reliable/volatile). When all is published and acknowledged
the node exits 0.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from rrr3_ros.node_main import EXIT_CALLBACK_ERROR, RunnableNode, run_node
from rrr3_ros.param_spec import ParamGroup, param
from rrr3_ros.params import declare_params
from rrr3_ros.qos import clock_qos, data_qos

from rrr3_bag.mcap_bag import OfferedQos, RawMessage, open_recording
from rrr3_bag.recorder_node import message_class, string_list

TICK_S = 0.001
QUEUE_DEPTH = 1000
ACK_TIMEOUT_S = 5.0



@dataclass(frozen=True)
class PlayerParams(ParamGroup):
    """The player's parameters (ranges; see the module docstring)."""

    input: str = param("", "recording to play (*.mcap)")
    rate: float = param(1.0, "playback speed factor", min=0.001, max=1000.0)
    topics: tuple[str, ...] = string_list("topics to play; empty: all")
    publish_clock: bool = param(False, "publish /clock with the recorded log times")
    wait_for_subscribers: int = param(0, "start once every played topic has this many subscribers", min=0,
                                      max=1000)
    start_timeout_s: float = param(30.0, "give up waiting for subscribers after this long [s]", min=0.1,
                                   max=3600.0)
    queue_depth: int = param(QUEUE_DEPTH, "publisher queue depth", min=1, max=1_000_000)


def publisher_qos(offers: list[OfferedQos], depth: int) -> QoSProfile:
    """Offer what the recorded publishers offered, if they agreed (rosbag2's rule)."""
    qos = data_qos(depth)
    kinds = {(o.reliability, o.durability) for o in offers}
    if len(kinds) == 1:
        reliability, durability = kinds.pop()
        if reliability == "best_effort":
            qos.reliability = ReliabilityPolicy.BEST_EFFORT
        if durability == "transient_local":
            qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
    return qos


class PlayerNode(RunnableNode):
    """The player; ``kwargs`` are rclpy's Node options (e.g. ``parameter_overrides``) for use in-process."""

    def __init__(self, node_name: str = "player", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        c = declare_params(self, PlayerParams)
        path, topics, depth = c.input, c.topics, c.queue_depth
        self._rate, self._publish_clock = c.rate, c.publish_clock
        self._wait_for, self._start_timeout_s = c.wait_for_subscribers, c.start_timeout_s
        if not path:
            raise ValueError("parameter 'input' is required (path of the .mcap to play)")
        self._bag = open_recording(Path(path).expanduser())
        recorded = self._bag.topics()
        selected = [self.resolve_topic_name(t) for t in topics] or sorted(recorded)
        for name in selected:
            self._bag.count(name)  # MissingTopicError naming the topic and what is there
        if self._publish_clock and "/clock" in selected:
            raise ValueError("the recording has /clock; drop it from 'topics' or set "
                             "'publish_clock' to false")
        self._pubs: dict[str, Publisher] = {
            name: self.create_publisher(
                message_class(recorded[name]), name,
                publisher_qos(self._bag.offered_qos(name), depth))
            for name in selected
        }
        self._clock_pub = (
            self.create_publisher(ClockMsg, "/clock", clock_qos()) if self._publish_clock else None
        )
        self._queue: Iterator[RawMessage] = self._bag.raw_messages(selected)
        self._next: RawMessage | None = next(self._queue, None)
        self._first_ns = self._next.log_time_ns if self._next else 0
        self._created = time.monotonic()
        self._start: float | None = None
        self.played = 0
        total = sum(self._bag.count(n) for n in selected)
        self.get_logger().info(
            f"playing {total} messages on {len(selected)} topics from {path} at rate {self._rate}")
        self._timer = self.create_timer(
            TICK_S, self._tick, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _ready(self) -> bool:
        pubs = list(self._pubs.values()) + ([self._clock_pub] if self._clock_pub else [])
        if all(p.get_subscription_count() >= self._wait_for for p in pubs):
            return True
        if time.monotonic() - self._created > self._start_timeout_s:
            counts = {p.topic_name: p.get_subscription_count() for p in pubs}
            self.get_logger().error(
                f"fewer than {self._wait_for} subscribers after {self._start_timeout_s} s: "
                f"{counts}")
            self.request_exit(EXIT_CALLBACK_ERROR)
        return False

    def _tick(self) -> None:
        if self._start is None:
            if not self._ready():
                return
            self._start = time.monotonic()
        now = time.monotonic()
        while self._next is not None:
            due = self._start + (self._next.log_time_ns - self._first_ns) * 1e-9 / self._rate
            if due > now:
                return
            self._publish(self._next)
            self._next = next(self._queue, None)
        self._timer.cancel()
        pubs = list(self._pubs.values()) + ([self._clock_pub] if self._clock_pub else [])
        acked = all(p.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S)) for p in pubs)
        self.get_logger().info(f"played {self.played} messages (all acknowledged: {acked})")
        self.request_exit(0)

    def _publish(self, msg: RawMessage) -> None:
        if self._clock_pub is not None:
            sec, nanosec = divmod(msg.log_time_ns, 10**9)
            clock = ClockMsg()
            clock.clock.sec, clock.clock.nanosec = sec, nanosec
            self._clock_pub.publish(clock)
        self._pubs[msg.topic].publish(msg.data)
        self.played += 1

    def on_shutdown(self) -> None:
        self._bag.close()


def main() -> None:
    sys.exit(run_node(PlayerNode))


if __name__ == "__main__":
    main()
