"""What the pilot gets for what was asked: achieved CAP, damping, delay and roll time constant.

For each requested setting (default: the paper's 12 conditions, CAP 0.90 / 0.45 / 0.25 x zeta_q
0.15 / 0.25 / 0.50 / 1.0) the FULL system (reference model + INDI + servos + aircraft, the batch
closed loop of :mod:`vsis_hil.hq.batch`) is excited by a small logarithmic frequency sweep of the
pitch stick, small enough that no servo saturates. Its pitch-rate response per requested input
(``q / u_req_q``, (rad/s) per rad of equivalent elevator) is estimated from the time records
(:func:`sweep_response`) and the pitch LOES fitted to it
(:func:`vsis_hil.loes.fit_pitch_loes`, Morelli's method); the achieved

    CAP = omega_sp^2 / (n/alpha),   n/alpha = V / (g T_theta2)                      (DESIGN 1.2)

with ``omega_sp`` and ``T_theta2`` of the fit and ``V`` the true airspeed of the trim. Beside it,
``cap_t2_airframe`` comes from a fit with ``T_theta2`` held at the bare airframe's (the lift lag,
which the control system cannot change; MIL-STD-1797A's practice when ``n_z`` is not fitted too):
the free fit shortens ``T_theta2`` to absorb the closed loop's lag, the held one puts that lag into
``omega_sp`` and ``tau_e``. CAPR, the
reference model alone, is fitted from the same requested input the same way; it must give back the
requested CAP and damping exactly (to the identification's accuracy, well inside 1 %). The roll
axis gets one sweep of the roll stick per roll setting: the first-order roll LOES of ``p / u_req_p``
gives the achieved roll time constant against the one of the requested roll model, fitted from its
exact frequency response. The response estimate is :func:`sweep_response`. Levels: :mod:`vsis_hil.hq.levels`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from vsis_hil.config import BenchConfig
from vsis_hil.control.law import design_coefficients
from vsis_hil.errors import ConfigError
from vsis_hil.hq.batch import build_worlds, run_batch
from vsis_hil.hq.levels import cap_zeta_level, delay_level, roll_level
from vsis_hil.loes import (PitchLoes, default_frequencies, fit_pitch_loes, fit_roll_loes, mismatch_cost,
                           pitch_loes_response)
from vsis_hil.schema import from_dict, merge, to_dict
from vsis_hil.stick import ScriptedInput, scripted_value

__all__ = ["SweepParams", "PAPER_GRID", "verify", "VerifyResult", "verify_config"]

#: the paper's 12 conditions (CAP, zeta_q)
PAPER_GRID: tuple[tuple[float, float], ...] = tuple((c, z) for c in (0.9, 0.45, 0.25) for z in (0.15, 0.25, 0.5, 1.0))


@dataclass(frozen=True)
class SweepParams:
    """The identification experiment (our choices; docs/hq.md gives the reasons)."""

    start_s: float = field(default=1.5, metadata={"gt": 0, "unit": "s",
                                                    "doc": "sweep start (after the compressed engage sequence and its 0.2 s fade)"})
    duration_s: float = field(default=25.0, metadata={"gt": 0, "unit": "s"})
    tail_s: float = field(default=5.0, metadata={
        "ge": 0, "unit": "s",
        "doc": "record kept after the sweep so the response has died out: the transform ratio of records "
               "that start and end at rest is the system's frequency response"})
    f0_rad_s: float = field(default=0.3, metadata={"gt": 0, "unit": "rad/s", "doc": "start frequency"})
    f1_rad_s: float = field(default=12.0, metadata={"gt": 0, "unit": "rad/s", "doc": "end frequency"})
    pitch_amplitude_deg: float = field(default=3.0, metadata={"gt": 0, "le": 20, "unit": "deg",
                                                               "doc": "pitch stick amplitude (full travel 20 deg)"})
    roll_amplitude_deg: float = field(default=1.0, metadata={"gt": 0, "le": 20, "unit": "deg"})
    fit_lo_rad_s: float = field(default=0.5, metadata={"gt": 0, "unit": "rad/s", "doc": "LOES band, low end"})
    fit_hi_rad_s: float = field(default=10.0, metadata={"gt": 0, "unit": "rad/s", "doc": "LOES band, high end"})
    fit_points: int = field(default=20, metadata={"ge": 6, "le": 200})
    roll_fit_lo_rad_s: float = field(default=0.35, metadata={
        "gt": 0, "unit": "rad/s", "doc": "roll LOES band, low end (the roll model's bandwidth region: a "
                                         "first-order LOES cannot follow the second-order model's -40 dB/decade above it)"})
    roll_fit_hi_rad_s: float = field(default=3.0, metadata={"gt": 0, "unit": "rad/s"})
    band_fraction: float = field(default=0.1, metadata={
        "gt": 0, "le": 1, "doc": "spectral smoothing band around each fit frequency (fraction of the half "
                                 "distance to the neighbour, log scale)"})
    decimate: int = field(default=10, metadata={
        "ge": 1, "le": 50, "doc": "average this many 1 ms samples before the transform (the stick frames "
                                  "arrive every 10 ms; the same average on input and output cancels in the ratio)"})

    def __post_init__(self) -> None:
        if not self.f0_rad_s < self.fit_lo_rad_s < self.fit_hi_rad_s <= self.f1_rad_s:
            raise ConfigError("f0_rad_s", f"expected f0 < fit_lo < fit_hi <= f1, got {self.f0_rad_s}, "
                                          f"{self.fit_lo_rad_s}, {self.fit_hi_rad_s}, {self.f1_rad_s}")

    def frequencies(self) -> np.ndarray:
        return default_frequencies(self.fit_points, self.fit_lo_rad_s, self.fit_hi_rad_s)

    def roll_frequencies(self) -> np.ndarray:
        return default_frequencies(self.fit_points, self.roll_fit_lo_rad_s, self.roll_fit_hi_rad_s)

    def signal(self, n_ticks: int, dt: float, amplitude_deg: float) -> np.ndarray:
        inp = ScriptedInput(axis="pitch", kind="sweep", start_s=self.start_s, amplitude_deg=amplitude_deg,
                            f0_rad_s=self.f0_rad_s, f1_rad_s=self.f1_rad_s, duration_s=self.duration_s)
        return np.array([scripted_value(inp, k * dt) for k in range(n_ticks)])


@dataclass
class VerifyResult:
    data: dict
    wall_s: float
    frequencies: np.ndarray
    responses: dict = field(default_factory=dict, repr=False)


def verify_config(base: BenchConfig, sweep: SweepParams) -> BenchConfig:
    """The identification scenario on ``base``: compressed engage, no task, the sweep's duration."""
    over = {"scenario": {"duration_s": sweep.start_s + sweep.duration_s + sweep.tail_s, "model": "FULL",
                         "engage": {"sp_triggers_s": 0.2, "exp_triggers_s": 0.3, "hands_off_s": 0.5,
                                    "hands_on_s": 0.7, "release_s": None, "disconnect_s": None},
                         "task": {"kind": "none"}, "stick": {"source": "none", "hands_on_from_s": 0.0},
                         "settings_changes": []},
            # the identification is of the response to the requested input; a linear stick (the
            # deflection per full travel, no breakout) keeps the sweep small and free of the force
            # stick's breakout step
            "control": {"stick": {"feel": "travel"}}}
    return from_dict(BenchConfig, merge(to_dict(base), over))


