"""Closed loop with the non-linear plant and ideal actuators at 4000 m / 110 m/s, 1 kHz.

Tracking is measured as the RMS error normalised by the reference's peak-to-peak range (NRMSE).
The error relative to the reference's RMS is printed alongside: it is several times larger for the
pitch doublet, because Table 1 feeds forward only K_theta_ddot = 0.70 of the reference acceleration
and a doublet's stick steps are all acceleration (docs/control.md discusses it).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from tests.helpers.control_loop import CONDITIONS, DT, doublet, law_for, make_condition, nrmse, pulse, rms_ratio, run
from vsis_hil.control.params import AircraftModelParams, ControlParams, ModelMismatch, SideslipGains

DEG = math.pi / 180.0
#: 30 deg of bank from a 6 deg (0.3 of full travel) roll-stick pulse: 0.65 * 0.3 rad/s for T s
TURN_PULSE_S = 30 * DEG / (0.65 * 0.3)


@pytest.fixture(scope="module")
def cond():
    return make_condition(4000.0, 110.0)


def pitch_doublet(t: float) -> tuple[float, float]:
    return doublet(t, start_s=1.0, width_s=1.0, amp=10.0), 0.0


def roll_step(t: float) -> tuple[float, float]:
    return 0.0, pulse(t, 1.0, 2.0, 4.0)


@pytest.mark.parametrize("cap, zeta_q", CONDITIONS)
def test_pitch_doublet_follows_the_cap_model(cond, cap, zeta_q):
    log = run(cond, law_for(cond, cap=cap, zeta_q=zeta_q), pitch_doublet, 10.0)
    q, q_ref = log["q"], log["theta_dot_ref"]
    err = nrmse(q, q_ref)
    # the figures print into the captured output: shown with the report of a failure
    print(f"\n  CAP {cap:4.2f} zeta_q {zeta_q:4.2f}: pitch-rate NRMSE {100 * err:.2f} % "
          f"(rms/rms {100 * rms_ratio(q, q_ref):.1f} %), elevator travel {np.ptp(log['de']) / DEG:.2f} deg")
    assert np.ptp(q_ref) > 0.015             # the doublet excites the model (> 0.86 deg/s peak to peak)
    assert err < 0.05
    assert nrmse(log["theta"], log["theta_ref"]) < 0.05


def test_roll_step_follows_the_roll_model(cond):
    log = run(cond, law_for(cond), roll_step, 10.0)
    err = nrmse(log["phi_dot"], log["phi_dot_ref"])
    # the figures print into the captured output: shown with the report of a failure
    print(f"\n  roll step: roll-rate NRMSE {100 * err:.2f} % "
          f"(rms/rms {100 * rms_ratio(log['phi_dot'], log['phi_dot_ref']):.1f} %), "
          f"bank {log['phi'][-1] / DEG:.1f} deg")
    assert err < 0.05
    assert nrmse(log["phi"], log["phi_ref"]) < 0.05
    assert log["phi"][-1] == pytest.approx(0.65 * 0.2 * 2.0, rel=0.05)   # p_ref * duration


def test_turn_entry_keeps_sideslip_below_half_a_degree(cond):
    """Coordinated-turn test of eq. 12's signs: roll into a 30 deg bank, hands off."""
    log = run(cond, law_for(cond), lambda t: (0.0, pulse(t, 1.0, TURN_PULSE_S, 6.0)), 15.0)
    beta_max = np.max(np.abs(log["beta"]))
    phi_end, theta_end = log["phi"][-1], log["theta"][-1]
    r_coordinated = 9.80665 * math.sin(phi_end) * math.cos(theta_end) / 110.0
    # the figures print into the captured output: shown with the report of a failure
    print(f"\n  30 deg turn entry: max |beta| {beta_max / DEG:.3f} deg, bank {phi_end / DEG:.1f} deg, "
          f"yaw rate {log['r'][-1]:.4f} rad/s (coordinated {r_coordinated:.4f})")
    assert abs(phi_end / DEG - 30.0) < 1.5
    assert beta_max < 0.5 * DEG
    assert log["r"][-1] == pytest.approx(r_coordinated, rel=0.1)


