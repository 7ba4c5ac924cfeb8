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
from typing import Sequence

import numpy as np

from sim_plant import atmosphere as isa_mod
from sim_plant import kernels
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

__all__ = ["STATE_NAMES", "INPUT_NAMES", "AUX_NAMES", "N_STATE", "IX", "AeroReference", "PlantModel", "ControlInputs",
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
    ``step(x, u, gust, dt)`` one RK4 step. Both evaluate the compiled kernels of
    :mod:`sim_plant.kernels` on the packed parameters ``k``. ``x`` is a sequence of 14 floats (:data:`STATE_NAMES`),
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
        #: the packed parameter vector of :mod:`sim_plant.kernels` (no hinge moments, accelerometer at the cg)
        self.k = kernels.pack_plant(self.constants, reference.alpha_rad)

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

    def rhs(self, x: Sequence[float], u: Sequence[float], gust: Sequence[float], full: bool = False):
        """State derivative (14 floats); with ``full`` also the :data:`AUX_NAMES` values (9 floats).

        Evaluates :func:`sim_plant.kernels.plant_rhs`; the array API beside it is that kernel on
        ``self.k``."""
        xdot = np.empty(N_STATE)
        aux = np.empty(len(AUX_NAMES))
        kernels.plant_rhs(np.asarray(x, dtype=float), np.asarray(u, dtype=float), np.asarray(gust, dtype=float),
                          self.k, xdot, aux)
        if not full:
            return tuple(xdot.tolist())
        return tuple(xdot.tolist()), tuple(aux.tolist())

    def step(self, x: Sequence[float], u: Sequence[float], gust: Sequence[float], dt: float) -> tuple:
        """One classical RK4 step of length ``dt`` [s] (:func:`sim_plant.kernels.plant_rk4`); the
        quaternion is renormalised."""
        y = np.array(x, dtype=float)
        kernels.plant_rk4(y, np.asarray(u, dtype=float), np.asarray(gust, dtype=float), self.k, float(dt),
                          np.empty(kernels.N_WORK), False)
        return tuple(y.tolist())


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
