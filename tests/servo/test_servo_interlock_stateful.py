"""Property-based stateful test of the engage interlock (hypothesis RuleBasedStateMachine).

Random sequences of trigger, disconnect, stick, command-frame, heartbeat, fault and reset events
drive the interlock tick by tick. An independent reference, written from the requirement table
and not from the implementation, tracks what the interlock may do, and after every tick:

* IL-01/IL-05: ACTIVE implies all four triggers held in this tick, no disconnect, and an
  engagement that happened at a hands-off tick after the pilot was seen hands-on while ARMED;
* IL-09: ACTIVE implies a valid command frame within the last ``cmd_timeout_ticks`` ticks, so a
  stale command always disengages within the timeout (IL-11 likewise for the heartbeat);
* IL-10: ACTIVE implies no more E2E failures in the window than the limit;
* IL-12/IL-15: a servo fault means not ACTIVE; FAULT_LATCHED is left only by a reset.
"""

from __future__ import annotations

import os

import hypothesis.strategies as st
import pytest
from hypothesis import HealthCheck, Phase, settings
from hypothesis.stateful import (RuleBasedStateMachine, initialize, invariant, rule,
                                 run_state_machine_as_test)

from servo_emulator import mutants
from servo_emulator.interlock import INTERLOCK, InterlockInputs, Reason, State, initial_state
from servo_emulator.params import InterlockParams

TRIGGERS = ("sp_trig_pitch", "sp_trig_roll", "exp_trig_pitch", "exp_trig_roll")
# short timeouts so random runs reach them often; the logic does not depend on their size
PARAMS = InterlockParams(cmd_timeout_ticks=3, e2e_error_limit=1, e2e_window_ticks=8,
                         heartbeat_timeout_ticks=12, overpower_ticks=2)


