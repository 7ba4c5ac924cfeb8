"""Reading recordings: CAN logs, our MCAP, CSV with a YAML mapping, MATLAB .mat.

:func:`load_recording` reads a whole file, checks every record and returns a
:class:`~vsis_hil.replay.frames.Recording`: nothing is replayed from a file that has a bad record
anywhere (no half-sent replays). A bad file raises :class:`~vsis_hil.errors.InputFileError` naming
the file and the line (text formats), the record (.blf, MCAP) or the sample (.mat) that failed.

=================  ====================================================================
suffix             read as
=================  ====================================================================
``.log``           candump ``-L`` log, python-can's ``CanutilsLogReader``
``.asc``           Vector ASCII log, ``can.ASCReader``
``.blf``           Vector binary log, ``can.BLFReader``
``.trc``           PEAK trace, ``can.TRCReader``
``.mcap``          bench log: raw frames (``/can/<bus>/raw``), or, if it has none, the decoded
                   topics (``/can/<bus>/<Message>``) encoded through the DBC
``.csv``           one time column plus signal columns; a YAML mapping names the DBC signal
                   and unit of each column (see ``docs/replay.md``); without one the header
                   must name columns ``[bus.]Message.Signal`` and a ``time_s`` column
``.mat``           MATLAB v4-v7 (scipy.io); v7.3 (HDF5) needs h5py. With a mapping, variables
                   (``a.b`` for a struct field) as CSV columns; without one, one struct per
                   message named ``<bus>_<Message>`` with fields ``time_s`` and DBC signals
``.yaml``          a mapping that lists its CSV/.mat files under ``files:`` (what
                   ``vsis-hil log export --to csv`` writes)
=================  ====================================================================

python-can's ASC and TRC readers skip lines they do not understand; here a line that looks like
a frame but produced none is an error, and a candump line must match the candump format exactly
(an odd number of data digits would otherwise be read as a short byte).

Signal recordings become frames row by row: a row gives one frame of every message mapped in it
whose columns are all filled (a row with all of a message's columns empty has no frame of it, so
multi-rate tables with blanks work; a partly filled message is an error). Values are encoded
strictly (DBC ranges); a recorded ``Counter``/``Crc`` column is put into the frame as recorded,
otherwise the alive counter runs from 0 and the CRC is computed.
"""

from __future__ import annotations

import csv
import math
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping

import can
import numpy as np
import yaml

from vsis_hil.errors import EncodeError, InputFileError, ProtocolError
from vsis_hil.protocol.codec import MessageCodec
from vsis_hil.protocol.dbc import Protocol, load_protocol
from vsis_hil.protocol.e2e import COUNTER_MODULO
from vsis_hil.replay.frames import Recording, resolve_channels

__all__ = ["load_recording", "read_can_log", "read_mcap_frames", "iter_mcap_raw", "load_mapping", "TableMapping",
           "UNITS", "unit_factor", "FORMATS", "format_of"]

#: suffix -> format name
FORMATS: dict[str, str] = {
    ".log": "candump", ".asc": "asc", ".blf": "blf", ".trc": "trc", ".mcap": "mcap",
    ".csv": "csv", ".mat": "mat", ".yaml": "yaml", ".yml": "yaml",
}

#: unit -> (dimension, factor to the dimension's SI unit). Conversion from unit u to unit v is
#: ``value * f_u / f_v`` when both have the same dimension.
UNITS: dict[str, tuple[str, float]] = {
    "rad": ("angle", 1.0), "deg": ("angle", math.pi / 180),
    "rad/s": ("angular rate", 1.0), "deg/s": ("angular rate", math.pi / 180),
    "rad/s^2": ("angular acceleration", 1.0), "deg/s^2": ("angular acceleration", math.pi / 180),
    "m": ("length", 1.0), "ft": ("length", 0.3048), "km": ("length", 1000.0),
    "m/s": ("speed", 1.0), "ft/min": ("speed", 0.3048 / 60), "ft/s": ("speed", 0.3048),
    "kt": ("speed", 1852.0 / 3600), "km/h": ("speed", 1 / 3.6),
    "g": ("acceleration", 9.80665), "m/s^2": ("acceleration", 1.0),
    "N": ("force", 1.0), "lbf": ("force", 4.4482216152605),
    "N.m": ("moment", 1.0), "A": ("current", 1.0),
    "s": ("time", 1.0), "ms": ("time", 1e-3), "us": ("time", 1e-6), "min": ("time", 60.0),
}

_E2E = {"Counter": "counter", "Crc": "crc"}


def unit_factor(unit_from: str, unit_to: str) -> float:
    """Factor converting a value in ``unit_from`` to ``unit_to``; ``ValueError`` if they differ
    in dimension or are unknown."""
    if unit_from == unit_to:
        return 1.0
    a, b = UNITS.get(unit_from), UNITS.get(unit_to)
    if a is None:
        raise ValueError(f"expected a known unit ({', '.join(UNITS)}), got {unit_from!r}")
    if b is None:
        raise ValueError(f"cannot convert {unit_from!r} to the DBC unit {unit_to!r}")
    if a[0] != b[0]:
        raise ValueError(f"cannot convert {unit_from!r} ({a[0]}) to the DBC unit {unit_to!r} ({b[0]})")
    return a[1] / b[1]


def format_of(path: str | os.PathLike, fmt: str | None = None) -> str:
    if fmt is not None:
        if fmt not in set(FORMATS.values()):
            raise InputFileError(f"{path}: expected a format ({', '.join(sorted(set(FORMATS.values())))}),"
                                 f" got {fmt!r}")
        return fmt
    suffix = Path(path).suffix.lower()
    try:
        return FORMATS[suffix]
    except KeyError:
        raise InputFileError(f"{path}: unknown recording format {suffix or '(no suffix)'!r}; "
                             f"expected one of {', '.join(FORMATS)}") from None


