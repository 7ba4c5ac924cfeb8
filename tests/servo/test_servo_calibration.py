"""Calibration to the flight test (paper section VI) with the plant's hinge moments and trim.

The flight tests flew FL130 at 175 or 190 kt *indicated* (90.0 / 97.7 m/s IAS); the simulator
condition is 4000 m at 110 m/s *true* airspeed (90.4 m/s IAS). There the elevator reaches about
+-1.0 deg and the aileron about +-5.6 deg of increment before the current band saturates
(tolerance 15 %); a 10 m/s IAS mistrim makes the elevator headroom visibly asymmetric. The static numbers of ``vsis_hil.authority`` are
checked against the non-linear model itself, driven by the plant's hinge-moment function.
"""

from __future__ import annotations

import json
import math

import pytest

from vsis_hil import authority as auth
from servo_emulator import model
from servo_emulator.model import AxisInputs
from servo_emulator.params import ServoParams
from sim_plant.hinge import hinge_moments
from sim_plant.params import PlantParams
from sim_plant.trim import trim
from vsis_hil.cli import main

FL130_M = 3962.0
KT = 1852.0 / 3600.0
#: the paper's simulator condition (section IV.B), the calibration point
PAPER_ALT_M, PAPER_TAS_M_S = 4000.0, 110.0
PLANT = PlantParams()
SERVO = ServoParams()
DT = 1e-3


def test_the_calibration_point_is_the_simulator_condition_at_the_flight_test_ias():
    """4000 m / 110 m/s TAS is 90.4 m/s IAS: the flight tests' 175 kt IAS at FL130 within 1 % of
    dynamic pressure, not the 110-120 m/s IAS the servos were once calibrated at."""
    assert auth.CALIBRATION["alt_m"] == PAPER_ALT_M and auth.CALIBRATION["tas_m_s"] == PAPER_TAS_M_S
    cal = auth.calibrate()
    assert cal.ias_m_s == pytest.approx(90.45, abs=0.05)
    flight = trim(PLANT, FL130_M, ias_m_s=175 * KT)
    assert cal.qbar_pa == pytest.approx(flight.qbar_pa, rel=0.01)


def test_paper_condition_gives_the_flight_test_increments():
    """The issue's acceptance: 1.0 +- 0.15 deg elevator, 5.6 +- 0.8 deg aileron at 4000 m / 110 m/s
    TAS (the calibration makes them exact to the 0.2 % the defaults are rounded to)."""
    res = auth.authority(PAPER_ALT_M, tas_m_s=PAPER_TAS_M_S)
    assert res.ias_m_s == pytest.approx(90.45, abs=0.05) and res.tas_m_s == pytest.approx(110.0)
    for axis, target, tol in (("elevator", 1.0, 0.15), ("aileron", 5.6, 0.8)):
        ax = res.axes[axis]
        assert ax.increment_up_deg == pytest.approx(target, abs=tol)
        assert ax.increment_down_deg == pytest.approx(target, abs=tol)
        assert ax.increment_up_deg == pytest.approx(target, rel=0.005)


@pytest.mark.parametrize("alt_m, ias", [(FL130_M, 175 * KT), (FL130_M, 190 * KT), (PAPER_ALT_M, 90.45)])
def test_flight_test_increments_within_15_percent(alt_m, ias):
    res = auth.authority(alt_m, ias)
    el, ai = res.axes["elevator"], res.axes["aileron"]
    for ax, target_deg in ((el, 1.0), (ai, 5.6)):
        assert ax.increment_up_deg == pytest.approx(target_deg, rel=0.15), ax.axis
        assert ax.increment_down_deg == pytest.approx(target_deg, rel=0.15), ax.axis
        assert abs(ax.hold_current_a) < 1e-6        # tab trimmed: no hold current
        assert not ax.reduction_active


