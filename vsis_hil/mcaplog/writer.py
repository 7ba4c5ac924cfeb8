"""The bench's MCAP logger: every frame on every bus, decoded signals, diagnostics and events.

:class:`McapLogger` is a python-can :class:`can.Listener` (so "log everything" is one more
listener on a :class:`can.Notifier`) and a context manager that always finishes the file. One
logger serves several named buses through :meth:`McapLogger.listener_for`; the receive threads of
those buses log concurrently, serialised by one lock around the MCAP writer.

Time
    Log times are integer nanoseconds since the Unix epoch (1970-01-01T00:00:00 UTC), read from
    ``clock`` when a record is logged. The default clock is :func:`time.time_ns`; lock-step and
    offline runs pass ``clock = lambda: run_start_unix_ns + sim_time_ns`` so their logs sit on the
    same epoch as real-time runs. Publish time equals log time. A frame's own python-can timestamp
    (the interface's epoch) is kept in the record as ``timestamp_s``.

Crash safety
    The open chunk is closed, written and flushed to the operating system when it is older than
    ``chunk_seconds`` of wall time or larger than ``chunk_bytes``; a background thread closes an
    old chunk while no records arrive. A killed process therefore loses at most about
    ``chunk_seconds`` of records, and :mod:`vsis_hil.mcaplog.reader` recovers the rest of a file
    that has no footer.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import struct
import threading
import time
from collections import Counter
from importlib import metadata as importlib_metadata
from typing import Any, Callable, Mapping, Optional, Sequence, Tuple

import can
import numpy as np
import orjson
import yaml
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.opcode import Opcode
from mcap.records import MessageIndex
import mcap.writer as _mcap_writer
import zstandard
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from vsis_hil.errors import ConfigError, VsisError
from vsis_hil.mcaplog import schemas as S
from vsis_hil.schema import to_dict

__all__ = [
    "McapLogger",
    "BusListener",
    "SchemaConflictError",
    "LoggerClosedError",
    "Decoder",
    "EPOCH",
    "E2E_FAULT_EVENT",
]

#: ``decoder(msg) -> (message_name, {signal: number})`` or ``None`` when the frame is unknown
Decoder = Callable[[can.Message], Optional[Tuple[str, Mapping[str, Any]]]]

#: how log times are to be read; also written into every file as the ``epoch`` metadata record
EPOCH = {
    "log_time": "integer nanoseconds since the Unix epoch, 1970-01-01T00:00:00 UTC",
    "publish_time": "equal to log_time",
    "source": "the logger's clock when the record was logged: wall time in real-time runs; run "
              "start wall time plus simulated time in lock-step and offline runs",
    "timestamp_s": "field of /can/<bus>/raw records: can.Message.timestamp in seconds as the "
                   "python-can interface gave it, on that interface's own epoch",
}

#: name of the event nodes log for an E2E fault, with fields ``message`` and ``outcome``
E2E_FAULT_EVENT = "e2e_fault"

_VERSIONED = ("python-can", "cantools", "numpy", "mcap", "vsis-hil")
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}
#: zstd level of the chunks. mcap's writer compresses at zstandard's default, 3; level 1 is about
#: twice as fast and, on the bench's records, smaller (a 60 s offline log's 18.6 MB of chunks:
#: 0.09 s and 4.7 MB at level 1, 0.20 s and 5.4 MB at level 3), and chunk compression is most of
#: what the log writer's process spends on the diagnostics. Any zstd reader reads either. The level
#: is set on mcap's writer module, so it holds for every mcap Writer in a process that imports this.
ZSTD_LEVEL = 1


class _ChunkZstd:
    """What mcap's writer calls to compress a chunk (``zstandard.compress``), at :data:`ZSTD_LEVEL`."""

    @staticmethod
    def compress(data: bytes) -> bytes:
        return zstandard.compress(data, level=ZSTD_LEVEL)


if getattr(_mcap_writer, "zstandard", None) is zstandard:  # (another layout keeps the library's level)
    _mcap_writer.zstandard = _ChunkZstd
# opcode, length, channel id, sequence, log time, publish time: bytes of a Message record
# around its payload, used to track the open chunk's size without asking the writer
_MESSAGE_OVERHEAD = 1 + 8 + 2 + 4 + 8 + 8
_STATS_NAME = "logger_stats"


class SchemaConflictError(VsisError, ValueError):
    """A record does not fit the schema already registered for its topic."""


class LoggerClosedError(VsisError, RuntimeError):
    """A record arrived after the logger was closed (stop the Notifier before closing)."""


