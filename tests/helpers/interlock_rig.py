"""A tick-by-tick driver of an interlock and the requirement scenarios IL-xx of docs/servo.md.

Each ``scenario_il_xx(lock)`` drives one requirement against an interlock (the default one or a
mutant) and raises AssertionError when the requirement is violated, with timings in ticks. The
default interlock must pass all of them; every mutant must fail at least one of those it claims
to break (test_servo_interlock.py).
"""

from __future__ import annotations

from servo_emulator.interlock import (
    DISENGAGE_PRIORITY, INTERLOCK, Interlock, InterlockInputs, InterlockOutputs, Reason, State,
    initial_state)
from servo_emulator.params import InterlockParams

TRIGGERS = ("sp_trig_pitch", "sp_trig_roll", "exp_trig_pitch", "exp_trig_roll")
ALL_HELD = dict.fromkeys(TRIGGERS, True)


class Rig:
    """Holds the interlock inputs between ticks, like a node holding the last frame values.

    ``set(**kw)`` changes inputs from now on; ``tick(n, **once)`` runs ``n`` ticks, ``once``
    applying to these ticks only. By default a valid command frame and a controller heartbeat
    arrive every tick and the evaluation pilot has his hand on the stick.
    """

    def __init__(self, lock: Interlock = INTERLOCK, params: InterlockParams | None = None,
                 **inputs) -> None:
        self.lock = lock
        self.params = params or InterlockParams()
        self.state = initial_state()
        self.inputs = dict(cmd_ok=True, heartbeat_ok=True, hands_on=True)
        self.inputs.update(inputs)
        self.now = -1
        self.history: list[InterlockOutputs] = []

    def set(self, **kw) -> "Rig":
        self.inputs.update(kw)
        return self

    def tick(self, n: int = 1, **once) -> InterlockOutputs:
        out = None
        for _ in range(n):
            inp = InterlockInputs(**{**self.inputs, **once})
            out, self.state = self.lock.step(self.params, self.state, inp)
            self.now += 1
            self.history.append(out)
        return out

    def until(self, predicate, limit: int = 10_000, **once) -> int:
        """Tick until ``predicate(outputs)``; the number of ticks it took (1 = this tick)."""
        for n in range(1, limit + 1):
            if predicate(self.tick(**once)):
                return n
        raise AssertionError(f"condition not reached in {limit} ticks")

    def engage(self) -> InterlockOutputs:
        """The nominal engage sequence: triggers pressed, hand on, hands off -> ACTIVE."""
        self.set(**dict.fromkeys(TRIGGERS, False), sp_disconnect=False, hands_on=True)
        self.tick()
        self.set(**ALL_HELD)
        out = self.tick()
        assert out.state == State.ARMED and out.event == Reason.ARMED, out
        self.tick(2)
        self.set(hands_on=False)
        out = self.tick()
        assert out.state == State.ACTIVE and out.event == Reason.ENGAGED, out
        return out

    def events(self) -> list[Reason]:
        return [o.event for o in self.history if o.event != Reason.NONE]


def _assert_disengaged(out: InterlockOutputs, reason: Reason, latched: bool) -> None:
    assert not out.active, f"still active, expected disengage by {reason.name}"
    assert out.event == reason, f"event {out.event.name}, expected {reason.name}"
    want = State.FAULT_LATCHED if latched else State.DECLUTCHED
    assert out.state == want, f"state {out.state.name}, expected {want.name}"


# --- the requirement scenarios ------------------------------------------------------------------

