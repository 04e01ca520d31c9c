"""Salvage every complete message of a damaged MCAP recording into a new, complete file.

``python -m rrr3_bag.recover IN.mcap OUT.mcap`` (or :func:`recover`). For a recorder killed
with SIGKILL (no footer), a copy cut short, or a file with a damaged chunk.

The input is scanned record by record from the start, without trusting any index: schemas,
channels and messages are taken from the data section (inside chunks or not); whole chunks are
checked against their CRC and a damaged one is skipped; the last chunk, if cut short, gives
every message record that is complete in it (uncompressed chunks only, the recorder's kind;
such messages cannot be CRC-checked). Scanning stops at the end of the data section, at the
end of the file, or at bytes that are not an MCAP record. The output is written with
:class:`~rrr3_bag.mcap_bag.Rosbag2McapWriter` using the original schemas, channel metadata
and times, the original rosbag2 ``custom_data`` plus ``recovered_from``.
"""

from __future__ import annotations

import argparse
import io
import mmap
import struct
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, breakup_chunk

from rrr3_bag.mcap_bag import (
    FOOTER_AND_MAGIC_SIZE,
    FOOTER_PREFIX,
    MAGIC,
    METADATA_KEY,
    METADATA_NAME,
    BagWriteError,
    RecordingError,
    Rosbag2McapWriter,
    parse_qos_profiles,
)

RECORD_HEADER = struct.Struct("<BQ")  # opcode, content length
# Chunk content before its records: start, end, uncompressed size, crc, compression length.
CHUNK_FIXED = struct.Struct("<QQQII")
PARSE_ERRORS = (McapError, struct.error, UnicodeDecodeError, ValueError, IndexError)


@dataclass
class ScanReport:
    """What the scan of a damaged file found, beyond the messages themselves."""

    file_size: int = 0
    stop_offset: int = 0
    stop_reason: str = "end of data section"
    footer: bool = False
    chunks: int = 0
    damaged_chunks: int = 0
    partial_chunk_messages: int = 0
    orphan_messages: int = 0
    custom_data: dict[str, str] = field(default_factory=dict)
    ros_distro: str | None = None


def _stream(content: bytes) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(content))


def _inner_records(buf: bytes) -> Iterator[tuple[int, bytes]]:
    """Complete ``(opcode, content)`` records at the start of ``buf``, up to a cut."""
    pos = 0
    while pos + RECORD_HEADER.size <= len(buf):
        opcode, length = RECORD_HEADER.unpack_from(buf, pos)
        start = pos + RECORD_HEADER.size
        if start + length > len(buf):
            return
        yield opcode, buf[start:start + length]
        pos = start + length


def _partial_chunk_records(content: bytes) -> list[tuple[int, bytes]]:
    """Complete records of a chunk whose content is cut short (uncompressed chunks only)."""
    if len(content) < CHUNK_FIXED.size:
        return []
    *_, compression_length = CHUNK_FIXED.unpack_from(content, 0)
    records_at = CHUNK_FIXED.size + compression_length + 8  # + the records' u64 length
    if compression_length != 0 or records_at > len(content):
        return []
    return list(_inner_records(content[records_at:]))


class _Salvager:
    """Replays the salvageable records of one file into a new recording."""

    def __init__(self, dst: Path, src_name: str, file_size: int) -> None:
        self.report = ScanReport(file_size=file_size)
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._dst = dst
        self._src_name = src_name
        self._writer: Rosbag2McapWriter | None = None

    def writer(self) -> Rosbag2McapWriter:
        # Created at the first message, after the leading rosbag2 metadata record was read.
        if self._writer is None:
            custom = dict(self.report.custom_data) | {"recovered_from": self._src_name}
            self._writer = Rosbag2McapWriter(
                self._dst, custom_data=custom, ros_distro=self.report.ros_distro
            )
        return self._writer

    def metadata(self, record: Metadata) -> None:
        if record.name != METADATA_NAME or METADATA_KEY not in record.metadata:
            return
        try:
            meta = yaml.safe_load(record.metadata[METADATA_KEY])
        except yaml.YAMLError:
            return
        if isinstance(meta, dict):
            if isinstance(meta.get("custom_data"), dict):
                self.report.custom_data = {str(k): str(v) for k, v in meta["custom_data"].items()}
            if isinstance(meta.get("ros_distro"), str):
                self.report.ros_distro = meta["ros_distro"]

    def record(self, record: object) -> None:
        if isinstance(record, Schema):
            self._schemas[record.id] = record
        elif isinstance(record, Channel):
            self._channels[record.id] = record
        elif isinstance(record, Message):
            self.message(record)

    def _ensure_topic(self, channel: Channel, schema: Schema) -> None:
        writer = self.writer()
        if not writer.has_topic(channel.topic):
            writer.add_topic(
                channel.topic,
                schema.name,
                parse_qos_profiles(channel.metadata.get("offered_qos_profiles", "")),
                schema_text=schema.data.decode("utf-8"),
                schema_encoding=schema.encoding,
                type_hash=channel.metadata.get("topic_type_hash", ""),
            )

    def message(self, message: Message) -> None:
        channel = self._channels.get(message.channel_id)
        schema = self._schemas.get(channel.schema_id) if channel else None
        if channel is None or schema is None:
            self.report.orphan_messages += 1
            return
        self._ensure_topic(channel, schema)
        self.writer().write(channel.topic, message.data, message.log_time, message.publish_time)

    def close(self) -> dict[str, int]:
        """Declare the channels that kept no message too, then close; counts per topic."""
        for channel in self._channels.values():
            schema = self._schemas.get(channel.schema_id)
            if schema is not None:
                self._ensure_topic(channel, schema)
        return self.writer().close()


