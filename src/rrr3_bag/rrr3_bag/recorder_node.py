"""Record ROS topics to an MCAP file readable as a rosbag2 recording (node ``recorder``).

``ros2 run rrr3_bag recorder_node --ros-args -p output:=run.mcap [-p topics:="[...]"]``

Parameters (:class:`RecorderParams`, with ranges; an unknown one or a bad value exits 2 naming it):
``output`` (path ending in .mcap in an existing folder; must not exist unless ``overwrite``);
``topics`` (names to record; empty = every non-hidden topic, the graph re-checked every
``discovery_period_s``); ``flush_period_s`` and ``chunk_size`` (the flush bound below);
``queue_depth`` (each subscription's keep-last history); ``drain_period_s``; ``custom_data``
("key=value" strings stored in the rosbag2 metadata); ``publish_time`` (``source``: the DDS
source timestamp, ``receive``: the log time); ``max_message_size`` (bytes; larger messages are
counted, not written).

QoS and loss. Each topic is subscribed raw with the publishers' type, reliable (if every offer is)
and keep-last ``queue_depth`` (default 10 000 samples, seconds of the loop's traffic). Reliable
lets DDS repair a short hiccup from the publishers' own history; keep-last (not keep-all) means the
recorder accepts and acknowledges whatever arrives and so never holds a publisher back: what it
cannot keep up with is dropped from its own history, not queued in the loop. Run as its own process
(``recorder_node``) it receives over UDP, not Fast DDS's shared memory, which makes a writer wait for
a stopped reader (:mod:`rrr3_bag.transport`; a user's own Fast DDS profile is left as it is). Measured
(bench/bench_recorder.py --stall): five reliable keep-last-100 publishers at 3 kHz keep their
rate and their publish() times while this recorder is stopped for 2 s; the messages it missed
are the gaps in each publisher's sequence numbers, counted per topic (:mod:`rrr3_bag.session`),
logged at shutdown and stored in the file's ``custom_data``.

Taking messages. The subscriptions live on a hidden helper node (``_<name>_reader``) that no
executor spins; a timer on this node takes everything queued every ``drain_period_s`` with the
message info (log time = the DDS reception time, publish time = the source time). So the
recorder is woken a few hundred times a second instead of once per message (the executor round
per message capped it at ~12-16 k msg/s), and it runs the same under the SingleThreadedExecutor
and rclpy's EventsExecutor, whose subscription callbacks cannot take the message info.

Stop with one SIGINT or SIGTERM: the recorder takes what is still queued, writes the footer and
logs the per-topic counts and losses. Loss bound on SIGKILL (or power cut after the OS flushed):
only the open chunk is lost, i.e. the messages received in the last ``flush_period_s`` plus
``drain_period_s``, and fewer than ``chunk_size`` bytes of them; ``python -m rrr3_bag.recover``
turns the rest into a complete file. A failed write (disk full) logs one line naming the file,
stops recording and exits 1, leaving the chunks already written recoverable the same way.
"""

from __future__ import annotations

import contextlib
import importlib
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
from rrr3_ros.node_main import EXIT_CALLBACK_ERROR, RunnableNode, run_node, spare_time
from rrr3_ros.param_spec import ParamGroup, ParamSpec, param
from rrr3_ros.params import declare_params
from rrr3_ros.qos import adapt_request_to_offers

from rrr3_bag.mcap_bag import (
    CHUNK_SIZE,
    FLUSH_PERIOD_S,
    INFINITE_NS,
    BagWriteError,
    OfferedQos,
    RecordingIOError,
    Rosbag2McapWriter,
)
from rrr3_bag.session import PUBLISH_TIMES, RecordingSession
from rrr3_bag.transport import PROFILE_VARIABLES, installed_share, udp_readers_profile

QUEUE_DEPTH = 10_000
STARVED_S = 0.05  # longest wait for spare time before a drain takes everything (the queues hold seconds)
MAX_MESSAGE_SIZE = 1 << 20  # 1 MiB: a MarkerArray of the mechanism is a few kB


@dataclass(frozen=True)
class StringList(ParamSpec):
    """A string-array parameter whose default may be empty (ParamSpec types an array by its elements)."""

    @property
    def kind(self) -> str:
        return "str[]"


def string_list(description: str) -> Any:
    """A schema field of strings, empty by default (``param([])`` would make it an array of doubles)."""
    return field(default=(), metadata={k: StringList(**vars(v)) for k, v in param([], description).metadata.items()})