def scenario_il_01(lock: Interlock = INTERLOCK) -> None:
    """IL-01: an axis is armed only while both its triggers are held (and no disconnect)."""
    for missing in TRIGGERS:
        rig = Rig(lock)
        rig.tick()
        rig.set(**{**ALL_HELD, missing: False})
        for _ in range(50):
            out = rig.tick()
            axis_ok = out.armed_roll if missing.endswith("pitch") else out.armed_pitch
            axis_bad = out.armed_pitch if missing.endswith("pitch") else out.armed_roll
            assert not axis_bad, f"axis armed without {missing}"
            assert axis_ok, f"the other axis should be armed with both its triggers ({missing})"
            assert out.state == State.DECLUTCHED, f"{out.state.name} without {missing}"
        rig.set(hands_on=False)
        assert not rig.tick(20).active, f"active without {missing}"
    rig = Rig(lock)
    rig.tick()
    out = rig.tick(10, **ALL_HELD, sp_disconnect=True)
    assert not (out.armed_pitch or out.armed_roll), "armed with the disconnect pressed"


def scenario_il_02(lock: Interlock = INTERLOCK) -> None:
    """IL-02: ARMED on the tick the second axis arms; DISARMED on the tick one axis disarms."""
    rig = Rig(lock)
    rig.tick()
    out = rig.tick(5, sp_trig_pitch=True, exp_trig_pitch=True, sp_trig_roll=True)
    assert out.armed_pitch and not out.armed_roll and out.state == State.DECLUTCHED
    rig.set(**ALL_HELD)
    out = rig.tick()
    assert out.state == State.ARMED and out.event == Reason.ARMED, "ARMED not entered at once"
    for name in TRIGGERS:
        rig = Rig(lock)
        rig.tick()
        rig.set(**ALL_HELD)
        assert rig.tick().state == State.ARMED
        rig.tick(3)
        out = rig.tick(**{name: False})
        assert out.state == State.DECLUTCHED and out.event == Reason.DISARMED, \
            f"release of {name} while ARMED gave {out.state.name}/{out.event.name}"


def scenario_il_03(lock: Interlock = INTERLOCK) -> None:
    """IL-03: triggers already held at power-up (or after a disconnect) arm only after release."""
    rig = Rig(lock, **ALL_HELD)
    out = rig.tick(20)
    assert not (out.armed_pitch or out.armed_roll), "armed by triggers held at power-up"
    rig.set(sp_trig_pitch=False)
    rig.tick()
    rig.set(sp_trig_pitch=True)
    out = rig.tick()
    assert out.armed_pitch and not out.armed_roll, "pitch must re-arm, roll must stay inhibited"
    rig.set(sp_trig_roll=False)
    rig.tick()
    rig.set(sp_trig_roll=True)
    assert rig.tick().state == State.ARMED
    # after an SP disconnect with every trigger still held
    rig = Rig(lock)
    rig.engage()
    rig.tick(sp_disconnect=True)
    out = rig.tick(20)
    assert not (out.armed_pitch or out.armed_roll) and out.state == State.DECLUTCHED, \
        "re-armed after a disconnect without releasing the triggers"


def scenario_il_04(lock: Interlock = INTERLOCK) -> None:
    """IL-04: no engagement without a live controller, fresh commands and clean E2E."""
    p = InterlockParams()
    cases = {
        "no heartbeat": dict(heartbeat_ok=False),
        "no command frames": dict(cmd_ok=False),
        "E2E failures": dict(cmd_ok=False, cmd_e2e_error=True),
    }
    for label, frames in cases.items():
        rig = Rig(lock)
        rig.set(**frames)
        rig.tick(p.heartbeat_timeout_ticks + 5)
        rig.set(**ALL_HELD)
        assert rig.tick().state == State.ARMED
        rig.tick(2)
        rig.set(hands_on=False)
        out = rig.tick(50)
        assert not out.active, f"engaged with {label}"
        assert out.state == State.ARMED, f"{label}: {out.state.name}"
    # E2E failures interleaved with valid frames, above the limit, also block engagement
    rig = Rig(lock)
    rig.tick()
    rig.set(**ALL_HELD)
    rig.tick(3)
    for _ in range(p.e2e_error_limit + 1):
        rig.tick(cmd_e2e_error=True)
    out = rig.tick(hands_on=False)
    assert not out.active, "engaged with E2E failures over the limit in the window"