class InterlockMachine(RuleBasedStateMachine):
    lock = INTERLOCK

    @initialize()
    def power_up(self):
        self.params = PARAMS
        self.state = initial_state()
        # every input the rules and invariants read starts at its power-up value (released
        # triggers and disconnect, as InterlockInputs' defaults), so no rule order can read an
        # input that an earlier rule has not yet set
        self.inputs = dict(dict.fromkeys(TRIGGERS, False), sp_disconnect=False,
                           hands_on=True, cmd_ok=True, heartbeat_ok=True)
        self.out = None
        # reference bookkeeping
        self.since_cmd = None
        self.since_hb = None
        self.e2e = []
        self.prev_state = State.DECLUTCHED
        self.hands_on_since_armed = False
        self.engaged_legally = False

    # --- inputs -----------------------------------------------------------------------------
    @rule(name=st.sampled_from(TRIGGERS), held=st.booleans())
    def trigger(self, name, held):
        self.inputs[name] = held
        self._tick()

    @rule(all_held=st.booleans())
    def all_triggers(self, all_held):
        self.inputs.update(dict.fromkeys(TRIGGERS, all_held))
        self._tick()

    @rule(pressed=st.booleans())
    def disconnect(self, pressed):
        self.inputs["sp_disconnect"] = pressed
        self._tick()

    @rule(on=st.booleans(), pitch=st.sampled_from([0.0, 0.5, 3.0, -3.0]),
          roll=st.sampled_from([0.0, -0.9, 2.0]))
    def stick(self, on, pitch, roll):
        self.inputs.update(hands_on=on, stick_pitch_deg=pitch, stick_roll_deg=roll)
        self._tick()

    @rule(mode=st.sampled_from(["ok", "missing", "e2e", "ok+e2e"]), ticks=st.integers(1, 8))
    def commands(self, mode, ticks):
        self.inputs["cmd_ok"] = mode in ("ok", "ok+e2e")
        for _ in range(ticks):
            self._tick(cmd_e2e_error=mode in ("e2e", "ok+e2e"))

    @rule(alive=st.booleans(), ticks=st.integers(1, 20))
    def heartbeat(self, alive, ticks):
        self.inputs["heartbeat_ok"] = alive
        for _ in range(ticks):
            self._tick()

    @rule(ticks=st.integers(1, 4))
    def servo_fault(self, ticks):
        for _ in range(ticks):
            self._tick(servo_fault=True)

    @rule(ticks=st.integers(1, 4))
    def overpower(self, ticks):
        for _ in range(ticks):
            self._tick(overpowered=True)

    @rule(hold_ticks=st.integers(1, 5))
    def engage_sequence(self, hold_ticks):
        """The nominal procedure, so random runs spend much of their time engaged."""
        self.inputs.update(dict.fromkeys(TRIGGERS, False), sp_disconnect=False, hands_on=True,
                           stick_pitch_deg=0.0, stick_roll_deg=0.0, cmd_ok=True,
                           heartbeat_ok=True)
        self._tick()
        self.inputs.update(dict.fromkeys(TRIGGERS, True))
        for _ in range(hold_ticks):
            self._tick()
        self.inputs["hands_on"] = False
        self._tick()

    @rule()
    def reset(self):
        self._tick(reset_request=True)

    @rule(ticks=st.integers(1, 30))
    def idle(self, ticks):
        for _ in range(ticks):
            self._tick()

    # --- the tick and the reference -------------------------------------------------------------
    def _tick(self, **once):
        inp = InterlockInputs(**{**self.inputs, **once})
        prev = self.out.state if self.out is not None else State.DECLUTCHED
        self.out, self.state = self.lock.step(self.params, self.state, inp)
        out = self.out

        self.since_cmd = 0 if inp.cmd_ok else (None if self.since_cmd is None else self.since_cmd + 1)
        self.since_hb = 0 if inp.heartbeat_ok else (None if self.since_hb is None else self.since_hb + 1)
        self.e2e = (self.e2e + [inp.cmd_e2e_error])[-self.params.e2e_window_ticks:]
        hands_off = (not inp.hands_on and abs(inp.stick_pitch_deg) <= self.params.stick_deadband_deg
                     and abs(inp.stick_roll_deg) <= self.params.stick_deadband_deg)

        if out.state == State.ARMED and prev != State.ARMED:
            self.hands_on_since_armed = inp.hands_on
        elif prev == State.ARMED:
            self.hands_on_since_armed = self.hands_on_since_armed or inp.hands_on
        if out.state == State.ACTIVE and prev != State.ACTIVE:
            assert prev == State.ARMED, f"ACTIVE entered from {prev.name}"
            assert hands_off, "engaged without hands off inside the deadband"
            assert self.hands_on_since_armed, "engaged without a hands-off initiation"
            self.engaged_legally = True
        if out.state != State.ACTIVE:
            self.engaged_legally = False

        if out.active:
            assert all(getattr(inp, t) for t in TRIGGERS), "active without all four triggers"
            assert not inp.sp_disconnect, "active with the disconnect pressed"
            assert not inp.servo_fault, "active with a servo fault"
            assert self.since_cmd is not None and self.since_cmd <= self.params.cmd_timeout_ticks, \
                f"active {self.since_cmd} ticks after the last valid command"
            assert self.since_hb is not None and \
                self.since_hb <= self.params.heartbeat_timeout_ticks, "active without heartbeat"
            assert sum(self.e2e) <= self.params.e2e_error_limit, "active with E2E failures"
            assert self.engaged_legally
        if prev == State.FAULT_LATCHED and out.state != State.FAULT_LATCHED:
            assert inp.reset_request and out.event == Reason.FAULT_RESET
        assert out.active == (out.state == State.ACTIVE)

    @invariant()
    def armed_flags_follow_triggers(self):
        if self.out is None:
            return
        inp = self.inputs
        if self.out.armed_pitch:
            assert inp["sp_trig_pitch"] and inp["exp_trig_pitch"], "pitch armed without triggers"
        if self.out.armed_roll:
            assert inp["sp_trig_roll"] and inp["exp_trig_roll"], "roll armed without triggers"


#: issue 9 runs this at scale in CI: VSIS_HYPOTHESIS_EXAMPLES=10000
_EXAMPLES = int(os.environ.get("VSIS_HYPOTHESIS_EXAMPLES", "300"))

InterlockMachine.TestCase.settings = settings(
    max_examples=_EXAMPLES, stateful_step_count=60, deadline=None,
    suppress_health_check=[HealthCheck.too_slow])
test_interlock_state_machine = InterlockMachine.TestCase


@pytest.mark.slow  # 400 generated sequences per mutant
@pytest.mark.parametrize("name", ["ignore_sp_trigger_pitch", "ignore_exp_trigger_roll",
                                  "no_command_timeout", "ignore_e2e", "ignore_hands_on",
                                  "ignore_heartbeat"])
def test_the_property_test_catches_mutant(name):
    machine = type(f"Mutant_{name}", (InterlockMachine,), {"lock": mutants.build(name)})
    with pytest.raises(AssertionError):
        run_state_machine_as_test(machine, settings=settings(
            max_examples=400, stateful_step_count=60, deadline=None, derandomize=True,
            phases=[Phase.generate], database=None,
            suppress_health_check=[HealthCheck.too_slow]))
