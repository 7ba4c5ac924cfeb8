"""The vectorised path: N independent aircraft stepped at once (DESIGN 4, offline mode, grids).

The same equations as :class:`sim_plant.eom.PlantModel` (written out again over numpy arrays, in the
same order of operations, so that a batch agrees with N single runs to round-off; the tests hold it
to 1e-9). Each aircraft has its own :class:`~sim_plant.params.AircraftParams`, reference (trim) and
wind. Arrays have a leading batch axis: states ``(N, 14)``, inputs ``(N, 5)``, gusts ``(N, 3)``;
internally the state is kept as ``(14, N)`` so that each state is one contiguous row.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from sim_plant import atmosphere as isa_mod
from sim_plant.eom import N_STATE, AeroReference, PlantModel
from sim_plant.params import AircraftParams, PlantParams
from sim_plant.trim import TrimResult

__all__ = ["BatchPlantModel", "batch_from_trims"]

_KEYS = ("m", "g", "S", "c", "b", "inv_vr", "de_r", "tab_r", "cos_ar", "sin_ar", "CX_r", "CZ_r", "Cm_r",
         "CXu", "CXa", "CXad", "CXq", "CXde", "CZu", "CZa", "CZad", "CZq", "CZde", "CZtab",
         "Cmu", "Cma", "Cmad", "Cmq", "Cmde", "Cmtab", "CYb", "CYbd", "CYp", "CYr", "CYda", "CYdr",
         "Clb", "Clp", "Clr", "Clda", "Cldr", "Cnb", "Cnbd", "Cnp", "Cnr", "Cnda", "Cndr",
         "c1", "c2", "c3", "c4", "c5", "c6", "c7", "c8", "c9", "thrust_max", "lapse", "lapse_strat",
         "inv_tau", "wn", "we", "wd")


class BatchPlantModel:
    """N aircraft, each with its own parameters, reference and wind.

    Parameters
    ----------
    aircraft : AircraftParams or sequence of N
    references : sequence of N AeroReference
    winds_ned_m_s : sequence of N 3-vectors, optional
    """

    def __init__(self, aircraft: AircraftParams | Sequence[AircraftParams], references: Sequence[AeroReference],
                 winds_ned_m_s: Sequence[Sequence[float]] | None = None) -> None:
        n = len(references)
        if n == 0:
            raise ValueError("references: expected at least one aircraft, got none")
        acs = [aircraft] * n if isinstance(aircraft, AircraftParams) else list(aircraft)
        if len(acs) != n:
            raise ValueError(f"aircraft: expected {n} (one per reference), got {len(acs)}")
        winds = [(0.0, 0.0, 0.0)] * n if winds_ned_m_s is None else [tuple(w) for w in winds_ned_m_s]
        if len(winds) != n:
            raise ValueError(f"winds_ned_m_s: expected {n} (one per reference), got {len(winds)}")
        self.models = [PlantModel(a, r, w) for a, r, w in zip(acs, references, winds)]
        self.n = n
        self.k = {key: np.array([m.constants[key] for m in self.models]) for key in _KEYS}
        self._has_wind = bool(np.any([w != (0.0, 0.0, 0.0) for w in winds]))
        self._has_bdot = bool(np.any(self.k["CYbd"] != 0.0) or np.any(self.k["Cnbd"] != 0.0))
        k = self.k
        self._inv_m = 1.0 / k["m"]
        self._half_b = 0.5 * k["b"]
        self._cxad = k["S"] * k["CXad"] * k["c"] * self._inv_m
        self._czad = k["S"] * k["CZad"] * k["c"] * self._inv_m
        self._cybd = k["S"] * k["CYbd"] * k["b"] * self._inv_m

    # ---- public API, leading batch axis -------------------------------------------------------
    def rhs(self, X: np.ndarray, U: np.ndarray, G: np.ndarray | None = None) -> np.ndarray:
        """State derivatives, ``(N, 14)`` from states ``(N, 14)``, inputs ``(N, 5)``, gusts ``(N, 3)``."""
        Xt, Ut, Gt = self._check(X, U, G)
        return self._rhs(Xt, Ut, Gt).T.copy()

    def step(self, X: np.ndarray, U: np.ndarray, G: np.ndarray | None = None, dt: float = 1e-3) -> np.ndarray:
        """One RK4 step of every aircraft; returns the new states ``(N, 14)``."""
        Xt, Ut, Gt = self._check(X, U, G)
        return self._rk4(Xt, Ut, Gt, dt).T.copy()

    def advance(self, X: np.ndarray, U: np.ndarray, n_steps: int, dt: float = 1e-3,
                G: np.ndarray | None = None) -> np.ndarray:
        """``n_steps`` RK4 steps with held inputs (and gusts); returns the final states ``(N, 14)``."""
        Xt, Ut, Gt = self._check(X, U, G)
        for _ in range(n_steps):
            Xt = self._rk4(Xt, Ut, Gt, dt)
        return Xt.T.copy()

    def _check(self, X, U, G):
        X = np.asarray(X, dtype=float)
        U = np.asarray(U, dtype=float)
        if X.shape != (self.n, N_STATE):
            raise ValueError(f"X: expected shape ({self.n}, {N_STATE}), got {X.shape}")
        if U.shape != (self.n, 5):
            raise ValueError(f"U: expected shape ({self.n}, 5), got {U.shape}")
        if G is None:
            G = np.zeros((self.n, 3))
        G = np.asarray(G, dtype=float)
        if G.shape != (self.n, 3):
            raise ValueError(f"G: expected shape ({self.n}, 3), got {G.shape}")
        return np.ascontiguousarray(X.T), np.ascontiguousarray(U.T), np.ascontiguousarray(G.T)

    # ---- the equations, state as (14, N) -------------------------------------------------------
    def _rk4(self, X, U, G, dt):
        h2 = 0.5 * dt
        k1 = self._rhs(X, U, G)
        k2 = self._rhs(X + h2 * k1, U, G)
        k3 = self._rhs(X + h2 * k2, U, G)
        k4 = self._rhs(X + dt * k3, U, G)
        Y = X + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
        Y[6:10] *= 1.0 / np.sqrt(Y[6] * Y[6] + Y[7] * Y[7] + Y[8] * Y[8] + Y[9] * Y[9])
        return Y

    def _rhs(self, X, U, G):
        k = self.k
        uu, vv, ww, p, q, r, q0, q1, q2, q3, _n, _e, h, thr = X
        de, da, dr, tab, throttle = U
        q00, q11, q22, q33 = q0 * q0, q1 * q1, q2 * q2, q3 * q3
        q01, q02, q03, q12, q13, q23 = q0 * q1, q0 * q2, q0 * q3, q1 * q2, q1 * q3, q2 * q3
        c11 = q00 + q11 - q22 - q33
        c12 = 2.0 * (q12 + q03)
        c13 = 2.0 * (q13 - q02)
        c21 = 2.0 * (q12 - q03)
        c22 = q00 - q11 + q22 - q33
        c23 = 2.0 * (q23 + q01)
        c31 = 2.0 * (q13 + q02)
        c32 = 2.0 * (q23 - q01)
        c33 = q00 - q11 - q22 + q33
        if self._has_wind:
            wn, we, wd = k["wn"], k["we"], k["wd"]
            wbx = c11 * wn + c12 * we + c13 * wd
            wby = c21 * wn + c22 * we + c23 * wd
            wbz = c31 * wn + c32 * we + c33 * wd
        else:
            wbx = wby = wbz = 0.0
        ua = uu - wbx - G[0]
        va = vv - wby - G[1]
        wa = ww - wbz - G[2]
        duw = ua * ua + wa * wa
        v2 = duw + va * va
        V = np.sqrt(v2)
        inv_v = 1.0 / V
        alpha = np.arctan2(wa, ua)
        beta = np.arcsin(va * inv_v)
        if h.max() <= isa_mod.H_TROPOPAUSE_M:
            # every aircraft in the troposphere: skip the stratosphere branch (exp, where)
            th = 1.0 - isa_mod.LAPSE_K_M * h / isa_mod.T0_K
            rho = isa_mod.RHO0_KG_M3 * th ** isa_mod.EXP_RHO
            sig_k = th ** k["lapse"]
        else:
            tropo = h <= isa_mod.H_TROPOPAUSE_M
            th = 1.0 - isa_mod.LAPSE_K_M * np.where(tropo, h, isa_mod.H_TROPOPAUSE_M) / isa_mod.T0_K
            rho_s = isa_mod.RHO11_KG_M3 * np.exp(-isa_mod.K_STRAT_1_M * (np.maximum(h, isa_mod.H_TROPOPAUSE_M)
                                                                           - isa_mod.H_TROPOPAUSE_M))
            rho = np.where(tropo, isa_mod.RHO0_KG_M3 * th ** isa_mod.EXP_RHO, rho_s)
            sig_k = np.where(tropo, th ** k["lapse"], (rho_s / isa_mod.RHO0_KG_M3) ** k["lapse_strat"])
        qbar = 0.5 * rho * v2
        qS = qbar * k["S"]
        uhat = V * k["inv_vr"] - 1.0
        qhat = q * k["c"] * inv_v
        phat = p * self._half_b * inv_v
        rhat = r * self._half_b * inv_v
        dde = de - k["de_r"]
        dtab = tab - k["tab_r"]
        CX0 = k["CX_r"] + k["CXu"] * uhat + k["CXa"] * alpha + k["CXq"] * qhat + k["CXde"] * dde
        CZ0 = (k["CZ_r"] + k["CZu"] * uhat + k["CZa"] * alpha + k["CZq"] * qhat + k["CZde"] * dde
               + k["CZtab"] * dtab)
        Cm0 = (k["Cm_r"] + k["Cmu"] * uhat + k["Cma"] * alpha + k["Cmq"] * qhat + k["Cmde"] * dde
               + k["Cmtab"] * dtab)
        CY0 = k["CYb"] * beta + k["CYp"] * phat + k["CYr"] * rhat + k["CYda"] * da + k["CYdr"] * dr
        Cl = k["Clb"] * beta + k["Clp"] * phat + k["Clr"] * rhat + k["Clda"] * da + k["Cldr"] * dr
        Cn0 = k["Cnb"] * beta + k["Cnp"] * phat + k["Cnr"] * rhat + k["Cnda"] * da + k["Cndr"] * dr
        inv_m, g = self._inv_m, k["g"]
        fx0 = (qS * CX0 + thr * k["cos_ar"]) * inv_m
        fy0 = qS * CY0 * inv_m
        fz0 = (qS * CZ0 - thr * k["sin_ar"]) * inv_m
        ax0 = r * vv - q * ww + fx0 + g * c13
        ay0 = p * ww - r * uu + fy0 + g * c23
        az0 = q * uu - p * vv + fz0 + g * c33
        axa = ax0 + q * wbz - r * wby
        aya = ay0 + r * wbx - p * wbz
        aza = az0 + p * wby - q * wbx
        kx = qbar * self._cxad * inv_v
        kz = qbar * self._czad * inv_v
        adot = (ua * aza - wa * axa) / (duw - ua * kz + wa * kx)
        out = np.empty_like(X)
        out[0] = ax0 + kx * adot
        out[2] = az0 + kz * adot
        Cm = Cm0 + k["Cmad"] * (adot * k["c"] * inv_v)
        if self._has_bdot:
            ky = qbar * self._cybd * inv_v
            sq = np.sqrt(duw)
            bdot = (aya * duw - va * (ua * (axa + kx * adot) + wa * (aza + kz * adot))) / (v2 * sq - ky * duw)
            out[1] = ay0 + ky * bdot
            Cn = Cn0 + k["Cnbd"] * bdot * k["b"] * inv_v
        else:
            out[1] = ay0
            Cn = Cn0
        qSb = qS * k["b"]
        L = qSb * Cl
        M = qS * k["c"] * Cm
        N = qSb * Cn
        c2 = k["c2"]
        out[3] = (k["c1"] * r + c2 * p) * q + k["c3"] * L + k["c4"] * N
        out[4] = k["c5"] * p * r - k["c6"] * (p * p - r * r) + k["c7"] * M
        out[5] = (k["c8"] * p - c2 * r) * q + k["c4"] * L + k["c9"] * N
        out[6] = -0.5 * (q1 * p + q2 * q + q3 * r)
        out[7] = 0.5 * (q0 * p - q3 * q + q2 * r)
        out[8] = 0.5 * (q3 * p + q0 * q - q1 * r)
        out[9] = 0.5 * (-q2 * p + q1 * q + q0 * r)
        out[10] = c11 * uu + c21 * vv + c31 * ww
        out[11] = c12 * uu + c22 * vv + c32 * ww
        out[12] = -(c13 * uu + c23 * vv + c33 * ww)
        out[13] = (k["thrust_max"] * np.clip(throttle, 0.0, 1.0) * sig_k - thr) * k["inv_tau"]
        return out


def batch_from_trims(params: PlantParams | Sequence[PlantParams], trims: Sequence[TrimResult]
                     ) -> tuple[BatchPlantModel, np.ndarray, np.ndarray]:
    """A batch model with the trims as references, and their states ``(N, 14)`` and inputs ``(N, 5)``."""
    plist = [params] * len(trims) if isinstance(params, PlantParams) else list(params)
    model = BatchPlantModel([p.aircraft for p in plist], [t.reference for t in trims],
                            [p.turbulence.wind_ned_m_s for p in plist])
    X = np.array([t.state for t in trims])
    U = np.array([t.inputs.as_tuple() for t in trims])
    return model, X, U
