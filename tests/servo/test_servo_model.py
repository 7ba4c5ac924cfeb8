"""The non-linear servo model: steps inside and beyond the current band, flags, limits, engage.

Loads are an aero spring of the calibration condition's stiffness (4000 m, 110 m/s TAS = 90.4 m/s
IAS: dH/d(delta) from the plant's hinge model, about -5330 N m/rad for the elevator), computed from the
previous sample's surface position as the plant does over the bus.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from tests.helpers.servo_rig import DT, linear_hinge, simulate, step_at, time_to_fraction
from servo_emulator import model
from servo_emulator.model import AxisInputs
from servo_emulator.params import (AileronServoParams, ElevatorServoParams, RudderServoParams,
                                   ServoAxisParams, ServoParams)
from vsis_hil.errors import ConfigError
from vsis_hil.schema import from_dict

ELEV = ElevatorServoParams()
AIL = AileronServoParams()
K_ELEV = -5330.0           # N m/rad at the calibration condition
K_AIL = -1032.0
DEG = math.radians(1.0)


def _edge_rad(p: ServoAxisParams, grad: float, i_max: float | None = None) -> float:
    return p.torque_per_amp_nm_a * (p.i_max_a if i_max is None else i_max) / -grad


def test_unloaded_small_step_is_the_13_rad_s_first_order():
    a = 0.2 * DEG
    r = simulate(ELEV, step_at(0.05, 0.0, a), 1200)
    delay = model.delay_samples(ELEV.cmd_delay_s, DT) * DT
    t63 = time_to_fraction(r["t"], r["surface_rad"], 0.0, a, 1 - math.exp(-1)) - 0.05 - delay
    assert t63 == pytest.approx(1 / 13, rel=0.15)
    assert_allclose(r["surface_rad"][-1], a, atol=1e-8)
    t = r["t"] - 0.05 - delay
    ideal = np.where(t > 0, a * (1 - np.exp(-13 * np.clip(t, 0, None))), 0.0)
    assert np.max(np.abs(r["surface_rad"] - ideal)) < 0.08 * a
    assert not r["saturated"].any() and not r["torque_limited"].any()


@pytest.mark.parametrize("amp_deg", [0.2, 0.7])
def test_loaded_step_inside_the_band_holds_with_cable_stretch(amp_deg):
    a = amp_deg * DEG
    r = simulate(ELEV, step_at(0.05, 0.0, a), 1200, hinge=linear_hinge(K_ELEV))
    k_c = ELEV.cable_stiffness_nm_rad
    # the servo reaches the command; the surface falls short by the cable stretch H/k_c
    assert_allclose(r["servo_rad"][-1], a, rtol=1e-4)
    assert_allclose(r["surface_rad"][-1], a * k_c / (k_c - K_ELEV), rtol=1e-4)
    h = r["hinge_moment_nm"][-1]
    assert_allclose(r["current_a"][-1], -h / ELEV.torque_per_amp_nm_a, rtol=1e-3)
    assert_allclose(r["load_current_a"][-1], r["current_a"][-1], rtol=1e-3)
    assert not r["saturated"].any()
    assert r["headroom_up_a"][-1] < r["headroom_down_a"][-1]
    t90 = time_to_fraction(r["t"], r["servo_rad"], 0.0, a, 0.9) - 0.05
    assert 0.1 < t90 < 0.5, t90


def test_step_beyond_the_band_stops_the_surface_at_the_band_edge():
    a = 3.0 * DEG
    r = simulate(ELEV, lambda t: a if 0.05 <= t < 1.0 else 0.0, 2000, hinge=linear_hinge(K_ELEV))
    held = r["t"] < 1.0
    edge = _edge_rad(ELEV, K_ELEV)
    assert_allclose(r["surface_rad"][held][-1], edge, rtol=0.02)
    assert r["surface_rad"][held].max() < 1.1 * edge
    end = np.flatnonzero(held)[-1]
    assert r["saturated"][end] and r["torque_limited"][end]
    assert_allclose(r["current_a"][end], ELEV.i_max_a, rtol=1e-9)
    assert r["headroom_up_a"][end] < 0.05 * ELEV.i_max_a
    assert r["headroom_up_rad"][end] < 0.05 * edge
    assert_allclose(r["headroom_down_a"][end], 2 * ELEV.i_max_a, rtol=0.05)
    # back to trim: the flags fall and the surface returns
    assert not r["saturated"][-1] and not r["torque_limited"][-1]
    assert abs(r["surface_rad"][-1]) < 1e-5
    # the achieved deflection is reported beside the command it fell short of
    assert r["cmd_delayed_rad"][end] == pytest.approx(a)


def test_saturation_flag_is_the_band_edge_with_hysteresis():
    h = ELEV.sat_hysteresis
    # a slow triangle through the band edge and back
    ramp = lambda t: 2.0 * DEG * (t / 1.5 if t < 1.5 else max(0.0, (3.0 - t) / 1.5))
    r = simulate(ELEV, ramp, 3200, hinge=linear_hinge(K_ELEV))
    cur, sat = np.abs(r["current_a"]), r["saturated"]
    i_max = ELEV.i_max_a
    assert sat.any()
    assert sat[cur >= i_max * (1 - 1e-12)].all(), "current at the edge without the flag"
    assert (cur[sat] > (1 - h) * i_max - 1e-9).all(), "flag held below the hysteresis band"
    assert ((cur < i_max) & sat).any(), "no hysteresis seen: the flag fell at the edge"
    rises = np.count_nonzero(np.diff(sat.astype(int)) == 1)
    assert rises == 1, f"the flag chattered: {rises} rising edges"


def test_rate_limit_and_rate_limited_flag():
    a = 10.0 * DEG
    r = simulate(ELEV, step_at(0.05, 0.0, a), 1500)
    rate = np.diff(r["servo_rad"]) / DT
    # the rate demand is clamped; the rate loop overshoots it briefly by a few per cent
    assert rate.max() <= ELEV.rate_limit_rad_s * 1.08
    assert_allclose(np.median(rate[150:350]), ELEV.rate_limit_rad_s, rtol=0.01)
    assert r["rate_limited"][300] and not r["rate_limited"][-1]
    assert_allclose(r["surface_rad"][-1], a, atol=1e-6)


@pytest.mark.parametrize("delay_s", [0.0, 0.005])
def test_command_transport_delay_in_samples(delay_s):
    p = dataclasses.replace(ELEV, cmd_delay_s=delay_s)
    n = model.delay_samples(delay_s, DT)
    cmd = lambda t: 0.1 * DEG * math.sin(7 * t)
    r = simulate(p, cmd, 300)
    expected = [cmd((k - n) * DT) if k >= n else 0.0 for k in range(300)]
    assert_allclose(r["cmd_delayed_rad"], expected, atol=1e-15)


def test_mechanical_stops():
    r = simulate(ELEV, 30.0 * DEG, 3000)
    assert r["surface_rad"].max() <= ELEV.stop_max_rad
    assert_allclose(r["surface_rad"][-1], ELEV.stop_max_rad, atol=1e-12)
    assert r["headroom_up_rad"][-1] == pytest.approx(0.0, abs=1e-12)
    r = simulate(AIL, -50.0 * DEG, 3000)
    assert_allclose(r["surface_rad"][-1], AIL.stop_min_rad, atol=1e-12)


def test_engage_takes_over_from_the_present_position_without_a_jump():
    """IL-17: the clutch closes on a loaded surface without moving it."""
    hinge = linear_hinge(K_ELEV, offset_nm=-40.0)   # a mistrim load held by the controls
    start = 0.3 * DEG
    servo_at_engage = start - hinge(start) / ELEV.cable_stiffness_nm_rad
    # a controller that commands the servo position it reads at engage: nothing moves
    r = simulate(ELEV, lambda t: servo_at_engage if t >= 0.1 else 0.0, 600, hinge=hinge,
                 engaged=lambda t: t >= 0.1, start_rad=start)
    before = r["surface_rad"][r["t"] < 0.1]
    after = r["surface_rad"][r["t"] >= 0.1]
    assert np.ptp(before) < 1e-9, "declutched surface not at rest"
    assert np.max(np.abs(after - before[-1])) < 1e-6, "surface moved at engage"
    i = r["current_a"][r["t"] >= 0.1]
    assert_allclose(i[0], -hinge(before[-1]) / ELEV.torque_per_amp_nm_a, rtol=0.02)
    # commanding the measured surface position moves it by no more than the cable stretch
    r = simulate(ELEV, lambda t: start if t >= 0.1 else 0.0, 600, hinge=hinge,
                 engaged=lambda t: t >= 0.1, start_rad=start)
    stretch = abs(hinge(start)) / ELEV.cable_stiffness_nm_rad
    assert np.max(np.abs(r["surface_rad"] - start)) <= 1.01 * stretch
    assert np.max(np.abs(np.diff(r["surface_rad"]))) < 0.05 * stretch, "a jump, not a motion"


def test_declutched_surface_follows_the_mechanical_controls():
    """IL-16: declutched, the surface follows the safety pilot's controls through the cables."""
    mech = lambda t: 2.0 * DEG * math.sin(2 * t)
    r = simulate(ELEV, 0.0, 3000, hinge=linear_hinge(K_ELEV), engaged=False, mech_rad=mech)
    assert not r["engaged"].any() and not r["current_a"].any()
    stretch = r["hinge_moment_nm"] / ELEV.cable_stiffness_nm_rad
    expected = np.array([mech(t) for t in r["t"]]) + stretch
    assert np.max(np.abs(r["surface_rad"][500:] - expected[500:])) < 2e-4
    assert_allclose(r["servo_rad"], [mech(t) for t in r["t"]])