def _parse(opcode: int, content: bytes) -> object:
    stream = _stream(content)
    if opcode == Opcode.SCHEMA:
        return Schema.read(stream)
    if opcode == Opcode.CHANNEL:
        return Channel.read(stream)
    if opcode == Opcode.MESSAGE:
        return Message.read(stream, len(content))
    if opcode == Opcode.METADATA:
        return Metadata.read(stream)
    if opcode == Opcode.HEADER:
        return Header.read(stream)
    return None


def _scan(data: bytes | mmap.mmap, salvager: _Salvager) -> None:
    report = salvager.report
    report.footer = data[-FOOTER_AND_MAGIC_SIZE:].startswith(FOOTER_PREFIX) and (
        data[-len(MAGIC):] == MAGIC
    )
    pos = len(MAGIC)
    while True:
        report.stop_offset = pos
        if pos >= len(data):
            report.stop_reason = "end of file (no footer)"
            return
        if pos + RECORD_HEADER.size > len(data):
            report.stop_reason = "end of file inside a record header"
            return
        opcode, length = RECORD_HEADER.unpack_from(data, pos)
        start = pos + RECORD_HEADER.size
        if not (1 <= opcode <= Opcode.DATA_END or opcode >= 0x80):
            report.stop_reason = f"unreadable bytes (opcode 0x{opcode:02x})"
            return
        if start + length > len(data):
            report.stop_reason = "end of file inside a record"
            if opcode == Opcode.CHUNK:
                report.stop_reason = "end of file inside a chunk"
                for inner_op, inner in _partial_chunk_records(bytes(data[start:])):
                    item = _parse(inner_op, inner)
                    report.partial_chunk_messages += isinstance(item, Message)
                    salvager.record(item)
            return
        content = bytes(data[start:start + length])
        if opcode in (Opcode.DATA_END, Opcode.FOOTER):
            report.stop_reason = "end of data section"
            return
        try:
            _dispatch(opcode, content, salvager)
        except PARSE_ERRORS as exc:
            report.stop_reason = f"corrupt {Opcode(opcode).name} record ({exc})"
            return
        pos = start + length


def _dispatch(opcode: int, content: bytes, salvager: _Salvager) -> None:
    if opcode == Opcode.CHUNK:
        salvager.report.chunks += 1
        try:
            records = breakup_chunk(Chunk.read(_stream(content)), validate_crc=True)
        except CRCValidationError:
            salvager.report.damaged_chunks += 1
            return
        for item in records:
            salvager.record(item)
        return
    item = _parse(opcode, content)
    if isinstance(item, Metadata):
        salvager.metadata(item)
    else:
        salvager.record(item)


def salvage(src: Path | str, dst: Path | str) -> tuple[dict[str, int], ScanReport]:
    """Like :func:`recover`, also returning the :class:`ScanReport`."""
    src_path, dst_path = Path(src), Path(dst)
    if not src_path.is_file():
        raise RecordingError(f"recording not found: {src_path}")
    if dst_path.resolve() == src_path.resolve():
        raise RecordingError("recover needs an output path different from its input")
    if dst_path.exists():
        raise BagWriteError(f"output {dst_path} already exists (refusing to overwrite)")
    size = src_path.stat().st_size
    with open(src_path, "rb") as f:
        if size < len(MAGIC) or f.read(len(MAGIC)) != MAGIC:
            raise RecordingError(f"{src_path} is not an MCAP file (no MCAP magic at its start)")
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
            salvager = _Salvager(dst_path, src_path.name, size)
            _scan(data, salvager)
    counts = salvager.close()
    return counts, salvager.report


def recover(src: Path | str, dst: Path | str) -> dict[str, int]:
    """Write every complete message of ``src`` to the new recording ``dst``; counts per topic."""
    return salvage(src, dst)[0]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m rrr3_bag.recover",
        description="Salvage the complete messages of a damaged or unfinished MCAP recording.",
    )
    parser.add_argument("input", type=Path, help="damaged recording (.mcap)")
    parser.add_argument("output", type=Path, help="new recording to write (.mcap, must not exist)")
    args = parser.parse_args(argv)
    try:
        counts, report = salvage(args.input, args.output)
    except (RecordingError, BagWriteError) as exc:
        print(f"recover: error: {exc}", file=sys.stderr)
        return 2
    if report.stop_reason == "end of data section":
        print(f"{args.input}: read to the end of its data section")
    else:
        print(f"{args.input}: scan stopped at byte {report.stop_offset} of {report.file_size} "
              f"({report.stop_reason})")
    print(f"chunks: {report.chunks - report.damaged_chunks} intact, "
          f"{report.damaged_chunks} damaged and skipped; "
          f"{report.partial_chunk_messages} messages from a cut chunk; "
          f"{report.orphan_messages} without channel")
    for topic, count in counts.items():
        print(f"  {topic}: {count}")
    print(f"wrote {args.output} ({sum(counts.values())} messages)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
