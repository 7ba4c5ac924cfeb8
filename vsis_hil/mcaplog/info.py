"""Summary of a bench log: topics, counts, rates, times, E2E faults, truncation.

E2E faults are counted by convention (``docs/logging.md``):

* events (topics ``/events/<node>``) whose ``name`` starts with ``e2e``; nodes log a fault as
  ``event(node, "e2e_fault", message=<message name>, outcome=<E2E outcome>)``;
* decoded records carrying a field ``e2e_status`` whose value is not OK. The status is numeric
  in decoded records, ``0`` meaning OK (the text ``"OK"`` is accepted too).

The logger counts the same faults as it writes them (:func:`~vsis_hil.mcaplog.schemas.e2e_fault_key`)
and puts them into the ``logger_stats`` metadata record at close, so a complete file is answered
without reading a single message record.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
from collections import Counter
from typing import Any

from mcap.records import Channel, Message, Metadata, Schema

from vsis_hil.mcaplog.reader import McapLog, TopicSummary, _schema_dict
from vsis_hil.mcaplog.schemas import E2E_STATUS_FIELD, e2e_fault_key, e2e_fault_list

__all__ = ["summarize", "iso_utc"]


def iso_utc(t_ns: int | None) -> str | None:
    """ISO 8601 UTC text of a Unix-epoch time in nanoseconds (microsecond resolution)."""
    if t_ns is None:
        return None
    t = _dt.datetime.fromtimestamp(t_ns // 1000 / 1e6, tz=_dt.timezone.utc)
    return t.isoformat(timespec="microseconds").replace("+00:00", "Z")


def summarize(path: str | os.PathLike, *, salvage: bool = False, full: bool = False) -> dict[str, Any]:
    """A JSON-able summary of the log (see ``vsis-hil log info --json``). A file damaged inside is
    refused (:class:`~vsis_hil.errors.InputFileError` naming the byte) unless ``salvage``, which
    summarises what comes before the damage.

    A complete file is answered from its summary section (statistics, channels, chunk and
    metadata indexes): the counts and times per topic come from the statistics and the chunks'
    message indexes, the E2E faults from the ``logger_stats`` record written at close (a file
    without them in ``logger_stats``, written by an older logger, has the chunks holding events
    opened instead). ``full`` (and every truncated or salvaged file) reads every record instead,
    checking every chunk's CRC; both give the same summary."""
    log = McapLog(path, salvage=salvage)
    if log.complete and not full:
        fast = _from_summary(log)
        if fast is not None:
            return fast
    topics: dict[str, TopicSummary] = {}
    by_channel: dict[int, TopicSummary] = {}
    schemas: dict[int, Schema] = {}
    metadata: dict[str, dict[str, str]] = {}
    # channels whose records need decoding for the E2E count: events, and decoded messages
    # whose schema has an e2e_status field
    watch: dict[int, str] = {}
    faults: Counter = Counter()
    start = end = None
    total = 0
    for record in log.records():
        if isinstance(record, Message):
            t = record.log_time
            summary = by_channel[record.channel_id]
            summary.add(t)
            total += 1
            start = t if start is None else min(start, t)
            end = t if end is None else max(end, t)
            kind = watch.get(record.channel_id)
            if kind is None:
                continue
            _count_fault(kind, summary.topic, record.data, faults)
        elif isinstance(record, Channel):
            schema = schemas.get(record.schema_id)
            schema_doc = _schema_dict(schema)
            if record.topic not in topics:
                topics[record.topic] = TopicSummary(record.topic, schema.name if schema else "",
                                                    schema=schema_doc)
            by_channel[record.id] = topics[record.topic]
            if record.topic.startswith("/events/"):
                watch[record.id] = "event"
            elif E2E_STATUS_FIELD in (schema_doc.get("properties") or {}):
                watch[record.id] = E2E_STATUS_FIELD
        elif isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Metadata):
            metadata[record.name] = dict(record.metadata)

    return _result(log, topics, total, start, end, e2e_fault_list(faults), metadata)


def _result(log, topics, total, start, end, faults, metadata) -> dict[str, Any]:
    duration_s = (end - start) / 1e9 if start is not None else 0.0
    return {
        "file": log.path,
        "truncated": log.truncated,
        "corrupt_at": log.corrupt_at,
        "file_bytes": log.file_bytes,
        "recovered_bytes": log.recovered_bytes,
        "messages": total,
        "start_time_ns": start,
        "end_time_ns": end,
        "start_time": iso_utc(start),
        "end_time": iso_utc(end),
        "duration_s": duration_s,
        "topics": [{"topic": s.topic, "schema": s.schema_name, "count": s.count,
                    "rate_hz": s.rate_hz,
                    "first_s": None if s.first_log_time_ns is None
                    else (s.first_log_time_ns - start) / 1e9,
                    "last_s": None if s.last_log_time_ns is None
                    else (s.last_log_time_ns - start) / 1e9}
                   for s in topics.values()],
        "e2e_faults": {"total": sum(f["count"] for f in faults), "faults": faults},
        "metadata": sorted(metadata),
        "logger_stats": _logger_stats(metadata.get("logger_stats")),
    }


