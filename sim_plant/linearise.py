"""Linearisation at a trim point: Jacobians, modes, bare-airframe CAP, the q/delta_e transfer function.

Jacobians are central differences of :class:`~sim_plant.eom.PlantModel` over a minimal state, the
quaternion replaced by Euler angles (:data:`LIN_STATE_NAMES`)::

    x = [u v w p q r phi theta psi north east alt thrust],   u = [de da dr tab throttle]

At a symmetric trim the symmetric states ``u w q theta`` and the asymmetric ``v p r phi`` decouple.
The modes are the eigenvalues of those two blocks with altitude, heading, position and thrust
frozen, which is the course's linear model (C1 xdot + C2 x + C3 u = 0, states u/V, alpha, theta,
qc/V and beta, phi, pb/2V, rb/2V); ``with_altitude=True`` adds the altitude row (density gradient)
and the engine lag for the full picture. Mode names: the faster complex symmetric pair is the
short period, the slower the phugoid; the complex asymmetric pair the Dutch roll, the faster real
root the roll subsidence, the slower the spiral.

CAP (DESIGN 1.2): ``CAP = omega_sp^2 / (n/alpha)`` with ``n/alpha = V/(g T_theta2)``, ``1/T_theta2``
the short-period zero of ``q/delta_e``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from sim_plant.eom import INPUT_NAMES, PlantModel, euler_from_quat, quat_from_euler
from sim_plant.params import PlantParams
from sim_plant.trim import TrimResult

LIN_STATE_NAMES: tuple[str, ...] = ("u_m_s", "v_m_s", "w_m_s", "p_rad_s", "q_rad_s", "r_rad_s",
                                    "phi_rad", "theta_rad", "psi_rad", "north_m", "east_m", "alt_m",
                                    "thrust_n")
LX = {name: i for i, name in enumerate(LIN_STATE_NAMES)}
SYMMETRIC = ("u_m_s", "w_m_s", "q_rad_s", "theta_rad")
ASYMMETRIC = ("v_m_s", "p_rad_s", "r_rad_s", "phi_rad")

__all__ = ["LIN_STATE_NAMES", "Linearisation", "Mode", "linearise", "modes", "bare_airframe_cap",
           "q_de_transfer_function", "frequency_response", "model_for_trim"]


@dataclass(frozen=True)
class Linearisation:
    """``xdot = A x + B u`` about the trim (deviations), states :data:`LIN_STATE_NAMES`, inputs
    :data:`~sim_plant.eom.INPUT_NAMES`. ``A`` is 13 x 13, ``B`` 13 x 5, SI units, rad."""

    A: np.ndarray
    B: np.ndarray
    trim: TrimResult
    spool_tau_s: float

    def block(self, states: Sequence[str], inputs: Sequence[str] = ()) -> tuple[np.ndarray, np.ndarray]:
        """Sub-matrices ``(A[states, states], B[states, inputs])``."""
        i = [LX[s] for s in states]
        j = [INPUT_NAMES.index(n) for n in inputs]
        return self.A[np.ix_(i, i)], self.B[np.ix_(i, j)]


@dataclass(frozen=True)
class Mode:
    """One eigenmotion. ``eigenvalue`` [1/s] (the one with positive imaginary part for a pair);
    ``omega_n_rad_s = |lambda|``, ``zeta = -Re/|lambda|``, ``time_constant_s = -1/Re`` (negative:
    unstable, the time to grow by e), ``period_s`` of an oscillation (``inf`` for a real root)."""

    name: str
    eigenvalue: complex
    omega_n_rad_s: float
    zeta: float
    time_constant_s: float
    period_s: float

    @classmethod
    def of(cls, name: str, lam: complex) -> "Mode":
        lam = complex(lam)
        wn = abs(lam)
        zeta = -lam.real / wn if wn > 0 else 0.0
        tau = -1.0 / lam.real if lam.real != 0.0 else math.inf
        period = 2.0 * math.pi / abs(lam.imag) if lam.imag != 0.0 else math.inf
        return cls(name, lam, wn, zeta, tau, period)

    def to_dict(self) -> dict:
        return {"name": self.name, "eigenvalue_re": self.eigenvalue.real, "eigenvalue_im": self.eigenvalue.imag,
                "omega_n_rad_s": self.omega_n_rad_s, "zeta": self.zeta,
                "time_constant_s": _finite(self.time_constant_s), "period_s": _finite(self.period_s)}


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def model_for_trim(params: PlantParams, trim: TrimResult) -> PlantModel:
    """The equations of motion expanded about ``trim``."""
    return PlantModel(params.aircraft, trim.reference, params.turbulence.wind_ned_m_s)


def _to_full(x13: np.ndarray) -> list[float]:
    q = quat_from_euler(x13[6], x13[7], x13[8])
    return [*x13[:6], *q, *x13[9:]]


def _f13(model: PlantModel, x13: np.ndarray, u: np.ndarray) -> np.ndarray:
    xd = model.rhs(_to_full(x13), tuple(u), (0.0, 0.0, 0.0))
    p, q, r = x13[3], x13[4], x13[5]
    phi, th = x13[6], x13[7]
    sp, cp, ct, tt = math.sin(phi), math.cos(phi), math.cos(th), math.tan(th)
    euler_dot = (p + tt * (q * sp + r * cp), q * cp - r * sp, (q * sp + r * cp) / ct)
    return np.array([*xd[:6], *euler_dot, *xd[10:]])


#: central-difference steps per state and input (SI, rad): small against the motion, large
#: against round-off
_DX = np.array([1e-3, 1e-3, 1e-3, 1e-5, 1e-5, 1e-5, 1e-6, 1e-6, 1e-6, 1.0, 1.0, 1e-1, 1.0])
_DU = np.array([1e-6, 1e-6, 1e-6, 1e-6, 1e-6])


def linearise(params: PlantParams, trim: TrimResult, model: PlantModel | None = None) -> Linearisation:
    """Numerical Jacobians of the plant at ``trim`` (central differences, :data:`LIN_STATE_NAMES`)."""
    model = model or model_for_trim(params, trim)
    q = trim.state[6:10]
    phi, th, psi = euler_from_quat(*q)
    x0 = np.array([*trim.state[:6], phi, th, psi, *trim.state[10:]])
    u0 = np.array(trim.inputs.as_tuple())
    n, m = len(x0), len(u0)
    A = np.empty((n, n))
    B = np.empty((n, m))
    for j in range(n):
        d = np.zeros(n)
        d[j] = _DX[j]
        A[:, j] = (_f13(model, x0 + d, u0) - _f13(model, x0 - d, u0)) / (2.0 * _DX[j])
    for j in range(m):
        d = np.zeros(m)
        d[j] = _DU[j]
        B[:, j] = (_f13(model, x0, u0 + d) - _f13(model, x0, u0 - d)) / (2.0 * _DU[j])
    return Linearisation(A=A, B=B, trim=trim, spool_tau_s=params.aircraft.spool_tau_s)


def _pairs(eigs: np.ndarray) -> tuple[list[complex], list[float]]:
    complex_ = sorted((complex(e) for e in eigs if e.imag > 1e-9), key=abs, reverse=True)
    real = sorted((float(e.real) for e in eigs if abs(e.imag) <= 1e-9), key=abs, reverse=True)
    return complex_, real


def _name_pairs(pairs: list[complex], reals: list[float], fast: str, slow: str) -> list[Mode]:
    """Name a 4th-order block's roots: two pairs, or a pair and two real roots, or four real roots."""
    out: list[Mode] = []
    if len(pairs) >= 2:
        return [Mode.of(fast, pairs[0]), Mode.of(slow, pairs[1])]
    if len(pairs) == 1:
        if reals and min(abs(r) for r in reals) > abs(pairs[0]):
            out += [Mode.of(f"{fast} (real)", r) for r in reals]
            out.append(Mode.of(slow, pairs[0]))
        else:
            out.append(Mode.of(fast, pairs[0]))
            out += [Mode.of(f"{slow} (real)", r) for r in reals]
        return out
    out += [Mode.of(f"{fast} (real)", r) for r in reals[:2]]
    out += [Mode.of(f"{slow} (real)", r) for r in reals[2:]]
    return out


