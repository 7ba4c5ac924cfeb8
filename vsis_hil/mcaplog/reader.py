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
import io
import struct
import zlib
from dataclasses import dataclass, field
from typing import IO, Any, Callable, Iterable, Iterator

from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Chunk, Message, Metadata, Schema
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

    def add(self, log_time_ns: int) -> None:
        """Count one message logged at ``log_time_ns``."""
        if self.count == 0:
            self.first_log_time_ns = self.last_log_time_ns = log_time_ns
        else:
            if log_time_ns < self.first_log_time_ns:
                self.first_log_time_ns = log_time_ns
            if log_time_ns > self.last_log_time_ns:
                self.last_log_time_ns = log_time_ns
        self.count += 1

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
        The file ends with a footer and the closing magic, reached record by record.
    corrupt_at : int or None
        The file ends with a footer and the closing magic, but the records from the start do not
        lead there: the record at this byte offset is damaged (a flipped length, overwritten
        bytes). None for a complete or a truncated file.
    salvage : bool
        Read a corrupt file's records before the damage (``corrupt_at``) instead of refusing it.
    """

    def __init__(self, path: str | os.PathLike, *, salvage: bool = False) -> None:
        self.path = os.fspath(path)
        self.salvage = salvage
        try:
            with open(self.path, "rb") as f:
                self.file_bytes = os.fstat(f.fileno()).st_size
                self.complete, self.recovered_bytes = self._scan(f)
                self.corrupt_at = None if self.complete else self._damage(f)
        except OSError as err:
            raise InputFileError(f"{self.path}: cannot read: {err.strerror or err}") from err

    @property
    def truncated(self) -> bool:
        """The file has no footer: its writer was killed (or is still writing)."""
        return not self.complete and self.corrupt_at is None

    @property
    def corrupt(self) -> bool:
        """The file was written to its end (footer and magic) but a record in it is damaged."""
        return self.corrupt_at is not None

    def _damage(self, f: IO[bytes]) -> int | None:
        """Where the record walk stopped, when the file nevertheless ends with a footer and the
        closing magic (so it was not cut: it is damaged there); else None."""
        footer_at = self.file_bytes - len(MAGIC) - (_HEADER.size + 20)
        if footer_at <= self.recovered_bytes:
            return None
        f.seek(self.file_bytes - len(MAGIC))
        if f.read(len(MAGIC)) != MAGIC:
            return None
        f.seek(footer_at)
        opcode, length = _HEADER.unpack(f.read(_HEADER.size))
        return self.recovered_bytes if opcode == Opcode.FOOTER and length == 20 else None

    def _refuse_corrupt(self) -> None:
        if self.corrupt_at is not None and not self.salvage:
            raise InputFileError(
                f"{self.path}: corrupt: the record at byte {self.corrupt_at} is damaged, although the file was "
                f"written to its end (it has its footer); nothing after it can be trusted. --salvage reads "
                f"the {self.corrupt_at} bytes before it")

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
        self._refuse_corrupt()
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

    def _summary_records(self) -> Iterator[Any]:
        """Schema and Channel records of a complete file's summary section (none if it has none)."""
        footer_at = self.file_bytes - len(MAGIC) - (_HEADER.size + 20)
        if footer_at < len(MAGIC):
            return
        with open(self.path, "rb") as f:
            f.seek(footer_at)
            opcode, length = _HEADER.unpack(f.read(_HEADER.size))
            if opcode != Opcode.FOOTER or length != 20:
                return
            summary_start, _, _ = struct.unpack("<QQI", f.read(20))
        if summary_start:
            yield from self._top_level((Opcode.SCHEMA, Opcode.CHANNEL), start=summary_start, end=footer_at)

    def _top_level(self, opcodes, start: int | None = None, end: int | None = None) -> Iterator[Any]:
        """The top-level records between ``start`` and ``end`` (default: the readable part after
        the magic) with one of ``opcodes``, parsed; every other record (message indexes,
        statistics, summary) is skipped by its header alone. A record running past ``end`` is the
        cut of a truncated file when ``end`` is the readable part's end, else corruption."""
        if end is None:
            self._refuse_corrupt()
        limit = (self.file_bytes if self.complete else self.recovered_bytes) if end is None else end
        parsers = {Opcode.CHUNK: Chunk, Opcode.MESSAGE: Message, Opcode.CHANNEL: Channel,
                   Opcode.SCHEMA: Schema}
        wanted = {int(o) for o in opcodes}
        with open(self.path, "rb") as f:
            pos = len(MAGIC) if start is None else start
            while pos + _HEADER.size <= limit:
                f.seek(pos)
                opcode, length = _HEADER.unpack(f.read(_HEADER.size))
                body = pos + _HEADER.size
                pos = body + length
                if pos > limit:
                    if end is not None:
                        raise InputFileError(f"{self.path}: corrupt record: runs past position {end}")
                    return
                if opcode not in wanted:
                    continue
                raw = f.read(length)
                if opcode == Opcode.MESSAGE_INDEX:
                    n = struct.unpack_from("<I", raw, 2)[0] if length >= 6 else -1
                    if not 0 <= n <= length - 6:
                        raise InputFileError(f"{self.path}: corrupt record: bad message index")
                    cid = struct.unpack_from("<H", raw, 0)[0]
                    yield cid, struct.unpack_from(f"<{n // 8}Q", raw, 6)
                    continue
                cls = parsers[opcode]
                stream = ReadDataStream(io.BytesIO(raw))
                try:
                    yield cls.read(stream, length) if opcode == Opcode.MESSAGE else cls.read(stream)
                except (McapError, struct.error, ValueError) as err:
                    raise InputFileError(f"{self.path}: corrupt record: {err}") from err

    def messages(self, topic_prefix: str = "", topics: Iterable[str] | None = None,
                 where: Callable[[str], bool] | None = None) -> Iterator[LogMessage]:
        """Messages in file order whose topic starts with ``topic_prefix`` (and, if given, is
        one of ``topics`` and passes ``where``).

        Chunks are opened here rather than by the stream reader, and only the messages of the
        wanted channels are unpacked: a bench log is mostly frame records, and a reader after
        one diagnostics topic should not pay for building every frame's record object.
        """
        wanted = set(topics) if topics is not None else None
        channels: dict[int, tuple[str, str]] = {}
        keep: dict[int, bool] = {}
        schema_names: dict[int, str] = {}

        def channel(record: Channel) -> None:
            channels[record.id] = (record.topic, schema_names.get(record.schema_id, ""))
            keep[record.id] = (record.topic.startswith(topic_prefix) and (wanted is None or record.topic in wanted)
                               and (where is None or bool(where(record.topic))))

        # a summary that repeats every schema and channel (mcap's default) makes them known up
        # front: a chunk whose indexes name no wanted channel is then skipped without being opened
        for record in self._summary_records() if self.complete else ():
            if isinstance(record, Schema):
                schema_names[record.id] = record.name
            else:
                channel(record)
        summary_channels = bool(channels)
        pending: list = []  # a chunk and the message indexes that follow it

        def flush() -> Iterator[LogMessage]:
            chunk, indexes = pending[0], pending[1:]
            pending.clear()
            known = summary_channels and indexes and all(cid in channels for cid, _ in indexes)
            if known:
                # the chunk's message indexes say which channels it holds: skip a chunk without
                # wanted messages, and jump straight to the wanted ones in any other
                offsets = [off for cid, entries in indexes if keep.get(cid) for off in entries[1::2]]
                if not offsets:
                    return
                items = _chunk_messages(self.path, chunk, sorted(offsets))
            else:
                items = _chunk_records(self.path, chunk, keep)
            for kind, item in items:
                if kind == 0:
                    cid, seq, log_time, publish_time, data = item
                    if cid not in channels:
                        raise InputFileError(f"{self.path}: message on unknown channel {cid}")
                    if keep.get(cid):
                        topic, schema_name = channels[cid]
                        yield LogMessage(topic, log_time, publish_time, seq, data, schema_name)
                elif kind == 1:
                    channel(item)
                else:
                    schema_names[item.id] = item.name

        for record in self._top_level((Opcode.CHUNK, Opcode.MESSAGE, Opcode.CHANNEL, Opcode.SCHEMA,
                                       Opcode.MESSAGE_INDEX)):
            if isinstance(record, tuple):  # a message index: (channel id, (time, offset, ...))
                if pending:
                    pending.append(record)
                continue
            if pending:
                yield from flush()
            if isinstance(record, Chunk):
                pending.append(record)
            elif isinstance(record, Message):
                ch = channels.get(record.channel_id)
                if ch is None:
                    raise InputFileError(f"{self.path}: message on unknown channel "
                                         f"{record.channel_id}")
                if keep.get(record.channel_id):
                    yield LogMessage(ch[0], record.log_time, record.publish_time, record.sequence,
                                     record.data, ch[1])
            elif isinstance(record, Channel):
                channel(record)
            elif isinstance(record, Schema):
                schema_names[record.id] = record.name
        if pending:
            yield from flush()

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
                by_channel[record.channel_id].add(record.log_time)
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


