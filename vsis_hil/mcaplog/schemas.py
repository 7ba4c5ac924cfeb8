"""JSON encodings and JSON schemas of the records the MCAP logger writes.

Every MCAP channel of a bench log uses message encoding ``json`` with a schema of encoding
``jsonschema``, so Foxglove and PlotJuggler open the file without plugins and plot every numeric
field. Four kinds of record exist (see ``docs/logging.md``):

=====================  ==========================  ============================================
topic                  schema                      content
=====================  ==========================  ============================================
``/can/<bus>/raw``     :data:`RAW_FRAME_SCHEMA`    one CAN frame as python-can delivered it
``/can/<bus>/<Msg>``   per message (DBC or first   the decoded signals, plain numbers
                       record, :func:`infer_schema`)
``/diag/<node>``       given or inferred           node diagnostics (any JSON object)
``/events/<node>``     :data:`EVENT_SCHEMA`        ``{"name": ..., <fields>}``
``/log``               :data:`FOXGLOVE_LOG_SCHEMA` each event again as Foxglove's ``foxglove.Log``
=====================  ==========================  ============================================

The frame encoder is on the logger's hot path (about 6000 frames/s on the bench), so it formats
the JSON text directly instead of building a dict for :func:`json.dumps`; the tests check that its
output parses to the same document ``json.dumps`` would give.
"""

from __future__ import annotations

import json
import math
from typing import Any, Iterable, Mapping

__all__ = [
    "RAW_FRAME_SCHEMA",
    "RAW_FRAME_SCHEMA_NAME",
    "EVENT_SCHEMA",
    "EVENT_SCHEMA_NAME",
    "FOXGLOVE_LOG_SCHEMA",
    "log_json",
    "log_level",
    "raw_frame_json",
    "decoded_json",
    "record_json",
    "infer_schema",
    "decoded_schema",
    "canonical_schema",
    "schema_fields",
    "E2E_STATUS_FIELD",
    "e2e_fault_key",
    "e2e_fault_list",
]

RAW_FRAME_SCHEMA_NAME = "vsis_hil.CanFrame"
EVENT_SCHEMA_NAME = "vsis_hil.Event"

RAW_FRAME_SCHEMA: dict[str, Any] = {
    "title": RAW_FRAME_SCHEMA_NAME,
    "description": "One CAN frame as python-can delivered it (can.Message).",
    "type": "object",
    "properties": {
        "id": {"type": "integer", "minimum": 0, "description": "arbitration id"},
        "is_extended": {"type": "boolean", "description": "29-bit identifier"},
        "dlc": {"type": "integer", "minimum": 0,
                "description": "can.Message.dlc (for CAN FD: the data length in bytes)"},
        "data": {"type": "string", "pattern": "^([0-9a-f]{2})*$",
                 "description": "payload bytes as lower-case hex, first byte first"},
        "is_fd": {"type": "boolean"},
        "is_error_frame": {"type": "boolean"},
        "is_remote": {"type": "boolean"},
        "bitrate_switch": {"type": "boolean"},
        "is_rx": {"type": "boolean", "description": "received (true) or sent by this process"},
        "timestamp_s": {"type": ["number", "null"],
                        "description": "can.Message.timestamp in seconds, on the interface's own "
                                       "epoch (not the log time)"},
    },
    "required": ["id", "is_extended", "dlc", "data", "is_fd", "is_error_frame", "is_remote",
                 "bitrate_switch", "is_rx", "timestamp_s"],
    "additionalProperties": False,
}

EVENT_SCHEMA: dict[str, Any] = {
    "title": EVENT_SCHEMA_NAME,
    "description": "A node event: its name plus free-form fields. E2E faults are events named "
                   "'e2e_fault' with fields 'message' and 'outcome'.",
    "type": "object",
    "properties": {"name": {"type": "string"}},
    "required": ["name"],
    "additionalProperties": True,
}