def load_recording(path: str | os.PathLike, *, protocol: Protocol | None = None,
                   mapping: str | os.PathLike | Mapping | None = None,
                   channel_map: Mapping[str, str] | None = None, fmt: str | None = None,
                   mcap_source: str = "auto", salvage: bool = False, clip: bool = False,
                   resample: bool = True) -> Recording:
    """Read and check a whole recording.

    Parameters
    ----------
    path : path
        The recording; its format follows from the suffix (:data:`FORMATS`) unless ``fmt``.
    protocol : Protocol, optional
        DBC contract to encode and map with; default :func:`load_protocol`.
    mapping : path or mapping, optional
        YAML mapping of a CSV or .mat file's columns to DBC signals.
    channel_map : mapping, optional
        Log channel (as text) -> bus name, for CAN logs.
    mcap_source : {"auto", "raw", "decoded"}
        For MCAP: the raw frames, the decoded topics, or raw when the file has any.
    clip : bool
        CSV and .mat: clamp values outside a signal's DBC range to it and count them
        (:attr:`Recording.clipped`) instead of refusing the file. Refused, the error lists every
        signal out of range with its first row and the number of rows.
    resample : bool
        CSV and .mat: a message recorded less often than its DBC cycle is resampled to the cycle
        by linear interpolation between its rows (noted in :attr:`Recording.resampled`); off:
        one frame per row, as recorded.

    Raises
    ------
    InputFileError
        The file is unreadable or has a bad record; the message names it.
    """
    path = os.fspath(path)
    protocol = protocol or load_protocol()
    kind = format_of(path, fmt)
    if not os.path.exists(path):
        raise InputFileError(f"{path}: no such file")
    if kind in ("candump", "asc", "blf", "trc"):
        frames = read_can_log(path, kind)
        channels = resolve_channels(frames, protocol, channel_map, path)
        return Recording(path, kind, frames, False, channels)
    if kind == "mcap":
        from vsis_hil.mcaplog.reader import McapLog

        frames, encoded = read_mcap_frames(path, protocol, mcap_source, salvage=salvage)
        channels = resolve_channels(frames, protocol, channel_map, path) if not encoded else {}
        log = McapLog(path, salvage=salvage)
        if log.corrupt:
            print(f"warning: {path}: corrupt at byte {log.corrupt_at}; replaying the {len(frames)} frames before "
                  f"it (--salvage)", file=sys.stderr)
        return Recording(path, kind, frames, encoded, channels, truncated=log.truncated or log.corrupt)
    if kind == "yaml":
        if mapping is not None:
            raise InputFileError(f"{path}: a mapping file is the recording itself; give no "
                                 f"separate mapping")
        spec = load_mapping(path, protocol)
        if not spec.files:
            raise InputFileError(f"{path}: expected a list of recording files under 'files:', "
                                 f"got none")
        tables = []
        for f in spec.files:
            sub = os.path.join(os.path.dirname(path), f)
            tables.extend(_tables_of(sub, format_of(sub), spec, protocol))
        resampled: dict = {}
        frames, clipped = _encode_tables(tables, protocol, clip, resample, resampled)
        return Recording(path, "csv" if all(f.endswith(".csv") for f in spec.files) else "mat",
                         frames, True, clipped=clipped, resampled=resampled)
    spec = load_mapping(mapping, protocol) if mapping is not None else None
    resampled = {}
    frames, clipped = _encode_tables(_tables_of(path, kind, spec, protocol), protocol, clip, resample, resampled)
    return Recording(path, kind, frames, True, clipped=clipped, resampled=resampled)


# ---------------------------------------------------------------- CAN logs via python-can
_CANDUMP_LINE = re.compile(
    r"^\(\d+(\.\d+)?\)\s+\S+\s+([0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})#"
    r"(R\d*|#[0-9A-Fa-f]([0-9A-Fa-f]{2})*|([0-9A-Fa-f]{2})*)(\s+[RTrt])?$")
# timestamp, channel number, hex id: a classic frame line (events have a word, not an id)
_ASC_FRAME_LIKE = re.compile(r"^\s*\S+\s+(\d+\s+[0-9A-Fa-f]+x?(\s|$)|CANFD\s)")


class _CountingLines:
    """Iterates a text file's lines and remembers the number of the last one handed out."""

    def __init__(self, f) -> None:
        self._f = f
        self.line = 0

    def __iter__(self):
        for text in self._f:
            self.line += 1
            yield text

    def __next__(self):
        self.line += 1
        return next(self._f)

    def readline(self):
        self.line += 1
        return self._f.readline()

    def close(self) -> None:
        self._f.close()

    @property
    def closed(self) -> bool:
        return self._f.closed

    @property
    def name(self) -> str:
        return self._f.name


