"""Equations of motion of the Citation: a rigid-body 6-DOF over a flat, non-rotating earth.

State (body axes, 14 numbers, :data:`STATE_NAMES`): ground velocity ``u v w`` [m/s], body rates
``p q r`` [rad/s], attitude quaternion ``q0..q3`` (body relative to north-east-down, Hamilton,
scalar first), position ``north east`` [m] and altitude ``alt`` [m, up], total engine thrust
``thrust`` [N]. Inputs (:data:`INPUT_NAMES`): ``de da dr tab`` [rad] and ``throttle`` [0..1].

Axes. The model's body axes are the stability axes of its reference (trim) condition, as in the
TU Delft course's linear model, in which both the derivative table and the inertia radii are
given: at trim the airspeed vector lies along body x. The fuselage reference line is pitched
``reference.alpha_rad`` above body x; angle of attack outputs and hinge moments use the angle of
the fuselage reference line (``alpha_body + reference.alpha_rad``), the sensors measure in
fuselage axes (:mod:`sim_plant.sensors`).

Aerodynamics (stability-axis derivatives of :mod:`sim_plant.coefficients`, about the reference)::

    CX = CX_r + (CXu - 2 CX_r) u_hat + CXa alpha + CXadot alpha_dot c/V + CXq q c/V + CXde (de - de_r) + CXtab (tab - tab_r)
    CZ = ... same with Z ...,  Cm = ... same with m ...
    CY = CYb beta + CYbdot beta_dot b/V + CYp p b/2V + CYr r b/2V + CYda da + CYdr dr,  Cl, Cn likewise
    X = qbar S CX,  Z = qbar S CZ,  M = qbar S c Cm,  Y = qbar S CY,  L = qbar S b Cl,  N = qbar S b Cn

with ``u_hat = V/V_r - 1``, ``alpha = atan2(w_a, u_a)``, ``beta = asin(v_a/V)`` of the air-relative
velocity. The ``- 2 C_r`` terms take out the dynamic-pressure change that ``qbar`` already
carries, so that ``(V/qbar S) dX/du = CXu`` as the course defines it; with the force balance at
the reference this makes the Jacobian at trim equal to the course's ``C1 xdot + C2 x + C3 u = 0``
model. The alpha-dot and beta-dot terms make the force equations implicit in the accelerations;
they are linear, solved in closed form. Thrust acts along the fuselage reference line through the
centre of gravity, with a first-order spool lag to ``throttle * thrust_max * (rho/rho0)**k``.

Rotational dynamics ``J omega_dot = M - omega x J omega`` with the Stevens & Lewis coefficients
(the same equation the INDI law inverts, DESIGN eq. 11 context); quaternion kinematics
``q_dot = 1/2 q (x) (0, omega)``. Integration: classical fixed-step RK4, the quaternion
renormalised after each step. Inputs and gusts are held over a step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence


from sim_plant import atmosphere as isa_mod
from sim_plant.coefficients import CoefficientSet, load_coefficient_set
from sim_plant.params import AircraftParams

STATE_NAMES: tuple[str, ...] = ("u_m_s", "v_m_s", "w_m_s", "p_rad_s", "q_rad_s", "r_rad_s",
                                "q0", "q1", "q2", "q3", "north_m", "east_m", "alt_m", "thrust_n")
INPUT_NAMES: tuple[str, ...] = ("de_rad", "da_rad", "dr_rad", "tab_rad", "throttle")
#: auxiliary quantities returned by ``rhs(..., full=True)``
AUX_NAMES: tuple[str, ...] = ("tas_m_s", "alpha_body_rad", "beta_rad", "qbar_pa", "rho_kg_m3",
                              "alpha_dot_rad_s", "fx_m_s2", "fy_m_s2", "fz_m_s2")
N_STATE = len(STATE_NAMES)
IX = {name: i for i, name in enumerate(STATE_NAMES)}

__all__ = ["STATE_NAMES", "INPUT_NAMES", "AUX_NAMES", "N_STATE", "IX", "AeroReference", "PlantModel", "ControlInputs", "rk4",
           "quat_from_euler", "euler_from_quat"]


@dataclass(frozen=True)
class AeroReference:
    """The reference (trim) condition the aerodynamic derivatives are expanded about.

    ``alpha_rad`` is the angle of attack of the fuselage reference line at the reference, i.e. the
    fixed angle between the fuselage reference line and the model's body x axis. ``cx, cz, cm`` are
    the aerodynamic (thrust excluded) coefficients in the reference stability axes at trim.
    """

    tas_m_s: float
    alpha_rad: float
    de_rad: float
    tab_rad: float
    cx: float
    cz: float
    cm: float = 0.0


def quat_from_euler(phi_rad: float, theta_rad: float, psi_rad: float) -> tuple[float, float, float, float]:
    """Quaternion (scalar first) of 3-2-1 Euler angles."""
    cp, sp = math.cos(0.5 * phi_rad), math.sin(0.5 * phi_rad)
    ct, st = math.cos(0.5 * theta_rad), math.sin(0.5 * theta_rad)
    cs, ss = math.cos(0.5 * psi_rad), math.sin(0.5 * psi_rad)
    return (cp * ct * cs + sp * st * ss, sp * ct * cs - cp * st * ss,
            cp * st * cs + sp * ct * ss, cp * ct * ss - sp * st * cs)


def euler_from_quat(q0: float, q1: float, q2: float, q3: float) -> tuple[float, float, float]:
    """3-2-1 Euler angles ``(phi, theta, psi)`` [rad] of a unit quaternion; psi in [0, 2 pi)."""
    c13 = 2.0 * (q1 * q3 - q0 * q2)
    c13 = 1.0 if c13 > 1.0 else (-1.0 if c13 < -1.0 else c13)
    phi = math.atan2(2.0 * (q2 * q3 + q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3)
    psi = math.atan2(2.0 * (q1 * q2 + q0 * q3), q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3)
    return phi, -math.asin(c13), psi % (2.0 * math.pi)


class PlantModel:
    """The equations of motion with every coefficient precomputed for one aircraft and reference.

    ``rhs(x, u, gust, full=False)`` is the state derivative (a pure function of its arguments);
    ``step(x, u, gust, dt)`` one RK4 step. ``x`` is a sequence of 14 floats (:data:`STATE_NAMES`),
    ``u`` of 5 (:data:`INPUT_NAMES`), ``gust`` the body-axis gust velocity ``(ug, vg, wg)`` [m/s]
    added to the wind (held over the step). Both return tuples of floats.

    Parameters
    ----------
    aircraft : AircraftParams
    reference : AeroReference
    wind_ned_m_s : sequence of 3 floats
        constant velocity of the air mass over the earth.
    coefficients : CoefficientSet, optional
        defaults to ``aircraft.coefficient_set`` loaded from its file.
    """

    def __init__(self, aircraft: AircraftParams, reference: AeroReference,
                 wind_ned_m_s: Sequence[float] = (0.0, 0.0, 0.0),
                 coefficients: CoefficientSet | None = None) -> None:
        self.aircraft = aircraft
        self.reference = reference
        self.coefficients = coefficients or load_coefficient_set(aircraft.coefficient_set)
        self.wind_ned_m_s = tuple(float(w) for w in wind_ned_m_s)
        self.constants = self._constants()
        self.rhs: Callable = _make_rhs(self.constants)

    def _constants(self) -> dict:
        ac, ref, cs = self.aircraft, self.reference, self.coefficients
        s, a = cs.symmetric, cs.asymmetric
        ixx, iyy, izz, ixz = ac.inertia_kg_m2
        gam = ixx * izz - ixz * ixz
        wn, we, wd = self.wind_ned_m_s
        return dict(
            m=ac.mass_kg, g=ac.g_m_s2, S=ac.wing_area_m2, c=ac.chord_m, b=ac.span_m,
            inv_vr=1.0 / ref.tas_m_s, de_r=ref.de_rad, tab_r=ref.tab_rad,
            cos_ar=math.cos(ref.alpha_rad), sin_ar=math.sin(ref.alpha_rad),
            CX_r=ref.cx, CZ_r=ref.cz, Cm_r=ref.cm,
            CXu=s.CXu - 2.0 * ref.cx, CXa=s.CXa, CXad=s.CXadot, CXq=s.CXq, CXde=s.CXde, CXtab=0.0,
            CZu=s.CZu - 2.0 * ref.cz, CZa=s.CZa, CZad=s.CZadot, CZq=s.CZq, CZde=s.CZde, CZtab=s.CZtab,
            Cmu=s.Cmu - 2.0 * ref.cm, Cma=s.Cma, Cmad=s.Cmadot, Cmq=s.Cmq, Cmde=s.Cmde, Cmtab=s.Cmtab,
            CYb=a.CYb, CYbd=a.CYbdot, CYp=a.CYp, CYr=a.CYr, CYda=a.CYda, CYdr=a.CYdr,
            Clb=a.Clb, Clp=a.Clp, Clr=a.Clr, Clda=a.Clda, Cldr=a.Cldr,
            Cnb=a.Cnb, Cnbd=a.Cnbdot, Cnp=a.Cnp, Cnr=a.Cnr, Cnda=a.Cnda, Cndr=a.Cndr,
            c1=((iyy - izz) * izz - ixz * ixz) / gam, c2=((ixx - iyy + izz) * ixz) / gam,
            c3=izz / gam, c4=ixz / gam, c5=(izz - ixx) / iyy, c6=ixz / iyy, c7=1.0 / iyy,
            c8=(ixx * (ixx - iyy) + ixz * ixz) / gam, c9=ixx / gam,
            thrust_max=ac.thrust_max_n, lapse=ac.thrust_lapse_exponent * isa_mod.EXP_RHO,
            lapse_strat=ac.thrust_lapse_exponent, inv_tau=1.0 / ac.spool_tau_s,
            wn=wn, we=we, wd=wd,
        )

    def step(self, x: Sequence[float], u: Sequence[float], gust: Sequence[float], dt: float) -> tuple:
        """One classical RK4 step of length ``dt`` [s]; the quaternion is renormalised."""
        return rk4(self.rhs, x, u, gust, dt)


def _axpy(x: Sequence[float], k: Sequence[float], h: float) -> tuple:
    """``x + h k`` for the 14 states, unrolled: twice as fast as a comprehension in the hot loop."""
    x0, x1, x2, x3, x4, x5, x6, x7, x8, x9, x10, x11, x12, x13 = x
    k0, k1, k2, k3, k4, k5, k6, k7, k8, k9, k10, k11, k12, k13 = k
    return (x0 + h * k0, x1 + h * k1, x2 + h * k2, x3 + h * k3, x4 + h * k4, x5 + h * k5, x6 + h * k6,
            x7 + h * k7, x8 + h * k8, x9 + h * k9, x10 + h * k10, x11 + h * k11, x12 + h * k12, x13 + h * k13)


def rk4(rhs: Callable, x: Sequence[float], u: Sequence[float], gust: Sequence[float], dt: float,
        k1: Sequence[float] | None = None) -> tuple:
    """Classical fourth-order Runge-Kutta step of the 14-state model, quaternion renormalised.

    ``k1``, the derivative at ``x``, may be passed when the caller has it already.
    """
    h2 = 0.5 * dt
    if k1 is None:
        k1 = rhs(x, u, gust)
    k2 = rhs(_axpy(x, k1, h2), u, gust)
    k3 = rhs(_axpy(x, k2, h2), u, gust)
    k4 = rhs(_axpy(x, k3, dt), u, gust)
    h6 = dt / 6.0
    s = [b1 + 2.0 * (b2 + b3) + b4 for b1, b2, b3, b4 in zip(k1, k2, k3, k4)]
    y0, y1, y2, y3, y4, y5, q0, q1, q2, q3, y10, y11, y12, y13 = _axpy(x, s, h6)
    n = 1.0 / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    return (y0, y1, y2, y3, y4, y5, q0 * n, q1 * n, q2 * n, q3 * n, y10, y11, y12, y13)


def _make_rhs(k: dict) -> Callable:
    """The state derivative as a closure over plain floats: the hot path of the single aircraft."""
    m, g, S, c, b = k["m"], k["g"], k["S"], k["c"], k["b"]
    inv_m = 1.0 / m
    half_b = 0.5 * b
    inv_vr, de_r, tab_r = k["inv_vr"], k["de_r"], k["tab_r"]
    cos_ar, sin_ar = k["cos_ar"], k["sin_ar"]
    CX_r, CZ_r, Cm_r = k["CX_r"], k["CZ_r"], k["Cm_r"]
    CXu, CXa, CXad, CXq, CXde = k["CXu"], k["CXa"], k["CXad"], k["CXq"], k["CXde"]
    CZu, CZa, CZad, CZq, CZde, CZtab = k["CZu"], k["CZa"], k["CZad"], k["CZq"], k["CZde"], k["CZtab"]
    Cmu, Cma, Cmad, Cmq, Cmde, Cmtab = k["Cmu"], k["Cma"], k["Cmad"], k["Cmq"], k["Cmde"], k["Cmtab"]
    CYb, CYbd, CYp, CYr, CYda, CYdr = k["CYb"], k["CYbd"], k["CYp"], k["CYr"], k["CYda"], k["CYdr"]
    Clb, Clp, Clr, Clda, Cldr = k["Clb"], k["Clp"], k["Clr"], k["Clda"], k["Cldr"]
    Cnb, Cnbd, Cnp, Cnr, Cnda, Cndr = k["Cnb"], k["Cnbd"], k["Cnp"], k["Cnr"], k["Cnda"], k["Cndr"]
    c1, c2, c3, c4, c5, c6, c7, c8, c9 = (k[f"c{i}"] for i in range(1, 10))
    t_max, lapse, lapse_strat, inv_tau = k["thrust_max"], k["lapse"], k["lapse_strat"], k["inv_tau"]
    wn, we, wd = k["wn"], k["we"], k["wd"]
    has_wind = (wn, we, wd) != (0.0, 0.0, 0.0)
    has_bdot = (CYbd, Cnbd) != (0.0, 0.0)
    qS_CXad_c = S * CXad * c * inv_m      # times qbar/V: X per unit alpha_dot, per unit mass
    qS_CZad_c = S * CZad * c * inv_m
    qS_CYbd_b = S * CYbd * b * inv_m
    T0, L0, EXP_RHO, RHO0 = isa_mod.T0_K, isa_mod.LAPSE_K_M, isa_mod.EXP_RHO, isa_mod.RHO0_KG_M3
    H11, RHO11, K11 = isa_mod.H_TROPOPAUSE_M, isa_mod.RHO11_KG_M3, isa_mod.K_STRAT_1_M
    sqrt, atan2, asin, exp = math.sqrt, math.atan2, math.asin, math.exp

    def rhs(x, u, gust, full=False):
        uu, vv, ww, p, q, r, q0, q1, q2, q3, _n, _e, h, thr = x
        de, da, dr, tab, throttle = u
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
        if has_wind:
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
        V = sqrt(v2)
        inv_v = 1.0 / V
        alpha = atan2(wa, ua)
        beta = asin(va * inv_v)
        # ISA density
        if h <= H11:
            th = 1.0 - L0 * h / T0
            rho = RHO0 * th ** EXP_RHO
            sig_k = th ** lapse
        else:
            rho = RHO11 * exp(-K11 * (h - H11))
            sig_k = (rho / RHO0) ** lapse_strat
        qbar = 0.5 * rho * v2
        qS = qbar * S
        # non-dimensional motion variables
        uhat = V * inv_vr - 1.0
        qhat = q * c * inv_v
        phat = p * half_b * inv_v
        rhat = r * half_b * inv_v
        dde = de - de_r
        dtab = tab - tab_r
        CX0 = CX_r + CXu * uhat + CXa * alpha + CXq * qhat + CXde * dde
        CZ0 = CZ_r + CZu * uhat + CZa * alpha + CZq * qhat + CZde * dde + CZtab * dtab
        Cm0 = Cm_r + Cmu * uhat + Cma * alpha + Cmq * qhat + Cmde * dde + Cmtab * dtab
        CY0 = CYb * beta + CYp * phat + CYr * rhat + CYda * da + CYdr * dr
        Cl = Clb * beta + Clp * phat + Clr * rhat + Clda * da + Cldr * dr
        Cn0 = Cnb * beta + Cnp * phat + Cnr * rhat + Cnda * da + Cndr * dr
        # translational accelerations without the alpha-dot / beta-dot forces
        fx0 = (qS * CX0 + thr * cos_ar) * inv_m
        fy0 = qS * CY0 * inv_m
        fz0 = (qS * CZ0 - thr * sin_ar) * inv_m
        ax0 = r * vv - q * ww + fx0 + g * c13
        ay0 = p * ww - r * uu + fy0 + g * c23
        az0 = q * uu - p * vv + fz0 + g * c33
        # air-relative accelerations: the steady wind turns with the body (d/dt C_bn w = -omega x w_b)
        axa = ax0 + q * wbz - r * wby
        aya = ay0 + r * wbx - p * wbz
        aza = az0 + p * wby - q * wbx
        # alpha_dot = (ua wa_dot - wa ua_dot)/(ua^2 + wa^2) with ua_dot, wa_dot linear in alpha_dot
        kx = qbar * qS_CXad_c * inv_v
        kz = qbar * qS_CZad_c * inv_v
        adot = (ua * aza - wa * axa) / (duw - ua * kz + wa * kx)
        udot = ax0 + kx * adot
        wdot = az0 + kz * adot
        adot_hat = adot * c * inv_v
        Cm = Cm0 + Cmad * adot_hat
        if has_bdot:
            ky = qbar * qS_CYbd_b * inv_v
            sq = sqrt(duw)
            bdot = (aya * duw - va * (ua * (axa + kx * adot) + wa * (aza + kz * adot))) / (v2 * sq - ky * duw)
            vdot = ay0 + ky * bdot
            Cn = Cn0 + Cnbd * bdot * b * inv_v
            fy = fy0 + ky * bdot
        else:
            vdot = ay0
            Cn = Cn0
            fy = fy0
        qSb = qS * b
        L = qSb * Cl
        M = qS * c * Cm
        N = qSb * Cn
        pdot = (c1 * r + c2 * p) * q + c3 * L + c4 * N
        qdot = c5 * p * r - c6 * (p * p - r * r) + c7 * M
        rdot = (c8 * p - c2 * r) * q + c4 * L + c9 * N
        tcmd = t_max * (0.0 if throttle < 0.0 else (1.0 if throttle > 1.0 else throttle)) * sig_k
        xdot = (udot, vdot, wdot, pdot, qdot, rdot,
                -0.5 * (q1 * p + q2 * q + q3 * r),
                0.5 * (q0 * p - q3 * q + q2 * r),
                0.5 * (q3 * p + q0 * q - q1 * r),
                0.5 * (-q2 * p + q1 * q + q0 * r),
                c11 * uu + c21 * vv + c31 * ww,
                c12 * uu + c22 * vv + c32 * ww,
                -(c13 * uu + c23 * vv + c33 * ww),
                (tcmd - thr) * inv_tau)
        if not full:
            return xdot
        return xdot, (V, alpha, beta, qbar, rho, adot, fx0 + kx * adot, fy, fz0 + kz * adot)

    return rhs


@dataclass(frozen=True)
class ControlInputs:
    """Plant inputs: surface deflections [rad] (signs as the derivative table: elevator trailing edge
    down, right aileron down, rudder trailing edge left positive), elevator trim tab [rad, trailing
    edge down positive] and throttle [0..1, both engines]."""

    de_rad: float = 0.0
    da_rad: float = 0.0
    dr_rad: float = 0.0
    tab_rad: float = 0.0
    throttle: float = 0.0

    def as_tuple(self) -> tuple[float, float, float, float, float]:
        return (self.de_rad, self.da_rad, self.dr_rad, self.tab_rad, self.throttle)
