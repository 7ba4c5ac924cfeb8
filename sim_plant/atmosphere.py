"""International Standard Atmosphere (troposphere and lower stratosphere) and airspeed conversions.

ISA up to 20 km: a linear temperature lapse of -6.5 K/km to the tropopause at 11 km, isothermal
(216.65 K) above. Geometric altitude is used as geopotential altitude (flat earth; the difference
is 0.06 % at 4000 m), and on this standard day pressure altitude equals geometric altitude.
Calibrated airspeed from the compressible pitot relation (subsonic); the indicated airspeed of the
bench is the calibrated one (no position or instrument error: an assumption).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

T0_K = 288.15
P0_PA = 101325.0
RHO0_KG_M3 = P0_PA / (287.05287 * T0_K)  # 1.2250 kg/m^3
LAPSE_K_M = 0.0065
R_J_KG_K = 287.05287
GAMMA = 1.4
G0_M_S2 = 9.80665
H_TROPOPAUSE_M = 11000.0
H_MAX_M = 20000.0
T11_K = T0_K - LAPSE_K_M * H_TROPOPAUSE_M
#: exponent of the troposphere pressure law, g/(L R)
EXP_P = G0_M_S2 / (LAPSE_K_M * R_J_KG_K)
#: exponent of the troposphere density law, g/(L R) - 1
EXP_RHO = EXP_P - 1.0
P11_PA = P0_PA * (T11_K / T0_K) ** EXP_P
RHO11_KG_M3 = P11_PA / (R_J_KG_K * T11_K)
A0_M_S = math.sqrt(GAMMA * R_J_KG_K * T0_K)
#: 1/scale height of the isothermal layer
K_STRAT_1_M = G0_M_S2 / (R_J_KG_K * T11_K)

__all__ = ["isa", "isa_array", "cas_from_tas", "tas_from_cas", "T0_K", "P0_PA", "RHO0_KG_M3", "A0_M_S"]


@njit(cache=True)
def isa(alt_m: float) -> tuple[float, float, float, float]:
    """ISA state at a geometric altitude (a compiled kernel, callable from njit code).

    Returns
    -------
    (temperature_k, pressure_pa, density_kg_m3, speed_of_sound_m_s)
    """
    if alt_m <= H_TROPOPAUSE_M:
        theta = 1.0 - LAPSE_K_M * alt_m / T0_K
        t = T0_K * theta
        p = P0_PA * theta ** EXP_P
    else:
        t = T11_K
        p = P11_PA * math.exp(-K_STRAT_1_M * (alt_m - H_TROPOPAUSE_M))
    return t, p, p / (R_J_KG_K * t), math.sqrt(GAMMA * R_J_KG_K * t)


def isa_array(alt_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`isa` for an array of altitudes (any shape); same formulas, elementwise."""
    h = np.asarray(alt_m, dtype=float)
    tropo = h <= H_TROPOPAUSE_M
    theta = 1.0 - LAPSE_K_M * np.where(tropo, h, H_TROPOPAUSE_M) / T0_K
    t = np.where(tropo, T0_K * theta, T11_K)
    p = np.where(tropo, P0_PA * theta ** EXP_P,
                 P11_PA * np.exp(-K_STRAT_1_M * (np.maximum(h, H_TROPOPAUSE_M) - H_TROPOPAUSE_M)))
    return t, p, p / (R_J_KG_K * t), np.sqrt(GAMMA * R_J_KG_K * t)


def cas_from_tas(tas_m_s: float, alt_m: float) -> float:
    """Calibrated airspeed [m/s] of a true airspeed at an ISA altitude (subsonic pitot relation)."""
    t, p, _, a = isa(alt_m)
    mach = tas_m_s / a
    qc = p * ((1.0 + 0.2 * mach * mach) ** 3.5 - 1.0)
    return A0_M_S * math.sqrt(5.0 * ((qc / P0_PA + 1.0) ** (2.0 / 7.0) - 1.0))


def tas_from_cas(cas_m_s: float, alt_m: float) -> float:
    """True airspeed [m/s] of a calibrated airspeed at an ISA altitude (inverse of :func:`cas_from_tas`)."""
    t, p, _, a = isa(alt_m)
    qc = P0_PA * ((1.0 + 0.2 * (cas_m_s / A0_M_S) ** 2) ** 3.5 - 1.0)
    mach = math.sqrt(5.0 * ((qc / p + 1.0) ** (2.0 / 7.0) - 1.0))
    return mach * a
