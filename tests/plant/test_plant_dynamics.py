"""The non-linear equations of motion: hands-off trim, kinematics, free fall, integration error."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_plant.eom import IX, AeroReference, PlantModel, euler_from_quat, quat_from_euler
from sim_plant.linearise import model_for_trim
from sim_plant.params import AircraftParams
from sim_plant.simulator import PlantSimulator

ZERO = (0.0, 0.0, 0.0)


def _bare_body(no_aero_set, kxz: float = 0.002) -> PlantModel:
    ac = AircraftParams(coefficient_set=no_aero_set, kxz=kxz)
    return PlantModel(ac, AeroReference(tas_m_s=100.0, alpha_rad=0.0, de_rad=0.0, tab_rad=0.0, cx=0.0, cz=0.0))


def _state(u=100.0, p=0.0, q=0.0, r=0.0, euler=(0.0, 0.0, 0.0), alt=3000.0):
    return (u, 0.0, 0.0, p, q, r, *quat_from_euler(*euler), 0.0, 0.0, alt, 0.0)


def test_hands_off_60_s_from_trim_holds_altitude_and_speed(params, trim_4000):
    sim = PlantSimulator(params, trim_4000)
    x = sim.advance(trim_4000.inputs, 60_000)
    assert abs(x[IX["alt_m"]] - 4000.0) < 1.0
    tas = math.sqrt(x[0] ** 2 + x[1] ** 2 + x[2] ** 2)
    assert abs(tas - 110.0) < 0.1
    assert sim.time_s == pytest.approx(60.0)


def test_hands_off_with_outputs_keeps_zero_hinge_moment(params, trim_4000):
    sim = PlantSimulator(params, trim_4000)
    for _ in range(2000):
        out = sim.step(trim_4000.inputs)
    assert abs(out.he_nm) < 1e-6
    assert out.truth["alpha_rad"] == pytest.approx(trim_4000.alpha_rad, abs=1e-9)
    assert out.truth["theta_rad"] == pytest.approx(trim_4000.theta_rad, abs=1e-9)
    assert out.truth["nz_g"] == pytest.approx(1.0, abs=2e-3)  # cos(alpha) of the thrust-free part
    assert out.truth["ias_m_s"] == pytest.approx(trim_4000.ias_m_s, abs=1e-6)
    assert out.time_s == pytest.approx(1.999)


def test_roll_about_a_non_principal_axis_couples_into_pitch(no_aero_set):
    # with Ixz != 0 a pure roll rate drives q_dot = -Ixz/Iyy p^2: the gyroscopic term is there
    m = _bare_body(no_aero_set)
    p = 1.0
    xd = m.rhs(_state(p=p), (0, 0, 0, 0, 0), ZERO)
    ixx, iyy, izz, ixz = m.aircraft.inertia_kg_m2
    assert xd[IX["q_rad_s"]] == pytest.approx(-ixz / iyy * p * p, rel=1e-12)


def test_full_roll_keeps_quaternion_norm_and_returns_to_wings_level(no_aero_set):
    # principal axes (Ixz = 0): a roll about x is then a free rotation, p stays constant
    m = _bare_body(no_aero_set, kxz=0.0)
    p = 2 * math.pi / 10.0
    x = _state(p=p)
    phis = []
    for k in range(10_000):
        x = m.step(x, (0, 0, 0, 0, 0), ZERO, 1e-3)
        assert abs(math.sqrt(sum(v * v for v in x[6:10])) - 1.0) < 1e-12
        if k % 1000 == 499:
            phis.append(euler_from_quat(*x[6:10])[0])
    phi, theta, psi = euler_from_quat(*x[6:10])
    assert abs(phi) < 1e-9 and abs(theta) < 1e-9
    # phi passed through +-180 deg without trouble: it took every half-second sample value in turn
    expected = [math.remainder(p * (k + 0.5), 2 * math.pi) for k in range(10)]
    np.testing.assert_allclose(phis, expected, atol=1e-9)


def test_aileron_roll_through_360_deg_with_aerodynamics(params, trim_4000):
    sim = PlantSimulator(params, trim_4000)
    u = list(trim_4000.inputs.as_tuple())
    u[1] = -0.3  # right aileron up: Clda < 0, roll right
    unwrapped, last = 0.0, 0.0
    for _ in range(8000):
        out = sim.step(u)
        phi = out.truth["phi_rad"]
        unwrapped += math.remainder(phi - last, 2 * math.pi)
        last = phi
        if unwrapped > 2 * math.pi:
            break
    assert unwrapped > 2 * math.pi, "the aileron did not roll the aircraft through 360 deg in 8 s"
    assert abs(math.sqrt(sum(v * v for v in sim.state[6:10])) - 1.0) < 1e-12


def test_pure_pitch_rate_integrates_to_the_right_attitude(no_aero_set):
    m = _bare_body(no_aero_set)
    q = 0.2
    x = _state(q=q)
    for _ in range(2000):
        x = m.step(x, (0, 0, 0, 0, 0), ZERO, 1e-3)
    phi, theta, psi = euler_from_quat(*x[6:10])
    assert theta == pytest.approx(0.4, abs=1e-12)
    assert phi == pytest.approx(0.0, abs=1e-12) and psi == pytest.approx(0.0, abs=1e-12)
    assert x[IX["q_rad_s"]] == pytest.approx(q, abs=1e-15)  # no moment, no coupling without p, r
    # on through the vertical, where Euler angles fail, the quaternion stays exact
    n = 14_000
    for _ in range(n):
        x = m.step(x, (0, 0, 0, 0, 0), ZERO, 1e-3)
    angle = q * (2000 + n) * 1e-3
    np.testing.assert_allclose(x[6:10], (math.cos(angle / 2), 0.0, math.sin(angle / 2), 0.0), atol=1e-9)


def test_free_fall_without_aerodynamics_matches_g(no_aero_set):
    m = _bare_body(no_aero_set)
    g = m.aircraft.g_m_s2
    x = _state(u=100.0, alt=5000.0)
    t = 3.0
    for _ in range(3000):
        x = m.step(x, (0, 0, 0, 0, 0), ZERO, 1e-3)
    assert x[IX["w_m_s"]] == pytest.approx(g * t, rel=1e-12)
    assert x[IX["alt_m"]] == pytest.approx(5000.0 - 0.5 * g * t * t, rel=1e-12)
    assert x[IX["north_m"]] == pytest.approx(100.0 * t, rel=1e-12)


def test_integration_error_against_a_tenth_of_the_step(params, trim_4000):
    """RK4 at 1 kHz against 10 kHz through an elevator doublet and an aileron pulse (docs/plant.md)."""
    m = model_for_trim(params, trim_4000)
    u0 = trim_4000.inputs.as_tuple()

    def u_at(t):
        de = u0[0] + (0.02 if 0.5 <= t < 1.0 else (-0.02 if 1.0 <= t < 1.5 else 0.0))
        return (de, -0.05 if 0.5 <= t < 1.0 else 0.0, 0.0, u0[3], u0[4])

    def run(dt, n):
        x = trim_4000.state
        for k in range(n):
            x = m.step(x, u_at(k * dt), ZERO, dt)
        return np.array(x)

    a, b = run(1e-3, 3000), run(1e-4, 30000)
    assert np.max(np.abs(a[:6] - b[:6])) < 1e-8       # velocities and rates
    assert np.max(np.abs(a[10:13] - b[10:13])) < 1e-6  # position
    # the motion was real: the test would see an Euler integrator's error
    assert abs(a[IX["p_rad_s"]]) > 1e-3 or abs(a[IX["q_rad_s"]]) > 1e-3


def test_constant_wind_changes_ground_speed_not_air_data(params, trim_4000):
    from dataclasses import replace
    from sim_plant.trim import trim
    p = replace(params, turbulence=replace(params.turbulence, wind_ned_m_s=(-20.0, 5.0, 0.0)))
    t = trim(p, 4000.0, tas_m_s=110.0)
    sim = PlantSimulator(p, t)
    for _ in range(3000):
        out = sim.step(t.inputs)
    assert out.truth["tas_m_s"] == pytest.approx(110.0, abs=1e-6)
    assert out.truth["alt_m"] == pytest.approx(4000.0, abs=1e-3)
    assert sim.state[IX["north_m"]] == pytest.approx(3.0 * (110.0 - 20.0), abs=1e-3)
    assert sim.state[IX["east_m"]] == pytest.approx(3.0 * 5.0, abs=1e-3)
