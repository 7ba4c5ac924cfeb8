"""Offline drivers of one servo axis for the model tests: command and load profiles, records."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from servo_emulator import model
from servo_emulator.model import AxisInputs

DT = 1e-3


def linear_hinge(gradient_nm_rad: float, trim_rad: float = 0.0, offset_nm: float = 0.0):
    """H(delta) = offset + gradient * (delta - trim): an aero spring about a trim deflection."""
    return lambda delta: offset_nm + gradient_nm_rad * (delta - trim_rad)


def simulate(params, cmd: Callable[[float], float] | float, n: int,
             hinge: Callable[[float], float] | None = None, engaged=True, start_rad: float = 0.0,
             **inputs) -> dict[str, np.ndarray]:
    """Run ``n`` samples; the hinge moment is computed from the previous sample's surface
    position, as the plant computes it from the servo status of the previous tick.

    ``cmd``, ``engaged`` and any keyword of :class:`AxisInputs` may be a constant or a function of
    time (s). Returns every output field as an array, plus ``t`` and ``hinge_moment_nm``.
    """
    coeffs = model.prepare(params, DT)
    h0 = hinge(start_rad) if hinge else 0.0
    state = state0 = model.initial_state(params, start_rad, hinge_moment_nm=h0)
    surface = state.surface_rad
    fields = {k: (v if callable(v) else (lambda t, v=v: v)) for k, v in inputs.items()}
    cmd_f = cmd if callable(cmd) else (lambda t, v=cmd: v)
    eng_f = engaged if callable(engaged) else (lambda t, v=engaged: v)
    rows, hs = [], []
    for k in range(n):
        t = k * DT
        h = hinge(surface) if hinge else 0.0
        kw = {name: f(t) for name, f in fields.items()}
        kw.setdefault("mech_rad", state0.mech_rad)
        out, state = model.step(coeffs, state, AxisInputs(cmd_rad=cmd_f(t), hinge_moment_nm=h,
                                                          engaged=eng_f(t), **kw), DT)
        surface = out.surface_rad
        rows.append(out)
        hs.append(h)
    rec = {name: np.array([getattr(r, name) for r in rows]) for name in model.AxisOutputs._fields}
    rec["t"] = np.arange(n) * DT
    rec["hinge_moment_nm"] = np.array(hs)
    return rec


def step_at(t0: float, before: float, after: float):
    return lambda t: after if t >= t0 else before


def time_to_fraction(t: np.ndarray, y: np.ndarray, y0: float, y1: float, frac: float) -> float:
    """First time ``y`` covers ``frac`` of the way from ``y0`` to ``y1``."""
    target = y0 + frac * (y1 - y0)
    hit = (y - target) * math.copysign(1.0, y1 - y0) >= 0
    if not hit.any():
        return math.nan
    return float(t[np.argmax(hit)])