@dataclass(frozen=True)
class RecorderParams(ParamGroup):
    """The recorder's parameters (ranges and choices; see the module docstring)."""

    output: str = param("", "recording to write (*.mcap, in an existing folder)", path="write")
    topics: tuple[str, ...] = string_list("topics to record; empty: every non-hidden topic")
    overwrite: bool = param(False, "replace an existing output file")
    flush_period_s: float = param(FLUSH_PERIOD_S, "max age of the open chunk [s]", min=0.01, max=60.0)
    chunk_size: int = param(CHUNK_SIZE, "max chunk size [bytes]", min=1, max=1 << 30)
    discovery_period_s: float = param(0.5, "graph check while topics are missing [s]", min=0.01, max=60.0)
    drain_period_s: float = param(0.005, "how often queued messages are taken [s]", min=0.0001, max=1.0)
    queue_depth: int = param(QUEUE_DEPTH, "keep-last history of each subscription", min=1, max=10_000_000)
    custom_data: tuple[str, ...] = string_list("key=value entries for the rosbag2 metadata")
    publish_time: str = param("source", "publish time: the DDS source stamp, or the log time", choices=PUBLISH_TIMES)
    max_message_size: int = param(MAX_MESSAGE_SIZE, "larger messages are counted, not recorded [bytes]", min=1,
                                  max=(1 << 31) - 1)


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


def output_path(text: str, overwrite: bool) -> Path:
    """The recording to create; ValueError (naming parameter 'output') unless it can be."""
    if not text:
        raise ValueError("parameter 'output' is required (path of the .mcap to write)")
    path = Path(text).expanduser()
    if path.suffix != ".mcap":
        raise ValueError(f"parameter 'output': {path} must end in .mcap")
    if not path.parent.is_dir():
        raise ValueError(f"parameter 'output': folder {path.parent} does not exist")
    if path.exists() and not overwrite:
        raise ValueError(f"parameter 'output': {path} already exists (set 'overwrite' to replace it)")
    return path


