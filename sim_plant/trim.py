"""Trim: steady straight flight (level, climbing or descending) at an altitude and airspeed.

Solves the angle of attack, elevator, thrust (throttle) and the elevator trim tab that makes the
elevator hinge moment zero: the paper trims for the lowest hinge moment, which maximises the
servo's torque-limited authority (DESIGN 2.1). With ``tab_rad`` given the tab is held and only the
elevator is trimmed: the *mistrim* case, where a steady hinge moment remains and the servo's
headroom becomes asymmetric (DESIGN 2.2); :func:`mistrim` trims the tab at one IAS and flies at
another.

Where the aircraft trims comes from the coefficient set's ``global`` section (lift curve, polar,
``Cm0``), solved with the force balance along and normal to the flight path::

    T cos(alpha) = D + W sin(gamma),   L + T sin(alpha) = W cos(gamma),   Cm = 0,   Ch_e = 0

(thrust along the fuselage reference line through the centre of gravity). The result fixes the
:class:`~sim_plant.eom.AeroReference` about which the dynamic model is expanded, so the returned
state is an exact equilibrium of :class:`~sim_plant.eom.PlantModel`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from sim_plant import atmosphere
from sim_plant.coefficients import load_coefficient_set
from sim_plant.eom import AeroReference, ControlInputs, quat_from_euler
from sim_plant.hinge import elevator_hinge_moment
from sim_plant.params import PlantParams
from vsis_hil.errors import TrimError

__all__ = ["TrimResult", "trim", "mistrim"]

_DEG = 180.0 / math.pi


@dataclass(frozen=True)
class TrimResult:
    """A trimmed flight condition.

    Angles of the aircraft (``alpha_rad``, ``theta_rad``) are those of the fuselage reference line;
    ``state`` is in the model's body axes (the stability axes of this condition), see
    :mod:`sim_plant.eom`. ``he_nm`` is the elevator hinge moment (zero unless the tab was held).
    """

    alt_m: float
    tas_m_s: float
    ias_m_s: float
    mach: float
    rho_kg_m3: float
    qbar_pa: float
    roc_m_s: float
    gamma_rad: float
    heading_rad: float
    alpha_rad: float
    theta_rad: float
    de_rad: float
    tab_rad: float
    throttle: float
    thrust_n: float
    he_nm: float
    cl: float
    cd: float
    tab_held: bool
    state: tuple[float, ...] = field(repr=False)
    inputs: ControlInputs = field(repr=False)
    reference: AeroReference = field(repr=False)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON-ready)."""
        d = asdict(self)
        d["state"] = list(self.state)
        return d


def _speed(alt_m: float, tas_m_s: float | None, ias_m_s: float | None) -> float:
    if (tas_m_s is None) == (ias_m_s is None):
        raise TrimError("give exactly one of the true airspeed (tas_m_s) and the indicated airspeed (ias_m_s)")
    v = tas_m_s if tas_m_s is not None else atmosphere.tas_from_cas(float(ias_m_s), alt_m)
    if not (v > 0.0 and math.isfinite(v)):
        raise TrimError(f"no trim at {alt_m:.0f} m: airspeed must be positive, got {v!r} m/s")
    return float(v)


