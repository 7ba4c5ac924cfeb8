"""python-can io plugin: python-can's own tools read and write the bench's MCAP logs.

python-can (4.6) looks up extra log formats by file suffix in the entry-point groups
``can.io.message_writer`` and ``can.io.message_reader`` (``can/io/logger.py``,
``can/io/player.py``); this package registers ``.mcap`` in both (``pyproject.toml``), so::

    can_logger -i socketcan -c vcan0 -f run.mcap --bus-name=fbw
    can_player -i socketcan -c vcan0 run.mcap --bus-name=fbw

work, as does ``can.Logger("x.mcap")`` / ``can.LogReader("x.mcap")`` in Python. Extra
``--key=value`` arguments of those tools arrive here as keyword arguments:

writer (:class:`McapWriter`)
    ``bus_name``: the bench bus the frames are logged as (topic ``/can/<bus_name>/raw``); default
    the frame's channel (``vcan0`` -> ``/can/vcan0/raw``; a number ``n`` -> ``can<n>``).
    A bus of the DBC (``fbw``, ``sim``) also gets its frames decoded into
    ``/can/<bus>/<Message>`` topics; ``decode=False`` turns that off.
reader (:class:`McapReader`)
    ``bus_name``: replay only that bus's raw frames (default: every bus). Frames come in file
    order with ``timestamp`` = log time in seconds and ``channel`` = bus name. (python-can's ASC
    and BLF writers take numbered channels only: ``can.logconvert`` from a two-bus log puts both
    buses on channel 1; ``vsis-hil log export --to asc`` numbers them.)

The file written is an ordinary bench log (:class:`~vsis_hil.mcaplog.McapLogger`): ``vsis-hil
log info`` summarises it and ``vsis-hil replay frames`` replays it.
"""

from __future__ import annotations

import os
from typing import Any, Iterator

import can
from can.io.generic import MessageReader, MessageWriter

__all__ = ["McapWriter", "McapReader"]


def _unknown(kind: str, kwargs: dict, allowed: tuple[str, ...]) -> None:
    extra = sorted(set(kwargs) - set(allowed))
    if extra:
        raise ValueError(f"MCAP {kind}: unknown option {extra[0]!r} (expected "
                         f"{', '.join(allowed)})")


class McapWriter(MessageWriter):
    """Write received frames to a bench MCAP log (a python-can ``MessageWriter``)."""

    def __init__(self, file: Any, append: bool = False, bus_name: str | None = None,
                 decode: bool = True, **kwargs: Any) -> None:
        from vsis_hil.mcaplog import McapLogger

        _unknown("writer", kwargs, ("append", "bus_name", "decode"))
        if not isinstance(file, (str, os.PathLike)):
            raise TypeError("MCAP writer: expected a file name, got a file object")
        if append:
            raise ValueError("MCAP writer: appending to an MCAP file is not supported "
                             "(the footer and summary are at the end); write a new file")
        self._bus_name = bus_name
        # command-line values arrive as text or numbers (python-can casts "--decode=0" to 0)
        self._decode = str(decode).lower() not in ("0", "false", "no", "off")
        self._decoders: dict[str, Any] = {}
        self._schemas = None
        self._logger = McapLogger(file, schemas=self._schema)

    def _schema(self, name: str):
        """The DBC schema of a decoded message (asked only once a frame of the DBC was decoded)."""
        if self._schemas is None:
            from vsis_hil.mcaplog.decoded import log_schemas
            from vsis_hil.protocol import load_protocol

            self._schemas = log_schemas(load_protocol())
        return self._schemas(name)

    def _bus(self, msg: can.Message) -> str:
        if self._bus_name:
            return str(self._bus_name)
        ch = msg.channel
        if isinstance(ch, int):
            return f"can{ch}"
        if isinstance(ch, str) and ch and "/" not in ch and ch == ch.strip():
            return ch
        return "can"

    def _decoder(self, bus: str):
        if not self._decode:
            return None
        if bus not in self._decoders:
            from vsis_hil.protocol import load_protocol
            from vsis_hil.replay.frames import protocol_decoder

            protocol = load_protocol()
            self._decoders[bus] = protocol_decoder(protocol, bus) if bus in protocol.buses else None
        return self._decoders[bus]

    def on_message_received(self, msg: can.Message) -> None:
        bus = self._bus(msg)
        self._logger.log_frame(bus, msg, self._decoder(bus))

    def file_size(self) -> int:
        return os.path.getsize(self._logger.path)

    def stop(self) -> None:
        """Finish the file (chunk, summary, footer)."""
        self._logger.close()


class McapReader(MessageReader):
    """Iterate the raw frames of a bench MCAP log (a python-can ``MessageReader``), in log-time
    order: the file holds each block's frames bus by bus, so the frames are read whole and sorted
    (stable: each bus keeps its order), about 240 bytes a frame in memory."""

    def __init__(self, file: Any, bus_name: str | None = None, **kwargs: Any) -> None:
        from vsis_hil.mcaplog.reader import McapLog

        _unknown("reader", kwargs, ("bus_name",))
        if not isinstance(file, (str, os.PathLike)):
            raise TypeError("MCAP reader: expected a file name, got a file object")
        self._log = McapLog(file)
        self._bus_name = bus_name

    def __iter__(self) -> Iterator[can.Message]:
        from vsis_hil.errors import InputFileError
        from vsis_hil.mcaplog.schemas import RAW_FRAME_SCHEMA_NAME
        from vsis_hil.replay.inputs import iter_mcap_raw

        topics = [t for t, s in self._log.topics().items() if s.schema_name == RAW_FRAME_SCHEMA_NAME]
        if self._bus_name:
            topics = [t for t in topics if t == f"/can/{self._bus_name}/raw"]
            if not topics:
                raise InputFileError(f"{self._log.path}: no raw frames of bus {self._bus_name!r}")
        yield from sorted(iter_mcap_raw(self._log, topics), key=_log_time)

    def stop(self) -> None:
        """Nothing to release: every read opens and closes the file."""


def _log_time(msg: can.Message) -> float:
    return msg.timestamp
