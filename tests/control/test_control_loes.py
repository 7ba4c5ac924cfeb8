"""LOES fitter: recovery of known systems, the mismatch cost, time-data estimates, the bare Citation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import signal

from vsis_hil.loes import (default_frequencies, estimate_frequency_response, fit_pitch_loes,
                           fit_roll_loes, mismatch_cost, pitch_loes_response, roll_loes_response)

PITCH = dict(k=-9.0, t_theta2_s=0.9, omega_sp_rad_s=2.6, zeta_sp=0.45, tau_s=0.08)
ROLL = dict(k=-8.0, t_r_s=0.6, tau_s=0.05)


def rel_errors(fit, truth: dict) -> dict:
    return {k: abs(getattr(fit, k) / v - 1.0) for k, v in truth.items()}


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_pitch_loes_recovers_second_order_plus_delay_with_noise(seed):
    w = default_frequencies()
    g = pitch_loes_response(w, **PITCH)
    rng = np.random.default_rng(seed)
    # 1 % complex noise: about 0.09 dB and 0.4 deg rms
    noisy = g * (1 + 0.01 * (rng.standard_normal(w.size) + 1j * rng.standard_normal(w.size)) / math.sqrt(2))
    fit = fit_pitch_loes(w, noisy)
    errors = rel_errors(fit, PITCH)
    assert max(errors.values()) < 0.02, errors
    assert fit.cost <= fit.ee_cost
    assert fit.n_points == w.size


def test_pitch_loes_exact_data_is_fitted_exactly():
    w = default_frequencies()
    fit = fit_pitch_loes(w, pitch_loes_response(w, **PITCH))
    for k, v in PITCH.items():
        assert getattr(fit, k) == pytest.approx(v, rel=1e-6)
    assert fit.cost < 1e-10


def test_pitch_loes_with_fixed_delay():
    w = default_frequencies()
    fit = fit_pitch_loes(w, pitch_loes_response(w, **PITCH), tau_s=0.08)
    assert fit.tau_s == 0.08
    assert fit.omega_sp_rad_s == pytest.approx(2.6, rel=1e-6)


@pytest.mark.parametrize("seed", [0, 1])
def test_roll_loes_recovers_first_order_plus_delay_with_noise(seed):
    w = default_frequencies()
    rng = np.random.default_rng(seed)
    noisy = roll_loes_response(w, **ROLL) * (1 + 0.01 * rng.standard_normal(w.size))
    fit = fit_roll_loes(w, noisy)
    errors = rel_errors(fit, ROLL)
    assert max(errors.values()) < 0.02, errors


def test_mismatch_cost_is_morellis_formula():
    data = np.array([1.0 + 0j, 1j, -1.0])
    model = data * np.array([10 ** (1 / 20), np.exp(1j * math.radians(10)), 1.0])
    # point 1: 1 dB; point 2: 10 deg; point 3: nothing -> (20/3)(1 + 0.0175 * 100)
    assert mismatch_cost(model, data) == pytest.approx(20 / 3 * (1 + 0.0175 * 100), rel=1e-12)
    # the phase difference is taken on its principal branch: 350 deg of lag is 10 deg of lead
    assert mismatch_cost(data * np.exp(-1j * math.radians(350)), data) == pytest.approx(
        20 / 3 * 3 * 0.0175 * 100, rel=1e-9)


def test_frequency_response_from_chirp_time_data_then_fit():
    dt = 0.01
    t = np.arange(0, 120, dt)
    u = 0.01 * signal.chirp(t, 0.1 / (2 * math.pi), t[-1], 12 / (2 * math.pi), method="logarithmic")
    sys = signal.TransferFunction(np.polymul([PITCH["k"]], [1, 1 / PITCH["t_theta2_s"]]),
                                  [1, 2 * PITCH["zeta_sp"] * PITCH["omega_sp_rad_s"], PITCH["omega_sp_rad_s"] ** 2])
    nd = int(round(PITCH["tau_s"] / dt))
    _, y, _ = signal.lsim(sys, np.concatenate([np.zeros(nd), u[:-nd]]), t)
    rng = np.random.default_rng(7)
    y = y + 5e-4 * rng.standard_normal(y.size)   # about 2 % of the output's rms
    fr = estimate_frequency_response(u, y, dt, default_frequencies())
    assert fr.coherence.min() > 0.9
    fit = fit_pitch_loes(fr.omega_rad_s, fr.response)
    errors = rel_errors(fit, PITCH)
    assert max(errors.values()) < 0.02, errors


def test_welch_estimate_of_a_random_input():
    dt = 0.01
    rng = np.random.default_rng(11)
    u = signal.lfilter([1.0], [1.0, -0.9], rng.standard_normal(60000))
    _, y, _ = signal.lsim(signal.TransferFunction([ROLL["k"]], [1, 1 / ROLL["t_r_s"]]), u, np.arange(u.size) * dt)
    w = default_frequencies(12, 0.3, 10)
    fr = estimate_frequency_response(u, y, dt, w, method="welch", nperseg=4096)
    assert_allclose(np.abs(fr.response), np.abs(roll_loes_response(w, ROLL["k"], ROLL["t_r_s"])), rtol=0.03)


@pytest.mark.parametrize("bad, match", [
    (dict(omega_rad_s=[1, 2, 3], response=[1, 2, 3]), "at least 6"),
    (dict(omega_rad_s=np.arange(1, 9), response=np.r_[np.ones(7), 0.0]), "non-zero"),
    (dict(omega_rad_s=-np.arange(1, 9), response=np.ones(8)), "> 0"),
    (dict(omega_rad_s=np.arange(1, 9), response=np.ones(7)), "equal length"),
])
def test_bad_data_is_refused(bad, match):
    with pytest.raises(ValueError, match=match):
        fit_pitch_loes(**bad)


def test_bare_citation_pitch_loes_at_4000_m_110_m_s():
    """Report K_theta, T_theta2, omega_sp, zeta_sp, tau of the bare aircraft and check them against
    the plant's own short-period mode and q/delta_e zero (an independent route to the same numbers)."""
    from sim_plant.linearise import bare_airframe_cap, linearise
    from sim_plant.params import PlantParams
    from sim_plant.trim import trim

    from vsis_hil.control.design import bare_pitch_loes, bare_roll_loes

    pp = PlantParams()
    tr = trim(pp, 4000.0, tas_m_s=110.0)
    lin = linearise(pp, tr)
    fit = bare_pitch_loes(pp, tr, lin=lin)
    ref = bare_airframe_cap(lin)
    # the figures print into the captured output: shown with the report of a failure
    print(f"\nbare Citation LOES at 4000 m / 110 m/s (1-10 rad/s): K_theta {fit.k:.3f} rad/s/rad, "
          f"T_theta2 {fit.t_theta2_s:.4f} s, omega_sp {fit.omega_sp_rad_s:.4f} rad/s, "
          f"zeta_sp {fit.zeta_sp:.4f}, tau {fit.tau_s * 1e3:.2f} ms, M {fit.cost:.4f}, "
          f"CAP {fit.cap(tr.tas_m_s):.4f}")
    roll = bare_roll_loes(pp, tr, lin=lin)
    print(f"bare Citation roll LOES (0.5-10 rad/s): T_R {roll.t_r_s:.4f} s, tau {roll.tau_s * 1e3:.2f} ms, "
          f"M {roll.cost:.2f} (Dutch-roll coupling)")
    assert fit.k < 0                                     # trailing edge down pitches nose down
    assert fit.omega_sp_rad_s == pytest.approx(ref["omega_sp_rad_s"], rel=0.01)
    assert fit.zeta_sp == pytest.approx(ref["zeta_sp"], rel=0.01)
    assert fit.t_theta2_s == pytest.approx(ref["t_theta2_s"], rel=0.03)
    assert fit.tau_s < 0.005                             # a bare airframe has no equivalent delay
    assert fit.cost < 1.0