def read_can_log(path: str, kind: str) -> list[can.Message]:
    """Every frame of a candump/.asc/.blf/.trc log in file order; ``timestamp`` in seconds and
    ``channel`` as the file names it. Error frames and remote frames are kept."""
    if kind == "blf":
        return _read_blf(path)
    readers = {"candump": can.CanutilsLogReader, "asc": can.ASCReader, "trc": can.TRCReader}
    try:
        text = open(path, encoding="utf-8", errors="strict")
    except OSError as err:
        raise InputFileError(f"{path}: cannot read: {err.strerror or err}") from err
    with text:
        try:
            lines = text.read().splitlines()
        except UnicodeDecodeError as err:
            raise InputFileError(f"{path}: not a text log ({err.reason} at byte {err.start})") from None
    if kind == "candump":
        for n, line in enumerate(lines, 1):
            s = line.strip()
            if s and not _CANDUMP_LINE.match(s):
                raise InputFileError(f"{path} line {n}: not a candump frame: {s[:80]!r}")
    counter = _CountingLines(open(path, encoding="utf-8"))
    produced: set[int] = set()
    frames: list[can.Message] = []
    try:
        reader = readers[kind](counter)
        for msg in reader:
            produced.add(counter.line)
            if not (msg.is_fd or msg.is_remote_frame or msg.is_error_frame) \
                    and len(msg.data) != msg.dlc:
                raise InputFileError(f"{path} line {counter.line}: DLC {msg.dlc} but "
                                     f"{len(msg.data)} data bytes")
            frames.append(msg)
    except InputFileError:
        raise
    except Exception as err:  # python-can readers raise ValueError, IndexError, KeyError, ...
        raise InputFileError(f"{path} line {counter.line}: cannot read frame: "
                             f"{type(err).__name__}: {err}") from err
    finally:
        counter.close()
    frame_like: Callable[[str], bool]
    if kind == "asc":
        frame_like = lambda s: bool(_ASC_FRAME_LIKE.match(s))  # noqa: E731
    elif kind == "trc":
        frame_like = lambda s: bool(s.strip()) and not s.lstrip().startswith(";")  # noqa: E731
    else:
        frame_like = lambda s: False  # noqa: E731
    for n, line in enumerate(lines, 1):
        if n not in produced and frame_like(line):
            raise InputFileError(f"{path} line {n}: not a frame python-can's {kind} reader "
                                 f"understands: {line.strip()[:80]!r}")
    if kind == "trc":
        # python-can's TRC reader gives the file's 1-based channel number; .asc and .blf
        # readers give 0-based numbers. Align TRC with them.
        for m in frames:
            if isinstance(m.channel, int) and m.channel >= 1:
                m.channel -= 1
    _check_times(path, frames, "line")
    return frames


def _read_blf(path: str) -> list[can.Message]:
    frames: list[can.Message] = []
    try:
        reader = can.BLFReader(path)
    except OSError as err:
        raise InputFileError(f"{path}: cannot read: {err.strerror or err}") from err
    except Exception as err:
        raise InputFileError(f"{path}: not a BLF file: {type(err).__name__}: {err}") from err
    try:
        for msg in reader:
            frames.append(msg)
    except Exception as err:
        raise InputFileError(f"{path} record {len(frames) + 1}: cannot read frame "
                             f"(after {len(frames)} good ones): {type(err).__name__}: {err}") from err
    finally:
        reader.stop()
    size = os.path.getsize(path)
    if reader.file_size and size < reader.file_size:
        raise InputFileError(f"{path}: truncated: the header says {reader.file_size} bytes, the "
                             f"file has {size} (read {len(frames)} frames)")
    return frames


def _check_times(path: str, frames: list, unit: str) -> None:
    for i, m in enumerate(frames):
        t = m.timestamp
        if not (isinstance(t, (int, float)) and math.isfinite(t)):
            raise InputFileError(f"{path} frame {i + 1}: expected a finite timestamp, got {t!r}")


# ---------------------------------------------------------------- MCAP
def read_mcap_frames(path: str, protocol: Protocol, source: str = "auto", *,
                     salvage: bool = False) -> tuple[list, bool]:
    """Frames of a bench MCAP log at their log times (s); ``encoded`` is True when they were
    encoded from decoded topics because the file has no raw frames (or ``source="decoded"``).

    The log time, not the frame's ``timestamp_s``, is the replay time base: it is the run's own
    time (wall time in real-time runs, simulated time in lock-step and offline runs), whereas
    ``timestamp_s`` is whatever clock the interface stamped with. The frames come in log-time
    order (file order within one log time).
    """
    from vsis_hil.mcaplog.reader import McapLog
    from vsis_hil.mcaplog.schemas import RAW_FRAME_SCHEMA_NAME

    if source not in ("auto", "raw", "decoded"):
        raise InputFileError(f"{path}: expected mcap source auto, raw or decoded, got {source!r}")
    log = McapLog(path, salvage=salvage)
    topics = log.topics()
    raw_topics = [t for t, s in topics.items() if s.schema_name == RAW_FRAME_SCHEMA_NAME]
    if source == "raw" or (source == "auto" and raw_topics):
        if not raw_topics:
            raise InputFileError(f"{path}: no raw frame topics (/can/<bus>/raw)")
        frames = list(iter_mcap_raw(log, raw_topics))
        encoded = False
    else:
        frames = _encode_decoded_topics(path, log, topics, protocol)
        encoded = True
    # a bench log holds each block's frames bus by bus, so file order runs back in time at every
    # switch (by up to a block, about a second); replay goes by log time. The sort is stable: the
    # frames of one tick keep their order
    frames.sort(key=_log_time)
    return frames, encoded


def _log_time(msg: can.Message) -> float:
    return msg.timestamp


def iter_mcap_raw(log, topics: Iterable[str]) -> Iterator[can.Message]:
    """The raw frames of ``topics`` (``/can/<bus>/raw``) of an open
    :class:`~vsis_hil.mcaplog.McapLog` in file order: ``timestamp`` = log time, s;
    ``channel`` = bus name."""
    path = log.path
    for msg in log.messages("/can/", list(topics)):
        try:
            d = msg.data
            yield can.Message(
                timestamp=msg.log_time_ns * 1e-9, arbitration_id=d["id"],
                is_extended_id=d["is_extended"], is_remote_frame=d["is_remote"],
                is_error_frame=d["is_error_frame"], channel=msg.topic.split("/")[2],
                dlc=d["dlc"], data=bytes.fromhex(d["data"]), is_fd=d["is_fd"],
                is_rx=d["is_rx"], bitrate_switch=d["bitrate_switch"], check=False)
        except (KeyError, ValueError, TypeError) as err:
            raise InputFileError(f"{path} record {msg.topic} sequence {msg.sequence}: bad raw "
                                 f"frame: {type(err).__name__}: {err}") from err


