"""The array faces of the servo kernels: the node's fast path and the batch are the tuple API bit for bit."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from servo_emulator import model
from servo_emulator.bank import ServoAxis, ServoBank
from servo_emulator.model import AxisInputs
from servo_emulator.params import ElevatorServoParams, AileronServoParams, RudderServoParams, ServoParams
from vsis_hil.hq.vservo import BatchServoAxis

DT = 1e-3


def _same(a, b) -> bool:
    """Equal field by field, NaN equal to NaN (bit-identical results, not a tolerance)."""
    return all(x == y or (x != x and y != y) for x, y in zip(a, b))


def _inputs(k: int, rng: np.random.Generator, surface: float) -> AxisInputs:
    """Engage cycles, command steps, hinge load, safety-pilot force, FL135 crossings, NaN faults."""
    engaged = (k // 700) % 3 != 0
    cmd = 0.08 * math.sin(k * 0.004) + (0.05 if (k // 250) % 2 else -0.05)
    return AxisInputs(cmd_rad=math.nan if k % 997 == 500 else cmd, hinge_moment_nm=-3000.0 * surface + rng.normal(0, 20),
                      pressure_alt_m=4100.0 + 40.0 * math.sin(k * 0.002), engaged=engaged,
                      mech_rad=0.01 * math.sin(k * 0.003), sp_force_n=250.0 if 1200 < k < 1500 else 0.0,
                      hinge_gradient_nm_rad=-4000.0 if k % 2 else math.nan, fault_inject=k == 1800)


def test_bank_array_path_equals_the_tuple_path():
    """step_arrays on input rows gives the outputs, non-linear outputs and states of step(dict)."""
    params = ServoParams(rudder=RudderServoParams())
    ref = ServoBank(params, DT, surface_rad={"elevator": 0.01}, hinge_moment_nm={"aileron": 30.0})
    fast = ServoBank(params, DT, surface_rad={"elevator": 0.01}, hinge_moment_nm={"aileron": 30.0})
    rng = np.random.default_rng(7)
    flags = 0
    for k in range(3000):
        if k in (900, 2100):
            name = "first_order" if k == 900 else "nonlinear"
            ref.set_model(name)
            fast.set_model(name)
        inputs = {a: _inputs(k, rng, ref.axes[a].state.surface_rad) for a in ref.axes}
        outs = ref.step(inputs)
        for row, a in enumerate(fast.names):
            model.write_inputs(fast.inputs[row], inputs[a])
        fast.step_arrays()
        for row, a in enumerate(fast.names):
            assert _same(outs[a], model.outputs_from_array(fast.outputs[row])), (k, a)
            assert _same(ref.axes[a].nonlinear, fast.axes[a].nonlinear), (k, a)
            assert _same(ref.axes[a].state, fast.axes[a].state), (k, a)
            flags += outs[a].saturated + outs[a].fault
    assert flags > 50  # the sequence reaches the band edges and the fault paths


def test_batch_runs_are_the_servo_axis_in_both_models():
    """Mixed parameters, transport delays and models in one batch: each run is its ServoAxis exactly."""
    params = [ElevatorServoParams(), dataclasses.replace(ElevatorServoParams(), cmd_delay_s=0.0, i_max_a=1.0),
              dataclasses.replace(AileronServoParams(), cmd_delay_s=0.005)]
    models = ["first_order", "nonlinear", "first_order"]
    surf, h0 = [0.01, 0.0, -0.02], [10.0, 0.0, -5.0]
    batch = BatchServoAxis(params, 3, DT, surface_rad=surf, hinge_moment_nm=h0, model=models)
    axes = [ServoAxis(p, DT, m, s, h) for p, m, s, h in zip(params, models, surf, h0)]
    rng = np.random.default_rng(11)
    for k in range(2500):
        if k == 1000:
            batch.set_model(["nonlinear", "first_order", "first_order"])
            for ax, m in zip(axes, ("nonlinear", "first_order", "first_order")):
                ax.set_model(m)
        ins = [_inputs(k + 300 * i, rng, ax.state.surface_rad) for i, ax in enumerate(axes)]
        bo = batch.step(*(np.array([getattr(x, f) for x in ins]) for f in AxisInputs._fields[:6]),
                        fault_inject=np.array([x.fault_inject for x in ins]),
                        hinge_gradient_nm_rad=np.array([x.hinge_gradient_nm_rad for x in ins]))
        for i, ax in enumerate(axes):
            so = ax.step(ins[i])
            got = tuple(getattr(bo, f)[i] for f in model.AxisOutputs._fields)
            assert _same(so, got), (k, i)
    assert batch.model == ("nonlinear", "first_order", "first_order")


def test_state_rows_round_trip_with_the_delay_line():
    p = dataclasses.replace(ElevatorServoParams(), cmd_delay_s=0.004)
    c = model.prepare(p, DT)
    s = model.initial_state(p, 0.02, 15.0)
    for k in range(7):
        _, s = model.step(c, s, AxisInputs(cmd_rad=0.001 * k, engaged=k > 1), DT)
    assert len(s.delay_line) == c.n_delay == 4
    assert model.state_from_array(model.state_array(s, c.n_delay), c.n_delay) == s


def test_input_rows_start_at_the_input_defaults():
    """A node writes only the fields it has; the others (the NaN hinge gradient) keep their defaults."""
    bank = ServoBank(ServoParams(), DT)
    defaults = np.array(AxisInputs(), dtype=float)
    for row in bank.inputs:
        np.testing.assert_array_equal(row, defaults)
    np.testing.assert_array_equal(ServoAxis(ElevatorServoParams(), DT).inputs, defaults)
