"""Servo authority at a flight condition: hold current, band, reachable deflection increments.

The paper's central limit (Scholten et al. 2020, section VI; DESIGN 2.2): in flight at FL130 and
175 or 190 kt *indicated* (90.0 / 97.7 m/s IAS) the elevator reached about 1.0 deg (1.76e-2 rad) of
increment and the aileron about 5.6 deg (9.81e-2 rad) before the servo current reached the edge of
its torque-limited band.

Static derivation (surface at rest, so the non-linear model's (M1, M2) give ``G i = -(H + T_sp)``
with ``G = kt_nm_a * gear_ratio``): the hold current at the trim deflection is

    i_hold = -H(delta_trim) / G

and the surface can move from trim until the hold current reaches a band edge. With the hinge
moment linear in the deflection, ``dH/d(delta) = qbar S c Ch_delta < 0`` (restoring),

    d_delta_up   = G (i_max - i_hold) / -(dH/d(delta))
    d_delta_down = G (i_max + i_hold) / -(dH/d(delta))

each capped by the distance to the mechanical stop. The cable stretch does not enter (it changes
the servo travel needed, not the torque), and the angle of attack is held at its trim value: the
surface moves much faster than the short period. For the aileron the increment is purely the
hinge moment growing with deflection (``Ch_delta``; the angle-of-attack loads of the two sides
cancel in the circuit); for the elevator it is the same at trim, where the tab makes ``H = 0``.

**Calibration**: the band edges ``i_max_a`` of :mod:`servo_emulator.params` are chosen so that
at the calibration point (:data:`CALIBRATION`: the paper's simulator condition, 4000 m and
110 m/s *true* airspeed, section IV.B, which is 90.4 m/s IAS: the flight tests' 175 kt IAS at
FL130 within 1 % of dynamic pressure) the increments are the flight-test values, i.e.
``i_max = target * -(dH/d(delta)) / G`` (:func:`calibrate_i_max`, ``vsis-hil servo calibrate``).
Because ``dH/d(delta)`` grows with dynamic pressure the increments fall with speed as ``1/qbar``:
at the flight tests' other speed, 190 kt IAS (97.7 m/s), they are 14 % smaller, inside the 15 % the
flight-test figures are quoted to.

**Mistrim**: with the tab trimmed at one IAS and the aircraft flown ``mistrim_ias_m_s`` faster,
the elevator trims at another deflection and angle of attack, the hinge moment is no longer zero,
the hold current moves off zero and the headroom becomes asymmetric.

It needs the plant (trim, hinge moments: :mod:`sim_plant`) and the servo parameters
(:mod:`servo_emulator.params`), so it lives above both packages, which know nothing of each other.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Mapping

from servo_emulator.params import ServoAxisParams, ServoParams

__all__ = ["CALIBRATION", "AxisAuthority", "AuthorityResult", "Calibration", "authority", "calibrate",
           "calibrate_i_max", "hinge_gradient_nm_rad"]

#: the calibration point and the flight-test increments (paper section VI). The point is the
#: simulator condition (section IV.B: 4000 m, 110 m/s TAS = 90.4 m/s IAS), where the flight tests'
#: FL130 at 175 kt IAS (90.0 m/s) puts the same dynamic pressure on the surfaces within 1 %; the
#: rudder's 3 deg is an assumption (the paper flew no rudder servo).
CALIBRATION: Mapping[str, Any] = {
    "alt_m": 4000.0,
    "tas_m_s": 110.0,
    "increment_rad": {"elevator": math.radians(1.0), "aileron": math.radians(5.6),
                      "rudder": math.radians(3.0)},
}

_AXIS_INDEX = {"elevator": 0, "aileron": 1, "rudder": 2}
_STEP_RAD = 1e-4


@dataclass(frozen=True)
class AxisAuthority:
    """Static authority of one servo axis at one flight condition."""

    axis: str
    deflection_rad: float
    """trim deflection of the surface"""
    hinge_moment_nm: float
    """hinge moment at the trim deflection (positive towards positive deflection)"""
    hinge_gradient_nm_rad: float
    """dH/d(delta) at the condition"""
    torque_per_amp_nm_a: float
    hold_current_a: float
    """current that holds the surface at trim"""
    i_max_a: float
    """band edge at this altitude (reduced above FL135)"""
    reduction_active: bool
    headroom_up_a: float
    headroom_down_a: float
    increment_up_rad: float
    """deflection increment reachable towards positive deflection before the band edge or stop"""
    increment_down_rad: float
    overpower_force_up_n: float
    """safety-pilot force that back-drives the servo towards positive deflection"""
    overpower_force_down_n: float

    @property
    def increment_up_deg(self) -> float:
        return math.degrees(self.increment_up_rad)

    @property
    def increment_down_deg(self) -> float:
        return math.degrees(self.increment_down_rad)

    @property
    def asymmetry(self) -> float:
        """Larger over smaller increment (1 = symmetric band)."""
        lo, hi = sorted((self.increment_up_rad, self.increment_down_rad))
        return math.inf if lo == 0.0 else hi / lo

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d.update(increment_up_deg=self.increment_up_deg, increment_down_deg=self.increment_down_deg,
                 asymmetry=self.asymmetry)
        return d


@dataclass(frozen=True)
class AuthorityResult:
    """Authority of every fitted axis at a condition (``vsis-hil servo authority``)."""

    alt_m: float
    ias_m_s: float
    """flown indicated airspeed"""
    tab_trim_ias_m_s: float
    """indicated airspeed at which the elevator tab was trimmed for zero hinge moment"""
    mistrim_ias_m_s: float
    """flown minus tab-trim indicated airspeed"""
    tas_m_s: float
    qbar_pa: float
    alpha_rad: float
    tab_rad: float
    axes: dict[str, AxisAuthority]

    def to_dict(self) -> dict[str, Any]:
        d = {k: v for k, v in asdict(self).items() if k != "axes"}
        d["axes"] = {name: a.to_dict() for name, a in self.axes.items()}
        return d


def _plant(plant):
    if plant is None:
        from sim_plant.params import PlantParams
        plant = PlantParams()
    return plant


def _condition(plant, alt_m: float, ias_m_s: float | None, mistrim_ias_m_s: float,
               tas_m_s: float | None = None):
    from sim_plant.trim import trim
    if (ias_m_s is None) == (tas_m_s is None):
        raise ValueError(f"expected exactly one of ias_m_s and tas_m_s, got {ias_m_s!r} and {tas_m_s!r}")
    tr = trim(plant, alt_m, ias_m_s=ias_m_s, tas_m_s=tas_m_s)
    if mistrim_ias_m_s == 0.0:
        return tr
    return trim(plant, alt_m, ias_m_s=tr.ias_m_s + mistrim_ias_m_s, tab_rad=tr.tab_rad)


def _moments(plant, tr, de: float, da: float, dr: float) -> tuple[float, float, float]:
    from sim_plant.hinge import hinge_moments
    return hinge_moments(plant.hinge, tr.qbar_pa, tr.alpha_rad, 0.0, de, da, dr, tr.tab_rad)


def hinge_gradient_nm_rad(plant, tr, axis: str) -> float:
    """dH/d(delta) of ``axis`` at trim ``tr`` (central difference of the plant's hinge model)."""
    i = _AXIS_INDEX[axis]
    base = [tr.de_rad, 0.0, 0.0]
    up, dn = list(base), list(base)
    up[i] += _STEP_RAD
    dn[i] -= _STEP_RAD
    return (_moments(plant, tr, *up)[i] - _moments(plant, tr, *dn)[i]) / (2 * _STEP_RAD)


def _axis(name: str, p: ServoAxisParams, plant, tr, alt_m: float) -> AxisAuthority:
    i = _AXIS_INDEX[name]
    defl = (tr.de_rad, 0.0, 0.0)[i]
    h = _moments(plant, tr, tr.de_rad, 0.0, 0.0)[i]
    grad = hinge_gradient_nm_rad(plant, tr, name)
    g = p.torque_per_amp_nm_a
    red = alt_m >= p.reduction_alt_m
    i_max = p.i_max_a * (p.reduction_factor if red else 1.0)
    hold = -h / g
    up_a, dn_a = max(i_max - hold, 0.0), max(i_max + hold, 0.0)
    if grad < 0.0:
        up, dn = g * up_a / -grad, g * dn_a / -grad
    else:  # no restoring moment: nothing but the stops limits the travel
        up, dn = math.inf, math.inf
    up, dn = min(up, p.stop_max_rad - defl), min(dn, defl - p.stop_min_rad)
    return AxisAuthority(
        axis=name, deflection_rad=defl, hinge_moment_nm=h, hinge_gradient_nm_rad=grad,
        torque_per_amp_nm_a=g, hold_current_a=hold, i_max_a=i_max, reduction_active=red,
        headroom_up_a=up_a, headroom_down_a=dn_a, increment_up_rad=up, increment_down_rad=dn,
        overpower_force_up_n=(g * i_max - h) / p.sp_gearing_m_rad,
        overpower_force_down_n=(g * i_max + h) / p.sp_gearing_m_rad)


def authority(alt_m: float, ias_m_s: float | None = None, mistrim_ias_m_s: float = 0.0,
              servo: ServoParams | None = None, plant=None, *,
              tas_m_s: float | None = None) -> AuthorityResult:
    """Static servo authority of every fitted axis.

    Parameters
    ----------
    alt_m : float
        Pressure altitude, m.
    ias_m_s : float
        Indicated airspeed at which the elevator tab is trimmed for zero hinge moment, m/s.
    tas_m_s : float
        The same speed given as true airspeed instead (exactly one of the two), m/s.
    mistrim_ias_m_s : float
        Fly this much faster (negative: slower) than the tab's trim speed, tab held, m/s.
    servo : ServoParams, optional
        Default: :class:`ServoParams` defaults.
    plant : sim_plant.params.PlantParams, optional
        Hinge-moment model and aircraft; default: the plant's defaults.

    Raises
    ------
    vsis_hil.errors.TrimError
        When the plant cannot trim at the condition.
    """
    servo = servo or ServoParams()
    plant = _plant(plant)
    tr = _condition(plant, alt_m, ias_m_s, mistrim_ias_m_s, tas_m_s)
    tab_ias = tr.ias_m_s - mistrim_ias_m_s if ias_m_s is None else ias_m_s
    axes = {name: _axis(name, p, plant, tr, alt_m) for name, p in servo.axes().items()}
    return AuthorityResult(alt_m=float(alt_m), ias_m_s=float(tab_ias + mistrim_ias_m_s),
                           tab_trim_ias_m_s=float(tab_ias), mistrim_ias_m_s=float(mistrim_ias_m_s),
                           tas_m_s=tr.tas_m_s,
                           qbar_pa=tr.qbar_pa, alpha_rad=tr.alpha_rad, tab_rad=tr.tab_rad,
                           axes=axes)


def calibrate_i_max(axis: str, servo_axis: ServoAxisParams, increment_rad: float | None = None,
                    alt_m: float | None = None, ias_m_s: float | None = None, plant=None, *,
                    tas_m_s: float | None = None) -> float:
    """Band edge ``i_max_a`` that gives ``increment_rad`` from trim at the calibration point.

    ``i_max = increment * -(dH/d(delta)) / G`` at zero hinge moment (tab trimmed); defaults are
    :data:`CALIBRATION` (a speed given as ``ias_m_s`` or ``tas_m_s`` replaces its speed). This is
    how the defaults of :mod:`servo_emulator.params` were set (:func:`calibrate` for every axis).
    """
    plant = _plant(plant)
    alt = CALIBRATION["alt_m"] if alt_m is None else alt_m
    if ias_m_s is None and tas_m_s is None:
        tas_m_s = CALIBRATION["tas_m_s"]
    target = CALIBRATION["increment_rad"][axis] if increment_rad is None else increment_rad
    tr = _condition(plant, alt, ias_m_s, 0.0, tas_m_s)
    grad = hinge_gradient_nm_rad(plant, tr, axis)
    if not grad < 0.0:
        raise ValueError(f"{axis}: the hinge moment does not restore (dH/d(delta) = {grad!r} N m/rad)")
    return target * -grad / servo_axis.torque_per_amp_nm_a


@dataclass(frozen=True)
class Calibration:
    """The band edges and hinge gradients the calibration gives, beside the configured ones."""

    alt_m: float
    tas_m_s: float
    ias_m_s: float
    qbar_pa: float
    axes: dict[str, dict[str, float]]
    """per axis: ``target_increment_deg``, ``i_max_a`` and ``hinge_gradient_nm_rad`` (calibrated),
    ``configured_i_max_a``, ``configured_hinge_gradient_nm_rad`` and their ratios to the calibrated"""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def worst_ratio_error(self) -> float:
        """Largest relative difference between a configured and a calibrated value."""
        return max(abs(a[k] - 1.0) for a in self.axes.values() for k in ("i_max_ratio", "hinge_gradient_ratio"))


def calibrate(servo: ServoParams | None = None, plant=None, *, alt_m: float | None = None,
              tas_m_s: float | None = None, ias_m_s: float | None = None) -> Calibration:
    """Calibrate every axis (rudder included, fitted or not) at the calibration point.

    Returns the ``i_max_a`` and ``hinge_gradient_nm_rad`` each axis of :mod:`servo_emulator.params`
    should carry, beside what ``servo`` (default: the defaults) carries. ``vsis-hil servo
    calibrate`` prints it; a test keeps the defaults within 1 % of it.
    """
    from servo_emulator.params import RudderServoParams

    servo = servo or ServoParams()
    plant = _plant(plant)
    alt = CALIBRATION["alt_m"] if alt_m is None else alt_m
    if ias_m_s is None and tas_m_s is None:
        tas_m_s = CALIBRATION["tas_m_s"]
    tr = _condition(plant, alt, ias_m_s, 0.0, tas_m_s)
    axes = {}
    for name in ("elevator", "aileron", "rudder"):
        p = getattr(servo, name) or RudderServoParams()
        i_max = calibrate_i_max(name, p, alt_m=alt, ias_m_s=ias_m_s, tas_m_s=tas_m_s, plant=plant)
        grad = hinge_gradient_nm_rad(plant, tr, name)
        axes[name] = {"target_increment_deg": math.degrees(CALIBRATION["increment_rad"][name]),
                      "i_max_a": i_max, "hinge_gradient_nm_rad": grad,
                      "configured_i_max_a": p.i_max_a,
                      "configured_hinge_gradient_nm_rad": p.hinge_gradient_nm_rad,
                      "i_max_ratio": p.i_max_a / i_max,
                      "hinge_gradient_ratio": p.hinge_gradient_nm_rad / grad}
    return Calibration(alt_m=float(alt), tas_m_s=tr.tas_m_s, ias_m_s=tr.ias_m_s, qbar_pa=tr.qbar_pa, axes=axes)