def _encode_decoded_topics(path: str, log, topics, protocol: Protocol) -> list:
    wanted: dict[str, MessageCodec] = {}
    for topic in topics:
        parts = topic.split("/")
        if len(parts) == 4 and parts[1] == "can" and parts[2] in protocol.buses:
            codec = protocol.bus(parts[2]).messages.get(parts[3])
            if codec is not None:
                wanted[topic] = codec
    if not wanted:
        raise InputFileError(f"{path}: neither raw frames nor decoded topics of the DBC's "
                             f"messages (/can/<bus>/<Message>)")
    counters: dict[str, int] = {}
    frames = []
    for msg in log.messages("/can/", wanted):
        codec = wanted[msg.topic]
        where = f"{path} record {msg.topic} sequence {msg.sequence}"
        values, e2e = _record_values(codec, msg.data, where)
        data = _encode_one(codec, values, e2e, counters, msg.topic, where)
        frames.append(can.Message(timestamp=msg.log_time_ns * 1e-9, arbitration_id=codec.frame_id,
                                  is_extended_id=codec.is_extended, data=data, channel=codec.bus,
                                  check=False))
    return frames


def _record_values(codec: MessageCodec, record: Mapping, where: str) -> tuple[dict, dict]:
    dbc_to_py = {s.dbc_name: s.py_name for s in codec.signals}
    values: dict[str, float] = {}
    e2e: dict[str, int] = {}
    for k, v in record.items():
        if codec.protected and (k in _E2E or k in _E2E.values()):
            e2e[_E2E.get(k, k)] = v
            continue
        py = k if k in codec.py_names else dbc_to_py.get(k)
        if py is None or py not in codec.py_names:
            raise InputFileError(f"{where}: field {k!r} is not a signal of {codec.name}")
        if v is None:
            raise InputFileError(f"{where}: signal {k!r} is null (NaN in the log)")
        values[py] = v
    return values, e2e


def _encode_one(codec: MessageCodec, values: Mapping[str, float], e2e: Mapping[str, Any],
                counters: dict, key, where: str) -> bytearray:
    """Encode one frame; recorded counter/CRC win over the running counter and computed CRC."""
    if codec.protected:
        if "counter" in e2e:
            counter = int(e2e["counter"])
        else:
            counter = counters.get(key, 0)
            counters[key] = (counter + 1) % COUNTER_MODULO
    else:
        counter = 0
    try:
        data = codec.encode(values, counter)
    except EncodeError as err:
        raise InputFileError(f"{where}: {err}") from None
    if codec.protected:
        if not 0 <= counter <= 15:
            raise InputFileError(f"{where}: {codec.name}.Counter: expected 0..15, got {counter}")
        if counter >= COUNTER_MODULO:  # an out-of-sequence counter as recorded; CRC recomputed
            from vsis_hil.protocol.e2e import frame_crc

            data[1] = (data[1] & 0xF0) | counter
            data[0] = frame_crc(codec.data_id, data)
        if "crc" in e2e:
            crc = int(e2e["crc"])
            if not 0 <= crc <= 255:
                raise InputFileError(f"{where}: {codec.name}.Crc: expected 0..255, got {crc}")
            data[0] = crc
    return data


# ---------------------------------------------------------------- mapping
@dataclass
class ColumnMap:
    """One mapped column: ``dbc value = column * scale + offset`` (unit conversion folded in)."""

    column: str
    bus: str
    message: str
    signal: str       # DBC signal name
    py_name: str      # Python name, or "counter"/"crc"
    scale: float = 1.0
    offset: float = 0.0


@dataclass
class TableMapping:
    """A parsed mapping file (see ``docs/replay.md``)."""

    source: str
    time_column: str = "time_s"
    time_scale: float = 1.0
    index_column: str | None = None
    columns: list[ColumnMap] = field(default_factory=list)
    constants: dict[tuple[str, str], dict[str, float]] = field(default_factory=dict)
    files: list[str] = field(default_factory=list)
    explicit: bool = True  # columns given (False: take them from the file's header)


_MAPPING_KEYS = {"time", "index", "signals", "constants", "files"}


def _target(protocol: Protocol, text: Any, where: str) -> tuple[MessageCodec, str, str]:
    """``[bus.]Message.Signal`` -> (codec, DBC signal, Python name)."""
    if not isinstance(text, str):
        raise InputFileError(f"{where}: expected 'Message.Signal' or 'bus.Message.Signal', got {text!r}")
    parts = text.split(".")
    if len(parts) == 2:
        bus, (msg, sig) = None, parts
    elif len(parts) == 3:
        bus, msg, sig = parts
    else:
        raise InputFileError(f"{where}: expected 'Message.Signal' or 'bus.Message.Signal', got {text!r}")
    try:
        codec = protocol.message(msg, bus)
    except ProtocolError as err:
        raise InputFileError(f"{where}: {err}") from None
    if codec.protected and sig in _E2E:
        return codec, sig, _E2E[sig]
    for s in codec.signals:
        if s.dbc_name == sig and s.dbc_name not in _E2E:
            return codec, sig, s.py_name
    names = ", ".join(s.dbc_name for s in codec.signals)
    raise InputFileError(f"{where}: message {codec.name} has no signal {sig!r} (has {names})")


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputFileError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def _signal_entries(signals: Mapping, name: str):
    """``(column, entry, where)`` of a mapping's ``signals``; a column given a list feeds every
    signal in it (``q: [SensorRates.Q, {signal: Other.Q, unit: deg/s}]``)."""
    for column, entry in signals.items():
        if isinstance(entry, list):
            if not entry:
                raise InputFileError(f"{name}: signals.{column}: expected one or more signals, got an empty list")
            for k, e in enumerate(entry):
                yield column, e, f"{name}: signals.{column}[{k}]"
        else:
            yield column, entry, f"{name}: signals.{column}"


