"""``vsis_local``: an in-process python-can interface for nodes that share one process.

python-can's ``virtual`` interface deep-copies every frame once per receiver (about 11 us a copy
here: a 1 kHz bench frame sent to seven bus objects costs some 80 us, see
``tools/bench_protocol.py --buses``), and filters only when a receiver reads. This interface
queues one shared entry per frame to every bus object on the channel and applies each receiver's
``can_filters`` at send time, as a SocketCAN kernel filter does, so a node only wakes for the
frames it consumes. A classic data frame with a standard id travels as a plain
``(timestamp, arbitration id, data bytes)`` tuple: :meth:`LocalBus.recv` makes the receiver's
:class:`can.Message` of it, and the bench's runners take the tuple itself
(:meth:`LocalBus.recv_raw`) without a message object at either end. Other frames (extended ids,
remote and error frames, CAN FD) travel as one shared, immutable-by-contract message. It is selected by name like any python-can interface
(``interface: vsis_local``; registered through the ``can.interface`` entry point) and behaves like
``virtual`` otherwise: a channel is a name, no bitrate, error frames never occur.

Receivers must not modify the messages they get (python-can's own readers never do).
"""

from __future__ import annotations

import queue
import threading
import time
from typing import Any, Optional

import can


class _Channel:
    """The bus objects on one channel; ``version`` changes whenever a member joins, leaves or
    changes its filters, which tells the senders' route caches to rebuild."""

    __slots__ = ("members", "version")

    def __init__(self) -> None:
        self.members: list["LocalBus"] = []
        self.version = 0


_CHANNELS: dict[str, _Channel] = {}
_LOCK = threading.Lock()

# a received frame is built slot by slot (a quarter of what can.Message's checked constructor
# costs) when can.Message has exactly the slots this module fills; otherwise through the constructor
_SLOTS = ("arbitration_id", "bitrate_switch", "channel", "data", "dlc", "error_state_indicator", "is_error_frame",
          "is_extended_id", "is_fd", "is_remote_frame", "is_rx", "timestamp")
_FAST_MESSAGE = set(getattr(can.Message, "__slots__", ())) - {"__weakref__"} == set(_SLOTS)
_new = object.__new__


def _received(timestamp: float, arbitration_id: int, data, *, is_extended_id: bool = False,
              is_remote_frame: bool = False, is_error_frame: bool = False, dlc: int | None = None,
              is_fd: bool = False, bitrate_switch: bool = False, error_state_indicator: bool = False,
              channel=None) -> can.Message:
    if not _FAST_MESSAGE:
        return can.Message(timestamp=timestamp, arbitration_id=arbitration_id, is_extended_id=is_extended_id,
                           is_remote_frame=is_remote_frame, is_error_frame=is_error_frame,
                           dlc=len(data) if dlc is None else dlc, data=bytes(data), is_fd=is_fd,
                           bitrate_switch=bitrate_switch, error_state_indicator=error_state_indicator,
                           channel=channel, is_rx=True, check=False)
    m = _new(can.Message)
    m.timestamp = timestamp
    m.arbitration_id = arbitration_id
    m.is_extended_id = is_extended_id
    m.is_remote_frame = is_remote_frame
    m.is_error_frame = is_error_frame
    m.channel = channel
    m.data = bytearray(data)
    m.dlc = len(m.data) if dlc is None else dlc
    m.is_fd = is_fd
    m.is_rx = True
    m.bitrate_switch = bitrate_switch
    m.error_state_indicator = error_state_indicator
    return m


