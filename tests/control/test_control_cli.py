"""``vsis-hil control design`` through the real entry point."""

from __future__ import annotations

import json

import pytest

import vsis_hil.cli


@pytest.fixture(autouse=True)
def control_cli(monkeypatch):
    modules = vsis_hil.cli.SUBCOMMAND_MODULES
    if "vsis_hil.cli.control" not in modules:
        monkeypatch.setattr(vsis_hil.cli, "SUBCOMMAND_MODULES", (*modules, "vsis_hil.cli.control"))


def test_design_json_has_the_loes_and_the_reference_models(capsys):
    assert vsis_hil.cli.main(["control", "design", "--alt-m", "4000", "--tas", "110", "--cap", "0.45",
                              "--zeta-q", "0.15", "1.0", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["bare_pitch_loes"]["K_theta"] == pytest.approx(-10.08, rel=0.01)
    assert [c["zeta_q"] for c in doc["reference_models"]] == [0.15, 1.0]
    assert doc["reference_models"][0]["omega_sp_rad_s"] == pytest.approx(2.50, rel=0.01)
    assert doc["effectiveness_B"][1][1] == pytest.approx(-10.07, rel=0.01)


def test_design_table(capsys):
    assert vsis_hil.cli.main(["control", "design"]) == 0
    out = capsys.readouterr().out
    assert "K_theta" in out and "omega_sp [rad/s]" in out and out.count("\n") > 20


def test_bad_cap_is_one_error_line(capsys):
    assert vsis_hil.cli.main(["control", "design", "--cap", "20"]) == 1
    assert capsys.readouterr().err.strip() == "error: --cap: expected <= 10.0, got 20.0"