def scenario_il_05(lock: Interlock = INTERLOCK) -> None:
    """IL-05: ACTIVE only at the evaluation pilot's hands-off initiation."""
    rig = Rig(lock)
    rig.tick()
    rig.set(**ALL_HELD)
    out = rig.tick(100)
    assert out.state == State.ARMED and not out.active, "engaged with the hand on the stick"
    out = rig.tick(20, hands_on=False, stick_pitch_deg=3.0)
    assert not out.active, "engaged with the stick outside the deadband"
    out = rig.tick(20, hands_on=False, stick_roll_deg=-3.0)
    assert not out.active, "engaged with the roll stick outside the deadband"
    out = rig.tick(hands_on=False, stick_pitch_deg=0.5, stick_roll_deg=-0.5)
    assert out.active and out.event == Reason.ENGAGED, "not engaged at hands-off inside the deadband"
    # hands already off when ARMED is reached: no initiation happened
    rig = Rig(lock, hands_on=False)
    rig.tick()
    rig.set(**ALL_HELD)
    out = rig.tick(100)
    assert not out.active, "engaged without the pilot's hands-off initiation"
    rig.tick(hands_on=True)
    assert rig.tick().active, "hand on then off must initiate"


def _active_rig(lock: Interlock) -> Rig:
    rig = Rig(lock)
    rig.engage()
    rig.tick(10)
    return rig


def scenario_il_06(lock: Interlock = INTERLOCK) -> None:
    """IL-06: release of a safety-pilot trigger disengages in the same tick (not latched)."""
    for name in ("sp_trig_pitch", "sp_trig_roll"):
        rig = _active_rig(lock)
        out = rig.tick(**{name: False})
        _assert_disengaged(out, Reason.SP_TRIGGER_RELEASED, latched=False)


def scenario_il_07(lock: Interlock = INTERLOCK) -> None:
    """IL-07: release of an experimenter trigger disengages in the same tick (not latched)."""
    for name in ("exp_trig_pitch", "exp_trig_roll"):
        rig = _active_rig(lock)
        out = rig.tick(**{name: False})
        _assert_disengaged(out, Reason.EXP_TRIGGER_RELEASED, latched=False)


def scenario_il_08(lock: Interlock = INTERLOCK) -> None:
    """IL-08: the safety-pilot disconnect disengages (ACTIVE) or disarms (ARMED) in the tick."""
    rig = _active_rig(lock)
    _assert_disengaged(rig.tick(sp_disconnect=True), Reason.SP_DISCONNECT, latched=False)
    rig = Rig(lock)
    rig.tick()
    rig.set(**ALL_HELD)
    assert rig.tick().state == State.ARMED
    out = rig.tick(sp_disconnect=True)
    assert out.state == State.DECLUTCHED and out.event == Reason.SP_DISCONNECT, out


def scenario_il_09(lock: Interlock = INTERLOCK) -> None:
    """IL-09: commands stale beyond cmd_timeout_ticks disengage on tick last_valid + timeout + 1."""
    for timeout in (3, 10):
        p = InterlockParams(cmd_timeout_ticks=timeout)
        rig = Rig(lock, p)
        rig.engage()
        rig.tick(5)
        last_valid = rig.now
        rig.set(cmd_ok=False)
        n = rig.until(lambda o: not o.active, limit=1000)
        assert n == timeout + 1, f"disengaged {n} ticks after the last command, expected {timeout + 1}"
        _assert_disengaged(rig.history[-1], Reason.COMMAND_STALE, latched=True)
        assert rig.now == last_valid + timeout + 1
    # a gap of exactly the timeout is tolerated
    rig = Rig(lock)
    rig.engage()
    assert rig.tick(3, cmd_ok=False).active and rig.tick().active, "a 3-tick gap disengaged"


