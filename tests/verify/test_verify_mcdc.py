"""MC/DC-style coverage of the engage and disengage decisions: every condition of the requirement
table independently flips its decision in the shipped interlock, and each mutant shows up as the
condition it broke."""

from __future__ import annotations

import json

import pytest

from servo_emulator import mutants
from servo_emulator.params import InterlockParams
from vsis_hil.cli import main
from vsis_hil.verify import mcdc

#: mutant -> (decision, condition that no longer acts); None: the latch of the reason is wrong
SIGNATURE = {
    "ignore_sp_trigger_pitch": ("disengage (from ACTIVE)", "SP pitch trigger released"),
    "ignore_sp_trigger_roll": ("disengage (from ACTIVE)", "SP roll trigger released"),
    "ignore_exp_trigger_pitch": ("disengage (from ACTIVE)", "EXP pitch trigger released"),
    "ignore_exp_trigger_roll": ("disengage (from ACTIVE)", "EXP roll trigger released"),
    "no_command_timeout": ("engage (ARMED -> ACTIVE)", "commands fresh"),
    "ignore_e2e": ("engage (ARMED -> ACTIVE)", "E2E failures within the limit"),
    "ignore_hands_on": ("engage (ARMED -> ACTIVE)", "hand off the stick"),
    "ignore_heartbeat": ("disengage (from ACTIVE)", "heartbeat lost"),
    "ignore_sp_disconnect": ("arm the pitch axis", "disconnect not pressed"),
    "ignore_overpower": ("disengage (from ACTIVE)", "overpowered for overpower_ticks"),
    "ignore_servo_fault": ("reset a latched fault", "no servo fault"),
    "no_fault_latch": None,
}


def test_every_condition_acts_independently_in_the_shipped_interlock():
    res = mcdc.analyse()
    assert res.passed
    names = [d.name for d in res.decisions]
    assert names == ["arm the pitch axis", "engage (ARMED -> ACTIVE)", "disengage (from ACTIVE)",
                     "reset a latched fault"]
    for d in res.decisions:
        assert d.rows == 2 ** len(d.conditions)
        assert d.covered == len(d.conditions) and not d.mismatches and not d.reason_errors
    rows = mcdc.rows(res)
    assert len(rows) == 5 + 14 + 10 + 3
    # the AND decisions flip from all-true, the OR decision from all-false
    engage = {r[2]: r[3] for r in rows if r[0] == "engage (ARMED -> ACTIVE)"}
    assert engage["commands fresh"] == "11111111111111 -> 1, 11111111111011 -> 0"
    disengage = {r[2]: r[3] for r in rows if r[0] == "disengage (from ACTIVE)"}
    assert disengage["commands stale"] == "0000000001 -> 1, 0000000000 -> 0"


def test_all_mutants_have_a_signature():
    assert set(SIGNATURE) == set(mutants.MUTANTS)


@pytest.mark.parametrize("name", sorted(SIGNATURE))
def test_mutant_shows_as_the_condition_it_broke(name):
    sig = SIGNATURE[name]
    res = mcdc.analyse(mutants.build(name), only=[sig[0] if sig else "disengage (from ACTIVE)"])
    assert not res.passed
    if sig is None:
        d = res.decisions[0]
        assert d.reason_errors and all("latched 0" in got for _v, got, _w in d.reason_errors)
        return
    d = res.decisions[0]
    cond = next(c for c in d.conditions if c.name == sig[1])
    assert not cond.independent and d.mismatches


def test_a_condition_switched_off_by_parameter_must_not_act():
    res = mcdc.analyse(params=InterlockParams(require_hands_on_first=False))
    assert res.passed
    row = next(r for r in mcdc.rows(res) if r[2] == "hand seen on the stick while ARMED")
    assert row[4] == "off by parameter"


def test_cli_mcdc(capsys, tmp_path):
    report = tmp_path / "mcdc.md"
    assert main(["verify-interlocks", "--mcdc", "--report", str(report)]) == 0
    out = capsys.readouterr().out
    assert "MC/DC of interlock 'default': PASSED" in out
    assert "engage (ARMED -> ACTIVE) (IL-04, IL-05): 14/14 conditions shown independent, 16384 combinations" in out
    text = report.read_text()
    assert text.startswith("# MC/DC of the interlock decisions (default)") and "| 12 | commands fresh |" in text
    assert main(["verify-interlocks", "--mcdc", "--mutant", "ignore_e2e", "--json"]) == 1
    data = json.loads(capsys.readouterr().out)
    engage = next(d for d in data["decisions"] if d["decision"].startswith("engage"))
    assert not engage["passed"]
    assert [p["condition"] for p in engage["pairs"] if not p["independent"]] == ["E2E failures within the limit"]
