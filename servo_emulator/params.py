"""Configuration of the autopilot-servo emulator and of its engage interlock.

Everything here is a frozen dataclass with defaults, validated by :func:`vsis_hil.schema.from_dict`
(key ``servo`` of the bench configuration). All mechanical quantities of an axis are **referred to
the surface hinge**: angles are surface-equivalent radians, torques are hinge-axis N m, inertias
kg m^2 as seen from the hinge. The motor side enters only through the torque per ampere at the
hinge, ``kt_nm_a * gear_ratio``.

Paper (Scholten et al. 2020, section VI) and DESIGN 2.2 give the behaviour, not the hardware: the
servo hardware data (Lubbers 2009) are not public, so every number below is a documented
assumption except the mechanical stops, the rate limits and the 13 rad/s first-order placeholder,
which are the public Citation model values, and the calibration targets of ``i_max_a`` (elevator
about 1.0 deg and aileron about 5.6 deg of increment, flown at FL130 and 175/190 kt IAS; the
calibration point is the simulator condition 4000 m / 110 m/s TAS = 90.4 m/s IAS), which
``vsis_hil.authority`` derives (``vsis-hil servo calibrate``). ``docs/servo.md`` lists them.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from typing import Literal, Optional

from vsis_hil.errors import ConfigError

__all__ = [
    "ServoAxisParams", "ElevatorServoParams", "AileronServoParams", "RudderServoParams",
    "ServoParams", "InterlockParams", "FL135_M", "AXES",
]

#: FL135 as a pressure altitude, m (13500 ft * 0.3048)
FL135_M = 13500 * 0.3048

#: axis names in the order the bank steps them
AXES = ("elevator", "aileron", "rudder")


def _deg(value_deg: float) -> float:
    return math.radians(value_deg)


@dataclass(frozen=True)
class ServoAxisParams:
    """One autopilot servo, its cable run and its control surface (surface-referred).

    The defaults are the elevator's; :class:`AileronServoParams` and :class:`RudderServoParams`
    change what differs. Signs: positive current drives the surface towards positive deflection;
    a positive hinge moment pushes it the same way.
    """

    # --- torque-limited current band (DESIGN 2.2)
    i_max_a: float = field(default=1.86, metadata={
        "gt": 0, "unit": "A",
        "doc": "edge of the torque-limited current band [-i_max_a, +i_max_a] below the reduction "
               "altitude; calibrated (vsis_hil.authority) to the flight-test increments"})
    kt_nm_a: float = field(default=10.0, metadata={
        "gt": 0, "unit": "N m/A", "doc": "servo output torque per motor ampere (assumption)"})
    gear_ratio: float = field(default=5.0, metadata={
        "gt": 0, "unit": "rad/rad",
        "doc": "servo output rotation per surface rotation (capstan and bellcrank, assumption)"})
    # --- servo position loop: position P -> rate demand (rate limit) -> rate PI -> current
    pos_gain_1_s: float = field(default=13.0, metadata={
        "gt": 0, "unit": "1/s",
        "doc": "position-loop gain: rate demand per position error; sets the small-signal "
               "bandwidth near the 13 rad/s first-order placeholder"})
    rate_gain_a_s_rad: float = field(default=10.0, metadata={
        "gt": 0, "unit": "A s/rad", "doc": "rate-loop proportional gain (surface-equivalent rate)"})
    rate_int_gain_a_rad: float = field(default=900.0, metadata={
        "ge": 0, "unit": "A/rad",
        "doc": "rate-loop integral gain; its state is the hold current against the hinge moment"})
    rate_limit_rad_s: float = field(default=_deg(20.0), metadata={
        "gt": 0, "unit": "rad/s", "doc": "servo rate limit (public placeholder 20/40/20 deg/s)"})
    cmd_delay_s: float = field(default=0.002, metadata={
        "ge": 0, "le": 0.5, "unit": "s",
        "doc": "command transport delay inside the servo electronics, applied as "
               "round(cmd_delay_s/dt) samples (assumption)"})
    # --- mechanics (surface-referred)
    servo_inertia_kgm2: float = field(default=1.5, metadata={
        "gt": 0, "unit": "kg m^2",
        "doc": "servo, capstan and mechanical controls reflected to the hinge (assumption)"})
    servo_damping_nms_rad: float = field(default=150.0, metadata={
        "ge": 0, "unit": "N m s/rad", "doc": "viscous friction of servo and controls (assumption)"})
    cable_stiffness_nm_rad: float = field(default=75000.0, metadata={
        "gt": 0, "unit": "N m/rad",
        "doc": "cable-run stiffness between servo and surface; the cable stretch under hinge load "
               "makes the servo-to-surface transmission depend on the flight condition (assumption)"})
    cable_damping_nms_rad: float = field(default=120.0, metadata={
        "ge": 0, "unit": "N m s/rad", "doc": "structural damping of the cable run (assumption)"})
    surface_inertia_kgm2: float = field(default=1.0, metadata={
        "gt": 0, "unit": "kg m^2", "doc": "surface inertia about its hinge, mass balance included"})
    surface_damping_nms_rad: float = field(default=10.0, metadata={
        "ge": 0, "unit": "N m s/rad", "doc": "hinge friction and aerodynamic damping (assumption)"})
    stop_min_rad: float = field(default=_deg(-20.0), metadata={
        "unit": "rad", "doc": "lower mechanical stop (public placeholder)"})
    stop_max_rad: float = field(default=_deg(15.0), metadata={
        "unit": "rad", "doc": "upper mechanical stop (public placeholder)"})
    # --- flags
    sat_hysteresis: float = field(default=0.05, metadata={
        "ge": 0, "lt": 0.5, "unit": "1",
        "doc": "saturation flag: on at the band edge, off below (1 - h) times it; torque-limit "
               "flag: on at a static load of (1 - h), off below (1 - 2 h) times the band edge"})
    # --- first-order approximation (Grondman 2018)
    first_order_rad_s: float = field(default=13.0, metadata={
        "gt": 0, "unit": "rad/s", "doc": "bandwidth (1/time constant) of the first-order model"})
    # --- torque reduction above FL135 (DESIGN 2.1, 2.2)
    reduction_alt_m: float = field(default=FL135_M, metadata={
        "unit": "m", "doc": "pressure altitude above which the band edge is reduced (FL135)"})
    reduction_hysteresis_m: float = field(default=30.0, metadata={
        "ge": 0, "unit": "m",
        "doc": "the reduction switches on at reduction_alt_m and off again at or below "
               "reduction_alt_m minus this"})
    reduction_factor: float = field(default=0.6, metadata={
        "gt": 0, "le": 1, "unit": "1",
        "doc": "band edge multiplier while the reduction is active (not public: assumption)"})
    # --- safety pilot on the mechanical controls
    sp_gearing_m_rad: float = field(default=0.50, metadata={
        "gt": 0, "unit": "m/rad",
        "doc": "travel of the safety pilot's hand on the column (or wheel rim) per surface rad; "
               "his force times this is his hinge-referred torque (assumption)"})
    overpower_min_fraction: float = field(default=0.25, metadata={
        "gt": 0, "le": 1, "unit": "1",
        "doc": "overpowered needs the safety pilot's torque to be at least this fraction of the "
               "band's torque (a resting hand does not count) and the load at the band edge"})
    # --- headroom in angle
    hinge_gradient_nm_rad: float = field(default=-5330.0, metadata={
        "lt": 0, "unit": "N m/rad",
        "doc": "dH/d(delta) used for the headroom in rad when the plant does not send it "
               "(the calibration condition's value)"})
    # --- position monitor (servo fault)
    monitor_error_rad: float = field(default=0.05, metadata={
        "gt": 0, "unit": "rad",
        "doc": "servo fault when the servo position misses its delayed command by more than this "
               "while neither rate- nor current-limited ..."})
    monitor_time_s: float = field(default=0.2, metadata={
        "gt": 0, "unit": "s", "doc": "... continuously for this long"})

    def __post_init__(self) -> None:
        if not self.stop_min_rad < self.stop_max_rad:
            raise ConfigError("stop_max_rad", f"expected > stop_min_rad ({self.stop_min_rad!r}), "
                                              f"got {self.stop_max_rad!r}")
        if not self.stop_min_rad <= 0.0 <= self.stop_max_rad:
            raise ConfigError("stop_min_rad", "expected the stops to bracket 0 rad, got "
                                              f"[{self.stop_min_rad!r}, {self.stop_max_rad!r}]")

    @property
    def torque_per_amp_nm_a(self) -> float:
        """Hinge-referred torque per motor ampere, ``kt_nm_a * gear_ratio``, N m/A."""
        return self.kt_nm_a * self.gear_ratio


def _axis_class(name: str, doc: str, **defaults) -> type:
    """A subclass of :class:`ServoAxisParams` with other defaults (same fields and constraints).

    Per-axis classes, not per-axis instances, so a partial YAML override of one axis
    (``servo.aileron.i_max_a: 9``) keeps that axis's other defaults.
    """
    hints = typing.get_type_hints(ServoAxisParams)
    base = {f.name: f for f in dataclasses.fields(ServoAxisParams)}
    unknown = set(defaults) - set(base)
    if unknown:
        raise TypeError(f"{name}: unknown fields {sorted(unknown)}")
    spec = [(k, hints[k], field(default=v, metadata=base[k].metadata)) for k, v in defaults.items()]
    cls = dataclasses.make_dataclass(name, spec, bases=(ServoAxisParams,), frozen=True)
    cls.__module__ = __name__
    cls.__qualname__ = name
    cls.__doc__ = doc
    return cls


#: the elevator servo (the base class's defaults)
ElevatorServoParams = _axis_class(
    "ElevatorServoParams", "Elevator autopilot servo (defaults of :class:`ServoAxisParams`).")

#: the aileron servo: both ailerons on one cable loop
AileronServoParams = _axis_class(
    "AileronServoParams",
    "Aileron autopilot servo driving both ailerons through one cable loop.",
    i_max_a=2.02,
    rate_limit_rad_s=_deg(40.0),
    stop_min_rad=_deg(-37.0), stop_max_rad=_deg(37.0),
    servo_inertia_kgm2=1.2, surface_inertia_kgm2=0.8,
    cable_stiffness_nm_rad=25000.0, cable_damping_nms_rad=100.0,
    sp_gearing_m_rad=0.46,
    hinge_gradient_nm_rad=-1032.0,
)

#: the rudder (yaw-damper) servo, optional
RudderServoParams = _axis_class(
    "RudderServoParams",
    "Rudder (yaw-damper) autopilot servo; fitted only when configured.",
    i_max_a=2.02,
    stop_min_rad=_deg(-22.0), stop_max_rad=_deg(22.0),
    servo_inertia_kgm2=1.5, surface_inertia_kgm2=1.2,
    sp_gearing_m_rad=0.50,
    hinge_gradient_nm_rad=-1933.0,
)


@dataclass(frozen=True)
class ServoParams:
    """All servos of the bench and the actuator model the bank presents (key ``servo``)."""

    elevator: ElevatorServoParams = field(default_factory=ElevatorServoParams)
    aileron: AileronServoParams = field(default_factory=AileronServoParams)
    rudder: Optional[RudderServoParams] = field(default=None, metadata={
        "doc": "rudder (yaw-damper) servo; null = not fitted"})
    model: Literal["nonlinear", "first_order"] = field(default="nonlinear", metadata={
        "choices": ("nonlinear", "first_order"),
        "doc": "actuator model whose surface positions the bank reports; the non-linear model "
               "always runs and supplies the saturation flags"})

    def axes(self) -> dict[str, ServoAxisParams]:
        """The fitted axes by name, in stepping order."""
        out = {"elevator": self.elevator, "aileron": self.aileron}
        if self.rudder is not None:
            out["rudder"] = self.rudder
        return out


@dataclass(frozen=True)
class InterlockParams:
    """Engage interlock thresholds (key ``interlock``); counts are 1 kHz ticks."""

    cmd_timeout_ticks: int = field(default=3, metadata={
        "ge": 1, "le": 1000, "unit": "tick",
        "doc": "command frames may be missing for this many ticks; one more and the mode drops "
               "(COMMAND_STALE)"})
    e2e_error_limit: int = field(default=2, metadata={
        "ge": 0, "le": 63, "unit": "frame",
        "doc": "command frames failing the E2E check tolerated inside the window; one more and "
               "the mode drops (COMMAND_E2E_FAILED)"})
    e2e_window_ticks: int = field(default=16, metadata={
        "ge": 1, "le": 64, "unit": "tick", "doc": "sliding window of the E2E failure count"})
    heartbeat_timeout_ticks: int = field(default=300, metadata={
        "ge": 1, "le": 60000, "unit": "tick",
        "doc": "controller heartbeat (100 ms cycle) may be missing this long; then "
               "CONTROLLER_HEARTBEAT_LOST"})
    stick_deadband_deg: float = field(default=1.0, metadata={
        "ge": 0, "unit": "deg",
        "doc": "hands-off initiation needs both stick axes inside this deadband"})
    require_hands_on_first: bool = field(default=True, metadata={
        "doc": "hands-off initiation is an action: the evaluation pilot must be seen hands-on "
               "while ARMED before letting go engages"})
    overpower_ticks: int = field(default=5, metadata={
        "ge": 1, "le": 1000, "unit": "tick",
        "doc": "consecutive ticks of an overpowered servo before the mode drops (OVERPOWERED); "
               "the force threshold itself is the servo's torque band"})