def scenario_il_10(lock: Interlock = INTERLOCK) -> None:
    """IL-10: more than e2e_error_limit E2E failures inside the window disengage at once."""
    p = InterlockParams()
    rig = Rig(lock, p)
    rig.engage()
    for k in range(p.e2e_error_limit):
        assert rig.tick(cmd_e2e_error=True).active, f"disengaged at E2E failure {k + 1}"
    out = rig.tick(cmd_e2e_error=True)
    _assert_disengaged(out, Reason.COMMAND_E2E_FAILED, latched=True)
    # failures further apart than the window never accumulate
    rig = Rig(lock, p)
    rig.engage()
    for _ in range(10):
        rig.tick(cmd_e2e_error=True)
        assert rig.tick(p.e2e_window_ticks).active, "isolated E2E failures disengaged"


def scenario_il_11(lock: Interlock = INTERLOCK) -> None:
    """IL-11: the controller heartbeat missing beyond its timeout disengages."""
    p = InterlockParams()
    rig = Rig(lock, p)
    rig.engage()
    for _ in range(5):  # a 100 ms heartbeat keeps the mode
        assert rig.tick(99, heartbeat_ok=False).active
        assert rig.tick(heartbeat_ok=True).active
    rig.set(heartbeat_ok=False)
    n = rig.until(lambda o: not o.active, limit=2000)
    assert n == p.heartbeat_timeout_ticks + 1, f"heartbeat loss detected after {n} ticks"
    _assert_disengaged(rig.history[-1], Reason.CONTROLLER_HEARTBEAT_LOST, latched=True)


def scenario_il_12(lock: Interlock = INTERLOCK) -> None:
    """IL-12: a servo fault latches in the tick from any state; no reset while it persists."""
    rig = _active_rig(lock)
    _assert_disengaged(rig.tick(servo_fault=True), Reason.SERVO_FAULT, latched=True)
    out = rig.tick(5, servo_fault=True, reset_request=True)
    assert out.state == State.FAULT_LATCHED, "reset accepted while the servo fault persists"
    for prepare in ("declutched", "armed"):
        rig = Rig(lock)
        rig.tick()
        if prepare == "armed":
            rig.set(**ALL_HELD)
            assert rig.tick().state == State.ARMED
        out = rig.tick(servo_fault=True)
        assert out.state == State.FAULT_LATCHED and out.event == Reason.SERVO_FAULT, \
            f"servo fault while {prepare}: {out.state.name}"


def scenario_il_13(lock: Interlock = INTERLOCK) -> None:
    """IL-13: the safety pilot overpowering the servo for overpower_ticks disengages."""
    p = InterlockParams()
    rig = _active_rig(lock)
    for _ in range(20):  # intermittent overpower flags do not accumulate
        rig.tick(p.overpower_ticks - 1, overpowered=True)
        assert rig.tick().active
    rig.set(overpowered=True)
    n = rig.until(lambda o: not o.active, limit=100)
    assert n == p.overpower_ticks, f"overpower disengaged after {n} ticks"
    _assert_disengaged(rig.history[-1], Reason.OVERPOWERED, latched=True)


_CAUSE = {
    Reason.SERVO_FAULT: dict(servo_fault=True),
    Reason.SP_DISCONNECT: dict(sp_disconnect=True),
    Reason.OVERPOWERED: dict(overpowered=True),
    Reason.SP_PANEL_LOST: dict(sp_trig_pitch=False, sp_trig_roll=False, sp_stream_lost=True),
    Reason.SP_TRIGGER_RELEASED: dict(sp_trig_roll=False),
    Reason.EXP_STATION_LOST: dict(exp_trig_pitch=False, exp_trig_roll=False, exp_stream_lost=True),
    Reason.EXP_TRIGGER_RELEASED: dict(exp_trig_pitch=False),
    Reason.CONTROLLER_HEARTBEAT_LOST: dict(heartbeat_ok=False),
    Reason.COMMAND_E2E_FAILED: dict(cmd_e2e_error=True),
    Reason.COMMAND_STALE: dict(cmd_ok=False),
}


