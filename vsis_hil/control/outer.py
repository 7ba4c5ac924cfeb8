"""Outer loop: Euler kinematics, linear controller (eq. 18-20) and sideslip controller (eq. 12).

**Euler-rate mapping.** The linear controller works on Euler angles (its pitch and roll loops close
on ``theta`` and ``phi``, which is what the pilot and the reference models speak), INDI on body
accelerations. Measured Euler rates come from the body rates by the kinematics::

    phi_dot   = p + (q sin(phi) + r cos(phi)) tan(theta)
    theta_dot = q cos(phi) - r sin(phi)

and the demanded Euler accelerations go back to body accelerations through the exact time
derivative of those equations (:func:`body_accel_from_euler`), the rate-product terms evaluated with
the measured (filtered) rates. The yaw axis is demanded in body axes directly (eq. 20). The mapping
is singular at 90 deg of bank or pitch; cosines are floored at ``euler_cos_min`` there.

**Sideslip controller** (eq. 12). The signs follow from the body-axis side-force equation with the
usual conventions (beta > 0 for wind from the right, r > 0 nose right, ny the lateral specific force
in g)::

    beta_dot ~ v_dot / V = (p w - r u + g cos(theta) sin(phi) + g ny) / V

Demanding a PI sideslip dynamics ``beta_dot = K_beta (beta_cmd - beta) + K_beta_I int(beta_cmd - beta)``
and solving for the yaw rate gives::

    r_mod = (w p + f_y) / u - (V / u) [K_beta (beta_cmd - beta) + K_beta_I int(beta_cmd - beta) dt]
    f_y   = g (ny + cos(theta) sin(phi)),   u = V cos(alpha) cos(beta),   w = V sin(alpha) cos(beta)

The first term is the kinematic yaw rate of a coordinated manoeuvre (``g sin(phi) cos(theta) / V``
in a steady turn, ``p tan(alpha)`` in a stability-axis roll). The paper prints eq. 12 with the
opposite sign on the feedback terms, which corresponds to the opposite sign convention of beta; the
form above is the one the coordinated-turn test proves stable with our plant.

Every function here is a scalar numba kernel (``njit(cache=True)``): the compiled law tick
(:func:`vsis_hil.control.law.law_tick`) calls them, and Python callers get the same code.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["euler_rates", "euler_accels", "body_accel_from_euler", "hedge_to_euler", "wrap_pi",
           "yaw_rate_demand"]

_TWO_PI = 2.0 * math.pi
_PI = math.pi


@njit(cache=True)
def wrap_pi(angle: float) -> float:
    """Angle on [-pi, pi], rad (a NaN stays NaN, an infinity becomes NaN).

    Equal to ``math.remainder(angle, 2 pi)`` (which numba does not compile): ``fmod`` is exact and
    the one correction by 2 pi is exact too (Sterbenz), ties going to the even quotient.
    """
    if -_PI < angle <= _PI:
        return angle
    r = np.fmod(angle, _TWO_PI)
    if r > _PI:
        r -= _TWO_PI
    elif r < -_PI:
        r += _TWO_PI
    elif r == _PI or r == -_PI:
        n = np.fmod((angle - r) / _TWO_PI, 2.0)
        if n != 0.0:
            r = -r
    return r


@njit(cache=True)
def _floor_cos(c: float, cos_min: float) -> float:
    if abs(c) >= cos_min:
        return c
    return cos_min if c >= 0 else -cos_min


@njit(cache=True)
def euler_rates(p: float, q: float, r: float, sphi: float, cphi: float, ttheta: float) -> tuple[float, float]:
    """``(phi_dot, theta_dot)`` from body rates; ``sphi, cphi = sin, cos(phi)``, ``ttheta = tan(theta)``."""
    return p + (q * sphi + r * cphi) * ttheta, q * cphi - r * sphi


@njit(cache=True)
def euler_accels(p_dot: float, q_dot: float, r_dot: float, q: float, r: float, sphi: float,
                 cphi: float, ttheta: float, ctheta: float, phi_dot: float, theta_dot: float
                 ) -> tuple[float, float]:
    """``(phi_ddot, theta_ddot)``: time derivative of :func:`euler_rates`."""
    phi_ddot = (p_dot + (q_dot * sphi + r_dot * cphi) * ttheta
                + (q * cphi - r * sphi) * phi_dot * ttheta
                + (q * sphi + r * cphi) * theta_dot / (ctheta * ctheta))
    theta_ddot = q_dot * cphi - r_dot * sphi - (q * sphi + r * cphi) * phi_dot
    return phi_ddot, theta_ddot


@njit(cache=True)
def body_accel_from_euler(phi_ddot: float, theta_ddot: float, r_dot: float, q: float, r: float,
                          sphi: float, cphi: float, ttheta: float, ctheta: float, phi_dot: float,
                          theta_dot: float, cos_min: float) -> tuple[float, float, float]:
    """Body accelerations ``(p_dot, q_dot, r_dot)`` that give the demanded Euler accelerations.

    Inverse of :func:`euler_accels` for a given ``r_dot`` (the yaw demand is in body axes).
    """
    cphi_f = _floor_cos(cphi, cos_min)
    ctheta_f = _floor_cos(ctheta, cos_min)
    q_dot = (theta_ddot + r_dot * sphi + (q * sphi + r * cphi) * phi_dot) / cphi_f
    p_dot = (phi_ddot - (q_dot * sphi + r_dot * cphi) * ttheta
             - (q * cphi - r * sphi) * phi_dot * ttheta
             - (q * sphi + r * cphi) * theta_dot / (ctheta_f * ctheta_f))
    return p_dot, q_dot, r_dot


@njit(cache=True)
def hedge_to_euler(p_h: float, q_h: float, r_h: float, sphi: float, cphi: float, ttheta: float
                   ) -> tuple[float, float]:
    """Body-axis hedge ``nu_h`` as Euler accelerations ``(phi_ddot_h, theta_ddot_h)``.

    The hedge is an acceleration *difference*, so only the linear part of the mapping applies.
    """
    return p_h + (q_h * sphi + r_h * cphi) * ttheta, q_h * cphi - r_h * sphi


@njit(cache=True)
def yaw_rate_demand(k_beta: float, k_beta_i: float, beta_err: float, beta_int: float, p: float,
                    tas: float, alpha: float, beta: float, ny_g: float, sphi: float, ctheta: float,
                    g_m_s2: float) -> float:
    """``r_mod`` of the sideslip controller (eq. 12 with signs from the beta-dot kinematics), rad/s.

    ``beta_err = beta_cmd - beta``, ``beta_int`` its time integral.
    """
    cb = math.cos(beta)
    u = tas * math.cos(alpha) * cb
    if 1.0 > u:  # max(u, 1.0) with Python's NaN behaviour (a NaN stays NaN)
        u = 1.0
    w = tas * math.sin(alpha) * cb
    f_y = g_m_s2 * (ny_g + ctheta * sphi)
    return (w * p + f_y) / u - (tas / u) * (k_beta * beta_err + k_beta_i * beta_int)
