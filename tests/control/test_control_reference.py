"""Reference models (eq. 14-17): CAP by its definition, exact discretisation, hedge, bumpless rebase."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import signal

from vsis_hil.control.reference import cap_coefficients, cap_model, rebase, roll_model, track
from vsis_hil.errors import ConfigError

DT = 1e-3
V = 110.0
G = 9.80665
K_THETA, T2 = 10.08, 0.8075


def simulate(model, u: np.ndarray, h: np.ndarray | None = None, state=(0.0, 0.0, 0.0)):
    h = np.zeros_like(u) if h is None else h
    out = np.empty((u.size, 3))
    for k in range(u.size):
        out[k], state = model.step(state, u[k], h[k])
    return out, state


@pytest.mark.parametrize("cap, zeta", [(0.9, 0.15), (0.45, 0.5), (0.25, 1.0)])
def test_cap_model_has_the_requested_cap_and_damping(cap, zeta):
    """CAP = theta_ddot(0) / n_z,ss for a step of requested input; n_z,ss = V q_ss / g."""
    m = cap_model(cap, zeta, K_THETA, T2, V, DT)
    out, _ = simulate(m, np.full(40000, 0.01))
    theta_ddot_0 = out[0, 2]
    q_ss = out[-1, 1]
    assert q_ss == pytest.approx(0.01 * m.steady_rate_gain(), rel=1e-6)
    assert theta_ddot_0 / (V * q_ss / G) == pytest.approx(cap, rel=1e-6)
    poles = np.roots([1, m.d1, m.d0])
    wn = abs(poles[0])
    assert -poles[0].real / wn == pytest.approx(zeta, rel=1e-9)
    assert wn ** 2 == pytest.approx(cap * V / (G * T2), rel=1e-9)      # omega_sp^2 = CAP n/alpha


def test_discretisation_is_exact_for_a_held_input():
    m = cap_model(0.45, 0.25, K_THETA, T2, V, DT)
    n = 3000
    u = np.full(n, 0.01)
    out, _ = simulate(m, u)
    a1, a2, b1, b2 = cap_coefficients(0.45, 0.25, K_THETA, T2, V)
    t = np.arange(n) * DT
    _, q = signal.step(signal.TransferFunction([a1, a2], [1, b1, b2]), T=t)
    _, theta = signal.step(signal.TransferFunction([a1, a2], [1, b1, b2, 0]), T=t)
    assert_allclose(out[:, 1], 0.01 * q, rtol=0, atol=1e-10)
    assert_allclose(out[:, 0], 0.01 * theta, rtol=0, atol=1e-10)


def test_roll_model_defaults_are_unit_gain_critically_damped():
    m = roll_model(1.35, 1.0, DT)
    out, _ = simulate(m, np.full(20000, 0.2))
    assert out[-1, 1] == pytest.approx(0.2, rel=1e-9)
    assert np.all(np.diff(out[:, 1]) >= -1e-15)       # zeta 1: no overshoot
    assert out[0, 2] == 0.0                           # strictly proper: no acceleration step


def test_hedge_slows_the_reference():
    """A constant hedge is acceleration the aircraft did not get: the reference rate falls behind."""
    m = cap_model(0.45, 0.5, K_THETA, T2, V, DT)
    u = np.full(3000, 0.01)
    free, _ = simulate(m, u)
    hedged, _ = simulate(m, u, np.full(3000, 0.02))
    assert hedged[-1, 1] < free[-1, 1]
    assert hedged[0, 2] == pytest.approx(free[0, 2] - 0.02, abs=1e-15)


def test_track_gives_the_requested_outputs():
    m = cap_model(0.45, 0.5, K_THETA, T2, V, DT)
    s = track(m, 0.05, 0.01, -0.02, u=0.003, h=0.001)
    assert m.outputs(s, 0.003, 0.001) == pytest.approx((0.05, 0.01, -0.02), abs=1e-15)


def test_rebase_keeps_attitude_rate_and_acceleration_continuous():
    old = cap_model(0.9, 0.15, K_THETA, T2, V, DT)
    new = cap_model(0.25, 1.0, K_THETA, T2, V, DT)
    out, s = simulate(old, np.full(700, 0.01))
    before = old.outputs(s, 0.01, 0.0)
    s2 = rebase(old, new, s, 0.01, 0.02, 0.0, 0.004)     # gain doubled and a hedge switched on
    assert new.outputs(s2, 0.02, 0.004) == pytest.approx(before, abs=1e-15)


@pytest.mark.parametrize("bad", [dict(cap=-0.1), dict(zeta=0.0)])
def test_unstable_models_are_refused(bad):
    kw = dict(cap=0.45, zeta=0.5) | bad
    with pytest.raises(ConfigError, match="stable"):
        cap_model(kw["cap"], kw["zeta"], K_THETA, T2, V, DT)
