"""The inbox's fixed-layout records: what a node sees is what the dict-per-frame inbox showed
(latest valid values, fresh counts, this tick's E2E outcomes, every event frame), by name and by
position, and a record or dict once handed out does not change under the node."""

from __future__ import annotations

import pytest

from vsis_hil.nodes.base import Inbox
from vsis_hil.protocol import load_protocol
from vsis_hil.protocol.codec import TxChannel
from vsis_hil.protocol.e2e import E2EOutcome

PROTOCOL = load_protocol()
CONSUMES = {"SurfaceCmd": "fbw", "VssSetting": "fbw", "Heartbeat_CONTROLLER": "fbw"}


def _inbox():
    return Inbox(PROTOCOL, CONSUMES, clock=lambda: 0.0)


def _cmd(de):
    return {"de_cmd_rad": de, "da_cmd_rad": -0.002, "dr_cmd_rad": 0.0}


def test_records_and_dicts_show_the_latest_valid_frame():
    inbox = _inbox()
    tx = TxChannel(PROTOCOL.message("SurfaceCmd"))
    assert inbox.get("SurfaceCmd") is None and inbox.record("SurfaceCmd") is None
    f1 = tx.encode_frame(_cmd(0.01))
    inbox.deliver_frame("SurfaceCmd", f1, 1)
    d1, r1 = inbox.get("SurfaceCmd"), inbox.record("SurfaceCmd")
    assert d1 == PROTOCOL.message("SurfaceCmd").decode(f1)
    assert r1 == tuple(d1.values())
    i = inbox.index("SurfaceCmd")
    assert r1[i["de_cmd_rad"]] == d1["de_cmd_rad"] == pytest.approx(0.01, abs=5e-6)
    assert inbox.get("SurfaceCmd") is d1  # built once per frame
    assert inbox.fresh == {"SurfaceCmd": 1} and inbox.last_tick["SurfaceCmd"] == 1
    inbox.deliver_frame("SurfaceCmd", tx.encode_frame(_cmd(0.02)), 2)
    assert inbox.get("SurfaceCmd")["de_cmd_rad"] == pytest.approx(0.02, abs=5e-6)
    assert d1["de_cmd_rad"] == pytest.approx(0.01, abs=5e-6) and r1 == tuple(d1.values())  # unchanged
    assert inbox.fresh["SurfaceCmd"] == 2
    # a corrupted frame: counted, reported for this tick, the last valid values stay
    bad = bytearray(tx.encode_frame(_cmd(0.03)))
    bad[5] ^= 0x10
    inbox.deliver_frame("SurfaceCmd", bytes(bad), 3)
    assert inbox.errors == {"SurfaceCmd": [E2EOutcome.WRONG_CRC]} and inbox.stats.e2e_errors == 1
    assert inbox.get("SurfaceCmd")["de_cmd_rad"] == pytest.approx(0.02, abs=5e-6)
    assert set(inbox.latest) == {"SurfaceCmd"}
    inbox.begin_tick()
    assert inbox.fresh == {} and inbox.errors == {}
    assert inbox.get("SurfaceCmd")["de_cmd_rad"] == pytest.approx(0.02, abs=5e-6)


def test_every_event_frame_of_a_tick_is_a_dict():
    inbox = _inbox()
    tx = TxChannel(PROTOCOL.message("VssSetting"))
    sent = [{"setting_id": 3, "value": 1.25, "sequence": 7}, {"setting_id": 0, "value": 0.0, "sequence": 8}]
    frames = [tx.encode_frame(v) for v in sent]
    for f in frames:
        inbox.deliver_frame("VssSetting", f, 4)
    events = inbox.events["VssSetting"]
    assert events == [PROTOCOL.message("VssSetting").decode(f) for f in frames]
    assert all(type(e) is dict for e in events)
    assert [(e["setting_id"], e["sequence"]) for e in events] == [(3, 7), (0, 8)]
    assert inbox.get("VssSetting") == events[-1]


def test_unquantised_values_as_dicts_and_as_records():
    inbox = _inbox()
    inbox.deliver_values("SurfaceCmd", _cmd(0.0123456789), 1)
    d = inbox.get("SurfaceCmd")
    assert d == _cmd(0.0123456789)  # not quantised
    assert inbox.record("SurfaceCmd") == (0.0123456789, -0.002, 0.0)
    assert inbox.get("SurfaceCmd") is d
    inbox.deliver_values("SurfaceCmd", (0.5, 0.25, 0.125), 2)
    assert inbox.get("SurfaceCmd") == {"de_cmd_rad": 0.5, "da_cmd_rad": 0.25, "dr_cmd_rad": 0.125}
    assert inbox.fresh["SurfaceCmd"] == 2
    inbox.deliver_values("VssSetting", (3, 1.5, 9), 2)
    assert inbox.events["VssSetting"] == [{"setting_id": 3, "value": 1.5, "sequence": 9}]


def test_timeouts_polled_on_one_clock_reading():
    t = [0.0]
    inbox = Inbox(PROTOCOL, CONSUMES, clock=lambda: t[0])
    tx = TxChannel(PROTOCOL.message("SurfaceCmd"))
    inbox.deliver_frame("SurfaceCmd", tx.encode_frame(_cmd(0.0)), 0)
    t[0] = 0.002
    inbox.poll_timeouts()
    assert inbox.errors == {}
    t[0] = 0.0041
    inbox.poll_timeouts()
    inbox.poll_timeouts()
    assert inbox.errors == {"SurfaceCmd": [E2EOutcome.TIMEOUT]}
    assert not inbox.checker("SurfaceCmd").fresh


@pytest.mark.parametrize("quantise", [True, False])
def test_a_node_may_send_a_record(quantise):
    """A logic returning a record tuple sends the frame a dict would: same bytes, same values."""
    from vsis_hil.nodes.base import NodeLogic
    from vsis_hil.nodes.offline import OfflineRouter

    class Sender(NodeLogic):
        name = "controller"
        dbc_nodes = ("CONTROLLER",)

        def __init__(self, as_record):
            self.as_record = as_record

        def step(self, tick, inbox):
            v = (0.001 * tick, -0.002, 0.0)
            return {"SurfaceCmd": v if self.as_record else dict(zip(PROTOCOL.message("SurfaceCmd").fields, v))}

    class Receiver(NodeLogic):
        name = "servo"
        dbc_nodes = ("SERVO_ELEV",)
        consumes = {"SurfaceCmd": "fbw"}

        def init(self, ctx):
            super().init(ctx)
            self.seen = []

        def step(self, tick, inbox):
            self.seen.append(inbox.get("SurfaceCmd"))
            return {}

    runs = []
    for as_record in (False, True):
        frames = []
        rx = Receiver()
        router = OfflineRouter(PROTOCOL, [Sender(as_record), rx], quantise=quantise,
                               frame_sink=lambda bus, fid, data, tick: frames.append((bus, fid, data, tick)))
        router.run(20)
        runs.append((frames, rx.seen))
    assert runs[0] == runs[1]
    assert runs[0][1][5]["de_cmd_rad"] == pytest.approx(0.004, abs=5e-6 if quantise else 0.0)
