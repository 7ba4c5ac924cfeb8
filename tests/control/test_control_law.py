"""The law's stages on synthetic inputs: eq. 11, 2-axis allocation, inverse caching, engage
awareness, PCH, anti-windup, stick shaping, CAPR, configuration errors."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vsis_hil.control.capr import CaprModel
from vsis_hil.control.law import ControlLaw, LawInputs
from vsis_hil.control.model import AircraftModel, isa_density, model_params_from_coefficient_file
from vsis_hil.control.params import (STICK_DEVICES, AircraftModelParams, ControlParams, IndiParams, ModelMismatch,
                                     StickParams, TrimInfo, VssSettings)
from vsis_hil.errors import ConfigError
from vsis_hil.schema import from_dict

DT = 1e-3
TRIM = TrimInfo(tas_m_s=110.0, alt_m=4000.0, de_rad=-0.0116, theta_rad=0.059, k_theta=10.08, t_theta2_s=0.8075)
LEVEL = dict(tas_m_s=110.0, alt_m=4000.0, theta_rad=0.059, alpha_rad=0.059, nz_g=1.0, de_rad=-0.0116)


def law_at(params: ControlParams | None = None, **x) -> tuple[ControlLaw, LawInputs]:
    # no engage fade: these tests look at the law's first engaged steps
    params = params or ControlParams()
    params = replace(params, indi=replace(params.indi, engage_fade_s=0.0))
    law = ControlLaw(params, TRIM)
    inputs = LawInputs(**(LEVEL | x))
    law.reset(inputs)
    return law, inputs


def mc_and_j(params: ControlParams, qbar: float) -> tuple[np.ndarray, np.ndarray]:
    m = AircraftModel.from_params(params.model)
    return m.mc(qbar), m.j


def accel_error(d: dict) -> np.ndarray:
    return np.array([d["nu_p"] - d["p_dot0"], d["nu_q"] - d["q_dot0"], d["nu_r"] - d["r_dot0"]])


def test_indi_increment_is_eq_11():
    """u = Mc^-1 J (nu - omega_dot_0) + delta_0 with the controller model at the measured qbar."""
    law, x = law_at(q_dot_rad_s2=0.05, p_dot_rad_s2=-0.1, r_dot_rad_s2=0.02, da_rad=0.01, dr_rad=-0.003)
    cmd, d = law.step(replace(x, servo_active=True, stick_pitch=5.0, stick_roll=-3.0, hands_on=True), DT)
    mc, j = mc_and_j(ControlParams(), d["qbar_alloc_pa"])
    du = np.linalg.solve(mc, j @ accel_error(d))
    assert_allclose([d["du_a_rad"], d["du_e_rad"], d["du_r_rad"]], du, rtol=1e-12, atol=1e-15)
    assert_allclose([cmd.da_cmd_rad, cmd.de_cmd_rad, cmd.dr_cmd_rad],
                    du + [d["da0_rad"], d["de0_rad"], d["dr0_rad"]], rtol=1e-12, atol=1e-15)
    assert d["qbar_pa"] == pytest.approx(0.5 * isa_density(4000.0) * 110.0 ** 2, rel=1e-12)


def test_two_axis_allocation_delivers_roll_and_pitch_and_holds_the_rudder():
    params = ControlParams(indi=IndiParams(rudder_servo=False))
    law, x = law_at(params, q_dot_rad_s2=0.05, p_dot_rad_s2=-0.1, dr_rad=-0.003)
    cmd, d = law.step(replace(x, servo_active=True, stick_pitch=5.0, stick_roll=-3.0, hands_on=True), DT)
    mc, j = mc_and_j(params, d["qbar_alloc_pa"])
    b = np.linalg.solve(j, mc)
    du = np.array([d["du_a_rad"], d["du_e_rad"]])
    assert_allclose(b[:2, :2] @ du, accel_error(d)[:2], rtol=1e-12, atol=1e-15)
    assert d["du_r_rad"] == 0.0
    assert cmd.dr_cmd_rad == d["dr0_rad"]


def test_inverse_is_recomputed_only_past_the_threshold():
    law, x = law_at()
    allocs = []
    for k in range(30000):                      # 110 -> 121 m/s: qbar up 21 %
        tas = 110.0 + 11.0 * k / 30000
        law.step(replace(x, tas_m_s=tas), DT)
        allocs.append(law.state.alloc)
    distinct = {id(a) for a in allocs}
    # 1 % steps over ln(1.21)/ln(1.01) = 19.2 : one recompute per percent, not per tick
    assert 18 <= len(distinct) <= 21
    qbars = sorted(a.qbar_pa for a in {id(a): a for a in allocs}.values())
    assert np.all(np.diff(qbars) / qbars[:-1] <= 0.0101)


def test_mismatch_factors_scale_the_controller_model():
    nominal = AircraftModel.from_params(AircraftModelParams())
    mm = ModelMismatch(ixx=1.08, iyy=1.35, izz=1.24, ixz=1.27, cm_de=0.8, cl_da=1.2, cn_dr=0.9)
    off = AircraftModel.from_params(AircraftModelParams(mismatch=mm))
    assert_allclose(np.diag(off.j) / np.diag(nominal.j), [1.08, 1.35, 1.24])
    assert off.j[0, 2] / nominal.j[0, 2] == pytest.approx(1.27)
    ratio = off.mc_per_qbar / np.where(nominal.mc_per_qbar == 0, 1, nominal.mc_per_qbar)
    assert_allclose(ratio[[1, 0, 2], [1, 0, 2]], [0.8, 1.2, 0.9])
    assert ratio[0, 2] == pytest.approx(1.0) and ratio[2, 0] == pytest.approx(1.0)


def test_controller_model_reads_the_plants_coefficient_file():
    assert model_params_from_coefficient_file("citation2") == AircraftModelParams()
    other = model_params_from_coefficient_file("ce500_landing", mass_kg=5000.0)
    assert other.mass_kg == 5000.0 and other != AircraftModelParams(mass_kg=5000.0)


def test_bad_coefficient_file_names_itself(tmp_path):
    bad = tmp_path / "broken.yaml"
    bad.write_text("aircraft: {wing_area_m2: 30}\n")
    with pytest.raises(ConfigError, match=r"broken.yaml:aircraft.chord_m: expected a number, got None"):
        model_params_from_coefficient_file(bad)


def test_not_engaged_tracks_the_aircraft_with_zero_increments():
    law, x = law_at()
    moving = replace(x, theta_rad=0.08, q_rad_s=0.02, phi_rad=0.1, p_rad_s=0.05, de_rad=-0.02,
                     da_rad=0.01, stick_pitch=8.0, hands_on=True)
    for _ in range(400):
        cmd, d = law.step(moving, DT)
    assert (cmd.de_cmd_rad, cmd.da_cmd_rad, cmd.dr_cmd_rad) == (-0.02, 0.01, 0.0)   # the surfaces
    assert d["engaged"] is False
    assert d["theta_ref_rad"] == pytest.approx(0.08, abs=1e-4)
    assert d["theta_dot_ref_rad_s"] == pytest.approx(d["theta_dot_rad_s"], abs=1e-12)
    assert d["phi_dot_ref_rad_s"] == pytest.approx(d["phi_dot_rad_s"], abs=1e-12)
    assert d["int_theta"] == d["int_phi"] == d["int_beta"] == 0.0


IDEAL = dict(pch_actuator_tau_s=0.0, pch_delay_s=0.0)


def test_hedge_is_zero_when_the_servo_achieves_the_command_and_measures_a_stuck_one():
    # an instantaneous actuator model: the hedge compares with the previous command itself
    p = ControlParams()
    law, x = law_at(replace(p, indi=replace(p.indi, **IDEAL)))
    active = replace(x, servo_active=True, hands_on=True, stick_pitch=10.0)
    cmd, _ = law.step(active, DT)
    # the servo achieved last tick's command: nothing to hedge
    cmd2, d = law.step(replace(active, de_rad=cmd.de_cmd_rad, da_rad=cmd.da_cmd_rad, dr_rad=cmd.dr_cmd_rad), DT)
    assert max(abs(d["nu_h_p"]), abs(d["nu_h_q"]), abs(d["nu_h_r"])) < 1e-15
    # the elevator stays where it was: the hedge is B (u_cmd - delta)
    _, d = law.step(replace(active, de_rad=cmd.de_cmd_rad, da_rad=cmd2.da_cmd_rad, dr_rad=cmd2.dr_cmd_rad), DT)
    mc, j = mc_and_j(ControlParams(), d["qbar_alloc_pa"])
    b = np.linalg.solve(j, mc)
    assert_allclose([d["nu_h_p"], d["nu_h_q"], d["nu_h_r"]], b @ [0.0, cmd2.de_cmd_rad - cmd.de_cmd_rad, 0.0],
                    rtol=1e-12, atol=1e-15)
    assert d["nu_h_q"] != 0.0


def test_integrators_freeze_while_the_actuator_saturates():
    law, x = law_at()
    active = replace(x, servo_active=True, hands_on=True, theta_rad=0.05, phi_rad=0.02)
    for _ in range(100):
        _, d = law.step(active, DT)
    i_theta, i_phi = d["int_theta"], d["int_phi"]
    assert i_theta != 0.0 and i_phi != 0.0
    for _ in range(100):
        _, d = law.step(replace(active, sat_de=True), DT)
    assert d["int_theta"] == i_theta          # elevator saturated: pitch integrator frozen
    assert d["int_phi"] != i_phi              # roll integrator still runs


def test_stick_is_normalised_gated_by_hands_on_and_delayed():
    params = ControlParams(settings=VssSettings(stick_delay_s=0.05), stick=StickParams(feel="travel"))
    law, x = law_at(params)
    seen = []
    for k in range(100):
        _, d = law.step(replace(x, stick_pitch=40.0 if k >= 10 else 0.0, stick_roll=-5.0, hands_on=k < 80), DT)
        seen.append((d["stick_pitch_norm"], d["u_req_q_rad"], d["u_req_p_rad_s"]))
    norm, u_q, u_p = np.array(seen).T
    assert norm[10] == 1.0                    # 40 deg clipped to full travel (20 deg)
    assert u_q[59] == 0.0 and u_q[60] == pytest.approx(0.0125)    # 50 samples of delay
    assert u_p[49] == 0.0 and u_p[50] == pytest.approx(0.65 * -0.25)
    assert norm[80] == 0.0                    # hands off: no request


def test_force_stick_reads_the_feel_systems_force():
    """feel: force (the default sidestick: breakout 1 N, 1 N/deg pitch and 0.75 N/deg roll, 20 deg
    to the stops; Kq per 2.5 N, Kp per the 15 N beyond the breakout at the roll stop): the law reads
    a deflection as the stick force beyond the breakout, per force unit, and the stop caps it."""
    sp = StickParams()
    assert (sp.feel, sp.pitch_breakout_n, sp.pitch_gradient_n, sp.pitch_full_travel) == ("force", 1.0, 1.0, 20.0)
    assert sp.stop_force_n("pitch") == 21.0 and sp.force_unit_n("roll") == 15.0
    law, x = law_at(ControlParams())
    cases = [(0.0, 0.0, 0.0, 0.0), (4.0, 4.0, 4.0 / 2.5, 0.75 * 4 / 15),
             (-4.0, -4.0, -4.0 / 2.5, -0.75 * 4 / 15),
             (40.0, 25.0, 20 / 2.5, 1.0)]          # beyond the stops: the stop force
    for pitch, roll, want_q, want_p in cases:
        _, d = law.step(replace(x, stick_pitch=pitch, stick_roll=roll, hands_on=True), DT)
        assert d["stick_pitch_norm"] == pytest.approx(want_q, rel=1e-12, abs=1e-15)
        assert d["u_req_q_rad"] == pytest.approx(0.0125 * want_q, rel=1e-12, abs=1e-15)
        assert d["u_req_p_rad_s"] == pytest.approx(0.65 * want_p, rel=1e-12, abs=1e-15)


def test_column_and_wheel_preset_values():
    """The aircraft's column and wheel (assumptions) beside the simulator's sidestick."""
    col = StickParams(**STICK_DEVICES["column_wheel"])
    assert col.stop_force_n("pitch") == pytest.approx(9.0 + 9.0 * 15.0)
    assert col.stop_force_n("roll") == pytest.approx(4.5 + 1.5 * 30.0)
    assert StickParams(**STICK_DEVICES["sidestick"]) == StickParams()
    assert col.shaping("pitch") == pytest.approx((9.0 / 2.5, 15.0))
    assert col.shaping("roll") == pytest.approx((1.5 / 45.0, 30.0))
    assert StickParams(feel="travel").shaping("pitch") == pytest.approx((1 / 20.0, 20.0))


def test_capr_mode_runs_the_reference_alone():
    params = ControlParams(settings=VssSettings(capr_mode=True))
    law, x = law_at(params)
    capr = CaprModel(params, TRIM)
    capr.reset(LEVEL["theta_rad"], 0.0)
    for k in range(500):
        stick = 10.0 if k > 50 else 0.0
        cmd, d = law.step(replace(x, servo_active=True, stick_pitch=stick, hands_on=True), DT)
        out = capr.step(stick, 0.0, True)
    assert d["engaged"] is False and cmd.de_cmd_rad == x.de_rad
    assert d["theta_dot_ref_rad_s"] == pytest.approx(out.theta_dot_rad_s, rel=1e-12)
    assert d["theta_ref_rad"] == pytest.approx(out.theta_rad, rel=1e-12)
    assert out.theta_dot_rad_s > 0.005       # aft stick, nose up


@pytest.mark.parametrize("data, message", [
    ({"filters": {"accel_omega_rad_s": -20}}, "control.filters.accel_omega_rad_s: expected > 0, got -20.0"),
    ({"settings": {"cap": 20}}, "control.settings.cap: expected <= 10.0, got 20.0"),
    ({"stick": {"unit": "inch"}}, "control.stick.unit: expected one of 'deg', 'rad', 'normalised', got 'inch'"),
    ({"model": {"mismatch": {"iyy": 0}}}, "control.model.mismatch.iyy: expected > 0, got 0.0"),
    ({"settings": {"stick_delay_s": 0.8}}, "control.settings.stick_delay_s: expected <= stick.max_delay_s (0.5), got 0.8"),
    ({"gain": {}}, "control.gain: unknown key"),
    ({"indi": {"pch_form": "eq13", "pch_feedforward": "hedged"}},
     "control.indi.pch_feedforward: expected unhedged or by_form with pch_form eq13"),
])
def test_configuration_errors_name_the_key(data, message):
    with pytest.raises(ConfigError) as info:
        from_dict(ControlParams, data, "control")
    assert str(info.value).startswith(message)


def test_trim_without_loes_is_refused():
    with pytest.raises(ConfigError, match="reference.k_theta: expected K_theta and T_theta2"):
        ControlLaw(ControlParams(), TrimInfo(tas_m_s=110.0, alt_m=4000.0))
    law = ControlLaw(ControlParams(stick=StickParams()))
    with pytest.raises(ConfigError, match="expected init"):
        law.step(LawInputs(), DT)


def test_equal_factors_on_inertia_and_effectiveness_cancel():
    """Mc^-1 J is unchanged when J and Mc scale alike: the mismatch studies need opposite factors."""
    mm = ModelMismatch(ixx=1.2, iyy=1.2, izz=1.2, ixz=1.2, cl_da=1.2, cl_dr=1.2, cm_de=1.2, cn_da=1.2, cn_dr=1.2)
    nominal, x = law_at()
    scaled, _ = law_at(ControlParams(model=AircraftModelParams(mismatch=mm)))
    x = replace(x, servo_active=True, hands_on=True, stick_pitch=6.0, stick_roll=3.0, q_dot_rad_s2=0.02)
    for _ in range(50):
        a, _ = nominal.step(x, DT)
        b, _ = scaled.step(x, DT)
    assert_allclose(a, b, rtol=1e-12, atol=1e-15)


def _lagging_servo_run(params: ControlParams, n: int = 1500) -> np.ndarray:
    """The law against a servo with the bench's lags (4 ticks, then 13 rad/s) and no aircraft."""
    law, x = law_at(params)
    active = replace(x, servo_active=True, hands_on=True, stick_roll=5.0, stick_pitch=5.0)
    line = [(x.da_rad, x.de_rad)] * 4
    da, de = x.da_rad, x.de_rad
    a = np.exp(-13.0 * DT)
    out = []
    for _ in range(n):
        cmd, _ = law.step(replace(active, da_rad=da, de_rad=de), DT)
        line.append((cmd.da_cmd_rad, cmd.de_cmd_rad))
        ca, ce = line.pop(0)
        da, de = a * da + (1 - a) * ca, a * de + (1 - a) * ce
        out.append((cmd.da_cmd_rad, cmd.de_cmd_rad))
    return np.array(out)


