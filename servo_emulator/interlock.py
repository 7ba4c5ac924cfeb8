"""The engage interlock of the experimental fly-by-wire mode: a pure state machine at 1 kHz.

DESIGN 2.2 ("dual-trigger engage"): each axis is armed by a trigger of **both** the safety pilot
and the experimenter; the experimental mode needs both pitch and roll armed, and the evaluation
pilot then initiates it by going **hands-off-stick**. The safety pilot keeps the mechanical
controls and takes over by the disconnect or by overpowering the torque limiter. The
requirement table IL-xx of ``docs/servo.md`` is what this module implements; the tests cite the
ids.

::

                   both axes armed                 hands-off initiation, controller alive,
     DECLUTCHED ───────────────────▶ ARMED ────────────────────────────────▶ ACTIVE
        ▲  ▲      ◀───────────────── │   commands fresh and E2E-clean   │  │
        │  │   DISARMED/SP_DISCONNECT│                                  │  │ trigger released,
        │  └─────────────────────────┼──────────────────────────────────┘  │ SP_DISCONNECT
        │ FAULT_RESET                │ SERVO_FAULT (any state)             │
        │                            ▼                                     ▼ stale / E2E /
     FAULT_LATCHED ◀───────────────────────────────────────────────────────  heartbeat /
                                                                             servo fault /
                                                                             overpowered

One call of :meth:`Interlock.step` is one tick; the outputs of a tick already reflect that tick's
inputs (zero-tick latency inside the logic). The enums are the DBC value tables of
``InterlockStatus`` (``can_dbc/vsis_fbw.dbc``): keep them in step.

Mutation testing (issue 9) needs variants that break one rule. Every decision that a rule rests on
goes through one overridable method of :class:`Interlock` (``triggers``, ``disconnect``,
``servo_fault``, ``hands_off``, ``initiated``, ``command_fresh``, ``e2e_failed``,
``heartbeat_fresh``, ``overpower``, ``latches``); :mod:`servo_emulator.mutants` builds the broken subclasses. The default path never
consults a mutation flag.
"""

from __future__ import annotations

import enum
from typing import NamedTuple

from servo_emulator.params import InterlockParams

__all__ = ["State", "Reason", "InterlockInputs", "InterlockState", "InterlockOutputs",
           "Interlock", "LATCHING", "DISENGAGE_PRIORITY", "initial_state", "step", "INTERLOCK"]


class State(enum.IntEnum):
    """Interlock state (DBC ``InterlockStatus.State``)."""

    DECLUTCHED = 0
    ARMED = 1
    ACTIVE = 2
    FAULT_LATCHED = 3


class Reason(enum.IntEnum):
    """Reason of a transition (DBC ``InterlockStatus.Reason``)."""

    NONE = 0
    ENGAGED = 1
    SP_TRIGGER_RELEASED = 2
    EXP_TRIGGER_RELEASED = 3
    SP_DISCONNECT = 4
    COMMAND_STALE = 5
    COMMAND_E2E_FAILED = 6
    CONTROLLER_HEARTBEAT_LOST = 7
    SERVO_FAULT = 8
    OVERPOWERED = 9
    FAULT_RESET = 10
    ARMED = 11
    DISARMED = 12


#: disengage reasons that latch FAULT_LATCHED until an experimenter reset (IL-12)
LATCHING = frozenset({Reason.COMMAND_STALE, Reason.COMMAND_E2E_FAILED,
                      Reason.CONTROLLER_HEARTBEAT_LOST, Reason.SERVO_FAULT, Reason.OVERPOWERED})

#: when several disengage conditions hold in one tick, the first of these is reported (IL-14)
DISENGAGE_PRIORITY = (Reason.SERVO_FAULT, Reason.SP_DISCONNECT, Reason.OVERPOWERED,
                      Reason.SP_TRIGGER_RELEASED, Reason.EXP_TRIGGER_RELEASED,
                      Reason.CONTROLLER_HEARTBEAT_LOST, Reason.COMMAND_E2E_FAILED,
                      Reason.COMMAND_STALE)

#: ages saturate here so a long idle bench does not grow integers without bound
_AGE_CAP = 1 << 30


class InterlockInputs(NamedTuple):
    """What the node derived from the frames of one tick (last received values held)."""

    sp_trig_pitch: bool = False
    """safety-pilot pitch trigger held"""
    sp_trig_roll: bool = False
    """safety-pilot roll trigger held"""
    exp_trig_pitch: bool = False
    """experimenter pitch trigger held"""
    exp_trig_roll: bool = False
    """experimenter roll trigger held"""
    sp_disconnect: bool = False
    """safety-pilot disconnect pressed"""
    hands_on: bool = True
    """evaluation pilot's hand on the sidestick (DBC ``Stick.HandsOn``)"""
    stick_pitch_deg: float = 0.0
    """sidestick pitch deflection, deg"""
    stick_roll_deg: float = 0.0
    """sidestick roll deflection, deg"""
    cmd_ok: bool = False
    """a command frame passing its E2E check arrived this tick"""
    cmd_e2e_error: bool = False
    """a command frame failing its E2E check (CRC, counter) arrived this tick"""
    heartbeat_ok: bool = False
    """a valid controller heartbeat (node RUNNING) arrived this tick"""
    servo_fault: bool = False
    """any fitted servo reports a fault"""
    overpowered: bool = False
    """any fitted servo reports the safety pilot overpowering it"""
    reset_request: bool = False
    """experimenter station requests a latched-fault reset"""