def test_default_band_edges_are_the_calibrated_ones():
    """The defaults follow from the derivation in vsis_hil.authority (to 1 %)."""
    for axis in ("elevator", "aileron"):
        p = getattr(SERVO, axis)
        assert auth.calibrate_i_max(axis, p) == pytest.approx(p.i_max_a, rel=0.01), axis
    tr = trim(PLANT, PAPER_ALT_M, tas_m_s=PAPER_TAS_M_S)
    for axis in SERVO.axes():
        grad = auth.hinge_gradient_nm_rad(PLANT, tr, axis)
        assert getattr(SERVO, axis).hinge_gradient_nm_rad == pytest.approx(grad, rel=0.01)
    cal = auth.calibrate()
    assert set(cal.axes) == {"elevator", "aileron", "rudder"}
    assert cal.worst_ratio_error() < 0.01
    assert cal.axes["elevator"]["i_max_a"] == pytest.approx(1.86, abs=0.01)
    assert cal.axes["aileron"]["i_max_a"] == pytest.approx(2.02, abs=0.01)


def test_calibration_follows_the_point_and_the_servo():
    """Calibrating at another point or for another torque per ampere changes the band edge as the
    derivation says: with dynamic pressure, and inversely with G."""
    base = auth.calibrate()
    fast = auth.calibrate(alt_m=FL130_M, ias_m_s=190 * KT)
    ratio = fast.qbar_pa / base.qbar_pa
    for axis in ("elevator", "aileron"):
        assert fast.axes[axis]["i_max_a"] / base.axes[axis]["i_max_a"] == pytest.approx(ratio, rel=0.01)
    import dataclasses
    strong = dataclasses.replace(SERVO, elevator=dataclasses.replace(SERVO.elevator, kt_nm_a=20.0))
    cal = auth.calibrate(strong)
    assert cal.axes["elevator"]["i_max_a"] == pytest.approx(base.axes["elevator"]["i_max_a"] / 2, rel=1e-9)
    assert cal.axes["elevator"]["i_max_ratio"] == pytest.approx(2.0, rel=0.01)


def test_mistrim_of_10_m_s_makes_the_elevator_headroom_asymmetric():
    trimmed = auth.authority(PAPER_ALT_M, tas_m_s=PAPER_TAS_M_S).axes["elevator"]
    fast = auth.authority(PAPER_ALT_M, tas_m_s=PAPER_TAS_M_S, mistrim_ias_m_s=10.0).axes["elevator"]
    slow = auth.authority(PAPER_ALT_M, tas_m_s=PAPER_TAS_M_S, mistrim_ias_m_s=-10.0).axes["elevator"]
    assert trimmed.asymmetry == pytest.approx(1.0, abs=1e-6)
    for ax in (fast, slow):
        assert abs(ax.hold_current_a) > 0.1 * ax.i_max_a
        assert ax.asymmetry > 1.3
    # faster than trim the air pushes the trailing edge up: the servo holds it down, so less
    # nose-down (positive) increment is left than nose-up
    assert fast.hold_current_a > 0 and fast.increment_up_rad < fast.increment_down_rad
    assert slow.hold_current_a < 0 and slow.increment_up_rad > slow.increment_down_rad
    # the aileron does not care about the elevator tab
    ail = auth.authority(PAPER_ALT_M, tas_m_s=PAPER_TAS_M_S, mistrim_ias_m_s=10.0).axes["aileron"]
    assert ail.asymmetry == pytest.approx(1.0, abs=1e-6)


def test_reduction_above_fl135_cuts_the_increments():
    low = auth.authority(4000.0, 90.0)
    high = auth.authority(4300.0, 90.0)
    for axis in ("elevator", "aileron"):
        assert high.axes[axis].reduction_active and not low.axes[axis].reduction_active
        # same IAS, nearly the same dynamic pressure: the ratio is the reduction factor
        ratio = high.axes[axis].increment_up_rad / low.axes[axis].increment_up_rad
        assert ratio == pytest.approx(getattr(SERVO, axis).reduction_factor, rel=0.02)


def _ramp_until_saturated(axis: str, tr, direction: float) -> float:
    """Drive the non-linear model with a slow ramp under the plant's hinge moment (angle of
    attack held at trim) and return the deflection increment at the first saturation flag."""
    p = getattr(SERVO, axis)
    idx = {"elevator": 0, "aileron": 1}[axis]
    base = [tr.de_rad, 0.0, 0.0]

    def hinge(delta):
        d = list(base)
        d[idx] = delta
        return hinge_moments(PLANT.hinge, tr.qbar_pa, tr.alpha_rad, 0.0, *d, tr.tab_rad)[idx]

    trim_defl = base[idx]
    h0 = hinge(trim_defl)
    c = model.prepare(p, DT)
    state = model.initial_state(p, trim_defl, hinge_moment_nm=h0)
    # engage holding the present servo position, then ramp at 2 deg/s
    cmd0 = state.servo_rad
    surface = state.surface_rad
    for k in range(6000):
        cmd = cmd0 + direction * math.radians(2.0) * max(0.0, k * DT - 0.2)
        out, state = model.step(c, state, AxisInputs(
            cmd_rad=cmd, hinge_moment_nm=hinge(surface), engaged=True,
            pressure_alt_m=tr.alt_m), DT)
        surface = out.surface_rad
        if out.saturated:
            return abs(surface - trim_defl)
    raise AssertionError(f"{axis} never saturated")


