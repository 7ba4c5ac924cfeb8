"""Compiled numeric kernels of the plant: equations of motion, RK4, ISA, readings, hinge moments,
sensors and Dryden turbulence (issue 13).

Every model of the plant is written once here, as numba ``njit(cache=True)`` functions on float64
arrays and scalars; :class:`~sim_plant.simulator.PlantSimulator` (one aircraft, the CAN node),
:class:`~sim_plant.batch.BatchPlantModel` and :mod:`vsis_hil.hq.batch` (N runs, ``prange`` over the
batch axis) call the same functions, and any other njit code can call them per run. The formulas,
and their order of operations, are those documented in :mod:`sim_plant.eom` (equations of motion),
:mod:`sim_plant.atmosphere`, :mod:`sim_plant.hinge`, :mod:`sim_plant.sensors` and
:mod:`sim_plant.turbulence`; without fastmath the compiled results equal the interpreted ones bit
for bit (``NUMBA_DISABLE_JIT=1`` runs these functions as plain Python).

Parameters are packed once by plain-Python ``pack_*`` functions into float64 vectors with the
named indices ``K_*`` (plant), ``S_*`` (sensor rows) and ``T_*`` (turbulence). Random numbers stay
with the seeded :class:`numpy.random.Generator` of the Python side, which draws them in blocks; a
kernel receives the sensor noise already scaled and offset by the bias (one row of 18 per sample)
and the turbulence's white noise (3 per step).

Array layouts (one aircraft; batch drivers add a leading axis of N):

- state ``x`` (14, :data:`~sim_plant.eom.STATE_NAMES`), inputs ``u`` (5,
  :data:`~sim_plant.eom.INPUT_NAMES`), body-axis gust ``gust`` (3) [m/s];
- ``out`` (:data:`N_OUT`): measured readings at ``O_SENS`` and true readings at ``O_TRUTH`` (18 each,
  :data:`~sim_plant.params.SENSOR_NAMES` order), hinge moments ``he ha hr`` [N m] at ``O_LOAD``, air
  data ``qbar_pa mach rho_kg_m3 tas_m_s alpha_rad beta_rad`` at ``O_AIR``;
- ``work`` (:data:`N_WORK`): scratch of the integrator (four derivatives, a stage state, the
  auxiliary values of the right-hand side);
- the ISA kernel is :func:`sim_plant.atmosphere.isa`;
- sensor delay line ``sbuf`` (L, 18), with ``sstate`` (2): sample counter, filled flag (floats,
  exact to 2**53 samples);
- for the single aircraft driven from Python, :func:`plant_sim_tick` takes all of that as one
  memory vector ``mem`` (layout ``M_*``, :func:`mem_size`), one parameter vector ``P`` (plant,
  sensor rows and turbulence at ``P_K``, ``P_SP``, ``P_T``) and one random block (``B_*``): each
  array argument of a compiled call costs a type check, and the node's tick is a few microseconds.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from sim_plant import atmosphere as isa_mod
from sim_plant.atmosphere import isa

__all__ = ["pack_plant", "pack_sensors", "pack_dryden", "plant_rhs", "plant_rk4", "plant_advance", "isa",
           "true_readings", "hinge_moments", "sensor_sample", "dryden_step", "plant_full_step",
           "batch_rhs", "batch_advance", "batch_full_step", "batch_full_step_serial", "PARALLEL_MIN_RUNS", "N_K", "N_OUT", "N_WORK", "N_T",
           "O_SENS", "O_TRUTH", "O_LOAD", "O_AIR", "N_AUX", "plant_sim_tick", "mem_size"]

# ---- packed plant parameters ---------------------------------------------------------------------
#: constants of :meth:`sim_plant.eom.PlantModel._constants`, in this order, then derived ones
_AERO_KEYS = ("m", "g", "S", "c", "b", "inv_vr", "de_r", "tab_r", "cos_ar", "sin_ar", "CX_r", "CZ_r", "Cm_r",
              "CXu", "CXa", "CXad", "CXq", "CXde", "CZu", "CZa", "CZad", "CZq", "CZde", "CZtab",
              "Cmu", "Cma", "Cmad", "Cmq", "Cmde", "Cmtab", "CYb", "CYbd", "CYp", "CYr", "CYda", "CYdr",
              "Clb", "Clp", "Clr", "Clda", "Cldr", "Cnb", "Cnbd", "Cnp", "Cnr", "Cnda", "Cndr",
              "c1", "c2", "c3", "c4", "c5", "c6", "c7", "c8", "c9", "thrust_max", "lapse", "lapse_strat",
              "inv_tau", "wn", "we", "wd")
(K_M, K_G, K_S, K_C, K_B, K_INV_VR, K_DE_R, K_TAB_R, K_COS_AR, K_SIN_AR, K_CX_R, K_CZ_R, K_CM_R,
 K_CXU, K_CXA, K_CXAD, K_CXQ, K_CXDE, K_CZU, K_CZA, K_CZAD, K_CZQ, K_CZDE, K_CZTAB,
 K_CMU, K_CMA, K_CMAD, K_CMQ, K_CMDE, K_CMTAB, K_CYB, K_CYBD, K_CYP, K_CYR, K_CYDA, K_CYDR,
 K_CLB, K_CLP, K_CLR, K_CLDA, K_CLDR, K_CNB, K_CNBD, K_CNP, K_CNR, K_CNDA, K_CNDR,
 K_C1, K_C2, K_C3, K_C4, K_C5, K_C6, K_C7, K_C8, K_C9, K_TMAX, K_LAPSE, K_LAPSE_STRAT,
 K_INV_TAU, K_WN, K_WE, K_WD) = range(len(_AERO_KEYS))
_n = len(_AERO_KEYS)
# derived: 1/m, b/2, alpha-dot and beta-dot force factors, wind and beta-dot flags
(K_INV_M, K_HALF_B, K_XAD, K_ZAD, K_YBD, K_HAS_WIND, K_HAS_BDOT) = range(_n, _n + 7)
_n += 7
# readings: alpha of the fuselage reference line and its half-angle rotation, accelerometer location
(K_AR, K_H2, K_S2, K_RX, K_RY, K_RZ, K_HAS_LOC) = range(_n, _n + 7)
_n += 7
# hinge moments: qbar * S_s * c_s * (ch0 + ch_alpha flow + ch_delta delta [+ ch_tab tab])
(K_HE_S, K_HE_C, K_HE_CH0, K_HE_CHA, K_HE_CHD, K_HE_CHT,
 K_HA_S, K_HA_C, K_HA_CH0, K_HA_CHA, K_HA_CHD,
 K_HR_S, K_HR_C, K_HR_CH0, K_HR_CHA, K_HR_CHD) = range(_n, _n + 16)
_n += 16
#: length of a packed plant parameter vector
N_K = _n

# ---- output and work layouts ---------------------------------------------------------------------
O_SENS, O_TRUTH, O_LOAD, O_AIR = 0, 18, 36, 39
N_OUT = 45
#: auxiliary values of :func:`plant_rhs` (:data:`sim_plant.eom.AUX_NAMES`)
N_AUX = 9
_W_K1, _W_K2, _W_K3, _W_K4, _W_XT, _W_AUX = 0, 14, 28, 42, 56, 70
N_WORK = 70 + N_AUX

# ---- sensor parameter rows (each 18 long) ---------------------------------------------------------
S_DELAY, S_QUANTUM, S_HAS_Q, S_INV_Q = 0, 1, 2, 3
_PSI = 8
_TWO_PI = 2.0 * math.pi

# ---- ISA constants, frozen into the kernels --------------------------------------------------------
_T0, _L0, _P0 = isa_mod.T0_K, isa_mod.LAPSE_K_M, isa_mod.P0_PA
_EXP_RHO, _RHO0 = isa_mod.EXP_RHO, isa_mod.RHO0_KG_M3
_H11, _RHO11, _K11 = isa_mod.H_TROPOPAUSE_M, isa_mod.RHO11_KG_M3, isa_mod.K_STRAT_1_M
_A0 = isa_mod.A0_M_S


def pack_plant(constants: dict, alpha_ref_rad: float, accel_location_m=(0.0, 0.0, 0.0), hinge=None) -> np.ndarray:
    """The plant's parameter vector (:data:`N_K`) from :meth:`PlantModel.constants
    <sim_plant.eom.PlantModel>`, the fuselage reference angle [rad], the accelerometer location
    (fuselage axes, m) and the :class:`~sim_plant.params.HingeParams` (``None``: zero hinge moments)."""
    k = np.zeros(N_K)
    for i, key in enumerate(_AERO_KEYS):
        k[i] = float(constants[key])
    inv_m = 1.0 / constants["m"]
    k[K_INV_M] = inv_m
    k[K_HALF_B] = 0.5 * constants["b"]
    # the same products as the closed form of eom's docstring, evaluated once
    k[K_XAD] = constants["S"] * constants["CXad"] * constants["c"] * inv_m
    k[K_ZAD] = constants["S"] * constants["CZad"] * constants["c"] * inv_m
    k[K_YBD] = constants["S"] * constants["CYbd"] * constants["b"] * inv_m
    k[K_HAS_WIND] = float((constants["wn"], constants["we"], constants["wd"]) != (0.0, 0.0, 0.0))
    k[K_HAS_BDOT] = float((constants["CYbd"], constants["Cnbd"]) != (0.0, 0.0))
    k[K_AR] = alpha_ref_rad
    k[K_H2] = math.cos(0.5 * alpha_ref_rad)
    k[K_S2] = math.sin(0.5 * alpha_ref_rad)
    rx, ry, rz = (float(v) for v in accel_location_m)
    k[K_RX], k[K_RY], k[K_RZ] = rx, ry, rz
    k[K_HAS_LOC] = float(bool(rx or ry or rz))
    if hinge is not None:
        e, a, r = hinge.elevator, hinge.aileron, hinge.rudder
        k[K_HE_S:K_HE_CHT + 1] = (e.area_m2, e.chord_m, e.ch0, e.ch_alpha, e.ch_delta, e.ch_tab)
        k[K_HA_S:K_HA_CHD + 1] = (a.area_m2, a.chord_m, a.ch0, a.ch_alpha, a.ch_delta)
        k[K_HR_S:K_HR_CHD + 1] = (r.area_m2, r.chord_m, r.ch0, r.ch_alpha, r.ch_delta)
    return k


def pack_sensors(sensor_params, sensor_names) -> tuple[np.ndarray, int]:
    """Sensor rows ``(4, 18)`` (delay [samples], quantum, has-quantum flag, 1/quantum) and the
    length of the delay line."""
    ch = [sensor_params.channel(n) for n in sensor_names]
    sp = np.zeros((4, len(ch)))
    sp[S_DELAY] = [c.delay_samples for c in ch]
    sp[S_QUANTUM] = [c.quantum for c in ch]
    sp[S_HAS_Q] = [1.0 if c.quantum > 0.0 else 0.0 for c in ch]
    sp[S_INV_Q] = [1.0 / c.quantum if c.quantum > 0.0 else 1.0 for c in ch]
    return sp, int(sp[S_DELAY].max()) + 1


#: turbulence parameters: u (first order: a, b, c), v and w (second order: A 2x2 row-major, B 2, C 2)
(T_AU, T_BU, T_CU) = range(3)
T_V, T_W = 3, 11
N_T = 19


def pack_dryden(filters) -> np.ndarray:
    """Turbulence vector (:data:`N_T`) from the ``(Ad, Bd, C)`` of the u, v and w filters."""
    t = np.zeros(N_T)
    (au, bu, cu), fv, fw = filters
    t[T_AU], t[T_BU], t[T_CU] = au[0, 0], bu[0, 0], cu[0, 0]
    for base, (A, B, C) in ((T_V, fv), (T_W, fw)):
        t[base:base + 4] = A.ravel()
        t[base + 4:base + 6] = B.ravel()
        t[base + 6:base + 8] = C.ravel()
    return t


# ---- kernels -------------------------------------------------------------------------------------

@njit(cache=True)
def plant_rhs(x, u, gust, k, xdot, aux):
    """State derivative of the 6-DOF (:mod:`sim_plant.eom`) into ``xdot`` (14) and the auxiliary
    values (:data:`~sim_plant.eom.AUX_NAMES`) into ``aux`` (9)."""
    uu, vv, ww, p, q, r = x[0], x[1], x[2], x[3], x[4], x[5]
    q0, q1, q2, q3, h, thr = x[6], x[7], x[8], x[9], x[12], x[13]
    de, da, dr, tab, throttle = u[0], u[1], u[2], u[3], u[4]
    # direction cosines, body <- NED
    q00, q11, q22, q33 = q0 * q0, q1 * q1, q2 * q2, q3 * q3
    q01, q02, q03, q12, q13, q23 = q0 * q1, q0 * q2, q0 * q3, q1 * q2, q1 * q3, q2 * q3
    c11 = q00 + q11 - q22 - q33
    c12 = 2.0 * (q12 + q03)
    c13 = 2.0 * (q13 - q02)
    c21 = 2.0 * (q12 - q03)
    c22 = q00 - q11 + q22 - q33
    c23 = 2.0 * (q23 + q01)
    c31 = 2.0 * (q13 + q02)
    c32 = 2.0 * (q23 - q01)
    c33 = q00 - q11 - q22 + q33
    # air-relative velocity
    if k[K_HAS_WIND] != 0.0:
        wn, we, wd = k[K_WN], k[K_WE], k[K_WD]
        wbx = c11 * wn + c12 * we + c13 * wd
        wby = c21 * wn + c22 * we + c23 * wd
        wbz = c31 * wn + c32 * we + c33 * wd
    else:
        wbx = wby = wbz = 0.0
    ua = uu - wbx - gust[0]
    va = vv - wby - gust[1]
    wa = ww - wbz - gust[2]
    duw = ua * ua + wa * wa
    v2 = duw + va * va
    V = math.sqrt(v2)
    inv_v = 1.0 / V
    alpha = math.atan2(wa, ua)
    beta = math.asin(va * inv_v)
    # ISA density and the thrust lapse
    if h <= _H11:
        th = 1.0 - _L0 * h / _T0
        rho = _RHO0 * th ** _EXP_RHO
        sig_k = th ** k[K_LAPSE]
    else:
        rho = _RHO11 * math.exp(-_K11 * (h - _H11))
        sig_k = (rho / _RHO0) ** k[K_LAPSE_STRAT]
    qbar = 0.5 * rho * v2
    S, c, b = k[K_S], k[K_C], k[K_B]
    qS = qbar * S
    half_b = k[K_HALF_B]
    # non-dimensional motion variables
    uhat = V * k[K_INV_VR] - 1.0
    qhat = q * c * inv_v
    phat = p * half_b * inv_v
    rhat = r * half_b * inv_v
    dde = de - k[K_DE_R]
    dtab = tab - k[K_TAB_R]
    CX0 = k[K_CX_R] + k[K_CXU] * uhat + k[K_CXA] * alpha + k[K_CXQ] * qhat + k[K_CXDE] * dde
    CZ0 = k[K_CZ_R] + k[K_CZU] * uhat + k[K_CZA] * alpha + k[K_CZQ] * qhat + k[K_CZDE] * dde + k[K_CZTAB] * dtab
    Cm0 = k[K_CM_R] + k[K_CMU] * uhat + k[K_CMA] * alpha + k[K_CMQ] * qhat + k[K_CMDE] * dde + k[K_CMTAB] * dtab
    CY0 = k[K_CYB] * beta + k[K_CYP] * phat + k[K_CYR] * rhat + k[K_CYDA] * da + k[K_CYDR] * dr
    Cl = k[K_CLB] * beta + k[K_CLP] * phat + k[K_CLR] * rhat + k[K_CLDA] * da + k[K_CLDR] * dr
    Cn0 = k[K_CNB] * beta + k[K_CNP] * phat + k[K_CNR] * rhat + k[K_CNDA] * da + k[K_CNDR] * dr
    # translational accelerations without the alpha-dot / beta-dot forces
    inv_m, g = k[K_INV_M], k[K_G]
    fx0 = (qS * CX0 + thr * k[K_COS_AR]) * inv_m
    fy0 = qS * CY0 * inv_m
    fz0 = (qS * CZ0 - thr * k[K_SIN_AR]) * inv_m
    ax0 = r * vv - q * ww + fx0 + g * c13
    ay0 = p * ww - r * uu + fy0 + g * c23
    az0 = q * uu - p * vv + fz0 + g * c33
    # air-relative accelerations: the steady wind turns with the body (d/dt C_bn w = -omega x w_b)
    axa = ax0 + q * wbz - r * wby
    aya = ay0 + r * wbx - p * wbz
    aza = az0 + p * wby - q * wbx
    # alpha_dot = (ua wa_dot - wa ua_dot)/(ua^2 + wa^2) with ua_dot, wa_dot linear in alpha_dot
    kx = qbar * k[K_XAD] * inv_v
    kz = qbar * k[K_ZAD] * inv_v
    adot = (ua * aza - wa * axa) / (duw - ua * kz + wa * kx)
    udot = ax0 + kx * adot
    wdot = az0 + kz * adot
    adot_hat = adot * c * inv_v
    Cm = Cm0 + k[K_CMAD] * adot_hat
    if k[K_HAS_BDOT] != 0.0:
        ky = qbar * k[K_YBD] * inv_v
        sq = math.sqrt(duw)
        bdot = (aya * duw - va * (ua * (axa + kx * adot) + wa * (aza + kz * adot))) / (v2 * sq - ky * duw)
        vdot = ay0 + ky * bdot
        Cn = Cn0 + k[K_CNBD] * bdot * b * inv_v
        fy = fy0 + ky * bdot
    else:
        vdot = ay0
        Cn = Cn0
        fy = fy0
    qSb = qS * b
    L = qSb * Cl
    M = qS * c * Cm
    N = qSb * Cn
    c2 = k[K_C2]
    tcmd = k[K_TMAX] * (0.0 if throttle < 0.0 else (1.0 if throttle > 1.0 else throttle)) * sig_k
    xdot[0] = udot
    xdot[1] = vdot
    xdot[2] = wdot
    xdot[3] = (k[K_C1] * r + c2 * p) * q + k[K_C3] * L + k[K_C4] * N
    xdot[4] = k[K_C5] * p * r - k[K_C6] * (p * p - r * r) + k[K_C7] * M
    xdot[5] = (k[K_C8] * p - c2 * r) * q + k[K_C4] * L + k[K_C9] * N
    xdot[6] = -0.5 * (q1 * p + q2 * q + q3 * r)
    xdot[7] = 0.5 * (q0 * p - q3 * q + q2 * r)
    xdot[8] = 0.5 * (q3 * p + q0 * q - q1 * r)
    xdot[9] = 0.5 * (-q2 * p + q1 * q + q0 * r)
    xdot[10] = c11 * uu + c21 * vv + c31 * ww
    xdot[11] = c12 * uu + c22 * vv + c32 * ww
    xdot[12] = -(c13 * uu + c23 * vv + c33 * ww)
    xdot[13] = (tcmd - thr) * k[K_INV_TAU]
    aux[0] = V
    aux[1] = alpha
    aux[2] = beta
    aux[3] = qbar
    aux[4] = rho
    aux[5] = adot
    aux[6] = fx0 + kx * adot
    aux[7] = fy
    aux[8] = fz0 + kz * adot


@njit(cache=True)
def plant_rk4(x, u, gust, k, dt, work, have_k1):
    """One classical RK4 step of length ``dt`` [s], ``x`` updated in place, quaternion renormalised;
    inputs and gust held. ``work[0:14]`` holds the derivative at ``x`` when ``have_k1``."""
    k1 = work[_W_K1:_W_K1 + 14]
    k2 = work[_W_K2:_W_K2 + 14]
    k3 = work[_W_K3:_W_K3 + 14]
    k4 = work[_W_K4:_W_K4 + 14]
    xt = work[_W_XT:_W_XT + 14]
    aux = work[_W_AUX:_W_AUX + N_AUX]
    h2 = 0.5 * dt
    if not have_k1:
        plant_rhs(x, u, gust, k, k1, aux)
    for i in range(14):
        xt[i] = x[i] + h2 * k1[i]
    plant_rhs(xt, u, gust, k, k2, aux)
    for i in range(14):
        xt[i] = x[i] + h2 * k2[i]
    plant_rhs(xt, u, gust, k, k3, aux)
    for i in range(14):
        xt[i] = x[i] + dt * k3[i]
    plant_rhs(xt, u, gust, k, k4, aux)
    h6 = dt / 6.0
    for i in range(14):
        x[i] = x[i] + h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
    n = 1.0 / math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
    x[6] *= n
    x[7] *= n
    x[8] *= n
    x[9] *= n


@njit(cache=True)
def plant_advance(x, u, gust, k, dt, n_steps, work):
    """``n_steps`` RK4 steps with held inputs and gust, ``x`` in place."""
    for _ in range(n_steps):
        plant_rk4(x, u, gust, k, dt, work, False)


@njit(cache=True)
def true_readings(x, xdot, aux, k, r):
    """The 18 true readings (:data:`~sim_plant.params.SENSOR_NAMES`) into ``r`` from a state, its
    derivative and the auxiliary values of :func:`plant_rhs`; returns ``(mach, alpha_fus_rad)``.

    Rates, angular accelerations, attitude and load factors in the fuselage reference axes (pitched
    ``alpha_ref`` above the model's body axes), load factors at the accelerometer location
    (:func:`sim_plant.simulator.true_readings`)."""
    ca, sa = k[K_COS_AR], k[K_SIN_AR]
    g = k[K_G]
    V, alpha_b, beta = aux[0], aux[1], aux[2]
    fx, fy, fz = aux[6], aux[7], aux[8]
    p, q, rr = x[3], x[4], x[5]
    pd, qd, rd = xdot[3], xdot[4], xdot[5]
    # body (reference stability) axes -> fuselage axes: a rotation by alpha_ref about y
    pf, rf = p * ca - rr * sa, p * sa + rr * ca
    pdf, rdf = pd * ca - rd * sa, pd * sa + rd * ca
    fxf, fzf = fx * ca - fz * sa, fx * sa + fz * ca
    if k[K_HAS_LOC] != 0.0:
        rx, ry, rz = k[K_RX], k[K_RY], k[K_RZ]
        # f_loc = f + omega_dot x r + omega x (omega x r)
        w0, w1, w2 = q * rz - rf * ry, rf * rx - pf * rz, pf * ry - q * rx
        fxf += qd * rz - rdf * ry + q * w2 - rf * w1
        fy += rdf * rx - pdf * rz + rf * w0 - pf * w2
        fzf += pdf * ry - qd * rx + pf * w1 - q * w0
    h2, s2 = k[K_H2], k[K_S2]
    q0, q1, q2, q3 = x[6], x[7], x[8], x[9]
    # fuselage attitude: q (x) (cos a/2, 0, sin a/2, 0), then 3-2-1 Euler angles
    a0, a1, a2, a3 = q0 * h2 - q2 * s2, q1 * h2 + q3 * s2, q2 * h2 + q0 * s2, q3 * h2 - q1 * s2
    c13 = 2.0 * (a1 * a3 - a0 * a2)
    c13 = 1.0 if c13 > 1.0 else (-1.0 if c13 < -1.0 else c13)
    phi = math.atan2(2.0 * (a2 * a3 + a0 * a1), a0 * a0 - a1 * a1 - a2 * a2 + a3 * a3)
    psi = math.atan2(2.0 * (a1 * a2 + a0 * a3), a0 * a0 + a1 * a1 - a2 * a2 - a3 * a3)
    h = x[12]
    _t, p_pa, _rho, a_m_s = isa(h)
    mach = V / a_m_s
    qc = p_pa * ((1.0 + 0.2 * mach * mach) ** 3.5 - 1.0)
    ias = _A0 * math.sqrt(5.0 * ((qc / _P0 + 1.0) ** (2.0 / 7.0) - 1.0))
    alpha_f = alpha_b + k[K_AR]
    r[0] = pf
    r[1] = q
    r[2] = rf
    r[3] = pdf
    r[4] = qd
    r[5] = rdf
    r[6] = phi
    r[7] = -math.asin(c13)
    r[8] = psi % _TWO_PI
    r[9] = V
    r[10] = alpha_f
    r[11] = beta
    r[12] = ias
    r[13] = h
    r[14] = xdot[12]
    r[15] = fxf / g
    r[16] = fy / g
    r[17] = -fzf / g
    return mach, alpha_f


@njit(cache=True)
def hinge_moments(k, qbar_pa, alpha_rad, beta_rad, de_rad, da_rad, dr_rad, tab_rad):
    """Hinge moments ``(he, ha, hr)`` [N m] of elevator, aileron circuit and rudder
    (:func:`sim_plant.hinge.hinge_moments`; flow angle alpha, alpha and -beta)."""
    he = qbar_pa * k[K_HE_S] * k[K_HE_C] * (k[K_HE_CH0] + k[K_HE_CHA] * alpha_rad + k[K_HE_CHD] * de_rad
                                              + k[K_HE_CHT] * tab_rad)
    ha = qbar_pa * k[K_HA_S] * k[K_HA_C] * (k[K_HA_CH0] + k[K_HA_CHA] * alpha_rad + k[K_HA_CHD] * da_rad)
    hr = qbar_pa * k[K_HR_S] * k[K_HR_C] * (k[K_HR_CH0] + k[K_HR_CHA] * -beta_rad + k[K_HR_CHD] * dr_rad)
    return he, ha, hr


@njit(cache=True)
def sensor_sample(truth, noise_bias, sp, sbuf, sstate, meas):
    """Measured readings into ``meas``: ``quantise(true(t - delay) + bias + noise)``, heading wrapped
    to [0, 2 pi) (:class:`sim_plant.sensors.SensorModel`). ``noise_bias`` is noise plus bias (18);
    the delay line ``sbuf`` starts filled with the first sample."""
    n_len = sbuf.shape[0]
    nch = truth.shape[0]
    if sstate[1] == 0:
        for j in range(n_len):
            for i in range(nch):
                sbuf[j, i] = truth[i]
        sstate[1] = 1.0
    kk = int(sstate[0])
    w = kk % n_len
    for i in range(nch):
        sbuf[w, i] = truth[i]
    for i in range(nch):
        # the sample ``delay`` ticks back in the ring (0 <= delay < n_len): index w - delay, wrapped
        r = w - int(sp[S_DELAY, i])
        if r < 0:
            r += n_len
        v = sbuf[r, i] + noise_bias[i]
        if sp[S_HAS_Q, i] != 0.0:
            v = np.rint(v * sp[S_INV_Q, i]) * sp[S_QUANTUM, i]
        meas[i] = v
    meas[_PSI] = meas[_PSI] % _TWO_PI
    sstate[0] = kk + 1.0


@njit(cache=True)
def dryden_step(tx, t, w, gust):
    """Gust velocities ``(ug, vg, wg)`` [m/s] into ``gust`` from the filter state ``tx`` (5: u, v0, v1,
    w0, w1), which then advances with the white noise ``w`` (3) (:mod:`sim_plant.turbulence`)."""
    gust[0] = t[T_CU] * tx[0]
    tx[0] = t[T_AU] * tx[0] + t[T_BU] * w[0]
    for j in range(2):
        base = T_V + 8 * j
        i = 1 + 2 * j
        x0, x1 = tx[i], tx[i + 1]
        gust[1 + j] = t[base + 6] * x0 + t[base + 7] * x1
        tx[i] = t[base] * x0 + t[base + 1] * x1 + t[base + 4] * w[1 + j]
        tx[i + 1] = t[base + 2] * x0 + t[base + 3] * x1 + t[base + 5] * w[1 + j]


@njit(cache=True)
def plant_full_step(x, u, gust, noise_bias, k, sp, sbuf, sstate, dt, out, work):
    """One plant tick: outputs at the start of the step into ``out`` (measured and true readings,
    hinge moments, air data; layout in the module docstring), then ``x`` advances one RK4 step
    (:class:`sim_plant.simulator.PlantSimulator`: the derivative of the outputs is the first stage)."""
    k1 = work[_W_K1:_W_K1 + 14]
    aux = work[_W_AUX:_W_AUX + N_AUX]
    plant_rhs(x, u, gust, k, k1, aux)
    truth = out[O_TRUTH:O_TRUTH + 18]
    mach, alpha_f = true_readings(x, k1, aux, k, truth)
    qbar, beta = aux[3], aux[2]
    he, ha, hr = hinge_moments(k, qbar, alpha_f, beta, u[0], u[1], u[2], u[3])
    out[O_LOAD] = he
    out[O_LOAD + 1] = ha
    out[O_LOAD + 2] = hr
    out[O_AIR] = qbar
    out[O_AIR + 1] = mach
    out[O_AIR + 2] = aux[4]
    out[O_AIR + 3] = aux[0]
    out[O_AIR + 4] = alpha_f
    out[O_AIR + 5] = beta
    sensor_sample(truth, noise_bias, sp, sbuf, sstate, out[O_SENS:O_SENS + 18])
    plant_rk4(x, u, gust, k, dt, work, True)


# ---- one aircraft from Python: one memory vector, one parameter vector, one random block ----------
M_X, M_U, M_GUST, M_OUT = 0, 14, 19, 22
M_WORK = M_OUT + N_OUT
M_SST = M_WORK + N_WORK
M_TX = M_SST + 2
M_ROW = M_TX + 5
M_TURB = M_ROW + 1
M_LEN = M_TURB + 1
M_SBUF = M_LEN + 1
P_K = 0
P_SP = N_K
P_T = P_SP + 4 * 18
N_P = P_T + N_T
#: random block: 18 sensor noise-plus-bias columns, 3 turbulence white-noise columns, per row
B_SENS, B_TURB, B_COLS = 0, 18, 21


def mem_size(delay_len: int) -> int:
    """Length of :func:`plant_sim_tick`'s memory vector for a delay line of ``delay_len`` samples."""
    return M_SBUF + 18 * delay_len


@njit(cache=True)
def plant_sim_tick(mem, P, block, dt):
    """:func:`dryden_step` (when ``mem[M_TURB]``) and :func:`plant_full_step` of one aircraft on the
    packed vectors, with the random numbers of row ``mem[M_ROW]`` of ``block``; returns the next row
    (the caller refills the block when it reaches the block's length)."""
    row = int(mem[M_ROW])
    rnd = block[row]
    gust = mem[M_GUST:M_GUST + 3]
    if mem[M_TURB] != 0.0:
        dryden_step(mem[M_TX:M_TX + 5], P[P_T:P_T + N_T], rnd[B_TURB:B_TURB + 3], gust)
    n_len = int(mem[M_LEN])
    sbuf = mem[M_SBUF:M_SBUF + 18 * n_len].reshape((n_len, 18))
    sp = P[P_SP:P_SP + 72].reshape((4, 18))
    plant_full_step(mem[M_X:M_X + 14], mem[M_U:M_U + 5], gust, rnd[B_SENS:B_SENS + 18], P[P_K:P_K + N_K], sp,
                    sbuf, mem[M_SST:M_SST + 2], dt, mem[M_OUT:M_OUT + N_OUT], mem[M_WORK:M_WORK + N_WORK])
    mem[M_ROW] = row + 1.0
    return row + 1


# ---- batch drivers: the same kernels per run ------------------------------------------------------

@njit(cache=True)
def batch_rhs(X, U, G, K, XD, WORK):
    """:func:`plant_rhs` of every run: ``XD[i]`` from ``X[i], U[i], G[i], K[i]`` (work ``(N, N_AUX)``)."""
    for i in range(X.shape[0]):
        plant_rhs(X[i], U[i], G[i], K[i], XD[i], WORK[i])


@njit(parallel=True, cache=True)
def batch_advance(X, U, G, K, dt, n_steps, WORK):
    """:func:`plant_advance` of every run, ``X`` (N, 14) in place; runs in parallel."""
    for i in prange(X.shape[0]):
        plant_advance(X[i], U[i], G[i], K[i], dt, n_steps, WORK[i])


#: below this many runs a per-tick parallel launch costs more than it saves (and, on a host with more
#: runnable threads than cores, waits for both threads to be scheduled every tick)
PARALLEL_MIN_RUNS = 32


@njit(cache=True)
def batch_full_step_serial(X, U, G, NB, K, SP, SBUF, SSTATE, dt, OUT, WORK):
    """:func:`batch_full_step` in one thread, for small batches stepped tick by tick."""
    for i in range(X.shape[0]):
        plant_full_step(X[i], U[i], G[i], NB[i], K[i], SP, SBUF[i], SSTATE[i], dt, OUT[i], WORK[i])


@njit(parallel=True, cache=True)
def batch_full_step(X, U, G, NB, K, SP, SBUF, SSTATE, dt, OUT, WORK):
    """:func:`plant_full_step` of every run (``SP`` shared, delay lines ``SBUF`` (N, L, 18),
    ``SSTATE`` (N, 2)); runs in parallel."""
    for i in prange(X.shape[0]):
        plant_full_step(X[i], U[i], G[i], NB[i], K[i], SP, SBUF[i], SSTATE[i], dt, OUT[i], WORK[i])
