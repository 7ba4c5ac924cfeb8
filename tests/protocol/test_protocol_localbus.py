"""vsis_local: send-side filters and the per-sender routes they are cached in."""

from __future__ import annotations

import uuid

import can
import pytest

from vsis_hil.protocol.localbus import LocalBus


@pytest.fixture
def channel():
    return f"t_local_{uuid.uuid4().hex[:8]}"


def _drain(bus):
    out = []
    while (m := bus.recv(timeout=0.0)) is not None:
        out.append(m.arbitration_id)
    return out


def test_routes_follow_members_and_filters(channel):
    a, b = LocalBus(channel=channel), LocalBus(channel=channel)
    try:
        a.send_data(0x40, b"\x01")          # the route for 0x40 is cached now
        c = LocalBus(channel=channel)        # a member joining after it
        b.set_filters([{"can_id": 0x50, "can_mask": 0x7FF, "extended": False}])
        a.send_data(0x40, b"\x02")
        a.send_data(0x50, b"\x03")
        assert _drain(b) == [0x40, 0x50]     # the first before its filter, then only 0x50
        assert _drain(c) == [0x40, 0x50]     # the joiner gets what followed its join
        c.shutdown()
        a.send_data(0x40, b"\x04")           # a member gone: no queue fills up for it
        assert _drain(b) == [] and _drain(a) == []  # own frames are not received back
    finally:
        a.shutdown()
        b.shutdown()


def test_send_and_send_data_deliver_the_same_frame(channel):
    a, b = LocalBus(channel=channel), LocalBus(channel=channel, receive_own_messages=True)
    try:
        data = bytearray(b"\x11\x22\x33")
        a.send(can.Message(arbitration_id=0x123, data=data, is_extended_id=False))
        data[0] = 0xFF  # the sender's buffer changes; the frame on the bus does not
        a.send_data(0x123, b"\x11\x22\x33")
        m1, m2 = b.recv(timeout=0.0), b.recv(timeout=0.0)
        for m in (m1, m2):
            assert (m.arbitration_id, bytes(m.data), m.dlc, m.is_extended_id, m.is_rx, m.channel) == \
                (0x123, b"\x11\x22\x33", 3, False, True, channel)
        b.send_data(0x7, b"")  # receive_own_messages: the sender gets its own frame
        assert _drain(b) == [0x7]
        a.shutdown()
        with pytest.raises(can.CanOperationError, match="shut down"):
            a.send_data(0x1, b"")
    finally:
        a.shutdown()
        b.shutdown()
