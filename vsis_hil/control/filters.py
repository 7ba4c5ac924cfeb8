"""Sensor-conditioning filters of the INDI law (paper section III.A), as small value objects.

A filter is designed once from its cutoff, damping and the sample time, and then stepped with an
explicit state: ``y, state = f.step(state, u)``. One filter object serves many channels at once:
the coefficients broadcast over a trailing channel axis, so the three angular accelerations and the
three measured surface deflections pass through *one* second-order filter object. That is the
synchronisation INDI needs: ``omega_dot_0`` and ``delta_0`` in eq. 11 must be equally delayed, and
the simplest way to guarantee it is that they are the very same filter.

Discretisation: Tustin (bilinear) with the frequency prewarped at the filter's natural frequency, so
the discrete filter's gain and phase at ``omega`` equal the continuous ones and no extra sample of
pure delay is added (a zero-order-hold equivalent would add half a sample of lag on sampled
signals). At 1 kHz and 20 rad/s the prewarp changes the frequency by 3e-5 relative, which is
immaterial, but it keeps the design exact at any sample rate. The filters are realised in
transposed direct form II (``order`` states per channel).

:func:`tdf2_step_1` and :func:`tdf2_step_2` are the same recursions as numba kernels on flat coefficient
and state rows, stepping every channel in place (the compiled law tick calls them);
:meth:`DiscreteFilter.step` is the value-object form for Python callers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = ["DiscreteFilter", "low_pass_1", "low_pass_2", "group_delay_s", "tdf2_step_1", "tdf2_step_2"]


@dataclass(frozen=True, eq=False)
class DiscreteFilter:
    """A discrete linear filter ``b(z)/a(z)`` applied channel-wise.

    Attributes
    ----------
    b, a : ndarray, shape (order + 1, n_channels)
        Numerator and denominator coefficients in powers of ``z^-1``, ``a[0] == 1``.
    dt_s : float
        Sample time the filter was designed for, s.
    """

    b: np.ndarray
    a: np.ndarray
    dt_s: float

    @property
    def order(self) -> int:
        return self.b.shape[0] - 1

    @property
    def n_channels(self) -> int:
        return self.b.shape[1]

    def __post_init__(self) -> None:
        # coefficient rows as separate arrays: indexing a 2-D array in the 1 kHz loop costs more
        # than the arithmetic itself
        object.__setattr__(self, "_b", tuple(np.array(r) for r in self.b))
        object.__setattr__(self, "_a", tuple(np.array(r) for r in self.a))

    def init(self, u0) -> tuple[np.ndarray, ...]:
        """State in steady state for a constant input ``u0`` (scalar or shape (n_channels,)).

        Returns
        -------
        tuple of ``order`` ndarrays, each shape (n_channels,)
        """
        u = np.broadcast_to(np.asarray(u0, dtype=float), (self.n_channels,))
        y = u * self.b.sum(axis=0) / self.a.sum(axis=0)
        state = [np.zeros(self.n_channels)] * self.order
        acc = np.zeros(self.n_channels)
        for i in range(self.order, 0, -1):
            acc = self.b[i] * u - self.a[i] * y + acc
            state[i - 1] = acc
        return tuple(state)

    def step(self, state: tuple[np.ndarray, ...], u):
        """One sample: returns ``(y, new_state)``; ``state`` is not modified.

        Parameters
        ----------
        state : tuple of ``order`` ndarrays, each shape (n_channels,)
        u : ndarray, shape (n_channels,)

        Returns
        -------
        y : ndarray, shape (n_channels,)
        new_state : tuple of ndarrays
        """
        b, a = self._b, self._a
        y = b[0] * u + state[0]
        n = len(state)
        if n == 1:
            return y, (b[1] * u - a[1] * y,)
        if n == 2:
            return y, (b[1] * u - a[1] * y + state[1], b[2] * u - a[2] * y)
        new = [b[i] * u - a[i] * y + state[i] for i in range(1, n)]
        new.append(b[n] * u - a[n] * y)
        return y, tuple(new)

    def frequency_response(self, omega_rad_s) -> np.ndarray:
        """Complex response at ``omega_rad_s`` (shape (n,)), per channel: shape (n, n_channels)."""
        w = np.asarray(omega_rad_s, dtype=float)
        zinv = np.exp(-1j * w * self.dt_s)[:, None]
        powers = zinv[..., None] ** np.arange(self.order + 1)  # (n, 1, order+1)
        num = np.einsum("nck,kc->nc", np.broadcast_to(powers, (w.size, self.n_channels, self.order + 1)), self.b)
        den = np.einsum("nck,kc->nc", np.broadcast_to(powers, (w.size, self.n_channels, self.order + 1)), self.a)
        return num / den


@njit(cache=True)
def tdf2_step_1(b0, b1, a1, s0, u, y) -> None:
    """First-order filter, transposed direct form II, one sample over the channels, in place.

    ``b0, b1, a1`` are the coefficient rows ``b[0], b[1], a[1]`` of :class:`DiscreteFilter`, ``s0``
    the state row (advanced), ``u`` the input, ``y`` receives the output; float64, shape (n_channels,).
    """
    for i in range(u.shape[0]):
        yi = b0[i] * u[i] + s0[i]
        s0[i] = b1[i] * u[i] - a1[i] * yi
        y[i] = yi


@njit(cache=True)
def tdf2_step_2(b0, b1, b2, a1, a2, s0, s1, u, y) -> None:
    """Second-order filter, transposed direct form II, one sample over the channels, in place."""
    for i in range(u.shape[0]):
        yi = b0[i] * u[i] + s0[i]
        s0[i] = b1[i] * u[i] - a1[i] * yi + s1[i]
        s1[i] = b2[i] * u[i] - a2[i] * yi
        y[i] = yi


def _channels(value, n_channels: int | None) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    if n_channels is not None:
        arr = np.broadcast_to(arr, (n_channels,)).copy()
    if arr.ndim != 1:
        raise ValueError(f"expected a scalar or a 1-D array of per-channel values, got shape {arr.shape}")
    return arr


def _prewarp(omega: np.ndarray, dt_s: float) -> np.ndarray:
    if np.any(omega * dt_s >= math.pi):
        raise ValueError(f"cutoff at or above the Nyquist frequency {math.pi / dt_s:.6g} rad/s")
    return 2.0 / dt_s * np.tan(omega * dt_s / 2.0)


def low_pass_1(cutoff_rad_s, dt_s: float, n_channels: int | None = None) -> DiscreteFilter:
    """First-order low pass ``w / (s + w)``, Tustin with prewarp at ``w``.

    ``cutoff_rad_s`` may be a scalar or one value per channel.
    """
    w = _channels(cutoff_rad_s, n_channels)
    if np.any(w <= 0):
        raise ValueError(f"cutoff must be > 0 rad/s, got {w.tolist()}")
    wp = _prewarp(w, dt_s)
    k = 2.0 / dt_s
    den0 = k + wp
    b = np.stack([wp / den0, wp / den0])
    a = np.stack([np.ones_like(w), (wp - k) / den0])
    return DiscreteFilter(b=b, a=a, dt_s=float(dt_s))


def low_pass_2(omega_rad_s, zeta, dt_s: float, n_channels: int | None = None) -> DiscreteFilter:
    """Second-order low pass ``w^2 / (s^2 + 2 zeta w s + w^2)``, Tustin with prewarp at ``w``.

    The paper's angular-acceleration filter is ``omega = 20 rad/s, zeta = 1`` (section III.A).
    """
    w = _channels(omega_rad_s, n_channels)
    z = np.broadcast_to(_channels(zeta, None), w.shape).astype(float)
    if np.any(w <= 0) or np.any(z <= 0):
        raise ValueError(f"omega and zeta must be > 0, got omega {w.tolist()}, zeta {z.tolist()}")
    wp = _prewarp(w, dt_s)
    k = 2.0 / dt_s
    # s = k (1 - z^-1) / (1 + z^-1) in  wp^2 / (s^2 + 2 z wp s + wp^2), times (1 + z^-1)^2
    d0 = k * k + 2 * z * wp * k + wp * wp
    d1 = 2 * wp * wp - 2 * k * k
    d2 = k * k - 2 * z * wp * k + wp * wp
    n0 = wp * wp
    b = np.stack([n0, 2 * n0, n0]) / d0
    a = np.stack([np.ones_like(w), d1 / d0, d2 / d0])
    return DiscreteFilter(b=b, a=a, dt_s=float(dt_s))


def group_delay_s(filt: DiscreteFilter, omega_rad_s: float = 1e-3) -> np.ndarray:
    """Group delay ``-d(phase)/d(omega)`` per channel at ``omega_rad_s``, s.

    At low frequency a ``w/(s+w)`` filter delays by ``1/w`` and ``w^2/(s^2+2 zeta w s+w^2)`` by
    ``2 zeta / w`` (0.1 s for the paper's 20 rad/s, zeta 1).
    """
    h = 1e-4 * max(omega_rad_s, 1e-3)
    ph = np.unwrap(np.angle(filt.frequency_response([omega_rad_s - h, omega_rad_s + h])), axis=0)
    return -(ph[1] - ph[0]) / (2 * h)