def test_torque_reduction_above_fl135_with_hysteresis():
    p = ELEV
    on, off = p.reduction_alt_m, p.reduction_alt_m - p.reduction_hysteresis_m
    # climb through FL135 to 4200 m and back down, 4 s
    alt = lambda t: 4000.0 + 100.0 * (t if t < 2.0 else 4.0 - t)
    r = simulate(p, 0.0, 4000, pressure_alt_m=alt)
    alts = np.array([alt(t) for t in r["t"]])
    red = r["reduction_active"]
    climbing = r["t"] < 2.0
    assert_allclose(alts[climbing][np.argmax(red[climbing])], on, atol=0.06)
    first_off = np.flatnonzero(~climbing & ~red)[0]
    assert alts[first_off] <= off < alts[first_off - 1]
    assert (red[(alts > off) & (alts < on) & ~climbing]).all(), "no hysteresis on the way down"
    assert_allclose(r["i_max_a"][red], p.reduction_factor * p.i_max_a)
    assert_allclose(r["i_max_a"][~red], p.i_max_a)


def test_authority_above_fl135_shrinks_by_the_reduction_factor():
    a = 3.0 * DEG
    low = simulate(ELEV, a, 1500, hinge=linear_hinge(K_ELEV), pressure_alt_m=4000.0)
    high = simulate(ELEV, a, 1500, hinge=linear_hinge(K_ELEV), pressure_alt_m=4300.0)
    assert high["reduction_active"].all() and not low["reduction_active"].any()
    assert_allclose(high["surface_rad"][-1] / low["surface_rad"][-1], ELEV.reduction_factor,
                    rtol=0.02)


