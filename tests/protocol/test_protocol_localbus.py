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


def test_raw_entries_for_classic_frames_messages_for_the_rest(channel):
    """The runners' raw receive: a classic standard-id data frame is (timestamp, id, bytes); an
    extended-id or remote frame keeps its flags in a message; recv() gives messages for both."""
    a, b = LocalBus(channel=channel), LocalBus(channel=channel)
    try:
        assert b.recv_raw() is None
        a.send_data(0x40, bytearray(b"\x01\x02"))
        a.send(can.Message(arbitration_id=0x41, data=b"\x03", is_extended_id=False))
        a.send(can.Message(arbitration_id=0x1ABCDE, data=b"\x04", is_extended_id=True))
        a.send(can.Message(arbitration_id=0x42, is_remote_frame=True, dlc=2, is_extended_id=False))
        first, second, ext, remote = (b.recv_raw() for _ in range(4))
        assert b.recv_raw() is None
        assert type(first) is tuple and first[1:] == (0x40, b"\x01\x02") and type(first[2]) is bytes
        assert type(second) is tuple and second[1:] == (0x41, b"\x03")
        assert (ext.arbitration_id, ext.is_extended_id, bytes(ext.data)) == (0x1ABCDE, True, b"\x04")
        assert (remote.arbitration_id, remote.is_remote_frame, remote.dlc) == (0x42, True, 2)
        a.send_data(0x40, b"\x05")
        a.send(can.Message(arbitration_id=0x1ABCDE, data=b"\x06", is_extended_id=True))
        m1, m2 = b.recv(timeout=0.0), b.recv(timeout=0.0)
        assert isinstance(m1, can.Message) and (m1.arbitration_id, bytes(m1.data), m1.is_extended_id) == \
            (0x40, b"\x05", False)
        assert (m2.arbitration_id, m2.is_extended_id) == (0x1ABCDE, True)
    finally:
        a.shutdown()
        b.shutdown()
