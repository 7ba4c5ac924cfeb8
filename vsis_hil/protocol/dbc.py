"""Loading and checking the DBC contract.

:func:`load_protocol` reads one DBC file per bus (default: the files shipped in :mod:`can_dbc`),
with cantools in strict mode, then checks what cantools does not: duplicate frame ids (cantools only
warns), every signal's Python name (:func:`~vsis_hil.protocol.names.python_name`) unique in its
message, the E2E layout of protected messages, ranges representable in the signal's bits, the
required messages and signals present, the codec's supported subset (little endian, integer, not
multiplexed) and what :class:`~vsis_hil.protocol.contract.Contract` reads from the DBC (node ids,
heartbeats, the clock). Any finding stops the bench with a :class:`~vsis_hil.errors.ProtocolError`
listing them.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Iterable, Mapping

from vsis_hil.errors import ProtocolError
from vsis_hil.protocol.codec import MessageCodec, SignalCodec
from vsis_hil.protocol.names import REQUIRED_MESSAGES, python_name, signal_table

DEFAULT_DBC_FILES: dict[str, str] = {"fbw": "vsis_fbw.dbc", "sim": "vsis_sim.dbc"}


def default_dbc_paths() -> dict[str, Path]:
    base = resources.files("can_dbc")
    return {bus: Path(str(base.joinpath(name))) for bus, name in DEFAULT_DBC_FILES.items()}


@dataclass
class BusProtocol:
    """The messages of one bus."""

    name: str
    path: Path
    db: object  # cantools.database.can.Database
    messages: dict[str, MessageCodec] = field(default_factory=dict)
    by_id: dict[int, MessageCodec] = field(default_factory=dict)
    nominal_bitrate: int = 1_000_000


@dataclass
class Protocol:
    """All buses of a deployment, compiled."""

    buses: dict[str, BusProtocol]

    def bus(self, name: str) -> BusProtocol:
        try:
            return self.buses[name]
        except KeyError:
            raise ProtocolError(f"no bus {name!r} in the protocol (have {', '.join(self.buses)})") from None

    def message(self, name: str, bus: str | None = None) -> MessageCodec:
        """The codec of message ``name`` (on ``bus``; needed only for names on several buses)."""
        if bus is not None:
            try:
                return self.buses[bus].messages[name]
            except KeyError:
                self.bus(bus)
                raise ProtocolError(f"bus {bus!r} has no message {name!r}") from None
        unique = self.__dict__.get("_unique")
        if unique is None:  # names on exactly one bus; built once (the nodes look codecs up every tick)
            unique = {}
            for b in self.buses.values():
                for n, c in b.messages.items():
                    unique[n] = None if n in unique else c
            self.__dict__["_unique"] = unique
        codec = unique.get(name)
        if codec is not None:
            return codec
        found = [b.messages[name] for b in self.buses.values() if name in b.messages]
        if not found:
            raise ProtocolError(f"no message {name!r} in the protocol")
        if len(found) > 1:
            raise ProtocolError(f"message {name!r} is on several buses "
                                f"({', '.join(m.bus for m in found)}); name the bus")
        return found[0]

    def bus_of(self, name: str) -> str:
        return self.message(name).bus

    @property
    def contract(self):
        """What the bus defines, read from these DBC files (:class:`~vsis_hil.protocol.contract.Contract`), built once."""
        c = self.__dict__.get("_contract")
        if c is None:
            from vsis_hil.protocol.contract import Contract

            c = self.__dict__["_contract"] = Contract(self)
        return c

    def all_messages(self) -> Iterable[MessageCodec]:
        for b in self.buses.values():
            yield from b.messages.values()


def _attr(obj, name, default=None):
    attrs = getattr(getattr(obj, "dbc", None), "attributes", None) or {}
    a = attrs.get(name)
    return default if a is None else a.value


def _compile_bus(bus: str, path: Path, findings: list[str]) -> BusProtocol:
    import cantools  # parsing only; the hot path uses the compiled codec

    try:
        db = cantools.database.load_file(str(path), strict=True)
    except FileNotFoundError:
        raise ProtocolError(f"DBC file for bus {bus!r} not found: {path}") from None
    except Exception as err:  # cantools raises several parse error types
        raise ProtocolError(f"{path}: cannot load DBC: {err}") from err
    bp = BusProtocol(name=bus, path=path, db=db,
                     nominal_bitrate=int(_attr(db, "Baudrate", 1_000_000) or 1_000_000))
    seen_ids: dict[int, str] = {}
    for m in db.messages:
        where = f"{path.name}: {m.name}"
        if m.frame_id in seen_ids:
            findings.append(f"{where}: duplicate frame id 0x{m.frame_id:X} (also {seen_ids[m.frame_id]})")
            continue
        seen_ids[m.frame_id] = m.name
        if m.name in bp.messages:
            findings.append(f"{where}: duplicate message name")
            continue
        data_id = _attr(m, "E2EDataID", 0) or None
        sigs = []
        for s in m.signals:
            swhere = f"{where}.{s.name}"
            if s.byte_order != "little_endian":
                findings.append(f"{swhere}: expected little-endian byte order, got {s.byte_order}")
            if s.is_float:
                findings.append(f"{swhere}: float signals are not supported by the bench codec")
            if s.is_multiplexer or s.multiplexer_ids:
                findings.append(f"{swhere}: multiplexed signals are not supported by the bench codec")
            if s.start + s.length > 8 * m.length:
                findings.append(f"{swhere}: bits {s.start}..{s.start + s.length - 1} do not fit "
                                f"in {m.length} bytes")
            lo_raw = -(1 << (s.length - 1)) if s.is_signed else 0
            hi_raw = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
            scale, offset = float(s.scale), float(s.offset)
            lo_phys, hi_phys = sorted((lo_raw * scale + offset, hi_raw * scale + offset))
            if s.minimum is None or s.maximum is None:
                findings.append(f"{swhere}: expected a [min|max] range, got none")
                mn, mx = lo_phys, hi_phys
            else:
                mn, mx = float(s.minimum), float(s.maximum)
                tol = abs(scale) * 0.5
                if mn < lo_phys - tol or mx > hi_phys + tol:
                    findings.append(f"{swhere}: range [{mn:g}|{mx:g}] not representable in "
                                    f"{s.length} bits (max [{lo_phys:g}|{hi_phys:g}])")
            if data_id is not None and s.name in ("Crc", "Counter"):
                py = s.name.lower()
            else:
                py = python_name(m.name, s.name, s.unit or "")
                if not py.isidentifier():
                    findings.append(f"{swhere}: Python name {py!r} is not an identifier")
                    continue
                twin = next((o.dbc_name for o in sigs if o.py_name == py), None)
                if twin is not None:
                    findings.append(f"{swhere}: Python name {py!r} also names {twin}")
                    continue
            sigs.append(SignalCodec(
                dbc_name=s.name, py_name=py, start=s.start, length=s.length, signed=s.is_signed,
                scale=scale, offset=offset, minimum=mn, maximum=mx, unit=s.unit or "",
                choices=dict(s.choices) if s.choices else None, comment=s.comment,
                receivers=tuple(s.receivers)))
        if data_id is not None:
            crc = next((s for s in m.signals if s.name == "Crc"), None)
            ctr = next((s for s in m.signals if s.name == "Counter"), None)
            if crc is None or (crc.start, crc.length) != (0, 8):
                findings.append(f"{where}: protected message needs Crc at bit 0, 8 bits")
            if ctr is None or (ctr.start, ctr.length) != (8, 4):
                findings.append(f"{where}: protected message needs Counter at bit 8, 4 bits")
        send_type = _attr(m, "GenMsgSendType", "Cyclic")
        if isinstance(send_type, int):
            send_type = ("Cyclic", "Event")[send_type] if send_type in (0, 1) else str(send_type)
        cycle = m.cycle_time or None
        min_interval = _attr(m, "GenMsgMinInterval", 0) or None
        if send_type == "Cyclic" and not cycle:
            findings.append(f"{where}: cyclic message without GenMsgCycleTime")
        if send_type == "Event" and not min_interval:
            findings.append(f"{where}: event message without GenMsgMinInterval")
        start_delay = int(_attr(m, "GenMsgStartDelayTime", 0) or 0)
        if cycle and not 0 <= start_delay < cycle:
            findings.append(f"{where}: GenMsgStartDelayTime {start_delay} ms outside its cycle (0 to {cycle - 1} ms)")
            start_delay = 0
        codec = MessageCodec(
            name=m.name, bus=bus, frame_id=m.frame_id, dlc=m.length,
            is_extended=m.is_extended_frame, cycle_time_ms=cycle, min_interval_ms=min_interval,
            send_type=send_type, senders=tuple(m.senders), data_id=data_id, signals=tuple(sigs),
            comment=m.comment, lockstep_only=bool(_attr(m, "VsisLockstepOnly", 0)), start_delay_ms=start_delay)
        bp.messages[m.name] = codec
        bp.by_id[m.frame_id] = codec
    return bp


def check_protocol(paths: Mapping[str, os.PathLike | str] | None = None,
                   required: Mapping[str, Iterable[str]] | None = None) -> tuple[Protocol, list[str]]:
    """Load and check; returns the protocol and the list of findings (empty when all is well)."""
    paths = {k: Path(v) for k, v in (paths or default_dbc_paths()).items()}
    required = REQUIRED_MESSAGES if required is None else required
    findings: list[str] = []
    buses = {bus: _compile_bus(bus, path, findings) for bus, path in paths.items()}
    for bus, names in required.items():
        if bus not in buses:
            findings.append(f"bus {bus!r}: no DBC file given")
            continue
        for name in names:
            if name not in buses[bus].messages:
                findings.append(f"{buses[bus].path.name}: required message {name} missing")
    for bus in buses.values():
        for m in bus.messages.values():
            expected = signal_table(m.name)
            have = {s.dbc_name for s in m.signals}
            for dbc_name in expected:
                if dbc_name not in have:
                    findings.append(f"{bus.path.name}: {m.name}: required signal {dbc_name} missing")
    protocol = Protocol(buses=buses)
    findings.extend(protocol.contract.findings)
    return protocol, findings


def load_protocol(paths: Mapping[str, os.PathLike | str] | None = None,
                  required: Mapping[str, Iterable[str]] | None = None) -> Protocol:
    """Load, check and compile the DBC files; raise :class:`ProtocolError` on any finding."""
    if paths is None and required is None:
        return _default_protocol()
    protocol, findings = check_protocol(paths, required)
    if findings:
        raise ProtocolError("DBC contract broken:\n  " + "\n  ".join(findings))
    return protocol


@functools.lru_cache(maxsize=1)
def _default_protocol() -> Protocol:
    protocol, findings = check_protocol()
    if findings:
        raise ProtocolError("DBC contract broken:\n  " + "\n  ".join(findings))
    return protocol
