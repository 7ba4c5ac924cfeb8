"""Two processes exchanging protected frames over udp_multicast (multicast tier only)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import can
import pytest

from tests.helpers.tiers import MULTICAST_OK, MULTICAST_WHY
from vsis_hil.protocol import load_protocol
from vsis_hil.protocol.e2e import E2EChecker, E2EOutcome

pytestmark = [pytest.mark.multicast, pytest.mark.skipif(not MULTICAST_OK, reason=MULTICAST_WHY)]

SENDER = textwrap.dedent("""
    import sys, time, can
    from vsis_hil.protocol import load_protocol
    from vsis_hil.protocol.codec import TxChannel
    tx = TxChannel(load_protocol().message("SurfaceCmd"))
    bus = can.Bus(interface="udp_multicast", channel="239.74.163.9", port=43601)
    time.sleep(0.5)
    for k in range(int(sys.argv[1])):
        data = tx.encode({"de_cmd_rad": k * 1e-5, "da_cmd_rad": 0.0, "dr_cmd_rad": 0.0})
        if k == 100:
            data[3] ^= 0x01  # one corrupted frame
        bus.send(can.Message(arbitration_id=0x040, data=data, is_extended_id=False))
        time.sleep(0.0005)
    bus.shutdown()
""")


def test_protected_frames_between_processes():
    codec = load_protocol().message("SurfaceCmd")
    chk = E2EChecker(codec.data_id, timeout_s=1.0)
    bus = can.Bus(interface="udp_multicast", channel="239.74.163.9", port=43601)
    n = 400
    proc = subprocess.Popen([sys.executable, "-c", SENDER, str(n)])
    outcomes = []
    values = []
    try:
        while len(outcomes) < n:
            msg = bus.recv(timeout=10.0)
            assert msg is not None, "sender process stopped sending"
            outcomes.append(chk.check(msg.data))
            if outcomes[-1] is E2EOutcome.OK:
                values.append(codec.decode(msg.data)["de_cmd_rad"])
    finally:
        bus.shutdown()
        proc.wait(timeout=10)
    assert proc.returncode == 0
    assert outcomes.count(E2EOutcome.WRONG_CRC) == 1 and outcomes[100] is E2EOutcome.WRONG_CRC
    # the frame after the corrupted one sees the counter step over it
    assert outcomes[101] is E2EOutcome.LOST
    assert outcomes.count(E2EOutcome.OK) == n - 2
    assert values[:100] == pytest.approx([k * 1e-5 for k in range(100)], abs=5e-6)
