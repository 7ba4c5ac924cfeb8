"""The servo node with authentication on: what a second sender without the key achieves.

Without authentication a sender that knows the DBC takes a crew stream over (docs/verify.md: a
free-running counter armed both axes, a replay at 1 ms armed them). With it, the genuine senders
follow each frame with its authenticator (freshness value and AES-CMAC), and the node reads a
stream whose frames fail their authenticator as lost (triggers released), drops an
unauthenticated command (the watchdog acts), and refuses replayed authentic frames as stale.
"""

from __future__ import annotations

import pytest

from servo_emulator.interlock import Reason, State
from servo_emulator.params import InterlockParams, ServoParams
from vsis_hil.nodes.base import Inbox, NodeContext, send_schedule
from vsis_hil.nodes.servo import ServoNode
from vsis_hil.protocol import load_protocol
from vsis_hil.protocol.codec import TxChannel
from vsis_hil.protocol.secoc import SecOC
from tests.helpers.servo_node import servo_node_values

PROTOCOL = load_protocol()
DT = 0.001
HELD_FROM, HANDS_OFF_AT = 50, 120
KEY = bytes(range(16))
EVERY = ("SafetyPilotPanel", "ExperimenterTriggers", "SurfaceCmd", "VssSetting")


class Bench:
    """One servo node with authentication on, and the frames the other nodes would send it."""

    def __init__(self, messages=EVERY) -> None:
        self.secoc = SecOC(PROTOCOL, KEY, messages)
        self.node = ServoNode(ServoParams(), InterlockParams(), trim_rad={"elevator": -0.0116, "aileron": 0.0})
        self.node.init(NodeContext(protocol=PROTOCOL, dt_s=DT, mode="lockstep"))
        self.k = 0
        self.inbox = Inbox(PROTOCOL, self.node.consumes, clock=lambda: self.k * DT, secoc=self.secoc)
        self.faults: list[tuple[str, str]] = []
        self.inbox.on_auth_fault = lambda name, reason: self.faults.append((name, reason))
        self.auth = self.secoc.authenticator()
        self.tx = {n: TxChannel(PROTOCOL.message(n)) for n in self.node.consumes
                   if n not in ("VssSetting", "VssSettingAck")}
        self.sched = {n: send_schedule(PROTOCOL, n) for n in self.tx}
        self.sp_held = self.exp_held = False
        self.hands_on = True
        self.silenced: set[str] = set()
        #: message -> callable(tick) -> list of (name, bytes) a second sender puts on the bus this tick,
        #: before the genuine frame
        self.rogue: dict[str, object] = {}
        #: every genuine (frame, authenticator) pair sent, per message
        self.captured: dict[str, list[tuple[bytes, bytes]]] = {}

    def values(self, name: str) -> dict:
        return servo_node_values(name, sp_held=self.sp_held, exp_held=self.exp_held, hands_on=self.hands_on)

    def tick(self):
        k = self.k
        inbox = self.inbox
        inbox.begin_tick()
        for name, rogue in self.rogue.items():
            for n, data in rogue(k):
                inbox.deliver_frame(n, data, k)
        for name, tx in self.tx.items():
            cycle, phase = self.sched[name]
            if k % cycle != phase or name in self.silenced:
                continue
            data = tx.encode_frame(self.values(name))
            inbox.deliver_frame(name, data, k)
            if self.auth.covers(name):
                auth_name, _, auth = self.auth.auth_frame(name, data)
                inbox.deliver_frame(auth_name, auth, k)
                self.captured.setdefault(name, []).append((data, auth))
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


def _forger(bench: Bench, name: str, values: dict, every_ms: int, *, key: bytes | None = None):
    """A sender that knows the DBC and the data ids but not the key: 'values' with a valid CRC and the
    genuine stream's next counter, every ``every_ms``, with an authenticator made with ``key`` (a
    wrong one) or none at all."""
    tx = bench.tx[name]
    forged = SecOC(PROTOCOL, key, [name]).authenticator() if key is not None else None

    def frames(k):
        if k % every_ms:
            return []
        data = tx.codec.encode_frame(values, tx.counter)
        out = [(name, data)]
        if forged is not None:
            out.append(forged.auth_frame(name, data)[::2])
        return out
    return frames


def test_authenticated_streams_engage_and_the_release_disengages():
    b = Bench()
    b.engaged()
    assert b.faults == [] and b.inbox.stats.auth_failed == 0
    assert b.inbox.stats.auth_ok > 100
    b.sp_held = False
    for _ in range(25):
        b.hands_on = False
        out = b.tick()
        if out.state != State.ACTIVE:
            break
    assert out.event == Reason.SP_TRIGGER_RELEASED


