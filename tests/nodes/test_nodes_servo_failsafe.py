"""The servo node reads the crew's streams fail-safe: a trigger stream counts only while its E2E
checker is VALID, and the safety pilot's panel not in a tick with any E2E failure of its frames.

Found by attacking the bench: a second sender that pre-empts every genuine SafetyPilotPanel frame
with a "held, disconnect 0" frame carrying the counter the panel is about to use makes the genuine
frame REPEATED; the checker went INVALID, but the node only asked whether the stream was fresh and
kept the servos ACTIVE for 200 ms after the safety pilot let go. The harness feeds one servo node the
frames of a healthy bench tick by tick (E2E protected, at their DBC cycles) and attacks them.
"""

from __future__ import annotations

from servo_emulator.interlock import Reason, State
from servo_emulator.params import InterlockParams, ServoParams
from vsis_hil.nodes.base import Inbox, NodeContext, send_schedule
from vsis_hil.nodes.servo import ServoNode
from vsis_hil.protocol import load_protocol
from vsis_hil.protocol.codec import TxChannel
from tests.helpers.servo_node import servo_node_values

PROTOCOL = load_protocol()
DT = 0.001
HELD_FROM, HANDS_OFF_AT = 50, 120


class Bench:
    """One servo node and the frames the other nodes would send it."""

    def __init__(self) -> None:
        self.node = ServoNode(ServoParams(), InterlockParams(), trim_rad={"elevator": -0.0116, "aileron": 0.0})
        self.node.init(NodeContext(protocol=PROTOCOL, dt_s=DT, mode="lockstep"))
        self.k = 0
        self.inbox = Inbox(PROTOCOL, self.node.consumes, clock=lambda: self.k * DT)
        self.tx = {n: TxChannel(PROTOCOL.message(n)) for n in self.node.consumes
                   if n not in ("VssSetting", "VssSettingAck")}
        self.sched = {n: send_schedule(PROTOCOL, n) for n in self.tx}
        self.sp_held = self.exp_held = False
        self.hands_on = True
        #: message -> values a rogue sender puts on the bus just before each genuine frame, with the
        #: counter the genuine sender is about to use
        self.preempt: dict[str, dict] = {}

    def values(self, name: str) -> dict:
        return servo_node_values(name, sp_held=self.sp_held, exp_held=self.exp_held, hands_on=self.hands_on)

    def tick(self):
        k = self.k
        inbox = self.inbox
        inbox.begin_tick()
        for name, tx in self.tx.items():
            cycle, phase = self.sched[name]
            if k % cycle != phase:
                continue
            rogue = self.preempt.get(name)
            if rogue is not None:
                inbox.deliver_frame(name, tx.codec.encode_frame(rogue, tx.counter), k)
            inbox.deliver_frame(name, tx.encode_frame(self.values(name)), k)
        inbox.poll_timeouts()
        self.node.step(k, inbox)
        self.k += 1
        return self.node.il_out

    def run_until(self, k_end: int) -> None:
        while self.k < k_end:
            self.sp_held = self.exp_held = self.k >= HELD_FROM
            self.hands_on = self.k < HANDS_OFF_AT
            self.tick()

    def engaged(self) -> None:
        self.run_until(HANDS_OFF_AT + 30)
        assert self.node.il_out.state == State.ACTIVE, self.node.il_out


def _release_under(rogue_on: str | None, release: str) -> tuple[int, Reason]:
    """Engage, start pre-empting ``rogue_on``'s frames with 'held', release ``release``'s triggers;
    the ticks until the interlock leaves ACTIVE and the reason it gives."""
    b = Bench()
    b.engaged()
    if rogue_on is not None:
        b.preempt[rogue_on] = {**b.values(rogue_on)}
    t0 = b.k
    setattr(b, "sp_held" if release == "SafetyPilotPanel" else "exp_held", False)
    for _ in range(500):
        b.hands_on = False
        out = b.tick()
        if out.state != State.ACTIVE:
            return b.k - t0, out.event
    raise AssertionError(f"still ACTIVE 500 ms after the {release} release (rogue on {rogue_on})")


