"""The linearised plant against the TU Delft course's linear model, assembled here from the table."""

from __future__ import annotations


import numpy as np
import pytest

from sim_plant.atmosphere import isa
from sim_plant.linearise import (ASYMMETRIC, SYMMETRIC, bare_airframe_cap, frequency_response, linearise,
                                 modes, q_de_transfer_function)
from sim_plant.trim import trim

# DESIGN 2.3, the course's Cit_par table
CIT = dict(
    S=30.00, c=2.0569, b=15.911, KX2=0.019, KY2=1.3925, KZ2=0.042, KXZ=0.002,
    CXu=-0.02792, CXa=0.47966, CXadot=0.08330, CXq=-0.28170, CXde=-0.03728,
    CZu=-0.37616, CZa=-5.74340, CZadot=-0.00350, CZq=-5.66290, CZde=-0.69612,
    Cmu=0.06990, Cma=-0.5626, Cmadot=0.17800, Cmq=-8.79415, Cmde=-1.1642,
    CYb=-0.7500, CYbdot=0.0, CYp=-0.0304, CYr=0.8495, CYda=-0.0400, CYdr=0.2300,
    Clb=-0.10260, Clp=-0.71085, Clr=0.23760, Clda=-0.23088, Cldr=0.03440,
    Cnb=0.1348, Cnbdot=0.0, Cnp=-0.0602, Cnr=-0.2061, Cnda=-0.0120, Cndr=-0.0939,
)


def course_model(alt_m: float, V: float, m: float):
    """The course's symmetric and asymmetric models, C1 xdot + C2 x + C3 u = 0, level flight.

    States u/V, alpha, theta, qc/V and beta, phi, pb/2V, rb/2V; returns the two A matrices.
    """
    d = CIT
    rho = isa(alt_m)[2]
    W = m * 9.80665
    S, c, b = d["S"], d["c"], d["b"]
    muc, mub = m / (rho * S * c), m / (rho * S * b)
    CL = 2 * W / (rho * V ** 2 * S)
    CX0, CZ0 = 0.0, -CL
    Dc, Db = c / V, b / V
    C1s = np.array([[-2 * muc * Dc, d["CXadot"] * Dc, 0, 0],
                    [0, (d["CZadot"] - 2 * muc) * Dc, 0, 0],
                    [0, 0, -Dc, 0],
                    [0, d["Cmadot"] * Dc, 0, -2 * muc * d["KY2"] * Dc]])
    C2s = np.array([[d["CXu"], d["CXa"], CZ0, d["CXq"]],
                    [d["CZu"], d["CZa"], -CX0, d["CZq"] + 2 * muc],
                    [0, 0, 0, 1],
                    [d["Cmu"], d["Cma"], 0, d["Cmq"]]])
    C1a = np.array([[(d["CYbdot"] - 2 * mub) * Db, 0, 0, 0],
                    [0, -0.5 * Db, 0, 0],
                    [0, 0, -4 * mub * d["KX2"] * Db, 4 * mub * d["KXZ"] * Db],
                    [d["Cnbdot"] * Db, 0, 4 * mub * d["KXZ"] * Db, -4 * mub * d["KZ2"] * Db]])
    C2a = np.array([[d["CYb"], CL, d["CYp"], d["CYr"] - 4 * mub],
                    [0, 0, 1, 0],
                    [d["Clb"], 0, d["Clp"], d["Clr"]],
                    [d["Cnb"], 0, d["Cnp"], d["Cnr"]]])
    C3s = np.array([[d["CXde"]], [d["CZde"]], [0.0], [d["Cmde"]]])
    return -np.linalg.solve(C1s, C2s), -np.linalg.solve(C1a, C2a), -np.linalg.solve(C1s, C3s)


def _match(model_eigs, course_eigs, rel=0.02):
    """Each course eigenvalue has a model eigenvalue within ``rel`` of its magnitude."""
    for lam in course_eigs:
        err = np.min(np.abs(np.asarray(model_eigs) - lam))
        assert err <= rel * abs(lam), f"course eigenvalue {lam:.6g}: nearest model eigenvalue off by {err:.3g}"