@pytest.mark.parametrize("key", [None, bytes(16)], ids=["no authenticator", "wrong key"])
def test_forged_held_panel_frames_disengage_at_the_first_and_name_the_panel_lost(key):
    """While ACTIVE the safety pilot releases and a forger sends 'held' with valid CRCs before each
    genuine panel frame: every forged frame fails its authenticator, so the panel reads as lost at
    the first one (without authentication this kept the servos ACTIVE, AT-01 in docs/verify.md)."""
    b = Bench()
    b.engaged()
    held = {**b.values("SafetyPilotPanel"), "trigger_pitch": 1, "trigger_roll": 1}
    cycle, phase = b.sched["SafetyPilotPanel"]
    forge = _forger(b, "SafetyPilotPanel", held, 1, key=key)
    b.rogue["SafetyPilotPanel"] = lambda k: forge(k) if k % cycle == phase else []
    t0 = b.k
    for _ in range(40):
        b.hands_on = False
        out = b.tick()
        if out.state != State.ACTIVE:
            break
    assert out.state == State.DECLUTCHED and out.event == Reason.SP_PANEL_LOST
    assert b.k - t0 <= 21
    reasons = {r for n, r in b.faults if n == "SafetyPilotPanel"}
    assert reasons == ({"missing"} if key is None else {"mac"})


def test_a_forger_on_the_experimenters_station_never_arms():
    """Safety pilot holding, experimenter released; a forger sends 'held' every 5 ms on the genuine
    stream's next counter (without authentication it armed both axes at once, AT-02 +1)."""
    b = Bench()
    b.run_until(HELD_FROM)
    b.sp_held, b.exp_held = True, False
    b.rogue["ExperimenterTriggers"] = _forger(
        b, "ExperimenterTriggers", {"trigger_pitch": 1, "trigger_roll": 1, "fault_reset": 0}, 5, key=bytes(16))
    for _ in range(300):
        out = b.tick()
        assert not (out.armed_pitch or out.armed_roll), (b.k, out)
    assert b.inbox.verifier.per_message["ExperimenterTriggers"]["mac"] >= 59


@pytest.mark.parametrize("every_ms", [1, 5, 20])
def test_replayed_authentic_crew_frames_are_stale_and_arm_nothing(every_ms):
    """300 ms of the crew's authentic frames captured during an engage, replayed in a loop while the
    crew sends 'released' (without authentication the 1 ms replay armed, AT-03)."""
    b = Bench()
    b.engaged()
    cap = {n: list(b.captured[n][-15:]) for n in ("SafetyPilotPanel", "ExperimenterTriggers")}
    b.sp_held = b.exp_held = False
    b.hands_on = True
    for _ in range(60):
        b.tick()
    assert b.node.il_out.state == State.DECLUTCHED

    def replay(name):
        frames = cap[name]

        def out(k):
            if k % every_ms:
                return []
            data, auth = frames[(k // every_ms) % len(frames)]
            return [(name, data), (f"{name}Auth", auth)]
        return out

    for name in cap:
        b.rogue[name] = replay(name)
    for _ in range(300):
        out = b.tick()
        assert not (out.armed_pitch or out.armed_roll) and out.state == State.DECLUTCHED, (b.k, out)
    assert b.inbox.verifier.counts["stale"] >= 2 * 300 // every_ms - 2


def test_an_unauthenticated_command_is_not_applied_and_the_watchdog_acts():
    """The controller's commands stop; a forger sends commands (valid CRC, next counter, wrong key)
    every 1 ms: none is taken, COMMAND_STALE at cmd_timeout + 1 from the last genuine command."""
    b = Bench()
    b.engaged()
    b.silenced.add("SurfaceCmd")
    b.rogue["SurfaceCmd"] = _forger(b, "SurfaceCmd", {"de_cmd_rad": 0.1, "da_cmd_rad": 0.0, "dr_cmd_rad": 0.0},
                                    1, key=bytes(16))
    t0 = b.k
    for _ in range(20):
        b.hands_on = False
        out = b.tick()
        if out.state != State.ACTIVE:
            break
    assert out.event == Reason.COMMAND_STALE
    assert b.k - t0 == InterlockParams().cmd_timeout_ticks + 1
    # the forged deflection never reached the servo: the last command taken is the genuine one
    assert b.inbox.get("SurfaceCmd")["de_cmd_rad"] == pytest.approx(-0.0116, abs=1e-5)


def test_forged_frames_before_the_genuine_sender_starts_deliver_nothing():
    """The panel not yet sending; a forger sends 'held' (valid CRC, counters in sequence, a wrong key)
    every 1 ms: the node has no panel record at all (without authentication the forged stream would
    be the panel's), and every forged frame is counted."""
    b = Bench()
    b.silenced.add("SafetyPilotPanel")
    b.exp_held = True
    held = {"trigger_pitch": 1, "trigger_roll": 1, "disconnect": 0, "column_force_n": 0.0, "wheel_force_n": 0.0}
    tx = b.tx["SafetyPilotPanel"]
    forged = SecOC(PROTOCOL, bytes(16), ["SafetyPilotPanel"]).authenticator()

    def frames(k):
        data = tx.encode_frame(held)
        return [("SafetyPilotPanel", data), forged.auth_frame("SafetyPilotPanel", data)[::2]]
    b.rogue["SafetyPilotPanel"] = frames
    for _ in range(200):
        out = b.tick()
        assert not (out.armed_pitch or out.armed_roll), (b.k, out)
    assert b.inbox.record("SafetyPilotPanel") is None
    assert b.inbox.verifier.per_message["SafetyPilotPanel"] == {"mac": 200}


def test_without_surfacecmd_in_the_list_its_frames_need_no_authenticator():
    b = Bench(messages=("SafetyPilotPanel", "ExperimenterTriggers", "VssSetting"))
    b.engaged()
    assert "SurfaceCmd" not in b.inbox.verifier.messages and b.faults == []