def test_sideslip_feedback_with_the_opposite_sign_diverges(cond):
    """The signs derived from the beta-dot kinematics are the stable ones: flipped, as eq. 12 is
    printed for the opposite beta convention, the same turn entry loses coordination."""
    flipped = ControlParams(sideslip=SideslipGains(k_beta=-1.93, k_beta_i=-0.977))
    log = run(cond, law_for(cond, flipped), lambda t: (0.0, pulse(t, 1.0, TURN_PULSE_S, 6.0)), 5.0)
    assert np.max(np.abs(log["beta"])) > 2.0 * DEG


MISMATCHES = {
    # every inertia and control derivative off by 20 %, in the two directions that do not cancel
    # (equal factors on J and Mc cancel in Mc^-1 J and reproduce the nominal law exactly)
    "inertia x0.8, effectiveness x1.2": ModelMismatch(ixx=0.8, iyy=0.8, izz=0.8, ixz=0.8, cl_da=1.2,
                                                      cl_dr=1.2, cm_de=1.2, cn_da=1.2, cn_dr=1.2),
    "inertia x1.2, effectiveness x0.8": ModelMismatch(ixx=1.2, iyy=1.2, izz=1.2, ixz=1.2, cl_da=0.8,
                                                      cl_dr=0.8, cm_de=0.8, cn_da=0.8, cn_dr=0.8),
    # the size of the paper's Citation I / Citation II inertia differences
    "paper's inertia differences": ModelMismatch(ixx=1.08, iyy=1.35, izz=1.24, ixz=1.27),
}


@pytest.mark.parametrize("name", list(MISMATCHES))
def test_tracking_survives_model_mismatch(cond, name):
    """INDI's robustness claim: tracking with a controller model that is off by 20 %."""
    params = ControlParams(model=AircraftModelParams(mismatch=MISMATCHES[name]))
    pitch = run(cond, law_for(cond, params), pitch_doublet, 10.0)
    roll = run(cond, law_for(cond, params), roll_step, 10.0)
    e_pitch = nrmse(pitch["q"], pitch["theta_dot_ref"])
    e_roll = nrmse(roll["phi_dot"], roll["phi_dot_ref"])
    # the figures print into the captured output: shown with the report of a failure
    print(f"\n  mismatch {name}: pitch NRMSE {100 * e_pitch:.2f} %, roll NRMSE {100 * e_roll:.2f} %")
    assert e_pitch < 0.15
    assert e_roll < 0.15


def test_engaging_during_a_manoeuvre_is_bumpless(cond):
    """The safety pilot flies an elevator and aileron input; the servos go active at 3 s while the
    aircraft still pitches and rolls. The command starts at the surfaces and moves on smoothly."""
    manual = lambda t: (-0.01 if 0.5 <= t < 1.5 else 0.0, 0.01 if 0.5 <= t < 1.0 else 0.0, 0.0)
    engage_s = 3.0
    log = run(cond, law_for(cond), lambda t: (0.0, 0.0), 5.0, active=lambda t: t >= engage_s, manual=manual)
    k = int(round(engage_s / DT))
    assert abs(log["q"][k]) > 1e-3 and abs(log["phi"][k]) > 0.5 * DEG     # still manoeuvring
    for surface in ("de", "da", "dr"):
        step = np.diff(log[surface])
        at_engage = abs(step[k - 1])
        later = np.max(np.abs(step[k:k + 1000]))
        assert at_engage <= later, surface
        assert at_engage < 1e-5, surface


def _form(pch_form: str) -> ControlParams:
    p = ControlParams()
    return replace(p, indi=replace(p.indi, pch_form=pch_form))