class InterlockState(NamedTuple):
    state: State
    cmd_age_ticks: int
    """ticks since the last valid command frame"""
    heartbeat_age_ticks: int
    """ticks since the last valid controller heartbeat"""
    e2e_mask: int
    """bit i set: an E2E failure i ticks ago (window ``e2e_window_ticks``)"""
    overpower_ticks: int
    """consecutive ticks with an overpowered servo"""
    inhibit_pitch: bool
    """the pitch axis must see its triggers released before it can arm again"""
    inhibit_roll: bool
    hands_on_seen: bool
    """the evaluation pilot was hands-on since ARMED was entered"""
    fault_reason: Reason
    last_reason: Reason
    event_count: int


class InterlockOutputs(NamedTuple):
    state: State
    active: bool
    """experimental mode active: the servos are clutched in"""
    armed_pitch: bool
    armed_roll: bool
    event: Reason
    """reason of a transition this tick, NONE without one"""
    fault_latched: bool
    fault_reason: Reason
    """the latched fault, NONE when not latched"""
    last_reason: Reason
    """reason of the latest transition"""
    event_count: int
    """transitions so far"""
    cmd_age_ticks: int
    heartbeat_age_ticks: int
    e2e_errors: int
    """E2E failures inside the window"""
    hands_off: bool


def initial_state() -> InterlockState:
    """Power-up: declutched, nothing received yet, both axes inhibited until their triggers are
    seen released (IL-03)."""
    return InterlockState(state=State.DECLUTCHED, cmd_age_ticks=_AGE_CAP,
                          heartbeat_age_ticks=_AGE_CAP, e2e_mask=0, overpower_ticks=0,
                          inhibit_pitch=True, inhibit_roll=True, hands_on_seen=False,
                          fault_reason=Reason.NONE, last_reason=Reason.NONE, event_count=0)