class RecorderNode(RunnableNode):
    """The recorder; ``kwargs`` are rclpy's Node options (e.g. ``parameter_overrides``) for use in-process."""

    interruptible_build = False  # a stop signal while it opens its file waits for it: the file is then closed

    def __init__(self, node_name: str = "recorder", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        c = declare_params(self, RecorderParams)
        path = output_path(c.output, c.overwrite)
        custom = parse_custom_data(list(c.custom_data))
        self._depth = c.queue_depth
        self._wanted = {self.resolve_topic_name(t) for t in c.topics}
        self._subs: dict[str, Subscription] = {}
        self._skipped: set[str] = set()
        try:
            writer = Rosbag2McapWriter(path, chunk_size=c.chunk_size, flush_period_s=c.flush_period_s,
                                       custom_data=custom, overwrite=c.overwrite)
        except BagWriteError as exc:
            raise ValueError(f"parameter 'output': {exc}") from None
        self._session = RecordingSession(writer, c.max_message_size, c.publish_time)
        # Subscriptions on a node no executor spins: they are drained by the timer below, never woken
        # per message. No global arguments: a `__node:=` remap must not rename this one too.
        self._reader = Node(f"_{self.get_name()}_reader", namespace=self.get_namespace(), context=self.context,
                            use_global_arguments=False, start_parameter_services=False, enable_rosout=False)
        self._warned_large: set[str] = set()
        self._drained_at = time.monotonic()
        self.get_logger().info(f"recording {', '.join(sorted(self._wanted)) or 'all topics'} to {path}")
        # Steady clock: with use_sim_time, ROS-time timers would wait for a /clock that may only
        # start once this recorder has subscribed, and the flush bound is in real time.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._discovery = self.create_timer(c.discovery_period_s, self._discover, clock=steady)
        self._drain_timer = self.create_timer(c.drain_period_s, self._drain, clock=steady)
        self._discover()

    @property
    def path(self) -> Path:
        return self._session.writer.path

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
            self._session.add_topic(name, type_name, [offered_qos(i.qos_profile) for i in infos], len(infos),
                                    type_hash=graph_hash if graph_hash.startswith("RIHS01_") else None)
        except ValueError as exc:  # type or its interface files not installed
            self._skip(name, str(exc))
            return
        qos = adapt_request_to_offers([i.qos_profile for i in infos], self._depth)
        self._subs[name] = self._reader.create_subscription(msg_type, name, _never_called, qos, raw=True)
        self.get_logger().info(f"recording {name} [{type_name}]")

    def _take(self, topic: str, sub: Subscription, limit: int, until: float = math.inf) -> int:
        """Record up to ``limit`` messages queued on ``topic``, stopping at monotonic time ``until``; how many
        were taken."""
        session = self._session
        bounded = until != math.inf
        with sub.handle:
            for taken in range(limit):
                if bounded and time.monotonic() > until:
                    return taken
                item = sub.handle.take_message(sub.msg_type, True)
                if item is None:
                    return taken
                data, info = item
                received = info.get("received_timestamp") or time.time_ns()
                if not session.record(topic, data, received, info.get("source_timestamp") or received,
                                      info.get("publication_sequence_number")):
                    self._warn_large(topic, len(data))
        return limit

    def _warn_large(self, topic: str, size: int) -> None:
        if topic not in self._warned_large:
            self._warned_large.add(topic)
            self.get_logger().warning(
                f"not recording messages on {topic} above max_message_size {self._session.max_message_size} "
                f"bytes (got {size}); they are counted")

    def on_idle(self, until: float) -> None:
        """In a process whose loop keeps deadlines: drain in the slack the loop offers."""
        self._drain(until=until)

    def _drain(self, until_empty: bool = False, until: float | None = None) -> int:
        """Take what is queued (one history's worth per topic, or all at shutdown); stop on a write error.

        Within the time the process can spare (``until``, else node_main.spare_time: in a realtime loop
        composed with this recorder, the slack after the period's answer and before the next tick): what
        does not fit stays queued in the subscriptions' histories for the next drain."""
        if self._session.writer.closed:
            return 0
        now = time.monotonic()
        if until_empty:
            until = math.inf
        elif until is None:
            spare = spare_time()
            if spare <= 0.0 and now - self._drained_at < STARVED_S:
                return 0
            # Past STARVED_S without a drain (a loop that never leaves time to spare) the drain takes all:
            # a late tick is counted by the plant, a lost message would not be recoverable.
            until = now + spare if spare > 0.0 else math.inf
        self._drained_at = now
        total = 0
        writer = self._session.writer
        try:
            # Within a budget the chunk is closed only where the close fits (its cost grows with the messages).
            with writer.deferred_flushes() if until != math.inf else contextlib.nullcontext():
                writer.flush_if_due(until)  # a due close first, while the budget is whole: it grows with waiting
                for topic, sub in list(self._subs.items()):
                    while (n := self._take(topic, sub, self._depth, until)) == self._depth and until_empty:
                        total += n
                    total += n
            writer.flush_if_due(until)
        except RecordingIOError as exc:
            self.get_logger().error(str(exc))
            self._drain_timer.cancel()
            self.request_exit(EXIT_CALLBACK_ERROR)
        return total

    def on_shutdown(self) -> None:
        """Take what is still queued, finish the file and log the counts (once)."""
        if self._session.writer.closed:
            return
        drained = self._drain(until_empty=True)
        try:
            counts = self._session.close()
        except RecordingIOError as exc:
            self.get_logger().error(str(exc))
            self.request_exit(EXIT_CALLBACK_ERROR)
            return
        listing = ", ".join(f"{t} {n}" for t, n in counts.items()) or "no topics"
        self.get_logger().info(
            f"recorded {sum(counts.values())} messages to {self.path} ({drained} taken at shutdown): {listing}")
        lost = [(t, c) for t, c in self._session.tallies.items() if c.missed or c.before_first or c.too_large]
        if lost:
            self.get_logger().warning("not recorded: " + ", ".join(
                f"{t} {c.missed} missed, {c.before_first} before the first, {c.too_large} too large"
                for t, c in lost))
        self._reader.destroy_node()


def _never_called(_msg: object) -> None:
    """Callback of subscriptions that no executor spins (the drain timer takes their messages)."""


def main() -> None:
    # In a process of its own the recorder receives over UDP, so that stopping it cannot stall a publisher
    # (rrr3_bag.transport); inside loop_container the loop's nodes deliver in-process and keep their transport.
    profile = udp_readers_profile(os.environ, installed_share())
    if profile is not None:
        os.environ[PROFILE_VARIABLES[0]] = str(profile)
    sys.exit(run_node(RecorderNode))


if __name__ == "__main__":
    main()
