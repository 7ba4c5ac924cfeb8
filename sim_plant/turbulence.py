"""Atmospheric disturbances: Dryden turbulence (MIL-F-8785C) and a constant wind.

The Dryden spectra, body axes, at airspeed ``V`` and scale lengths ``L``::

    H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + L_u/V s)
    H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) L_v/V s) / (1 + L_v/V s)^2     (H_w likewise)

discretised at the plant step with the white-noise input held over a step (matrix exponential) and
scaled so that each gust component has exactly the variance ``sigma^2`` in steady state.
Intensities and scale lengths follow MIL-F-8785C: below 1000 ft the low-altitude model
(``W20`` = 15 kt light, 30 kt moderate), above 2000 ft ``L = 1750 ft`` with ``sigma`` = 1.5 m/s
(light) and 3.0 m/s (moderate) (our reading of the exceedance chart, an assumption), linear in
between. Filter coefficients are computed once for the reference airspeed and altitude. Only the
translational gusts are modelled (no rotary gusts); the gust rate does not enter the alpha-dot
terms (:mod:`sim_plant.eom`).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from sim_plant import kernels
from sim_plant.params import TurbulenceParams

__all__ = ["DrydenTurbulence", "dryden_parameters"]

_FT = 0.3048
_KT = 0.514444
_W20 = {"light": 15.0 * _KT, "moderate": 30.0 * _KT}
_SIGMA_HIGH = {"light": 1.5, "moderate": 3.0}
_BLOCK = 1024


def dryden_parameters(intensity: str, alt_m: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """MIL-F-8785C intensities and scale lengths at an altitude.

    Returns
    -------
    ((sigma_u, sigma_v, sigma_w) [m/s], (L_u, L_v, L_w) [m])
    """
    if intensity == "off":
        return (0.0, 0.0, 0.0), (1.0, 1.0, 1.0)
    if intensity not in _W20:
        raise ValueError(f"turbulence intensity: expected off, light or moderate, got {intensity!r}")

    def low(h_ft: float):
        h_ft = max(h_ft, 10.0)
        k = 0.177 + 0.000823 * h_ft
        sw = 0.1 * _W20[intensity]
        su = sw / k ** 0.4
        lu = h_ft / k ** 1.2 * _FT
        return (su, su, sw), (lu, lu, h_ft * _FT)

    high = ((_SIGMA_HIGH[intensity],) * 3, (1750.0 * _FT,) * 3)
    h_ft = alt_m / _FT
    if h_ft <= 1000.0:
        return low(h_ft)
    if h_ft >= 2000.0:
        return high
    f = (h_ft - 1000.0) / 1000.0
    lo = low(1000.0)
    return (tuple((1 - f) * a + f * b for a, b in zip(lo[0], high[0])),
            tuple((1 - f) * a + f * b for a, b in zip(lo[1], high[1])))


def _discrete_filter(tau_s: float, second_order: bool, dt_s: float, sigma: float):
    """``(Ad, Bd, C)`` of a unit-PSD-shaped filter scaled to output standard deviation ``sigma``."""
    if second_order:
        # (1 + sqrt(3) tau s) / (1 + tau s)^2 in controllable canonical form
        A = np.array([[0.0, 1.0], [-1.0 / tau_s ** 2, -2.0 / tau_s]])
        B = np.array([[0.0], [1.0]])
        C = np.array([[1.0 / tau_s ** 2, math.sqrt(3.0) / tau_s]])
    else:
        A = np.array([[-1.0 / tau_s]])
        B = np.array([[1.0]])
        C = np.array([[1.0 / tau_s]])
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A
    M[:n, n:] = B
    E = scipy.linalg.expm(M * dt_s)
    Ad, Bd = E[:n, :n], E[:n, n:]
    P = scipy.linalg.solve_discrete_lyapunov(Ad, Bd @ Bd.T)
    var = float((C @ P @ C.T)[0, 0])
    return Ad, Bd, C * (sigma / math.sqrt(var)) if var > 0 else C * 0.0


class DrydenTurbulence:
    """Seeded Dryden gust generator; :meth:`step` returns body-axis gust velocities [m/s].

    Parameters
    ----------
    params : TurbulenceParams
    tas_m_s, alt_m : float
        reference airspeed and altitude for the spectra.
    dt_s : float
        plant step.
    n_aircraft : int, optional
        ``None``: :meth:`step` returns a tuple of 3 floats; else an array ``(N, 3)``, each aircraft
        with its own gust sequence.
    """

    def __init__(self, params: TurbulenceParams, tas_m_s: float, alt_m: float, dt_s: float,
                 n_aircraft: int | None = None) -> None:
        self.params = params
        self.enabled = params.intensity != "off"
        self.n_aircraft = n_aircraft
        sigma, length = dryden_parameters(params.intensity, alt_m)
        if params.scale_length_m is not None:
            length = (params.scale_length_m,) * 3
        self.sigma_m_s = sigma
        self.scale_length_m = length
        self._filters = [_discrete_filter(L / tas_m_s, i > 0, dt_s, s)
                         for i, (s, L) in enumerate(zip(sigma, length))]
        #: the packed filters of :func:`sim_plant.kernels.dryden_step`
        self.t = kernels.pack_dryden(self._filters)
        self.reset()

    def reset(self) -> None:
        """Restart from the seed with the filters at rest."""
        self._rng = np.random.default_rng(self.params.seed)
        n = 1 if self.n_aircraft is None else self.n_aircraft
        self.tx = np.zeros((n, 5))
        self._gust = np.zeros((n, 3))
        self._w = None
        self._row = _BLOCK

    def white_noise(self) -> np.ndarray:
        """The filters' white-noise input for the next step, shape ``(3,)`` (one aircraft, drawn 1024
        steps at a time: the same sequence as one draw per step) or ``(3, N)``."""
        if self.n_aircraft is not None:
            return self._rng.standard_normal((3, self.n_aircraft))
        if self._row >= _BLOCK:
            self._w = self._rng.standard_normal((_BLOCK, 3))
            self._row = 0
        w = self._w[self._row]
        self._row += 1
        return w

    def step_into(self, gust: np.ndarray) -> None:
        """One aircraft: this step's gust velocities into ``gust`` (3) [m/s], then advance
        (:func:`sim_plant.kernels.dryden_step`); zeros when the turbulence is off."""
        if self.enabled:
            kernels.dryden_step(self.tx[0], self.t, self.white_noise(), gust)
        else:
            gust[:] = 0.0

    def step(self):
        """Gust velocities for this step: ``(ug, vg, wg)`` (or ``(N, 3)``)."""
        if not self.enabled:
            return (0.0, 0.0, 0.0) if self.n_aircraft is None else np.zeros((self.n_aircraft, 3))
        if self.n_aircraft is None:
            g = self._gust[0]
            self.step_into(g)
            return (float(g[0]), float(g[1]), float(g[2]))
        w = np.ascontiguousarray(self.white_noise().T)
        for i in range(self.n_aircraft):
            kernels.dryden_step(self.tx[i], self.t, w[i], self._gust[i])
        return self._gust.copy()