def test_asymmetric_headroom_under_a_steady_hinge_moment():
    """A mistrim load: the hold current is off zero and the band is asymmetric."""
    h0 = -24.0          # N m, the plant's elevator hinge moment 10 m/s IAS above tab trim
    g = ELEV.torque_per_amp_nm_a
    hinge = linear_hinge(K_ELEV, offset_nm=h0)
    hold = simulate(ELEV, 0.0, 800, hinge=hinge)
    h = hold["hinge_moment_nm"][-1]
    assert h < -20.0
    assert_allclose(hold["current_a"][-1], -h / g, rtol=1e-3)
    assert_allclose(hold["headroom_up_a"][-1], ELEV.i_max_a + h / g, rtol=1e-3)
    assert_allclose(hold["headroom_down_a"][-1], ELEV.i_max_a - h / g, rtol=1e-3)
    # reachable increments, measured with commands far beyond the band
    up = simulate(ELEV, 3 * DEG, 1500, hinge=hinge)["surface_rad"][-1]
    dn = simulate(ELEV, -3 * DEG, 1500, hinge=hinge)["surface_rad"][-1]
    assert_allclose(up, g * (ELEV.i_max_a + h0 / g) / -K_ELEV, rtol=0.02)
    assert_allclose(-dn, g * (ELEV.i_max_a - h0 / g) / -K_ELEV, rtol=0.02)
    assert (-dn) / up > 1.3
    # the status predicts them (headroom in rad with the plant's gradient)
    r = simulate(ELEV, 0.0, 800, hinge=hinge, hinge_gradient_nm_rad=K_ELEV)
    assert_allclose(r["headroom_up_rad"][-1], up - r["surface_rad"][-1], rtol=0.03)
    assert_allclose(r["headroom_down_rad"][-1], r["surface_rad"][-1] - dn, rtol=0.03)


