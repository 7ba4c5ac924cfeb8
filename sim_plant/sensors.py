"""Sensor models: noise, bias, delay and quantisation of the plant's readings (DESIGN 4, issue 3).

Each reading of :data:`~sim_plant.params.SENSOR_NAMES` is ``quantise(true(t - delay) + bias + noise)``:
white Gaussian noise from a seeded :class:`numpy.random.Generator`, a constant bias, a transport delay
in whole samples of the plant rate and a quantisation step (defaults: the DBC resolution, so the CAN
encoding adds nothing). The sensors measure in the fuselage reference axes (rates, angular
accelerations, attitude, load factors at the accelerometer location); see :mod:`sim_plant.eom`.

:class:`SensorModel` works on one aircraft (truth shape ``(18,)``) or a batch (``(N, 18)``), each
aircraft with its own noise sequence drawn from the same generator.
"""

from __future__ import annotations

import math

import numpy as np

from sim_plant.params import SENSOR_NAMES, SensorParams

__all__ = ["SensorModel", "SENSOR_NAMES"]

_PSI = SENSOR_NAMES.index("psi_rad")
_BLOCK = 1024


class SensorModel:
    """Stateful sensor error model (noise generator and delay lines), :meth:`reset` to restart.

    Parameters
    ----------
    params : SensorParams
    n_aircraft : int, optional
        ``None`` for one aircraft (readings shape ``(18,)``), else the batch size.
    """

    def __init__(self, params: SensorParams, n_aircraft: int | None = None) -> None:
        self.params = params
        self.n_aircraft = n_aircraft
        ch = [params.channel(n) for n in SENSOR_NAMES]
        self.noise_sd = np.array([c.noise_sd for c in ch]) if params.noise else np.zeros(len(ch))
        self.bias = np.array([c.bias for c in ch])
        self.delay = np.array([c.delay_samples for c in ch], dtype=int)
        self.quantum = np.array([c.quantum for c in ch])
        self._has_q = self.quantum > 0.0
        self._all_q = bool(np.all(self._has_q))
        self._q_safe = np.where(self._has_q, self.quantum, 1.0)
        self._inv_q = 1.0 / self._q_safe
        self._any_noise = bool(np.any(self.noise_sd > 0.0))
        self._any_delay = bool(np.any(self.delay > 0))
        self._len = int(self.delay.max()) + 1
        self.reset()

    def reset(self, truth: np.ndarray | None = None) -> None:
        """Restart the noise sequence from the seed; fill the delay lines with ``truth`` (the
        readings before the start are taken as constant)."""
        self._rng = np.random.default_rng(self.params.seed)
        self._k = 0
        shape = (len(SENSOR_NAMES),) if self.n_aircraft is None else (self.n_aircraft, len(SENSOR_NAMES))
        self._buf = np.zeros((self._len,) + shape)
        if truth is not None:
            self._buf[:] = np.asarray(truth, dtype=float)
        self._filled = truth is not None
        self._noise = None
        self._row = _BLOCK

    def _noise_row(self) -> np.ndarray:
        if self._row >= _BLOCK:
            shape = (_BLOCK, len(SENSOR_NAMES)) if self.n_aircraft is None else (_BLOCK, self.n_aircraft, len(SENSOR_NAMES))
            # the bias rides on the noise block: one addition per sample instead of two
            self._noise = self._rng.standard_normal(shape) * self.noise_sd + self.bias
            self._row = 0
        row = self._noise[self._row]
        self._row += 1
        return row

    def sample(self, truth: np.ndarray) -> np.ndarray:
        """Readings for this sample from the true values (shape ``(18,)`` or ``(N, 18)``)."""
        truth = np.asarray(truth, dtype=float)
        if self._any_delay:
            if not self._filled:
                self._buf[:] = truth
                self._filled = True
            k = self._k % self._len
            self._buf[k] = truth
            idx = (self._k - self.delay) % self._len
            cols = np.arange(len(SENSOR_NAMES))
            val = self._buf[idx, ..., cols].T if self.n_aircraft is not None else self._buf[idx, cols]
            self._k += 1
        else:
            val = truth
        val = val + (self._noise_row() if self._any_noise else self.bias)
        if self._all_q:
            val = np.round(val * self._inv_q) * self.quantum
        else:
            val = np.where(self._has_q, np.round(val * self._inv_q) * self._q_safe, val)
        val[..., _PSI] %= 2.0 * math.pi
        return val