class Interlock:
    """The interlock logic; stateless, so one instance serves any number of interlocks.

    Subclasses override the condition methods to build mutants (:mod:`servo_emulator.mutants`);
    :meth:`step` is the only place the conditions are combined.
    """

    name = "default"

    # --- conditions (the mutation hooks) -------------------------------------------------
    def triggers(self, inputs: InterlockInputs) -> tuple[bool, bool, bool, bool]:
        """(sp pitch, sp roll, exp pitch, exp roll) triggers held."""
        return (bool(inputs.sp_trig_pitch), bool(inputs.sp_trig_roll),
                bool(inputs.exp_trig_pitch), bool(inputs.exp_trig_roll))

    def disconnect(self, inputs: InterlockInputs) -> bool:
        return bool(inputs.sp_disconnect)

    def servo_fault(self, inputs: InterlockInputs) -> bool:
        return bool(inputs.servo_fault)

    def hands_off(self, inputs: InterlockInputs, params: InterlockParams) -> bool:
        """Hands off the sidestick and the stick inside the deadband on both axes."""
        db = params.stick_deadband_deg
        return (not inputs.hands_on and abs(inputs.stick_pitch_deg) <= db
                and abs(inputs.stick_roll_deg) <= db)

    def initiated(self, inputs: InterlockInputs, params: InterlockParams,
                  hands_on_seen: bool) -> bool:
        """The evaluation pilot's hands-off-stick initiation (IL-05)."""
        return self.hands_off(inputs, params) and (hands_on_seen
                                                   or not params.require_hands_on_first)

    def command_fresh(self, cmd_age_ticks: int, params: InterlockParams) -> bool:
        return cmd_age_ticks <= params.cmd_timeout_ticks

    def e2e_failed(self, e2e_errors: int, params: InterlockParams) -> bool:
        return e2e_errors > params.e2e_error_limit

    def heartbeat_fresh(self, heartbeat_age_ticks: int, params: InterlockParams) -> bool:
        return heartbeat_age_ticks <= params.heartbeat_timeout_ticks

    def overpower(self, overpower_ticks: int, params: InterlockParams) -> bool:
        return overpower_ticks >= params.overpower_ticks

    def latches(self, reason: Reason) -> bool:
        return reason in LATCHING

    # --- the state machine ----------------------------------------------------------------
    def step(self, params: InterlockParams, state: InterlockState, inputs: InterlockInputs
             ) -> tuple[InterlockOutputs, InterlockState]:
        """One 1 kHz tick.

        Parameters
        ----------
        params : InterlockParams
        state : InterlockState
        inputs : InterlockInputs

        Returns
        -------
        (InterlockOutputs, InterlockState)
        """
        s = state
        cmd_age = 0 if inputs.cmd_ok else min(s.cmd_age_ticks + 1, _AGE_CAP)
        hb_age = 0 if inputs.heartbeat_ok else min(s.heartbeat_age_ticks + 1, _AGE_CAP)
        mask = ((s.e2e_mask << 1) | (1 if inputs.cmd_e2e_error else 0)) \
            & ((1 << params.e2e_window_ticks) - 1)
        e2e_errors = mask.bit_count()
        op_ticks = s.overpower_ticks + 1 if inputs.overpowered else 0

        sp_p, sp_r, ex_p, ex_r = self.triggers(inputs)
        disc = self.disconnect(inputs)
        held_p, held_r = sp_p and ex_p, sp_r and ex_r
        # an inhibited axis must see its triggers released before it can arm (IL-03, IL-11)
        inh_p = s.inhibit_pitch and held_p
        inh_r = s.inhibit_roll and held_r
        hands_off = self.hands_off(inputs, params)
        hands_on_seen = s.hands_on_seen

        cur = s.state
        new = cur
        event = Reason.NONE
        fault_reason = s.fault_reason

        if cur == State.FAULT_LATCHED:
            if inputs.reset_request and not self.servo_fault(inputs):
                new, event, fault_reason = State.DECLUTCHED, Reason.FAULT_RESET, Reason.NONE
                inh_p = inh_r = True
        elif self.servo_fault(inputs):
            new, event = State.FAULT_LATCHED, Reason.SERVO_FAULT
        else:
            armed_p = held_p and not inh_p and not disc
            armed_r = held_r and not inh_r and not disc
            if cur == State.DECLUTCHED:
                if armed_p and armed_r:
                    new, event = State.ARMED, Reason.ARMED
                    hands_on_seen = bool(inputs.hands_on)
            elif cur == State.ARMED:
                if disc:
                    new, event = State.DECLUTCHED, Reason.SP_DISCONNECT
                elif not (armed_p and armed_r):
                    new, event = State.DECLUTCHED, Reason.DISARMED
                else:
                    hands_on_seen = hands_on_seen or bool(inputs.hands_on)
                    if (self.initiated(inputs, params, hands_on_seen)
                            and self.heartbeat_fresh(hb_age, params)
                            and self.command_fresh(cmd_age, params)
                            and not self.e2e_failed(e2e_errors, params)):
                        new, event = State.ACTIVE, Reason.ENGAGED
            else:  # ACTIVE: the first disengage reason in DISENGAGE_PRIORITY
                if disc:
                    event = Reason.SP_DISCONNECT
                elif self.overpower(op_ticks, params):
                    event = Reason.OVERPOWERED
                elif not (sp_p and sp_r):
                    event = Reason.SP_TRIGGER_RELEASED
                elif not (ex_p and ex_r):
                    event = Reason.EXP_TRIGGER_RELEASED
                elif not self.heartbeat_fresh(hb_age, params):
                    event = Reason.CONTROLLER_HEARTBEAT_LOST
                elif self.e2e_failed(e2e_errors, params):
                    event = Reason.COMMAND_E2E_FAILED
                elif not self.command_fresh(cmd_age, params):
                    event = Reason.COMMAND_STALE
                if event != Reason.NONE:
                    new = State.FAULT_LATCHED if self.latches(event) else State.DECLUTCHED
            if event == Reason.SP_DISCONNECT:
                inh_p = inh_r = True
        if new == State.FAULT_LATCHED and cur != State.FAULT_LATCHED:
            fault_reason = event
            inh_p = inh_r = True

        last_reason = event if event != Reason.NONE else s.last_reason
        count = s.event_count + (event != Reason.NONE)
        latched = new == State.FAULT_LATCHED
        armed_p = held_p and not inh_p and not disc and not latched
        armed_r = held_r and not inh_r and not disc and not latched
        out = InterlockOutputs(
            state=new, active=new == State.ACTIVE, armed_pitch=armed_p, armed_roll=armed_r,
            event=event, fault_latched=latched, fault_reason=fault_reason if latched else Reason.NONE,
            last_reason=last_reason, event_count=count, cmd_age_ticks=cmd_age,
            heartbeat_age_ticks=hb_age, e2e_errors=e2e_errors, hands_off=hands_off)
        nxt = InterlockState(
            state=new, cmd_age_ticks=cmd_age, heartbeat_age_ticks=hb_age, e2e_mask=mask,
            overpower_ticks=op_ticks, inhibit_pitch=inh_p, inhibit_roll=inh_r,
            hands_on_seen=hands_on_seen, fault_reason=fault_reason if latched else Reason.NONE,
            last_reason=last_reason, event_count=count)
        return out, nxt


#: the interlock every node uses
INTERLOCK = Interlock()


def step(params: InterlockParams, state: InterlockState, inputs: InterlockInputs
         ) -> tuple[InterlockOutputs, InterlockState]:
    """One tick of the default interlock (:meth:`Interlock.step`)."""
    return INTERLOCK.step(params, state, inputs)