def test_safety_pilot_overpowers_the_torque_limiter():
    g, gear = ELEV.torque_per_amp_nm_a, ELEV.sp_gearing_m_rad
    needed_n = g * ELEV.i_max_a / gear
    push = lambda f: (lambda t: f if t >= 0.2 else 0.0)
    strong = simulate(ELEV, 0.0, 1500, hinge=linear_hinge(K_ELEV), sp_force_n=push(1.3 * needed_n))
    assert strong["overpowered"][-1] and strong["torque_limited"][-1]
    assert not strong["overpowered"][strong["t"] < 0.2].any()
    assert strong["surface_rad"][-1] > 0.1 * DEG, "the servo held against the safety pilot"
    assert_allclose(strong["current_a"][-1], -ELEV.i_max_a)
    weak = simulate(ELEV, 0.0, 1500, hinge=linear_hinge(K_ELEV), sp_force_n=push(0.5 * needed_n))
    assert not weak["overpowered"].any() and not weak["torque_limited"].any()
    assert abs(weak["servo_rad"][-1]) < 1e-5, "the servo did not hold its position"
    # pulling the other way overpowers as well
    pull = simulate(ELEV, 0.0, 1500, hinge=linear_hinge(K_ELEV), sp_force_n=push(-1.3 * needed_n))
    assert pull["overpowered"][-1] and pull["surface_rad"][-1] < 0


def test_air_load_beyond_the_band_is_torque_limited_not_overpowered():
    """Above FL135 the reduced band cannot hold a trim load: the air back-drives the surface."""
    h0 = -1.2 * ELEV.reduction_factor * ELEV.i_max_a * ELEV.torque_per_amp_nm_a
    r = simulate(ELEV, 0.0, 1500, hinge=linear_hinge(K_ELEV, offset_nm=h0),
                 pressure_alt_m=lambda t: 4000.0 if t < 0.3 else 4300.0)
    late = r["t"] > 0.32
    assert r["torque_limited"][late].all() and not r["overpowered"].any()
    assert r["surface_rad"][-1] < -0.05 * DEG, "the surface was not blown back"


