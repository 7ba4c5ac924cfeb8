"""The fault-injecting bus proxy: each fault does to the frames what its name says, as the
receiver's E2E check sees it, and the read-filtered proxy never hides queued frames."""

from __future__ import annotations

import can
import pytest

from vsis_hil.errors import BusError
from vsis_hil.protocol import load_protocol
from vsis_hil.protocol.codec import TxChannel
from vsis_hil.protocol.e2e import E2EChecker
from vsis_hil.verify.buswrap import ReadFilteredBus
from vsis_hil.verify.faults import FaultInjectingBus, FaultRule, RogueSource, max_gap_ms, send_times

PROTOCOL = load_protocol()
CMD = PROTOCOL.message("SurfaceCmd")
VALUES = {"de_cmd_rad": 0.01, "da_cmd_rad": -0.02, "dr_cmd_rad": 0.0}


class Recorder:
    """A bus that keeps what is sent."""

    def __init__(self) -> None:
        self.frames: list[can.Message] = []

    def send(self, msg, timeout=None) -> None:
        self.frames.append(msg)

    def recv(self, timeout=None):
        return None

    def set_filters(self, filters=None) -> None:
        pass

    def shutdown(self) -> None:
        pass


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _rig():
    rec, clock = Recorder(), Clock()
    bus = FaultInjectingBus(rec, {CMD.frame_id: CMD.data_id}, clock)
    return rec, clock, bus, TxChannel(CMD)


def _send(bus, clock, ch, n: int) -> None:
    for _ in range(n):
        bus.send(can.Message(arbitration_id=CMD.frame_id, data=ch.encode(VALUES), is_extended_id=False))
        bus.service()
        clock.t += 1.0


def _outcomes(frames) -> list[str]:
    checker = E2EChecker(CMD.data_id, timeout_s=float("inf"), clock=lambda: 0.0)
    return [checker.check(f.data).name for f in frames]


def test_clean_frames_pass_the_receivers_check():
    rec, clock, bus, ch = _rig()
    _send(bus, clock, ch, 20)
    assert _outcomes(rec.frames) == ["OK"] * 20
    assert [f.action for f in bus.sent] == ["ok"] * 20


@pytest.mark.parametrize("kind, kw, expect", [
    ("corrupt_crc", {}, "WRONG_CRC"),
    ("wrong_data_id", {"data_id": 80}, "WRONG_CRC"),
    ("masquerade", {"replacement": lambda: bytes(TxChannel(PROTOCOL.message("ElevatorServoStatus")).encode(
        {"surface_rad": 0.0, "servo_rad": 0.0, "current_a": 0.0, "engaged": 0, "active": 0, "saturated": 0,
         "torque_limited": 0, "fault": 0, "reduction_active": 0}))}, "WRONG_CRC"),
])
def test_damaged_frames_fail_the_receivers_check(kind, kw, expect):
    rec, clock, bus, ch = _rig()
    bus.add(FaultRule(kind, CMD.frame_id, every=2, count=3, **kw))
    _send(bus, clock, ch, 10)
    got = _outcomes(rec.frames)
    assert got[0:6:2] == [expect] * 3
    assert got[6:] == ["OK", "OK", "OK", "OK"]


def test_repeat_duplicates_the_frame_so_its_counter_repeats():
    rec, clock, bus, ch = _rig()
    bus.add(FaultRule("repeat", CMD.frame_id, count=1))
    _send(bus, clock, ch, 3)
    assert len(rec.frames) == 4 and rec.frames[0].data == rec.frames[1].data
    assert _outcomes(rec.frames) == ["OK", "REPEATED", "OK", "OK"]


@pytest.mark.parametrize("amount, expect", [(1, ["LOST", "OK", "OK"]), (4, ["WRONG_SEQUENCE", "SYNC", "SYNC"])])
def test_skip_counter_moves_the_senders_counter_for_good(amount, expect):
    """A skipped counter: within the accepted step the frame is LOST and the next are OK; beyond
    it WRONG_SEQUENCE, and the receiver follows the new counter after its SYNC frames."""
    rec, clock, bus, ch = _rig()
    _send(bus, clock, ch, 2)
    bus.add(FaultRule("skip_counter", CMD.frame_id, count=1, amount=amount))
    _send(bus, clock, ch, 3)
    assert _outcomes(rec.frames) == ["OK", "OK", *expect]
    assert CMD.counter_of(rec.frames[2].data) == (2 + amount) % 15


def test_drop_and_the_gap_it_leaves():
    rec, clock, bus, ch = _rig()
    _send(bus, clock, ch, 2)
    bus.add(FaultRule("drop", CMD.frame_id, count=3))
    _send(bus, clock, ch, 5)
    assert len(rec.frames) == 4
    assert send_times(bus.sent, CMD.frame_id) == [0.0, 1.0, 5.0, 6.0]
    assert max_gap_ms(send_times(bus.sent, CMD.frame_id)) == 4.0
    # three frames lost: a counter step of 4, beyond the receiver's accepted 3; then SYNC
    assert _outcomes(rec.frames) == ["OK", "OK", "WRONG_SEQUENCE", "SYNC"]


def test_delay_holds_frames_back_in_order():
    rec, clock, bus, ch = _rig()
    rule = bus.add(FaultRule("delay", CMD.frame_id, delay_ms=3.0))
    _send(bus, clock, ch, 5)  # sent at 0..4, released at 3..4 so far
    assert len(rec.frames) == 2 and bus.pending == 3
    bus.remove(rule)
    _send(bus, clock, ch, 3)  # behind the held ones: never overtaking
    bus.clear()
    assert _outcomes(rec.frames) == ["OK"] * 8
    released = [f.t_ms for f in bus.sent]
    assert released[:2] == [3.0, 4.0]


