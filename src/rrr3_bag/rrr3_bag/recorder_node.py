"""Record ROS topics to an MCAP file readable as a rosbag2 recording (node ``recorder``).

``ros2 run rrr3_bag recorder_node --ros-args -p output:=run.mcap [-p topics:="[...]"]``

Parameters: ``output`` (path ending in .mcap, must not exist unless ``overwrite``); ``topics``
(names to record; empty = every non-hidden topic, the graph re-checked every
``discovery_period_s``); ``flush_period_s`` and ``chunk_size`` (the flush bound below);
``queue_depth`` (subscription keep-last depth); ``custom_data`` ("key=value" strings stored in
the rosbag2 metadata); ``use_sim_time`` (log times then follow ``/clock``, 0 before its first
message).

Each topic is subscribed raw with the publishers' type and a QoS that matches all their offers
(as ``ros2 bag record`` does); the offers themselves go into the file. Log time = receive time
on the node clock, publish time = the DDS source timestamp. A callback also takes what else is
queued on its topic (up to ``TAKE_BATCH``): the executor round per message was the bottleneck
(bench/bench_recorder.py: zero loss up to ~2 k msg/s before, ~12 k msg/s after).

Stop with one SIGINT or SIGTERM: the recorder takes what is still queued in its subscriptions,
writes the footer and logs the per-topic counts. Loss bound on SIGKILL (or power cut after the OS
flushed): only the open chunk is lost, i.e. the messages received in the last
``1.5 * flush_period_s`` (the writer closes a chunk once its first message is ``flush_period_s``
old, checked on each message and every ``flush_period_s / 2``), and fewer than ``chunk_size``
bytes of them; ``python -m rrr3_bag.recover`` turns the rest into a complete file.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
from rrr3_ros.node_main import RunnableNode, run_node
from rrr3_ros.qos import adapt_request_to_offers

from rrr3_bag.mcap_bag import (
    CHUNK_SIZE,
    FLUSH_PERIOD_S,
    INFINITE_NS,
    OfferedQos,
    Rosbag2McapWriter,
)

DISCOVERY_PERIOD_S = 0.5
QUEUE_DEPTH = 1000
TAKE_BATCH = 100  # messages taken per callback beyond the one the executor delivered


def offered_qos(profile: QoSProfile) -> OfferedQos:
    """rclpy's view of a publisher's QoS as rosbag2 records it."""

    def ns(duration: Any) -> int:
        return min(int(duration.nanoseconds), INFINITE_NS)

    return OfferedQos(
        history=profile.history.name.lower(),
        depth=int(profile.depth),
        reliability=profile.reliability.name.lower(),
        durability=profile.durability.name.lower(),
        deadline_ns=ns(profile.deadline),
        lifespan_ns=ns(profile.lifespan),
        liveliness=profile.liveliness.name.lower(),
        liveliness_lease_duration_ns=ns(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def message_class(type_name: str) -> type:
    """The Python class of ``package/msg/Type``; ValueError naming it if not importable."""
    package, _, name = type_name.rpartition("/msg/")
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError, ValueError) as exc:
        raise ValueError(f"message type {type_name!r} is not installed: {exc}") from None


def parse_custom_data(items: list[str]) -> dict[str, str]:
    """``["key=value", ...]`` -> dict; ValueError naming a malformed item."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"parameter 'custom_data': {item!r} is not 'key=value'")
        out[key.strip()] = value
    return out