def load_mapping(source: str | os.PathLike | Mapping | None, protocol: Protocol) -> TableMapping:
    """Parse and check a mapping (YAML file or an already loaded mapping).

    Every error names the file and the key path: ``m.yaml: signals.q: unit 'furlong': ...``.
    """
    if isinstance(source, Mapping):
        name, doc = "<mapping>", dict(source)
    else:
        name = os.fspath(source)
        from vsis_hil.config import load_yaml

        try:
            with open(name, "rb") as f:
                doc = load_yaml(f.read().decode("utf-8"))
        except IsADirectoryError:
            raise InputFileError(f"{name}: expected a mapping file, got a directory") from None
        except OSError as err:
            raise InputFileError(f"{name}: cannot read: {err.strerror or err}") from err
        except UnicodeDecodeError as err:
            raise InputFileError(f"{name}: expected UTF-8 text, got byte 0x{err.object[err.start]:02X} at offset "
                                 f"{err.start}") from None
        except yaml.YAMLError as err:
            mark = getattr(err, "problem_mark", None)
            line = f" line {mark.line + 1}" if mark is not None else ""
            raise InputFileError(f"{name}{line}: not valid YAML: "
                                 f"{getattr(err, 'problem', None) or err}") from None
    if doc is None:
        doc = {}
    if not isinstance(doc, Mapping):
        raise InputFileError(f"{name}: expected a mapping at the top level, got {type(doc).__name__}")
    unknown = sorted(set(doc) - _MAPPING_KEYS)
    if unknown:
        raise InputFileError(f"{name}: unknown key {unknown[0]!r} (expected {', '.join(sorted(_MAPPING_KEYS))})")
    spec = TableMapping(source=name)
    t = doc.get("time", "time_s")
    if isinstance(t, str):
        spec.time_column = t
    elif isinstance(t, Mapping):
        if set(t) - {"column", "unit"} or "column" not in t:
            raise InputFileError(f"{name}: time: expected {{column: NAME, unit: s|ms|us|min}}, got {dict(t)}")
        spec.time_column = str(t["column"])
        unit = t.get("unit", "s")
        if UNITS.get(unit, ("",))[0] != "time":
            raise InputFileError(f"{name}: time.unit: expected s, ms, us or min, got {unit!r}")
        spec.time_scale = UNITS[unit][1]
    else:
        raise InputFileError(f"{name}: time: expected a column name, got {t!r}")
    if "index" in doc:
        spec.index_column = str(doc["index"])
    signals = doc.get("signals")
    if signals is None:
        spec.explicit = False
    elif not isinstance(signals, Mapping) or not signals:
        raise InputFileError(f"{name}: signals: expected a mapping column -> Message.Signal, got {signals!r}")
    else:
        for column, entry, where in _signal_entries(signals, name):
            if isinstance(entry, str):
                entry = {"signal": entry}
            if not isinstance(entry, Mapping) or "signal" not in entry:
                raise InputFileError(f"{where}: expected Message.Signal or {{signal: ..., unit: ..., "
                                     f"scale: ..., offset: ...}}, got {entry!r}")
            extra = sorted(set(entry) - {"signal", "unit", "scale", "offset"})
            if extra:
                raise InputFileError(f"{where}: unknown key {extra[0]!r} (expected signal, unit, scale, offset)")
            codec, dbc, py = _target(protocol, entry["signal"], where)
            scale = _number(entry.get("scale", 1.0), f"{where}.scale")
            offset = _number(entry.get("offset", 0.0), f"{where}.offset")
            if "unit" in entry:
                sig_unit = next(s.unit for s in codec.signals if s.dbc_name == dbc)
                try:
                    k = unit_factor(str(entry["unit"]), sig_unit)
                except ValueError as err:
                    raise InputFileError(f"{where}.unit: {err}") from None
                if UNITS.get(str(entry["unit"]), ("",))[0] == "time" and k != 1.0:
                    raise InputFileError(f"{where}.unit: time units convert only the time column")
                scale, offset = scale * k, offset * k
            spec.columns.append(ColumnMap(str(column), codec.bus, codec.name, dbc, py, scale, offset))
    for key, value in (doc.get("constants") or {}).items():
        where = f"{name}: constants.{key}"
        codec, dbc, py = _target(protocol, key, where)
        spec.constants.setdefault((codec.bus, codec.name), {})[py] = _number(value, where)
    files = doc.get("files") or []
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        raise InputFileError(f"{name}: files: expected a list of file names, got {files!r}")
    spec.files = list(files)
    _check_complete(spec, protocol, name)
    return spec


def _check_complete(spec: TableMapping, protocol: Protocol, name: str) -> None:
    """Every signal of a mapped message must be a column or a constant (strict encoding)."""
    seen: dict[tuple[str, str], set[str]] = {}
    for c in spec.columns:
        got = seen.setdefault((c.bus, c.message), set())
        if c.py_name in got:
            raise InputFileError(f"{name}: signals: {c.message}.{c.signal} is mapped twice")
        got.add(c.py_name)
    for key in list(seen) + list(spec.constants):
        codec = protocol.message(key[1], key[0])
        have = seen.get(key, set()) | set(spec.constants.get(key, {}))
        missing = sorted(s.dbc_name for s in codec.signals if s.py_name in codec.py_names
                         and s.py_name not in have)
        if missing:
            raise InputFileError(f"{name}: message {codec.name}: signal(s) {', '.join(missing)} "
                                 f"neither mapped to a column nor given under constants")