def test_eq13_hedge_compares_the_command_with_the_filtered_deflection():
    """pch_form eq13 (the paper's eq. 13): nu_h = J^-1 Mc (u_k-1 - delta_0), delta_0 the deflection
    through the synchronisation filter. With the servo achieving every command at once the
    actuator-model form (instantaneous model) hedges nothing, eq. 13 hedges the filter's lag."""
    p = ControlParams()
    forms = {}
    for form in ("actuator_model", "eq13"):
        law, x = law_at(replace(p, indi=replace(p.indi, pch_form=form, **IDEAL)))
        active = replace(x, servo_active=True, hands_on=True, stick_pitch=10.0)
        cmd, _ = law.step(active, DT)
        for _ in range(20):
            prev = cmd
            cmd, d = law.step(replace(active, de_rad=cmd.de_cmd_rad, da_rad=cmd.da_cmd_rad, dr_rad=cmd.dr_cmd_rad), DT)
        forms[form] = (prev, d)
    _, d = forms["actuator_model"]
    assert max(abs(d["nu_h_p"]), abs(d["nu_h_q"]), abs(d["nu_h_r"])) < 1e-15
    prev, d = forms["eq13"]
    mc, j = mc_and_j(ControlParams(), d["qbar_alloc_pa"])
    want = np.linalg.solve(j, mc) @ [prev.da_cmd_rad - d["da0_rad"], prev.de_cmd_rad - d["de0_rad"], 0.0]
    assert_allclose([d["nu_h_p"], d["nu_h_q"]], want[:2], rtol=1e-9, atol=1e-15)
    assert abs(d["nu_h_q"]) > 1e-4            # the filter lags the moving elevator


