"""Writing frame sequences in the CAN-log formats other tools read, and exporting bench logs.

``vsis-hil log export run.mcap --to candump|asc|blf|trc|csv|mat|mcap`` reads the raw frames of a
bench log (at their log times) and writes them with python-can's writers, so candump, Vector and
PEAK tools, ``cantools decode`` and python-can's own ``can_player`` read the result.

Channels
    candump logs name each frame's channel by its bus name (``fbw``, ``sim``). Formats with
    numbered channels (.asc, .blf, .trc) number the buses in protocol order from 1 (``fbw`` = 1,
    ``sim`` = 2; python-can reads them back as 0 and 1), which is the order
    :func:`~vsis_hil.replay.frames.resolve_channels` maps back.

CSV (``--to csv``)
    One file per message, ``<out>/<bus>.<Message>.csv``, because the messages have different
    rates: a wide file would need resampling or mostly empty cells, and per-message files are
    lossless. Columns: ``time_s`` (log time, s since the Unix epoch, microsecond digits),
    ``index`` (the frame's position in the whole log, so the interleaving of messages is kept),
    then ``<bus>.<Message>.<Signal>`` in the DBC's physical units, and for protected messages
    their ``Counter`` and ``Crc`` as recorded. ``<out>/index.yaml`` lists the files; replaying
    or reading it reproduces the exported frame sequence byte for byte. Frames whose id is not in
    the bus's DBC cannot be decoded and are counted as skipped.

MATLAB (``--to mat``)
    One struct per message, ``<bus>_<Message>``, fields ``time_s``, ``index`` and the DBC signal
    names (plus ``Counter``, ``Crc``): the layout :mod:`~vsis_hil.replay.inputs` reads without a
    mapping.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable, Sequence

import can
import numpy as np
import yaml

from vsis_hil.errors import ConfigError, InputFileError
from vsis_hil.protocol.dbc import Protocol, load_protocol

__all__ = ["EXPORT_FORMATS", "write_frames", "export_log", "default_output"]

#: export format -> suffix of its output
EXPORT_FORMATS: dict[str, str] = {"candump": ".log", "asc": ".asc", "blf": ".blf", "trc": ".trc",
                                  "csv": ".csv", "mat": ".mat", "mcap": ".mcap"}


def default_output(source: str | os.PathLike, to: str, bus: str | None = None) -> str:
    """``run.mcap`` -> ``run.log`` (``run.fbw.log`` for one bus); CSV: a directory ``run_csv``."""
    stem = Path(source).with_suffix("")
    if bus:
        stem = stem.with_name(f"{stem.name}.{bus}")
    if to == "csv":
        return f"{stem}_csv"
    return f"{stem}{EXPORT_FORMATS[to]}"


def _numbered(frames: Iterable[can.Message], protocol: Protocol) -> list[can.Message]:
    order = {b: i for i, b in enumerate(protocol.buses)}
    out = []
    for m in frames:
        c = can.Message(timestamp=m.timestamp, arbitration_id=m.arbitration_id,
                        is_extended_id=m.is_extended_id, is_remote_frame=m.is_remote_frame,
                        is_error_frame=m.is_error_frame, channel=order.get(m.channel, m.channel),
                        dlc=m.dlc, data=m.data, is_fd=m.is_fd, is_rx=m.is_rx,
                        bitrate_switch=m.bitrate_switch, check=False)
        out.append(c)
    return out


def write_frames(frames: Sequence[can.Message], path: str | os.PathLike, to: str,
                 protocol: Protocol | None = None) -> dict:
    """Write ``frames`` (``channel`` = bus name, ``timestamp`` = log time, s) as ``to``.

    Returns ``{"path": ..., "format": ..., "frames": n, "skipped_frames": k, "files": [...]}``
    (``files``: the CSV files written; ``skipped_frames``: CSV/.mat frames not in the DBC).
    """
    protocol = protocol or load_protocol()
    if to not in EXPORT_FORMATS:
        raise ConfigError("--to", f"expected one of {', '.join(EXPORT_FORMATS)}, got {to!r}")
    path = os.fspath(path)
    report = {"path": path, "format": to, "frames": len(frames), "skipped_frames": 0, "files": []}
    if to in ("csv", "mat"):
        tables, skipped = _tables(frames, protocol)
        report["skipped_frames"] = skipped
        report["frames"] = len(frames) - skipped
        if to == "csv":
            report["files"] = _write_csv(tables, path)
        else:
            _write_mat(tables, path)
        return report
    if to == "mcap":
        _write_mcap(frames, path, protocol)
        return report
    if to == "candump":
        writer = can.CanutilsLogWriter(path)
        todo = frames
    elif to == "asc":
        writer, todo = can.ASCWriter(path), _numbered(frames, protocol)
    elif to == "blf":
        writer, todo = can.BLFWriter(path), _numbered(frames, protocol)
    else:
        writer, todo = can.TRCWriter(path), _numbered(frames, protocol)
    with writer:
        for m in todo:
            writer.on_message_received(m)
    return report


def _write_mcap(frames: Sequence[can.Message], path: str, protocol: Protocol) -> None:
    from vsis_hil.mcaplog import McapLogger
    from vsis_hil.mcaplog.decoded import log_schemas
    from vsis_hil.replay.frames import protocol_decoder

    first = int(round(frames[0].timestamp * 1e9)) if frames else 0
    now = [max(first, 0)]

    with McapLogger(path, clock=lambda: now[0], schemas=log_schemas(protocol)) as log:
        listeners = {b: log.listener_for(b, decoder=protocol_decoder(protocol, b))
                     for b in protocol.buses}
        for m in frames:
            now[0] = max(int(round(m.timestamp * 1e9)), 0)
            listener = listeners.get(m.channel)
            if listener is None:
                log.log_frame(str(m.channel), m)
            else:
                listener.on_message_received(m)


def _tables(frames: Sequence[can.Message], protocol: Protocol):
    """Per (bus, message): rows ``(time, index, {dbc signal: value})``."""
    tables: dict[tuple[str, str], list] = {}
    skipped = 0
    by_id = {b: protocol.bus(b).by_id for b in protocol.buses}
    for i, m in enumerate(frames):
        codec = by_id.get(m.channel, {}).get(m.arbitration_id)
        if codec is None or m.is_error_frame or m.is_remote_frame or len(m.data) != codec.dlc:
            skipped += 1
            continue
        values = codec.decode(m.data)
        row = {s.dbc_name: values[s.py_name] for s in codec.signals if s.py_name in values}
        if codec.protected:
            row["Counter"] = m.data[1] & 0x0F
            row["Crc"] = m.data[0]
        tables.setdefault((m.channel, codec.name), []).append((m.timestamp, i, row))
    return tables, skipped


def _write_csv(tables: dict, out_dir: str) -> list[str]:
    os.makedirs(out_dir, exist_ok=True)
    files = []
    for (bus, name), rows in tables.items():
        fname = f"{bus}.{name}.csv"
        signals = list(rows[0][2])
        header = ["time_s", "index"] + [f"{bus}.{name}.{s}" for s in signals]
        with open(os.path.join(out_dir, fname), "w", encoding="utf-8", newline="") as f:
            f.write(",".join(header) + "\n")
            for t, i, row in rows:
                f.write(f"{t:.6f},{i}," + ",".join(repr(row[s]) for s in signals) + "\n")
        files.append(fname)
    index = {"time": "time_s", "index": "index", "files": files}
    with open(os.path.join(out_dir, "index.yaml"), "w", encoding="utf-8") as f:
        f.write("# frames exported by vsis-hil log export --to csv; replay with\n"
                "#   vsis-hil replay frames index.yaml\n")
        yaml.safe_dump(index, f, sort_keys=False)
    return files


def _write_mat(tables: dict, path: str) -> None:
    import scipy.io

    out = {}
    for (bus, name), rows in tables.items():
        struct = {"time_s": np.array([r[0] for r in rows]),
                  "index": np.array([r[1] for r in rows], dtype=float)}
        for s in rows[0][2]:
            struct[s] = np.array([r[2][s] for r in rows], dtype=float)
        out[f"{bus}_{name}"] = struct
    scipy.io.savemat(path, out, long_field_names=True, do_compression=True)


def export_log(source: str | os.PathLike, to: str, out: str | os.PathLike | None = None,
               bus: str | None = None, protocol: Protocol | None = None, *,
               mapping: str | os.PathLike | None = None, clip: bool = False, resample: bool = True) -> dict:
    """Export the raw frames of a bench MCAP log (or of any recording :func:`load_recording`
    reads: a CSV or .mat file with its ``mapping``, ``clip`` and ``resample`` as there) as
    ``to``; ``bus`` keeps one bus only."""
    from vsis_hil.replay.inputs import load_recording

    protocol = protocol or load_protocol()
    if to not in EXPORT_FORMATS:
        raise ConfigError("--to", f"expected one of {', '.join(EXPORT_FORMATS)}, got {to!r}")
    rec = load_recording(source, protocol=protocol, mapping=mapping, clip=clip, resample=resample)
    frames = rec.frames
    if bus is not None:
        if bus not in protocol.buses:
            raise ConfigError("--bus", f"expected a bus name ({', '.join(protocol.buses)}), got {bus!r}")
        frames = [m for m in frames if m.channel == bus]
    if not frames:
        raise InputFileError(f"{source}: no frames{f' on bus {bus}' if bus else ''} to export")
    target = os.fspath(out) if out is not None else default_output(source, to, bus)
    report = write_frames(frames, target, to, protocol)
    report["source"] = os.fspath(source)
    report["bus"] = bus
    report["recording"] = {"clipped": dict(rec.clipped), "resampled": dict(rec.resampled)}
    from vsis_hil.replay.frames import unknown_ids

    report["unknown_ids"] = unknown_ids(frames, protocol)
    return report
