"""The console's settings contract and staged transaction (no bus, no browser)."""

from __future__ import annotations

import pytest

from vsis_hil.console.settings import COMMIT_ID, Stage, initial_values, setting_specs
from vsis_hil.control.params import VssSettings
from vsis_hil.errors import ConfigError
from vsis_hil.protocol import load_protocol


def test_the_specs_are_the_dbc_value_table_with_the_laws_ranges():
    specs = {s.name: s for s in setting_specs()}
    db = load_protocol().bus("fbw").db
    table = db.get_message_by_name("VssSetting").get_signal_by_name("SettingId").choices
    assert {str(v): int(k) for k, v in table.items() if str(v) != "COMMIT"} == {n: s.setting_id for n, s in specs.items()}
    cap = specs["CAP"]
    assert (cap.lo, cap.hi, cap.unit, cap.owner) == (0.05, 10.0, "rad/s^2/g", "controller")
    assert (specs["STICK_DELAY"].lo, specs["STICK_DELAY"].hi) == (0.0, 1.0)
    assert specs["ACTUATOR_MODEL"].owner == "servos" and specs["ACTUATOR_MODEL"].kind == "choice"
    assert specs["PCH"].kind == "choice" and [c[0] for c in specs["PCH"].choices] == [0, 1]


def test_initial_values_are_the_configurations():
    v = initial_values(VssSettings(cap=0.9, zeta_q=0.3, pch=False), "first_order")
    assert v["CAP"] == 0.9 and v["ZETA_Q"] == 0.3 and v["PCH"] == 0.0 and v["ACTUATOR_MODEL"] == 1.0


@pytest.mark.parametrize("name, raw, reason", [
    ("CAP", 20, "CAP: expected <= 10.0, got 20.0"),
    ("cap", "0.01", "CAP: expected >= 0.05, got 0.01"),
    ("ZETA_Q", "abc", "ZETA_Q: expected a number, got 'abc'"),
    ("OMEGA_P", float("nan"), "OMEGA_P: expected a finite number"),
    ("PCH", 2, "PCH: expected 0 (off), 1 (on), got 2"),
    ("ACTUATOR_MODEL", 0.5, "ACTUATOR_MODEL: expected 0 (non-linear servo model), 1 (first order)"),
    ("GAIN", 1, "GAIN: unknown setting (expected one of CAP, ZETA_Q"),
    ("STICK_DELAY", None, "STICK_DELAY: expected a number, got None"),
])
def test_a_refused_value_names_the_setting_and_the_range_and_is_not_staged(name, raw, reason):
    st = Stage()
    st.stage("ZETA_Q", 0.7)
    with pytest.raises(ConfigError) as err:
        st.stage(name, raw)
    assert str(err.value).startswith(reason), str(err.value)
    assert st.items == {"ZETA_Q": 0.7}  # what was staged before stays, nothing else joined it


def test_a_transaction_is_every_staged_value_then_commit():
    st = Stage()
    st.stage("CAP", "0.45")
    st.stage("PCH", False)
    st.stage("CAP", 0.5)  # staged again: the last value counts
    assert st.frames() == [(1, 0.5), (8, 0.0), (COMMIT_ID, 0.0)]
    st.unstage("pch")
    assert st.frames() == [(1, 0.5), (COMMIT_ID, 0.0)]
    st.clear()
    with pytest.raises(ConfigError, match="nothing staged"):
        st.frames()


def test_the_actuator_model_commits_with_the_laws_settings():
    """The controller's answer to the COMMIT decides the transaction for the servos too (all or
    nothing, tests/nodes/test_nodes_logic.py): the stage takes a mix, COMMIT last."""
    st = Stage()
    st.stage("CAP", 0.45)
    st.stage("ACTUATOR_MODEL", 1)
    assert st.items == {"CAP": 0.45, "ACTUATOR_MODEL": 1.0}
    assert st.frames() == [(1, 0.45), (9, 1.0), (COMMIT_ID, 0.0)]
