"""The first-order approximation and the ServoAxis / ServoBank wrappers that select a model."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from tests.helpers.servo_rig import DT, linear_hinge
from servo_emulator import first_order, model
from servo_emulator.bank import ServoAxis, ServoBank
from servo_emulator.model import AxisInputs
from servo_emulator.params import ElevatorServoParams, RudderServoParams, ServoParams
from vsis_hil.errors import ConfigError

ELEV = ElevatorServoParams()
DEG = math.radians(1.0)
K_ELEV = -5330.0           # N m/rad at the calibration condition


def _run(axis: ServoAxis, cmd, n: int, hinge=None, **kw):
    outs, nls = [], []
    surface = axis.state.surface_rad
    for k in range(n):
        t = k * DT
        h = hinge(surface) if hinge else 0.0
        out = axis.step(AxisInputs(cmd_rad=cmd(t), hinge_moment_nm=h, engaged=True, **kw))
        surface = out.surface_rad
        outs.append(out)
        nls.append(axis.nonlinear)
    return outs, nls


def test_first_order_step_is_the_exact_exponential():
    axis = ServoAxis(ELEV, DT, model="first_order")
    a = 0.3 * DEG
    outs, _ = _run(axis, lambda t: a, 400)
    n = model.delay_samples(ELEV.cmd_delay_s, DT)
    k = np.arange(400)
    steps = np.clip(k - n + 1, 0, None)     # samples acted on the command so far
    expected = a * (1 - np.exp(-ELEV.first_order_rad_s * DT * steps))
    assert_allclose([o.surface_rad for o in outs], expected, atol=1e-12)


def test_first_order_rate_and_position_limits():
    axis = ServoAxis(ELEV, DT, model="first_order")
    outs, _ = _run(axis, lambda t: 30 * DEG, 2000)
    d = np.array([o.surface_rad for o in outs])
    assert np.max(np.diff(d)) <= ELEV.rate_limit_rad_s * DT * (1 + 1e-12)
    assert outs[100].rate_limited
    assert d[-1] == pytest.approx(ELEV.stop_max_rad)
    assert d.max() <= ELEV.stop_max_rad


def test_first_order_takes_its_flags_from_the_nonlinear_model():
    axis = ServoAxis(ELEV, DT, model="first_order")
    cmd = lambda t: 3 * DEG * math.sin(2 * t)           # far beyond the band at the peaks
    outs, nls = _run(axis, cmd, 3000, hinge=linear_hinge(K_ELEV))
    flags = ("saturated", "torque_limited", "reduction_active", "overpowered", "fault",
             "current_a", "i_max_a", "headroom_up_a", "headroom_down_a", "cmd_delayed_rad")
    for o, nl in zip(outs, nls):
        for f in flags:
            assert getattr(o, f) == getattr(nl, f), f
    sat = np.array([o.saturated for o in outs])
    assert sat.any() and not sat.all()
    # the first order itself does not saturate: it follows the command the servo cannot reach
    fo = np.array([o.surface_rad for o in outs])
    nl_d = np.array([o.surface_rad for o in nls])
    assert fo.max() > 2.5 * DEG and nl_d.max() < 1.2 * DEG


def test_model_switch_at_run_time_is_bumpless():
    axis = ServoAxis(ELEV, DT)
    cmd = lambda t: 0.5 * DEG * math.sin(3 * t)
    surface = []
    for k in range(2000):
        if k == 700:
            axis.set_model("first_order")
        if k == 1400:
            axis.set_model("nonlinear")
        out = axis.step(AxisInputs(cmd_rad=cmd(k * DT), engaged=True))
        surface.append(out.surface_rad)
    jumps = np.abs(np.diff(surface))
    assert jumps.max() < ELEV.rate_limit_rad_s * DT
    assert jumps[699] < 3 * np.median(jumps[600:700]) + 1e-9
    with pytest.raises(ConfigError, match="servo.model: expected one of"):
        axis.set_model("linear")


def test_declutched_first_order_reports_the_mechanical_path():
    axis = ServoAxis(ELEV, DT, model="first_order")
    for k in range(300):
        out = axis.step(AxisInputs(mech_rad=0.01 * math.sin(k * DT * 5), engaged=False))
        assert out == axis.nonlinear


def test_bank_steps_the_fitted_axes_and_switches_models():
    bank = ServoBank(ServoParams(), DT)
    assert list(bank.axes) == ["elevator", "aileron"]
    with pytest.raises(KeyError, match="no inputs for fitted axis"):
        bank.step({"elevator": AxisInputs()})
    bank = ServoBank(ServoParams(rudder=RudderServoParams(), model="first_order"), DT,
                     surface_rad={"aileron": 0.01})
    assert list(bank.axes) == ["elevator", "aileron", "rudder"]
    assert bank.axes["aileron"].state.surface_rad == pytest.approx(0.01)
    inputs = {n: AxisInputs(cmd_rad=0.02, engaged=True) for n in bank.axes}
    for _ in range(100):
        out = bank.step(inputs)
    assert all(o.surface_rad > 0.0 for o in out.values())
    assert set(bank.nonlinear_outputs()) == set(bank.axes)
    bank.set_model("nonlinear")
    assert all(a.model == "nonlinear" for a in bank.axes.values())
    with pytest.raises(KeyError, match="surface_rad: no fitted axis"):
        ServoBank(ServoParams(), DT, surface_rad={"rudder": 0.0})
    loaded = ServoBank(ServoParams(), DT, surface_rad={"elevator": 0.01},
                       hinge_moment_nm={"elevator": -30.0})
    st = loaded.axes["elevator"].state
    assert st.surface_rad == pytest.approx(0.01)
    assert st.servo_rad == pytest.approx(0.01 + 30.0 / ELEV.cable_stiffness_nm_rad)


def test_models_order_matches_the_dbc_actuator_model_table():
    assert first_order.MODELS == ("nonlinear", "first_order")   # ActuatorModel 0, 1