def modes(lin: Linearisation, with_altitude: bool = False) -> list[Mode]:
    """Named eigenmotions: short period, phugoid, Dutch roll, roll subsidence, spiral.

    With ``with_altitude`` the symmetric block also carries the altitude (density gradient) and
    thrust rows, which adds the height mode and the engine spool lag and shifts the phugoid a
    little. Heavily damped pairs that split into real roots are named with a ``(real)`` suffix.
    """
    out: list[Mode] = []
    if with_altitude:
        A_s, _ = lin.block(SYMMETRIC + ("alt_m", "thrust_n"))
        eigs = list(np.linalg.eigvals(A_s))
        spool = -1.0 / lin.spool_tau_s
        k = int(np.argmin([abs(e - spool) for e in eigs]))
        engine = eigs.pop(k)
        pairs, reals = _pairs(np.array(eigs))
        height = min(reals, key=abs)
        reals.remove(height)
        out += _name_pairs(pairs, reals, "short period", "phugoid")
        out += [Mode.of("height", height), Mode.of("engine spool", engine.real)]
    else:
        A_s, _ = lin.block(SYMMETRIC)
        pairs, reals = _pairs(np.linalg.eigvals(A_s))
        out += _name_pairs(pairs, reals, "short period", "phugoid")
    A_a, _ = lin.block(ASYMMETRIC)
    pairs, reals = _pairs(np.linalg.eigvals(A_a))
    if len(pairs) == 1 and len(reals) == 2:
        out += [Mode.of("Dutch roll", pairs[0]), Mode.of("roll subsidence", reals[0]),
                Mode.of("spiral", reals[1])]
    else:
        out += [Mode.of("Dutch roll", p) for p in pairs]
        names = ["roll subsidence"] + ["Dutch roll (real)"] * (len(reals) - 2) + ["spiral"]
        out += [Mode.of(n, r) for n, r in zip(names, reals)]
    return out


