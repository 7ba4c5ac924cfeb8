"""The paper's scenarios beyond the trimmed rate-of-climb task: the bank-capture roll task and the
mistrim, and the measures that go with them (the roll tracking measure of an idle reference)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vsis_hil.bench.metrics import IDLE_REFERENCE_RAD_S, TIME_BASE, compute_metrics, request_ratio, series_from_mcap
from vsis_hil.bench.run import run_bench
from vsis_hil.config import load_config
from vsis_hil.errors import ConfigError
from vsis_hil.hq.batch import run_batch
from vsis_hil.schema import merge
from vsis_hil.task import RocTaskParams

SHORT = {"scenario": {"duration_s": 14.0, "task": {"start_s": 3.0, "switch_s": 5.0},
                      "engage": {"sp_triggers_s": 0.2, "exp_triggers_s": 0.3, "hands_off_s": 0.5, "hands_on_s": 0.7}}}
#: the roll task with its 10 s captures: one to the right, one reversal to the left
BANK = merge(SHORT, {"scenario": {"duration_s": 23.0, "task": {"switch_s": 10.0}}})


def test_bank_task_commands_alternate_and_leave_the_rate_of_climb_at_zero():
    task = RocTaskParams(kind="bank", start_s=5.0, switch_s=10.0, bank_deg=30.0)
    assert task.bank_command_rad(4.9) == 0.0 and not task.active(4.9)
    assert task.bank_command_rad(5.0) == pytest.approx(math.radians(30.0))
    assert task.bank_command_rad(15.0) == pytest.approx(math.radians(-30.0))
    assert task.bank_command_rad(25.0) == pytest.approx(math.radians(30.0))
    assert all(task.command_m_s(t) == 0.0 for t in (0.0, 5.0, 15.0))
    roc = RocTaskParams()
    assert roc.bank_command_rad(20.0) == 0.0 and roc.command_m_s(5.0) > 0
    assert RocTaskParams(kind="bank", first="descent").bank_command_rad(5.0) < 0


def test_bad_task_kind_names_the_key():
    with pytest.raises(ConfigError, match=r"kind"):
        load_config(overrides={"scenario": {"task": {"kind": "loop"}}})
    with pytest.raises(ConfigError, match=r"bank_deg"):
        load_config(overrides={"scenario": {"task": {"kind": "bank", "bank_deg": 90.0}}})


def _series(n=2000, dt=0.01, phi_ref=None, phi=None):
    t = np.arange(n) * dt
    z = np.zeros(n)
    phi_ref = z if phi_ref is None else phi_ref
    phi = z if phi is None else phi
    phi_dot_ref = np.gradient(phi_ref, dt)
    truth = {"t_s": t, "roc_m_s": z, "theta_rad": z, "phi_rad": phi, "q_rad_s": z, "p_rad_s": np.gradient(phi, dt),
             "r_rad_s": z, "beta_rad": z, "alt_m": z + 4000, "tas_m_s": z + 110, "de_rad": z, "da_rad": z}
    ctrl = {"t_s": t, "servo_active": z + 1, "theta_ref_rad": z, "phi_ref_rad": phi_ref, "theta_dot_ref_rad_s": z,
            "phi_dot_ref_rad_s": phi_dot_ref, "u_req_q_rad": z, "u_req_p_rad_s": z, "stick_pitch_deg": z,
            "stick_roll_deg": z, "de_req_rad": z, "da_req_rad": z, "de_cmd_rad": z, "da_cmd_rad": z}
    servo = {"t_s": t, "de_saturated": z, "da_saturated": z}
    return {"/plant/truth": truth, "/diag/controller": ctrl, "/diag/servo": servo}, t


def test_roll_tracking_of_an_idle_reference_is_the_bank_error_not_a_ratio():
    """Wings level (reference idle) with a 1 deg bank wander: the normalised RMS is null (it would
    divide by the reference's noise), the attitude error RMS is the wander's, 1/sqrt(2) deg."""
    n, dt = 2000, 0.01
    t = np.arange(n) * dt
    series, _ = _series(n, dt, phi=np.radians(1.0) * np.sin(2 * math.pi * 0.2 * t))
    m = compute_metrics(series, [], task=RocTaskParams(start_s=0.0), trim_de_rad=0.0, trim_da_rad=0.0)
    roll = m["tracking"]["roll"]
    assert roll["reference_idle"] is True and roll["nrms"] is None
    assert roll["attitude_rms_deg"] == pytest.approx(1 / math.sqrt(2), rel=0.02)
    assert m["time_base"] == TIME_BASE and m["time_base"]["saturation"] == "run"
    assert m["time_base"]["performance_ratio"] == "task"


def test_roll_tracking_of_a_moving_reference_is_normalised():
    n, dt = 2000, 0.01
    t = np.arange(n) * dt
    ref = np.radians(20.0) * np.sin(2 * math.pi * 0.1 * t)
    series, _ = _series(n, dt, phi_ref=ref, phi=0.9 * ref)
    task = RocTaskParams(kind="bank", start_s=0.0, switch_s=5.0, bank_deg=20.0, bank_band_deg=5.0)
    m = compute_metrics(series, [], task=task, trim_de_rad=0.0, trim_da_rad=0.0)
    roll = m["tracking"]["roll"]
    assert roll["reference_idle"] is False and roll["reference_rms_rad_s"] > IDLE_REFERENCE_RAD_S
    assert roll["nrms"] == pytest.approx(0.1, rel=0.02)           # the rate is 0.9 of the reference's
    # performance of the bank task: the bank within 5 deg of the +/-20 deg command, by construction
    cmd = np.array([task.bank_command_rad(x) for x in t])
    expect = np.mean(np.abs(0.9 * ref - cmd) <= math.radians(5.0))
    assert m["performance_ratio"] == pytest.approx(expect, abs=1e-12)
    assert m["task"] == {"kind": "bank", "time_s": pytest.approx(n * dt)}


def test_bank_preset_uses_the_aileron_and_the_rudder():
    """The roll task on the batch path: the pilot captures the bank (performance > 0), the aileron
    moves by degrees, the sideslip controller moves the rudder, the roll stick stays off its stops."""
    cfg = load_config("bank", overrides=BANK)
    assert cfg.scenario.task.kind == "bank" and cfg.rudder_servo
    res = run_batch([cfg], record=("phi_rad", "dr_cmd_rad", "beta_rad"))
    m = res.metrics[0]
    assert m["performance_ratio"] > 0.1
    assert m["increment"]["aileron"]["max_achieved_deg"] > 2.0
    assert m["increment"]["rudder"]["max_achieved_deg"] > 0.05
    assert np.degrees(np.abs(res.records["phi_rad"]).max()) > 15.0
    assert m["stick"]["roll"]["at_stop_frac"] < 0.05


def test_mistrim_shifts_the_elevator_hold_and_its_saturation():
    """Trimmed at 90.5 m/s IAS, flown 10 m/s faster: the servo holds the tab's mistrim (a hinge
    moment at the start), and the elevator saturates longer than trimmed."""
    cfgs = [load_config(overrides=merge(SHORT, {"condition": {"mistrim_ias_m_s": v}})) for v in (0.0, 10.0)]
    res = run_batch(cfgs)
    trimmed, fast = res.worlds
    assert trimmed.trim.he_nm == pytest.approx(0.0, abs=0.5)
    assert fast.trim.ias_m_s == pytest.approx(trimmed.trim.ias_m_s + 10.0, abs=0.05)
    assert fast.trim.he_nm < -10.0
    assert (res.metrics[1]["saturation"]["elevator"]["total_s"]
            >= res.metrics[0]["saturation"]["elevator"]["total_s"])


def test_mistrim_takes_the_elevator_increment_against_the_hold_and_the_ratio_sees_it():
    """The paper's mistrimmed run achieved less than the trimmed one (0.917 against about 1.0 deg,
    section VI) in the direction the servo's held hinge moment opposes: flown 10 m/s fast, the tab's
    hinge moment pushes the trailing edge up, so the servo has less band left to push it down. The
    measure per direction shows it (down, here "up" = positive deflection: at most 70 % of the
    trimmed run's), and the requested/achieved ratio per direction exceeds the ratio of the largest
    request to the largest achievement either way, which sets one direction against the other."""
    cfgs = [load_config(overrides=merge(SHORT, {"condition": {"mistrim_ias_m_s": v}})) for v in (0.0, 10.0)]
    trimmed, fast = (m["increment"]["elevator"] for m in run_batch(cfgs).metrics)
    assert trimmed["achieved_up_deg"] == pytest.approx(-trimmed["achieved_down_deg"], rel=0.15)
    assert fast["achieved_up_deg"] < 0.7 * trimmed["achieved_up_deg"]
    assert fast["achieved_up_deg"] < 0.7 * -fast["achieved_down_deg"]
    for inc in (trimmed, fast):
        assert inc["max_achieved_deg"] == pytest.approx(max(inc["achieved_up_deg"], -inc["achieved_down_deg"]))
        assert inc["max_requested_deg"] == pytest.approx(max(inc["requested_up_deg"], -inc["requested_down_deg"]))
    assert request_ratio(fast) > 1.3 * fast["max_requested_deg"] / fast["max_achieved_deg"]
    assert request_ratio(fast) > 1.15 * request_ratio(trimmed)


@pytest.mark.slow  # an offline bench beside the batch (about 5 s)
def test_bank_task_batch_agrees_with_the_offline_bench(tmp_path):
    """The roll task, node path against the batch path: the three surface commands within 1e-9 rad
    and the measures that share a definition agree."""
    over = merge(BANK, {"deployment": {"mode": "offline", "quantise_offline": False}, "logging": {"raw_frames": False}})
    cfg = load_config("bank", overrides=BANK)
    batch = run_batch([cfg], record=("de_cmd_rad", "da_cmd_rad", "dr_cmd_rad"), record_every=10)
    res = run_bench(load_config("bank", overrides=over), tmp_path, figures=False)
    series, _, _ = series_from_mcap([res.mcap_path], t0_ns=None)
    ct = series["/diag/controller"]
    for k in ("de_cmd_rad", "da_cmd_rad", "dr_cmd_rad"):
        np.testing.assert_allclose(batch.records[k][:, 0], ct[k], rtol=0, atol=1e-9, err_msg=k)
    m, bm = res.summary["metrics"], batch.metrics[0]
    assert m["task"]["kind"] == "bank"
    # the bench samples its 100 Hz log, the batch every tick
    assert bm["performance_ratio"] == pytest.approx(m["performance_ratio"], abs=0.01)
    assert bm["increment"]["aileron"]["max_achieved_deg"] == pytest.approx(
        m["increment"]["aileron"]["max_achieved_deg"], rel=0.01)