def _chunk_data(path: str, chunk: Chunk) -> bytes:
    from mcap import stream_reader as sr

    if chunk.compression == "zstd":
        if sr.zstandard is None:
            raise InputFileError(f"{path}: zstd chunks need the zstandard package")
        data = sr.zstandard.decompress(chunk.data, chunk.uncompressed_size)
    elif chunk.compression == "lz4":
        if sr.lz4 is None:
            raise InputFileError(f"{path}: lz4 chunks need the lz4 package")
        data = sr.lz4.decompress(chunk.data)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise InputFileError(f"{path}: unknown chunk compression {chunk.compression!r}")
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise InputFileError(f"{path}: corrupt record: chunk CRC mismatch")
    return data


def _chunk_messages(path: str, chunk: Chunk, offsets: list[int]) -> Iterator[tuple[int, Any]]:
    """The messages at ``offsets`` (from the chunk's message indexes) of ``chunk``, in order."""
    data = _chunk_data(path, chunk)
    view = memoryview(data)
    head = _HEADER.unpack_from
    msg = _MSG_HEAD.unpack_from
    end = len(data)
    try:
        for off in offsets:
            opcode, length = head(data, off)
            body = off + 9
            if opcode != 0x05 or body + length > end:
                raise InputFileError(f"{path}: corrupt record: a message index points at no message")
            cid, seq, log_time, publish_time = msg(data, body)
            yield 0, (cid, seq, log_time, publish_time, bytes(view[body + 22: body + length]))
    except struct.error as err:
        raise InputFileError(f"{path}: corrupt record: {err}") from err