# ---------------------------------------------------------------- tables (CSV, .mat)
@dataclass
class _Table:
    source: str
    time_s: np.ndarray
    index: np.ndarray | None
    columns: dict[str, np.ndarray]
    spec: TableMapping
    where: Callable[[int], str]


def _tables_of(path: str, kind: str, spec: TableMapping | None, protocol: Protocol) -> list[_Table]:
    if not os.path.exists(path):
        raise InputFileError(f"{path}: no such file")
    if kind == "csv":
        return [_read_csv(path, spec, protocol)]
    if kind == "mat":
        return _read_mat(path, spec, protocol)
    raise InputFileError(f"{path}: a mapping applies to CSV and .mat files, not {kind}")


def _header_spec(path: str, header: Iterable[str], protocol: Protocol,
                 base: TableMapping | None) -> TableMapping:
    """The mapping implied by a header of ``[bus.]Message.Signal`` columns."""
    spec = TableMapping(source=path, explicit=False)
    if base is not None:
        spec.time_column, spec.time_scale = base.time_column, base.time_scale
        spec.index_column, spec.constants = base.index_column, base.constants
    spec.index_column = spec.index_column or "index"
    for col in header:
        if col in (spec.time_column, spec.index_column):
            continue
        codec, dbc, py = _target(protocol, col, f"{path}: column {col!r} (no mapping given, so "
                                                 f"columns must be named Message.Signal)")
        spec.columns.append(ColumnMap(col, codec.bus, codec.name, dbc, py))
    _check_complete(spec, protocol, path)
    return spec


def _read_csv(path: str, spec: TableMapping | None, protocol: Protocol) -> _Table:
    try:
        f = open(path, encoding="utf-8", newline="")
    except OSError as err:
        raise InputFileError(f"{path}: cannot read: {err.strerror or err}") from err
    with f:
        rows = csv.reader(f)
        header = None
        line_of: list[int] = []
        body: list[list[str]] = []
        try:
            for row in rows:
                if not row or (row[0].lstrip().startswith("#") and header is None):
                    continue
                if header is None:
                    header = [h.strip() for h in row]
                    header_line = rows.line_num
                    continue
                if len(row) != len(header):
                    raise InputFileError(f"{path} line {rows.line_num}: expected {len(header)} "
                                         f"fields as in the header (line {header_line}), got {len(row)}")
                body.append(row)
                line_of.append(rows.line_num)
        except (csv.Error, UnicodeDecodeError) as err:
            raise InputFileError(f"{path} line {rows.line_num}: {err}") from None
    if header is None:
        raise InputFileError(f"{path}: empty file, expected a header line")
    if len(set(header)) != len(header):
        dup = next(h for h in header if header.count(h) > 1)
        raise InputFileError(f"{path} line {header_line}: column {dup!r} appears twice")
    if spec is None or not spec.explicit:
        spec = _header_spec(path, header, protocol, spec)
    pos = {h: i for i, h in enumerate(header)}
    for col in [spec.time_column] + [c.column for c in spec.columns]:
        if col not in pos:
            raise InputFileError(f"{path} line {header_line}: no column {col!r} (the mapping "
                                 f"{spec.source} names it)")

    def where(i: int) -> str:
        return f"{path} line {line_of[i]}"

    def column(name: str, allow_empty: bool) -> np.ndarray:
        j = pos[name]
        out = np.empty(len(body))
        for i, row in enumerate(body):
            cell = row[j].strip()
            if not cell:
                if not allow_empty:
                    raise InputFileError(f"{where(i)}: column {name!r} is empty")
                out[i] = np.nan
                continue
            try:
                out[i] = float(cell)
            except ValueError:
                raise InputFileError(f"{where(i)}: column {name!r}: expected a number, "
                                     f"got {cell!r}") from None
            if not math.isfinite(out[i]):
                raise InputFileError(f"{where(i)}: column {name!r}: expected a finite number, "
                                     f"got {cell!r}")
        return out

    time_s = column(spec.time_column, False) * spec.time_scale
    index = column(spec.index_column, False) if spec.index_column in pos else None
    cols = {c.column: column(c.column, True) for c in spec.columns}
    return _Table(path, time_s, index, cols, spec, where)


def _read_mat(path: str, spec: TableMapping | None, protocol: Protocol) -> list[_Table]:
    mat = _load_mat(path)
    if spec is not None and spec.explicit:
        def var(name: str) -> np.ndarray:
            node: Any = mat
            for part in name.split("."):
                if not isinstance(node, Mapping) or part not in node:
                    raise InputFileError(f"{path}: no variable {name!r} (the mapping "
                                         f"{spec.source} names it)")
                node = node[part]
            return _vector(path, name, node)

        time_s = var(spec.time_column) * spec.time_scale
        cols = {c.column: var(c.column) for c in spec.columns}
        index = var(spec.index_column) if spec.index_column else None
        return [_mat_table(path, spec, time_s, index, cols)]
    tables = []
    for name, node in mat.items():
        if name.startswith("__") or not isinstance(node, Mapping):
            continue
        time_name = spec.time_column if spec is not None else "time_s"
        if time_name not in node:
            raise InputFileError(f"{path}: struct {name!r} has no field {time_name!r}")
        bus, _, msg = name.partition("_") if "_" in name and name.split("_", 1)[0] in protocol.buses \
            else (None, "", name)
        try:
            codec = protocol.message(msg, bus)
        except ProtocolError as err:
            raise InputFileError(f"{path}: struct {name!r}: expected <bus>_<Message> of the DBC: {err}") from None
        sub = TableMapping(source=path, explicit=False, index_column="index", time_column=time_name)
        if spec is not None:
            sub.time_scale, sub.constants = spec.time_scale, spec.constants
        cols = {}
        for field_name, value in node.items():
            if field_name in (time_name, "index"):
                continue
            _, dbc, py = _target(protocol, f"{codec.bus}.{codec.name}.{field_name}",
                                 f"{path}: {name}.{field_name}")
            sub.columns.append(ColumnMap(f"{name}.{field_name}", codec.bus, codec.name, dbc, py))
            cols[f"{name}.{field_name}"] = _vector(path, f"{name}.{field_name}", value)
        _check_complete(sub, protocol, f"{path}: struct {name!r}")
        index = _vector(path, f"{name}.index", node["index"]) if "index" in node else None
        tables.append(_mat_table(path, sub, _vector(path, f"{name}.{time_name}", node[time_name])
                                 * sub.time_scale, index, cols))
    if not tables:
        raise InputFileError(f"{path}: no message structs (<bus>_<Message> with a time_s field) "
                             f"and no mapping given")
    return tables