class _Topic:
    """One registered channel: its id, sequence counter and schema field sets."""

    __slots__ = ("id", "seq", "schema_bytes", "allowed", "required", "name", "topic", "e2e")

    def __init__(self, channel_id: int, topic: str, schema: Mapping[str, Any], schema_bytes: bytes) -> None:
        self.id = channel_id
        self.topic = topic
        self.seq = 0
        self.schema_bytes = schema_bytes
        self.allowed, self.required = S.schema_fields(schema)
        self.name = str(schema.get("title", ""))
        #: the topic's records carry an E2E status (counted into ``logger_stats`` at close)
        self.e2e = S.E2E_STATUS_FIELD in (schema.get("properties") or {})


def _plain_config(value: Any) -> Any:
    value = to_dict(value)
    if isinstance(value, Mapping):
        return {str(k): _plain_config(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain_config(v) for v in value]
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _plain_config(dataclasses.asdict(value))
    tolist = getattr(value, "tolist", None)
    if callable(tolist):
        return tolist()
    return str(value)  # paths, enums


def package_versions() -> dict[str, str]:
    """Versions of Python and of the packages a bench log depends on."""
    out = {"python": platform.python_version()}
    for name in _VERSIONED:
        try:
            out[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def _check_name(kind: str, name: str) -> str:
    if not isinstance(name, str) or not name or "/" in name or name != name.strip():
        raise ConfigError(kind, f"expected a non-empty name without '/' or surrounding blanks, "
                                f"got {name!r}")
    return name


class BusListener(can.Listener):
    """A python-can Listener that logs the frames of one named bus into a :class:`McapLogger`.

    Made by :meth:`McapLogger.listener_for`. ``stop()`` does nothing: the logger owns the file.
    """

    def __init__(self, logger: "McapLogger", bus: str, decoder: Decoder | None) -> None:
        self.logger = logger
        self.bus = bus
        self.decoder = decoder

    def on_message_received(self, msg: can.Message) -> None:
        self.logger.log_frame(self.bus, msg, self.decoder)

    def stop(self) -> None:
        """The logger, not the listener, finishes the file."""


class McapLogger(can.Listener):
    """Log CAN frames, decoded signals, diagnostics and events to one MCAP file.

    Parameters
    ----------
    path : str or os.PathLike
        Output file; created or overwritten.
    decoder : callable, optional
        ``decoder(msg) -> (message_name, {signal: number})``, or ``None`` for a frame it does not
        know. Frames it refuses (``None`` or an exception) are still logged raw and counted in
        :attr:`stats` (``undecodable_frames``).
    schemas : callable, optional
        ``schemas(message_name) -> dict``: the JSON schema of a decoded message (e.g. from the
        DBC, with :func:`vsis_hil.mcaplog.schemas.decoded_schema`). Without it the schema is
        inferred from the message's first record, which fits only messages whose records always
        carry the same signals (not multiplexed ones).
    metadata : mapping, optional
        Extra metadata records ``{name: {key: value}}`` (values not ``str`` are written as JSON).
    config : mapping or dataclass, optional
        The effective configuration, written as the ``config`` metadata record (JSON and YAML).
    chunk_seconds : float
        Close the open chunk when it is older than this (wall time, s): the most a killed
        process loses.
    chunk_bytes : int
        Close the open chunk when its records exceed this size (bytes, uncompressed).
    clock : callable, optional
        Returns the log time in integer nanoseconds since the Unix epoch; default
        :func:`time.time_ns`.
    compression : {"zstd", "lz4", "none"}
        Chunk compression.
    bus : str
        Bus name of frames given to :meth:`on_message_received` directly (the logger used as a
        Listener itself).
    fsync : bool
        Also ``os.fsync`` after every chunk (survives a power cut, not only a killed process).
    live : LiveServer, optional
        A :class:`~vsis_hil.mcaplog.live.LiveServer`: every channel is advertised to its clients
        when registered and every record published as it is written (the live view).
    """

    def __init__(self, path: str | os.PathLike, *, decoder: Decoder | None = None,
                 schemas: Callable[[str], Mapping[str, Any]] | None = None,
                 metadata: Mapping[str, Mapping[str, Any]] | None = None,
                 config: Any = None,
                 chunk_seconds: float = 1.0, chunk_bytes: int = 1 << 20,
                 clock: Callable[[], int] | None = None, compression: str = "zstd",
                 bus: str = "can", fsync: bool = False, live: Any = None) -> None:
        if not (isinstance(chunk_seconds, (int, float)) and chunk_seconds > 0):
            raise ConfigError("chunk_seconds", f"expected > 0, got {chunk_seconds!r}")
        if not (isinstance(chunk_bytes, int) and chunk_bytes > 0):
            raise ConfigError("chunk_bytes", f"expected an integer > 0, got {chunk_bytes!r}")
        if compression not in _COMPRESSION:
            raise ConfigError("compression", f"expected one of 'zstd', 'lz4', 'none', "
                                             f"got {compression!r}")
        self._clock = clock or time.time_ns
        first = self._clock()
        if not isinstance(first, int) or isinstance(first, bool):
            raise ConfigError("clock", f"expected a callable returning integer nanoseconds, "
                                       f"got {type(first).__name__} {first!r}")
        self.path = os.fspath(path)
        self.decoder = decoder
        self._schemas = schemas
        self._bus = _check_name("bus", bus)
        self._chunk_seconds = float(chunk_seconds)
        self._chunk_bytes = int(chunk_bytes)
        self._fsync = bool(fsync)
        #: a :class:`~vsis_hil.mcaplog.live.LiveServer` shown every channel and record as written
        self._live = live

        self._lock = threading.Lock()
        self._topics: dict[str, _Topic] = {}
        self._raw: dict[str, _Topic] = {}
        self._decoded: dict[tuple[str, str], _Topic] = {}
        self._schema_ids: dict[tuple[str, bytes], int] = {}
        self._frames: dict[str, int] = {}
        self._undecodable: dict[str, int] = {}
        self._decoder_errors = 0
        self._reported_undecodable: set[tuple[str, int]] = set()
        self._messages = 0
        self._chunks = 0
        #: E2E faults logged so far, by :func:`~vsis_hil.mcaplog.schemas.e2e_fault_key`
        self._e2e: Counter = Counter()
        self._open_since: float | None = None
        self._open_bytes = 0
        self._closed = False
        self._thread_error: BaseException | None = None

        self._file = open(self.path, "wb")
        try:
            # the writer's own size limit is only a backstop: chunks are closed by _after_add
            # (size or age), which also flushes the file
            self._writer = Writer(self._file, chunk_size=2 * self._chunk_bytes,
                                  compression=_COMPRESSION[compression])
            if not hasattr(self._writer, "flush"):
                raise VsisError("the installed mcap package has no Writer.flush(); the logger "
                                "needs mcap >= 1.6 to close chunks on time")
            self._writer.start(profile="", library=f"vsis-hil {LIBRARY_IDENTIFIER}")
            self._writer.add_metadata("epoch", {
                **EPOCH, "clock": getattr(self._clock, "__qualname__", repr(self._clock)),
                "created_unix_ns": str(time.time_ns()), "clock_at_start_ns": str(first)})
            self._writer.add_metadata("versions", package_versions())
            if config is not None:
                plain = _plain_config(config)
                self._writer.add_metadata("config", {
                    "json": json.dumps(plain, sort_keys=False),
                    "yaml": yaml.safe_dump(plain, sort_keys=False)})
            for name, record in (metadata or {}).items():
                self._writer.add_metadata(str(name), self._metadata_strings(record))
            self._file.flush()
        except BaseException:
            self._file.close()
            raise
        self._stop = threading.Event()
        self._flusher = threading.Thread(target=self._flush_loop, name="mcaplog-flush",
                                         daemon=True)
        self._flusher.start()

    # ------------------------------------------------------------------ python-can Listener
    def on_message_received(self, msg: can.Message) -> None:
        """Log a frame of the logger's own bus (``bus`` argument)."""
        self.log_frame(self._bus, msg, self.decoder)

    def listener_for(self, bus: str, *, decoder: Decoder | None = None) -> BusListener:
        """A Listener logging the frames of bus ``bus`` to ``/can/<bus>/...``.

        ``decoder`` overrides the logger's decoder for this bus (frame ids are per bus).
        """
        return BusListener(self, _check_name("bus", bus), decoder or self.decoder)

    def stop(self) -> None:
        """python-can's end of logging: finishes the file (as :meth:`close`)."""
        self.close()

    # ------------------------------------------------------------------ records
    def log_frame(self, bus: str, msg: can.Message, decoder: Decoder | None = None) -> None:
        """Log one frame of ``bus``: raw, and decoded when ``decoder`` knows it.

        Raises
        ------
        SchemaConflictError
            The decoded signals do not fit the schema of their topic (after the raw frame has
            been logged).
        """
        raw = S.raw_frame_json(msg)
        name = payload = bad_output = None
        failed: Exception | bool = False
        if decoder is not None:
            try:
                result = decoder(msg)
            except Exception as err:  # counted and reported once per frame id, see below
                result, failed = None, err
            if result is not None:
                name, signals = result
                try:
                    payload = S.decoded_json(signals)
                except TypeError as err:  # raised once the raw frame is safe in the log
                    bad_output = err
        with self._lock:
            if self._closed:
                raise LoggerClosedError(f"frame on bus {bus!r} after the logger of "
                                        f"{self.path} was closed")
            t = self._clock()
            topic = self._raw.get(bus)
            if topic is None:
                topic = self._raw_topic(bus)
            topic.seq += 1
            self._writer.add_message(topic.id, t, raw, t, topic.seq)
            if self._live is not None:
                self._live.publish(topic.id, (t,), (raw,))
            size = len(raw)
            self._frames[bus] = self._frames.get(bus, 0) + 1
            if bad_output is not None:
                self._after_add(size, 1)
                raise SchemaConflictError(f"topic /can/{bus}/{name}: decoded signals must be "
                                          f"numbers; {bad_output}") from bad_output
            if payload is not None:
                key = (bus, name)
                topic = self._decoded.get(key)
                if topic is None:
                    topic = self._decoded_topic(bus, name, signals)
                keys = signals.keys()
                if (topic.allowed is not None and not keys <= topic.allowed) \
                        or not keys >= topic.required:
                    self._after_add(size, 1)
                    raise self._conflict(f"/can/{bus}/{name}", topic, keys)
                topic.seq += 1
                self._writer.add_message(topic.id, t, payload, t, topic.seq)
                if self._live is not None:
                    self._live.publish(topic.id, (t,), (payload,))
                if topic.e2e:
                    self._count_status(topic, (payload,))
                self._after_add(size + len(payload), 2)
            else:
                if decoder is not None:
                    self._undecodable[bus] = self._undecodable.get(bus, 0) + 1
                    if failed:
                        self._decoder_errors += 1
                    self._report_undecodable(bus, msg, failed, t)
                self._after_add(size, 1)

    def write_raw(self, bus: str, times_ns: list, payloads: list) -> None:
        """Log pre-formatted raw frame records of ``bus`` (:data:`RAW_FRAME_SCHEMA` JSON bytes),
        in order, at ``times_ns`` (the bulk path of :mod:`vsis_hil.mcaplog.recorder`)."""
        with self._lock:
            if self._closed:
                raise LoggerClosedError(f"frames on bus {bus!r} after the logger of {self.path} was closed")
            topic = self._raw.get(bus) or self._raw_topic(bus)
            size = _add_messages(self._writer, topic.id, topic.seq, times_ns, payloads)
            if self._live is not None:
                self._live.publish(topic.id, times_ns, payloads)
            topic.seq += len(payloads)
            n = len(payloads)
            self._frames[bus] = self._frames.get(bus, 0) + n
            self._after_add(size, n)

    def write_decoded(self, bus: str, name: str, times_ns: list, payloads: list,
                      first: Mapping[str, Any], schema: Mapping[str, Any] | None = None) -> None:
        """Log pre-formatted decoded records of message ``name`` of ``bus``; ``first`` is the
        first record's signals, ``schema`` the topic's schema (default: the logger's ``schemas``,
        else inferred from ``first``)."""
        with self._lock:
            if self._closed:
                raise LoggerClosedError(f"frames on bus {bus!r} after the logger of {self.path} was closed")
            topic = self._decoded.get((bus, name)) or self._decoded_topic(bus, name, first, schema)
            self._append_many(f"/can/{bus}/{name}", topic, first, times_ns, payloads)

    def _append_many(self, name: str, topic: _Topic, first: Mapping[str, Any], times_ns, payloads) -> None:
        """Records of one registered topic at once (lock held): the fields of ``first`` checked
        against its schema, then the records written, served live and their E2E status counted."""
        keys = first.keys()
        if (topic.allowed is not None and not keys <= topic.allowed) or not keys >= topic.required:
            raise self._conflict(name, topic, keys)
        size = _add_messages(self._writer, topic.id, topic.seq, times_ns, payloads)
        if self._live is not None:
            self._live.publish(topic.id, times_ns, payloads)
        topic.seq += len(payloads)
        if topic.e2e:
            self._count_status(topic, payloads)
        self._after_add(size, len(payloads))

    def note_undecodable(self, bus: str, frame_id: int, count: int, reason: str,
                         log_time_ns: int | None = None) -> None:
        """Count ``count`` frames of ``bus`` the decoder does not know (logged raw only); the first
        of each id is reported on ``/events/logger`` at ``log_time_ns`` (the frame's own log time;
        None: now)."""
        with self._lock:
            self._undecodable[bus] = self._undecodable.get(bus, 0) + count
            key = (bus, frame_id)
            if key in self._reported_undecodable:
                return
            self._reported_undecodable.add(key)
            topic = "/events/logger"
            entry = self._topics.get(topic) or self._register(topic, S.EVENT_SCHEMA, {"node": "logger"})
            record = {"name": "undecodable_frame", "bus": bus, "id": frame_id, "reason": reason}
            t = self._clock() if log_time_ns is None else log_time_ns
            self._append(entry, S.record_json(record), t)
            self._mirror_to_log("logger", "undecodable_frame", {k: record[k] for k in ("bus", "id", "reason")}, t)

    def log(self, topic: str, data: Mapping[str, Any], log_time_ns: int | None = None, *,
            schema: Mapping[str, Any] | None = None) -> None:
        """Log one record (node diagnostics: topic ``/diag/<node>``).

        Parameters
        ----------
        topic : str
            MCAP topic; its channel is registered on first use.
        data : mapping
            JSON-able record; numpy values are converted, NaN becomes ``null``.
        log_time_ns : int, optional
            Log time on the logger's epoch; default the logger's clock now.
        schema : mapping, optional
            JSON schema; default inferred from the topic's first record.

        Raises
        ------
        SchemaConflictError
            ``schema`` differs from the topic's registered schema, or ``data`` has fields the
            schema does not allow or lacks required ones.
        """
        if not isinstance(topic, str) or not topic.startswith("/") or topic.endswith("/"):
            raise ConfigError("topic", f"expected a topic like '/diag/<node>', got {topic!r}")
        payload = S.record_json(data)
        with self._lock:
            self._check_open(topic)
            entry = self._topics.get(topic)
            if entry is None:
                title = topic.strip("/").replace("/", ".") or "record"
                entry = self._register(topic, dict(schema) if schema is not None
                                       else S.infer_schema(title, data), {})
            elif schema is not None and S.canonical_schema(schema) != entry.schema_bytes:
                raise SchemaConflictError(
                    f"topic {topic}: schema change refused; registered "
                    f"{entry.schema_bytes.decode()}, got {S.canonical_schema(schema).decode()}")
            keys = data.keys()
            if (entry.allowed is not None and not keys <= entry.allowed) \
                    or not keys >= entry.required:
                raise self._conflict(topic, entry, keys)
            self._append(entry, payload, log_time_ns)
            if entry.e2e:
                self._count_status(entry, (payload,))
            if topic.startswith("/events/") and str(data.get("name", "")).startswith("e2e"):
                # an event record logged as a plain record: a reader counts it all the same
                self._e2e[S.e2e_fault_key("event", topic, json.loads(payload))] += 1

    def log_rows(self, topic: str, names: Sequence[str], times_ns, table, *,
                 int_fields: Sequence[str] = ()) -> None:
        """Many records of one diagnostics topic at once, in order: record ``i`` has the fields
        ``names`` with the values of row ``i`` of ``table`` (shape (records, fields), numbers), at
        ``times_ns[i]``. The fields of ``int_fields`` are written as integers, the others as floats,
        non-finite ones as ``null`` as :meth:`log` writes them; the schema is inferred from the
        first record when the topic is new. The records are what :meth:`log` would write, one by
        one, for the same values (orjson formats them: ~4x faster than the json module)."""
        if not isinstance(topic, str) or not topic.startswith("/") or topic.endswith("/") or topic.startswith("/events/"):
            raise ConfigError("topic", f"expected a diagnostics topic like '/diag/<node>', got {topic!r}")
        names = list(names)
        if len(set(names)) != len(names) or not all(isinstance(n, str) and n for n in names):
            raise ConfigError("names", f"expected distinct field names for {topic}, got {names}")
        a = np.asarray(table)
        if a.ndim != 2 or a.shape[1] != len(names) or a.dtype.kind not in "iuf":
            raise ConfigError("table", f"expected numbers of shape (records, {len(names)}) for {topic}, got "
                                       f"{a.dtype} of shape {a.shape}")
        times = np.asarray(times_ns)
        if times.shape != (a.shape[0],) or (times.size and times.dtype.kind not in "iu"):
            raise ConfigError("times_ns", f"expected {a.shape[0]} integer times for {topic}, got {times.dtype} of "
                                          f"shape {times.shape}")
        if a.shape[0] == 0:
            return
        if int(times.min()) < 0:
            raise ConfigError("log_time_ns", f"expected integer nanoseconds >= 0, got {int(times.min())}")
        unknown = [f for f in int_fields if f not in names]
        if unknown:
            raise ConfigError("int_fields", f"expected fields of {topic}, got {unknown}")
        ints = [names.index(f) for f in int_fields]
        if ints:
            whole = a[:, ints]
            if not (np.isfinite(whole).all() and (whole == np.round(whole)).all()):
                raise ConfigError("table", f"expected whole numbers in {topic}'s {list(int_fields)}")
        rows = a.astype(np.float64).tolist()
        for row in rows:
            for j in ints:
                row[j] = int(row[j])
        dumps = orjson.dumps
        payloads = [dumps(dict(zip(names, r))) for r in rows]
        times = times.astype(np.int64).tolist()
        first = dict(zip(names, rows[0]))
        with self._lock:
            self._check_open(topic)
            entry = self._topics.get(topic)
            if entry is None:
                title = topic.strip("/").replace("/", ".") or "record"
                entry = self._register(topic, S.infer_schema(title, first), {})
            self._append_many(topic, entry, first, times, payloads)

    def event(self, node: str, name: str, *, log_time_ns: int | None = None,
              **fields: Any) -> None:
        """Log an event of ``node`` on ``/events/<node>`` as ``{"name": name, **fields}``, and as a
        ``foxglove.Log`` record on ``/log`` (level from :func:`~vsis_hil.mcaplog.schemas.log_level`).

        Convention: E2E faults are events named ``e2e_fault`` with fields ``message`` (the
        message name) and ``outcome`` (e.g. ``WRONG_CRC``, ``LOST``); ``vsis-hil log info``
        counts every event whose name starts with ``e2e``.
        """
        topic = f"/events/{_check_name('node', node)}"
        payload = S.record_json({"name": str(name), **fields})
        with self._lock:
            self._check_open(topic)
            entry = self._topics.get(topic)
            if entry is None:
                entry = self._register(topic, S.EVENT_SCHEMA, {"node": node})
            elif entry.schema_bytes != self._event_schema_bytes:
                raise SchemaConflictError(f"topic {topic}: registered with schema "
                                          f"{entry.name!r}, not the event schema")
            t = self._clock() if log_time_ns is None else log_time_ns
            self._append(entry, payload, t)
            if str(name).startswith("e2e"):
                # counted from the record as written, as a reader of the file counts it
                self._e2e[S.e2e_fault_key("event", topic, json.loads(payload))] += 1
            self._mirror_to_log(node, str(name), fields, t)

    def _mirror_to_log(self, node: str, name: str, fields: Mapping[str, Any], t: int) -> None:
        """The event once more on ``/log`` as ``foxglove.Log``: Foxglove's Log panel knows that
        schema and nothing else (lock held)."""
        log = self._topics.get("/log") or self._register("/log", S.FOXGLOVE_LOG_SCHEMA, {})
        self._append(log, S.log_json(node, name, fields, t), t)

    def add_metadata(self, name: str, record: Mapping[str, Any]) -> None:
        """Write a metadata record ``{key: value}`` now (values not ``str`` as JSON)."""
        strings = self._metadata_strings(record)
        with self._lock:
            self._check_open(f"metadata {name}")
            self._writer.add_metadata(str(name), strings)

    def flush(self) -> None:
        """Close the open chunk and flush the file now."""
        with self._lock:
            self._check_open("flush")
            self._flush_locked()

    @property
    def stats(self) -> dict[str, Any]:
        """Counts so far: frames and undecodable frames per bus, messages, chunks."""
        with self._lock:
            return {"frames": dict(self._frames),
                    "undecodable_frames": dict(self._undecodable),
                    "decoder_errors": self._decoder_errors,
                    "messages": self._messages,
                    "chunks": self._chunks}

    @property
    def closed(self) -> bool:
        return self._closed

    # ------------------------------------------------------------------ life cycle
    def close(self, status: str = "ok", extra: Mapping[str, Any] | None = None) -> None:
        """Finish the file: the last chunk, a ``logger_stats`` record, summary and footer.

        Idempotent. ``status`` is written into ``logger_stats`` (``__exit__`` passes the
        exception that ended the ``with`` block), with the fields of ``extra`` (the recorder's
        counts of recorded and dropped frames).
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._stop.set()
        if self._flusher is not threading.current_thread():
            self._flusher.join()
        try:
            with self._lock:
                stats = {"status": status, "frames": self._frames,
                         "undecodable_frames": self._undecodable,
                         "decoder_errors": self._decoder_errors,
                         "messages": self._messages,
                         "chunks": self._chunks + (self._open_since is not None),
                         "e2e_faults": S.e2e_fault_list(self._e2e),
                         **dict(extra or {})}
                self._writer.add_metadata(_STATS_NAME, self._metadata_strings(stats))
                self._writer.finish()
                self._file.flush()
                if self._fsync:
                    os.fsync(self._file.fileno())
        finally:
            self._file.close()
        if self._thread_error is not None:
            raise VsisError(f"writing {self.path} failed in the flush thread") \
                from self._thread_error

    def _count_status(self, entry: _Topic, payloads) -> None:
        """Count the E2E faults in records of a topic whose schema has an E2E status (lock held)."""
        for payload in payloads:
            key = S.e2e_fault_key(S.E2E_STATUS_FIELD, entry.topic, json.loads(payload))
            if key is not None:
                self._e2e[key] += 1

    def __enter__(self) -> "McapLogger":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close("ok" if exc_type is None else f"exception: {exc_type.__name__}: {exc}")

    # ------------------------------------------------------------------ internals
    @property
    def _event_schema_bytes(self) -> bytes:
        return _EVENT_SCHEMA_BYTES

    @staticmethod
    def _metadata_strings(record: Mapping[str, Any]) -> dict[str, str]:
        return {str(k): v if isinstance(v, str) else json.dumps(_plain_config(v))
                for k, v in record.items()}

    def _check_open(self, what: str) -> None:
        if self._closed:
            raise LoggerClosedError(f"{what}: the logger of {self.path} is closed")
        if self._thread_error is not None:
            raise VsisError(f"writing {self.path} failed") from self._thread_error

    def _conflict(self, topic: str, entry: _Topic, keys) -> SchemaConflictError:
        keys = set(keys)
        extra = sorted(keys - entry.allowed) if entry.allowed is not None else []
        missing = sorted(entry.required - keys)
        parts = []
        if extra:
            parts.append(f"fields not in the schema: {', '.join(extra)}")
        if missing:
            parts.append(f"required fields missing: {', '.join(missing)}")
        return SchemaConflictError(f"topic {topic}: schema change refused; expected the fields "
                                   f"of schema {entry.name!r}, got {'; '.join(parts)}")

    def _register(self, topic: str, schema: Mapping[str, Any],
                  channel_metadata: Mapping[str, str]) -> _Topic:
        schema_bytes = S.canonical_schema(schema)
        name = str(schema.get("title", topic))
        schema_id = self._schema_ids.get((name, schema_bytes))
        if schema_id is None:
            schema_id = self._writer.register_schema(name, SchemaEncoding.JSONSchema,
                                                     schema_bytes)
            self._schema_ids[(name, schema_bytes)] = schema_id
        channel_id = self._writer.register_channel(topic, MessageEncoding.JSON, schema_id,
                                                   dict(channel_metadata))
        entry = _Topic(channel_id, topic, schema, schema_bytes)
        self._topics[topic] = entry
        if self._live is not None:
            self._live.add_channel(channel_id, topic, name, schema_bytes)
        return entry

    def _raw_topic(self, bus: str) -> _Topic:
        _check_name("bus", bus)
        topic = f"/can/{bus}/raw"
        entry = self._topics.get(topic)
        if entry is None:
            entry = self._register(topic, S.RAW_FRAME_SCHEMA, {"bus": bus})
        elif entry.schema_bytes != _RAW_SCHEMA_BYTES:
            raise SchemaConflictError(f"topic {topic}: registered with schema {entry.name!r}, "
                                      f"not the raw frame schema")
        self._raw[bus] = entry
        return entry

    def _decoded_topic(self, bus: str, name: str, signals: Mapping[str, Any],
                       schema: Mapping[str, Any] | None = None) -> _Topic:
        _check_name("message name", name)
        topic = f"/can/{bus}/{name}"
        if schema is None and self._schemas is not None:
            schema = self._schemas(name)
        if schema is None:
            schema = S.infer_schema(name, signals)
        entry = self._topics.get(topic)
        if entry is None:
            entry = self._register(topic, schema, {"bus": bus, "message": name})
        elif entry.schema_bytes != S.canonical_schema(schema):
            raise SchemaConflictError(f"topic {topic}: already registered with another schema")
        self._decoded[(bus, name)] = entry
        return entry

    def _report_undecodable(self, bus: str, msg: can.Message, error: Exception | bool,
                            t: int) -> None:
        key = (bus, msg.arbitration_id)
        if key in self._reported_undecodable:
            return
        self._reported_undecodable.add(key)
        topic = "/events/logger"
        entry = self._topics.get(topic) or self._register(topic, S.EVENT_SCHEMA,
                                                          {"node": "logger"})
        reason = f"{type(error).__name__}: {error}" if error else "decoder returned None"
        record = {"name": "undecodable_frame", "bus": bus, "id": msg.arbitration_id,
                  "reason": reason}
        self._append(entry, S.record_json(record), t)
        self._mirror_to_log("logger", "undecodable_frame", {k: record[k] for k in ("bus", "id", "reason")}, t)

    def _append(self, entry: _Topic, payload: bytes, log_time_ns: int | None) -> None:
        t = self._clock() if log_time_ns is None else log_time_ns
        if not isinstance(t, int) or isinstance(t, bool) or t < 0:
            raise ConfigError("log_time_ns", f"expected integer nanoseconds >= 0, got {t!r}")
        entry.seq += 1
        self._writer.add_message(entry.id, t, payload, t, entry.seq)
        if self._live is not None:
            self._live.publish(entry.id, (t,), (payload,))
        self._after_add(len(payload), 1)

    def _after_add(self, payload_bytes: int, count: int) -> None:
        now = time.monotonic()
        self._messages += count
        self._open_bytes += payload_bytes + count * _MESSAGE_OVERHEAD
        if self._open_since is None:
            self._open_since = now
        if self._open_bytes > self._chunk_bytes or now - self._open_since >= self._chunk_seconds:
            self._flush_locked()

    def _flush_locked(self) -> None:
        self._writer.flush()
        if self._fsync:
            os.fsync(self._file.fileno())
        if self._open_since is not None:
            self._chunks += 1
        self._open_since = None
        self._open_bytes = 0

    def _flush_loop(self) -> None:
        # closes a chunk that got old while no record arrived (the hot path checks age only
        # when a record comes in)
        period = self._chunk_seconds / 4
        while not self._stop.wait(period):
            with self._lock:
                if self._closed:
                    return
                if self._open_since is None \
                        or time.monotonic() - self._open_since < self._chunk_seconds:
                    continue
                try:
                    self._flush_locked()
                except BaseException as err:  # re-raised by the next log call and by close()
                    self._thread_error = err
                    return


_RAW_SCHEMA_BYTES = S.canonical_schema(S.RAW_FRAME_SCHEMA)
_EVENT_SCHEMA_BYTES = S.canonical_schema(S.EVENT_SCHEMA)


class _PackedMessageIndex(MessageIndex):
    """A MessageIndex record written with one struct call for all its entries (the same bytes)."""

    def write(self, stream) -> None:
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(len(self.records) * 16)
        flat = [v for entry in self.records for v in entry]
        stream.write(struct.pack(f"<{len(flat)}Q", *flat))
        stream.finish_record()


_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log and publish time


def _add_messages(writer: Writer, channel_id: int, seq: int, times_ns: list, payloads: list) -> int:
    """``writer.add_message`` for many messages of one channel at once; returns their payload bytes.

    The mcap writer spends ~90 % of a small message in per-field record building; this packs each
    Message record with one struct call straight into the open chunk and updates the chunk's
    message index and the file's statistics exactly as ``add_message`` does (the round-trip tests
    read the files with mcap's own readers). Where the installed mcap lays its writer out
    differently, it falls back to ``add_message``.
    """
    n = len(payloads)
    if n == 0:
        return 0
    stats = getattr(writer, "_Writer__statistics", None)
    chunk = getattr(writer, "_Writer__chunk_builder", None)
    finalize = getattr(writer, "_Writer__maybe_finalize_chunk", None)
    buf = getattr(getattr(chunk, "record_writer", None), "_buffer", None)
    if stats is None or chunk is None or finalize is None or buf is None:
        size = 0
        for t, payload in zip(times_ns, payloads):
            seq += 1
            writer.add_message(channel_id, t, payload, t, seq)
            size += len(payload)
        return size
    index = chunk.message_indices.get(channel_id)
    if not index:
        index = chunk.message_indices[channel_id] = _PackedMessageIndex(channel_id=channel_id, records=[])
    records = index.records
    offset = buf.tell()
    pack = _MESSAGE_HEAD.pack
    write = buf.write
    size = 0
    for t, payload in zip(times_ns, payloads):
        seq += 1
        m = len(payload)
        records.append((t, offset))
        write(pack(0x05, 22 + m, channel_id, seq, t, t))
        write(payload)
        offset += 31 + m
        size += m
    lo, hi = min(times_ns), max(times_ns)
    if chunk.num_messages == 0:
        chunk.message_start_time = lo
    else:
        chunk.message_start_time = min(chunk.message_start_time, lo)
    chunk.message_end_time = max(chunk.message_end_time, hi)
    chunk.num_messages += n
    if stats.message_count == 0:
        stats.message_start_time = lo
    else:
        stats.message_start_time = min(lo, stats.message_start_time)
    stats.message_end_time = max(hi, stats.message_end_time)
    stats.channel_message_counts[channel_id] += n
    stats.message_count += n
    finalize()
    return size
