"""``vsis_local``: an in-process python-can interface for nodes that share one process.

python-can's ``virtual`` interface deep-copies every frame once per receiver (about 11 us a copy
here: a 1 kHz bench frame sent to seven bus objects costs some 80 us, see
``tools/bench_protocol.py --buses``), and filters only when a receiver reads. This interface sends
one shared, immutable-by-contract :class:`can.Message` to every bus object on the channel and applies
each receiver's ``can_filters`` at send time, as a SocketCAN kernel filter does, so a node only
wakes for the frames it consumes. It is selected by name like any python-can interface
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

_CHANNELS: dict[str, list["LocalBus"]] = {}
_LOCK = threading.Lock()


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
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)
        with _LOCK:
            _CHANNELS.setdefault(self.channel_id, []).append(self)

    def _apply_filters(self, filters) -> None:
        self._ids = None
        if not filters:
            self._masks = None
            return
        self._masks = [(f["can_id"], f["can_mask"], f.get("extended")) for f in filters]
        # the usual case, exact standard ids: a set lookup at send time
        if all(m == 0x7FF and ext is False for _, m, ext in self._masks):
            self._ids = frozenset(i for i, _, _ in self._masks)

    def _accepts(self, msg: can.Message) -> bool:
        masks = self._masks
        if masks is None:
            return True
        aid = msg.arbitration_id
        ids = self._ids
        if ids is not None:
            return aid in ids and not msg.is_extended_id
        for can_id, mask, ext in masks:
            if ext is not None and ext != msg.is_extended_id:
                continue
            if (can_id ^ aid) & mask == 0:
                return True
        return False

    def send(self, msg: can.Message, timeout: Optional[float] = None) -> None:
        if not self._open:
            raise can.CanOperationError("bus is shut down")
        shared = can.Message(
            timestamp=msg.timestamp if self.preserve_timestamps else time.time(),
            arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
            is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame,
            dlc=msg.dlc, data=bytes(msg.data), is_fd=msg.is_fd, bitrate_switch=msg.bitrate_switch,
            error_state_indicator=msg.error_state_indicator, channel=self.channel_id, is_rx=True,
            check=False)
        for bus in tuple(_CHANNELS.get(self.channel_id, ())):  # a snapshot: peers may shut down meanwhile
            if bus is self and not self.receive_own_messages:
                continue
            if bus._accepts(shared):
                bus._queue.put(shared)

    def _recv_internal(self, timeout: Optional[float]):
        try:
            if timeout is None:
                return self._queue.get(), True
            if timeout <= 0:
                return self._queue.get_nowait(), True
            return self._queue.get(timeout=timeout), True
        except queue.Empty:
            return None, True

    def shutdown(self) -> None:
        if not self._open:
            return
        self._open = False
        with _LOCK:
            peers = _CHANNELS.get(self.channel_id, [])
            if self in peers:
                peers.remove(self)
            if not peers:
                _CHANNELS.pop(self.channel_id, None)
        super().shutdown()

    @staticmethod
    def _detect_available_configs():
        return [{"interface": "vsis_local", "channel": "vsis_local"}]
