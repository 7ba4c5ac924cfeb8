"""``vsis-hil plant trim`` and ``vsis-hil plant modes``."""

from __future__ import annotations

import json

import pytest

from vsis_hil.cli import main


def test_trim_table_and_json(capsys):
    assert main(["plant", "trim", "--alt-m", "4000", "--tas", "110"]) == 0
    text = capsys.readouterr().out
    assert "elevator hinge moment" in text and "trim tab" in text
    assert main(["plant", "trim", "--alt-m", "4000", "--tas", "110", "--mass-kg", "5500", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["mass_kg"] == 5500.0
    assert doc["tas_m_s"] == 110.0 and abs(doc["he_nm"]) < 1e-9
    assert 0.0 < doc["throttle"] < 1.0


def test_trim_mistrim_by_ias(capsys):
    assert main(["plant", "trim", "--alt-m", "4000", "--ias", "100", "--tab-ias", "90", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["tab_held"] is True and doc["he_nm"] < -5.0


def test_modes_json_has_every_mode(capsys):
    assert main(["plant", "modes", "--alt-m", "2000", "--tas", "90", "--mass-kg", "6000", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    modes = {m["name"]: m for m in doc["modes"]}
    assert set(modes) == {"short period", "phugoid", "Dutch roll", "roll subsidence", "spiral"}
    sp = modes["short period"]
    assert sp["omega_n_rad_s"] == pytest.approx(2.4, abs=0.05) and sp["zeta"] == pytest.approx(0.56, abs=0.02)
    assert sp["eigenvalue_re"] < 0 < sp["eigenvalue_im"]
    assert modes["spiral"]["time_constant_s"] < 0 and modes["spiral"]["period_s"] is None
    assert 0.4 < doc["cap"]["cap_rad_s2_per_g"] < 0.6
    assert main(["plant", "modes", "--alt-m", "2000", "--tas", "90"]) == 0
    text = capsys.readouterr().out
    assert "Dutch roll" in text and "bare-airframe CAP" in text


@pytest.mark.parametrize("argv, message", [
    (["plant", "trim", "--alt-m", "4000", "--tas", "40"], "error: no trim at 4000 m, TAS 40.0 m/s"),
    (["plant", "trim", "--alt-m", "4000", "--tas", "110", "--mass-kg", "-5"], "error: --mass-kg: expected > 0, got -5.0"),
    (["plant", "trim", "--alt-m", "4000", "--tas", "110", "--tab-ias", "90"], "error: --tab-ias: expected together with --ias"),
    (["plant", "modes", "--alt-m", "4000", "--tas", "110", "--coefficients", "nosuchset"], "error: aircraft.coefficient_set: no coefficient set"),
])
def test_cli_errors(capsys, argv, message):
    assert main(argv) == 1
    assert message in capsys.readouterr().err