@pytest.mark.parametrize("pch_form", ["actuator_model", "eq13"])
def test_settings_switch_mid_manoeuvre_is_bumpless(cond, pch_form):
    """Every run-time setting changed at once while the pilot holds pitch and roll stick (PCH
    switched off too: with eq13 the hedge moves only the reference states, so the acceleration fed
    forward is kept continuous)."""
    switch_k = 2500
    answers = []

    def commit(k, t, law):
        if k == switch_k:
            answers.append(law.apply_settings(cap=0.25, zeta_q=1.0, omega_p_rad_s=3.0, zeta_p=0.6,
                                              stick_gain_pitch=0.02, stick_gain_roll=0.4,
                                              stick_delay_s=0.1, pch=False))

    stick = lambda t: (10.0 if t > 1.0 else 0.0, 5.0 if t > 1.5 else 0.0)
    log = run(cond, law_for(cond, _form(pch_form), cap=0.9, zeta_q=0.15), stick, 4.0, on_tick=commit)
    assert answers and answers[0].ok
    for surface in ("de", "da", "dr"):
        step = np.abs(np.diff(log[surface]))
        around = np.concatenate([step[switch_k - 200:switch_k - 1], step[switch_k + 1:switch_k + 200]])
        assert step[switch_k - 1] <= 2.0 * around.max(), surface
        assert step[switch_k - 1] < 1e-4, surface
    # the new model is in force afterwards: critically damped, the rate rises to its new, higher
    # steady value without overshoot (the old zeta 0.15 model oscillated)
    assert np.all(np.diff(log["theta_dot_ref"][switch_k + 200:]) > 0.0)
    assert np.any(np.diff(log["theta_dot_ref"][1000:switch_k]) < 0.0)


@pytest.mark.parametrize("pch_form", ["actuator_model", "eq13"])
def test_pch_slows_the_reference_under_saturation(cond, pch_form):
    """Elevator authority of +-1 deg around trim (the flight test's figure), full-stick doublet at
    CAP 0.25, zeta_q 0.15: with PCH the reference model is hedged by what the elevator could not
    deliver, so it asks for less, the aircraft stays closer to it and saturates for less time.
    Either hedge form (eq13: the command against the filtered deflection, hedging the reference
    states only)."""
    authority = (1.0 * DEG, 5.6 * DEG, 5.0 * DEG)
    stick = lambda t: (doublet(t, start_s=1.0, width_s=1.0, amp=20.0), 0.0)
    results = {}
    for pch in (True, False):
        log = run(cond, law_for(cond, _form(pch_form), cap=0.25, zeta_q=0.15, pch=pch), stick, 10.0,
                  authority_rad=authority)
        saturated = np.abs(log["de_applied"] - cond.trim.inputs.de_rad) >= authority[0] - 1e-12
        results[pch] = dict(ref_peak=np.max(np.abs(log["theta_dot_ref"])), error=nrmse(log["q"], log["theta_dot_ref"]),
                            sat_s=saturated.sum() * DT, asked=np.ptp(log["de"]), log=log, saturated=saturated)
    on, off = results[True], results[False]
    # the figures print into the captured output: shown with the report of a failure
    for name, r in (("on", on), ("off", off)):
        print(f"\n  PCH {name}: reference peak {r['ref_peak'] / DEG:.2f} deg/s, NRMSE {100 * r['error']:.1f} %, "
              f"elevator saturated {r['sat_s']:.2f} s, elevator asked {r['asked'] / DEG:.2f} deg peak to peak")
    assert on["ref_peak"] < 0.8 * off["ref_peak"]
    assert on["error"] < 0.7 * off["error"]
    assert on["sat_s"] < off["sat_s"]
    assert on["asked"] < off["asked"]
    # the actuator-model hedge acts only where the servo falls short: nothing before the doublet;
    # eq. 13 hedges the synchronisation filter's lag as well, here of the sensor noise's increments
    hedge = on["log"]["nu_h_q"]
    saturated_peak = np.max(np.abs(hedge[on["saturated"]]))
    quiet = 1e-9 if pch_form == "actuator_model" else 0.05 * saturated_peak
    print(f"  hedge before the doublet {np.max(np.abs(hedge[:900])):.2e}, while saturated {saturated_peak:.3f} rad/s^2")
    assert np.max(np.abs(hedge[:900])) < quiet
    assert saturated_peak > 0.05
