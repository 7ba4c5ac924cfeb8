"""Recordings as frame sequences, and the mapping of a log's channels to the bench's buses.

Every input format ends up as a :class:`Recording`: a list of ``can.Message`` in file order whose
``timestamp`` is the log time in seconds and whose ``channel`` is a bench bus name (``fbw``,
``sim``). Tabular inputs (CSV, .mat, decoded MCAP topics) are encoded into frames through the DBC
codec, so every recording can be replayed as frames and decoded back for the live nodes.

Channel mapping (:func:`resolve_channels`): a log names its channels its own way (candump:
``vcan0``; .asc/.blf/.trc: numbers; our MCAP: the bus name). A channel maps to a bus

1. as the user says (``{"vcan0": "fbw", "1": "sim"}``);
2. by name, when it is a bus name;
3. by number, python-can's 0-based channel number in bus order (``0`` -> ``fbw``, ``1`` -> ``sim``;
   file channel 1 and 2 of an .asc/.blf/.trc file), which is how :mod:`~vsis_hil.replay.export`
   writes them;
4. by frame ids, when every frame id of the channel (leaving out the ids all buses share, the
   clock frames) belongs to exactly one bus.

Otherwise :class:`~vsis_hil.errors.InputFileError` names the channel and asks for a mapping.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

import can

from vsis_hil.errors import InputFileError
from vsis_hil.protocol.dbc import Protocol

__all__ = ["Recording", "resolve_channels", "protocol_decoder", "decode_frames", "MessageSeries",
           "without_messages"]


@dataclass
class Recording:
    """A recording ready to replay.

    Attributes
    ----------
    path : str
        The file it came from.
    format : str
        ``candump``, ``asc``, ``blf``, ``trc``, ``mcap``, ``csv`` or ``mat``.
    frames : list of can.Message
        In file order; ``timestamp`` = log time, s; ``channel`` = bus name.
    encoded : bool
        The frames were encoded from recorded signal values (CSV, .mat, decoded MCAP topics)
        rather than recorded as frames.
    channels : dict
        Source channel (as the file names it, as text) -> bus name.
    truncated : bool
        An MCAP log without its footer (its writer was killed): the frames up to its last
        complete chunk.
    clipped : dict
        ``"Message.Signal"`` -> rows whose value was clamped to the DBC range (``--clip``).
    resampled : dict
        Message -> how it was resampled to its DBC cycle (recorded interval, cycle, rows, frames).
    """

    path: str
    format: str
    frames: list
    encoded: bool = False
    channels: dict = field(default_factory=dict)
    truncated: bool = False
    clipped: dict = field(default_factory=dict)
    resampled: dict = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        if not self.frames:
            return 0.0
        return self.frames[-1].timestamp - self.frames[0].timestamp

    def counts(self) -> dict[str, int]:
        """Frames per bus."""
        out: dict[str, int] = {}
        for m in self.frames:
            out[m.channel] = out.get(m.channel, 0) + 1
        return out

    def summary(self) -> dict[str, Any]:
        return {"path": self.path, "format": self.format, "frames": len(self.frames),
                "frames_per_bus": self.counts(), "duration_s": self.duration_s,
                "encoded_from_signals": self.encoded, "channels": dict(self.channels),
                "truncated": self.truncated, "clipped": dict(self.clipped), "resampled": dict(self.resampled)}


def _key(channel: Any) -> str:
    return "" if channel is None else str(channel)


def resolve_channels(frames: list, protocol: Protocol, channel_map: Mapping[str, str] | None,
                     path: str) -> dict[str, str]:
    """Set every frame's ``channel`` to its bus name (rules in the module docstring).

    Returns the mapping used, source channel text -> bus. Raises :class:`InputFileError` for a
    channel that maps to no bus, or :class:`ConfigError`-like text for a mapping to an unknown bus.
    """
    buses = list(protocol.buses)
    user = {str(k): v for k, v in (channel_map or {}).items()}
    for src, bus in user.items():
        if bus not in protocol.buses:
            raise InputFileError(f"{path}: channel mapping {src}={bus}: expected a bus name "
                                 f"({', '.join(buses)}), got {bus!r}")
    ids: dict[str, set[int]] = {}
    for m in frames:
        ids.setdefault(_key(m.channel), set()).add(m.arbitration_id)
    bus_ids = {b: set(protocol.bus(b).by_id) for b in buses}
    shared = set.intersection(*bus_ids.values()) if bus_ids else set()
    resolved: dict[str, str] = {}
    for src, seen in ids.items():
        if src in user:
            resolved[src] = user[src]
        elif src in protocol.buses:
            resolved[src] = src
        elif src.isdigit() and int(src) < len(buses):
            resolved[src] = buses[int(src)]
        else:
            own = seen - shared
            fits = [b for b in buses if own and own <= bus_ids[b]]
            if len(fits) != 1:
                why = ("its frame ids fit no single bus" if own else "it carries only frames every "
                       "bus has")
                shown = src or "(none)"
                raise InputFileError(
                    f"{path}: channel {shown!r} maps to no bus ({why}); map it, e.g. "
                    f"--map {src or 'CHANNEL'}={buses[0]}")
            resolved[src] = fits[0]
    for m in frames:
        m.channel = resolved[_key(m.channel)]
    return resolved


def protocol_decoder(protocol: Protocol, bus: str):
    """A :class:`~vsis_hil.mcaplog.McapLogger` decoder for bus ``bus``: ``(message name,
    {DBC signal name: value})``, ``None`` for an id not in the DBC
    (:func:`vsis_hil.mcaplog.decoded.log_decoder`: the names every bench log's decoded topics carry)."""
    from vsis_hil.mcaplog.decoded import log_decoder

    return log_decoder(protocol, bus)


@dataclass
class MessageSeries:
    """The decoded frames of one message: times and Python-named signal columns."""

    bus: str
    name: str
    time_s: list = field(default_factory=list)
    values: dict = field(default_factory=dict)
    data: list = field(default_factory=list)

    def as_arrays(self) -> tuple[Any, dict]:
        import numpy as np

        return np.asarray(self.time_s), {k: np.asarray(v) for k, v in self.values.items()}


def decode_frames(frames: Iterable[can.Message], protocol: Protocol
                  ) -> dict[tuple[str, str], MessageSeries]:
    """Decode frames (``channel`` = bus name) into one :class:`MessageSeries` per message;
    frames whose id the bus's DBC lacks are skipped."""
    out: dict[tuple[str, str], MessageSeries] = {}
    by_id = {b: protocol.bus(b).by_id for b in protocol.buses}
    for m in frames:
        codec = by_id.get(m.channel, {}).get(m.arbitration_id)
        if codec is None or m.is_error_frame or m.is_remote_frame or len(m.data) < codec.dlc:
            continue
        key = (m.channel, codec.name)
        s = out.get(key)
        if s is None:
            s = out[key] = MessageSeries(m.channel, codec.name,
                                         values={n: [] for n in sorted(codec.py_names)})
        s.time_s.append(m.timestamp)
        s.data.append(bytes(m.data))
        for k, v in codec.decode(m.data).items():
            s.values[k].append(v)
    return out


def without_messages(frames: Iterable[can.Message], protocol: Protocol, names: Iterable[str]) -> list:
    """``frames`` less those of the DBC messages ``names`` (on any bus), e.g. ``Clock`` and
    ``ClockAck`` of a lock-step log, which would step lock-step nodes listening on the bus."""
    names = set(names)
    known = {c.name for c in protocol.all_messages()}
    unknown = sorted(names - known)
    if unknown:
        from vsis_hil.errors import ConfigError

        raise ConfigError("--skip", f"expected DBC message names, got {unknown[0]!r}")
    drop = {(c.bus, c.frame_id) for c in protocol.all_messages() if c.name in names}
    return [m for m in frames if (m.channel, m.arbitration_id) not in drop]


def unknown_ids(frames: Iterable[can.Message], protocol: Protocol) -> dict[str, int]:
    """``"bus 0xID"`` -> frames whose id no DBC message of their bus has (error frames and frames
    of a channel that is no bus are not counted here)."""
    by_id = {b: protocol.bus(b).by_id for b in protocol.buses}
    out: dict[str, int] = {}
    for m in frames:
        ids = by_id.get(m.channel)
        if ids is None or m.is_error_frame or m.arbitration_id in ids:
            continue
        key = f"{m.channel} 0x{m.arbitration_id:03X}"
        out[key] = out.get(key, 0) + 1
    return out


class FrameCodecs:
    """Each recorded frame's DBC message on its bus (:meth:`of`), counting the frames of an id no
    message of their bus has in :attr:`unknown` (``"bus 0xID"`` -> frames). Unlike
    :func:`unknown_ids` it counts every frame it cannot deliver, error frames and frames of a
    channel that is no bus included: a replay says what it left out."""

    def __init__(self, protocol: Protocol) -> None:
        self._by_id = {b: protocol.bus(b).by_id for b in protocol.buses}
        self.unknown: dict[str, int] = {}

    def of(self, m: can.Message):
        """``m``'s message codec, or None (counted) for an id its bus does not have."""
        codec = self._by_id.get(m.channel, {}).get(m.arbitration_id)
        if codec is None:
            key = f"{m.channel} 0x{m.arbitration_id:03X}"
            self.unknown[key] = self.unknown.get(key, 0) + 1
        return codec


def unknown_ids_warning(path: str, counts: Mapping[str, int], what: str) -> str:
    """One warning line naming the unknown ids and what happened to their frames."""
    return (f"warning: {path}: {sum(counts.values())} frames of ids no DBC message has, {what}: "
            + ", ".join(f"{k} ({n})" for k, n in sorted(counts.items())))
