"""Design-time link between plant and law: the CAP model's K_theta and T_theta2 from a LOES fit.

The CAP reference model (eq. 14-15) borrows its numerator from the bare aircraft: ``K_theta`` and
``T_theta2`` of a pitch-rate LOES fitted to the bare aircraft's ``q/delta_e`` at the trim condition
(paper III.B, Morelli's method). This module does that fit on the plant's linearisation and packs the
result, with the trim deflections and attitude, into the :class:`~vsis_hil.control.params.TrimInfo`
the law is initialised with. It is the only part of the control package that imports the plant;
the law itself never does.

Sign: the plant's ``q/delta_e`` gain is negative (trailing edge down pitches nose down); the law's
``K_theta`` is per rad of nose-up elevator, so it is the fitted gain with its sign flipped.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vsis_hil.control.params import ReferenceParams, TrimInfo
from vsis_hil.loes import PitchLoes, RollLoes, default_frequencies, fit_pitch_loes, fit_roll_loes

__all__ = ["bare_pitch_loes", "bare_roll_loes", "trim_info_from_plant", "siso_response"]


def siso_response(a: np.ndarray, b: np.ndarray, c: np.ndarray, omega_rad_s) -> np.ndarray:
    """``c (j w I - a)^-1 b`` at each frequency; ``a`` (n, n), ``b`` (n,), ``c`` (n,)."""
    n = a.shape[0]
    eye = np.eye(n)
    return np.array([c @ np.linalg.solve(1j * w * eye - a, b) for w in np.asarray(omega_rad_s, dtype=float)])


def _linearisation(plant_params: Any, trim: Any):
    from sim_plant.linearise import linearise

    return linearise(plant_params, trim)


def bare_pitch_loes(plant_params: Any, trim: Any, ref: ReferenceParams | None = None,
                    lin: Any = None) -> PitchLoes:
    """Pitch-rate LOES of the bare aircraft ``q/delta_e`` at ``trim`` (plant linearisation).

    Parameters
    ----------
    plant_params : sim_plant.params.PlantParams
    trim : sim_plant.trim.TrimResult
    ref : ReferenceParams, optional
        Fit band and number of points (defaults: 20 points over 1-10 rad/s).
    lin : sim_plant.linearise.Linearisation, optional
        Reuse a linearisation.
    """
    from sim_plant.linearise import frequency_response, q_de_transfer_function

    ref = ref or ReferenceParams()
    lin = lin or _linearisation(plant_params, trim)
    num, den = q_de_transfer_function(lin)
    w = default_frequencies(ref.loes_points, ref.loes_lo_rad_s, ref.loes_hi_rad_s)
    return fit_pitch_loes(w, frequency_response(num, den, w))


def bare_roll_loes(plant_params: Any, trim: Any, lo_rad_s: float = 0.5, hi_rad_s: float = 10.0,
                   n: int = 20, lin: Any = None) -> RollLoes:
    """First-order roll LOES of the bare aircraft ``p/delta_a`` (lateral block of the linearisation)."""
    from sim_plant.linearise import ASYMMETRIC

    lin = lin or _linearisation(plant_params, trim)
    a, b = lin.block(ASYMMETRIC, ("da_rad",))
    c = np.zeros(len(ASYMMETRIC))
    c[ASYMMETRIC.index("p_rad_s")] = 1.0
    w = default_frequencies(n, lo_rad_s, hi_rad_s)
    return fit_roll_loes(w, siso_response(a, b[:, 0], c, w))


def trim_info_from_plant(plant_params: Any, trim: Any, ref: ReferenceParams | None = None
                         ) -> tuple[TrimInfo, PitchLoes]:
    """:class:`TrimInfo` for the law at the plant's trim, with ``K_theta``, ``T_theta2`` from its LOES.

    Returns the trim info and the fit itself (for reporting: ``K_theta, T_theta2, omega_sp, zeta_sp,
    tau`` and the mismatch cost).
    """
    fit = bare_pitch_loes(plant_params, trim, ref)
    info = TrimInfo(tas_m_s=float(trim.tas_m_s), alt_m=float(trim.alt_m), de_rad=float(trim.de_rad),
                    da_rad=float(trim.inputs.da_rad), dr_rad=float(trim.inputs.dr_rad),
                    theta_rad=float(trim.theta_rad), alpha_rad=float(trim.alpha_rad),
                    k_theta=-fit.k, t_theta2_s=fit.t_theta2_s)
    return info, fit
