"""The compiled interlock kernel is the Python state machine, tick for tick.

The servo node runs :func:`servo_emulator.interlock.interlock_tick` for the default interlock; the
Python :meth:`Interlock.step` stays the specification (and the mutants' path). Both are driven
with the same random input streams, biased so that every state and every disengage reason is
reached, under several parameter sets (the E2E window at 1, 32, 33 and 64 ticks crosses the
kernel's two 32-bit mask halves), and must agree on every output and the whole state every tick.
The requirement scenarios IL-xx run against the kernel too.
"""

from __future__ import annotations

import random

import pytest

from servo_emulator.interlock import (INTERLOCK, CompiledInterlock, InterlockInputs, Reason, State,
                                      initial_state, input_flags)
from servo_emulator.params import InterlockParams

from tests.helpers.interlock_rig import SCENARIOS


class KernelLock:
    """The kernel behind :meth:`Interlock.step`'s signature, for the rig's scenarios."""

    name = "kernel"

    def step(self, params, state, inputs):
        k = CompiledInterlock(params, state)
        k.tick(input_flags(inputs), inputs.stick_pitch_deg, inputs.stick_roll_deg)
        return k.outputs(), k.state()


def _stream(rng: random.Random, n: int):
    """Input streams with slowly changing crew inputs, frame-level noise, and spells (a few hundred
    ticks) of a lost heartbeat, missing commands, E2E bursts or an overpowering safety pilot, so
    that every disengage reason is reached under every parameter set."""
    held = dict(sp_trig_pitch=False, sp_trig_roll=False, exp_trig_pitch=False, exp_trig_roll=False)
    hands_on = True
    pitch = roll = 0.0
    spell = "normal"
    for _ in range(n):
        if rng.random() < 0.004:
            spell = rng.choice(("normal", "normal", "heartbeat", "command", "e2e", "overpower", "sp_lost", "exp_lost"))
        if rng.random() < 0.002:  # the crew arms or stands down together
            value = not all(held.values())
            held = dict.fromkeys(held, value)
        for k in held:  # or one of them lets go, or presses again
            if rng.random() < 0.0003:
                held[k] = not held[k]
        if rng.random() < 0.05:
            hands_on = not hands_on
        if rng.random() < 0.05:
            pitch = rng.choice((0.0, 0.5, -0.9, 1.0, 1.0001, -3.0))
            roll = rng.choice((0.0, 0.3, 1.0, -1.2))
        # a crew station's stream lost: its triggers read as released, now and then
        sp_lost = spell == "sp_lost" and rng.random() < 0.5
        exp_lost = spell == "exp_lost" and rng.random() < 0.5
        trig = dict(held)
        if sp_lost:
            trig.update(sp_trig_pitch=False, sp_trig_roll=False)
        if exp_lost:
            trig.update(exp_trig_pitch=False, exp_trig_roll=False)
        yield InterlockInputs(
            **trig, sp_stream_lost=sp_lost, exp_stream_lost=exp_lost,
            sp_disconnect=rng.random() < 0.002, hands_on=hands_on, stick_pitch_deg=pitch,
            stick_roll_deg=roll,
            cmd_ok=rng.random() < (0.3 if spell == "command" else 0.98),
            cmd_e2e_error=rng.random() < (0.5 if spell == "e2e" else 0.01),
            heartbeat_ok=spell != "heartbeat" and rng.random() < 0.5,
            servo_fault=rng.random() < 0.0005, overpowered=rng.random() < (0.9 if spell == "overpower" else 0.02),
            reset_request=rng.random() < 0.02)


PARAM_SETS = [
    InterlockParams(),
    InterlockParams(cmd_timeout_ticks=2, e2e_error_limit=0, e2e_window_ticks=1, heartbeat_timeout_ticks=4,
                    overpower_ticks=1, require_hands_on_first=False),
    InterlockParams(cmd_timeout_ticks=5, e2e_error_limit=3, e2e_window_ticks=32, heartbeat_timeout_ticks=20),
    InterlockParams(e2e_error_limit=5, e2e_window_ticks=33, stick_deadband_deg=0.0),
    InterlockParams(e2e_error_limit=63, e2e_window_ticks=64, heartbeat_timeout_ticks=50),
]


def test_kernel_matches_the_python_state_machine_tick_for_tick():
    reasons = set()
    for params in PARAM_SETS:
        rng = random.Random(params.e2e_window_ticks)
        kernel = CompiledInterlock(params)
        state = initial_state()
        reached = set()
        for tick, inputs in enumerate(_stream(rng, 40_000)):
            want, state = INTERLOCK.step(params, state, inputs)
            kernel.tick(input_flags(inputs), inputs.stick_pitch_deg, inputs.stick_roll_deg)
            got = kernel.outputs()
            assert got == want, f"{params}, tick {tick}: inputs {inputs}\n kernel {got}\n python {want}"
            assert kernel.state() == state, f"{params}, tick {tick}: state differs"
            reached.add(want.state)
            reasons.add(want.event)
        # every parameter set drives the whole machine, or its agreement says little
        assert reached == set(State), params
    assert reasons == set(Reason), sorted(r.name for r in set(Reason) - reasons)


def test_kernel_window_mask_keeps_64_ticks():
    """64 failures in a row fill the widest window; the 65th tick without one drops the oldest."""
    params = InterlockParams(e2e_error_limit=63, e2e_window_ticks=64)
    k = CompiledInterlock(params)
    err = input_flags(InterlockInputs(cmd_e2e_error=True))
    for _ in range(70):
        k.tick(err)
    assert k.outputs().e2e_errors == 64
    assert k.state().e2e_mask == (1 << 64) - 1
    k.tick(0)
    assert k.outputs().e2e_errors == 63


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_requirement_scenarios_hold_on_the_kernel(name):
    SCENARIOS[name](KernelLock())


def test_run_over_many_ticks_is_tick_after_tick():
    """:meth:`CompiledInterlock.run` (the batch's and the compiled engine's whole time line in one
    call) gives the rows that tick() gives one tick at a time, with the stick centred, and leaves
    the same state."""
    rng = random.Random(3)
    inputs = [i._replace(stick_pitch_deg=0.0, stick_roll_deg=0.0) for i in _stream(rng, 20_000)]
    flags = [input_flags(i) for i in inputs]
    for params in PARAM_SETS:
        one, many = CompiledInterlock(params), CompiledInterlock(params)
        rows = many.run(flags)
        seen = set()
        for tick, f in enumerate(flags):
            one.tick(f)
            assert rows[tick].tolist() == one.out.tolist(), f"{params}, tick {tick}"
            seen.add(int(rows[tick][0]))
        assert one.state() == many.state()
        assert len(seen) >= 3, seen  # the stream drives the machine through its states
    assert CompiledInterlock(PARAM_SETS[0]).run([]).shape == (0, len(one.out))
