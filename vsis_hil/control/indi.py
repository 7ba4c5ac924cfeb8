"""INDI inner loop (eq. 11) and pseudo-control hedging (eq. 13).

With the first-order expansion ``omega_dot ~ omega_dot_0 + J^-1 Mc (u - delta_0)`` at each 1 kHz
sample, the surface command that delivers the virtual control ``nu`` (demanded body angular
acceleration) is::

    u = Mc^-1 J (nu - omega_dot_0) + delta_0                                     (eq. 11)

``omega_dot_0`` and ``delta_0`` are the measured angular acceleration and surface deflections after
the same second-order filter (see :mod:`vsis_hil.control.filters`). ``Mc`` is the controller model's
effectiveness at the measured dynamic pressure; the inverse is cached in an :class:`Allocation` and
recomputed only when the dynamic pressure has moved by more than a threshold.

**2-axis allocation** (no rudder servo): with ``B = J^-1 Mc`` the acceleration per rad of
``[da, de, dr]``, the increment of ``[da, de]`` solves the roll and pitch rows of ``B`` restricted
to the aileron and elevator columns, ``[dp_dot, dq_dot] = B[:2, :2] [d_da, d_de]``. It delivers the
demanded roll and pitch accelerations exactly, including the aileron's share through ``Ixz`` and
``Cn_da``, and leaves yaw to the airframe; the rudder is not commanded (its command is held at its
measured position). With a rudder servo, ``B`` is inverted whole, which is eq. 11.

**Pseudo-control hedging** (eq. 13): ``nu_h = J^-1 Mc (u_cmd - delta)``, the acceleration that was
commanded but not delivered. The command of the previous sample is compared with the deflection
measured now (raw, not filtered): with an ideal actuator the two are equal and the hedge is zero,
and the hedge sees exactly what the servos fail to achieve: position or rate saturation, torque
limiting, and actuator lag (which is why a transport lag makes the hedge over-correct).

**Compiled form.** ``B = J^-1 Mc`` is linear in the dynamic pressure, ``B = qbar B_1``, so its
inverse is ``B_1^-1 / qbar``: :func:`allocation_per_qbar` computes ``B_1`` and its (3- or 2-axis)
inverse once at init, and the kernels :func:`increment_at` and :func:`hedge_at` apply them at the
cached dynamic pressure (equal to :func:`allocation`'s matrices to round-off, a few 1e-16 relative).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from vsis_hil.control.model import AircraftModel

__all__ = ["Allocation", "allocation", "increment", "hedge", "allocation_per_qbar", "increment_at", "hedge_at"]


@dataclass(frozen=True, eq=False)
class Allocation:
    """Cached effectiveness and its inverse at one dynamic pressure.

    Attributes
    ----------
    qbar_pa : float
        Dynamic pressure the matrices were computed at, Pa.
    b : tuple of 3 tuples of 3 floats
        ``B = J^-1 Mc``, rad/s^2 per rad, columns ``[da, de, dr]``.
    g : tuple of 3 tuples of 3 floats
        Increment gain: ``du = g (nu - omega_dot_0)``; ``B^-1 = Mc^-1 J`` with a rudder, the 2-axis
        inverse padded with zeros (rudder row and yaw column) without.
    three_axis : bool
    """

    qbar_pa: float
    b: tuple
    g: tuple
    three_axis: bool

    def as_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.b), np.array(self.g)


def allocation(model: AircraftModel, qbar_pa: float, three_axis: bool) -> Allocation:
    """Compute :class:`Allocation` at ``qbar_pa`` (called at init and when qbar moves)."""
    b = model.effectiveness(qbar_pa)
    if three_axis:
        g = np.linalg.inv(b)
    else:
        g = np.zeros((3, 3))
        g[:2, :2] = np.linalg.inv(b[:2, :2])
    return Allocation(qbar_pa=float(qbar_pa),
                      b=tuple(tuple(float(v) for v in row) for row in b),
                      g=tuple(tuple(float(v) for v in row) for row in g),
                      three_axis=three_axis)


def increment(alloc: Allocation, e_p: float, e_q: float, e_r: float) -> tuple[float, float, float]:
    """``du = g (nu - omega_dot_0)`` for the acceleration error ``(e_p, e_q, e_r)``, rad."""
    (g00, g01, g02), (g10, g11, g12), (g20, g21, g22) = alloc.g
    return (g00 * e_p + g01 * e_q + g02 * e_r,
            g10 * e_p + g11 * e_q + g12 * e_r,
            g20 * e_p + g21 * e_q + g22 * e_r)


def hedge(alloc: Allocation, d_a: float, d_e: float, d_r: float) -> tuple[float, float, float]:
    """``nu_h = B (u_cmd - delta)`` (eq. 13), rad/s^2, for the undelivered deflection ``d_*``."""
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = alloc.b
    if not alloc.three_axis:
        d_r = 0.0
    return (b00 * d_a + b01 * d_e + b02 * d_r,
            b10 * d_a + b11 * d_e + b12 * d_r,
            b20 * d_a + b21 * d_e + b22 * d_r)


def allocation_per_qbar(model: AircraftModel, three_axis: bool) -> tuple[np.ndarray, np.ndarray]:
    """``(B_1, G_1)`` per Pa, each flattened row-major to shape (9,): ``B = qbar B_1`` and the
    increment gain ``g = G_1 / qbar`` (3-axis inverse, or the 2-axis one padded with zeros)."""
    b1 = np.linalg.solve(model.j, model.mc_per_qbar)
    g1 = np.zeros((3, 3))
    if three_axis:
        g1[:, :] = np.linalg.inv(b1)
    else:
        g1[:2, :2] = np.linalg.inv(b1[:2, :2])
    return b1.ravel().copy(), g1.ravel().copy()


@njit(cache=True)
def increment_at(g1, qbar_pa: float, e_p: float, e_q: float, e_r: float) -> tuple[float, float, float]:
    """Eq. 11 increment ``du = (G_1 / qbar) (nu - omega_dot_0)``, rad; ``g1`` shape (9,)."""
    return ((g1[0] * e_p + g1[1] * e_q + g1[2] * e_r) / qbar_pa,
            (g1[3] * e_p + g1[4] * e_q + g1[5] * e_r) / qbar_pa,
            (g1[6] * e_p + g1[7] * e_q + g1[8] * e_r) / qbar_pa)


@njit(cache=True)
def hedge_at(b1, qbar_pa: float, three_axis: bool, d_a: float, d_e: float, d_r: float
             ) -> tuple[float, float, float]:
    """Eq. 13 hedge ``nu_h = qbar B_1 (u_cmd - delta)``, rad/s^2; ``b1`` shape (9,)."""
    if not three_axis:
        d_r = 0.0
    return (qbar_pa * (b1[0] * d_a + b1[1] * d_e + b1[2] * d_r),
            qbar_pa * (b1[3] * d_a + b1[4] * d_e + b1[5] * d_r),
            qbar_pa * (b1[6] * d_a + b1[7] * d_e + b1[8] * d_r))
