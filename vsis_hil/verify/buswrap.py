"""A bus proxy whose receive filters never hide queued frames from a non-blocking read.

python-can applies ``can_filters`` in ``BusABC.recv`` for interfaces that cannot filter on delivery
(``virtual``, ``udp_multicast``, most hardware drivers). With ``timeout=0`` that ``recv`` returns
``None`` as soon as the first queued frame fails the filter, although more frames may be waiting.
A loop that drains "until None" each tick (the real-time loop of
:class:`vsis_hil.runtime.busrunner.BusRunner`, the tester's own) then leaves frames behind; on UDP
multicast, where a node also reads back every frame it sends, the backlog grows tick by tick and a
servo reacts tens of milliseconds late (measured: a trigger release seen after 61 ms).

:class:`ReadFilteredBus` passes filters on to interfaces that filter on delivery (``vsis_local``,
SocketCAN's kernel filters) and otherwise keeps them itself, reading unfiltered and skipping
non-matching frames, so "None" means the queue is empty. The verification wraps the tester's and
the emulator's buses in it; the node and its runner are unchanged.
"""

from __future__ import annotations

import time

__all__ = ["ReadFilteredBus", "DELIVERY_FILTERING"]

#: bus classes whose filters act before the receive queue
DELIVERY_FILTERING = ("LocalBus", "SocketcanBus")


class ReadFilteredBus:
    """Wrap a python-can bus; ``recv``, ``send``, ``set_filters``, ``shutdown`` as python-can's."""

    def __init__(self, bus) -> None:
        self.bus = bus
        self._masks: list[tuple[int, int, bool | None]] | None = None
        self._delivery = type(bus).__name__ in DELIVERY_FILTERING

    def __getattr__(self, name):
        return getattr(self.bus, name)

    def set_filters(self, filters=None) -> None:
        if self._delivery:
            self.bus.set_filters(filters)
            return
        self._masks = None if not filters else [(f["can_id"], f["can_mask"], f.get("extended")) for f in filters]

    def _accepts(self, msg) -> bool:
        if self._masks is None:
            return True
        aid = msg.arbitration_id
        for can_id, mask, ext in self._masks:
            if ext is not None and ext != msg.is_extended_id:
                continue
            if (can_id ^ aid) & mask == 0:
                return True
        return False

    def recv(self, timeout: float | None = None):
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            msg = self.bus.recv(timeout=remaining)
            if msg is None or self._accepts(msg):
                return msg
            # a frame was queued: look again at once, however little time is left

    def send(self, msg, timeout: float | None = None) -> None:
        self.bus.send(msg, timeout=timeout)

    def shutdown(self) -> None:
        self.bus.shutdown()
