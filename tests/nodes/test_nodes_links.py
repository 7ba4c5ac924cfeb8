"""The bus links of the bridge and the runners (``vsis_hil.nodes.bridge``): frames on the bus's own
socket, byte-compatible with python-can's own send and receive on the same interface, their own
looped-back datagrams recognised, anything else counted (multicast and socketcan tiers)."""

from __future__ import annotations

import socket
import time

import can
import pytest

from tests.helpers.tiers import MULTICAST_OK, MULTICAST_WHY, SOCKETCAN_OK, SOCKETCAN_WHY
from vsis_hil.mcaplog.recorder import FLAG_EXTENDED
from vsis_hil.nodes.bridge import ECHO, DatagramPacker, raw_link


def _recv(link, timeout=2.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        frame = link.recv()
        if frame is not None:
            return frame
        time.sleep(0.001)
    return None


def test_datagram_packer_writes_what_python_can_packs_and_unpacks():
    """The udp_multicast link's datagrams from templates are python-can's map, field for field,
    for short and long ids and every length; two frames of a message differ only where they should."""
    from can.interfaces.udp_multicast.utils import pack_message, unpack_message

    pack = DatagramPacker()
    for fid in (0x010, 0x07F, 0x080, 0x0FF, 0x100, 0x7FF):
        for dlc in range(9):
            data = bytes(range(7, 7 + dlc))
            ts = 1797503906.390527 + fid + dlc
            raw = pack(fid, data, ts)
            msg = unpack_message(raw)
            want = can.Message(timestamp=ts, arbitration_id=fid, is_extended_id=False, data=data)
            assert msg.equals(want, timestamp_delta=0.0) and msg.timestamp == ts
            assert unpack_message(pack_message(want)).equals(msg, timestamp_delta=0.0)
    assert pack(0x40, bytes(8), 1.0) != pack(0x40, bytes(8), 2.0) != pack(0x40, b"\x01" + bytes(7), 2.0)
    # reading them back: only a learnt message, only in the template's own layout
    reader = DatagramPacker()
    raw = pack(0x51, b"\x01\x02\xc4\x01", 5.0)
    assert reader.parse(raw) is None
    for fid in (0x051, 0x7FF):
        for dlc in range(9):
            reader.learn(fid, dlc)
            data = bytes([0xC4, dlc] * 4)[:dlc]   # data that looks like the map's own bytes
            assert reader.parse(pack(fid, data, 7.5)) == (fid, data)
            theirs = pack_message(can.Message(timestamp=7.5, arbitration_id=fid, is_extended_id=False, data=data))
            assert reader.parse(theirs) is None
    assert reader.parse(raw) == (0x51, b"\x01\x02\xc4\x01")
    assert reader.parse(raw.replace(b"\xa3dlc\x04", b"\xa3dlc\x05")) is None
    assert reader.parse(pack(0x52, b"\x01", 1.0)) is None and reader.parse(b"\xc1") is None


@pytest.mark.multicast
@pytest.mark.skipif(not MULTICAST_OK, reason=MULTICAST_WHY)
def test_udp_multicast_link_speaks_python_cans_datagrams():
    group, port = "239.74.163.31", 43531
    mine = can.Bus(interface="udp_multicast", channel=group, port=port)
    other = can.Bus(interface="udp_multicast", channel=group, port=port)
    link = raw_link(mine)
    try:
        assert type(link).__name__ == "_UdpMulticastLink"
        link.send(0x040, bytes([1, 2, 3, 4, 5, 6, 7, 8]))
        got = other.recv(timeout=2.0)
        assert got is not None and (got.arbitration_id, bytes(got.data), got.is_extended_id) == \
            (0x040, bytes([1, 2, 3, 4, 5, 6, 7, 8]), False)
        # the link sends from a socket of its own, which the bus's socket filters out: no echo
        assert _recv(link, timeout=0.3) is None
        other.send(can.Message(arbitration_id=0x123, data=b"\x09\x08", is_extended_id=False))
        assert _recv(link) == (0x123, b"\x09\x08", 0)
        other.send(can.Message(arbitration_id=0x40, data=bytes(8), is_extended_id=True))
        assert _recv(link) == (0x40, bytes(8), FLAG_EXTENDED)
        # a datagram that is not a frame: counted, skipped, the next frame still read
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        raw.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
        raw.sendto(b"\xc1 not msgpack", (group, port))
        raw.close()
        other.send(can.Message(arbitration_id=0x321, data=b"\x01", is_extended_id=False))
        assert _recv(link) == (0x321, b"\x01", 0)
        assert link.malformed == 1
    finally:
        link.close()
        mine.shutdown()
        other.shutdown()


@pytest.mark.multicast
@pytest.mark.skipif(not MULTICAST_OK, reason=MULTICAST_WHY)
def test_udp_multicast_link_without_its_own_sender_recognises_its_echoes():
    """Sending on the bus's own socket (IPv6 groups, no socket filters): the group loops each
    datagram back, recognised as the link's echo and not taken for a frame."""
    from vsis_hil.nodes.bridge import _UdpMulticastLink

    group, port = "239.74.163.32", 43532
    mine = can.Bus(interface="udp_multicast", channel=group, port=port)
    other = can.Bus(interface="udp_multicast", channel=group, port=port)
    try:
        link = _UdpMulticastLink(mine, own_sender=False)
        link.send(0x041, b"\x01\x02")
        assert _recv(link) is ECHO
        assert other.recv(timeout=2.0).arbitration_id == 0x041
        link.close()
        # a link with its own sender: python-can's sends on the bus's socket still come back
        theirs = raw_link(mine)
        mine.send(can.Message(arbitration_id=0x042, data=b"\x03", is_extended_id=False))
        assert _recv(theirs) == (0x042, b"\x03", 0)
        theirs.close()
    finally:
        mine.shutdown()
        other.shutdown()


@pytest.mark.socketcan
@pytest.mark.skipif(not SOCKETCAN_OK, reason=SOCKETCAN_WHY)
def test_socketcan_link_speaks_struct_can_frame():
    mine = can.Bus(interface="socketcan", channel="vcan0")
    other = can.Bus(interface="socketcan", channel="vcan0", fd=True)
    link = raw_link(mine)
    try:
        assert type(link).__name__ == "_SocketcanLink"
        assert link.send(0x040, bytes([1, 2, 3, 4, 5, 6, 7, 8])) == 0
        got = other.recv(timeout=2.0)
        assert got is not None and (got.arbitration_id, bytes(got.data), got.is_extended_id) == \
            (0x040, bytes([1, 2, 3, 4, 5, 6, 7, 8]), False)
        assert link.recv() is None  # SocketCAN does not hand a socket its own frames
        other.send(can.Message(arbitration_id=0x123, data=b"\x09\x08", is_extended_id=False))
        assert _recv(link) == (0x123, b"\x09\x08", 0)
        other.send(can.Message(arbitration_id=0x40, data=bytes(8), is_extended_id=True))
        assert _recv(link) == (0x40, bytes(8), FLAG_EXTENDED)
        # an FD frame reaches only sockets that enabled FD: this one did not
        other.send(can.Message(arbitration_id=0x50, data=bytes(12), is_fd=True, is_extended_id=False))
        other.send(can.Message(arbitration_id=0x51, data=b"\x00", is_extended_id=False))
        assert _recv(link) == (0x51, b"\x00", 0)
    finally:
        link.close()
        mine.shutdown()
        other.shutdown()
