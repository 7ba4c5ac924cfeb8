"""Run-time experimenter settings: range checks with reasons, transactions, the DBC contract."""

from __future__ import annotations

import pytest

from vsis_hil.control.law import ControlLaw, LawInputs
from vsis_hil.control.params import ControlParams, StickParams, TrimInfo, VssSettings
from vsis_hil.control.settings import FOREIGN_SETTINGS, SETTING_FIELDS, SettingsBuffer, SettingStatus

TRIM = TrimInfo(tas_m_s=110.0, alt_m=4000.0, k_theta=10.0, t_theta2_s=0.8)


@pytest.mark.parametrize("key, value, status, reason", [
    ("CAP", 11.0, SettingStatus.REJECTED_RANGE, "cap: expected <= 10.0, got 11.0"),
    ("ZETA_Q", 0.0, SettingStatus.REJECTED_RANGE, "zeta_q: expected >= 0.05, got 0.0"),
    ("OMEGA_P", float("nan"), SettingStatus.REJECTED_RANGE, "omega_p_rad_s: expected a finite number, got nan"),
    ("STICK_DELAY", -0.01, SettingStatus.REJECTED_RANGE, "stick_delay_s: expected >= 0.0, got -0.01"),
    ("PCH", 0.5, SettingStatus.REJECTED_RANGE, "pch: expected 0 or 1 (false/true), got 0.5"),
    ("CAP", "high", SettingStatus.REJECTED_RANGE, "cap: expected a number, got 'high'"),
    ("ACTUATOR_MODEL", 1, SettingStatus.REJECTED_UNKNOWN, "ACTUATOR_MODEL is not the control law's"),
    (99, 1.0, SettingStatus.REJECTED_UNKNOWN, "unknown setting 99"),
])
def test_bad_values_are_rejected_with_a_reason(key, value, status, reason):
    buf = SettingsBuffer(VssSettings())
    answer = buf.stage(key, value)
    assert answer.status == status
    assert answer.reason.startswith(reason)
    assert not answer.ok
    assert buf.staged == {}


def test_dbc_names_and_fields_stage():
    buf = SettingsBuffer(VssSettings())
    assert buf.stage("CAP", 0.9).status == SettingStatus.STAGED
    assert buf.stage("zeta_q", 0.15).status == SettingStatus.STAGED
    assert buf.stage("stick_delay_s", 0.1).status == SettingStatus.STAGED
    assert buf.stage("PCH", 0.0).status == SettingStatus.STAGED        # booleans as 0 / 1 frames
    answer, new = buf.commit()
    assert answer.status == SettingStatus.APPLIED
    assert (new.cap, new.zeta_q, new.stick_delay_s, new.pch) == (0.9, 0.15, 0.1, False)
    assert buf.current == new


def test_a_transaction_with_a_rejected_value_applies_nothing():
    buf = SettingsBuffer(VssSettings())
    buf.stage("CAP", 0.9)
    buf.stage("ZETA_Q", 7.0)                 # rejected
    buf.stage("OMEGA_P", 2.0)
    answer, new = buf.commit()
    assert answer.status == SettingStatus.REJECTED_RANGE
    assert "transaction not applied: zeta_q" in answer.reason
    assert new is None and buf.current == VssSettings()
    # the stage is cleared: the next transaction starts fresh
    buf.stage("CAP", 0.25)
    answer, new = buf.commit()
    assert answer.status == SettingStatus.APPLIED and new.cap == 0.25 and new.omega_p_rad_s == 1.35


def test_a_servo_setting_in_the_same_transaction_does_not_spoil_it():
    buf = SettingsBuffer(VssSettings())
    buf.stage("CAP", 0.9)
    assert buf.stage("ACTUATOR_MODEL", 1).status == SettingStatus.REJECTED_UNKNOWN
    answer, new = buf.commit()
    assert answer.status == SettingStatus.APPLIED and new.cap == 0.9


def test_commit_without_staged_values_is_a_state_error():
    answer, new = SettingsBuffer(VssSettings()).commit()
    assert answer.status == SettingStatus.REJECTED_STATE and new is None


def test_law_rejects_a_combination_it_cannot_realise():
    law = ControlLaw(ControlParams(stick=StickParams(max_delay_s=0.2)), TRIM)
    assert law.stage("STICK_DELAY", 0.3).status == SettingStatus.STAGED   # within the field's range
    answer = law.commit()
    assert answer.status == SettingStatus.REJECTED_RANGE
    assert "stick_delay_s: expected <= stick.max_delay_s (0.2), got 0.3" in answer.reason
    assert law.settings.stick_delay_s == 0.0


def test_committed_settings_apply_at_the_next_step():
    law = ControlLaw(ControlParams(), TRIM)
    x = LawInputs(tas_m_s=110.0, alt_m=4000.0)
    law.reset(x)
    _, d = law.step(x, 1e-3)
    assert d["settings_applied"] is False
    answer = law.apply_settings(cap=0.9, zeta_q=0.15)
    assert answer.status == SettingStatus.APPLIED
    assert law.settings.cap == 0.9                       # committed
    assert law.coefficients.settings.cap == 0.45         # not yet in force
    _, d = law.step(x, 1e-3)
    assert d["settings_applied"] is True
    assert law.coefficients.settings.cap == 0.9
    assert law.apply_settings(cap=0.9, zeta_q=9.0).status == SettingStatus.REJECTED_RANGE
    assert law.settings.zeta_q == 0.15


def test_a_dbc_id_is_not_a_key_of_the_core():
    """The numbers are the DBC's: the controller node translates an id to its name; the core
    answers a bare number as an unknown setting."""
    answer = SettingsBuffer(VssSettings()).stage(2, 0.15)
    assert answer.status == SettingStatus.REJECTED_UNKNOWN and answer.reason.startswith("unknown setting 2")


def test_names_match_the_dbc_tables():
    from vsis_hil.protocol.contract import default_contract

    c = default_contract()
    assert list(SettingStatus.__members__) == list(c.AckStatus.__members__)
    # every setting of the DBC is the law's, except the servos' actuator-model switch
    assert set(c.SettingId.__members__) - set(SETTING_FIELDS) == {"ACTUATOR_MODEL", "COMMIT"}
    assert set(SETTING_FIELDS) <= set(c.SettingId.__members__)
    assert FOREIGN_SETTINGS == ("ACTUATOR_MODEL",)
