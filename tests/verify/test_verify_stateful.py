"""Back-to-back property test of the interlock at scale: random tick sequences drive the
implementation and the executable requirement table (vsis_hil.verify.reference) side by side, and
every output of every tick must agree.

Hypothesis draws each sequence as bytes, two per segment, decoded into held-input changes
(triggers, a crew station's stream lost, disconnect, hand and stick, command and heartbeat frames
arriving or not), pulses (an E2E
failure, an overpowered servo, a servo fault, a reset request) or the nominal engage procedure, each
held for a few ticks. Bytes keep the generation cheap (10,000 sequences in seconds) and shrink
towards idle ticks. The CI run checks 10,000 sequences and shows that they reach every state and
every transition reason; every seeded mutant must be caught.
"""

from __future__ import annotations

import os

import hypothesis.strategies as st
import pytest
from hypothesis import HealthCheck, Phase, given, settings

from servo_emulator import mutants
from servo_emulator.interlock import INTERLOCK, InterlockInputs, Reason, State, initial_state
from servo_emulator.params import InterlockParams
from vsis_hil.verify import reference

TRIGGERS = ("sp_trig_pitch", "sp_trig_roll", "exp_trig_pitch", "exp_trig_roll")
# short thresholds so random sequences of a few dozen ticks reach every timeout
SHORT = InterlockParams(cmd_timeout_ticks=3, e2e_error_limit=1, e2e_window_ticks=8, heartbeat_timeout_ticks=6,
                        overpower_ticks=2)
FIELDS = ("state", "active", "armed_pitch", "armed_roll", "event", "fault_latched", "last_reason", "event_count")
N_SEQUENCES = int(os.environ.get("VSIS_HYPOTHESIS_EXAMPLES", "10000"))
SEQUENCES = st.binary(min_size=4, max_size=32)

_STICK_PITCH = (0.0, 0.5, -1.0, 2.5)
_STICK_ROLL = (0.0, -0.8, 3.0, 0.0)
_PULSES = (("cmd_e2e_error",), ("overpowered",), ("servo_fault",), ("reset_request",), ("cmd_e2e_error", "overpowered"))


def decode(data: bytes) -> list[tuple]:
    """Segments ``(held changes, ticks, pulses)``; ``None`` changes mean the engage procedure."""
    out = []
    for i in range(0, len(data) - 1, 2):
        a, b = data[i], data[i + 1]
        kind, n = a & 0x0F, 1 + (a >> 4) % 6
        flag = bool(b & 1)
        if kind == 0:
            out.append(({}, n, ()))
        elif kind <= 4:
            out.append(({TRIGGERS[kind - 1]: flag}, n, ()))
        elif kind == 5 and b & 6:
            # a crew station's stream lost (its triggers read as released) or back
            station = ("sp_trig_pitch", "sp_trig_roll", "sp_stream_lost") if b & 2 else \
                ("exp_trig_pitch", "exp_trig_roll", "exp_stream_lost")
            out.append(({station[0]: flag, station[1]: flag, station[2]: not flag}, n, ()))
        elif kind == 5:
            out.append((dict.fromkeys(TRIGGERS, flag), n, ()))
        elif kind == 6:
            out.append(({"sp_disconnect": flag}, n, ()))
        elif kind == 7:
            out.append(({"hands_on": flag}, n, ()))
        elif kind == 8:
            out.append(({"stick_pitch_deg": _STICK_PITCH[b & 3], "stick_roll_deg": _STICK_ROLL[(b >> 2) & 3]}, n, ()))
        elif kind == 9:
            out.append(({"cmd_ok": flag}, n, ()))
        elif kind == 10:
            out.append(({"heartbeat_ok": flag}, n, ()))
        elif kind == 11:
            out.append(({}, n, _PULSES[(b >> 1) % len(_PULSES)]))
        else:  # 12..15: the nominal procedure, so runs spend much of their time engaged
            out.append((None, 0, ()))
    return out


def run_back_to_back(lock, params, data: bytes, seen: set | None = None) -> int:
    """Drive ``lock`` and the reference with the decoded sequence; assert identical outputs;
    return the number of ticks."""
    held = dict(hands_on=True, cmd_ok=True, heartbeat_ok=True)
    s_impl, s_ref = initial_state(), reference.RefState()
    ticks = 0
    for changes, n, pulses in decode(data):
        if changes is None:
            steps = [({**dict.fromkeys(TRIGGERS, False), "sp_stream_lost": False, "exp_stream_lost": False,
                       "sp_disconnect": False, "hands_on": True,
                       "stick_pitch_deg": 0.0, "stick_roll_deg": 0.0, "cmd_ok": True, "heartbeat_ok": True}, 1),
                     (dict.fromkeys(TRIGGERS, True), 2), ({"hands_on": False}, 1)]
        else:
            steps = [(changes, n)]
        once = dict.fromkeys(pulses, True)
        for ch, k in steps:
            held.update(ch)
            for _ in range(k):
                inp = InterlockInputs(**held, **once)
                out, s_impl = lock.step(params, s_impl, inp)
                ref, s_ref = reference.step(params, s_ref, inp)
                ticks += 1
                if seen is not None:
                    seen.add(out.state)
                    seen.add(out.event)
                if (out.state, out.active, out.armed_pitch, out.armed_roll, out.event, out.fault_latched,
                        out.last_reason, out.event_count) != ref:
                    f = next(f for f in FIELDS if getattr(out, f) != getattr(ref, f))
                    raise AssertionError(f"tick {ticks}: {f} is {getattr(out, f)!r}, the requirement table says "
                                         f"{getattr(ref, f)!r}; inputs {inp}; segments {decode(data)}")
    return ticks


def _run(lock, params, n, seen: set | None = None, shrink: bool = True) -> dict:
    counted = {"sequences": 0, "ticks": 0}

    @settings(max_examples=n, deadline=None, database=None, derandomize=True,
              phases=[Phase.generate, Phase.shrink] if shrink else [Phase.generate],
              suppress_health_check=list(HealthCheck))
    @given(SEQUENCES)
    def prop(data):
        counted["ticks"] += run_back_to_back(lock, params, data, seen)
        counted["sequences"] += 1

    prop()
    return counted


@pytest.mark.slow  # 15 s of the default tier's 4 min budget; CI's slow tier runs it
def test_interlock_matches_the_requirement_table_on_10000_sequences():
    seen: set = set()
    counted = _run(INTERLOCK, SHORT, N_SEQUENCES, seen)
    assert counted["sequences"] >= N_SEQUENCES
    assert counted["ticks"] >= 10 * N_SEQUENCES
    # the sequences reach the whole table: every state and every transition reason
    missing = (set(State) | set(Reason)) - seen
    assert not missing, f"never reached: {sorted(m.name for m in missing)}"


def test_interlock_matches_the_requirement_table_with_default_thresholds():
    counted = _run(INTERLOCK, InterlockParams(), 500)
    assert counted["sequences"] >= 500


@pytest.mark.parametrize("name", sorted(mutants.MUTANTS))
def test_the_back_to_back_property_catches_mutant(name):
    with pytest.raises(AssertionError, match="the requirement table says"):
        _run(mutants.build(name), SHORT, 2000, shrink=False)