def scenario_il_14(lock: Interlock = INTERLOCK) -> None:
    """IL-14: simultaneous disengage conditions report the first in DISENGAGE_PRIORITY."""
    # make the slow conditions trip in one tick so every pair can coincide
    p = InterlockParams(cmd_timeout_ticks=1, e2e_error_limit=0, heartbeat_timeout_ticks=1,
                        overpower_ticks=1)
    slow = (Reason.CONTROLLER_HEARTBEAT_LOST, Reason.COMMAND_STALE)  # trip on their 2nd tick
    for i, first in enumerate(DISENGAGE_PRIORITY):
        for second in DISENGAGE_PRIORITY[i + 1:]:
            rig = Rig(lock, p)
            rig.engage()
            lead = {k: v for c in (first, second) if c in slow for k, v in _CAUSE[c].items()}
            if lead:
                assert rig.tick(**lead).active, "timeouts of one tick tripped early"
            rig.set(**{**_CAUSE[second], **_CAUSE[first]})
            out = rig.tick()
            assert out.event == first, \
                f"{first.name} with {second.name} reported {out.event.name}"


def scenario_il_15(lock: Interlock = INTERLOCK) -> None:
    """IL-15: a latched fault holds until the experimenter's reset; then re-arm needs a re-press."""
    rig = _active_rig(lock)
    rig.set(cmd_ok=False)
    rig.until(lambda o: o.state == State.FAULT_LATCHED, limit=100)
    rig.set(cmd_ok=True)
    out = rig.tick(1000)
    assert out.state == State.FAULT_LATCHED and out.fault_latched, "latched fault cleared itself"
    assert out.fault_reason == Reason.COMMAND_STALE
    assert not (out.armed_pitch or out.armed_roll) and not out.active
    out = rig.tick(reset_request=True)
    assert out.state == State.DECLUTCHED and out.event == Reason.FAULT_RESET, out
    assert not out.fault_latched and out.fault_reason == Reason.NONE
    out = rig.tick(20)
    assert out.state == State.DECLUTCHED, "re-armed after reset without releasing the triggers"
    rig.engage()
    # a reset request without a latched fault does nothing
    out = rig.tick(reset_request=True)
    assert out.active and out.event == Reason.NONE


def scenario_il_18(lock: Interlock = INTERLOCK) -> None:
    """IL-18: every transition reports one event, counts it, and keeps it as last_reason."""
    rig = Rig(lock)
    rig.engage()
    rig.tick(5)
    rig.set(sp_trig_pitch=False)
    rig.tick(6)
    states = [o.state for o in rig.history]
    changes = sum(a != b for a, b in zip(states, states[1:]))
    assert rig.events() == [Reason.ARMED, Reason.ENGAGED, Reason.SP_TRIGGER_RELEASED], rig.events()
    assert changes == 3 and rig.history[-1].event_count == 3
    assert rig.history[-1].last_reason == Reason.SP_TRIGGER_RELEASED
    assert rig.history[-1].event == Reason.NONE


SCENARIOS = {
    "IL-01": scenario_il_01, "IL-02": scenario_il_02, "IL-03": scenario_il_03,
    "IL-04": scenario_il_04, "IL-05": scenario_il_05, "IL-06": scenario_il_06,
    "IL-07": scenario_il_07, "IL-08": scenario_il_08, "IL-09": scenario_il_09,
    "IL-10": scenario_il_10, "IL-11": scenario_il_11, "IL-12": scenario_il_12,
    "IL-13": scenario_il_13, "IL-14": scenario_il_14, "IL-15": scenario_il_15,
    "IL-18": scenario_il_18,
}