def test_pch_with_a_lagging_servo_does_not_oscillate():
    """PCH compares with the actuator model: no tick-to-tick oscillation against a lagging servo.

    Hedging the raw previous command instead closes a one-tick loop of gain K_phi_ddot = 1.05
    through the acceleration feed-forward: the aileron command then alternates and diverges.
    """
    p = ControlParams()
    good = _lagging_servo_run(p)
    assert np.all(np.isfinite(good))
    assert np.abs(np.diff(good, axis=0)).max() < 1e-3  # rad per tick
    raw = _lagging_servo_run(replace(p, indi=replace(p.indi, **IDEAL)))
    assert np.abs(np.diff(raw[:, 0])).max() > 1e-2 or not np.all(np.isfinite(raw))


def test_eq13_with_a_lagging_servo_stays_bounded():
    """pch_form eq13 against the bench's lagging servo (no aircraft). Eq. 13's hedge holds last
    tick's command itself (delta_0 is filtered and cannot cancel it); subtracted from the
    acceleration fed forward it came back the next tick times -K_ddot, and K_phi_ddot = 1.05 made
    the aileron command alternate and diverge within a second. The hedge moves the reference
    models' states only: the commands stay smooth, and they do not alternate tick by tick."""
    p = ControlParams()
    out = _lagging_servo_run(replace(p, indi=replace(p.indi, pch_form="eq13")), n=3000)
    assert np.all(np.isfinite(out))
    step = np.diff(out, axis=0)
    assert np.abs(step).max() < 1e-3        # rad per tick
    reversals = np.mean(np.sign(step[1:, 0]) != np.sign(step[:-1, 0]))
    assert reversals < 0.05