def q_de_transfer_function(lin: Linearisation) -> tuple[np.ndarray, np.ndarray]:
    """``q/delta_e`` of the symmetric block (states u w q theta): ``(num, den)`` polynomial
    coefficients in ``s``, highest power first, [rad/s per rad]."""
    A, B = lin.block(SYMMETRIC, ("de_rad",))
    C = np.zeros((1, 4))
    C[0, SYMMETRIC.index("q_rad_s")] = 1.0
    den = np.poly(A)
    # num(s) = det(sI - A + B C) - det(sI - A) for a single input and output
    num = np.poly(A - B @ C) - den
    num = np.trim_zeros(np.where(np.abs(num) < 1e-12 * np.max(np.abs(num)), 0.0, num), "f")
    return num, den


def frequency_response(num: Sequence[float], den: Sequence[float], omega_rad_s) -> np.ndarray:
    """Complex response ``num(j w)/den(j w)`` at the frequencies ``omega_rad_s`` [rad/s]."""
    s = 1j * np.asarray(omega_rad_s, dtype=float)
    return np.polyval(num, s) / np.polyval(den, s)


def bare_airframe_cap(lin: Linearisation, g_m_s2: float = 9.80665) -> dict:
    """Bare-airframe CAP from the short period and the ``q/delta_e`` zero ``1/T_theta2``.

    Returns a dict with ``cap_rad_s2_per_g``, ``omega_sp_rad_s``, ``zeta_sp``, ``t_theta2_s`` and
    ``n_alpha_g_rad`` (= V/(g T_theta2), load factor per radian of angle of attack).
    """
    sp = next(m for m in modes(lin) if m.name == "short period")
    num, _ = q_de_transfer_function(lin)
    zeros = np.roots(num)
    real_zeros = [z.real for z in zeros if abs(z.imag) < 1e-9 and z.real < 0]
    if not real_zeros:
        raise ValueError("q/delta_e has no stable real zero: no T_theta2")
    inv_t2 = -min(real_zeros)          # the faster zero; the slower one belongs to the phugoid
    t2 = 1.0 / inv_t2
    n_alpha = lin.trim.tas_m_s / (g_m_s2 * t2)
    return {"cap_rad_s2_per_g": float(sp.omega_n_rad_s ** 2 / n_alpha), "omega_sp_rad_s": sp.omega_n_rad_s,
            "zeta_sp": sp.zeta, "t_theta2_s": float(t2), "n_alpha_g_rad": float(n_alpha)}