def _from_summary(log: McapLog) -> dict[str, Any] | None:
    """:func:`summarize` of a complete file from its summary section; None when the file has no
    statistics or chunk indexes (then the records are read)."""
    import struct

    from mcap.reader import make_reader

    with open(log.path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None or not summary.chunk_indexes:
            return None
        stats = summary.statistics
        counts = stats.channel_message_counts
        topics: dict[str, TopicSummary] = {}
        by_channel: dict[int, TopicSummary] = {}
        watch: dict[int, str] = {}
        for cid in sorted(summary.channels):
            ch = summary.channels[cid]
            schema = summary.schemas.get(ch.schema_id)
            schema_doc = _schema_dict(schema)
            if ch.topic not in topics:
                topics[ch.topic] = TopicSummary(ch.topic, schema.name if schema else "", schema=schema_doc)
            by_channel[cid] = topics[ch.topic]
            if ch.topic.startswith("/events/"):
                watch[cid] = "event"
            elif E2E_STATUS_FIELD in (schema_doc.get("properties") or {}):
                watch[cid] = E2E_STATUS_FIELD
        # first and last log time per channel: the message index of the earliest (latest) chunks
        # holding it, until a chunk cannot hold an earlier (later) one
        index = struct.Struct("<BQHI")

        def times(chunk, cid):
            off = chunk.message_index_offsets[cid]
            f.seek(off)
            _op, _length, _cid, n = index.unpack(f.read(index.size))
            raw = f.read(n)
            ts = struct.unpack_from(f"<{n // 8}Q", raw)[0::2]
            return (min(ts), max(ts)) if ts else None

        holding: dict[int, list] = {}
        for c in summary.chunk_indexes:
            for cid in c.message_index_offsets:
                holding.setdefault(cid, []).append(c)
        for cid, chunks in holding.items():
            s = by_channel.get(cid)
            if s is None:
                continue
            first = last = None
            for c in sorted(chunks, key=lambda c: c.message_start_time):
                if first is not None and c.message_start_time > first:
                    break
                t = times(c, cid)
                if t is not None:
                    first = t[0] if first is None else min(first, t[0])
            for c in sorted(chunks, key=lambda c: c.message_end_time, reverse=True):
                if last is not None and c.message_end_time < last:
                    break
                t = times(c, cid)
                if t is not None:
                    last = t[1] if last is None else max(last, t[1])
            if first is not None:
                s.first_log_time_ns = first if s.first_log_time_ns is None else min(s.first_log_time_ns, first)
                s.last_log_time_ns = last if s.last_log_time_ns is None else max(s.last_log_time_ns, last)
        for cid, n in counts.items():
            if cid in by_channel:
                by_channel[cid].count += n
        total = stats.message_count
        start = stats.message_start_time if total else None
        end = stats.message_end_time if total else None
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        written = _logger_stats(metadata.get("logger_stats"))
        if written is not None and isinstance(written.get("e2e_faults"), list):
            faults = written["e2e_faults"]
        else:
            counted: Counter = Counter()
            wanted = [summary.channels[cid].topic for cid in watch if counts.get(cid)]
            if wanted:
                for _schema, channel, message in reader.iter_messages(topics=wanted, log_time_order=False):
                    _count_fault(watch[channel.id], channel.topic, message.data, counted)
            faults = e2e_fault_list(counted)
    return _result(log, topics, total, start, end, faults, metadata)


def _count_fault(kind: str, topic: str, payload: bytes, faults: Counter) -> None:
    """An E2E fault in a watched record (``kind`` "event" or "e2e_status", see the module docstring)."""
    key = e2e_fault_key(kind, topic, _json(payload))
    if key is not None:
        faults[key] += 1


def _json(payload: bytes) -> dict[str, Any]:
    try:
        data = json.loads(payload)
    except ValueError:
        return {}
    return data if isinstance(data, dict) else {}


def _json_value(text: str) -> Any:
    try:
        return json.loads(text)
    except ValueError:
        return None


def _logger_stats(record: dict[str, str] | None) -> dict[str, Any] | None:
    """The ``logger_stats`` record written at close (absent from a truncated file)."""
    if record is None:
        return None
    out: dict[str, Any] = {}
    for key, value in record.items():
        parsed = _json_value(value) if value[:1] in ("{", "[") else None
        if parsed is None:
            try:
                parsed = int(value)
            except ValueError:
                parsed = value
        out[key] = parsed
    return out
