"""The batch path: N independent aircraft stepped at once (DESIGN 4, offline mode, grids).

The kernels of the single aircraft (:mod:`sim_plant.kernels`) run per aircraft inside compiled
batch drivers (``prange`` over the batch axis), so a batch equals N single runs bit for bit. Each
aircraft has its own :class:`~sim_plant.params.AircraftParams`, reference (trim) and wind, packed
into one row of :attr:`BatchPlantModel.K`. Arrays have a leading batch axis: states ``(N, 14)``,
inputs ``(N, 5)``, gusts ``(N, 3)``.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from sim_plant import kernels
from sim_plant.eom import N_STATE, AeroReference, PlantModel
from sim_plant.params import AircraftParams, PlantParams
from sim_plant.trim import TrimResult

__all__ = ["BatchPlantModel", "batch_from_trims"]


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
        #: packed parameters, one row per aircraft (:func:`sim_plant.kernels.pack_plant`)
        self.K = np.ascontiguousarray(np.array([m.k for m in self.models]))
        self._work = np.zeros((n, kernels.N_WORK))

    # ---- public API, leading batch axis -------------------------------------------------------
    def rhs(self, X: np.ndarray, U: np.ndarray, G: np.ndarray | None = None) -> np.ndarray:
        """State derivatives, ``(N, 14)`` from states ``(N, 14)``, inputs ``(N, 5)``, gusts ``(N, 3)``."""
        X, U, G = self._check(X, U, G)
        XD = np.empty_like(X)
        kernels.batch_rhs(X, U, G, self.K, XD, np.empty((self.n, kernels.N_AUX)))
        return XD

    def step(self, X: np.ndarray, U: np.ndarray, G: np.ndarray | None = None, dt: float = 1e-3) -> np.ndarray:
        """One RK4 step of every aircraft; returns the new states ``(N, 14)``."""
        return self.advance(X, U, 1, dt, G)

    def advance(self, X: np.ndarray, U: np.ndarray, n_steps: int, dt: float = 1e-3,
                G: np.ndarray | None = None) -> np.ndarray:
        """``n_steps`` RK4 steps with held inputs (and gusts); returns the final states ``(N, 14)``."""
        X, U, G = self._check(X, U, G)
        X = X.copy()
        kernels.batch_advance(X, U, G, self.K, float(dt), int(n_steps), self._work)
        return X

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
        return np.ascontiguousarray(X), np.ascontiguousarray(U), np.ascontiguousarray(G)


def batch_from_trims(params: PlantParams | Sequence[PlantParams], trims: Sequence[TrimResult]
                     ) -> tuple[BatchPlantModel, np.ndarray, np.ndarray]:
    """A batch model with the trims as references, and their states ``(N, 14)`` and inputs ``(N, 5)``."""
    plist = [params] * len(trims) if isinstance(params, PlantParams) else list(params)
    model = BatchPlantModel([p.aircraft for p in plist], [t.reference for t in trims],
                            [p.turbulence.wind_ned_m_s for p in plist])
    X = np.array([t.state for t in trims])
    U = np.array([t.inputs.as_tuple() for t in trims])
    return model, X, U
