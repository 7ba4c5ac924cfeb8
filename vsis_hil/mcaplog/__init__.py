"""MCAP logging of the bench: raw CAN frames, decoded signals, diagnostics, events, metadata.

Write with :class:`McapLogger` (a python-can Listener and a context manager); read complete or
truncated files with :mod:`vsis_hil.mcaplog.reader`; summarise with ``vsis-hil log info``.
Topics, schemas, the time epoch, chunking and recovery are described in ``docs/logging.md``.

The names below load their module on first use, so the log writer's process (which needs the
writer only) starts without the reader's and the summary's imports.
"""

from __future__ import annotations

import importlib

_HOME = {
    "summarize": "info",
    **{n: "reader" for n in ("LogMessage", "McapLog", "TopicSummary", "iter_decoded", "iter_messages",
                             "raw_frames", "read_metadata", "read_topics")},
    "decoded_schema": "schemas",
    **{n: "writer" for n in ("E2E_FAULT_EVENT", "EPOCH", "BusListener", "LoggerClosedError", "McapLogger",
                             "SchemaConflictError")},
}

__all__ = [
    "McapLogger", "BusListener", "SchemaConflictError", "LoggerClosedError", "EPOCH",
    "E2E_FAULT_EVENT", "decoded_schema", "McapLog", "LogMessage", "TopicSummary",
    "read_topics", "iter_messages", "iter_decoded", "raw_frames", "read_metadata", "summarize",
]


def __getattr__(name: str):
    home = _HOME.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{home}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
