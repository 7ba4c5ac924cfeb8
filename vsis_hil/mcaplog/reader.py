"""Read bench MCAP logs, complete or cut off by a killed writer.

A complete MCAP file ends with a summary, a footer and the magic bytes; a file whose writer was
killed ends somewhere inside a record. :class:`McapLog` first walks the top-level record headers
(opcode and length, 9 bytes each, no decoding) to find the end of the last complete record, then
hands exactly that prefix to the ``mcap`` package's :class:`mcap.stream_reader.StreamReader`. So a
truncated file yields every record before the cut (every chunk the logger closed, and the
metadata written at start) and stops cleanly, and a complete file reads the same way.

Helpers: :func:`read_topics`, :func:`iter_messages`, :func:`iter_decoded`, :func:`raw_frames`,
:func:`read_metadata`. Errors are :class:`vsis_hil.errors.InputFileError` naming the file.
"""

from __future__ import annotations

import json
import os
import struct
from dataclasses import dataclass, field
from typing import IO, Any, Iterable, Iterator

from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader

from vsis_hil.errors import InputFileError
from vsis_hil.mcaplog.schemas import RAW_FRAME_SCHEMA_NAME

__all__ = [
    "McapLog",
    "LogMessage",
    "TopicSummary",
    "read_topics",
    "iter_messages",
    "iter_decoded",
    "raw_frames",
    "read_metadata",
]

MAGIC = b"\x89MCAP0\r\n"
_HEADER = struct.Struct("<BQ")


class LogMessage:
    """One logged message: topic, times (ns, Unix epoch), sequence and its JSON record."""

    __slots__ = ("topic", "log_time_ns", "publish_time_ns", "sequence", "payload",
                 "schema_name", "_data")

    def __init__(self, topic: str, log_time_ns: int, publish_time_ns: int, sequence: int,
                 payload: bytes, schema_name: str) -> None:
        self.topic = topic
        self.log_time_ns = log_time_ns
        self.publish_time_ns = publish_time_ns
        self.sequence = sequence
        self.payload = payload
        self.schema_name = schema_name
        self._data: Any = None

    @property
    def data(self) -> dict[str, Any]:
        """The record, decoded from JSON on first access."""
        if self._data is None:
            self._data = json.loads(self.payload)
        return self._data

    def __repr__(self) -> str:
        return (f"LogMessage({self.topic!r}, log_time_ns={self.log_time_ns}, "
                f"sequence={self.sequence})")


@dataclass
class TopicSummary:
    """Messages of one topic: count, first and last log time (ns), schema."""

    topic: str
    schema_name: str
    count: int = 0
    first_log_time_ns: int | None = None
    last_log_time_ns: int | None = None
    schema: dict[str, Any] = field(default_factory=dict)

    @property
    def rate_hz(self) -> float | None:
        """Mean message rate between the first and the last message."""
        if self.count < 2 or self.last_log_time_ns == self.first_log_time_ns:
            return None
        return (self.count - 1) / ((self.last_log_time_ns - self.first_log_time_ns) * 1e-9)


class _Prefix:
    """A read-only view of the first ``limit`` bytes of a binary file."""

    def __init__(self, stream: IO[bytes], limit: int) -> None:
        self._stream = stream
        self._left = limit

    def read(self, size: int = -1) -> bytes:
        if size < 0 or size > self._left:
            size = self._left
        data = self._stream.read(size)
        self._left -= len(data)
        return data


