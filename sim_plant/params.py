"""Configuration of the plant: aircraft, hinge moments, sensors, turbulence.

Frozen dataclasses with defaults and field constraints (see :mod:`vsis_hil.schema`). Where the
public sources (DESIGN 2.3, the TU Delft course's ``Cit_par``) are silent, the defaults are our own
assumptions and say so in their ``doc``; :doc:`docs/plant.md` explains each one.

Per-surface and per-sensor defaults live in their own classes (``ElevatorHinge``, ``RateChannel``,
...), so a partial mapping such as ``{"sensors": {"q_rad_s": {"bias": 0.001}}}`` keeps every other
default when built with :func:`vsis_hil.schema.from_dict` or :func:`plant_params_from_dict`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal, Mapping, Optional

from vsis_hil.errors import ConfigError
from vsis_hil.schema import from_dict, merge, to_dict

DEG = math.pi / 180.0

__all__ = [
    "AircraftParams", "SurfaceHinge", "ElevatorHinge", "AileronHinge", "RudderHinge", "HingeParams",
    "SensorChannel", "SensorParams", "TurbulenceParams", "PlantParams", "SENSOR_NAMES",
    "aircraft_for_set", "plant_params_from_dict",
]


def _f(default: float, doc: str, unit: str = "", **limits: float) -> Any:
    meta: dict[str, Any] = {"doc": doc}
    if unit:
        meta["unit"] = unit
    meta.update(limits)
    return field(default=default, metadata=meta)


# --------------------------------------------------------------------------------------------
# aircraft
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class AircraftParams:
    """Mass, geometry, inertia, engines and trim limits of the simulated aircraft.

    Geometry and inertia radii are the course's ``Cit_par`` values (DESIGN 2.3); the inertias are
    ``Ixx = m b^2 KX2``, ``Iyy = m c^2 KY2``, ``Izz = m b^2 KZ2``, ``Ixz = m b^2 KXZ`` about the
    stability axes of the reference condition, as the course uses them.
    """

    mass_kg: float = _f(6000.0, "test mass; DESIGN 2.3 gives 5000-6700 kg test masses "
                        "(basic empty 4157 kg); 6000 kg is our default", "kg", gt=0)
    wing_area_m2: float = _f(30.00, "wing area S (Cit_par)", "m^2", gt=0)
    chord_m: float = _f(2.0569, "mean aerodynamic chord c (Cit_par)", "m", gt=0)
    span_m: float = _f(15.911, "wing span b (Cit_par)", "m", gt=0)
    kx2: float = _f(0.019, "roll inertia radius KX2: Ixx = m b^2 KX2 (Cit_par)", gt=0)
    ky2: float = _f(1.3925, "pitch inertia radius KY2: Iyy = m c^2 KY2 (Cit_par)", gt=0)
    kz2: float = _f(0.042, "yaw inertia radius KZ2: Izz = m b^2 KZ2 (Cit_par)", gt=0)
    kxz: float = _f(0.002, "product of inertia radius KXZ: Ixz = m b^2 KXZ (Cit_par)")
    coefficient_set: str = field(default="citation2", metadata={
        "doc": "aerodynamic coefficient set: a name under sim_plant/data (citation2, ce500_landing) "
               "or a path to a YAML file of the same layout"})
    engine_count: int = field(default=2, metadata={"ge": 1, "doc": "number of engines on one throttle"})
    thrust_max_per_engine_n: float = _f(11120.0, "sea-level static maximum thrust per engine; "
                                        "assumption: P&W JT15D-4 rating 2500 lbf", "N", gt=0)
    thrust_lapse_exponent: float = _f(0.7, "maximum thrust scales with (rho/rho0)**k; assumption, "
                                      "no speed lapse", ge=0)
    spool_tau_s: float = _f(1.5, "first-order spool time constant of the thrust response to the "
                            "throttle; assumption", "s", gt=0)
    de_min_rad: float = _f(-20.0 * DEG, "elevator stop, trailing edge up (DESIGN 2.2 placeholder)", "rad")
    de_max_rad: float = _f(15.0 * DEG, "elevator stop, trailing edge down (DESIGN 2.2 placeholder)", "rad")
    tab_min_rad: float = _f(-15.0 * DEG, "elevator trim-tab travel, trailing edge up; assumption", "rad")
    tab_max_rad: float = _f(15.0 * DEG, "elevator trim-tab travel, trailing edge down; assumption", "rad")
    g_m_s2: float = _f(9.80665, "gravitational acceleration (flat, non-rotating earth)", "m/s^2", gt=0)

    def __post_init__(self) -> None:
        if self.de_min_rad >= self.de_max_rad:
            raise ConfigError("de_min_rad", f"expected < de_max_rad ({self.de_max_rad!r}), got {self.de_min_rad!r}")
        if self.tab_min_rad >= self.tab_max_rad:
            raise ConfigError("tab_min_rad", f"expected < tab_max_rad ({self.tab_max_rad!r}), got {self.tab_min_rad!r}")
        if self.kx2 * self.kz2 <= self.kxz ** 2:
            raise ConfigError("kxz", f"expected kxz**2 < kx2*kz2 (a positive-definite inertia), got {self.kxz!r}")

    @property
    def weight_n(self) -> float:
        return self.mass_kg * self.g_m_s2

    @property
    def inertia_kg_m2(self) -> tuple[float, float, float, float]:
        """``(Ixx, Iyy, Izz, Ixz)`` in kg m^2."""
        m, b, c = self.mass_kg, self.span_m, self.chord_m
        return (m * b * b * self.kx2, m * c * c * self.ky2, m * b * b * self.kz2, m * b * b * self.kxz)

    @property
    def thrust_max_n(self) -> float:
        """Sea-level maximum thrust of all engines together."""
        return self.engine_count * self.thrust_max_per_engine_n


# --------------------------------------------------------------------------------------------
# hinge moments (our assumptions; the Citation's are not public)
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SurfaceHinge:
    """Hinge-moment model of one control surface (or one surface pair driven together).

    ``H = qbar * area * chord * (ch0 + ch_alpha * flow_angle + ch_delta * delta)``: the moment the
    air exerts on the surface about its hinge, positive in the direction of positive deflection.
    The flow angle is measured so that a positive flow angle loads the surface like a positive
    deflection does (see :func:`sim_plant.hinge.hinge_moments`), hence ``ch_alpha`` and
    ``ch_delta`` are both negative for an ordinary, not over-balanced surface.
    """

    area_m2: float = _f(1.0, "surface area aft of the hinge line", "m^2", gt=0)
    chord_m: float = _f(0.5, "mean surface chord aft of the hinge line", "m", gt=0)
    ch0: float = _f(0.0, "hinge-moment coefficient at zero flow angle and deflection")
    ch_alpha: float = _f(-0.3, "hinge-moment slope with the flow angle", "1/rad")
    ch_delta: float = _f(-0.6, "hinge-moment slope with the deflection", "1/rad")


@dataclass(frozen=True)
class ElevatorHinge(SurfaceHinge):
    """Both elevator halves with their trim tabs. Assumption, see docs/plant.md:
    about 2.3 m^2 and 0.55 m chord aft of the hinge, an unbalanced plain-flap slope of -0.85/rad,
    which gives about 90 N m per degree at 4000 m / 110 m/s."""

    area_m2: float = _f(2.3, "elevator area aft of the hinge, both halves incl. tabs; assumption", "m^2", gt=0)
    chord_m: float = _f(0.55, "mean elevator chord aft of the hinge; assumption", "m", gt=0)
    ch0: float = _f(0.0, "symmetric tail section: no hinge moment at zero flow angle; assumption")
    ch_alpha: float = _f(-0.15, "slope with the aircraft angle of attack (tail angle of attack "
                         "after downwash, about 0.5 alpha, times -0.3/rad of a set-back hinge); "
                         "assumption", "1/rad")
    ch_delta: float = _f(-0.85, "slope with elevator deflection; assumption", "1/rad")
    ch_tab: float = _f(-0.60, "slope with trim-tab deflection (positive tab trailing edge down); "
                       "assumption", "1/rad")


@dataclass(frozen=True)
class AileronHinge(SurfaceHinge):
    """The aileron circuit (right aileron down for positive deflection, left up). The symmetric
    part of the load (angle of attack) cancels between the two sides, hence ``ch_alpha = 0``;
    the slope is light because the ailerons are aerodynamically balanced. Assumption."""

    area_m2: float = _f(1.7, "both ailerons together; assumption", "m^2", gt=0)
    chord_m: float = _f(0.35, "mean aileron chord aft of the hinge; assumption", "m", gt=0)
    ch0: float = _f(0.0, "rigging offset of the circuit; assumption")
    ch_alpha: float = _f(0.0, "the two sides' angle-of-attack loads cancel in the circuit", "1/rad")
    ch_delta: float = _f(-0.35, "balanced aileron; assumption", "1/rad")


@dataclass(frozen=True)
class RudderHinge(SurfaceHinge):
    """The rudder (positive deflection trailing edge left); its flow angle is the fin's,
    ``-beta``. Assumption."""

    area_m2: float = _f(1.3, "rudder area aft of the hinge; assumption", "m^2", gt=0)
    chord_m: float = _f(0.5, "mean rudder chord aft of the hinge; assumption", "m", gt=0)
    ch0: float = _f(0.0, "symmetric fin section")
    ch_alpha: float = _f(-0.30, "slope with the fin flow angle -beta; assumption", "1/rad")
    ch_delta: float = _f(-0.60, "slope with rudder deflection; assumption", "1/rad")


@dataclass(frozen=True)
class HingeParams:
    """Hinge-moment models of the three surfaces (values are ours: docs/plant.md)."""

    elevator: ElevatorHinge = field(default_factory=ElevatorHinge)
    aileron: AileronHinge = field(default_factory=AileronHinge)
    rudder: RudderHinge = field(default_factory=RudderHinge)


# --------------------------------------------------------------------------------------------
# sensors
# --------------------------------------------------------------------------------------------

#: the sensor readings, in output order
SENSOR_NAMES: tuple[str, ...] = (
    "p_rad_s", "q_rad_s", "r_rad_s",
    "p_dot_rad_s2", "q_dot_rad_s2", "r_dot_rad_s2",
    "phi_rad", "theta_rad", "psi_rad",
    "tas_m_s", "alpha_rad", "beta_rad",
    "ias_m_s", "alt_m", "roc_m_s",
    "nx_g", "ny_g", "nz_g",
)


@dataclass(frozen=True)
class SensorChannel:
    """Error model of one reading: ``quantise(true + bias + noise)``, delayed by whole samples."""

    noise_sd: float = _f(0.0, "standard deviation of white Gaussian noise", ge=0)
    bias: float = _f(0.0, "constant offset")
    delay_samples: int = field(default=0, metadata={
        "ge": 0, "le": 1000, "unit": "samples at the plant rate", "doc": "transport delay"})
    quantum: float = _f(0.0, "quantisation step (0: none); defaults are the DBC signal resolution", ge=0)


def _channel(name: str, noise: float, quantum: float, noise_doc: str) -> type:
    cls = dataclass(frozen=True)(type(name, (SensorChannel,), {
        "__annotations__": {"noise_sd": float, "quantum": float},
        "noise_sd": _f(noise, noise_doc, ge=0),
        "quantum": _f(quantum, "quantisation step, the DBC signal resolution", ge=0),
        "__doc__": f"{SensorChannel.__doc__} Default noise: {noise_doc}.",
        "__module__": __name__,
    }))
    return cls


RateChannel = _channel("RateChannel", 6.3e-4, 1e-4, "6.3e-4 rad/s, public Citation rate-gyro figure")
AngAccelChannel = _channel("AngAccelChannel", 1e-2, 1e-3, "1e-2 rad/s^2, assumption")
AttitudeChannel = _channel("AttitudeChannel", 3.2e-5, 1e-4, "3.2e-5 rad, public Citation attitude figure")
SpeedChannel = _channel("SpeedChannel", 0.05, 0.01, "0.05 m/s, assumption")
FlowAngleChannel = _channel("FlowAngleChannel", 8.7e-4, 1e-5, "8.7e-4 rad, public Citation vane figure")
AltitudeChannel = _channel("AltitudeChannel", 0.5, 0.05, "0.5 m, public Citation figure")
RocChannel = _channel("RocChannel", 0.05, 0.001, "0.05 m/s, assumption")
LoadFactorChannel = _channel("LoadFactorChannel", 1e-3, 2e-4, "1e-3 g, assumption")


@dataclass(frozen=True)
class SensorParams:
    """Error models of every reading, the accelerometer location and the noise seed."""

    p_rad_s: RateChannel = field(default_factory=RateChannel)
    q_rad_s: RateChannel = field(default_factory=RateChannel)
    r_rad_s: RateChannel = field(default_factory=RateChannel)
    p_dot_rad_s2: AngAccelChannel = field(default_factory=AngAccelChannel)
    q_dot_rad_s2: AngAccelChannel = field(default_factory=AngAccelChannel)
    r_dot_rad_s2: AngAccelChannel = field(default_factory=AngAccelChannel)
    phi_rad: AttitudeChannel = field(default_factory=AttitudeChannel)
    theta_rad: AttitudeChannel = field(default_factory=AttitudeChannel)
    psi_rad: AttitudeChannel = field(default_factory=AttitudeChannel)
    tas_m_s: SpeedChannel = field(default_factory=SpeedChannel)
    alpha_rad: FlowAngleChannel = field(default_factory=FlowAngleChannel)
    beta_rad: FlowAngleChannel = field(default_factory=FlowAngleChannel)
    ias_m_s: SpeedChannel = field(default_factory=SpeedChannel)
    alt_m: AltitudeChannel = field(default_factory=AltitudeChannel)
    roc_m_s: RocChannel = field(default_factory=RocChannel)
    nx_g: LoadFactorChannel = field(default_factory=LoadFactorChannel)
    ny_g: LoadFactorChannel = field(default_factory=LoadFactorChannel)
    nz_g: LoadFactorChannel = field(default_factory=LoadFactorChannel)
    accel_location_m: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0), metadata={
        "unit": "m", "doc": "accelerometer position relative to the centre of gravity in the "
                            "fuselage reference axes (x forward, y right, z down)"})
    noise: bool = field(default=True, metadata={"doc": "add the noise (false: bias, delay and "
                                                        "quantisation only)"})
    seed: int = field(default=0, metadata={"ge": 0, "doc": "seed of the noise generator"})

    def channel(self, name: str) -> SensorChannel:
        return getattr(self, name)


# --------------------------------------------------------------------------------------------
# turbulence and wind
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class TurbulenceParams:
    """Dryden turbulence (MIL-F-8785C) and a constant wind."""

    intensity: Literal["off", "light", "moderate"] = field(default="off", metadata={
        "doc": "Dryden intensity: light (about 1.5 m/s rms above 600 m), moderate (about 3 m/s)"})
    wind_ned_m_s: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0), metadata={
        "unit": "m/s", "doc": "constant velocity of the air mass over the earth, north/east/down "
                              "(a wind from the west is (0, +v, 0))"})
    scale_length_m: Optional[float] = field(default=None, metadata={
        "gt": 0, "unit": "m", "doc": "Dryden scale length (none: MIL-F-8785C at the altitude)"})
    seed: int = field(default=1, metadata={"ge": 0, "doc": "seed of the turbulence generator"})


@dataclass(frozen=True)
class PlantParams:
    """Everything the plant needs."""

    aircraft: AircraftParams = field(default_factory=AircraftParams)
    hinge: HingeParams = field(default_factory=HingeParams)
    sensors: SensorParams = field(default_factory=SensorParams)
    turbulence: TurbulenceParams = field(default_factory=TurbulenceParams)


def plant_params_from_dict(data: Mapping[str, Any] | None, path: str = "plant") -> PlantParams:
    """Build :class:`PlantParams` from a partial mapping (YAML); every key not given keeps its
    default. Errors name the key path, e.g. ``plant.aircraft.mass_kg: expected > 0, got -1.0``."""
    if data is not None and not isinstance(data, Mapping):
        raise ConfigError(path, f"expected a mapping, got {type(data).__name__}")
    return from_dict(PlantParams, merge(to_dict(PlantParams()), dict(data or {})), path)


def aircraft_for_set(coefficient_set: str, **overrides: Any) -> AircraftParams:
    """:class:`AircraftParams` with the geometry, inertia radii and mass that a coefficient set
    names as its own (its ``aircraft`` section), then ``overrides``."""
    from sim_plant.coefficients import load_coefficient_set

    cs = load_coefficient_set(coefficient_set)
    values = dict(cs.aircraft)
    values["coefficient_set"] = coefficient_set
    values.update(overrides)
    return from_dict(AircraftParams, merge(to_dict(AircraftParams()), values), "aircraft")
