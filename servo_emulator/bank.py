"""The servos as a node runs them: one axis (:class:`ServoAxis`) and the fitted bank (:class:`ServoBank`).

Each axis always steps the non-linear model (:mod:`servo_emulator.model`) and, when the first order
is selected, reports the first-order surface beside it (:mod:`servo_emulator.first_order`); the
bank keeps its axes in rows of shared arrays and steps them in one kernel call per tick, with one
model switch for all of them.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from servo_emulator import model as nl
from servo_emulator.first_order import MODELS, N_AXIS_COEFF, FirstOrderState, prepare, servo_step, servo_step_rows
from servo_emulator.model import AxisInputs, AxisOutputs, AxisState
from servo_emulator.params import ServoAxisParams, ServoParams
from vsis_hil.errors import ConfigError

__all__ = ["ServoAxis", "ServoBank", "check_model"]


def check_model(name: str) -> str:
    """``name`` if it is one of :data:`~servo_emulator.first_order.MODELS`, else a ConfigError."""
    if name not in MODELS:
        raise ConfigError("servo.model", f"expected one of {', '.join(map(repr, MODELS))}, "
                                         f"got {name!r}")
    return name


class ServoAxis:
    """One servo axis: the non-linear model always, the first order beside it when selected.

    A thin stateful shell around the kernel :func:`servo_step` for a node's 1 kHz loop; the state
    lives in float64 rows (``coeffs``, ``state_row``, ``inputs``, ``outputs``, ``nl_outputs``),
    which a :class:`ServoBank` shares with its other axes.

    Parameters
    ----------
    params : ServoAxisParams
    dt : float
        Sample time, s.
    model : {"nonlinear", "first_order"}
        Which model's surface position :meth:`step` reports; switch with :meth:`set_model`.
    surface_rad, hinge_moment_nm : float
        Initial (declutched, at rest) surface position and hinge moment.
    rows : (coeffs, state, inputs, outputs, nl_outputs) float64 rows to work in, or None to
        allocate them (a bank passes rows of its 2-D arrays).
    """

    def __init__(self, params: ServoAxisParams, dt: float = 1e-3, model: str = "nonlinear",
                 surface_rad: float = 0.0, hinge_moment_nm: float = 0.0, *, rows=None) -> None:
        self.params = params
        self.dt = float(dt)
        self._nl = nl.prepare(params, self.dt)
        self._fo = prepare(params, self.dt)
        self.n_delay = self._nl.n_delay
        if rows is None:
            rows = (self._fo.packed.copy(), np.zeros(nl.state_size(self.n_delay)), np.array(AxisInputs(), dtype=float),
                    np.zeros(nl.N_OUT), np.zeros(nl.N_OUT))
        self.coeffs, self.state_row, self.inputs, self.outputs, self.nl_outputs = rows
        self.coeffs[:] = self._fo.packed
        self.model = check_model(model)
        self.reset(surface_rad, hinge_moment_nm)

    @property
    def model(self) -> str:
        """The reported model, ``"nonlinear"`` or ``"first_order"``."""
        return MODELS[int(self.state_row[nl.S_FO_ON])]

    @model.setter
    def model(self, name: str) -> None:
        self.state_row[nl.S_FO_ON] = MODELS.index(name)

    @property
    def state(self) -> AxisState:
        """The non-linear model's state."""
        return nl.state_from_array(self.state_row, self.n_delay)

    @state.setter
    def state(self, value: AxisState) -> None:
        nl.state_array(value, self.n_delay, out=self.state_row)

    @property
    def fo_state(self) -> FirstOrderState:
        """The first-order model's state."""
        return FirstOrderState(float(self.state_row[nl.S_FO_D]))

    @fo_state.setter
    def fo_state(self, value: FirstOrderState) -> None:
        self.state_row[nl.S_FO_D] = value.surface_rad

    @property
    def nonlinear(self) -> AxisOutputs | None:
        """The non-linear model's outputs of the last step (the flags' source), None before one."""
        return nl.outputs_from_array(self.nl_outputs) if self._stepped else None

    def reset(self, surface_rad: float = 0.0, hinge_moment_nm: float = 0.0) -> None:
        """Declutched at rest at ``surface_rad`` (the controls hold it against the hinge moment)."""
        fo_on = self.state_row[nl.S_FO_ON]
        self.state_row[:] = 0.0
        self.state_row[nl.S_FO_ON] = fo_on
        self.state = nl.initial_state(self.params, surface_rad, hinge_moment_nm=hinge_moment_nm)
        self.state_row[nl.S_FO_D] = self.state_row[nl.S_D]
        self._stepped = False

    def set_model(self, name: str) -> None:
        """Select the reported model; bumpless (the first order starts from the present surface)."""
        name = check_model(name)
        if name != self.model and name == "first_order" and self._stepped:
            self.state_row[nl.S_FO_D] = self.nl_outputs[nl.O_SURFACE]
        self.model = name

    def step(self, inputs: AxisInputs) -> AxisOutputs:
        """One sample: the outputs of the selected model (flags always from the non-linear one).

        With the first order selected the plant computes the hinge moment at the first-order
        surface position; the non-linear model beside it gets that moment moved to its own
        position along the hinge gradient, ``H + dH/d(delta) (delta_nl - delta_fo)`` (the
        plant's gradient when sent, else ``hinge_gradient_nm_rad``), so its load, and hence its
        flags, belong to the deflection it actually reached.
        """
        nl.write_inputs(self.inputs, inputs)
        servo_step(self.coeffs, self.state_row, self.inputs, self.outputs, self.nl_outputs)
        self._stepped = True
        return nl.outputs_from_array(self.outputs)