def test_rogue_source_adds_frames_at_its_period():
    rec, clock, bus, ch = _rig()
    rogue = bus.add_rogue(RogueSource(0x30, lambda: b"\x00\x01", period_ms=5.0))
    for _ in range(20):
        bus.service()
        clock.t += 1.0
    assert rogue.sent == 4 and all(f.arbitration_id == 0x30 for f in rec.frames)


def test_rule_arguments_are_checked():
    with pytest.raises(ValueError, match="fault kind: expected one of"):
        FaultRule("flip", 1)
    with pytest.raises(ValueError, match="skip_counter amount: expected 1..14, got 0"):
        FaultRule("skip_counter", 1)
    with pytest.raises(ValueError, match="wrong_data_id: expected a data_id"):
        FaultRule("wrong_data_id", 1)
    with pytest.raises(ValueError, match="delay_ms: expected > 0"):
        FaultRule("delay", 1)


def test_error_frames_where_the_interface_sends_them():
    a = can.Bus(interface="virtual", channel="f_err", receive_own_messages=False)
    b = can.Bus(interface="virtual", channel="f_err")
    try:
        FaultInjectingBus(a, {}, lambda: 0.0).send_error_frame()
        msg = b.recv(1.0)
        assert msg is not None and msg.is_error_frame
    finally:
        a.shutdown()
        b.shutdown()

    class Refuses(Recorder):
        def send(self, msg, timeout=None):
            raise can.CanOperationError("error frames not supported")

    with pytest.raises(BusError, match="cannot send an error frame: error frames not supported"):
        FaultInjectingBus(Refuses(), {}, lambda: 0.0).send_error_frame()


def test_read_filtered_bus_does_not_stop_at_a_filtered_frame():
    """python-can's recv(timeout=0) returns None at the first frame its filter rejects; the proxy
    reads on and returns the matching frame behind it."""
    tx = can.Bus(interface="virtual", channel="f_filt")
    raw = can.Bus(interface="virtual", channel="f_filt")
    wrapped = ReadFilteredBus(can.Bus(interface="virtual", channel="f_filt"))
    flt = [{"can_id": 0x456, "can_mask": 0x7FF, "extended": False}]
    raw.set_filters(flt)
    wrapped.set_filters(flt)
    try:
        tx.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
        tx.send(can.Message(arbitration_id=0x456, data=b"\x02", is_extended_id=False))
        assert raw.recv(0.0) is None  # the python-can behaviour the proxy exists for
        got = wrapped.recv(0.0)
        assert got is not None and got.arbitration_id == 0x456
        assert wrapped.recv(0.0) is None
    finally:
        for bus in (tx, raw, wrapped):
            bus.shutdown()


def _forge(counter: int) -> bytes:
    return bytes(CMD.encode({"de_cmd_rad": 0.1, "da_cmd_rad": 0.0, "dr_cmd_rad": 0.0}, counter))


def test_preempt_puts_a_valid_frame_with_the_genuine_counter_first():
    """A second sender's frame with the counter the genuine frame carries goes out before it: the
    receiver takes the forged one (OK) and finds the genuine one REPEATED."""
    rec, clock, bus, ch = _rig()
    _send(bus, clock, ch, 3)
    bus.add(FaultRule("preempt", CMD.frame_id, count=2, forge=_forge))
    _send(bus, clock, ch, 3)
    chk = E2EChecker(CMD.data_id, timeout_s=float("inf"), clock=lambda: 0.0)
    outcomes = [chk.check(m.data).name for m in rec.frames]
    assert outcomes == ["OK", "OK", "OK", "OK", "REPEATED", "OK", "REPEATED", "OK"]
    assert [f.action for f in bus.sent] == ["ok"] * 3 + ["preempt", "ok", "preempt", "ok", "ok"]
    assert CMD.decode(rec.frames[3].data)["de_cmd_rad"] == pytest.approx(0.1)


def test_follow_sends_a_burst_out_of_sequence_after_each_genuine_frame():
    rec, clock, bus, ch = _rig()
    _send(bus, clock, ch, 2)
    bus.add(FaultRule("follow", CMD.frame_id, amount=5, burst=2, forge=_forge))
    _send(bus, clock, ch, 1)
    counters = [m.data[1] & 0x0F for m in rec.frames]
    assert counters == [0, 1, 2, 7, 8]
    chk = E2EChecker(CMD.data_id, timeout_s=float("inf"), clock=lambda: 0.0)
    assert [chk.check(m.data).name for m in rec.frames] == ["OK", "OK", "OK", "WRONG_SEQUENCE", "SYNC"]
    with pytest.raises(ValueError, match="forge"):
        FaultRule("follow", CMD.frame_id)


def test_rogue_source_replays_frames_of_several_ids_and_sends_look_alikes():
    rec, clock, bus, _ch = _rig()
    frames = iter([(0x20, b"\x01\x02"), (0x30, b"\x03")])
    bus.add_rogue(RogueSource(0, lambda: next(frames, None), period_ms=1.0))
    bus.add_rogue(RogueSource(CMD.frame_id, lambda: bytes(8), period_ms=1.0, extended=True, fd=True))
    for _ in range(4):
        bus.service()
        clock.t += 1.0
    replay = [(m.arbitration_id, bytes(m.data)) for m in rec.frames if not m.is_extended_id]
    assert replay == [(0x20, b"\x01\x02"), (0x30, b"\x03")]
    look = [m for m in rec.frames if m.is_extended_id]
    assert len(look) == 4 and all(m.is_fd and m.arbitration_id == CMD.frame_id for m in look)