class LocalBus(can.BusABC):
    """In-process CAN bus with send-side receive filters and no per-receiver copies."""

    def __init__(self, channel: Any = "vsis_local", can_filters=None, receive_own_messages: bool = False,
                 preserve_timestamps: bool = False, **kwargs: Any) -> None:
        self.channel_id = str(channel)
        self.channel_info = f"vsis_local {self.channel_id}"
        self.receive_own_messages = receive_own_messages
        self.preserve_timestamps = preserve_timestamps
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._open = True
        self._masks: list[tuple[int, int, bool | None]] | None = None
        self._ids: frozenset[int] | None = None
        # (arbitration id, extended) -> the queues of the members that accept it, for this sender
        self._routes: dict[tuple[int, bool], tuple[queue.SimpleQueue, ...]] = {}
        self._routes_version = -1
        self._channel: _Channel | None = None
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)
        with _LOCK:
            ch = _CHANNELS.setdefault(self.channel_id, _Channel())
            ch.members.append(self)
            ch.version += 1
            self._channel = ch

    def _apply_filters(self, filters) -> None:
        self._ids = None
        if not filters:
            self._masks = None
        else:
            self._masks = [(f["can_id"], f["can_mask"], f.get("extended")) for f in filters]
            # the usual case, exact standard ids: a set lookup
            if all(m == 0x7FF and ext is False for _, m, ext in self._masks):
                self._ids = frozenset(i for i, _, _ in self._masks)
        with _LOCK:
            if self._channel is not None:
                self._channel.version += 1

    def _accepts(self, arbitration_id: int, is_extended_id: bool) -> bool:
        masks = self._masks
        if masks is None:
            return True
        ids = self._ids
        if ids is not None:
            return arbitration_id in ids and not is_extended_id
        for can_id, mask, ext in masks:
            if ext is not None and ext != is_extended_id:
                continue
            if (can_id ^ arbitration_id) & mask == 0:
                return True
        return False

    def _route(self, arbitration_id: int, is_extended_id: bool) -> tuple[queue.SimpleQueue, ...]:
        ch = self._channel
        if self._routes_version != ch.version:
            self._routes = {}
            self._routes_version = ch.version
        key = (arbitration_id, is_extended_id)
        qs = self._routes.get(key)
        if qs is None:
            qs = self._routes[key] = tuple(
                b._queue for b in tuple(ch.members)  # a snapshot: peers may shut down meanwhile
                if (b is not self or self.receive_own_messages) and b._accepts(arbitration_id, is_extended_id))
        return qs

    def send(self, msg: can.Message, timeout: Optional[float] = None) -> None:
        if not self._open:
            raise can.CanOperationError("bus is shut down")
        if not (msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame or msg.is_fd
                or self.preserve_timestamps or msg.dlc != len(msg.data)):
            entry = (time.time(), msg.arbitration_id, bytes(msg.data))
            for q in self._route(msg.arbitration_id, False):
                q.put(entry)
            return
        shared = _received(msg.timestamp if self.preserve_timestamps else time.time(), msg.arbitration_id,
                           msg.data, is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                           is_error_frame=msg.is_error_frame, dlc=msg.dlc, is_fd=msg.is_fd,
                           bitrate_switch=msg.bitrate_switch, error_state_indicator=msg.error_state_indicator,
                           channel=self.channel_id)
        for q in self._route(msg.arbitration_id, msg.is_extended_id):
            q.put(shared)

    def send_data(self, arbitration_id: int, data: bytes) -> None:
        """Send a classic standard-id data frame without building a :class:`can.Message` (the
        bench's runners send this way; ``send`` is the python-can surface)."""
        if not self._open:
            raise can.CanOperationError("bus is shut down")
        entry = (time.time(), arbitration_id, data if type(data) is bytes else bytes(data))
        for q in self._route(arbitration_id, False):
            q.put(entry)

    def recv(self, timeout: Optional[float] = None) -> Optional[can.Message]:
        """As :meth:`can.BusABC.recv`; the filters already acted at send time."""
        try:
            if timeout is None:
                entry = self._queue.get()
            elif timeout <= 0:
                entry = self._queue.get_nowait()
            else:
                entry = self._queue.get(timeout=timeout)
        except queue.Empty:
            return None
        if type(entry) is tuple:
            return _received(entry[0], entry[1], entry[2], channel=self.channel_id)
        return entry

    def recv_raw(self):
        """The next queued frame without waiting, or None: a classic standard-id data frame as
        ``(timestamp, arbitration id, data bytes)``, any other frame as its :class:`can.Message`.
        One consumer per bus object (the node that owns it), as for :meth:`recv`."""
        q = self._queue
        if q.empty():
            return None
        return q.get_nowait()

    def _recv_internal(self, timeout: Optional[float]):
        return self.recv(timeout), True

    def shutdown(self) -> None:
        if not self._open:
            return
        self._open = False
        with _LOCK:
            ch = self._channel
            if self in ch.members:
                ch.members.remove(self)
                ch.version += 1
            if not ch.members and _CHANNELS.get(self.channel_id) is ch:
                _CHANNELS.pop(self.channel_id, None)
        super().shutdown()

    @staticmethod
    def _detect_available_configs():
        return [{"interface": "vsis_local", "channel": "vsis_local"}]
