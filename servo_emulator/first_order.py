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

from servo_emulator import model as nl
from servo_emulator.model import AxisInputs, AxisOutputs, AxisState
from servo_emulator.params import ServoAxisParams, ServoParams

__all__ = ["FirstOrderCoeffs", "FirstOrderState", "prepare", "step", "MODELS", "ServoAxis",
           "ServoBank"]

#: actuator models, in the order of the DBC value table ``ActuatorModel`` (0, 1)
MODELS = ("nonlinear", "first_order")


class FirstOrderCoeffs(NamedTuple):
    params: ServoAxisParams
    dt: float
    alpha: float
    rate_dt: float
    lo: float
    hi: float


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
                            lo=params.stop_min_rad, hi=params.stop_max_rad)


def step(coeffs: FirstOrderCoeffs, state: FirstOrderState, nl_out: AxisOutputs
         ) -> tuple[AxisOutputs, FirstOrderState]:
    """Advance the first-order model one sample beside the non-linear one.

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
    c = coeffs
    if not nl_out.engaged:
        return nl_out, FirstOrderState(nl_out.surface_rad)
    d = state.surface_rad
    dd = c.alpha * (nl_out.cmd_delayed_rad - d)
    rate_limited = False
    if dd > c.rate_dt:
        dd = c.rate_dt
        rate_limited = True
    elif dd < -c.rate_dt:
        dd = -c.rate_dt
        rate_limited = True
    d += dd
    d = c.hi if d > c.hi else (c.lo if d < c.lo else d)
    # the angle headroom is the non-linear model's, capped by this model's distance to the stops
    up = nl_out.headroom_up_rad if nl_out.headroom_up_rad < c.hi - d else c.hi - d
    dn = nl_out.headroom_down_rad if nl_out.headroom_down_rad < d - c.lo else d - c.lo
    out = nl_out._replace(surface_rad=d, servo_rad=d, rate_limited=rate_limited,
                          headroom_up_rad=up, headroom_down_rad=dn)
    return out, FirstOrderState(d)


def _check_model(name: str) -> str:
    if name not in MODELS:
        from vsis_hil.errors import ConfigError
        raise ConfigError("servo.model", f"expected one of {', '.join(map(repr, MODELS))}, "
                                         f"got {name!r}")
    return name


class ServoAxis:
    """One servo axis: the non-linear model always, the first order beside it when selected.

    A thin stateful shell around the pure steps (:func:`servo_emulator.model.step`,
    :func:`step`) for a node's 1 kHz loop.

    Parameters
    ----------
    params : ServoAxisParams
    dt : float
        Sample time, s.
    model : {"nonlinear", "first_order"}
        Which model's surface position :meth:`step` reports; switch with :meth:`set_model`.
    surface_rad, hinge_moment_nm : float
        Initial (declutched, at rest) surface position and hinge moment.
    """

    def __init__(self, params: ServoAxisParams, dt: float = 1e-3, model: str = "nonlinear",
                 surface_rad: float = 0.0, hinge_moment_nm: float = 0.0) -> None:
        self.params = params
        self.dt = float(dt)
        self._nl = nl.prepare(params, self.dt)
        self._fo = prepare(params, self.dt)
        self.model = _check_model(model)
        self.reset(surface_rad, hinge_moment_nm)

    def reset(self, surface_rad: float = 0.0, hinge_moment_nm: float = 0.0) -> None:
        """Declutched at rest at ``surface_rad`` (the controls hold it against the hinge moment)."""
        self.state: AxisState = nl.initial_state(self.params, surface_rad,
                                                 hinge_moment_nm=hinge_moment_nm)
        self.fo_state = FirstOrderState(self.state.surface_rad)
        self.nonlinear: AxisOutputs | None = None

    def set_model(self, name: str) -> None:
        """Select the reported model; bumpless (the first order starts from the present surface)."""
        name = _check_model(name)
        if name != self.model and name == "first_order" and self.nonlinear is not None:
            self.fo_state = FirstOrderState(self.nonlinear.surface_rad)
        self.model = name

    def step(self, inputs: AxisInputs) -> AxisOutputs:
        """One sample: the outputs of the selected model (flags always from the non-linear one).

        With the first order selected the plant computes the hinge moment at the first-order
        surface position; the non-linear model beside it gets that moment moved to its own
        position along the hinge gradient, ``H + dH/d(delta) (delta_nl - delta_fo)`` (the
        plant's gradient when sent, else ``hinge_gradient_nm_rad``), so its load, and hence its
        flags, belong to the deflection it actually reached.
        """
        if self.model == "first_order":
            grad = inputs.hinge_gradient_nm_rad
            if not math.isfinite(grad):
                grad = self.params.hinge_gradient_nm_rad
            offset = self.state.surface_rad - self.fo_state.surface_rad
            if offset:
                inputs = inputs._replace(hinge_moment_nm=inputs.hinge_moment_nm + grad * offset)
        out, self.state = nl.step(self._nl, self.state, inputs, self.dt)
        self.nonlinear = out
        if self.model == "first_order":
            out, self.fo_state = step(self._fo, self.fo_state, out)
        else:
            self.fo_state = FirstOrderState(out.surface_rad)
        return out


class ServoBank:
    """The fitted servos (elevator, aileron, optional rudder) with one model switch.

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
        for label, given in (("surface_rad", init), ("hinge_moment_nm", loads)):
            unknown = set(given) - set(params.axes())
            if unknown:
                raise KeyError(f"{label}: no fitted axis {sorted(unknown)}")
        self.axes: dict[str, ServoAxis] = {
            name: ServoAxis(p, dt, params.model, init.get(name, 0.0), loads.get(name, 0.0))
            for name, p in params.axes().items()}
        self.model = params.model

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

    def nonlinear_outputs(self) -> dict[str, AxisOutputs | None]:
        """The non-linear model's last outputs per axis (the flags' source)."""
        return {name: axis.nonlinear for name, axis in self.axes.items()}