class McapLog:
    """An MCAP log opened for reading; works on complete and on truncated files.

    Attributes
    ----------
    path : str
    file_bytes : int
        Size of the file.
    recovered_bytes : int
        Bytes up to the end of the last complete record (``file_bytes`` for a complete file).
    complete : bool
        The file ends with a footer and the closing magic.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = os.fspath(path)
        try:
            with open(self.path, "rb") as f:
                self.file_bytes = os.fstat(f.fileno()).st_size
                self.complete, self.recovered_bytes = self._scan(f)
        except OSError as err:
            raise InputFileError(f"{self.path}: cannot read: {err.strerror or err}") from err

    @property
    def truncated(self) -> bool:
        """The file has no footer: its writer was killed (or is still writing)."""
        return not self.complete

    def _scan(self, f: IO[bytes]) -> tuple[bool, int]:
        head = f.read(len(MAGIC))
        if head != MAGIC[: len(head)]:
            raise InputFileError(f"{self.path}: not an MCAP file (bad magic {head!r})")
        if len(head) < len(MAGIC):
            return False, 0
        pos = end = len(MAGIC)
        size = self.file_bytes
        while pos + _HEADER.size <= size:
            f.seek(pos)
            opcode, length = _HEADER.unpack(f.read(_HEADER.size))
            record_end = pos + _HEADER.size + length
            if record_end > size:
                break
            end = record_end
            if opcode == Opcode.FOOTER:
                f.seek(record_end)
                if f.read(len(MAGIC)) == MAGIC:
                    return True, end + len(MAGIC)
                return False, end
            pos = record_end
        return False, end

    def records(self, emit_chunks: bool = False) -> Iterator[Any]:
        """Every record of the readable part in file order (chunks opened unless
        ``emit_chunks``), as ``mcap.records`` objects."""
        limit = self.file_bytes if self.complete else self.recovered_bytes
        if limit < len(MAGIC):
            return
        with open(self.path, "rb") as f:
            reader = StreamReader(_Prefix(f, limit), emit_chunks=emit_chunks,
                                  validate_crcs=True, record_size_limit=None)
            it = reader.records
            while True:
                try:
                    record = next(it)
                except StopIteration:
                    return
                except EndOfFile:
                    if self.complete:
                        raise InputFileError(f"{self.path}: ends inside a record although it "
                                             f"has a footer") from None
                    return  # the cut: everything before it has been read
                except (CRCValidationError, McapError, struct.error, ValueError) as err:
                    raise InputFileError(f"{self.path}: corrupt record: {err}") from err
                yield record

    def messages(self, topic_prefix: str = "", topics: Iterable[str] | None = None
                 ) -> Iterator[LogMessage]:
        """Messages in file order whose topic starts with ``topic_prefix`` (and, if given, is
        one of ``topics``)."""
        wanted = set(topics) if topics is not None else None
        channels: dict[int, tuple[str, str]] = {}
        schema_names: dict[int, str] = {}
        for record in self.records():
            if isinstance(record, Message):
                ch = channels.get(record.channel_id)
                if ch is None:
                    raise InputFileError(f"{self.path}: message on unknown channel "
                                         f"{record.channel_id}")
                topic, schema_name = ch
                if not topic.startswith(topic_prefix) or (wanted is not None
                                                          and topic not in wanted):
                    continue
                yield LogMessage(topic, record.log_time, record.publish_time, record.sequence,
                                 record.data, schema_name)
            elif isinstance(record, Channel):
                channels[record.id] = (record.topic, schema_names.get(record.schema_id, ""))
            elif isinstance(record, Schema):
                schema_names[record.id] = record.name

    def metadata(self) -> dict[str, dict[str, str]]:
        """Metadata records by name (a later record of the same name wins)."""
        return {r.name: dict(r.metadata) for r in self.records(emit_chunks=True)
                if isinstance(r, Metadata)}

    def topics(self) -> dict[str, TopicSummary]:
        """Per topic: message count, first/last log time and schema, in order of appearance."""
        out: dict[str, TopicSummary] = {}
        by_channel: dict[int, TopicSummary] = {}
        schemas: dict[int, Schema] = {}
        for record in self.records():
            if isinstance(record, Message):
                summary = by_channel[record.channel_id]
                t = record.log_time
                if summary.count == 0:
                    summary.first_log_time_ns = summary.last_log_time_ns = t
                else:
                    if t < summary.first_log_time_ns:
                        summary.first_log_time_ns = t
                    if t > summary.last_log_time_ns:
                        summary.last_log_time_ns = t
                summary.count += 1
            elif isinstance(record, Channel):
                if record.topic not in out:
                    schema = schemas.get(record.schema_id)
                    out[record.topic] = TopicSummary(
                        record.topic, schema.name if schema else "",
                        schema=_schema_dict(schema))
                by_channel[record.id] = out[record.topic]
            elif isinstance(record, Schema):
                schemas[record.id] = record
        return out


def _schema_dict(schema: Schema | None) -> dict[str, Any]:
    if schema is None or not schema.data:
        return {}
    try:
        return json.loads(schema.data)
    except ValueError:
        return {}


def read_topics(path: str | os.PathLike) -> dict[str, TopicSummary]:
    """``{topic: TopicSummary}`` of a log (truncated files: of the recovered part)."""
    return McapLog(path).topics()


def read_metadata(path: str | os.PathLike) -> dict[str, dict[str, str]]:
    """Metadata records of a log by name: ``epoch``, ``versions``, ``config``, ..."""
    return McapLog(path).metadata()


def iter_messages(path: str | os.PathLike, topic_prefix: str = "") -> Iterator[LogMessage]:
    """Every message whose topic starts with ``topic_prefix``, in file order."""
    return McapLog(path).messages(topic_prefix)


def iter_decoded(path: str | os.PathLike, topic_prefix: str = "/") -> Iterator[LogMessage]:
    """Every JSON record but raw frames (decoded signals, diagnostics, events) whose topic starts
    with ``topic_prefix``, in file order; ``msg.data`` is the record as a dict."""
    for msg in McapLog(path).messages(topic_prefix):
        if msg.schema_name != RAW_FRAME_SCHEMA_NAME:
            yield msg


def raw_frames(path: str | os.PathLike, bus: str | None = None) -> list:
    """The raw frames of bus ``bus`` (default: every bus) as ``can.Message``, in file order.

    ``timestamp`` is the frame's python-can timestamp as logged and ``channel`` the bus name.
    """
    import can

    prefix = f"/can/{bus}/raw" if bus is not None else "/can/"
    out = []
    for msg in McapLog(path).messages(prefix):
        if msg.schema_name != RAW_FRAME_SCHEMA_NAME:
            continue
        d = msg.data
        try:
            out.append(can.Message(
                timestamp=d["timestamp_s"] if d["timestamp_s"] is not None else 0.0,
                arbitration_id=d["id"], is_extended_id=d["is_extended"],
                is_remote_frame=d["is_remote"], is_error_frame=d["is_error_frame"],
                channel=msg.topic.split("/")[2], dlc=d["dlc"], data=bytes.fromhex(d["data"]),
                is_fd=d["is_fd"], is_rx=d["is_rx"], bitrate_switch=d["bitrate_switch"],
                check=False))
        except (KeyError, ValueError, TypeError) as err:
            raise InputFileError(f"{path}: bad raw frame on {msg.topic} "
                                 f"(sequence {msg.sequence}): {err}") from err
    return out
