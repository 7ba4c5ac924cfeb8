"""Low-order equivalent systems (LOES): fit, evaluate, and estimate frequency responses.

The handling-qualities criteria (CAP, short-period damping, equivalent delay, roll-mode time
constant; DESIGN section 3) are stated for low-order models. A LOES fit matches such a model to a
higher-order frequency response: the bare aircraft's (the control law takes ``K_theta`` and
``T_theta2`` of its CAP reference model, eq. 14-15, from it) or the closed loop's (the HQ analysis
measures what the pilot actually gets).

Models (Hodgkinson; MIL-STD-1797A)::

    pitch:  q/delta = K (s + 1/T_theta2) exp(-tau s) / (s^2 + 2 zeta_sp omega_sp s + omega_sp^2)
    roll:   p/delta = K exp(-tau s) / (s + 1/T_R)

Fitting follows Morelli ("Identification of low order equivalent system models from flight test
data", NASA TM-2000-210117): an equation-error fit in the frequency domain, linear in the
polynomial coefficients for a fixed delay ``tau``, with a line search over ``tau``; its result starts
an output-error fit that minimises the mismatch cost directly::

    M = (20 / n) * sum(dG_dB^2 + 0.0175 * dPhi_deg^2)

The equation-error step here re-weights the equations by the previous denominator estimate
(Sanathanan-Koerner iteration), which removes the high-frequency emphasis of the raw equation error
and gives the output-error step a start close to its optimum.

:func:`estimate_frequency_response` turns input/output time records (a chirp, a doublet train,
pilot inputs) into the complex response at chosen frequencies, with the coherence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize

__all__ = [
    "PHASE_WEIGHT",
    "FrequencyResponse",
    "PitchLoes",
    "RollLoes",
    "default_frequencies",
    "mismatch_cost",
    "pitch_loes_response",
    "roll_loes_response",
    "fit_pitch_loes",
    "fit_roll_loes",
    "estimate_frequency_response",
]

#: weight of the phase error (deg^2) against the gain error (dB^2) in the mismatch cost
PHASE_WEIGHT = 0.0175
_DB = 20.0 / math.log(10.0)
_DEG = 180.0 / math.pi


def default_frequencies(n: int = 20, lo_rad_s: float = 0.1, hi_rad_s: float = 10.0) -> np.ndarray:
    """``n`` log-spaced frequencies over ``[lo, hi]`` rad/s: the customary LOES band and density."""
    return np.logspace(math.log10(lo_rad_s), math.log10(hi_rad_s), n)


def _check_data(omega_rad_s, response) -> tuple[np.ndarray, np.ndarray]:
    w = np.asarray(omega_rad_s, dtype=float)
    g = np.asarray(response, dtype=complex)
    if w.ndim != 1 or g.shape != w.shape:
        raise ValueError(f"omega and response must be 1-D of equal length, got {w.shape} and {g.shape}")
    if w.size < 6:
        raise ValueError(f"need at least 6 frequency points, got {w.size}")
    if np.any(w <= 0) or not np.all(np.isfinite(w)):
        raise ValueError("frequencies must be finite and > 0 rad/s")
    if not np.all(np.isfinite(g)) or np.any(g == 0):
        raise ValueError("response must be finite and non-zero at every frequency")
    return w, g


def _log_ratio_residuals(model: np.ndarray, data: np.ndarray) -> np.ndarray:
    """``[dG_dB, sqrt(0.0175) dPhi_deg]`` stacked; phase difference on its principal branch."""
    lr = np.log(model / data)
    return np.concatenate([_DB * lr.real, math.sqrt(PHASE_WEIGHT) * _DEG * lr.imag])


def mismatch_cost(model, data) -> float:
    """Mismatch cost ``M = (20/n) sum(dG_dB^2 + 0.0175 dPhi_deg^2)`` of two complex responses.

    Parameters
    ----------
    model, data : array_like of complex, shape (n,)
        The equivalent system's and the measured response at the same ``n`` frequencies. The phase
        difference is taken on its principal branch (-180, 180] deg.
    """
    m = np.asarray(model, dtype=complex)
    d = np.asarray(data, dtype=complex)
    r = _log_ratio_residuals(m, d)
    return float(20.0 / m.size * np.dot(r, r))


def pitch_loes_response(omega_rad_s, k, t_theta2_s, omega_sp_rad_s, zeta_sp, tau_s=0.0) -> np.ndarray:
    """``K (s + 1/T_theta2) exp(-tau s) / (s^2 + 2 zeta omega s + omega^2)`` at ``s = j omega``."""
    s = 1j * np.asarray(omega_rad_s, dtype=float)
    return (k * (s + 1.0 / t_theta2_s) * np.exp(-tau_s * s)
            / (s * s + 2.0 * zeta_sp * omega_sp_rad_s * s + omega_sp_rad_s ** 2))


def roll_loes_response(omega_rad_s, k, t_r_s, tau_s=0.0) -> np.ndarray:
    """``K exp(-tau s) / (s + 1/T_R)`` at ``s = j omega``."""
    s = 1j * np.asarray(omega_rad_s, dtype=float)
    return k * np.exp(-tau_s * s) / (s + 1.0 / t_r_s)


@dataclass(frozen=True)
class PitchLoes:
    """A fitted pitch-rate LOES ``q/delta = K (s + 1/T_theta2) e^(-tau s) / (s^2 + 2 zeta w s + w^2)``.

    Attributes
    ----------
    k : float
        ``K_theta``, high-frequency gain, (rad/s) per unit of input (per rad of elevator for the
        bare aircraft; negative there, since trailing edge down pitches the nose down).
    t_theta2_s : float
        ``T_theta2``, s (the lift-curve lag: ``n/alpha ~ V / (g T_theta2)``).
    omega_sp_rad_s, zeta_sp : float
        Short-period frequency (rad/s) and damping.
    tau_s : float
        Equivalent time delay, s.
    cost : float
        Mismatch cost ``M`` of this fit on its data.
    ee_cost : float
        Mismatch cost of the equation-error start (before the output-error step).
    n_points : int
        Number of frequencies fitted.
    """

    k: float
    t_theta2_s: float
    omega_sp_rad_s: float
    zeta_sp: float
    tau_s: float
    cost: float
    ee_cost: float
    n_points: int

    def response(self, omega_rad_s) -> np.ndarray:
        return pitch_loes_response(omega_rad_s, self.k, self.t_theta2_s, self.omega_sp_rad_s,
                                   self.zeta_sp, self.tau_s)

    def cap(self, tas_m_s: float, g_m_s2: float = 9.80665) -> float:
        """Control anticipation parameter ``omega_sp^2 / (n/alpha)``, ``n/alpha ~ V/(g T_theta2)``, 1/(g s^2)."""
        return self.omega_sp_rad_s ** 2 * g_m_s2 * self.t_theta2_s / tas_m_s

    def as_dict(self) -> dict:
        return {"K_theta": self.k, "T_theta2_s": self.t_theta2_s, "omega_sp_rad_s": self.omega_sp_rad_s,
                "zeta_sp": self.zeta_sp, "tau_s": self.tau_s, "cost": self.cost, "ee_cost": self.ee_cost,
                "n_points": self.n_points}


@dataclass(frozen=True)
class RollLoes:
    """A fitted roll-rate LOES ``p/delta = K e^(-tau s) / (s + 1/T_R)``.

    Attributes
    ----------
    k : float
        Gain, (rad/s^2) per unit of input (``p_ss/delta = K T_R``).
    t_r_s : float
        Roll-mode time constant, s.
    tau_s : float
        Equivalent time delay, s.
    cost, ee_cost : float
        Mismatch cost of the fit and of its equation-error start.
    n_points : int
    """

    k: float
    t_r_s: float
    tau_s: float
    cost: float
    ee_cost: float
    n_points: int

    def response(self, omega_rad_s) -> np.ndarray:
        return roll_loes_response(omega_rad_s, self.k, self.t_r_s, self.tau_s)

    def as_dict(self) -> dict:
        return {"K": self.k, "T_R_s": self.t_r_s, "tau_s": self.tau_s, "cost": self.cost,
                "ee_cost": self.ee_cost, "n_points": self.n_points}


# ----------------------------------------------------------------------------------------------
# equation error


def _ee_solve(s: np.ndarray, g: np.ndarray, tau: float, n_den: int, n_num: int,
              iterations: int) -> np.ndarray:
    """Equation-error fit for fixed ``tau``: ``g * D(s) = N(s) exp(-tau s)``.

    ``D = s^n_den + a_{n-1} s^{n-1} + ... + a_0`` (monic), ``N = b_{m} s^m + ... + b_0``. Returns
    ``[a_{n-1}, ..., a_0, b_m, ..., b_0]``. The rows are weighted by ``1 / |D_prev(s)|`` from the
    previous iteration (Sanathanan-Koerner), the first pass unweighted as in Morelli.
    """
    delay = np.exp(-tau * s)
    cols = [s ** i * g for i in range(n_den - 1, -1, -1)]
    cols += [-(s ** i) * delay for i in range(n_num, -1, -1)]
    a_mat = np.stack(cols, axis=1)
    rhs = -(s ** n_den) * g
    weight = np.ones(s.size)
    theta = None
    for _ in range(iterations + 1):
        aw = a_mat * weight[:, None]
        bw = rhs * weight
        stacked_a = np.concatenate([aw.real, aw.imag])
        stacked_b = np.concatenate([bw.real, bw.imag])
        theta, *_ = np.linalg.lstsq(stacked_a, stacked_b, rcond=None)
        den = s ** n_den + sum(theta[j] * s ** (n_den - 1 - j) for j in range(n_den))
        mag = np.abs(den)
        if np.any(mag == 0):
            break
        weight = 1.0 / mag
    return theta


def _line_search_tau(cost_of_tau, tau_max_s: float, n_grid: int) -> float:
    grid = np.linspace(0.0, tau_max_s, n_grid)
    costs = np.array([cost_of_tau(t) for t in grid])
    i = int(np.argmin(costs))
    lo = grid[max(i - 1, 0)]
    hi = grid[min(i + 1, n_grid - 1)]
    if hi <= lo:
        return float(grid[i])
    res = optimize.minimize_scalar(cost_of_tau, bounds=(lo, hi), method="bounded",
                                   options={"xatol": 1e-6})
    return float(res.x) if res.fun <= costs[i] else float(grid[i])


def _pitch_from_theta(theta: np.ndarray) -> tuple[float, float, float, float]:
    a1, a0, b1, b0 = (float(v) for v in theta)
    omega = math.sqrt(abs(a0)) if a0 != 0 else 1e-3
    zeta = a1 / (2.0 * omega)
    k = b1 if b1 != 0 else 1e-12
    inv_t2 = b0 / k
    return k, inv_t2, omega, zeta


def fit_pitch_loes(omega_rad_s, response, tau_max_s: float = 0.3, tau_s: float | None = None,
                   ee_iterations: int = 3, n_tau_grid: int = 61) -> PitchLoes:
    """Fit the pitch-rate LOES to a complex frequency response (Morelli's two-step method).

    Parameters
    ----------
    omega_rad_s : array_like, shape (n,)
        Frequencies, rad/s (customarily 20 log-spaced points over 0.1-10 rad/s).
    response : array_like of complex, shape (n,)
        ``q/delta`` at those frequencies, (rad/s) per unit input.
    tau_max_s : float
        Upper end of the delay line search, s.
    tau_s : float, optional
        Fix the equivalent delay instead of fitting it (MIL-STD-1797A allows a fixed-delay fit).
    ee_iterations : int
        Sanathanan-Koerner re-weighting passes of the equation-error step.
    n_tau_grid : int
        Grid points of the delay line search before its bounded refinement.

    Returns
    -------
    PitchLoes
    """
    w, g = _check_data(omega_rad_s, response)
    s = 1j * w

    def ee_model(tau: float) -> tuple[tuple[float, float, float, float], float]:
        params = _pitch_from_theta(_ee_solve(s, g, tau, 2, 1, ee_iterations))
        k, inv_t2, om, ze = params
        model = k * (s + inv_t2) * np.exp(-tau * s) / (s * s + 2 * ze * om * s + om * om)
        return params, mismatch_cost(model, g)

    if tau_s is None:
        tau0 = _line_search_tau(lambda t: ee_model(t)[1], tau_max_s, n_tau_grid)
    else:
        tau0 = float(tau_s)
    (k0, inv_t2_0, om0, ze0), ee_cost = ee_model(tau0)

    fit_tau = tau_s is None

    def residuals(x: np.ndarray) -> np.ndarray:
        k, inv_t2, om, ze = x[:4]
        tau = x[4] if fit_tau else tau0
        model = k * (s + inv_t2) * np.exp(-tau * s) / (s * s + 2 * ze * om * s + om * om)
        return _log_ratio_residuals(model, g)

    lower = np.array([-np.inf, -np.inf, 1e-6, -5.0] + ([0.0] if fit_tau else []))
    upper = np.array([np.inf, np.inf, np.inf, 20.0] + ([max(tau_max_s, tau0) + 1e-9] if fit_tau else []))
    def output_error(start: list[float]):
        x0 = np.clip(np.array(start + ([tau0] if fit_tau else []), dtype=float),
                     np.where(np.isfinite(lower), lower + 1e-9, lower), upper)
        if not np.all(np.isfinite(residuals(x0))):
            return None
        return optimize.least_squares(residuals, x0, bounds=(lower, upper), method="trf",
                                      x_scale="jac", xtol=1e-10, ftol=1e-10, gtol=1e-10, max_nfev=500)

    best = output_error([k0, inv_t2_0, om0, ze0])
    n_pts = w.size
    plausible = (best is not None and w[0] / 2 <= best.x[2] <= 2 * w[-1] and -1.0 < best.x[3] < 5.0
                 and 20.0 / n_pts * 2.0 * best.cost <= 1.0)
    if not plausible:
        # an equation-error start pulled astray (e.g. by a phugoid dipole in the band): restart
        # from short-period frequencies spread over the band, each numerator solved linearly
        for om_s in np.geomspace(w[0], w[-1], 5):
            den = s * s + om_s * s + om_s * om_s
            cols = np.stack([s * np.exp(-tau0 * s) / den, np.exp(-tau0 * s) / den], axis=1)
            ab, *_ = np.linalg.lstsq(np.concatenate([cols.real, cols.imag]),
                                     np.concatenate([g.real, g.imag]), rcond=None)
            if ab[0] == 0:
                continue
            sol = output_error([float(ab[0]), float(ab[1] / ab[0]), float(om_s), 0.5])
            if sol is not None and (best is None or sol.cost < best.cost):
                best = sol
    if best is None:
        raise ValueError("LOES fit failed: no finite model response from any start")
    k, inv_t2, om, ze = (float(v) for v in best.x[:4])
    tau = float(best.x[4]) if fit_tau else tau0
    cost = mismatch_cost(pitch_loes_response(w, k, 1.0 / inv_t2, om, ze, tau), g)
    if cost > ee_cost:  # the output-error step never makes the fit worse than its start
        k, inv_t2, om, ze, tau, cost = k0, inv_t2_0, om0, ze0, tau0, ee_cost
    return PitchLoes(k=k, t_theta2_s=1.0 / inv_t2, omega_sp_rad_s=om, zeta_sp=ze, tau_s=tau,
                     cost=cost, ee_cost=ee_cost, n_points=int(w.size))


def fit_roll_loes(omega_rad_s, response, tau_max_s: float = 0.3, tau_s: float | None = None,
                  ee_iterations: int = 3, n_tau_grid: int = 61) -> RollLoes:
    """Fit the first-order roll-rate LOES ``K e^(-tau s) / (s + 1/T_R)``; see :func:`fit_pitch_loes`."""
    w, g = _check_data(omega_rad_s, response)
    s = 1j * w

    def ee_model(tau: float) -> tuple[tuple[float, float], float]:
        a0, k = (float(v) for v in _ee_solve(s, g, tau, 1, 0, ee_iterations))
        model = k * np.exp(-tau * s) / (s + a0)
        return (k, a0), mismatch_cost(model, g)

    if tau_s is None:
        tau0 = _line_search_tau(lambda t: ee_model(t)[1], tau_max_s, n_tau_grid)
    else:
        tau0 = float(tau_s)
    (k0, a0_0), ee_cost = ee_model(tau0)
    fit_tau = tau_s is None

    def residuals(x: np.ndarray) -> np.ndarray:
        k, a0 = x[:2]
        tau = x[2] if fit_tau else tau0
        return _log_ratio_residuals(k * np.exp(-tau * s) / (s + a0), g)

    x0 = np.array([k0, a0_0] + ([tau0] if fit_tau else []))
    lower = [-np.inf, -np.inf] + ([0.0] if fit_tau else [])
    upper = [np.inf, np.inf] + ([max(tau_max_s, tau0) + 1e-9] if fit_tau else [])
    sol = optimize.least_squares(residuals, x0, bounds=(lower, upper), method="trf",
                                 x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=2000)
    k, a0 = (float(v) for v in sol.x[:2])
    tau = float(sol.x[2]) if fit_tau else tau0
    cost = mismatch_cost(roll_loes_response(w, k, 1.0 / a0, tau), g)
    if cost > ee_cost:
        k, a0, tau, cost = k0, a0_0, tau0, ee_cost
    return RollLoes(k=k, t_r_s=1.0 / a0, tau_s=tau, cost=cost, ee_cost=ee_cost, n_points=int(w.size))


# ----------------------------------------------------------------------------------------------
# frequency response from time records


@dataclass(frozen=True)
class FrequencyResponse:
    """An estimated frequency response.

    Attributes
    ----------
    omega_rad_s : ndarray, shape (n,)
    response : ndarray of complex, shape (n,)
        ``Y/U`` (H1 estimate: cross spectrum over input auto spectrum).
    coherence : ndarray, shape (n,)
        Squared coherence in [0, 1]; low values mark points the input did not excite or that noise
        or non-linearity dominates.
    """

    omega_rad_s: np.ndarray
    response: np.ndarray
    coherence: np.ndarray

    def select(self, min_coherence: float) -> "FrequencyResponse":
        keep = self.coherence >= min_coherence
        return FrequencyResponse(self.omega_rad_s[keep], self.response[keep], self.coherence[keep])


def _band_edges(omega: np.ndarray, fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """Band around each target: ``fraction`` of the way (log scale) to its neighbours."""
    lw = np.log(omega)
    if omega.size == 1:
        half = np.full(1, 0.05)
    else:
        gaps = np.diff(lw)
        left = np.concatenate([[gaps[0]], gaps])
        right = np.concatenate([gaps, [gaps[-1]]])
        half = np.minimum(left, right) / 2.0
    return np.exp(lw - fraction * half), np.exp(lw + fraction * half)


def estimate_frequency_response(u, y, dt_s: float, omega_rad_s=None, method: str = "fft",
                                nperseg: int | None = None, bins_per_band: int = 9,
                                band_fraction: float = 0.5) -> FrequencyResponse:
    """Estimate ``Y/U`` at given frequencies from input/output time records.

    Parameters
    ----------
    u, y : array_like, shape (N,)
        Input (e.g. the stick or the elevator) and output (e.g. pitch rate) sampled every ``dt_s``.
        Their means are removed (trim values).
    dt_s : float
        Sample time, s.
    omega_rad_s : array_like, optional
        Target frequencies (default :func:`default_frequencies`).
    method : {"fft", "welch"}
        ``"fft"``: Fourier transform of the whole record evaluated at ``bins_per_band`` frequencies
        spread over each target's band, the auto and cross spectra summed over the band (frequency
        smoothing). Suited to one long chirp.
        ``"welch"``: Welch-averaged cross and auto spectra (Hann window, ``nperseg`` samples,
        50 % overlap), summed over each target's band. Suited to long records of repeated or random
        inputs.
    nperseg : int, optional
        Welch segment length (default: a quarter of the record).
    bins_per_band : int
        Evaluation frequencies per target band for ``"fft"``.
    band_fraction : float
        Width of each target's band as a fraction of the (log) distance half-way to its nearer
        neighbour: 1 tiles the axis, smaller values trade noise averaging for less smoothing bias
        near a resonance.

    Returns
    -------
    FrequencyResponse
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    if u.ndim != 1 or u.shape != y.shape:
        raise ValueError(f"u and y must be 1-D of equal length, got {u.shape} and {y.shape}")
    if u.size < 16:
        raise ValueError(f"records too short: {u.size} samples")
    w = default_frequencies() if omega_rad_s is None else np.asarray(omega_rad_s, dtype=float)
    if np.any(w <= 0) or np.any(w * dt_s >= math.pi):
        raise ValueError(f"target frequencies must lie in (0, {math.pi / dt_s:.6g}) rad/s")
    u = u - u.mean()
    y = y - y.mean()
    if not 0 < band_fraction <= 1:
        raise ValueError(f"band_fraction must be in (0, 1], got {band_fraction}")
    lo, hi = _band_edges(w, band_fraction)
    suu = np.empty(w.size)
    syy = np.empty(w.size)
    suy = np.empty(w.size, dtype=complex)
    if method == "fft":
        t = np.arange(u.size) * dt_s
        for i in range(w.size):
            fine = np.exp(np.linspace(math.log(lo[i]), math.log(hi[i]), bins_per_band))
            kernel = np.exp(-1j * np.outer(fine, t))
            uf = kernel @ u
            yf = kernel @ y
            suu[i] = np.sum(np.abs(uf) ** 2)
            syy[i] = np.sum(np.abs(yf) ** 2)
            suy[i] = np.sum(np.conj(uf) * yf)
    elif method == "welch":
        from scipy import signal
        seg = nperseg or max(16, u.size // 4)
        fs = 1.0 / dt_s
        f, puu = signal.welch(u, fs=fs, nperseg=seg)
        _, pyy = signal.welch(y, fs=fs, nperseg=seg)
        _, puy = signal.csd(u, y, fs=fs, nperseg=seg)
        om = 2 * math.pi * f
        for i in range(w.size):
            band = (om >= lo[i]) & (om < hi[i])
            if not np.any(band):
                band = np.zeros(om.size, dtype=bool)
                band[int(np.argmin(np.abs(om - w[i])))] = True
            suu[i] = puu[band].sum()
            syy[i] = pyy[band].sum()
            suy[i] = puy[band].sum()
    else:
        raise ValueError(f"method: expected 'fft' or 'welch', got {method!r}")
    if np.any(suu <= 0):
        raise ValueError("the input has no power at some target frequencies")
    g = suy / suu
    coh = np.abs(suy) ** 2 / (suu * np.maximum(syy, np.finfo(float).tiny))
    return FrequencyResponse(omega_rad_s=w, response=g, coherence=np.clip(coh, 0.0, 1.0))
