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

import numpy as np

from sim_plant import kernels
from sim_plant.params import SENSOR_NAMES, SensorParams

__all__ = ["SensorModel", "SENSOR_NAMES"]

_BLOCK = 1024


class SensorModel:
    """Stateful sensor error model (noise generator and delay lines), :meth:`reset` to restart.

    The arithmetic is :func:`sim_plant.kernels.sensor_sample`; this class owns the seeded generator
    (noise drawn in blocks of 1024 samples, times the standard deviation plus the bias) and the delay
    lines, so the plant's compiled full step can take them as arrays (:attr:`sp`, :attr:`buf`,
    :attr:`state`, :meth:`noise_row`).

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
        self.any_noise = bool(np.any(self.noise_sd > 0.0))
        self.sp, self._len = kernels.pack_sensors(params, SENSOR_NAMES)
        self.reset()

    def reset(self, truth: np.ndarray | None = None) -> None:
        """Restart the noise sequence from the seed; fill the delay lines with ``truth`` (the
        readings before the start are taken as constant), else with the first sample."""
        self._rng = np.random.default_rng(self.params.seed)
        n = 1 if self.n_aircraft is None else self.n_aircraft
        self.buf = np.zeros((n, self._len, len(SENSOR_NAMES)))
        self.state = np.zeros((n, 2))
        if truth is not None:
            self.buf[:] = np.asarray(truth, dtype=float).reshape(n, 1, len(SENSOR_NAMES))
            self.state[:, 1] = 1.0
        self._noise = None
        self._row = _BLOCK
        self._out = np.empty((n, len(SENSOR_NAMES)))

    def noise_row(self) -> np.ndarray:
        """Noise plus bias of the next sample, shape ``(18,)`` (or ``(N, 18)``): the generator draws
        a block of 1024 samples at a time (the bias rides on the block: one addition per sample)."""
        if not self.any_noise:
            return self.bias if self.n_aircraft is None else np.broadcast_to(self.bias, (self.n_aircraft, len(self.bias)))
        if self._row >= _BLOCK:
            shape = (_BLOCK, len(SENSOR_NAMES)) if self.n_aircraft is None else (_BLOCK, self.n_aircraft, len(SENSOR_NAMES))
            self._noise = self._rng.standard_normal(shape) * self.noise_sd + self.bias
            self._row = 0
        row = self._noise[self._row]
        self._row += 1
        return row

    def sample(self, truth: np.ndarray) -> np.ndarray:
        """Readings for this sample from the true values (shape ``(18,)`` or ``(N, 18)``)."""
        truth = np.asarray(truth, dtype=float)
        nb = self.noise_row()
        if self.n_aircraft is None:
            kernels.sensor_sample(np.ascontiguousarray(truth), nb, self.sp, self.buf[0], self.state[0], self._out[0])
            return self._out[0].copy()
        t2 = np.ascontiguousarray(truth.reshape(self.n_aircraft, len(SENSOR_NAMES)))
        nb2 = np.ascontiguousarray(nb)
        for i in range(self.n_aircraft):
            kernels.sensor_sample(t2[i], nb2[i], self.sp, self.buf[i], self.state[i], self._out[i])
        return self._out.copy()