_MSG_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time


def _chunk_records(path: str, chunk: Chunk, keep: dict[int, bool]) -> Iterator[tuple[int, Any]]:
    """The records of ``chunk``: ``(0, (channel, sequence, log, publish, data))`` for messages of
    channels ``keep`` marks (and of channels not yet known, which are an error upstream),
    ``(1, Channel)``, ``(2, Schema)``; other messages are skipped by their header alone."""
    data = _chunk_data(path, chunk)
    view = memoryview(data)
    head = _HEADER.unpack_from
    msg = _MSG_HEAD.unpack_from
    pos, end = 0, len(data)
    try:
        while pos < end:
            opcode, length = head(data, pos)
            body = pos + 9
            pos = body + length
            if pos > end:
                raise InputFileError(f"{path}: corrupt record: a record runs past its chunk")
            if opcode == 0x05:
                cid, seq, log_time, publish_time = msg(data, body)
                if keep.get(cid, True):
                    yield 0, (cid, seq, log_time, publish_time, bytes(view[body + 22: pos]))
            elif opcode == 0x04:
                yield 1, Channel.read(ReadDataStream(io.BytesIO(view[body:pos])))
            elif opcode == 0x03:
                yield 2, Schema.read(ReadDataStream(io.BytesIO(view[body:pos])))
    except struct.error as err:
        raise InputFileError(f"{path}: corrupt record: {err}") from err
