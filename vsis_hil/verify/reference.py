"""An executable reading of the interlock requirement table, for back-to-back testing.

:func:`step` predicts, tick by tick, what the requirement table (``docs/servo.md``, IL-01..IL-18)
says the interlock must report: state, event, armed flags, latch, event count, last reason. It is
written from the table, not from :mod:`servo_emulator.interlock`: a plain record of what has been
seen (ticks since the last valid command and heartbeat, the E2E failures of the last window, the
length of the present overpower run, which axes still owe a release) and one rule per requirement,
in the table's words. The property test (``tests/verify/test_verify_stateful.py``) drives both
with random sequences and demands identical outputs; any difference is a requirement the
implementation (or this reading) gets wrong.
"""

from __future__ import annotations

from typing import NamedTuple

from servo_emulator.interlock import InterlockInputs, Reason, State
from servo_emulator.params import InterlockParams

__all__ = ["RefState", "RefOutputs", "step", "LATCHING_REASONS", "PRIORITY"]

#: IL-09..IL-13: these disengage reasons latch FAULT_LATCHED
LATCHING_REASONS = frozenset({Reason.COMMAND_STALE, Reason.COMMAND_E2E_FAILED, Reason.CONTROLLER_HEARTBEAT_LOST,
                              Reason.SERVO_FAULT, Reason.OVERPOWERED})
#: IL-14, in the table's order
PRIORITY = (Reason.SERVO_FAULT, Reason.SP_DISCONNECT, Reason.OVERPOWERED, Reason.SP_PANEL_LOST,
            Reason.SP_TRIGGER_RELEASED, Reason.EXP_STATION_LOST, Reason.EXP_TRIGGER_RELEASED,
            Reason.CONTROLLER_HEARTBEAT_LOST, Reason.COMMAND_E2E_FAILED, Reason.COMMAND_STALE)


class RefState(NamedTuple):
    state: State = State.DECLUTCHED
    owes_release: tuple[bool, bool] = (True, True)
    """IL-03 per axis (pitch, roll): held at power-up, after a disconnect or a fault reset"""
    since_cmd: int | None = None
    """ticks since the last valid command frame (None: never one)"""
    since_hb: int | None = None
    e2e_recent: tuple[bool, ...] = ()
    """E2E failure flags of the last ``e2e_window_ticks`` ticks, newest last"""
    overpower_run: int = 0
    hands_on_seen: bool = False
    """IL-05: the pilot's hand on the stick at some tick since ARMED was entered"""
    last_reason: Reason = Reason.NONE
    events: int = 0


class RefOutputs(NamedTuple):
    state: State
    active: bool
    armed_pitch: bool
    armed_roll: bool
    event: Reason
    fault_latched: bool
    last_reason: Reason
    event_count: int


def _fresh(age: int | None, limit: int) -> bool:
    return age is not None and age <= limit


