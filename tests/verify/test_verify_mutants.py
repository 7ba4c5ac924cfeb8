"""Each deliberately broken interlock (servo_emulator.mutants) makes the bus suite fail.

The emulator runs in lock-step (exact, fast) without its power control, so the known power-up
defect (tests.helpers.verify.KNOWN_DEFECTS, the one check that needs the power control) does not show;
the unbroken emulator passes every other check (test_verify_requirements), so any failure below is
the mutant's.
"""

from __future__ import annotations

import pytest

from servo_emulator import mutants
from vsis_hil.verify import receiver_mutants

from tests.helpers.verify import failures, run

NAMES = list(receiver_mutants.NAMES)


def _channels(tag: str) -> dict:
    return {"fbw": {"interface": "vsis_local", "channel": f"m_fbw_{tag}"},
            "sim": {"interface": "vsis_local", "channel": f"m_sim_{tag}"}}


@pytest.mark.parametrize("name", NAMES)
def test_the_suite_fails_against_mutant(name):
    res = run(_channels(name), mutant=name, fail_fast=True, power_cycle=False)
    assert not res.passed
    assert res.stopped_early or res.scenarios[-1].status == "fail"
    assert failures(res, known=set())


def test_at_least_five_mutants_one_per_trigger():
    assert len(NAMES) >= 5
    for required in ("ignore_sp_trigger_pitch", "ignore_sp_trigger_roll", "ignore_exp_trigger_pitch",
                     "ignore_exp_trigger_roll", "no_command_timeout", "ignore_e2e", "ignore_hands_on",
                     "accept_invalid_trigger_stream", "adopt_rejected_counter"):
        assert required in NAMES


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_full_suite_catches_every_requirement_the_mutant_breaks(name):
    """The whole suite against each mutant: every requirement it claims to break fails."""
    res = run(_channels(f"full_{name}"), mutant=name, power_cycle=False)
    failed = set(res.failed_requirements())
    cls = mutants.MUTANTS.get(name) or receiver_mutants.RECEIVER_MUTANTS[name]
    assert set(cls.breaks) <= failed, (sorted(failed), cls.breaks)
