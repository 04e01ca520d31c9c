"""MCAP recordings in rosbag2's (Jazzy) format: a writer for raw CDR messages, and a reader.

No rclpy. What the writer puts in the file, as rosbag2_storage_mcap does:

* header profile ``ros2``; one schema per message type, encoding ``ros2msg``, the complete
  definition from :mod:`rrr3_bag.ros_schema`; one channel per topic, message encoding
  ``cdr``, channel metadata ``offered_qos_profiles`` (the publishers' QoS as rosbag2's YAML) and
  ``topic_type_hash`` (RIHS01);
* a metadata record ``rosbag2`` with key ``serialized_metadata`` (rosbag2's BagMetadata YAML,
  version 9) once at open and once, with the final counts, times and ``custom_data``, at close;
* uncompressed chunks, then on close the summary (schemas, channels, statistics, indexes) and
  the footer. Unlike rosbag2 the chunks and the summary carry a CRC, so damage is detected, not
  decoded.

Flush bound: a chunk is closed and handed to the OS when it holds ``chunk_size`` bytes of
message data or when its first message is ``flush_period_s`` old (checked on every ``write`` and
on every ``flush_if_due`` call). A writer killed with SIGKILL therefore loses only the open chunk:
fewer than ``chunk_size`` bytes plus one message, received within the last ``flush_period_s``
(plus the interval between ``flush_if_due`` calls when messages stop arriving). A writer whose owner
has a time budget (a recorder in a realtime loop's process) writes within ``deferred_flushes()`` and
closes the chunk with ``flush_if_due(until)`` only when the close fits before ``until``; the bound then
grows to at most ``LATE_FACTOR`` times both figures. The file then
has no footer; :mod:`rrr3_bag.recover` rebuilds a complete file from the rest. A failed write
(disk full) raises :class:`RecordingIOError` and leaves the file in that same recoverable state.

The reader (:func:`open_recording`) is rosbags' AnyReader for indexing and decoding, plus the
mcap library's reader for what AnyReader does not expose (publish times, channel metadata, the
rosbag2 metadata record).
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import struct
import sys
import time
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, NamedTuple, Self

import mcap
import yaml
from mcap.reader import SeekingReader
from mcap.records import Channel, Schema
from mcap.stream_reader import CRCValidationError
from mcap.writer import CompressionType, IndexType, Writer
from rosbags.highlevel import AnyReader

from rrr3_bag import ros_schema

PROFILE = "ros2"
MESSAGE_ENCODING = "cdr"
STORAGE_IDENTIFIER = "mcap"
METADATA_NAME = "rosbag2"
METADATA_KEY = "serialized_metadata"
BAG_METADATA_VERSION = 9
LIBRARY = f"rrr3 rosbag2-mcap (mcap-python {getattr(mcap, '__version__', '?')})"
MAGIC = b"\x89MCAP0\r\n"
# Footer record: opcode 0x02, content length 20, then the magic.
FOOTER_PREFIX = b"\x02" + struct.pack("<Q", 20)
FOOTER_AND_MAGIC_SIZE = 1 + 8 + 20 + len(MAGIC)
FOOTER_FIELDS = struct.Struct("<QQI")  # summary start, summary offset start, summary CRC
INFINITE_NS = 2**63 - 1  # RMW_DURATION_INFINITE and rosbag2's "no message yet" start time
CHUNK_SIZE = 1024 * 1024
LATE_FACTOR = 4  # a chunk whose close was deferred this many times its bound is closed whatever the budget
FLUSH_PERIOD_S = 0.5
HISTORY = ("system_default", "keep_last", "keep_all", "unknown")
RELIABILITY = ("system_default", "reliable", "best_effort", "unknown", "best_available")
DURABILITY = ("system_default", "transient_local", "volatile", "unknown", "best_available")
LIVELINESS = (
    "system_default", "automatic", "manual_by_node", "manual_by_topic", "unknown",
    "best_available",
)
RECOVER_HINT = "python -m rrr3_bag.recover"


class BagWriteError(ValueError):
    """The writer was asked for something it cannot record (bad path, topic, time, state)."""


class RecordingError(ValueError):
    """A recording cannot be read: missing, not MCAP, truncated, corrupt."""


class MissingTopicError(RecordingError):
    """The recording has no such topic."""


class RecordingIOError(BagWriteError):
    """The file could not be written (disk full, file size limit, I/O error); what was flushed stays."""


class ClosesOnExit:
    """``with obj:`` closes it: the one context-manager protocol of the writer and the reader."""

    def close(self) -> object:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


# --- QoS profiles in rosbag2's YAML ------------------------------------------------------------


@dataclass(frozen=True)
class OfferedQos:
    """One publisher's QoS offer as rosbag2 stores it (policy names as rmw spells them)."""

    history: str = "keep_last"
    depth: int = 10
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline_ns: int = INFINITE_NS
    lifespan_ns: int = INFINITE_NS
    liveliness: str = "automatic"
    liveliness_lease_duration_ns: int = INFINITE_NS
    avoid_ros_namespace_conventions: bool = False

    def __post_init__(self) -> None:
        for name, allowed in (
            ("history", HISTORY), ("reliability", RELIABILITY),
            ("durability", DURABILITY), ("liveliness", LIVELINESS),
        ):
            if getattr(self, name) not in allowed:
                raise BagWriteError(
                    f"QoS {name} {getattr(self, name)!r} is not one of {', '.join(allowed)}"
                )
        for name in ("depth", "deadline_ns", "lifespan_ns", "liveliness_lease_duration_ns"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise BagWriteError(f"QoS {name} must be an int >= 0, got {value!r}")

    def to_yaml_dict(self) -> dict[str, object]:
        return {
            "history": self.history,
            "depth": self.depth,
            "reliability": self.reliability,
            "durability": self.durability,
            "deadline": _rmw_time(self.deadline_ns),
            "lifespan": _rmw_time(self.lifespan_ns),
            "liveliness": self.liveliness,
            "liveliness_lease_duration": _rmw_time(self.liveliness_lease_duration_ns),
            "avoid_ros_namespace_conventions": self.avoid_ros_namespace_conventions,
        }


def _rmw_time(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_profiles_yaml(profiles: Sequence[OfferedQos]) -> str:
    """The ``offered_qos_profiles`` channel metadata, as rosbag2 Jazzy writes it."""
    return emit_yaml([p.to_yaml_dict() for p in profiles])


def _policy_name(value: object, names: Sequence[str], what: str) -> str:
    # Bags older than metadata version 9 stored the policies as rmw enum integers.
    if isinstance(value, int) and not isinstance(value, bool) and 0 <= value < len(names):
        return names[value]
    if isinstance(value, str) and value in names:
        return value
    raise RecordingError(f"offered_qos_profiles: unknown {what} {value!r}")


def _duration_ns(value: object) -> int:
    if not isinstance(value, dict) or not {"sec", "nsec"} <= value.keys():
        raise RecordingError(f"offered_qos_profiles: duration {value!r} has no sec/nsec")
    return min(int(value["sec"]) * 1_000_000_000 + int(value["nsec"]), INFINITE_NS)


def parse_qos_profiles(text: str) -> list[OfferedQos]:
    """Inverse of :func:`qos_profiles_yaml` (also reads rosbag2's pre-Jazzy integer enums)."""
    if not text.strip():
        return []
    try:
        items = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise RecordingError(f"offered_qos_profiles is not YAML: {exc}") from None
    if not isinstance(items, list):
        raise RecordingError("offered_qos_profiles is not a YAML list")
    out = []
    for item in items:
        if not isinstance(item, dict):
            raise RecordingError(f"offered_qos_profiles entry {item!r} is not a mapping")
        try:
            out.append(OfferedQos(
                history=_policy_name(item["history"], HISTORY, "history"),
                depth=int(item["depth"]),
                reliability=_policy_name(item["reliability"], RELIABILITY, "reliability"),
                durability=_policy_name(item["durability"], DURABILITY, "durability"),
                deadline_ns=_duration_ns(item["deadline"]),
                lifespan_ns=_duration_ns(item["lifespan"]),
                liveliness=_policy_name(item["liveliness"], LIVELINESS, "liveliness"),
                liveliness_lease_duration_ns=_duration_ns(item["liveliness_lease_duration"]),
                avoid_ros_namespace_conventions=bool(item["avoid_ros_namespace_conventions"]),
            ))
        except KeyError as exc:
            raise RecordingError(f"offered_qos_profiles entry lacks {exc}") from None
    return out


# --- yaml-cpp style block YAML -----------------------------------------------------------------

_PLAIN = re.compile(r"[A-Za-z_/][A-Za-z0-9_/.\-]*")
_YAML_SPECIAL = frozenset(
    {"true", "false", "yes", "no", "on", "off", "null", "y", "n", "~"}
)


def _scalar(value: object) -> str:
    if value is None:
        return "~"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    text = str(value)
    if _PLAIN.fullmatch(text) and text.lower() not in _YAML_SPECIAL:
        return text
    return json.dumps(text)  # a YAML double-quoted scalar; "" for the empty string


def _block(value: dict | list, indent: int) -> list[str]:
    pad = " " * indent
    lines: list[str] = []
    if isinstance(value, dict):
        for key, item in value.items():
            if isinstance(item, dict | list) and item:
                lines.append(f"{pad}{key}:")
                lines += _block(item, indent + 2)
            elif isinstance(item, list):
                lines += [f"{pad}{key}:", f"{pad}  []"]  # yaml-cpp puts an empty list below
            else:
                lines.append(f"{pad}{key}: {_scalar(item)}")
        return lines
    for item in value:
        if isinstance(item, dict | list) and item:
            sub = _block(item, indent + 2)
            lines.append(f"{pad}- {sub[0][indent + 2:]}")
            lines += sub[1:]
        else:
            lines.append(f"{pad}- {_scalar(item)}")
    return lines


def emit_yaml(value: dict | list) -> str:
    """Block YAML laid out as yaml-cpp's ``YAML::Dump`` does (no trailing newline)."""
    if not value:
        return "[]" if isinstance(value, list) else "{}"
    return "\n".join(_block(value, 0))


# --- writer ------------------------------------------------------------------------------------


@dataclass
class _Topic:
    name: str
    type_name: str
    qos: tuple[OfferedQos, ...]
    type_hash: str
    channel_id: int
    count: int = 0


@dataclass
class _Span:
    """Log-time range of the messages written so far."""

    first_ns: int = INFINITE_NS
    last_ns: int = 0
    count: int = 0

    def add(self, t_ns: int) -> None:
        self.first_ns = min(self.first_ns, t_ns)
        self.last_ns = max(self.last_ns, t_ns)
        self.count += 1

    @property
    def duration_ns(self) -> int:
        return self.last_ns - self.first_ns if self.count else 0


@dataclass
class _OpenChunk:
    bytes: int = 0
    messages: int = 0
    since: float | None = None  # clock time of its first message


class Rosbag2McapWriter(ClosesOnExit):
    """Write raw CDR messages to ``path`` (``*.mcap``) as a rosbag2 MCAP recording.

    ``add_topic`` before the first ``write`` on a topic; ``close`` (or leaving a ``with`` block)
    writes the final metadata, the summary and the footer and returns the per-topic counts.
    See the module docstring for the flush bound set by ``chunk_size`` and ``flush_period_s``.
    """

    def __init__(
        self,
        path: Path | str,
        *,
        chunk_size: int = CHUNK_SIZE,
        flush_period_s: float = FLUSH_PERIOD_S,
        custom_data: Mapping[str, str] | None = None,
        ros_distro: str | None = None,
        overwrite: bool = False,
        prefixes: Sequence[Path] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.path = Path(path)
        if self.path.suffix != ".mcap":
            raise BagWriteError(f"recording path must end in .mcap, got {self.path}")
        if chunk_size < 1:
            raise BagWriteError(f"chunk_size must be >= 1 byte, got {chunk_size}")
        if not flush_period_s > 0.0:
            raise BagWriteError(f"flush_period_s must be > 0 s, got {flush_period_s}")
        if self.path.exists() and not overwrite:
            raise BagWriteError(f"recording {self.path} already exists (refusing to overwrite)")
        self.chunk_size = int(chunk_size)
        self.flush_period_s = float(flush_period_s)
        self._custom = {str(k): str(v) for k, v in (custom_data or {}).items()}
        # The wheels set no ROS_DISTRO; they are Jazzy, which rosbag2 would have written.
        self._distro = os.environ.get("ROS_DISTRO", "jazzy") if ros_distro is None else ros_distro
        self._prefixes = prefixes
        self._clock = clock
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._span = _Span()
        self._chunk = _OpenChunk()
        self._deferring = False
        self._close_s_per_message = 1e-6  # what closing a chunk took per message, last time
        self._closed = False
        if not self.path.parent.is_dir():
            raise BagWriteError(f"cannot create recording {self.path}: folder {self.path.parent} does not exist")
        try:
            self._file: BinaryIO = open(self.path, "wb")
        except OSError as exc:
            raise BagWriteError(f"cannot create recording {self.path}: {exc.strerror}") from exc
        # Chunks are closed by this class (size or age), never by the library on its own.
        self._writer = Writer(
            self._file,
            chunk_size=sys.maxsize,
            compression=CompressionType.NONE,
            index_types=IndexType.ALL,
            enable_crcs=True,
        )
        with self._io():
            self._writer.start(profile=PROFILE, library=LIBRARY)
            self._write_metadata()
            self._file.flush()

    @contextmanager
    def _io(self) -> Iterator[None]:
        """A failed write (disk full, RLIMIT_FSIZE, I/O error) ends the recording as it stands on disk.

        The file is closed without a footer: its complete chunks stay recoverable.
        """
        try:
            yield
        except OSError as exc:
            self._closed = True
            with suppress(OSError):
                self._file.close()
            raise RecordingIOError(
                f"cannot write recording {self.path}: {exc.strerror or exc}; the chunks already on disk "
                f"can be salvaged with `{RECOVER_HINT} {self.path} OUT.mcap`"
            ) from None

    # rosbag2 registers a topic once; a second call with the same type is a no-op.
    def add_topic(
        self,
        name: str,
        type_name: str,
        qos: Sequence[OfferedQos] = (),
        *,
        schema_text: str | None = None,
        schema_encoding: str = ros_schema.SCHEMA_ENCODING,
        type_hash: str | None = None,
    ) -> None:
        """Declare topic ``name`` of ``type_name`` offered with ``qos`` (one per publisher).

        The schema (``ros2msg``) and type hash come from the installed interface files unless
        given (``recover`` passes the original file's).
        """
        self._check_open()
        if not name.startswith("/"):
            raise BagWriteError(f"topic name must be fully qualified (start with '/'): {name!r}")
        full_type = ros_schema.full_type_name(type_name)
        known = self._topics.get(name)
        if known is not None:
            if known.type_name != full_type:
                raise BagWriteError(
                    f"topic {name} is already recorded as {known.type_name}, not {full_type}"
                )
            return
        if full_type not in self._schemas:
            text = schema_text
            if text is None:
                text = ros_schema.ros2msg_schema(full_type, self._prefixes)
            self._schemas[full_type] = self._writer.register_schema(
                full_type, schema_encoding, text.encode("utf-8")
            )
        if type_hash is None:
            type_hash = ros_schema.type_hash(full_type, self._prefixes)
        profiles = tuple(qos)
        channel_id = self._writer.register_channel(
            name,
            MESSAGE_ENCODING,
            self._schemas[full_type],
            {"offered_qos_profiles": qos_profiles_yaml(profiles), "topic_type_hash": type_hash},
        )
        self._topics[name] = _Topic(name, full_type, profiles, type_hash, channel_id)

    def has_topic(self, name: str) -> bool:
        return name in self._topics

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        """Append one serialized message; ``log_time_ns`` is the receive time."""
        self._check_open()
        entry = self._topics.get(topic)
        if entry is None:
            raise BagWriteError(f"write on {topic!r} before add_topic")
        for what, t in (("log_time_ns", log_time_ns), ("publish_time_ns", publish_time_ns)):
            if not isinstance(t, int) or not 0 <= t < 2**64:
                raise BagWriteError(f"{what} must be an int in [0, 2**64), got {t!r}")
        self._writer.add_message(
            entry.channel_id, log_time=log_time_ns, data=bytes(data), publish_time=publish_time_ns
        )
        entry.count += 1
        self._span.add(log_time_ns)
        chunk = self._chunk
        if chunk.since is None:
            chunk.since = self._clock()
        chunk.bytes += len(data)
        chunk.messages += 1
        if not self._deferring:
            self.flush_if_due()

    @contextmanager
    def deferred_flushes(self) -> Iterator[None]:
        """Within the block ``write`` does not close the chunk: the caller does, with ``flush_if_due(until)``."""
        self._deferring = True
        try:
            yield
        finally:
            self._deferring = False

    def flush_cost_s(self) -> float:
        """About how long closing the open chunk takes (from the last close, per message)."""
        return self._chunk.messages * self._close_s_per_message

    def flush_if_due(self, until: float = math.inf) -> bool:
        """Close the open chunk if it holds ``chunk_size`` bytes or its first message is ``flush_period_s``
        old, and the close fits before monotonic time ``until`` (else, at ``LATE_FACTOR`` times either
        bound, anyway); True if done."""
        chunk = self._chunk
        if self._closed or chunk.since is None:
            return False
        full, age = chunk.bytes / self.chunk_size, (self._clock() - chunk.since) / self.flush_period_s
        if max(full, age) < 1.0:
            return False
        if max(full, age) < LATE_FACTOR and time.monotonic() + self.flush_cost_s() > until:
            return False
        self.flush()
        return True

    def flush(self) -> None:
        """Close the open chunk and hand everything written so far to the OS."""
        self._check_open()
        start, messages = time.perf_counter(), self._chunk.messages
        with self._io():
            self._writer.flush()
        if messages:
            self._close_s_per_message = (time.perf_counter() - start) / messages
        self._chunk = _OpenChunk()

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic, in the order the topics were added."""
        return {name: t.count for name, t in self._topics.items()}

    @property
    def message_count(self) -> int:
        return self._span.count

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> dict[str, int]:
        """Final metadata, summary and footer; returns :attr:`counts`. Safe to call twice."""
        if not self._closed:
            with self._io():
                self._writer.flush()
                self._write_metadata()
                self._writer.finish()
                self._file.close()
            self._closed = True
        return self.counts

    def set_custom_data(self, items: Mapping[str, str]) -> None:
        """Add or replace ``custom_data`` entries; they go into the final metadata at close."""
        self._custom.update({str(k): str(v) for k, v in items.items()})

    def _check_open(self) -> None:
        if self._closed:
            raise BagWriteError(f"recording {self.path} is already closed")

    def _write_metadata(self) -> None:
        self._writer.add_metadata(METADATA_NAME, {METADATA_KEY: self.bag_metadata_yaml()})

    def bag_metadata_yaml(self) -> str:
        """rosbag2's ``serialized_metadata`` (BagMetadata version 9) for the file as it stands."""
        span = self._span
        file_name = self.path.name
        topics = [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.type_name,
                    "serialization_format": MESSAGE_ENCODING,
                    "offered_qos_profiles": [q.to_yaml_dict() for q in t.qos],
                    "type_description_hash": t.type_hash,
                },
                "message_count": t.count,
            }
            for t in self._topics.values()
        ]
        return emit_yaml({
            "version": BAG_METADATA_VERSION,
            "storage_identifier": STORAGE_IDENTIFIER,
            "duration": {"nanoseconds": span.duration_ns},
            "starting_time": {"nanoseconds_since_epoch": span.first_ns},
            "message_count": span.count,
            "topics_with_message_count": topics,
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [file_name],
            "files": [{
                "path": file_name,
                "starting_time": {"nanoseconds_since_epoch": span.first_ns},
                "duration": {"nanoseconds": span.duration_ns},
                "message_count": span.count,
            }],
            "custom_data": dict(sorted(self._custom.items())) or None,
            "ros_distro": self._distro,
        })


# --- reader ------------------------------------------------------------------------------------


class RawMessage(NamedTuple):
    topic: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes


def _recover_hint(path: Path) -> str:
    return f"salvage it with `{RECOVER_HINT} {path} {path.with_name(path.stem + '_recovered.mcap')}`"


def check_mcap_file(path: Path) -> None:
    """RecordingError unless ``path`` is an MCAP file with both magics, a footer and an intact summary."""
    if not path.exists():
        raise RecordingError(f"recording not found: {path}")
    if not path.is_file():
        raise RecordingError(f"recording {path} is not a file")
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(len(MAGIC))
        if head != MAGIC:
            what = "is empty" if size == 0 else "does not start with the MCAP magic"
            raise RecordingError(f"{path} is not an MCAP file: it {what}")
        if size < len(MAGIC) + FOOTER_AND_MAGIC_SIZE:
            raise RecordingError(f"{path} is truncated ({size} bytes, no footer); {_recover_hint(path)}")
        f.seek(-FOOTER_AND_MAGIC_SIZE, io.SEEK_END)
        tail = f.read()
        if tail[-len(MAGIC):] != MAGIC or not tail.startswith(FOOTER_PREFIX):
            raise RecordingError(
                f"{path} is truncated (no MCAP footer: the writer was killed or the copy is "
                f"incomplete); {_recover_hint(path)}"
            )
        summary_start, _offsets, crc = FOOTER_FIELDS.unpack_from(tail, len(FOOTER_PREFIX))
        footer_start = size - FOOTER_AND_MAGIC_SIZE
        if not len(MAGIC) <= summary_start <= footer_start:
            raise RecordingError(f"{path} is corrupt: its footer points outside the file; {_recover_hint(path)}")
        if crc and summary_start:
            # The footer's CRC covers the summary and the footer up to the CRC itself (MCAP spec);
            # neither mcap's nor rosbags' reader checks it, and a damaged schema there decodes wrongly.
            f.seek(summary_start)
            covered = f.read(footer_start - summary_start) + tail[:len(FOOTER_PREFIX) + 16]
            if zlib.crc32(covered) != crc:
                raise RecordingError(
                    f"{path} is corrupt: its summary section fails its CRC; {_recover_hint(path)}")


class Recording(ClosesOnExit):
    """A complete rosbag2 MCAP recording opened for reading (see :func:`open_recording`).

    rosbags' AnyReader indexes the file and decodes messages with the definitions stored in it; the
    mcap reader gives what AnyReader does not expose: publish times, channel metadata (QoS offers,
    type hashes) and the rosbag2 metadata record. Any failure of either on a damaged file is a
    RecordingError naming the file.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        check_mcap_file(path)
        self._file = open(path, "rb")
        try:
            with self._reading():
                self._mcap = SeekingReader(self._file, validate_crcs=True)
                header = self._mcap.get_header()
                summary = self._mcap.get_summary()
                if header.profile != PROFILE:
                    raise RecordingError(f"{path} has MCAP profile {header.profile!r}, not {PROFILE!r}")
                if summary is None or summary.statistics is None:
                    raise RecordingError(f"{path} has no summary statistics; {_recover_hint(path)}")
                self._any = AnyReader([path])
                self._any.open()
        except BaseException:
            self._file.close()
            raise
        self._channels: dict[int, Channel] = dict(summary.channels)
        self._schemas: dict[int, Schema] = dict(summary.schemas)
        self._counts = dict(summary.statistics.channel_message_counts)
        self._connections = {c.topic: c for c in self._any.connections}

    @contextmanager
    def _reading(self) -> Iterator[None]:
        """Every failure of the reading libraries on this file becomes one RecordingError line."""
        try:
            yield
        except RecordingError:
            raise
        except CRCValidationError as exc:
            raise RecordingError(f"{self.path} is corrupt: {_one_line(exc)}") from None
        except Exception as exc:  # the file is untrusted input: whatever a library trips on, name the file
            raise RecordingError(
                f"{self.path} is corrupt or undecodable ({type(exc).__name__}: {_one_line(exc)})") from None

    def topics(self) -> dict[str, str]:
        """Topic name -> message type (``package/msg/Type``)."""
        return {
            c.topic: self._schemas[c.schema_id].name if c.schema_id in self._schemas else ""
            for c in self._channels.values()
        }

    def _channel_ids(self, topic: str) -> list[int]:
        ids = [cid for cid, c in self._channels.items() if c.topic == topic]
        if not ids:
            present = ", ".join(sorted(self.topics())) or "no topics"
            raise MissingTopicError(f"topic {topic!r} is not in {self.path} (it has: {present})")
        return ids

    def count(self, topic: str) -> int:
        """Number of messages recorded on ``topic``."""
        return sum(self._counts.get(cid, 0) for cid in self._channel_ids(topic))

    def counts(self) -> dict[str, int]:
        return {topic: self.count(topic) for topic in self.topics()}

    @property
    def message_count(self) -> int:
        return sum(self._counts.values())

    def _channel(self, topic: str) -> Channel:
        return self._channels[self._channel_ids(topic)[0]]

    def offered_qos(self, topic: str) -> list[OfferedQos]:
        """The publishers' QoS offers recorded for ``topic``."""
        return parse_qos_profiles(self._channel(topic).metadata.get("offered_qos_profiles", ""))

    def type_hash(self, topic: str) -> str:
        return self._channel(topic).metadata.get("topic_type_hash", "")

    def schema_text(self, topic: str) -> str:
        with self._reading():
            return self._schemas[self._channel(topic).schema_id].data.decode("utf-8")

    def bag_metadata(self) -> dict[str, Any]:
        """The last ``rosbag2`` metadata record, parsed (rosbag2's BagMetadata fields)."""
        found: Any = None
        with self._reading():
            for record in self._mcap.iter_metadata():
                if record.name == METADATA_NAME and METADATA_KEY in record.metadata:
                    found = yaml.safe_load(record.metadata[METADATA_KEY])
        if not isinstance(found, dict):
            raise RecordingError(f"{self.path} has no rosbag2 metadata record")
        return found

    def custom_data(self) -> dict[str, str]:
        """rosbag2's ``custom_data`` (what the recorder was given, and its loss accounting)."""
        custom = self.bag_metadata().get("custom_data")
        return {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {}

    def decoded(self, topics: Sequence[str]) -> Iterator[tuple[str, int, Any]]:
        """``(topic, log_time_ns, decoded message)`` of all ``topics`` in one pass, in log-time order.

        The fast path for analysis (rosbags reads and decodes; no publish time).
        """
        for topic in topics:
            self._channel_ids(topic)
        connections = [self._connections[t] for t in topics]
        with self._reading():
            for conn, log_ns, raw in self._any.messages(connections=connections):
                yield conn.topic, log_ns, self._any.deserialize(raw, conn.msgtype)

    def messages(self, topic: str) -> Iterator[tuple[int, int, Any]]:
        """``(log_time_ns, publish_time_ns, decoded message)`` on ``topic`` in log-time order."""
        msgtype = self._connections[topic].msgtype if topic in self._connections else ""
        for raw in self.raw_messages([topic]):
            with self._reading():
                msg = self._any.deserialize(raw.data, msgtype)
            yield raw.log_time_ns, raw.publish_time_ns, msg

    def raw_messages(self, topics: Sequence[str] | None = None) -> Iterator[RawMessage]:
        """All messages (or those on ``topics``) undecoded, in log-time order."""
        for topic in topics or ():
            self._channel_ids(topic)
        selected = list(topics) if topics else None
        with self._reading():
            for _schema, channel, message in self._mcap.iter_messages(topics=selected):
                yield RawMessage(channel.topic, message.log_time, message.publish_time, message.data)

    def close(self) -> None:
        with suppress(Exception):
            self._any.close()
        self._file.close()


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def open_recording(path: Path | str) -> Recording:
    """Open a complete recording; RecordingError says what is wrong with an unusable one."""
    return Recording(Path(path))