def step(p: InterlockParams, s: RefState, i: InterlockInputs) -> tuple[RefOutputs, RefState]:
    """One tick of the requirement table."""
    since_cmd = 0 if i.cmd_ok else (None if s.since_cmd is None else s.since_cmd + 1)
    since_hb = 0 if i.heartbeat_ok else (None if s.since_hb is None else s.since_hb + 1)
    recent = (s.e2e_recent + (bool(i.cmd_e2e_error),))[-p.e2e_window_ticks:]
    run = s.overpower_run + 1 if i.overpowered else 0
    held = (i.sp_trig_pitch and i.exp_trig_pitch, i.sp_trig_roll and i.exp_trig_roll)
    # IL-03: an axis stops owing its release as soon as its pair is not fully held
    owes = tuple(o and h for o, h in zip(s.owes_release, held))

    hb_ok = _fresh(since_hb, p.heartbeat_timeout_ticks)                    # IL-11
    cmd_ok = _fresh(since_cmd, p.cmd_timeout_ticks)                        # IL-09
    e2e_ok = sum(recent) <= p.e2e_error_limit                              # IL-10
    hands_off = (not i.hands_on and abs(i.stick_pitch_deg) <= p.stick_deadband_deg
                 and abs(i.stick_roll_deg) <= p.stick_deadband_deg)         # IL-05
    # IL-01: armed = both triggers of the axis, no disconnect, nothing owed, no latched fault
    armed = tuple(h and not o and not i.sp_disconnect for h, o in zip(held, owes))

    state, event, seen = s.state, Reason.NONE, s.hands_on_seen
    if s.state == State.FAULT_LATCHED:
        # IL-15 / IL-12: only a reset without a servo fault leaves it
        if i.reset_request and not i.servo_fault:
            state, event = State.DECLUTCHED, Reason.FAULT_RESET
    elif i.servo_fault:
        state, event = State.FAULT_LATCHED, Reason.SERVO_FAULT              # IL-12, any state
    elif s.state == State.DECLUTCHED:
        if armed[0] and armed[1]:
            state, event, seen = State.ARMED, Reason.ARMED, bool(i.hands_on)  # IL-02
    elif s.state == State.ARMED:
        if i.sp_disconnect:
            state, event = State.DECLUTCHED, Reason.SP_DISCONNECT          # IL-08
        elif not (armed[0] and armed[1]):
            state, event = State.DECLUTCHED, Reason.DISARMED               # IL-02
        else:
            seen = seen or bool(i.hands_on)
            initiated = hands_off and (seen or not p.require_hands_on_first)
            if initiated and hb_ok and cmd_ok and e2e_ok:                  # IL-04, IL-05
                state, event = State.ACTIVE, Reason.ENGAGED
    else:  # ACTIVE: IL-06..IL-13, the first of IL-14's order
        causes = {
            Reason.SP_DISCONNECT: i.sp_disconnect,
            Reason.OVERPOWERED: run >= p.overpower_ticks,
            # IL-06 / IL-07: a release, or the station's stream lost, which reads as one
            Reason.SP_TRIGGER_RELEASED: not (i.sp_trig_pitch and i.sp_trig_roll) and not i.sp_stream_lost,
            Reason.SP_PANEL_LOST: not (i.sp_trig_pitch and i.sp_trig_roll) and i.sp_stream_lost,
            Reason.EXP_TRIGGER_RELEASED: not (i.exp_trig_pitch and i.exp_trig_roll) and not i.exp_stream_lost,
            Reason.EXP_STATION_LOST: not (i.exp_trig_pitch and i.exp_trig_roll) and i.exp_stream_lost,
            Reason.CONTROLLER_HEARTBEAT_LOST: not hb_ok,
            Reason.COMMAND_E2E_FAILED: not e2e_ok,
            Reason.COMMAND_STALE: not cmd_ok,
        }
        first = next((r for r in PRIORITY if causes.get(r)), None)
        if first is not None:
            event = first
            state = State.FAULT_LATCHED if first in LATCHING_REASONS else State.DECLUTCHED

    # IL-03: a disconnect, a new latch and a reset each make both axes owe a release
    if event in (Reason.SP_DISCONNECT, Reason.FAULT_RESET) or (state == State.FAULT_LATCHED
                                                                and s.state != State.FAULT_LATCHED):
        owes = (True, True)
    latched = state == State.FAULT_LATCHED
    armed_out = tuple(h and not o and not i.sp_disconnect and not latched for h, o in zip(held, owes))
    events = s.events + (event != Reason.NONE)                            # IL-18
    last = event if event != Reason.NONE else s.last_reason
    out = RefOutputs(state=state, active=state == State.ACTIVE, armed_pitch=armed_out[0], armed_roll=armed_out[1],
                     event=event, fault_latched=latched, last_reason=last, event_count=events)
    return out, RefState(state, owes, since_cmd, since_hb, recent, run, seen, last, events)