class RecorderNode(RunnableNode):
    def __init__(self) -> None:
        super().__init__("recorder")
        output = self._param("output", "", "recording to write (*.mcap)")
        topics = self._param(
            "topics", Parameter.Type.STRING_ARRAY, "topics to record; empty: all") or []
        flush_period_s = self._param("flush_period_s", FLUSH_PERIOD_S, "max chunk age [s]")
        chunk_size = self._param("chunk_size", CHUNK_SIZE, "max chunk size [bytes]")
        discovery_s = self._param("discovery_period_s", DISCOVERY_PERIOD_S, "graph check [s]")
        self._depth = self._param("queue_depth", QUEUE_DEPTH, "subscription queue depth")
        custom = self._param(
            "custom_data", Parameter.Type.STRING_ARRAY, "key=value for the metadata") or []
        overwrite = self._param("overwrite", False, "replace an existing output file")
        if not output:
            raise ValueError("parameter 'output' is required (path of the .mcap to write)")
        for name, value in (("flush_period_s", flush_period_s), ("discovery_period_s", discovery_s)):
            if not value > 0.0:
                raise ValueError(f"parameter {name!r} must be > 0 s, got {value}")
        for name, value in (("chunk_size", chunk_size), ("queue_depth", self._depth)):
            if value < 1:
                raise ValueError(f"parameter {name!r} must be >= 1, got {value}")
        self._wanted = {self.resolve_topic_name(t) for t in topics}
        self._subs: dict[str, Subscription] = {}
        self._skipped: set[str] = set()
        self._writer = Rosbag2McapWriter(
            Path(output).expanduser(),
            chunk_size=chunk_size,
            flush_period_s=flush_period_s,
            custom_data=parse_custom_data(list(custom)),
            overwrite=overwrite,
        )
        self.get_logger().info(
            f"recording {', '.join(sorted(self._wanted)) or 'all topics'} to {self._writer.path}")
        # Steady clock: with use_sim_time, ROS-time timers would wait for a /clock that may only
        # start once this recorder has subscribed, and the flush bound is in real time.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._discovery = self.create_timer(discovery_s, self._discover, clock=steady)
        self._discover()
        self.create_timer(flush_period_s / 2.0, self._writer.flush_if_due, clock=steady)

    def _param(self, name: str, default: Any, description: str) -> Any:
        descriptor = ParameterDescriptor(description=description, read_only=True)
        return self.declare_parameter(name, default, descriptor).value

    def _discover(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if name in self._subs or name in self._skipped:
                continue
            if self._wanted and name not in self._wanted:
                continue
            if not self._wanted and topic_or_service_is_hidden(name):
                continue
            if len(types) != 1:
                self._skip(name, f"it has {len(types)} types ({', '.join(types)})")
                continue
            self._subscribe(name, types[0])
        if self._wanted and self._wanted <= self._subs.keys() | self._skipped:
            self._discovery.cancel()

    def _skip(self, name: str, why: str) -> None:
        self._skipped.add(name)
        self.get_logger().warning(f"not recording {name}: {why}")

    def _subscribe(self, name: str, type_name: str) -> None:
        infos = [i for i in self.get_publishers_info_by_topic(name) if i.topic_type == type_name]
        if not infos:
            return  # only subscribers so far: look again at the next discovery
        try:
            msg_type = message_class(type_name)
            graph_hash = str(infos[0].topic_type_hash)
            self._writer.add_topic(
                name,
                type_name,
                [offered_qos(i.qos_profile) for i in infos],
                type_hash=graph_hash if graph_hash.startswith("RIHS01_") else None,
            )
        except ValueError as exc:  # type or its interface files not installed
            self._skip(name, str(exc))
            return
        qos = adapt_request_to_offers([i.qos_profile for i in infos], self._depth)
        if qos.reliability == ReliabilityPolicy.RELIABLE:
            # Keep all: DDS acknowledges a sample once it is in this reader's history, so a keep-last
            # history would drop the oldest when the recorder falls behind a fast lockstep loop; with
            # keep-all the backlog waits here (memory) and is written, to the last message.
            qos.history = HistoryPolicy.KEEP_ALL
        self._subs[name] = self.create_subscription(
            msg_type, name, lambda data, info, topic=name: self._on_message(topic, data, info),
            qos, raw=True,
        )
        self.get_logger().info(f"recording {name} [{type_name}]")

    def _record(self, topic: str, data: bytes, info: dict[str, Any]) -> None:
        now_ns = self.get_clock().now().nanoseconds
        self._writer.write(topic, data, now_ns, int(info.get("source_timestamp") or now_ns))

    def _on_message(self, topic: str, data: bytes, info: dict[str, Any]) -> None:
        self._record(topic, data, info)
        # Take what else is queued right here: one executor round per message costs more than
        # recording it, and caps the rate the recorder keeps up with.
        self._take_queued(topic, TAKE_BATCH)

    def _take_queued(self, topic: str, limit: int) -> int:
        """Record up to ``limit`` messages waiting in ``topic``'s subscription; how many."""
        sub = self._subs[topic]
        for taken in range(limit):
            with sub.handle:
                item = sub.handle.take_message(sub.msg_type, True)
            if item is None:
                return taken
            self._record(topic, item[0], item[1])
        return limit

    def _drain(self) -> int:
        """Record what is still queued in all subscriptions; number of messages taken."""
        total = 0
        for topic in list(self._subs):
            while (n := self._take_queued(topic, TAKE_BATCH)) == TAKE_BATCH:
                total += n
            total += n
        return total

    def on_shutdown(self) -> None:
        if self._writer.closed:
            return
        drained = self._drain()
        counts = self._writer.close()
        listing = ", ".join(f"{t} {n}" for t, n in counts.items()) or "no topics"
        self.get_logger().info(
            f"recorded {sum(counts.values())} messages to {self._writer.path} "
            f"({drained} taken at shutdown): {listing}")


def main() -> None:
    # Pinned: the events executor cannot pass the message info (publish time) to a callback.
    sys.exit(run_node(RecorderNode, executor="single"))


if __name__ == "__main__":
    main()