def _with_settings(cfg: BenchConfig, **settings: Any) -> BenchConfig:
    return from_dict(BenchConfig, merge(to_dict(cfg), {"control": {"settings": settings}}))


def _discrete_rate(model, u: np.ndarray) -> np.ndarray:
    """Rate output of a reference model (the law's discrete ZOH model, no hedge) for input ``u``."""
    from scipy import signal

    num, den = signal.ss2tf(np.array(model.ad), np.array(model.bd)[:, :1], np.array([[0.0, 1.0, 0.0]]),
                            np.zeros((1, 1)))
    return signal.lfilter(num[0], den, u)


def fit_pitch_fixed_t2(w: np.ndarray, response: np.ndarray, t_theta2_s: float, start: PitchLoes,
                       tau_max_s: float = 0.3) -> PitchLoes:
    """Pitch LOES output-error fit with ``T_theta2`` held at the airframe's (MIL-STD-1797A practice
    when ``n/alpha`` is not measured), from the start ``start``."""
    from scipy import optimize

    def res(x):
        r = pitch_loes_response(w, x[0], t_theta2_s, x[1], x[2], x[3]) / response
        return np.concatenate([20.0 * np.log10(np.abs(r)), math.sqrt(0.0175) * np.degrees(np.angle(r))])

    x0 = np.array([start.k, max(start.omega_sp_rad_s, 1e-3), min(max(start.zeta_sp, -4.9), 19.9),
                   min(max(start.tau_s, 0.0), tau_max_s)])
    sol = optimize.least_squares(res, x0, bounds=([-np.inf, 1e-6, -5.0, 0.0], [np.inf, np.inf, 20.0, tau_max_s]))
    k, om, ze, tau = (float(v) for v in sol.x)
    cost = mismatch_cost(pitch_loes_response(w, k, t_theta2_s, om, ze, tau), response)
    return PitchLoes(k=k, t_theta2_s=t_theta2_s, omega_sp_rad_s=om, zeta_sp=ze, tau_s=tau, cost=cost,
                     ee_cost=start.ee_cost, n_points=int(w.size))


