"""What a log's decoded topics ``/can/<bus>/<Message>`` hold: the DBC's own signal names.

A user holding the DBC finds every signal under the name the DBC gives it (``ElevatorCmd``, not
the controller's ``de_cmd_rad``), the E2E ``Crc`` and ``Counter`` of a protected message included,
and reads the unit and the DBC's comment in the field's schema description. The Python names the
cores use come from one place, :func:`vsis_hil.protocol.names.python_name` as the compiled DBC
carries them (:class:`~vsis_hil.protocol.contract.Contract`); readers that want them back translate
with :func:`python_field`. Every field is a plain number: the bench's DBC has no
"not available" raw values, so no record carries a sentinel.

Both ways of writing a bench log use this module: the bench's log writer process unpacks blocks of
frames with :func:`decode_tables`, and a listener-fed :class:`~vsis_hil.mcaplog.McapLogger`
(``vsis-hil node logger``, replay outputs, python-can's ``can.logger``) decodes frame by frame with
:func:`log_decoder` and :func:`log_schemas`.
"""

from __future__ import annotations

from typing import Any, Callable, Iterable, Mapping

from vsis_hil.mcaplog.schemas import decoded_schema

__all__ = ["message_schema", "log_decoder", "log_schemas", "decode_tables", "dbc_field", "python_field"]


def message_schema(codec) -> dict[str, Any]:
    """The JSON schema of a message's decoded record: every DBC signal (E2E ``Crc`` and ``Counter``
    too) by its DBC name, typed ``number``, its unit and DBC comment in the description."""
    schema = decoded_schema(codec.name, [s.dbc_name for s in codec.signals])
    for s in codec.signals:
        text = f"unit: {s.unit}" if s.unit else ""
        if s.comment:
            text = f"{text}; {s.comment}" if text else s.comment
        if text:
            schema["properties"][s.dbc_name]["description"] = text
    if codec.comment:
        schema["description"] = codec.comment
    return schema


def _unpackers(codec) -> tuple:
    """``(dbc name, start, mask, sign bit, span, scale, offset, as int)`` of every signal."""
    out = []
    for s in codec.signals:
        as_int = s.scale == 1 and s.offset == 0
        out.append((s.dbc_name, s.start, (1 << s.length) - 1, (1 << (s.length - 1)) if s.signed else 0,
                    1 << s.length, s.scale, s.offset, as_int))
    return tuple(out)


def log_decoder(protocol, bus: str) -> Callable:
    """A :class:`~vsis_hil.mcaplog.McapLogger` decoder for bus ``bus``: ``(message name, {DBC
    signal name: physical value})``; ``None`` for an id not in the bus's DBC, an error or remote
    frame, or a frame shorter than the message."""
    by_id = {fid: (codec.name, codec.dlc, _unpackers(codec)) for fid, codec in protocol.bus(bus).by_id.items()}

    def decode(msg):
        entry = by_id.get(msg.arbitration_id)
        if entry is None or msg.is_error_frame or msg.is_remote_frame or len(msg.data) < entry[1]:
            return None
        name, dlc, sigs = entry
        word = int.from_bytes(bytes(msg.data[:dlc]), "little")
        out = {}
        for dbc, start, mask, sign, span, scale, offset, as_int in sigs:
            raw = (word >> start) & mask
            if raw & sign:
                raw -= span
            out[dbc] = raw if as_int else raw * scale + offset
        return name, out
    return decode


def log_schemas(protocol) -> Callable[[str], Mapping[str, Any] | None]:
    """``schemas(message name)`` for :class:`~vsis_hil.mcaplog.McapLogger`: :func:`message_schema`
    of the message (None for a name no bus of ``protocol`` has)."""
    schemas: dict[str, dict] = {}
    for b in protocol.buses.values():
        for name, codec in b.messages.items():
            schemas.setdefault(name, message_schema(codec))
    return schemas.get


def decode_tables(protocol, buses: Iterable[str]) -> dict:
    """What the log writer process needs to decode each bus's frames: ``{bus: {id: (name, dlc,
    signals, schema)}}``, signals as ``(DBC name, start, length, signed, scale, offset, as_int)``
    in DBC order, schema :func:`message_schema`."""
    tables = {}
    for b in buses:
        out = {}
        for fid, codec in protocol.bus(b).by_id.items():
            sigs = tuple((s.dbc_name, s.start, s.length, s.signed, float(s.scale), float(s.offset),
                          s.scale == 1 and s.offset == 0) for s in codec.signals)
            out[int(fid)] = (codec.name, codec.dlc, sigs, message_schema(codec))
        tables[b] = out
    return tables


def _signal_names(message: str) -> dict[str, str]:
    from vsis_hil.errors import ProtocolError
    from vsis_hil.protocol.contract import default_contract

    try:
        return default_contract().signal_names(message)
    except ProtocolError:
        return {}


def dbc_field(message: str, py_name: str) -> str:
    """The DBC name under which a log holds the signal the cores call ``py_name``."""
    for dbc, py in _signal_names(message).items():
        if py == py_name:
            return dbc
    raise KeyError(f"message {message}: no signal with the Python name {py_name!r}")


def python_field(message: str, dbc_name: str) -> str:
    """The Python name of a decoded field (``Crc`` and ``Counter`` as ``crc`` and ``counter``)."""
    names = _signal_names(message)
    if dbc_name in names:
        return names[dbc_name]
    if dbc_name in ("Crc", "Counter"):
        return dbc_name.lower()
    raise KeyError(f"message {message}: no DBC signal {dbc_name!r}")
