"""The bus links of the bridge and the runners (``vsis_hil.nodes.bridge``): frames on the bus's own
socket, byte-compatible with python-can's own send and receive on the same interface, their own
looped-back datagrams recognised, anything else counted (multicast and socketcan tiers)."""

from __future__ import annotations

import socket
import time

import can
import pytest

from tiers import MULTICAST_OK, MULTICAST_WHY, SOCKETCAN_OK, SOCKETCAN_WHY
from vsis_hil.mcaplog.recorder import FLAG_EXTENDED
from vsis_hil.nodes.bridge import ECHO, raw_link


def _recv(link, timeout=2.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        frame = link.recv()
        if frame is not None:
            return frame
        time.sleep(0.001)
    return None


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
        # the group loops the datagram back to the sender's socket: recognised, not a frame
        assert _recv(link) is ECHO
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
