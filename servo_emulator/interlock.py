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

import numpy as np
from numba import njit

from servo_emulator.params import InterlockParams

__all__ = ["State", "Reason", "InterlockInputs", "InterlockState", "InterlockOutputs",
           "Interlock", "LATCHING", "DISENGAGE_PRIORITY", "initial_state", "step", "INTERLOCK",
           "CompiledInterlock"]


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
    SP_PANEL_LOST = 13
    """the safety-pilot panel's frames stopped (E2E timeout), went invalid or failed their check: its
    triggers count as released, and the disengage says why"""
    EXP_STATION_LOST = 14
    """the same for the experimenter station's frames"""


#: disengage reasons that latch FAULT_LATCHED until an experimenter reset (IL-12)
LATCHING = frozenset({Reason.COMMAND_STALE, Reason.COMMAND_E2E_FAILED,
                      Reason.CONTROLLER_HEARTBEAT_LOST, Reason.SERVO_FAULT, Reason.OVERPOWERED})

#: when several disengage conditions hold in one tick, the first of these is reported (IL-14)
DISENGAGE_PRIORITY = (Reason.SERVO_FAULT, Reason.SP_DISCONNECT, Reason.OVERPOWERED,
                      Reason.SP_PANEL_LOST, Reason.SP_TRIGGER_RELEASED, Reason.EXP_STATION_LOST,
                      Reason.EXP_TRIGGER_RELEASED,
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
    sp_stream_lost: bool = False
    """the safety-pilot panel's stream is not valid (timed out, invalid, an E2E failure this tick):
    its triggers are given as released, and a disengage reports SP_PANEL_LOST"""
    exp_stream_lost: bool = False
    """the same for the experimenter station (EXP_STATION_LOST)"""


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
                    event = Reason.SP_PANEL_LOST if inputs.sp_stream_lost else Reason.SP_TRIGGER_RELEASED
                elif not (ex_p and ex_r):
                    event = Reason.EXP_STATION_LOST if inputs.exp_stream_lost else Reason.EXP_TRIGGER_RELEASED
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


# --- the compiled state machine -------------------------------------------------------------------
# :meth:`Interlock.step` in one numba kernel on integer rows, for the servo node's 1 kHz tick (the
# NamedTuples and method calls of the Python step cost ~20 us a tick, the kernel well under 1 us).
# It serves the default :class:`Interlock` only: a mutant overrides methods the kernel does not
# call, so the node keeps the Python step for those. The equivalence is tested tick for tick on
# random input streams (``tests/servo/test_servo_interlock_kernel.py``).

# the state row
K_STATE, K_CMD_AGE, K_HB_AGE, K_MASK_LO, K_MASK_HI, K_OP_TICKS, K_INH_P, K_INH_R, K_HANDS_SEEN, \
    K_FAULT_REASON, K_LAST_REASON, K_COUNT = range(12)
K_STATE_SIZE = 12
# the input flags (bits of one integer)
F_SP_PITCH, F_SP_ROLL, F_EXP_PITCH, F_EXP_ROLL, F_DISCONNECT, F_HANDS_ON, F_CMD_OK, F_CMD_E2E_ERROR, \
    F_HEARTBEAT_OK, F_SERVO_FAULT, F_OVERPOWERED, F_RESET, F_SP_LOST, F_EXP_LOST = (1 << i for i in range(14))
# the integer parameters
P_CMD_TIMEOUT, P_E2E_LIMIT, P_E2E_WINDOW, P_HB_TIMEOUT, P_OVERPOWER, P_HANDS_ON_FIRST = range(6)
# the output row
Q_STATE, Q_ACTIVE, Q_ARMED_P, Q_ARMED_R, Q_EVENT, Q_LATCHED, Q_FAULT_REASON, Q_LAST_REASON, Q_COUNT, \
    Q_CMD_AGE, Q_HB_AGE, Q_E2E_ERRORS, Q_HANDS_OFF = range(13)
Q_SIZE = 13

_DECLUTCHED, _ARMED, _ACTIVE, _LATCHED = 0, 1, 2, 3
_R_NONE, _R_ENGAGED, _R_SP_REL, _R_EXP_REL, _R_DISC, _R_STALE, _R_E2E, _R_HB, _R_FAULT, _R_OVERPOWER, \
    _R_RESET, _R_ARMED, _R_DISARMED, _R_SP_LOST, _R_EXP_LOST = range(15)
_AGE_CAP_K = _AGE_CAP
_LOW32 = 0xFFFFFFFF


@njit(cache=True)
def _popcount32(v):
    n = 0
    while v:
        v &= v - 1
        n += 1
    return n


@njit(cache=True)
def interlock_tick(p, deadband_deg, s, flags, stick_pitch_deg, stick_roll_deg, out):
    """One tick of :meth:`Interlock.step`: ``p`` the integer parameters (``P_*``), ``s`` the state
    row (``K_*``, updated in place), ``flags`` the boolean inputs (``F_*`` bits), ``out`` the
    outputs (``Q_*``). The E2E window's mask is kept as two 32-bit halves so that a 64-tick window
    stays inside int64 whether the kernel is compiled or not."""
    cmd_age = 0 if flags & F_CMD_OK else min(s[K_CMD_AGE] + 1, _AGE_CAP_K)
    hb_age = 0 if flags & F_HEARTBEAT_OK else min(s[K_HB_AGE] + 1, _AGE_CAP_K)
    e = 1 if flags & F_CMD_E2E_ERROR else 0
    lo = s[K_MASK_LO]
    hi = ((s[K_MASK_HI] << 1) | (lo >> 31)) & _LOW32
    lo = ((lo << 1) | e) & _LOW32
    w = p[P_E2E_WINDOW]
    if w <= 32:
        lo &= (1 << w) - 1
        hi = 0
    else:
        hi &= (1 << (w - 32)) - 1
    e2e_errors = _popcount32(lo) + _popcount32(hi)
    op_ticks = s[K_OP_TICKS] + 1 if flags & F_OVERPOWERED else 0

    sp_p = (flags & F_SP_PITCH) != 0
    sp_r = (flags & F_SP_ROLL) != 0
    ex_p = (flags & F_EXP_PITCH) != 0
    ex_r = (flags & F_EXP_ROLL) != 0
    disc = (flags & F_DISCONNECT) != 0
    hands_on = (flags & F_HANDS_ON) != 0
    fault = (flags & F_SERVO_FAULT) != 0
    held_p = sp_p and ex_p
    held_r = sp_r and ex_r
    inh_p = s[K_INH_P] != 0 and held_p
    inh_r = s[K_INH_R] != 0 and held_r
    hands_off = (not hands_on) and abs(stick_pitch_deg) <= deadband_deg and abs(stick_roll_deg) <= deadband_deg
    hands_on_seen = s[K_HANDS_SEEN] != 0

    cur = s[K_STATE]
    new = cur
    event = _R_NONE
    fault_reason = s[K_FAULT_REASON]
    hb_fresh = hb_age <= p[P_HB_TIMEOUT]
    cmd_fresh = cmd_age <= p[P_CMD_TIMEOUT]
    e2e_failed = e2e_errors > p[P_E2E_LIMIT]

    if cur == _LATCHED:
        if (flags & F_RESET) and not fault:
            new = _DECLUTCHED
            event = _R_RESET
            fault_reason = _R_NONE
            inh_p = True
            inh_r = True
    elif fault:
        new = _LATCHED
        event = _R_FAULT
    else:
        armed_p = held_p and not inh_p and not disc
        armed_r = held_r and not inh_r and not disc
        if cur == _DECLUTCHED:
            if armed_p and armed_r:
                new = _ARMED
                event = _R_ARMED
                hands_on_seen = hands_on
        elif cur == _ARMED:
            if disc:
                new = _DECLUTCHED
                event = _R_DISC
            elif not (armed_p and armed_r):
                new = _DECLUTCHED
                event = _R_DISARMED
            else:
                hands_on_seen = hands_on_seen or hands_on
                initiated = hands_off and (hands_on_seen or p[P_HANDS_ON_FIRST] == 0)
                if initiated and hb_fresh and cmd_fresh and not e2e_failed:
                    new = _ACTIVE
                    event = _R_ENGAGED
        else:
            if disc:
                event = _R_DISC
            elif op_ticks >= p[P_OVERPOWER]:
                event = _R_OVERPOWER
            elif not (sp_p and sp_r):
                event = _R_SP_LOST if flags & F_SP_LOST else _R_SP_REL
            elif not (ex_p and ex_r):
                event = _R_EXP_LOST if flags & F_EXP_LOST else _R_EXP_REL
            elif not hb_fresh:
                event = _R_HB
            elif e2e_failed:
                event = _R_E2E
            elif not cmd_fresh:
                event = _R_STALE
            if event != _R_NONE:
                latching = (event == _R_STALE or event == _R_E2E or event == _R_HB
                            or event == _R_FAULT or event == _R_OVERPOWER)
                new = _LATCHED if latching else _DECLUTCHED
        if event == _R_DISC:
            inh_p = True
            inh_r = True
    if new == _LATCHED and cur != _LATCHED:
        fault_reason = event
        inh_p = True
        inh_r = True

    last_reason = event if event != _R_NONE else s[K_LAST_REASON]
    count = s[K_COUNT] + (1 if event != _R_NONE else 0)
    latched = new == _LATCHED
    armed_p = held_p and not inh_p and not disc and not latched
    armed_r = held_r and not inh_r and not disc and not latched
    fr = fault_reason if latched else _R_NONE
    out[Q_STATE] = new
    out[Q_ACTIVE] = 1 if new == _ACTIVE else 0
    out[Q_ARMED_P] = 1 if armed_p else 0
    out[Q_ARMED_R] = 1 if armed_r else 0
    out[Q_EVENT] = event
    out[Q_LATCHED] = 1 if latched else 0
    out[Q_FAULT_REASON] = fr
    out[Q_LAST_REASON] = last_reason
    out[Q_COUNT] = count
    out[Q_CMD_AGE] = cmd_age
    out[Q_HB_AGE] = hb_age
    out[Q_E2E_ERRORS] = e2e_errors
    out[Q_HANDS_OFF] = 1 if hands_off else 0
    s[K_STATE] = new
    s[K_CMD_AGE] = cmd_age
    s[K_HB_AGE] = hb_age
    s[K_MASK_LO] = lo
    s[K_MASK_HI] = hi
    s[K_OP_TICKS] = op_ticks
    s[K_INH_P] = 1 if inh_p else 0
    s[K_INH_R] = 1 if inh_r else 0
    s[K_HANDS_SEEN] = 1 if hands_on_seen else 0
    s[K_FAULT_REASON] = fr
    s[K_LAST_REASON] = last_reason
    s[K_COUNT] = count


def input_flags(inputs: InterlockInputs) -> int:
    """The boolean inputs of ``inputs`` as the kernel's ``F_*`` bits."""
    return ((F_SP_PITCH if inputs.sp_trig_pitch else 0) | (F_SP_ROLL if inputs.sp_trig_roll else 0)
            | (F_EXP_PITCH if inputs.exp_trig_pitch else 0) | (F_EXP_ROLL if inputs.exp_trig_roll else 0)
            | (F_DISCONNECT if inputs.sp_disconnect else 0) | (F_HANDS_ON if inputs.hands_on else 0)
            | (F_CMD_OK if inputs.cmd_ok else 0) | (F_CMD_E2E_ERROR if inputs.cmd_e2e_error else 0)
            | (F_HEARTBEAT_OK if inputs.heartbeat_ok else 0) | (F_SERVO_FAULT if inputs.servo_fault else 0)
            | (F_OVERPOWERED if inputs.overpowered else 0) | (F_RESET if inputs.reset_request else 0)
            | (F_SP_LOST if inputs.sp_stream_lost else 0) | (F_EXP_LOST if inputs.exp_stream_lost else 0))


def inputs_from_flags(flags: int, stick_pitch_deg: float = 0.0, stick_roll_deg: float = 0.0) -> InterlockInputs:
    """The kernel's ``F_*`` bits (and the stick's deflections) as :class:`InterlockInputs`."""
    return InterlockInputs(
        sp_trig_pitch=bool(flags & F_SP_PITCH), sp_trig_roll=bool(flags & F_SP_ROLL),
        exp_trig_pitch=bool(flags & F_EXP_PITCH), exp_trig_roll=bool(flags & F_EXP_ROLL),
        sp_disconnect=bool(flags & F_DISCONNECT), hands_on=bool(flags & F_HANDS_ON),
        stick_pitch_deg=stick_pitch_deg, stick_roll_deg=stick_roll_deg, cmd_ok=bool(flags & F_CMD_OK),
        cmd_e2e_error=bool(flags & F_CMD_E2E_ERROR), heartbeat_ok=bool(flags & F_HEARTBEAT_OK),
        servo_fault=bool(flags & F_SERVO_FAULT), overpowered=bool(flags & F_OVERPOWERED),
        reset_request=bool(flags & F_RESET), sp_stream_lost=bool(flags & F_SP_LOST),
        exp_stream_lost=bool(flags & F_EXP_LOST))


@njit(cache=True)
def interlock_run(p, deadband_deg, s, flags, rows):
    """Ticks of :func:`interlock_tick` with the stick centred: ``flags[k]`` the inputs of tick
    ``k``, ``rows[k]`` its outputs (``Q_*``); ``s`` is updated in place."""
    for k in range(flags.shape[0]):
        interlock_tick(p, deadband_deg, s, flags[k], 0.0, 0.0, rows[k])


class CompiledInterlock:
    """One interlock's state on the compiled kernel: :meth:`tick` per 1 kHz tick.

    :attr:`out` holds the last tick's outputs (``Q_*``); :meth:`outputs` and :meth:`state` give
    them as the :class:`InterlockOutputs` and :class:`InterlockState` of the Python step.
    """

    __slots__ = ("p", "deadband", "s", "out")

    def __init__(self, params: InterlockParams, state: InterlockState | None = None) -> None:
        self.p = np.array([params.cmd_timeout_ticks, params.e2e_error_limit, params.e2e_window_ticks,
                           params.heartbeat_timeout_ticks, params.overpower_ticks,
                           int(bool(params.require_hands_on_first))], dtype=np.int64)
        self.deadband = float(params.stick_deadband_deg)
        self.s = np.zeros(K_STATE_SIZE, dtype=np.int64)
        self.out = np.zeros(Q_SIZE, dtype=np.int64)
        self.set_state(state or initial_state())

    def set_state(self, st: InterlockState) -> None:
        s = self.s
        s[K_STATE] = int(st.state)
        s[K_CMD_AGE] = st.cmd_age_ticks
        s[K_HB_AGE] = st.heartbeat_age_ticks
        s[K_MASK_LO] = st.e2e_mask & _LOW32
        s[K_MASK_HI] = (st.e2e_mask >> 32) & _LOW32
        s[K_OP_TICKS] = st.overpower_ticks
        s[K_INH_P] = int(bool(st.inhibit_pitch))
        s[K_INH_R] = int(bool(st.inhibit_roll))
        s[K_HANDS_SEEN] = int(bool(st.hands_on_seen))
        s[K_FAULT_REASON] = int(st.fault_reason)
        s[K_LAST_REASON] = int(st.last_reason)
        s[K_COUNT] = st.event_count

    def tick(self, flags: int, stick_pitch_deg: float = 0.0, stick_roll_deg: float = 0.0) -> None:
        interlock_tick(self.p, self.deadband, self.s, flags, stick_pitch_deg, stick_roll_deg, self.out)

    def run(self, flags: np.ndarray) -> np.ndarray:
        """Many ticks with the stick centred, one per entry of ``flags`` (``F_*`` bits): their
        output rows, shape (ticks, ``Q_SIZE``); :attr:`out` holds the last."""
        flags = np.ascontiguousarray(flags, dtype=np.int64)
        rows = np.zeros((flags.shape[0], Q_SIZE), dtype=np.int64)
        interlock_run(self.p, self.deadband, self.s, flags, rows)
        if flags.shape[0]:
            self.out[:] = rows[-1]
        return rows

    def state(self) -> InterlockState:
        s = self.s.tolist()
        return InterlockState(
            state=State(s[K_STATE]), cmd_age_ticks=s[K_CMD_AGE], heartbeat_age_ticks=s[K_HB_AGE],
            e2e_mask=(s[K_MASK_HI] << 32) | s[K_MASK_LO], overpower_ticks=s[K_OP_TICKS],
            inhibit_pitch=bool(s[K_INH_P]), inhibit_roll=bool(s[K_INH_R]), hands_on_seen=bool(s[K_HANDS_SEEN]),
            fault_reason=Reason(s[K_FAULT_REASON]), last_reason=Reason(s[K_LAST_REASON]), event_count=s[K_COUNT])

    def outputs(self) -> InterlockOutputs:
        return outputs_from_row(self.out)


def outputs_from_row(row) -> InterlockOutputs:
    """An output row (``Q_*``) as :class:`InterlockOutputs`."""
    o = row.tolist() if hasattr(row, "tolist") else list(row)
    return InterlockOutputs(
        state=State(o[Q_STATE]), active=bool(o[Q_ACTIVE]), armed_pitch=bool(o[Q_ARMED_P]),
        armed_roll=bool(o[Q_ARMED_R]), event=Reason(o[Q_EVENT]), fault_latched=bool(o[Q_LATCHED]),
        fault_reason=Reason(o[Q_FAULT_REASON]), last_reason=Reason(o[Q_LAST_REASON]), event_count=o[Q_COUNT],
        cmd_age_ticks=o[Q_CMD_AGE], heartbeat_age_ticks=o[Q_HB_AGE], e2e_errors=o[Q_E2E_ERRORS],
        hands_off=bool(o[Q_HANDS_OFF]))


def outputs_to_row(out: InterlockOutputs, row) -> None:
    """Write :class:`InterlockOutputs` into an output row (``Q_*``): a mutant's Python step feeds
    the node the same row the kernel does."""
    row[Q_STATE] = int(out.state)
    row[Q_ACTIVE] = int(bool(out.active))
    row[Q_ARMED_P] = int(bool(out.armed_pitch))
    row[Q_ARMED_R] = int(bool(out.armed_roll))
    row[Q_EVENT] = int(out.event)
    row[Q_LATCHED] = int(bool(out.fault_latched))
    row[Q_FAULT_REASON] = int(out.fault_reason)
    row[Q_LAST_REASON] = int(out.last_reason)
    row[Q_COUNT] = out.event_count
    row[Q_CMD_AGE] = out.cmd_age_ticks
    row[Q_HB_AGE] = out.heartbeat_age_ticks
    row[Q_E2E_ERRORS] = out.e2e_errors
    row[Q_HANDS_OFF] = int(bool(out.hands_off))