def trim(params: PlantParams, alt_m: float, tas_m_s: float | None = None, ias_m_s: float | None = None,
         roc_m_s: float = 0.0, tab_rad: float | None = None, heading_rad: float = 0.0) -> TrimResult:
    """Trim in steady straight flight.

    Parameters
    ----------
    params : PlantParams
    alt_m : float
        altitude [m], -500 .. 20000 (ISA).
    tas_m_s, ias_m_s : float
        true or indicated airspeed [m/s]: exactly one.
    roc_m_s : float
        rate of climb [m/s] (negative: descent).
    tab_rad : float, optional
        hold the trim tab at this angle and trim the elevator only (mistrim); by default the tab is
        trimmed for zero elevator hinge moment.
    heading_rad : float
        heading of the returned state.

    Raises
    ------
    vsis_hil.errors.TrimError
        no trim exists; the message names the condition and the reason (too slow for the maximum
        lift coefficient, out of thrust, descent too steep for idle, elevator or tab out of travel).
    """
    ac = params.aircraft
    alt_m = float(alt_m)
    if not -500.0 <= alt_m <= atmosphere.H_MAX_M:
        raise TrimError(f"no trim at {alt_m:.0f} m: altitude outside the ISA model's -500 .. 20000 m")
    v = _speed(alt_m, tas_m_s, ias_m_s)
    cond = f"{alt_m:.0f} m, TAS {v:.1f} m/s, ROC {roc_m_s:+.1f} m/s"
    if abs(roc_m_s) >= v:
        raise TrimError(f"no trim at {cond}: rate of climb exceeds the airspeed")
    cs = load_coefficient_set(ac.coefficient_set)
    gl, sym = cs.global_, cs.symmetric
    hinge = params.hinge.elevator
    t_k, p_pa, rho, a_m_s = atmosphere.isa(alt_m)
    qbar = 0.5 * rho * v * v
    qS = qbar * ac.wing_area_m2
    w = ac.weight_n
    gamma = math.asin(roc_m_s / v)
    aspect = ac.span_m ** 2 / ac.wing_area_m2
    k_ind = 1.0 / (math.pi * aspect * gl.oswald_e)
    cl_tab = -sym.CZtab

    # elevator and tab as affine functions of alpha: de = d0 + d1 alpha, tab = t0 + t1 alpha
    if tab_rad is None:
        det = sym.Cmde * hinge.ch_tab - sym.Cmtab * hinge.ch_delta
        if det == 0.0:
            raise TrimError("the trim tab cannot trim the elevator hinge moment (ch_tab = 0 or tab and "
                            "elevator act alike)")
        # Cm0 + Cma a + Cmde de + Cmtab tab = 0 and ch0 + ch_a a + ch_d de + ch_t tab = 0
        d0 = (-gl.Cm0 * hinge.ch_tab + sym.Cmtab * hinge.ch0) / det
        d1 = (-sym.Cma * hinge.ch_tab + sym.Cmtab * hinge.ch_alpha) / det
        t0 = (-sym.Cmde * hinge.ch0 + gl.Cm0 * hinge.ch_delta) / det
        t1 = (-sym.Cmde * hinge.ch_alpha + sym.Cma * hinge.ch_delta) / det
    else:
        d0 = (-gl.Cm0 - sym.Cmtab * tab_rad) / sym.Cmde
        d1 = -sym.Cma / sym.Cmde
        t0, t1 = float(tab_rad), 0.0
    cl_a0 = gl.CL0 + gl.CLde * d0 + cl_tab * t0
    cl_a1 = gl.CLa + gl.CLde * d1 + cl_tab * t1

    thrust = 0.0
    alpha = 0.0
    cl = w * math.cos(gamma) / qS
    for _ in range(100):
        cl = (w * math.cos(gamma) - thrust * math.sin(alpha)) / qS
        if cl > gl.CL_max:
            ias = atmosphere.cas_from_tas(v, alt_m)
            raise TrimError(f"no trim at {cond} (IAS {ias:.1f} m/s): too slow, needs CL {cl:.2f} above "
                            f"CL_max {gl.CL_max:.2f} of {cs.name}")
        alpha_new = (cl - cl_a0) / cl_a1
        cd = gl.CD0 + k_ind * cl * cl
        thrust = (qS * cd + w * math.sin(gamma)) / math.cos(alpha_new)
        if abs(alpha_new - alpha) < 1e-15:
            alpha = alpha_new
            break
        alpha = alpha_new
    cl = (w * math.cos(gamma) - thrust * math.sin(alpha)) / qS
    cd = gl.CD0 + k_ind * cl * cl
    de = d0 + d1 * alpha
    tab = t0 + t1 * alpha

    thrust_avail = ac.thrust_max_n * (rho / atmosphere.RHO0_KG_M3) ** ac.thrust_lapse_exponent
    throttle = thrust / thrust_avail
    if throttle > 1.0:
        raise TrimError(f"no trim at {cond}: out of thrust, needs {thrust / 1e3:.1f} kN, "
                        f"{thrust_avail / 1e3:.1f} kN available")
    if throttle < 0.0:
        raise TrimError(f"no trim at {cond}: descent too steep, needs {thrust / 1e3:.1f} kN "
                        f"(negative) thrust")
    if not ac.de_min_rad <= de <= ac.de_max_rad:
        raise TrimError(f"no trim at {cond}: needs elevator {de * _DEG:.1f} deg, outside "
                        f"{ac.de_min_rad * _DEG:.1f} .. {ac.de_max_rad * _DEG:.1f} deg")
    if not ac.tab_min_rad <= tab <= ac.tab_max_rad:
        raise TrimError(f"no trim at {cond}: needs trim tab {tab * _DEG:.1f} deg, outside "
                        f"{ac.tab_min_rad * _DEG:.1f} .. {ac.tab_max_rad * _DEG:.1f} deg")
    he = elevator_hinge_moment(hinge, qbar, alpha, de, tab)

    q = quat_from_euler(0.0, gamma, heading_rad)
    wn, we, wd = params.turbulence.wind_ned_m_s
    q0, q1, q2, q3 = q
    # ground velocity in body axes: air velocity (V, 0, 0) plus the wind turned into body axes
    ub = v + (q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3) * wn + 2 * (q1 * q2 + q0 * q3) * we + 2 * (q1 * q3 - q0 * q2) * wd
    vb = 2 * (q1 * q2 - q0 * q3) * wn + (q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3) * we + 2 * (q2 * q3 + q0 * q1) * wd
    wb = 2 * (q1 * q3 + q0 * q2) * wn + 2 * (q2 * q3 - q0 * q1) * we + (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3) * wd
    state = (ub, vb, wb, 0.0, 0.0, 0.0, q0, q1, q2, q3, 0.0, 0.0, alt_m, thrust)
    inputs = ControlInputs(de_rad=de, da_rad=0.0, dr_rad=0.0, tab_rad=tab, throttle=throttle)
    reference = AeroReference(tas_m_s=v, alpha_rad=alpha, de_rad=de, tab_rad=tab, cx=-cd, cz=-cl, cm=0.0)
    return TrimResult(
        alt_m=alt_m, tas_m_s=v, ias_m_s=atmosphere.cas_from_tas(v, alt_m), mach=v / a_m_s,
        rho_kg_m3=rho, qbar_pa=qbar, roc_m_s=float(roc_m_s), gamma_rad=gamma,
        heading_rad=float(heading_rad), alpha_rad=alpha, theta_rad=gamma + alpha, de_rad=de,
        tab_rad=tab, throttle=throttle, thrust_n=thrust, he_nm=he, cl=cl, cd=cd,
        tab_held=tab_rad is not None, state=state, inputs=inputs, reference=reference)


def mistrim(params: PlantParams, alt_m: float, tab_ias_m_s: float, ias_m_s: float,
            roc_m_s: float = 0.0, heading_rad: float = 0.0) -> TrimResult:
    """Trim the tab for zero hinge moment at ``tab_ias_m_s``, then fly at ``ias_m_s`` with the tab
    held: the returned trim carries the steady elevator hinge moment of the speed difference."""
    tab = trim(params, alt_m, ias_m_s=tab_ias_m_s, roc_m_s=roc_m_s).tab_rad
    return trim(params, alt_m, ias_m_s=ias_m_s, roc_m_s=roc_m_s, tab_rad=tab, heading_rad=heading_rad)