def sweep_response(u: np.ndarray, y: np.ndarray, dt_s: float, omega_rad_s: np.ndarray,
                   band_fraction: float = 0.1, bins: int = 5, decimate: int = 10):
    """Frequency response ``Y/U`` of records that start and end at rest, with its coherence.

    The records are averaged over ``decimate`` samples (the same filter on both cancels in the
    ratio), referred to their first sample (the trim), transformed at ``bins`` frequencies spread
    over a narrow band around each target and combined as ``sum(conj(U) Y) / sum(|U|^2)``. Unlike
    :func:`vsis_hil.loes.estimate_frequency_response` the means are not removed: a sweep from rest
    to rest has a transform that is exactly the system's response times the input's, and the
    mean of a record is not its trim.

    Returns
    -------
    vsis_hil.loes.FrequencyResponse
    """
    from vsis_hil.loes import FrequencyResponse, _band_edges

    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    m = (u.size // decimate) * decimate
    u = u[:m].reshape(-1, decimate).mean(axis=1)
    y = y[:m].reshape(-1, decimate).mean(axis=1)
    u = u - u[0]
    y = y - y[0]
    h = dt_s * decimate
    t = np.arange(u.size) * h
    w = np.asarray(omega_rad_s, dtype=float)
    lo, hi = _band_edges(w, band_fraction)
    fine = np.exp(np.linspace(np.log(lo), np.log(hi), bins, axis=1))     # (n, bins)
    kern = np.exp(-1j * fine[..., None] * t)                             # (n, bins, samples)
    uf = kern @ u
    yf = kern @ y
    suu = np.sum(np.abs(uf) ** 2, axis=1)
    syy = np.sum(np.abs(yf) ** 2, axis=1)
    suy = np.sum(np.conj(uf) * yf, axis=1)
    if np.any(suu <= 0):
        raise ValueError("the input has no power at some target frequencies")
    coh = np.abs(suy) ** 2 / (suu * np.maximum(syy, np.finfo(float).tiny))
    return FrequencyResponse(omega_rad_s=w, response=suy / suu, coherence=np.clip(coh, 0.0, 1.0))


def verify(base: BenchConfig, grid: Sequence[tuple[float, float]] = PAPER_GRID, *,
           sweep: SweepParams | None = None, categories: Sequence[str] = ("A", "B", "C"),
           progress: bool = False) -> VerifyResult:
    """Requested against achieved handling qualities of FULL and CAPR over ``grid``.

    Parameters
    ----------
    base : BenchConfig
        Condition, plant, servos and law; the settings of each grid point replace its CAP and zeta_q
        (roll settings, stick gains and PCH are the base's).
    grid : sequence of (CAP, zeta_q)
    sweep : SweepParams, optional
    categories : flight-phase categories to grade

    Returns
    -------
    VerifyResult
        ``data``: ``condition``, ``pitch`` (one row per grid point), ``roll``, ``bare``; JSON-able.
    """
    sweep = sweep or SweepParams()
    if not grid:
        raise ConfigError("grid", "expected at least one (CAP, zeta) pair, got none")
    wall0 = time.perf_counter()
    cfg0 = verify_config(base, sweep)
    cfgs = [_with_settings(cfg0, cap=float(c), zeta_q=float(z)) for c, z in grid]
    cfgs.append(cfg0)  # the roll sweep, at the base settings
    worlds = build_worlds(cfgs)
    n = len(cfgs)
    dt = cfg0.control.dt_s
    n_ticks = int(round(cfg0.scenario.duration_s / dt))
    prog = np.zeros((n_ticks, n, 2))
    prog[:, :-1, 0] = sweep.signal(n_ticks, dt, sweep.pitch_amplitude_deg)[:, None]
    prog[:, -1, 1] = sweep.signal(n_ticks, dt, sweep.roll_amplitude_deg)
    res = run_batch(cfgs, worlds=worlds, stick_program=prog, record_every=1, progress=progress,
                    record=("u_req_q_rad", "u_req_p_rad_s", "q_rad_s", "p_rad_s", "de_saturated", "da_saturated",
                            "de_rad", "da_rad"), desc="hq verify")
    rec = res.records
    k0 = int(round(sweep.start_s / dt))
    win = slice(k0, n_ticks)
    w = sweep.frequencies()
    w0 = worlds[0]
    tas = w0.trim.tas_m_s
    g = cfg0.control.reference.g_m_s2
    rows = []
    responses: dict[str, Any] = {}
    for i, (cap_req, zeta_req) in enumerate(grid):
        coeffs = design_coefficients(cfgs[i].control, worlds[i].trim_info)
        u = rec["u_req_q_rad"][win, i]
        fr = sweep_response(u, rec["q_rad_s"][win, i], dt, w, sweep.band_fraction, decimate=sweep.decimate)
        full = fit_pitch_loes(w, fr.response)
        bare_t2 = worlds[i].trim_info.t_theta2_s
        t2_fixed = not (0.5 * bare_t2 <= full.t_theta2_s <= 2.0 * bare_t2)
        if t2_fixed:
            # the free fit traded the lead against the poles (an overdamped response has little to
            # pin T_theta2 down): hold it at the airframe's, which the control system cannot change
            start = PitchLoes(k=coeffs.pitch.n1, t_theta2_s=bare_t2, omega_sp_rad_s=math.sqrt(coeffs.pitch.d0),
                              zeta_sp=float(zeta_req), tau_s=0.05, cost=full.cost, ee_cost=full.ee_cost,
                              n_points=full.n_points)
            full = fit_pitch_fixed_t2(w, fr.response, bare_t2, start)
        held = full if t2_fixed else fit_pitch_fixed_t2(w, fr.response, bare_t2, full)
        capr_q = _discrete_rate(coeffs.pitch, rec["u_req_q_rad"][:, i])[win]
        fr_c = sweep_response(u, capr_q, dt, w, sweep.band_fraction, decimate=sweep.decimate)
        capr = fit_pitch_loes(w, fr_c.response)
        sat_s = float(rec["de_saturated"][win, i].sum() * dt)
        de_inc = float(np.degrees(np.max(np.abs(rec["de_rad"][win, i] - worlds[i].trim.de_rad))))
        full_cap = full.cap(tas, g)
        capr_cap = capr.cap(tas, g)
        row = {
            "requested": {"cap": cap_req, "zeta": zeta_req, "omega_sp_rad_s": math.sqrt(coeffs.pitch.d0),
                          "levels": {c: cap_zeta_level(cap_req, zeta_req, c) for c in categories}},
            "full": {"cap": full_cap, "zeta": full.zeta_sp, "omega_sp_rad_s": full.omega_sp_rad_s,
                     "tau_e_s": full.tau_s, "t_theta2_s": full.t_theta2_s, "t_theta2_fixed": t2_fixed,
                     "k": full.k, "mismatch": full.cost,
                     "cap_t2_airframe": held.cap(tas, g), "zeta_t2_airframe": held.zeta_sp,
                     "mismatch_t2_airframe": held.cost,
                     "cap_error_pct": 100.0 * (full_cap / cap_req - 1.0),
                     "zeta_error_pct": 100.0 * (full.zeta_sp / zeta_req - 1.0),
                     "levels": {c: cap_zeta_level(full_cap, full.zeta_sp, c) for c in categories},
                     "tau_level": delay_level(full.tau_s),
                     "min_coherence": float(fr.coherence.min()),
                     "saturated_s": sat_s, "max_elevator_increment_deg": de_inc},
            "capr": {"cap": capr_cap, "zeta": capr.zeta_sp, "omega_sp_rad_s": capr.omega_sp_rad_s,
                     "tau_e_s": capr.tau_s, "mismatch": capr.cost,
                     "cap_error_pct": 100.0 * (capr_cap / cap_req - 1.0),
                     "zeta_error_pct": 100.0 * (capr.zeta_sp / zeta_req - 1.0),
                     "levels": {c: cap_zeta_level(capr_cap, capr.zeta_sp, c) for c in categories}},
        }
        rows.append(row)
        responses[f"{cap_req}/{zeta_req}"] = {"full": fr, "capr": fr_c}
    # roll: the last run
    i = n - 1
    coeffs = design_coefficients(cfgs[i].control, worlds[i].trim_info)
    wr = sweep.roll_frequencies()
    u = rec["u_req_p_rad_s"][win, i]
    fr = sweep_response(u, rec["p_rad_s"][win, i], dt, wr, sweep.band_fraction, decimate=sweep.decimate)
    roll_full = fit_roll_loes(wr, fr.response, tau_max_s=0.5)
    roll_req = fit_roll_loes(wr, coeffs.roll.frequency_response(wr), tau_max_s=0.5)
    capr_p = _discrete_rate(coeffs.roll, rec["u_req_p_rad_s"][:, i])[win]
    roll_capr = fit_roll_loes(wr, sweep_response(u, capr_p, dt, wr, sweep.band_fraction,
                                                 decimate=sweep.decimate).response, tau_max_s=0.5)
    st = cfgs[i].control.settings
    roll = {"omega_p_rad_s": st.omega_p_rad_s, "zeta_p": st.zeta_p,
            "requested": {"t_r_s": roll_req.t_r_s, "tau_e_s": roll_req.tau_s, "mismatch": roll_req.cost,
                          "levels": {c: roll_level(roll_req.t_r_s, c) for c in categories}},
            "capr": {"t_r_s": roll_capr.t_r_s, "tau_e_s": roll_capr.tau_s, "mismatch": roll_capr.cost,
                     "t_r_error_pct": 100.0 * (roll_capr.t_r_s / roll_req.t_r_s - 1.0)},
            "full": {"t_r_s": roll_full.t_r_s, "tau_e_s": roll_full.tau_s, "mismatch": roll_full.cost,
                     "t_r_error_pct": 100.0 * (roll_full.t_r_s / roll_req.t_r_s - 1.0),
                     "levels": {c: roll_level(roll_full.t_r_s, c) for c in categories},
                     "tau_level": delay_level(roll_full.tau_s),
                     "saturated_s": float(rec["da_saturated"][win, i].sum() * dt),
                     "max_aileron_increment_deg": float(np.degrees(np.max(np.abs(rec["da_rad"][win, i]
                                                                               - worlds[i].trim.inputs.da_rad))))}}
    bare = w0.loes
    data = {
        "condition": {"alt_m": w0.trim.alt_m, "tas_m_s": tas, "ias_m_s": w0.trim.ias_m_s,
                      "k_theta": w0.trim_info.k_theta, "t_theta2_s": w0.trim_info.t_theta2_s},
        "sweep": to_dict(sweep),
        "categories": list(categories),
        "bare": {"cap": bare.cap(tas, g), "zeta": bare.zeta_sp, "omega_sp_rad_s": bare.omega_sp_rad_s,
                 "tau_e_s": bare.tau_s, "levels": {c: cap_zeta_level(bare.cap(tas, g), bare.zeta_sp, c)
                                                   for c in categories}},
        "pitch": rows,
        "roll": roll,
        "simulation_wall_s": res.wall_s,
    }
    wall = time.perf_counter() - wall0
    data["wall_s"] = wall
    return VerifyResult(data=data, wall_s=wall, frequencies=w, responses=responses)