def _mat_table(path, spec, time_s, index, cols) -> _Table:
    n = time_s.size
    for name, v in list(cols.items()) + ([("index", index)] if index is not None else []):
        if v.size != n:
            raise InputFileError(f"{path}: variable {name!r} has {v.size} samples, the time "
                                 f"vector {n}")

    def where(i: int) -> str:
        return f"{path} sample {i + 1} (t={time_s[i]:.6g} s)"

    for name, v in cols.items():
        bad = np.flatnonzero(np.isinf(v))
        if bad.size:
            raise InputFileError(f"{where(int(bad[0]))}: variable {name!r}: expected a finite "
                                 f"number, got {float(v[bad[0]])!r}")
    if not np.all(np.isfinite(time_s)):
        i = int(np.flatnonzero(~np.isfinite(time_s))[0])
        raise InputFileError(f"{path} sample {i + 1}: time is not a finite number")
    return _Table(path, time_s, index, cols, spec, where)


def _vector(path: str, name: str, value: Any) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputFileError(f"{path}: variable {name!r}: expected a numeric vector, "
                             f"got {type(value).__name__}") from None
    if v.ndim > 1 and sum(d > 1 for d in v.shape) > 1:
        raise InputFileError(f"{path}: variable {name!r}: expected a vector, got shape {v.shape}")
    return v.reshape(-1)


def _load_mat(path: str) -> dict:
    import scipy.io

    try:
        return scipy.io.loadmat(path, simplify_cells=True)
    except NotImplementedError:  # scipy: "Please use HDF reader for matlab v7.3 files"
        return _load_mat73(path)
    except Exception as err:  # scipy raises MatReadError, ValueError, TypeError, OSError, ...
        raise InputFileError(f"{path}: not a MATLAB .mat file scipy can read: {err}") from err


def _load_mat73(path: str) -> dict:
    try:
        import h5py
    except ImportError:
        raise InputFileError(f"{path}: MATLAB v7.3 (HDF5) file; reading it needs the h5py "
                             f"package (pip install h5py), or save it with -v7") from None

    def walk(group) -> dict:
        out = {}
        for key, item in group.items():
            if key.startswith("#"):
                continue
            if isinstance(item, h5py.Group):
                out[key] = walk(item)
            else:
                out[key] = np.asarray(item).T  # MATLAB writes column-major
        return out

    try:
        with h5py.File(path, "r") as f:
            return walk(f)
    except OSError as err:
        raise InputFileError(f"{path}: cannot read the HDF5 .mat file: {err}") from err


def _resampled(rows: list, codec, tab, resample: bool, resampled: dict) -> list:
    """A message recorded less often than its DBC cycle (rows more than 1.5 cycles apart, median),
    resampled to the cycle from its checked rows ``(where, time, order, values, e2e)``
    (``resample``): continuous signals by linear interpolation, integer ones (flags, states) held
    from the last row; noted in ``resampled``; a message with recorded Counter/Crc
    columns is kept as recorded (its E2E sequence is the recording's)."""
    cycle = (codec.cycle_time_ms or 0) / 1000.0
    if not resample or cycle <= 0 or len(rows) < 2 or any(r[4] for r in rows):
        return rows
    times = np.array([r[1] for r in rows])
    step = float(np.median(np.diff(times)))
    if step <= 1.5 * cycle:
        return rows
    grid = times[0] + cycle * np.arange(int((times[-1] - times[0]) / cycle + 1e-9) + 1)
    keys = list(rows[0][3])
    discrete = {sig.py_name for sig in codec.signals if sig.integer}
    held = np.searchsorted(times, grid, side="right") - 1  # the last row at or before each frame
    series = {}
    for k in keys:
        col = np.array([r[3][k] for r in rows], dtype=float)
        # integers (flags, states, counts) are held; the others interpolated linearly
        series[k] = col[held] if k in discrete else np.interp(grid, times, col)
    order = grid if tab.index is None else np.interp(grid, times, np.array([r[2] for r in rows]))
    resampled[codec.name] = {"recorded_ms": round(step * 1000.0, 3), "cycle_ms": codec.cycle_time_ms,
                             "rows": len(rows), "frames": int(grid.size)}
    return [(f"{tab.source}: {codec.name} resampled at t={t:.6g} s", float(t), float(o),
             {key: float(series[key][k]) for key in keys}, {})
            for k, (t, o) in enumerate(zip(grid, order))]


