"""The killed-controller case: a controller process drives the servos and is killed with SIGKILL
while they are engaged; the servos must drop within the command timeout of its last frame."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import time

import pytest

from vsis_hil.protocol import load_protocol
from vsis_hil.protocol.e2e import E2EChecker, E2EOutcome
from vsis_hil.verify.suite import VerifyParams
from vsis_hil.verify.targets import IN_PROCESS_INTERFACES

from tests.helpers.verify import REALTIME_INTERLOCK, REALTIME_OK, REALTIME_VERIFY, REALTIME_WHY, failures, measured, run

PROTOCOL = load_protocol()


@pytest.mark.realtime
@pytest.mark.skipif(not REALTIME_OK, reason=REALTIME_WHY)
def test_stand_in_controller_killed(bus_interface, bus_channels):
    res = run(bus_channels, mode="realtime", ids=["FI-08"], params=REALTIME_INTERLOCK, verify=REALTIME_VERIFY)
    assert not failures(res), "\n".join(failures(res) + res.scenarios[0].notes)
    assert res.scenarios[0].status == "pass"
    assert any(n.startswith("SIGKILL at") for n in res.scenarios[0].notes)
    (m,) = measured(res, "FI-08", "elevator Active cleared")
    p = REALTIME_INTERLOCK
    assert p.cmd_timeout_ticks - 2 <= m <= p.cmd_timeout_ticks + 22


@pytest.mark.realtime
@pytest.mark.skipif(not REALTIME_OK, reason=REALTIME_WHY)
def test_vsis_hil_node_controller_killed(bus_interface, bus_channels):
    """The bench's own controller process (vsis-hil node controller), on a cross-process bus."""
    if bus_interface in IN_PROCESS_INTERFACES:
        pytest.skip(f"vsis-hil node controller cannot join an in-process {bus_interface} bus")
    verify = VerifyParams(latency_ms=REALTIME_VERIFY.latency_ms, retries=REALTIME_VERIFY.retries,
                          controller_kind="node")
    res = run(bus_channels, mode="realtime", ids=["FI-08"], params=REALTIME_INTERLOCK, verify=verify)
    assert not failures(res), "\n".join(failures(res) + res.scenarios[0].notes)
    assert any("vsis-hil node controller killed" in c.name for c in res.checks)


def test_stand_in_sends_protected_frames_at_its_rates():
    cmd = PROTOCOL.message("SurfaceCmd")
    hb = PROTOCOL.message("Heartbeat_CONTROLLER")
    frames = [{"id": cmd.frame_id, "data_id": cmd.data_id, "period_ms": 1,
               "payload": bytes(cmd.encode({"de_cmd_rad": 0.01, "da_cmd_rad": 0.0, "dr_cmd_rad": 0.0}, 0)).hex()},
              {"id": hb.frame_id, "data_id": hb.data_id, "period_ms": 100,
               "payload": bytes(hb.encode({"node_state": 2}, 0)).hex()}]
    proc = subprocess.Popen([sys.executable, "-m", "vsis_hil.verify.standin", "--frames", json.dumps(frames),
                             "--stdout"], stdout=subprocess.PIPE)
    got = {cmd.frame_id: [], hb.frame_id: []}
    try:
        t_end = None
        while True:
            head = proc.stdout.read(3)
            fid, n = struct.unpack("<HB", head)
            got[fid].append((time.monotonic(), proc.stdout.read(n)))
            if t_end is None:
                t_end = time.monotonic() + 0.25
            if time.monotonic() > t_end:
                break
    finally:
        proc.kill()
        proc.wait()
        proc.stdout.close()
    checker = E2EChecker(cmd.data_id, timeout_s=float("inf"), clock=lambda: 0.0)
    outcomes = {checker.check(d) for _t, d in got[cmd.frame_id]}
    assert outcomes <= {E2EOutcome.OK, E2EOutcome.LOST} and E2EOutcome.OK in outcomes
    assert cmd.decode(got[cmd.frame_id][0][1])["de_cmd_rad"] == pytest.approx(0.01)
    assert len(got[cmd.frame_id]) >= 150  # about one per ms over 0.25 s, allowing for a busy host
    assert 2 <= len(got[hb.frame_id]) <= 4
