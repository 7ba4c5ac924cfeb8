"""The engage interlock against its requirement table (docs/servo.md, IL-01 ... IL-18).

Each requirement has a scenario in ``tests.helpers.interlock_rig``; the scenario docstrings state the timing in
ticks that the requirement table promises. The same scenarios run against every mutant of
``servo_emulator.mutants``: each mutant must fail at least one of the requirements it breaks, which
shows the scenarios can fail.
"""

from __future__ import annotations

import pytest

from tests.helpers.interlock_rig import SCENARIOS, Rig, ALL_HELD
from servo_emulator import interlock, mutants
from servo_emulator.interlock import INTERLOCK, Reason, State
from servo_emulator.params import InterlockParams


@pytest.mark.parametrize("req", sorted(SCENARIOS))
def test_requirement_holds(req):
    SCENARIOS[req](INTERLOCK)


@pytest.mark.parametrize("name", sorted(mutants.MUTANTS))
def test_mutant_is_caught_by_its_requirements(name):
    lock = mutants.build(name)
    assert lock.breaks, f"{name} names no requirement"
    caught = []
    for req in lock.breaks:
        try:
            SCENARIOS[req](lock)
        except AssertionError as err:
            caught.append((req, str(err)))
    assert caught, f"mutant {name} passed {lock.breaks}"


def test_mutants_cover_the_issue_9_seeds():
    # issue 9 seeds at least: one per trigger, timeout off, E2E ignored, hands-on ignored
    for name in ("ignore_sp_trigger_pitch", "ignore_sp_trigger_roll", "ignore_exp_trigger_pitch",
                 "ignore_exp_trigger_roll", "no_command_timeout", "ignore_e2e", "ignore_hands_on"):
        assert isinstance(mutants.build(name), interlock.Interlock)
    with pytest.raises(KeyError, match="no mutant 'nope'"):
        mutants.build("nope")


def test_enums_match_the_dbc_value_tables():
    """IL-18: the state and reason codes are the DBC's (InterlockStatus value tables)."""
    from can_dbc import __file__ as dbc_pkg
    import cantools
    from pathlib import Path
    db = cantools.database.load_file(Path(dbc_pkg).with_name("vsis_fbw.dbc"))
    msg = db.get_message_by_name("InterlockStatus")
    states = {int(k): str(v) for k, v in msg.get_signal_by_name("State").choices.items()}
    reasons = {int(k): str(v) for k, v in msg.get_signal_by_name("Reason").choices.items()}
    assert states == {s.value: s.name for s in State}
    assert reasons == {r.value: r.name for r in Reason}


def test_full_flight_sequence_timeline():
    """IL-02, IL-05, IL-06, IL-15: one session, every transition at its expected tick."""
    rig = Rig()
    rig.tick()                                    # tick 0: power-up, nothing held
    rig.set(sp_trig_pitch=True, exp_trig_pitch=True)
    assert rig.tick(10).armed_pitch               # ticks 1-10: pitch armed
    rig.set(sp_trig_roll=True, exp_trig_roll=True)
    out = rig.tick()                              # tick 11: roll armed too
    assert (rig.now, out.state, out.event) == (11, State.ARMED, Reason.ARMED)
    rig.tick(20)
    rig.set(hands_on=False)
    out = rig.tick()                              # tick 32: hands off
    assert (rig.now, out.state, out.event) == (32, State.ACTIVE, Reason.ENGAGED)
    rig.tick(500)
    out = rig.tick(exp_trig_roll=False)           # tick 533: experimenter lets go of roll
    assert (rig.now, out.state, out.event) == (533, State.DECLUTCHED, Reason.EXP_TRIGGER_RELEASED)
    assert [o.active for o in rig.history].count(True) == 533 - 32


def test_active_output_is_the_clutch_command_only_in_active():
    """IL-16: ``active`` is true exactly in state ACTIVE."""
    rig = Rig()
    rig.engage()
    rig.tick(10, cmd_ok=False)
    rig.tick(10, reset_request=True)
    for out in rig.history:
        assert out.active == (out.state == State.ACTIVE)


def test_require_hands_on_first_can_be_switched_off():
    """IL-05: with require_hands_on_first False, hands off while ARMED is enough."""
    rig = Rig(params=InterlockParams(require_hands_on_first=False), hands_on=False)
    rig.tick()
    rig.set(**ALL_HELD)
    assert rig.tick().state == State.ARMED
    out = rig.tick()
    assert out.active and out.event == Reason.ENGAGED


def test_state_is_not_mutated():
    state = interlock.initial_state()
    before = tuple(state)
    interlock.step(InterlockParams(), state, interlock.InterlockInputs(sp_trig_pitch=True))
    assert tuple(state) == before
