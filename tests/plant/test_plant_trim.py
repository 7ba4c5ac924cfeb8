"""Trim: equilibrium, zero elevator hinge moment, mistrim, and the errors when no trim exists."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from sim_plant.atmosphere import cas_from_tas, tas_from_cas
from sim_plant.linearise import model_for_trim
from sim_plant.params import aircraft_for_set
from sim_plant.trim import mistrim, trim
from vsis_hil.errors import TrimError


def _residual(params, t):
    xd = model_for_trim(params, t).rhs(t.state, t.inputs.as_tuple(), (0.0, 0.0, 0.0))
    # all but the position rates (north, east) vanish in steady straight level flight
    return [v for i, v in enumerate(xd) if i not in (10, 11)]


def test_trim_4000m_110ms_has_zero_elevator_hinge_moment_and_is_an_equilibrium(params, trim_4000):
    t = trim_4000
    assert abs(t.he_nm) < 1e-9
    assert not t.tab_held
    assert max(abs(v) for v in _residual(params, t)) < 1e-9
    assert 0.0 < t.throttle < 1.0
    assert t.alpha_rad == pytest.approx(t.theta_rad)  # level: theta = alpha
    assert t.cl == pytest.approx(params.aircraft.weight_n / (t.qbar_pa * 30.0), rel=0.01)
    assert params.aircraft.de_min_rad < t.de_rad < params.aircraft.de_max_rad


def test_trim_by_ias_and_in_a_climb(params):
    t = trim(params, 3000.0, ias_m_s=100.0)
    assert t.ias_m_s == pytest.approx(100.0, abs=1e-9)
    assert t.tas_m_s == pytest.approx(tas_from_cas(100.0, 3000.0))
    climb = trim(params, 3000.0, ias_m_s=100.0, roc_m_s=5.0)
    assert climb.gamma_rad == pytest.approx(math.asin(5.0 / climb.tas_m_s))
    assert climb.thrust_n > t.thrust_n
    xd = model_for_trim(params, climb).rhs(climb.state, climb.inputs.as_tuple(), (0.0, 0.0, 0.0))
    assert xd[12] == pytest.approx(5.0, abs=1e-9)
    assert max(abs(v) for v in xd[:10]) < 1e-9


def test_cas_and_tas_round_trip():
    for alt in (0.0, 4000.0, 12000.0):
        assert tas_from_cas(cas_from_tas(150.0, alt), alt) == pytest.approx(150.0, rel=1e-12)
    assert cas_from_tas(100.0, 0.0) == pytest.approx(100.0, rel=1e-12)


def test_mistrim_leaves_a_hinge_moment_that_pushes_back_towards_the_trim_speed(params, trim_4000):
    ias0 = trim_4000.ias_m_s
    fast = mistrim(params, 4000.0, ias0, ias0 + 10.0)
    slow = mistrim(params, 4000.0, ias0, ias0 - 10.0)
    assert fast.tab_held and fast.tab_rad == pytest.approx(trim_4000.tab_rad)
    # faster than trimmed: the air pushes the elevator trailing edge up (nose up, slowing down)
    assert fast.he_nm < -5.0
    assert slow.he_nm > 5.0
    assert max(abs(v) for v in _residual(params, fast)) < 1e-9


@pytest.mark.parametrize("kwargs, message", [
    (dict(alt_m=4000.0, tas_m_s=40.0), r"no trim at 4000 m, TAS 40.0 m/s.*too slow, needs CL 2.99 above CL_max 1.40"),
    (dict(alt_m=4000.0, tas_m_s=250.0), r"no trim at 4000 m, TAS 250.0 m/s.*out of thrust, needs 30.9 kN, 16.8 kN available"),
    (dict(alt_m=4000.0, tas_m_s=110.0, roc_m_s=-30.0), r"descent too steep"),
    (dict(alt_m=4000.0, tas_m_s=110.0, ias_m_s=90.0), r"exactly one of the true airspeed"),
    (dict(alt_m=4000.0), r"exactly one of the true airspeed"),
    (dict(alt_m=25000.0, tas_m_s=110.0), r"altitude outside"),
    (dict(alt_m=4000.0, tas_m_s=110.0, tab_rad=0.5), r"needs trim tab 28.6 deg, outside -15.0 .. 15.0 deg"),
])
def test_trim_error_names_the_condition(params, kwargs, message):
    with pytest.raises(TrimError, match=message):
        trim(params, **kwargs)


def test_trim_error_for_elevator_out_of_travel(params):
    p = replace(params, aircraft=replace(params.aircraft, de_min_rad=math.radians(-0.5)))
    with pytest.raises(TrimError, match=r"no trim at 2000 m, TAS 90.0 m/s.*needs elevator -1.2 deg, outside -0.5 .. 15.0 deg"):
        trim(p, 2000.0, tas_m_s=90.0)


def test_ce500_landing_set_trims_at_its_book_condition(params):
    ac = aircraft_for_set("ce500_landing")
    p = replace(params, aircraft=ac)
    t = trim(p, 3000.0, tas_m_s=59.9)
    # the book's CL = 1.136 at mu_c = 102.7, V = 59.9 m/s
    assert t.cl == pytest.approx(1.136, rel=0.02)
    assert abs(t.he_nm) < 1e-9
    assert max(abs(v) for v in _residual(p, t)) < 1e-9
