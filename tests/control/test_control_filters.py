"""Sensor-conditioning filters and the INDI synchronisation of omega_dot_0 and delta_0."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vsis_hil.control.filters import group_delay_s, low_pass_1, low_pass_2
from vsis_hil.control.law import ControlLaw, LawInputs
from vsis_hil.control.params import ControlParams, TrimInfo

DT = 1e-3


def run_filter(f, u: np.ndarray) -> np.ndarray:
    """Filter ``u`` (shape (n, channels)) sample by sample."""
    state = f.init(u[0])
    out = np.empty_like(u)
    for k in range(u.shape[0]):
        out[k], state = f.step(state, u[k])
    return out


def phase_delay_s(x: np.ndarray, y: np.ndarray, omega: float, dt: float) -> float:
    """Delay of ``y`` behind ``x`` at the frequency ``omega`` of a sine, from their phases, s."""
    e = np.exp(-1j * omega * np.arange(x.size) * dt)
    return float(np.angle(np.dot(x, e) / np.dot(y, e)) / omega)


def test_second_order_design_matches_continuous_at_its_frequency():
    f = low_pass_2(20.0, 1.0, DT, n_channels=3)
    h = f.frequency_response([1e-6, 20.0])
    # prewarped Tustin: exact at DC and at omega (|H| = 1/(2 zeta) = 0.5, phase -90 deg)
    assert_allclose(np.abs(h[0]), 1.0, rtol=1e-12)
    assert_allclose(np.abs(h[1]), 0.5, rtol=1e-9)
    assert_allclose(np.angle(h[1]), -math.pi / 2, atol=1e-9)
    # low-frequency delay 2 zeta / omega
    assert_allclose(group_delay_s(f), 0.1, rtol=1e-3)


def test_first_order_per_channel_cutoffs_and_delay():
    f = low_pass_1([40.0, 10.0], DT)
    h = f.frequency_response([40.0, 10.0])
    assert_allclose(np.abs(h[0, 0]), 1 / math.sqrt(2), rtol=1e-9)
    assert_allclose(np.abs(h[1, 1]), 1 / math.sqrt(2), rtol=1e-9)
    assert_allclose(group_delay_s(f), [1 / 40.0, 1 / 10.0], rtol=1e-3)


def test_step_response_follows_the_continuous_filter():
    f = low_pass_2(20.0, 1.0, DT, n_channels=1)
    n = 600
    y = run_filter(f, np.vstack([np.zeros((1, 1)), np.ones((n - 1, 1))]))[:, 0]
    t = np.arange(n - 1) * DT
    exact = 1.0 - (1.0 + 20.0 * t) * np.exp(-20.0 * t)  # critically damped step response
    # Tustin treats the step as a ramp over the first sample: half a sample of time shift
    assert np.max(np.abs(y[1:] - exact)) < 0.01


def test_channels_are_independent_and_init_is_steady():
    f = low_pass_2(20.0, 1.0, DT, n_channels=4)
    u0 = np.array([1.0, -2.0, 0.5, 3.0])
    state = f.init(u0)
    y, new = f.step(state, u0)
    assert_allclose(y, u0, rtol=1e-12)
    for a, b in zip(state, new):
        assert_allclose(a, b, rtol=1e-12, atol=1e-15)
    rng = np.random.default_rng(3)
    u = rng.standard_normal((300, 4))
    all_at_once = run_filter(f, u)
    one = low_pass_2(20.0, 1.0, DT, n_channels=1)
    for ch in range(4):
        assert_allclose(all_at_once[:, ch], run_filter(one, u[:, ch:ch + 1])[:, 0], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("bad", [dict(omega_rad_s=0.0, zeta=1.0), dict(omega_rad_s=20.0, zeta=-1.0),
                                 dict(omega_rad_s=4000.0, zeta=1.0)])
def test_bad_designs_are_refused(bad):
    with pytest.raises(ValueError):
        low_pass_2(dt_s=DT, n_channels=1, **bad)


def test_law_synchronises_angular_acceleration_and_deflection():
    """omega_dot_0 and delta_0 are equally delayed inside the law.

    The input is a surface chirp and the "aircraft" a pure effectiveness, q_dot = B * de: then
    the filtered pair must keep that relation at every sample (any unequal delay would show as a
    residual), and each is delayed behind its raw signal by the same 0.1 s (2 zeta / omega).
    """
    law = ControlLaw(ControlParams(), TrimInfo(tas_m_s=110.0, alt_m=4000.0, k_theta=10.0, t_theta2_s=0.8))
    b_q, b_p = -10.0, -20.0
    n = 20000
    t = np.arange(n) * DT
    de = 0.01 * np.sin(2 * math.pi * (0.05 * t + 0.05 * t * t))   # chirp 0.3 .. 13 rad/s
    da = 0.01 * np.sin(1.0 * t)                                  # 1 rad/s: phase delay 0.09997 s
    law.reset(LawInputs(tas_m_s=110.0, alt_m=4000.0))
    rows = []
    for k in range(n):
        x = LawInputs(tas_m_s=110.0, alt_m=4000.0, de_rad=de[k], da_rad=da[k],
                      q_dot_rad_s2=b_q * de[k], p_dot_rad_s2=b_p * da[k])
        _, d = law.step(x, DT)
        rows.append((d["q_dot0"], d["de0_rad"], d["p_dot0"], d["da0_rad"]))
    q_dot0, de0, p_dot0, da0 = np.array(rows).T
    assert_allclose(q_dot0, b_q * de0, rtol=0, atol=1e-12)
    assert_allclose(p_dot0, b_p * da0, rtol=0, atol=1e-12)
    settled = slice(n - 6284 * 3, n)  # three whole periods after the start transient
    delay_accel = phase_delay_s(b_p * da[settled], p_dot0[settled], 1.0, DT)
    delay_defl = phase_delay_s(da[settled], da0[settled], 1.0, DT)
    assert delay_accel == pytest.approx(delay_defl, abs=1e-9)
    assert delay_defl == pytest.approx(2 * math.atan(1.0 / 20.0), abs=2e-4)
