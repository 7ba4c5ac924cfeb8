"""First-order actuator approximation, and the kernel that steps it beside the non-linear model.

The first-order model is the one of Grondman et al. 2018 that the paper's FULL simulator model
used beside the non-linear servo model (DESIGN 2.2): a lag of bandwidth ``first_order_rad_s``
(13 rad/s placeholder) with the servo's rate limit and the mechanical stops. It knows nothing of the
current band, so it **takes its saturation flags from the non-linear model running beside it**
with the same command: :func:`servo_step` (for one axis: :class:`servo_emulator.bank.ServoAxis`) always steps the non-linear model and, when the first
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
from typing import NamedTuple

import numpy as np
from numba import njit

from servo_emulator import model as nl
from servo_emulator.model import AxisOutputs
from servo_emulator.params import ServoAxisParams

__all__ = ["FirstOrderCoeffs", "FirstOrderState", "prepare", "step", "MODELS", "pack_axis", "first_order_step",
           "servo_step", "servo_step_rows"]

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