@pytest.mark.parametrize("alt_m, tas, mass", [(2000.0, 90.0, 6000.0), (4000.0, 110.0, 6000.0)])
def test_eigenvalues_match_course_model_within_2_percent(params, alt_m, tas, mass):
    from dataclasses import replace
    p = replace(params, aircraft=replace(params.aircraft, mass_kg=mass))
    lin = linearise(p, trim(p, alt_m, tas_m_s=tas))
    As, Aa, _ = course_model(alt_m, tas, mass)
    _match(np.linalg.eigvals(lin.block(SYMMETRIC)[0]), np.linalg.eigvals(As))
    _match(np.linalg.eigvals(lin.block(ASYMMETRIC)[0]), np.linalg.eigvals(Aa))
    # and the named modes carry those eigenvalues
    named = {m.name: m.eigenvalue for m in modes(lin)}
    assert set(named) == {"short period", "phugoid", "Dutch roll", "roll subsidence", "spiral"}
    _match(list(named.values()), [e for e in np.linalg.eigvals(As) if e.imag >= 0]
           + [e for e in np.linalg.eigvals(Aa) if e.imag >= 0])


def test_short_period_and_lateral_figures_at_2000m_90ms(params, trim_2000):
    ms = {m.name: m for m in modes(linearise(params, trim_2000))}
    sp, dr, spiral = ms["short period"], ms["Dutch roll"], ms["spiral"]
    assert sp.omega_n_rad_s == pytest.approx(2.4, abs=0.05)
    assert sp.zeta == pytest.approx(0.56, abs=0.02)
    assert dr.omega_n_rad_s == pytest.approx(2.1, abs=0.1)
    assert dr.zeta == pytest.approx(0.15, abs=0.02)
    assert spiral.eigenvalue.real > 0.0, "DESIGN 2.3: a slightly unstable spiral"
    assert spiral.time_constant_s < 0.0
    assert ms["roll subsidence"].time_constant_s == pytest.approx(1 / 4.328, rel=0.01)


def test_elevator_input_matrix_matches_course(params, trim_2000):
    lin = linearise(params, trim_2000)
    _, B = lin.block(SYMMETRIC, ("de_rad",))
    _, _, Bc = course_model(2000.0, 90.0, 6000.0)
    V, c = 90.0, CIT["c"]
    # course states u/V, alpha, theta, qc/V -> ours u, w, q, theta
    expected = np.array([Bc[0, 0] * V, Bc[1, 0] * V, Bc[3, 0] * V / c, Bc[2, 0]])
    np.testing.assert_allclose(B[:, 0], expected, rtol=1e-4)


def test_cap_and_transfer_function(params, trim_2000):
    lin = linearise(params, trim_2000)
    cap = bare_airframe_cap(lin)
    # DESIGN 2.3 quotes CAP ~ 0.54 with n/alpha from CLa = 5.084; ours takes n/alpha = V/(g T_theta2)
    assert 0.45 < cap["cap_rad_s2_per_g"] < 0.6
    assert cap["cap_rad_s2_per_g"] == pytest.approx(
        cap["omega_sp_rad_s"] ** 2 * 9.80665 * cap["t_theta2_s"] / 90.0, rel=1e-12)
    num, den = q_de_transfer_function(lin)
    A, B = lin.block(SYMMETRIC, ("de_rad",))
    w = np.logspace(-1, 1, 20)
    ss = np.array([(np.linalg.solve(1j * wi * np.eye(4) - A, B))[SYMMETRIC.index("q_rad_s"), 0] for wi in w])
    np.testing.assert_allclose(frequency_response(num, den, w), ss, rtol=1e-8)
    # a trailing-edge-down elevator pitches the nose down: the high-frequency gain is negative
    assert num[0] < 0.0
    assert np.polyval(num, 0.0) == pytest.approx(0.0, abs=1e-9)  # q/de has a zero at s = 0


def test_modes_with_altitude_add_height_mode_and_engine(params, trim_4000):
    ms = modes(linearise(params, trim_4000), with_altitude=True)
    names = [m.name for m in ms]
    assert "height" in names and "engine spool" in names
    engine = next(m for m in ms if m.name == "engine spool")
    assert engine.time_constant_s == pytest.approx(params.aircraft.spool_tau_s, rel=1e-3)
    # the density gradient shifts the phugoid by a few per cent only
    plain = {m.name: m for m in modes(linearise(params, trim_4000))}
    ph = next(m for m in ms if m.name == "phugoid")
    assert ph.omega_n_rad_s == pytest.approx(plain["phugoid"].omega_n_rad_s, rel=0.05)