def test_a_release_disengages_within_one_frame_period():
    ticks, reason = _release_under(None, "SafetyPilotPanel")
    assert ticks <= 20 + 1 and reason == Reason.SP_TRIGGER_RELEASED


def test_preempted_safety_pilot_panel_disengages_at_its_first_repeated_frame():
    """Every genuine panel frame is REPEATED behind the rogue's 'held': the first one already reads
    as released (any E2E failure on the panel), within one panel period (20 ms) of the release, and
    the interlock names the panel lost, not a release it never saw."""
    ticks, reason = _release_under("SafetyPilotPanel", "SafetyPilotPanel")
    assert ticks <= 20 + 1, ticks
    assert reason == Reason.SP_PANEL_LOST


def test_preempted_experimenter_station_disengages_once_its_checker_is_invalid():
    """The experimenter's station: three REPEATED frames (the checker's error budget) make its
    checker INVALID and the stream reads as released, within four 20 ms periods."""
    ticks, reason = _release_under("ExperimenterTriggers", "ExperimenterTriggers")
    assert ticks <= 4 * 20 + 1, ticks
    assert reason == Reason.EXP_STATION_LOST


def test_a_stopped_crew_stream_disengages_as_lost_not_released():
    """The panel's (or the station's) frames stop while ACTIVE, the last ones showing the triggers
    held (a skipped real-time stretch, a pulled connector): its E2E timeout (3 periods) disengages
    the servos, and the reason names the stream lost. Before, the interlock logged
    SP_TRIGGER_RELEASED for a release no frame showed."""
    for name, want in (("SafetyPilotPanel", Reason.SP_PANEL_LOST), ("ExperimenterTriggers", Reason.EXP_STATION_LOST)):
        b = Bench()
        b.engaged()
        period = b.sched[name][0]
        del b.tx[name]  # the stream stops; the triggers stay held in its last frame
        t0 = b.k
        for _ in range(200):
            out = b.tick()
            if out.state != State.ACTIVE:
                break
        assert out.state == State.DECLUTCHED and out.event == want, (name, out)
        assert b.k - t0 <= 4 * period + 1, b.k - t0


def test_start_up_frames_keep_the_power_up_inhibit():
    """Triggers held from the very first frame (checker still INIT, then VALID) never arm: the
    inhibit needs valid frames showing them released (IL-03)."""
    b = Bench()
    for _ in range(200):
        b.sp_held = b.exp_held = True
        out = b.tick()
        assert out.state == State.DECLUTCHED and not out.armed_pitch and not out.armed_roll


def test_a_second_sender_out_of_sequence_never_arms():
    """A rogue sender puts two ExperimenterTriggers 'held' frames with a valid CRC on the bus after
    every genuine 'released' frame, the first out of sequence, the second in sequence with it (the
    issue's 9-then-10), while the safety pilot holds his triggers. Before, the checker took the
    counter of the frame it had just rejected and delivered the second: both axes armed at the
    rogue's first pair. Now the second is SYNC (profile 1 follows a new counter only after its SYNC
    frames), nothing of the rogue's reaches the node, and the jumps spend the checker's error
    budget: no axis arms, whatever the rogue's counter."""
    for offset in range(4, 12):
        b = Bench()
        tx = b.tx["ExperimenterTriggers"]
        cycle, phase = b.sched["ExperimenterTriggers"]
        held = {"trigger_pitch": 1, "trigger_roll": 1, "fault_reset": 0}
        for _ in range(800):
            b.sp_held = b.k >= HELD_FROM
            b.exp_held = False
            out = b.tick()
            if b.k > 100 and (b.k - 1) % cycle == phase:  # right after a genuine frame
                c = (tx.counter + offset) % 15
                for j in range(2):
                    b.inbox.deliver_frame("ExperimenterTriggers", tx.codec.encode_frame(held, (c + j) % 15), b.k)
            assert not (out.armed_pitch or out.armed_roll) and out.state == State.DECLUTCHED, (offset, b.k, out)
        counts = b.inbox.checker("ExperimenterTriggers").counts
        assert counts["WRONG_SEQUENCE"] > 10 and counts["SYNC"] > 10, counts