def _encode_tables(tables: list[_Table], protocol: Protocol, clip: bool = False, resample: bool = True,
                   resampled: dict | None = None) -> tuple[list[can.Message], dict[str, int]]:
    """Encode every table row into frames; merged in recorded order (``index``) or by time.
    Values outside a signal's DBC range are clamped and counted with ``clip``; without it every
    such signal is reported at once (its first row, the rows, the values' extremes) and nothing
    is encoded. A message recorded less often than its DBC cycle is resampled to it
    (:func:`_resampled`, noted in ``resampled``) unless ``resample`` is off. Returns the frames
    and the clamped rows per ``Message.Signal``."""
    resampled = {} if resampled is None else resampled
    keyed: list[tuple[float, int, int, can.Message]] = []
    #: "Message.Signal" -> [first (table, row), where, value, rows, lowest, highest, signal]
    outside: dict[str, list] = {}
    for ti, tab in enumerate(tables):
        spec = tab.spec
        groups: dict[tuple[str, str], list[ColumnMap]] = {}
        for c in spec.columns:
            groups.setdefault((c.bus, c.message), []).append(c)
        prev = -math.inf
        for i, t in enumerate(tab.time_s):
            if t < prev:
                raise InputFileError(f"{tab.where(i)}: time {t:.9g} s is before the previous "
                                     f"row's {prev:.9g} s")
            prev = t
        counters: dict = {}
        seq = 0
        for (bus, name), cols in groups.items():
            codec = protocol.message(name, bus)
            limits = {s.py_name: s for s in codec.signals}
            const = spec.constants.get((bus, name), {})
            arrays = [(c, tab.columns[c.column]) for c in cols]
            rows = []  # (row index, where, time, order, raw values)
            for i in range(tab.time_s.size):
                raw = [(c, a[i]) for c, a in arrays]
                filled = [not math.isnan(v) for _, v in raw]
                if not any(filled):
                    continue
                if not all(filled):
                    empty = [c.column for (c, _), ok in zip(raw, filled) if not ok]
                    raise InputFileError(f"{tab.where(i)}: message {name} is partly filled: "
                                         f"column {empty[0]!r} empty")
                rows.append((i, tab.where(i), float(tab.time_s[i]),
                             float(tab.index[i] if tab.index is not None else tab.time_s[i]), raw))
            done = []  # (where, time, order, values, e2e): checked, in the DBC units
            for i, where, t_row, order, raw in rows:
                values = dict(const)
                e2e = {}
                for c, v in raw:
                    v = float(v) * c.scale + c.offset
                    if c.py_name in ("counter", "crc") and c.signal in _E2E:
                        if v != int(v):
                            raise InputFileError(f"{where}: column {c.column!r}: "
                                                 f"{name}.{c.signal} must be an integer, got {v!r}")
                        e2e[c.py_name] = int(v)
                    else:
                        sig = limits[c.py_name]
                        eps = abs(sig.scale) * 1e-6
                        if math.isfinite(v) and not sig.minimum - eps <= v <= sig.maximum + eps:
                            key = f"{name}.{sig.dbc_name}"
                            o = outside.get(key)
                            if o is None:
                                o = outside[key] = [(ti, i), where, v, 0, v, v, sig]
                            o[3] += 1
                            o[4], o[5] = min(o[4], v), max(o[5], v)
                            v = min(max(v, sig.minimum), sig.maximum)
                        values[c.py_name] = v
                done.append((where, t_row, order, values, e2e))
            for where, t_row, order, values, e2e in _resampled(done, codec, tab, resample, resampled):
                data = _encode_one(codec, values, e2e, counters, (bus, name), where)
                keyed.append((order, ti, seq, can.Message(
                    timestamp=t_row, arbitration_id=codec.frame_id,
                    is_extended_id=codec.is_extended, data=data, channel=bus, check=False)))
                seq += 1
        # a message given only as constants: a frame at its DBC cycle over the table's time span
        # (once, at the first row, for a message without a cycle)
        for (bus, name), const in spec.constants.items():
            if (bus, name) in groups or not tab.time_s.size:
                continue
            codec = protocol.message(name, bus)
            t0, t1 = float(tab.time_s[0]), float(tab.time_s[-1])
            cycle = (codec.cycle_time_ms or 0) / 1000.0
            times = [t0 + k * cycle for k in range(int((t1 - t0) / cycle + 1e-9) + 1)] if cycle > 0 else [t0]
            for t in times:
                data = _encode_one(codec, dict(const), {}, counters, (bus, name), f"{tab.source}: constants of {name}")
                order = t if tab.index is None else float(np.interp(t, tab.time_s, tab.index))
                keyed.append((order, ti, seq, can.Message(timestamp=t, arbitration_id=codec.frame_id,
                                                         is_extended_id=codec.is_extended, data=data,
                                                         channel=bus, check=False)))
                seq += 1
    if tables and all(t.index is not None for t in tables):
        keyed.sort(key=lambda k: k[0])
    else:
        # rows in time order; at equal times, the row's messages in mapping order
        keyed.sort(key=lambda k: (k[3].timestamp, k[1], k[2]))
    if outside and not clip:
        parts = []
        for key, (_first, where, v, n, lo, hi, sig) in sorted(outside.items(), key=lambda kv: kv[1][0]):
            unit = f" {sig.unit}" if sig.unit else ""
            parts.append(f"{where}: {key} ({sig.py_name}): expected {sig.minimum:g}..{sig.maximum:g}{unit}, "
                         f"got {v!r}" + (f" ({n} rows out of range, {lo:.6g}..{hi:.6g})" if n > 1 else ""))
        raise InputFileError("; ".join(parts) + " (--clip clamps them to the range and counts them)")
    return [k[3] for k in keyed], {key: o[3] for key, o in outside.items()}
