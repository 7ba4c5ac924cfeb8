"""Reference models of the outer loop: CAP pitch model (eq. 14-15) and roll model (eq. 16-17).

Both are rate responses to the pilot's requested input,

    pitch:  theta_dot_ref / u_req_q = (a1 s + a2) / (s^2 + b1 s + b2)
            a1 = K_theta, a2 = K_theta / T_theta2, b2 = CAP V / (g T_theta2), b1 = 2 zeta_q sqrt(b2)
    roll:   phi_dot_ref / u_req_p = c1 / (s^2 + d1 s + d2)
            c1 = omega_p^2, d1 = 2 zeta_p omega_p, d2 = omega_p^2

The paper calls the output ``u_mod``, "essentially a reference pitch and roll rate". Each model here
is realised with the attitude as an extra integrator, so one state vector gives the three signals
the linear controller (eq. 18-19) tracks: attitude (the rate's integral), rate, and acceleration
(the rate's derivative, fed forward)::

    att_dot = rate
    rate_dot = -d1 rate + x2 + n1 u - h          (the acceleration output)
    x2_dot  = -d0 rate + n0 u

``h`` is the pseudo-control hedge (eq. 13): the part of the demanded acceleration the actuators did
not deliver, subtracted from the reference model's acceleration so the reference does not run away
from a saturated aircraft.

Discretisation: exact zero-order hold (matrix exponential) at the design sample time, since the
stick and the hedge are sampled and held by the 1 kHz loop. The acceleration output is the
continuous model's derivative at the sample instant (it has direct feed-through of ``u`` and
``h``: a stick step gives a step of pitch acceleration, which is what CAP measures).

Settings change bumplessly: :func:`rebase` moves the hidden state ``x2`` so that attitude, rate and
acceleration are continuous across a change of coefficients or of the requested input's scaling.

:func:`rate_model_step` and :func:`rate_model_track` are the step and :func:`track` as numba kernels
on a packed model (:meth:`RateModel.packed`) and a state array, in place.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.linalg import expm

from vsis_hil.errors import ConfigError

__all__ = ["RateModel", "cap_model", "roll_model", "cap_coefficients", "rebase", "track", "rate_model_step",
           "rate_model_track", "MODEL_SIZE"]

#: packed rate model: n1, d1, ad (3x3 row-major), bd (3x2 row-major)
MODEL_SIZE = 17

#: state of a rate model: (attitude rad, rate rad/s, hidden state x2 rad/s^2)
RateState = tuple


@dataclass(frozen=True, eq=False)
class RateModel:
    """A discretised rate reference model ``(n1 s + n0)/(s^2 + d1 s + d0)`` with attitude and hedge.

    Attributes
    ----------
    n1, n0, d1, d0 : float
        Continuous-time coefficients.
    dt_s : float
        Sample time the model was discretised at, s.
    ad, bd : tuple
        Discrete transition (3x3) and input (3x2, inputs ``[u, h]``) matrices as nested tuples
        (Python floats are faster than numpy for a 3-state step).
    """

    n1: float
    n0: float
    d1: float
    d0: float
    dt_s: float
    ad: tuple
    bd: tuple

    @classmethod
    def design(cls, n1: float, n0: float, d1: float, d0: float, dt_s: float) -> "RateModel":
        if not (d0 > 0 and d1 > 0):
            raise ConfigError("reference", f"expected a stable model (d1 > 0, d0 > 0), got d1={d1}, d0={d0}")
        ad, bd = _discretise(float(n1), float(n0), float(d1), float(d0), float(dt_s))
        return cls(n1=float(n1), n0=float(n0), d1=float(d1), d0=float(d0), dt_s=float(dt_s), ad=ad, bd=bd)

    def outputs(self, state: RateState, u: float, h: float) -> tuple[float, float, float]:
        """``(attitude, rate, acceleration)`` at the current sample."""
        att, rate, x2 = state
        return att, rate, -self.d1 * rate + x2 + self.n1 * u - h

    def step(self, state: RateState, u: float, h: float) -> tuple[tuple[float, float, float], RateState]:
        """Outputs at this sample and the state at the next one."""
        att, rate, x2 = state
        acc = -self.d1 * rate + x2 + self.n1 * u - h
        (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = self.ad
        (b00, b01), (b10, b11), (b20, b21) = self.bd
        new = (a00 * att + a01 * rate + a02 * x2 + b00 * u + b01 * h,
               a10 * att + a11 * rate + a12 * x2 + b10 * u + b11 * h,
               a20 * att + a21 * rate + a22 * x2 + b20 * u + b21 * h)
        return (att, rate, acc), new

    def packed(self) -> np.ndarray:
        """``[n1, d1, ad (9, row-major), bd (6, row-major)]``, shape (:data:`MODEL_SIZE`,)."""
        return np.array((self.n1, self.d1) + sum(self.ad, ()) + sum(self.bd, ()), dtype=float)

    def steady_rate_gain(self) -> float:
        """Steady-state rate per unit input, ``n0 / d0``."""
        return self.n0 / self.d0

    def frequency_response(self, omega_rad_s) -> np.ndarray:
        """Continuous rate response ``(n1 s + n0)/(s^2 + d1 s + d0)`` at ``s = j omega``."""
        s = 1j * np.asarray(omega_rad_s, dtype=float)
        return (self.n1 * s + self.n0) / (s * s + self.d1 * s + self.d0)


@functools.lru_cache(maxsize=4096)
def _discretise(n1: float, n0: float, d1: float, d0: float, dt_s: float) -> tuple[tuple, tuple]:
    """Zero-order-hold ``(ad, bd)`` of :class:`RateModel` (the exponential of the augmented
    matrix, about 2 ms each): kept per coefficients, as a settings grid designs the same roll
    model and each pitch model more than once."""
    a = np.array([[0.0, 1.0, 0.0], [0.0, -d1, 1.0], [0.0, -d0, 0.0]])
    b = np.array([[0.0, 0.0], [n1, -1.0], [n0, 0.0]])
    aug = np.zeros((5, 5))
    aug[:3, :3] = a
    aug[:3, 3:] = b
    e = expm(aug * dt_s)
    ad = tuple(tuple(float(v) for v in row) for row in e[:3, :3])
    bd = tuple(tuple(float(v) for v in row) for row in e[:3, 3:])
    return ad, bd


def cap_coefficients(cap: float, zeta_q: float, k_theta: float, t_theta2_s: float, tas_m_s: float,
                     g_m_s2: float = 9.80665) -> tuple[float, float, float, float]:
    """``(a1, a2, b1, b2)`` of the CAP model, eq. 15."""
    b2 = cap * tas_m_s / (g_m_s2 * t_theta2_s)
    if not b2 > 0:
        raise ConfigError("cap", f"expected a stable model (CAP V / (g T_theta2) > 0), got CAP {cap!r}, "
                                 f"V {tas_m_s!r}, T_theta2 {t_theta2_s!r}")
    return k_theta, k_theta / t_theta2_s, 2.0 * zeta_q * math.sqrt(b2), b2


def cap_model(cap: float, zeta_q: float, k_theta: float, t_theta2_s: float, tas_m_s: float,
              dt_s: float, g_m_s2: float = 9.80665) -> RateModel:
    """The CAP pitch reference model (eq. 14-15), discretised at ``dt_s``.

    ``k_theta`` > 0 is per rad of *nose-up* equivalent elevator (the bare aircraft's q/delta_e gain
    with its sign flipped), so a positive (aft) stick request gives a positive pitch rate.
    """
    a1, a2, b1, b2 = cap_coefficients(cap, zeta_q, k_theta, t_theta2_s, tas_m_s, g_m_s2)
    return RateModel.design(a1, a2, b1, b2, dt_s)


def roll_model(omega_p_rad_s: float, zeta_p: float, dt_s: float) -> RateModel:
    """The roll reference model (eq. 16-17), discretised at ``dt_s``."""
    w2 = omega_p_rad_s ** 2
    return RateModel.design(0.0, w2, 2.0 * zeta_p * omega_p_rad_s, w2, dt_s)


def track(model: RateModel, att: float, rate: float, acc: float, u: float, h: float = 0.0) -> RateState:
    """State whose outputs are ``(att, rate, acc)`` for input ``u`` and hedge ``h``.

    Used while the servos are not active: the reference follows the aircraft, so engaging starts
    from the aircraft's own attitude, rate and acceleration (bumpless engage).
    """
    return (att, rate, acc + model.d1 * rate - model.n1 * u + h)


def rebase(old: RateModel, new: RateModel, state: RateState, u_old: float, u_new: float,
           h_old: float, h_new: float) -> RateState:
    """Move the hidden state so the outputs under ``new`` equal those under ``old`` (bumpless).

    ``u_old``/``h_old`` are the input and hedge the old settings give at this sample, ``u_new``/
    ``h_new`` those of the new settings (a stick-gain or delay change alters ``u``, switching PCH
    alters ``h``). Attitude and rate are states and stay as they are.
    """
    _, _, acc = old.outputs(state, u_old, h_old)
    return track(new, state[0], state[1], acc, u_new, h_new)


@njit(cache=True)
def rate_model_step(m, state, u: float, h: float) -> tuple[float, float, float]:
    """:meth:`RateModel.step` on a packed model ``m`` and ``state`` (shape (3,), advanced in place);
    returns the outputs ``(attitude, rate, acceleration)`` at this sample."""
    att = state[0]
    rate = state[1]
    x2 = state[2]
    acc = -m[1] * rate + x2 + m[0] * u - h
    state[0] = m[2] * att + m[3] * rate + m[4] * x2 + m[11] * u + m[12] * h
    state[1] = m[5] * att + m[6] * rate + m[7] * x2 + m[13] * u + m[14] * h
    state[2] = m[8] * att + m[9] * rate + m[10] * x2 + m[15] * u + m[16] * h
    return att, rate, acc


@njit(cache=True)
def rate_model_track(m, state, att: float, rate: float, acc: float, u: float, h: float) -> None:
    """:func:`track` into ``state`` (shape (3,)) on a packed model ``m``."""
    state[0] = att
    state[1] = rate
    state[2] = acc + m[1] * rate - m[0] * u + h