@pytest.mark.parametrize("axis", ["elevator", "aileron"])
@pytest.mark.parametrize("mistrim", [0.0, 10.0])
def test_the_dynamic_model_saturates_where_the_static_authority_says(axis, mistrim):
    base = trim(PLANT, PAPER_ALT_M, tas_m_s=PAPER_TAS_M_S)
    tr = trim(PLANT, PAPER_ALT_M, ias_m_s=base.ias_m_s + mistrim, tab_rad=base.tab_rad if mistrim else None)
    static = auth.authority(PAPER_ALT_M, tas_m_s=PAPER_TAS_M_S, mistrim_ias_m_s=mistrim).axes[axis]
    up = _ramp_until_saturated(axis, tr, +1.0)
    down = _ramp_until_saturated(axis, tr, -1.0)
    assert up == pytest.approx(static.increment_up_rad, rel=0.15)
    assert down == pytest.approx(static.increment_down_rad, rel=0.15)


def test_cli_authority_json(capsys):
    assert main(["servo", "authority", "--alt-m", "3962", "--ias", "90", "--mistrim-ias", "10",
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["tab_trim_ias_m_s"] == 90.0 and doc["mistrim_ias_m_s"] == 10.0
    assert doc["ias_m_s"] == pytest.approx(100.0)
    el = doc["axes"]["elevator"]
    assert set(doc["axes"]) == {"elevator", "aileron"}
    assert el["hold_current_a"] > 0 and el["i_max_a"] == SERVO.elevator.i_max_a
    assert el["increment_up_deg"] < el["increment_down_deg"]


def test_cli_authority_table_and_rudder(capsys):
    assert main(["servo", "authority", "--alt-m", "4000", "--tas", "110", "--rudder"]) == 0
    text = capsys.readouterr().out
    lines = {line.split()[0]: line.split() for line in text.splitlines() if line[:1].isalpha()}
    assert {"elevator", "aileron", "rudder"} <= set(lines)
    assert float(lines["elevator"][6]) == pytest.approx(1.0, abs=0.15)   # up deg
    assert float(lines["aileron"][7]) == pytest.approx(5.6, abs=0.8)     # down deg
    assert float(lines["rudder"][6]) == pytest.approx(3.0, abs=0.1)      # the assumed 3 deg
    assert "TAS 110.0 m/s" in text and "IAS 90.4 m/s" in text
    assert lines["elevator"][4] == f"+-{SERVO.elevator.i_max_a:.2f}"


def test_cli_authority_without_trim_fails_cleanly(capsys):
    assert main(["servo", "authority", "--alt-m", "3962", "--ias", "20"]) == 1
    assert capsys.readouterr().err.startswith("error: no trim at 3962 m")


def test_cli_calibrate_reports_the_defaults_calibrated(capsys):
    assert main(["servo", "calibrate", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["ok"] and doc["alt_m"] == 4000.0 and doc["tas_m_s"] == pytest.approx(110.0)
    assert doc["axes"]["elevator"]["configured_i_max_a"] == SERVO.elevator.i_max_a


def test_cli_calibrate_fails_when_the_configuration_is_off(tmp_path, capsys):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("servo:\n  elevator:\n    i_max_a: 2.99\n")
    assert main(["servo", "calibrate", "--config", str(cfg)]) == 1
    out = capsys.readouterr().out
    assert "more than the 1 % accepted" in out and "2.990" in out


def test_cli_authority_needs_exactly_one_speed(capsys):
    with pytest.raises(SystemExit):
        main(["servo", "authority", "--alt-m", "4000", "--tas", "110", "--ias", "90"])
    assert "not allowed with argument" in capsys.readouterr().err