def test_faults():
    r = simulate(ELEV, 0.0, 50, fault_inject=lambda t: 0.02 <= t < 0.03)
    assert r["fault"][20:30].all() and not r["fault"][:20].any() and not r["fault"][30:].any()
    r = simulate(ELEV, lambda t: math.nan if 0.02 <= t < 0.03 else 0.1 * DEG, 200)
    assert r["fault"][20:30].all()
    assert np.isfinite(r["surface_rad"]).all() and np.isfinite(r["current_a"]).all()
    # a non-finite hinge moment: the last good one is used
    c, s = model.prepare(ELEV, DT), model.initial_state(ELEV, 0.0, hinge_moment_nm=-30.0)
    for k in range(100):
        out, s = model.step(c, s, AxisInputs(cmd_rad=0.0, hinge_moment_nm=math.nan if k >= 50
                                             else -30.0, engaged=True), DT)
        assert out.fault == (k >= 50)
        assert math.isfinite(out.surface_rad) and s.hinge_moment_nm == -30.0


def test_position_monitor_flags_a_servo_that_misses_its_command():
    p = dataclasses.replace(ELEV, monitor_error_rad=0.01, monitor_time_s=0.05)
    # a load the servo cannot follow without saturating is excluded; a stuck-looking lag is not:
    # a fast sine just below the rate limit lags more than 0.01 rad for long enough
    cmd = lambda t: 0.02 * math.sin(15 * t)
    r = simulate(p, cmd, 1000)
    assert not r["saturated"].all()
    assert r["fault"].any()
    assert not simulate(ELEV, cmd, 1000)["fault"].any(), "the default monitor tripped"


@pytest.mark.parametrize("params,grads", [
    (ELEV, (0.0, -4000.0, K_ELEV, -20000.0, -35000.0)),
    (AIL, (0.0, K_AIL, -5000.0)),
    (RudderServoParams(), (0.0, -3100.0, -10000.0)),
])
def test_closed_loop_with_a_delayed_aero_spring_is_stable(params, grads):
    for grad in grads:
        a = 0.1 * DEG
        r = simulate(params, step_at(0.05, 0.0, a), 1500, hinge=linear_hinge(grad))
        tail = r["surface_rad"][-300:]
        assert np.ptp(tail) < 1e-4 * a, f"{type(params).__name__} grad {grad}: not settled"
        over = r["surface_rad"].max() / r["surface_rad"][-1]
        assert over < 1.05, f"{type(params).__name__} grad {grad}: overshoot {over:.3f}"


def test_step_is_pure_and_deterministic():
    c = model.prepare(ELEV, DT)
    s0 = model.initial_state(ELEV, 0.01)
    inp = AxisInputs(cmd_rad=0.02, hinge_moment_nm=-50.0, engaged=True, pressure_alt_m=3000.0)
    before = tuple(s0)
    o1, s1 = model.step(c, s0, inp, DT)
    o2, s2 = model.step(ELEV, s0, inp, DT)
    assert tuple(s0) == before
    assert o1 == o2 and s1 == s2


def test_prepare_checks_dt_and_the_params_validate():
    with pytest.raises(ValueError, match="dt: expected > 0"):
        model.prepare(ELEV, 0.0)
    with pytest.raises(ConfigError, match=r"^servo.elevator.i_max_a: expected > 0, got -1.0$"):
        from_dict(ServoParams, {"elevator": {"i_max_a": -1.0}}, "servo")
    with pytest.raises(ConfigError, match=r"servo.aileron.stop_max_rad: expected > stop_min_rad"):
        from_dict(ServoParams, {"aileron": {"stop_min_rad": 0.1, "stop_max_rad": 0.05}}, "servo")
    with pytest.raises(ConfigError, match=r"servo.model: expected one of 'nonlinear', 'first_order'"):
        from_dict(ServoParams, {"model": "linear"}, "servo")
    # a partial override keeps the axis's own defaults
    p = from_dict(ServoParams, {"aileron": {"i_max_a": 4.0}, "rudder": {}}, "servo")
    assert p.aileron.stop_max_rad == pytest.approx(math.radians(37.0))
    assert p.rudder.stop_max_rad == pytest.approx(math.radians(22.0))
    assert ServoParams().rudder is None and list(ServoParams().axes()) == ["elevator", "aileron"]
