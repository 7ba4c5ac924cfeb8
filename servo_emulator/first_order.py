"""First-order actuator approximation and the per-axis / per-bank wrappers that select a model.

The first-order model is the one of Grondman et al. 2018 that the paper's FULL simulator model
used beside the non-linear servo model (DESIGN 2.2): a lag of bandwidth ``first_order_rad_s``
(13 rad/s placeholder) with the servo's rate limit and the mechanical stops. It knows nothing of the
current band, so it **takes its saturation flags from the non-linear model running beside it**
with the same command: :class:`ServoAxis` always steps the non-linear model and, when the first
order is selected, replaces the surface position (and nothing else) by the first-order one. The
hinge moment the plant computed at the first-order surface is carried to the non-linear model's
own surface position along the hinge-moment gradient, so the flags describe the load at the
deflection the torque-limited servo would actually have reached.

Discretisation (exact for a held input)::

    delta[k+1] = clip(delta[k] + clip((1 - exp(-omega dt)) (cmd_d[k] - delta[k]), +-rate dt),
                      stop_min, stop_max)

on the same delayed command ``cmd_d`` the non-linear position loop acts on. Declutched, the first
order reports the non-linear model's surface (the mechanical path is the same cable run), so
switching models, engaging and disengaging never make the surface jump.
"""

from __future__ import annotations

import functools
import math
from typing import Mapping, NamedTuple

import numpy as np
from numba import njit

from servo_emulator import model as nl
from servo_emulator.model import AxisInputs, AxisOutputs, AxisState
from servo_emulator.params import ServoAxisParams, ServoParams

__all__ = ["FirstOrderCoeffs", "FirstOrderState", "prepare", "step", "MODELS", "ServoAxis",
           "ServoBank", "pack_axis", "first_order_step", "servo_step", "servo_step_rows"]

#: actuator models, in the order of the DBC value table ``ActuatorModel`` (0, 1)
MODELS = ("nonlinear", "first_order")


# coefficient row of one axis: the non-linear model's (model.C_*) followed by these
F_ALPHA = nl.N_COEFF
F_RATE_DT = nl.N_COEFF + 1
N_AXIS_COEFF = nl.N_COEFF + 2


class FirstOrderCoeffs(NamedTuple):
    params: ServoAxisParams
    dt: float
    alpha: float
    rate_dt: float
    lo: float
    hi: float
    packed: np.ndarray | None = None
    """the axis's coefficient row for :func:`servo_step` (:func:`pack_axis`)"""


class FirstOrderState(NamedTuple):
    surface_rad: float


@functools.lru_cache(maxsize=64)
def prepare(params: ServoAxisParams, dt: float) -> FirstOrderCoeffs:
    """Coefficients of the first-order model for sample time ``dt`` (s)."""
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt: expected > 0, got {dt!r}")
    return FirstOrderCoeffs(params=params, dt=float(dt),
                            alpha=1.0 - math.exp(-params.first_order_rad_s * dt),
                            rate_dt=params.rate_limit_rad_s * dt,
                            lo=params.stop_min_rad, hi=params.stop_max_rad,
                            packed=pack_axis(params, dt))


def pack_axis(params: ServoAxisParams, dt: float) -> np.ndarray:
    """One axis's coefficient row (``N_AXIS_COEFF``): non-linear and first-order coefficients."""
    row = np.empty(N_AXIS_COEFF)
    row[:nl.N_COEFF] = nl.prepare(params, dt).packed
    row[F_ALPHA] = 1.0 - math.exp(-params.first_order_rad_s * dt)
    row[F_RATE_DT] = params.rate_limit_rad_s * dt
    return row