class ServoBank:
    """The fitted servos (elevator, aileron, optional rudder) with one model switch.

    The axes work in rows of shared 2-D float64 arrays, one row per axis in the order of
    ``names``: a node writes ``inputs`` (``model.I_*`` columns), calls :meth:`step_arrays` and
    reads ``outputs`` (``model.O_*``; ``nl_outputs`` for the non-linear model's), one kernel call
    per tick with nothing allocated.

    Parameters
    ----------
    params : ServoParams
    dt : float
        Sample time, s.
    surface_rad : mapping of axis name to initial surface position, rad (default 0).
    hinge_moment_nm : mapping of axis name to the initial hinge moment, N m (default 0): the
        controls then start off the surface by the cable stretch, at rest.
    """

    def __init__(self, params: ServoParams, dt: float = 1e-3,
                 surface_rad: Mapping[str, float] | None = None,
                 hinge_moment_nm: Mapping[str, float] | None = None) -> None:
        self.params = params
        init = dict(surface_rad or {})
        loads = dict(hinge_moment_nm or {})
        fitted = params.axes()
        for label, given in (("surface_rad", init), ("hinge_moment_nm", loads)):
            unknown = set(given) - set(fitted)
            if unknown:
                raise KeyError(f"{label}: no fitted axis {sorted(unknown)}")
        self.names = tuple(fitted)
        n = len(self.names)
        width = max(nl.state_size(nl.prepare(p, float(dt)).n_delay) for p in fitted.values())
        self.coeffs = np.zeros((n, N_AXIS_COEFF))
        self.state_rows = np.zeros((n, width))
        # input rows start at the AxisInputs defaults, so a field a caller never writes means
        # what its default does (a NaN hinge gradient: use the parameter)
        self.inputs = np.tile(np.array(AxisInputs(), dtype=float), (n, 1))
        self.outputs = np.zeros((n, nl.N_OUT))
        self.nl_outputs = np.zeros((n, nl.N_OUT))
        self.axes: dict[str, ServoAxis] = {
            name: ServoAxis(p, dt, params.model, init.get(name, 0.0), loads.get(name, 0.0),
                            rows=(self.coeffs[k], self.state_rows[k], self.inputs[k], self.outputs[k],
                                  self.nl_outputs[k]))
            for k, (name, p) in enumerate(fitted.items())}
        self.model = params.model
        self._stepped = False

    def set_model(self, name: str) -> None:
        """Switch every axis between ``"nonlinear"`` and ``"first_order"`` (run time, bumpless)."""
        for axis in self.axes.values():
            axis.set_model(name)
        self.model = name

    def step(self, inputs: Mapping[str, AxisInputs]) -> dict[str, AxisOutputs]:
        """Step every fitted axis; ``inputs`` must name each of them."""
        missing = [n for n in self.axes if n not in inputs]
        if missing:
            raise KeyError(f"no inputs for fitted axis {missing}")
        return {name: axis.step(inputs[name]) for name, axis in self.axes.items()}

    def step_arrays(self) -> None:
        """Step every axis on the present ``inputs`` rows; results in ``outputs``, ``nl_outputs``."""
        servo_step_rows(self.coeffs, self.state_rows, self.inputs, self.outputs, self.nl_outputs)
        if not self._stepped:
            for axis in self.axes.values():
                axis._stepped = True
            self._stepped = True

    def nonlinear_outputs(self) -> dict[str, AxisOutputs | None]:
        """The non-linear model's last outputs per axis (the flags' source)."""
        return {name: axis.nonlinear for name, axis in self.axes.items()}