@pytest.mark.parametrize("form, feedforward, hedged", [
    ("eq13", "by_form", False), ("actuator_model", "by_form", True), ("actuator_model", "unhedged", False)])
def test_where_the_hedge_enters_the_reference_model(form, feedforward, hedged):
    """The same inputs to a law with PCH on and one with PCH off, the elevator stuck at trim. At
    the first tick with a hedge, a hedged feed-forward lowers the virtual control by
    K_theta_ddot times the hedge at once; an unhedged one (eq13's, Johnson & Calise) leaves this
    tick's virtual control alone and moves the reference states, so the two differ from the next
    tick on."""
    p = ControlParams()
    laws = {}
    for pch in (True, False):
        prm = replace(p, indi=replace(p.indi, pch_form=form, pch_feedforward=feedforward),
                      settings=replace(p.settings, pch=pch))
        laws[pch] = law_at(prm)
    first = None
    for k in range(20):
        d = {}
        for pch, (law, x) in laws.items():
            _, d[pch] = law.step(replace(x, servo_active=True, hands_on=True, stick_pitch=10.0), DT)
        if first is None and abs(d[True]["nu_h_q"]) > 1e-6:
            first = k
            h = d[True]["nu_h_q"]                       # level flight: the Euler hedge is nu_h_q
            diff = d[True]["nu_theta"] - d[False]["nu_theta"]
            want = -p.gains.k_theta_ddot * h if hedged else 0.0
            assert diff == pytest.approx(want, rel=1e-9, abs=1e-12)
        elif first is not None and k == first + 1 and not hedged:
            # the states moved by about dt times the hedge: the rate error and the attitude's
            # next sample carry it into the virtual control
            assert abs(d[True]["nu_theta"] - d[False]["nu_theta"]) > 1e-3 * abs(h)
    assert first is not None
