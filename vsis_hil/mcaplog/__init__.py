"""MCAP logging of the bench: raw CAN frames, decoded signals, diagnostics, events, metadata.

Write with :class:`McapLogger` (a python-can Listener and a context manager); read complete or
truncated files with :mod:`vsis_hil.mcaplog.reader`; summarise with ``vsis-hil log info``.
Topics, schemas, the time epoch, chunking and recovery are described in ``docs/logging.md``.
"""

from vsis_hil.mcaplog.info import summarize
from vsis_hil.mcaplog.reader import (
    LogMessage,
    McapLog,
    TopicSummary,
    iter_decoded,
    iter_messages,
    raw_frames,
    read_metadata,
    read_topics,
)
from vsis_hil.mcaplog.schemas import decoded_schema
from vsis_hil.mcaplog.writer import (
    E2E_FAULT_EVENT,
    EPOCH,
    BusListener,
    LoggerClosedError,
    McapLogger,
    SchemaConflictError,
)

__all__ = [
    "McapLogger", "BusListener", "SchemaConflictError", "LoggerClosedError", "EPOCH",
    "E2E_FAULT_EVENT", "decoded_schema", "McapLog", "LogMessage", "TopicSummary",
    "read_topics", "iter_messages", "iter_decoded", "raw_frames", "read_metadata", "summarize",
]