#: Foxglove's log record: every event is also written as one on ``/log`` (Foxglove's Log panel
#: reads this schema by its name); levels as Foxglove numbers them
FOXGLOVE_LOG_SCHEMA: dict[str, Any] = {
    "title": "foxglove.Log",
    "description": "A log message (Foxglove's schema): one per node event, its fields in the text",
    "type": "object",
    "properties": {
        "timestamp": {"type": "object", "title": "time",
                      "properties": {"sec": {"type": "integer", "minimum": 0},
                                     "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}},
                      "description": "Timestamp of log message (the event's log time)"},
        "level": {"title": "foxglove.LogLevel", "description": "Log level",
                  "oneOf": [{"title": t, "const": i} for i, t in
                            enumerate(("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"))]},
        "message": {"type": "string", "description": "the event's name and fields"},
        "name": {"type": "string", "description": "the node that raised the event"},
        "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0},
    },
    "required": ["timestamp", "level", "message", "name", "file", "line"],
}
LOG_INFO, LOG_WARNING, LOG_ERROR = 2, 3, 4
#: events that report something wrong on the bus or in a node (the rest are the run's story)
_WARNING_EVENTS = frozenset({"e2e_fault", "frame_rejected", "bus_error", "send_error", "undecodable_frame",
                             "stream_lost"})


def log_level(name: str, fields: Mapping[str, Any]) -> int:
    """The Foxglove level of an event: ERROR for an interlock transition into its latched fault,
    WARNING for one out of ACTIVE (a disengagement) and for the bus and E2E faults, INFO else."""
    if name == "interlock":
        if fields.get("to") == "FAULT_LATCHED":
            return LOG_ERROR
        if fields.get("from") == "ACTIVE":
            return LOG_WARNING
        return LOG_INFO
    return LOG_WARNING if name in _WARNING_EVENTS or name.startswith("e2e") else LOG_INFO


def log_json(node: str, name: str, fields: Mapping[str, Any], log_time_ns: int) -> bytes:
    """The ``/log`` record (:data:`FOXGLOVE_LOG_SCHEMA`) of one event."""
    text = name + "".join(f" {k}={v}" for k, v in fields.items())
    return record_json({"timestamp": {"sec": log_time_ns // 1_000_000_000, "nsec": log_time_ns % 1_000_000_000},
                        "level": log_level(name, fields), "message": text, "name": node, "file": "", "line": 0})


#: field of a decoded record that carries its E2E check's outcome (0 or "OK": no fault)
E2E_STATUS_FIELD = "e2e_status"


def e2e_fault_key(kind: str, topic: str, data: Mapping[str, Any]) -> tuple[str, str, str, str, str] | None:
    """``(topic, kind, name, message, outcome)`` of the E2E fault a record reports, or None.

    ``kind`` is ``"event"`` for an ``/events/<node>`` record (a fault is an event whose name
    starts with ``e2e``, with fields ``message`` and ``outcome``) or ``"e2e_status"`` for a record
    of a topic whose schema has :data:`E2E_STATUS_FIELD` (a fault is a status other than 0 or
    ``"OK"``). ``data`` is the record as JSON gives it back. The logger counts with this at write
    time and ``vsis-hil log info`` when it reads records, so both count alike."""
    if kind == "event":
        name = str(data.get("name", ""))
        if name.startswith("e2e"):
            return (topic, "event", name, str(data.get("message", "")), str(data.get("outcome", "")))
        return None
    if E2E_STATUS_FIELD not in data:
        return None
    status = data[E2E_STATUS_FIELD]
    if (status.upper() == "OK") if isinstance(status, str) else status == 0:
        return None
    return (topic, E2E_STATUS_FIELD, E2E_STATUS_FIELD, topic.rsplit("/", 1)[-1], str(status))


def e2e_fault_list(faults: Mapping[tuple, int]) -> list[dict[str, Any]]:
    """E2E fault counts by :func:`e2e_fault_key` as ``vsis-hil log info`` lists them and the
    logger's ``logger_stats`` holds them: events first, each kind sorted."""
    return [{"topic": k[0], "kind": k[1], "name": k[2], "message": k[3], "outcome": k[4], "count": faults[k]}
            for k in sorted(faults, key=lambda k: (k[1] != "event", k))]


_TRUE_FALSE = ("false", "true")
_ENCODE = json.JSONEncoder(allow_nan=False, separators=(",", ":")).encode


def raw_frame_json(msg: Any) -> bytes:
    """The ``/can/<bus>/raw`` record of one ``can.Message``, as UTF-8 JSON bytes.

    Parameters
    ----------
    msg : can.Message
        Any object with python-can's ``Message`` attributes.

    Returns
    -------
    bytes
        A JSON object following :data:`RAW_FRAME_SCHEMA`.
    """
    ts = msg.timestamp
    # repr() of a finite float is valid JSON; NaN and inf are not (the chained comparison is
    # False for NaN), and python-can allows any float here
    ts_text = repr(float(ts)) if -1e300 < ts < 1e300 else "null"
    data = msg.data
    return (
        f'{{"id":{int(msg.arbitration_id)},'
        f'"is_extended":{"true" if msg.is_extended_id else "false"},'
        f'"dlc":{int(msg.dlc)},'
        f'"data":"{bytes(data).hex() if data is not None else ""}",'
        f'"is_fd":{"true" if msg.is_fd else "false"},'
        f'"is_error_frame":{"true" if msg.is_error_frame else "false"},'
        f'"is_remote":{"true" if msg.is_remote_frame else "false"},'
        f'"bitrate_switch":{"true" if msg.bitrate_switch else "false"},'
        f'"is_rx":{"true" if msg.is_rx else "false"},'
        f'"timestamp_s":{ts_text}}}'
    ).encode()


def _number(value: Any) -> float | int | None:
    """A plain JSON number for one decoded signal value (``None`` for NaN and infinities)."""
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    # cantools NamedSignalValue (a choice) carries its raw number in .value; numpy scalars
    # convert through float()/int()
    raw = getattr(value, "value", value)
    if isinstance(raw, (bool, int)) or hasattr(raw, "__index__"):
        return int(raw)
    try:
        number = float(raw)
    except (TypeError, ValueError) as err:
        raise TypeError(f"expected a number, got {value!r}") from err
    return number if math.isfinite(number) else None


def decoded_json(signals: Mapping[str, Any]) -> bytes:
    """The record of one decoded message: ``{signal: number}`` as UTF-8 JSON bytes.

    Values that are not already ``int``/``float`` (booleans, numpy scalars, cantools choice
    values) become plain numbers; NaN and infinities, which JSON cannot carry, become ``null``.

    Raises
    ------
    TypeError
        If a value is not a number.
    """
    for value in signals.values():
        kind = type(value)
        if kind is not float and kind is not int:
            break
    else:
        try:
            return _ENCODE(signals).encode()
        except ValueError:  # NaN or infinity
            pass
    return _ENCODE({str(k): _number(v) for k, v in signals.items()}).encode()


def _plain(value: Any) -> Any:
    """JSON-ready form of diagnostics values (numpy arrays and scalars, tuples, non-finite)."""
    if value is None or isinstance(value, (bool, str, int)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    tolist = getattr(value, "tolist", None)  # numpy arrays and scalars
    if callable(tolist):
        return _plain(tolist())
    raw = getattr(value, "value", None)  # enums, cantools choices
    if raw is not None:
        return _plain(raw)
    raise TypeError(f"cannot log a value of type {type(value).__name__}: {value!r}")


def record_json(data: Mapping[str, Any]) -> bytes:
    """A diagnostics or event record as UTF-8 JSON bytes (non-finite floats become ``null``)."""
    try:
        return _ENCODE(data).encode()
    except (TypeError, ValueError):
        return _ENCODE(_plain(data)).encode()


def _json_type(value: Any) -> str | list[str]:
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, (int, float)):
        return ["number", "null"]  # a later non-finite value is written as null
    if isinstance(value, str):
        return "string"
    if isinstance(value, Mapping):
        return "object"
    if isinstance(value, (list, tuple)):
        return "array"
    if value is None:
        return ["number", "null"]
    tolist = getattr(value, "tolist", None)
    if callable(tolist):
        return _json_type(tolist())
    if getattr(value, "value", None) is not None:
        return _json_type(value.value)
    return "string"


def infer_schema(title: str, record: Mapping[str, Any]) -> dict[str, Any]:
    """A JSON schema for ``record`` and every later record with the same fields.

    Numbers are typed ``number`` or ``null`` (never ``integer``: a scaled signal that reads 0 now
    may read 0.1 later; a non-finite value is written as null). Every field of the first record is required and no other field is allowed, so a
    record with other fields is a schema change and the logger refuses it.
    """
    return {
        "title": title,
        "type": "object",
        "properties": {str(k): {"type": _json_type(v)} for k, v in record.items()},
        "required": [str(k) for k in record],
        "additionalProperties": False,
    }


def decoded_schema(message_name: str, signal_names: Iterable[str],
                   required: Iterable[str] | None = None,
                   units: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The schema of a decoded message from its signal names (e.g. from the DBC).

    Parameters
    ----------
    message_name : str
        Message name; the schema's title.
    signal_names : iterable of str
        Every signal the message can carry (for a multiplexed message: all of them).
    required : iterable of str, optional
        Signals present in every record (for a multiplexed message: the non-multiplexed ones).
        Default: all of ``signal_names``.
    units : mapping of str to str, optional
        Unit per signal, written as the property's ``description``.
    """
    names = [str(n) for n in signal_names]
    units = units or {}
    props: dict[str, Any] = {}
    for name in names:
        props[name] = {"type": "number"}
        if units.get(name):
            props[name]["description"] = f"unit: {units[name]}"
    return {
        "title": message_name,
        "type": "object",
        "properties": props,
        "required": names if required is None else [str(n) for n in required],
        "additionalProperties": False,
    }


def canonical_schema(schema: Mapping[str, Any]) -> bytes:
    """The schema's bytes as written to the file; equal schemas give equal bytes."""
    return json.dumps(schema, sort_keys=True, separators=(",", ":")).encode()


def schema_fields(schema: Mapping[str, Any]) -> tuple[frozenset[str] | None, frozenset[str]]:
    """``(allowed, required)`` field names of an object schema; ``allowed`` is ``None`` when the
    schema admits additional properties."""
    props = frozenset(schema.get("properties", {}) or {})
    required = frozenset(schema.get("required", []) or [])
    allowed = None if schema.get("additionalProperties", True) is not False else props
    return allowed, required