@njit(cache=True)
def first_order_step(c, s, out):
    """Advance the first-order model one sample in place: the kernel of :func:`step`.

    ``c`` is the axis row of :func:`pack_axis`, ``s`` its state row (the model's surface in
    ``model.S_FO_D``), ``out`` the non-linear model's output row of this sample, overwritten with
    the first-order surface and servo positions, ``rate_limited`` and the stop-capped headroom.
    """
    if out[nl.O_ENGAGED] == 0.0:
        s[nl.S_FO_D] = out[nl.O_SURFACE]
        return
    lo = c[nl.C_LO]
    hi = c[nl.C_HI]
    rate_dt = c[F_RATE_DT]
    d = s[nl.S_FO_D]
    dd = c[F_ALPHA] * (out[nl.O_CMD_DELAYED] - d)
    rate_limited = False
    if dd > rate_dt:
        dd = rate_dt
        rate_limited = True
    elif dd < -rate_dt:
        dd = -rate_dt
        rate_limited = True
    d += dd
    d = hi if d > hi else (lo if d < lo else d)
    # the angle headroom is the non-linear model's, capped by this model's distance to the stops
    up = out[nl.O_UP_RAD]
    dn = out[nl.O_DOWN_RAD]
    out[nl.O_UP_RAD] = up if up < hi - d else hi - d
    out[nl.O_DOWN_RAD] = dn if dn < d - lo else d - lo
    out[nl.O_SURFACE] = d
    out[nl.O_SERVO] = d
    out[nl.O_RATE_LIMITED] = 1.0 if rate_limited else 0.0
    s[nl.S_FO_D] = d


@njit(cache=True)
def servo_step(c, s, u, out, nl_out):
    """One sample of one axis in place: the non-linear model and, when selected, the first order.

    The kernel of :meth:`ServoAxis.step` (see there for the hinge-moment transfer). ``c`` is the
    row of :func:`pack_axis`, ``s`` the state row (``model.S_FO_ON`` non-zero selects the first
    order), ``u`` the input row (``model.I_*``); ``out`` receives the selected model's outputs and
    ``nl_out`` the non-linear model's.
    """
    h = u[nl.I_H]
    fo = s[nl.S_FO_ON] != 0.0
    if fo:
        grad = u[nl.I_GRAD]
        if not math.isfinite(grad):
            grad = c[nl.C_GRAD]
        offset = s[nl.S_D] - s[nl.S_FO_D]
        if offset != 0.0:
            h = h + grad * offset
    nl.axis_step(c, s, u[nl.I_CMD], h, u[nl.I_ALT], u[nl.I_ENGAGED], u[nl.I_MECH], u[nl.I_FORCE],
                 u[nl.I_GRAD], u[nl.I_FAULT], nl_out)
    for k in range(nl.N_OUT):
        out[k] = nl_out[k]
    if fo:
        first_order_step(c, s, out)
    else:
        s[nl.S_FO_D] = out[nl.O_SURFACE]


@njit(cache=True)
def servo_step_rows(C, S, U, OUT, NL_OUT):
    """:func:`servo_step` for every row of the 2-D arrays (one axis, or one run, per row)."""
    for k in range(C.shape[0]):
        servo_step(C[k], S[k], U[k], OUT[k], NL_OUT[k])


def step(coeffs: FirstOrderCoeffs, state: FirstOrderState, nl_out: AxisOutputs
         ) -> tuple[AxisOutputs, FirstOrderState]:
    """Advance the first-order model one sample beside the non-linear one.

    The pure face of :func:`first_order_step`.

    Parameters
    ----------
    coeffs : FirstOrderCoeffs
    state : FirstOrderState
    nl_out : AxisOutputs
        The non-linear model's outputs for the same sample: the delayed command, the engage
        state, all flags and the headroom in A come from it.

    Returns
    -------
    (AxisOutputs, FirstOrderState)
        ``nl_out`` with the surface and servo positions, ``rate_limited`` and the stop-capped
        headroom in rad of the first-order model.
    """
    s = np.zeros(nl.S_LINE + 1)
    s[nl.S_FO_D] = state.surface_rad
    out = np.array(nl_out, dtype=float)
    first_order_step(coeffs.packed, s, out)
    return nl.outputs_from_array(out), FirstOrderState(float(s[nl.S_FO_D]))


def _check_model(name: str) -> str:
    if name not in MODELS:
        from vsis_hil.errors import ConfigError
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
        self.model = _check_model(model)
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
        name = _check_model(name)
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
