"""Configuration of the VSS control law: one frozen dataclass per part, defaults in one place.

Every value the paper gives is its default here (Table 1 gains, the 20 rad/s / zeta 1 acceleration
filter, the sidestick gains, the sideslip gains, the roll-model defaults); every value the paper does
not give is a named assumption with its unit and reason in the field's ``doc``. Build from plain data
with :func:`vsis_hil.schema.from_dict` (``from_dict(ControlParams, yaml_mapping, "control")``).

The **stick**: the bench's stick frames carry the stick deflection in degrees (DBC
``Stick.PitchStick`` / ``RollStick``, positive aft / right). The paper keeps its gains Kq = 0.0125
and Kp = 0.65 "in command input per stick force" (section VI.A.2) without a unit. The law reads the
stick as a **force stick** (:class:`StickParams`, ``feel: force``): the deflection gives the force of
the stick's feel system beyond its breakout (the gradient times the deflection, up to the stop at
full travel: the breakout only holds the stick centred, the command starts where the stick moves),
and the gains are per ``force_unit_n`` of that force. The pitch unit is calibrated so that the paper's trimmed CAP 0.9
run requests about 2.2 deg of elevator increment (the flight test's 2.24 deg); the roll unit is the
force at the stop (full stick asks for Kp = 0.65 rad/s, 37 deg/s). ``feel: travel`` reads the gains
per unit of deflection normalised to full travel instead (full aft stick: 0.0125 rad, 0.72 deg).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

from vsis_hil.errors import ConfigError

__all__ = [
    "FilterParams", "ModelMismatch", "AircraftModelParams", "IndiParams", "ReferenceParams",
    "VssSettings", "LinearGains", "SideslipGains", "StickParams", "ControlParams", "TrimInfo",
    "STICK_DEVICES",
]


@dataclass(frozen=True)
class FilterParams:
    """Sensor conditioning (paper III.A): first-order low passes, and the second-order one on the
    angular acceleration that the measured surface deflections share (synchronisation)."""

    rate_cutoff_rad_s: float = field(default=40.0, metadata={
        "gt": 0, "lt": 1000, "unit": "rad/s",
        "doc": "first-order low pass on p, q, r, phi, theta (assumption: the paper gives no value; "
               "40 rad/s costs 7 deg of phase at the 4.8 rad/s rate-loop crossover)"})
    air_data_cutoff_rad_s: float = field(default=10.0, metadata={
        "gt": 0, "lt": 1000, "unit": "rad/s",
        "doc": "first-order low pass on TAS, alpha, beta, altitude (assumption)"})
    load_factor_cutoff_rad_s: float = field(default=10.0, metadata={
        "gt": 0, "lt": 1000, "unit": "rad/s", "doc": "first-order low pass on nx, ny, nz (assumption)"})
    accel_omega_rad_s: float = field(default=20.0, metadata={
        "gt": 0, "lt": 1000, "unit": "rad/s",
        "doc": "second-order low pass on p_dot, q_dot, r_dot and on the measured deflections (paper)"})
    accel_zeta: float = field(default=1.0, metadata={"gt": 0, "le": 5, "doc": "its damping (paper)"})


@dataclass(frozen=True)
class ModelMismatch:
    """Factors on the controller model's inertias and control derivatives (robustness studies).

    1.0 everywhere is the nominal model. The paper's controller model differed from the aircraft by
    35 % in Iyy, 8 % in Ixx, 24 % in Izz and 27 % in Ixz.
    """

    ixx: float = field(default=1.0, metadata={"gt": 0, "le": 10})
    iyy: float = field(default=1.0, metadata={"gt": 0, "le": 10})
    izz: float = field(default=1.0, metadata={"gt": 0, "le": 10})
    ixz: float = field(default=1.0, metadata={"ge": -10, "le": 10})
    cl_da: float = field(default=1.0, metadata={"gt": 0, "le": 10})
    cl_dr: float = field(default=1.0, metadata={"ge": -10, "le": 10})
    cm_de: float = field(default=1.0, metadata={"gt": 0, "le": 10})
    cn_da: float = field(default=1.0, metadata={"ge": -10, "le": 10})
    cn_dr: float = field(default=1.0, metadata={"gt": 0, "le": 10})


@dataclass(frozen=True)
class AircraftModelParams:
    """The controller's OWN aircraft model: geometry, mass, inertia radii, control derivatives.

    Defaults are the public Cit_par set (DESIGN 2.3), the same numbers the plant starts from, so
    the nominal controller model matches the nominal plant; set :attr:`mismatch` (or load another
    coefficient set with :func:`vsis_hil.control.model.model_params_from_coefficient_file`) to make
    them differ. Control derivatives are per rad; ``u = [delta_a, delta_e, delta_r]``.
    """

    s_m2: float = field(default=30.0, metadata={"gt": 0, "unit": "m^2", "doc": "wing area"})
    cbar_m: float = field(default=2.0569, metadata={"gt": 0, "unit": "m", "doc": "mean chord"})
    b_m: float = field(default=15.911, metadata={"gt": 0, "unit": "m", "doc": "span"})
    mass_kg: float = field(default=6000.0, metadata={
        "gt": 0, "unit": "kg", "doc": "mass the inertias are scaled with (assumption: a mid test mass)"})
    kx2: float = field(default=0.019, metadata={"gt": 0, "doc": "Ixx = m b^2 KX2"})
    ky2: float = field(default=1.3925, metadata={"gt": 0, "doc": "Iyy = m cbar^2 KY2"})
    kz2: float = field(default=0.042, metadata={"gt": 0, "doc": "Izz = m b^2 KZ2"})
    kxz: float = field(default=0.002, metadata={"doc": "Ixz = m b^2 KXZ"})
    cl_da: float = field(default=-0.23088, metadata={"unit": "1/rad"})
    cl_dr: float = field(default=0.03440, metadata={"unit": "1/rad"})
    cm_de: float = field(default=-1.1642, metadata={"unit": "1/rad"})
    cn_da: float = field(default=-0.01200, metadata={"unit": "1/rad"})
    cn_dr: float = field(default=-0.0939, metadata={"unit": "1/rad"})
    mismatch: ModelMismatch = field(default_factory=ModelMismatch)

    def __post_init__(self) -> None:
        ixx = self.kx2 * self.mismatch.ixx
        izz = self.kz2 * self.mismatch.izz
        ixz = self.kxz * self.mismatch.ixz
        if ixx * izz - ixz * ixz <= 0:
            raise ConfigError("kxz", f"expected KX2*KZ2 > KXZ^2 (positive-definite inertia), "
                                     f"got {ixx:.4g}*{izz:.4g} <= {ixz:.4g}^2")
        if self.cm_de == 0 or self.cl_da == 0:
            raise ConfigError("cm_de" if self.cm_de == 0 else "cl_da",
                              "expected a non-zero control derivative, got 0")


@dataclass(frozen=True)
class IndiParams:
    """INDI inner loop (eq. 11)."""

    rudder_servo: bool = field(default=True, metadata={
        "doc": "a rudder servo is configured: 3-axis allocation; false: 2-axis (aileron, elevator), "
               "yaw left to the airframe, rudder command held at its measured position"})
    qbar_threshold_rel: float = field(default=0.01, metadata={
        "ge": 0, "le": 0.5,
        "doc": "recompute Mc^-1 J only when the dynamic pressure moved by more than this fraction "
               "since the last computation"})
    qbar_min_pa: float = field(default=500.0, metadata={
        "gt": 0, "unit": "Pa", "doc": "floor of the dynamic pressure the inverse is computed at "
                                      "(keeps the gain finite at low airspeed)"})
    engage_fade_s: float = field(default=0.2, metadata={
        "ge": 0, "le": 5.0, "unit": "s",
        "doc": "at engage the command fades linearly from the measured surface position to the "
               "INDI command over this time (assumption; 0: switch at once). Tracking the aircraft "
               "before engage leaves only a small increment at the switch (the acceleration the "
               "Kddot < 1 feed-forward and the sideslip loop ask for); the fade removes even that"})
    euler_cos_min: float = field(default=0.1, metadata={
        "gt": 0, "lt": 1, "doc": "floor of |cos(phi)|, |cos(theta)| in the Euler-rate mapping "
                                 "(its singularity at 90 deg bank or pitch)"})
    pch_actuator_tau_s: float = field(default=0.077, metadata={
        "ge": 0, "le": 1.0, "unit": "s",
        "doc": "time constant of the actuator model PCH compares the achieved deflection with (the "
               "servo's nominal response, 1/13 s); 0: compare with the previous command itself"})
    pch_form: str = field(default="actuator_model", metadata={
        "choices": ("actuator_model", "eq13"),
        "doc": "what PCH compares the achieved deflection with: actuator_model, the previous commands "
               "through the actuator model (pch_actuator_tau_s, pch_delay_s) against the raw reported "
               "deflection; eq13, the paper's eq. 13, the previous command against delta_0, the "
               "deflection as the INDI sees it (through the synchronisation filter)"})
    pch_delay_s: float = field(default=0.004, metadata={
        "ge": 0, "le": 0.1, "unit": "s",
        "doc": "transport delay of the actuator model: command frame to the servo, the servo's "
               "command delay, status frame back (4 ticks on the bench); an unmodelled lag makes PCH "
               "hedge deflection that is merely late (the paper's caveat)"})
    pch_feedforward: str = field(default="by_form", metadata={
        "choices": ("by_form", "hedged", "unhedged"),
        "doc": "where the hedge enters the reference models: hedged, their states and the acceleration "
               "fed forward (K_ddot times the hedged model acceleration); unhedged, their states only, "
               "the acceleration fed forward being the model's own (Johnson & Calise); by_form, "
               "hedged for actuator_model, unhedged for eq13. eq13 with hedged is refused: its hedge "
               "holds last tick's command, so a hedged feed-forward closes a one-tick loop of gain "
               "-K_ddot, which Table 1's K_phi_ddot 1.05 makes diverge"})

    def __post_init__(self) -> None:
        if self.pch_form == "eq13" and self.pch_feedforward == "hedged":
            raise ConfigError("pch_feedforward", "expected unhedged or by_form with pch_form eq13 (eq. 13's "
                                                 "hedge holds last tick's command: a hedged feed-forward "
                                                 "closes a one-tick loop of gain -K_ddot, which diverges "
                                                 "at K_phi_ddot 1.05), got hedged")

    @property
    def pch_feedforward_unhedged(self) -> bool:
        """Whether the acceleration fed forward is the reference model's own, unhedged."""
        if self.pch_feedforward == "by_form":
            return self.pch_form == "eq13"
        return self.pch_feedforward == "unhedged"


@dataclass(frozen=True)
class ReferenceParams:
    """Design inputs of the CAP reference model (eq. 14-15) that are not run-time settings."""

    k_theta: Optional[float] = field(default=None, metadata={
        "doc": "override of K_theta, (rad/s) per rad of nose-up elevator (> 0); null: from the "
               "LOES fit of the bare aircraft at the trim condition (TrimInfo)"})
    t_theta2_s: Optional[float] = field(default=None, metadata={
        "unit": "s", "doc": "override of T_theta2; null: from the LOES fit"})
    loes_lo_rad_s: float = field(default=1.0, metadata={
        "gt": 0, "unit": "rad/s",
        "doc": "lower end of the bare-aircraft LOES fit band (assumption: well above the phugoid, "
               "whose dipole in q/delta_e a short-period LOES cannot represent; from 0.1 rad/s the "
               "fit is meaningless, from 0.5 rad/s it still biases T_theta2 by 6 %)"})
    loes_hi_rad_s: float = field(default=10.0, metadata={"gt": 0, "unit": "rad/s"})
    loes_points: int = field(default=20, metadata={"ge": 6, "le": 500, "doc": "log-spaced fit frequencies"})
    g_m_s2: float = field(default=9.80665, metadata={"gt": 0, "unit": "m/s^2"})

    def __post_init__(self) -> None:
        if self.k_theta is not None and not self.k_theta > 0:
            raise ConfigError("k_theta", f"expected > 0 (nose-up elevator convention), got {self.k_theta!r}")
        if self.t_theta2_s is not None and not self.t_theta2_s > 0:
            raise ConfigError("t_theta2_s", f"expected > 0, got {self.t_theta2_s!r}")
        if self.loes_hi_rad_s <= self.loes_lo_rad_s:
            raise ConfigError("loes_hi_rad_s", f"expected > loes_lo_rad_s ({self.loes_lo_rad_s}), "
                                               f"got {self.loes_hi_rad_s}")


@dataclass(frozen=True)
class VssSettings:
    """The experimenter's run-time settings (DBC ``VssSetting``). Ranges here are the ones the
    law accepts at run time; a value outside is rejected with ``REJECTED_RANGE``."""

    cap: float = field(default=0.45, metadata={
        "ge": 0.05, "le": 10.0, "unit": "rad/s^2/g",
        "doc": "control anticipation parameter of the pitch reference model (eq. 15)"})
    zeta_q: float = field(default=0.5, metadata={
        "ge": 0.05, "le": 2.0, "doc": "short-period damping of the pitch reference model"})
    omega_p_rad_s: float = field(default=1.35, metadata={
        "ge": 0.3, "le": 10.0, "unit": "rad/s", "doc": "roll reference model frequency (eq. 17)"})
    zeta_p: float = field(default=1.0, metadata={"ge": 0.1, "le": 2.0, "doc": "its damping"})
    stick_gain_pitch: float = field(default=0.0125, metadata={
        "ge": 0.0, "le": 0.1, "unit": "rad/stick",
        "doc": "Kq: equivalent nose-up elevator per force unit of pitch stick force (per unit "
               "normalised stick with stick.feel travel) (paper)"})
    stick_gain_roll: float = field(default=0.65, metadata={
        "ge": 0.0, "le": 3.0, "unit": "rad/s/stick",
        "doc": "Kp: roll-rate request per force unit of roll stick force (per unit normalised "
               "stick with stick.feel travel) (paper)"})
    stick_delay_s: float = field(default=0.0, metadata={
        "ge": 0.0, "le": 1.0, "unit": "s", "doc": "pure delay on the stick (rounded to samples)"})
    pch: bool = field(default=True, metadata={"doc": "pseudo-control hedging on (paper: always on)"})
    capr_mode: bool = field(default=False, metadata={
        "doc": "CAPR: the reference model alone (driven by the stick, unhedged) is the output; "
               "surface increments are zero"})


@dataclass(frozen=True)
class LinearGains:
    """Linear outer-loop controller (eq. 18-20), paper Table 1."""

    k_phi: float = 5.51
    k_phi_i: float = 1.34
    k_phi_dot: float = 4.80
    k_phi_ddot: float = 1.05
    k_theta: float = 7.76
    k_theta_i: float = 0.50
    k_theta_dot: float = 4.80
    k_theta_ddot: float = 0.70
    k_r: float = 1.62


@dataclass(frozen=True)
class SideslipGains:
    """Sideslip controller (eq. 12, after Grondman et al. 2018)."""

    k_beta: float = field(default=1.93, metadata={"ge": 0, "unit": "1/s"})
    k_beta_i: float = field(default=0.977, metadata={"ge": 0, "unit": "1/s^2"})


#: force-feel presets (assumptions; docs/control.md): the simulator's sidestick and the aircraft's
#: column and wheel, each per axis (travel in deg, breakout N, gradient N/deg)
STICK_DEVICES = {
    "sidestick": {"pitch_full_travel": 20.0, "pitch_breakout_n": 1.0, "pitch_gradient_n": 1.0,
                  "roll_full_travel": 20.0, "roll_breakout_n": 1.0, "roll_gradient_n": 0.75},
    "column_wheel": {"pitch_full_travel": 15.0, "pitch_breakout_n": 9.0, "pitch_gradient_n": 9.0,
                     "roll_full_travel": 30.0, "roll_breakout_n": 4.5, "roll_gradient_n": 1.5},
}


@dataclass(frozen=True)
class StickParams:
    """The evaluation pilot's stick: unit, travel, force feel, hands-on gating, delay buffer.

    Force feel per axis (``feel: force``): no deflection below the breakout force, then the
    gradient, up to the stop at full travel; the stick force at a deflection ``x`` is
    ``sign(x) (breakout + gradient |x|)``, and the paper's gains act on the force beyond the
    breakout, ``gradient * x``, per ``force_unit_n`` (the command starts where the stick leaves
    centre). Defaults are the simulator's sidestick (:data:`STICK_DEVICES`, assumptions).
    """

    unit: str = field(default="deg", metadata={
        "choices": ("deg", "rad", "normalised"),
        "doc": "unit of the stick deflection the law receives (the DBC Stick frame carries deg)"})
    feel: str = field(default="force", metadata={
        "choices": ("force", "travel"),
        "doc": "force: the gains are per force_unit_n of stick force (the paper: command input per "
               "stick force); travel: per unit of deflection normalised to full travel"})
    pitch_full_travel: float = field(default=20.0, metadata={
        "gt": 0, "doc": "full aft (= full forward) pitch stick travel to the stop in `unit` "
                        "(assumption: 20 deg, sidestick)"})
    roll_full_travel: float = field(default=20.0, metadata={
        "gt": 0, "doc": "full right (= full left) roll stick travel to the stop in `unit` "
                        "(assumption: 20 deg, sidestick)"})
    pitch_breakout_n: float = field(default=1.0, metadata={
        "ge": 0, "unit": "N", "doc": "pitch breakout force (assumption: sidestick 1 N)"})
    pitch_gradient_n: float = field(default=1.0, metadata={
        "gt": 0, "unit": "N per `unit`", "doc": "pitch force gradient beyond the breakout (assumption: "
                                                 "sidestick 1 N/deg, 21 N at the stop)"})
    pitch_force_unit_n: float = field(default=2.5, metadata={
        "gt": 0, "unit": "N",
        "doc": "pitch stick force of one unit of Kq (calibrated: the paper's trimmed CAP 0.9 run "
               "requests about 2.2 deg of elevator increment; docs/control.md)"})
    roll_breakout_n: float = field(default=1.0, metadata={
        "ge": 0, "unit": "N", "doc": "roll breakout force (assumption: sidestick 1 N)"})
    roll_gradient_n: float = field(default=0.75, metadata={
        "gt": 0, "unit": "N per `unit`", "doc": "roll force gradient beyond the breakout (assumption: "
                                                 "sidestick 0.75 N/deg, 16 N at the stop)"})
    roll_force_unit_n: Optional[float] = field(default=None, metadata={
        "gt": 0, "unit": "N",
        "doc": "roll stick force of one unit of Kp; null: the force beyond the breakout at the stop "
               "(full stick asks for Kp, 0.65 rad/s by default)"})
    requires_hands_on: bool = field(default=True, metadata={
        "doc": "ignore the stick while the hands-on sensor reads false (a released stick resting "
               "off centre commands nothing)"})
    max_delay_s: float = field(default=0.5, metadata={
        "ge": 0, "le": 5.0, "unit": "s", "doc": "size of the stick delay buffer"})

    def __post_init__(self) -> None:
        if self.unit == "normalised" and (self.pitch_full_travel != 1.0 or self.roll_full_travel != 1.0):
            raise ConfigError("pitch_full_travel", "expected 1.0 for a normalised stick, got "
                                                   f"{self.pitch_full_travel}/{self.roll_full_travel}")

    def stop_force_n(self, axis: str) -> float:
        """Stick force at the stop (full travel), N."""
        return (getattr(self, f"{axis}_breakout_n")
                + getattr(self, f"{axis}_gradient_n") * getattr(self, f"{axis}_full_travel"))

    def force_unit_n(self, axis: str) -> float:
        """Stick force (beyond the breakout) of one unit of the paper's gain on ``axis``, N."""
        unit = getattr(self, f"{axis}_force_unit_n")
        if unit is None:
            return getattr(self, f"{axis}_gradient_n") * getattr(self, f"{axis}_full_travel")
        return unit

    def shaping(self, axis: str) -> tuple[float, float]:
        """``(scale, travel)`` of the law's stick shaping on ``axis``: the paper's stick input is
        ``scale * x`` for a deflection ``x`` (in ``unit``) clipped to +-travel; ``feel: force``:
        gradient / force unit, ``feel: travel``: 1 / travel."""
        travel = getattr(self, f"{axis}_full_travel")
        if self.feel == "travel":
            return 1.0 / travel, travel
        return getattr(self, f"{axis}_gradient_n") / self.force_unit_n(axis), travel


@dataclass(frozen=True)
class ControlParams:
    """Everything the control law needs at init."""

    dt_s: float = field(default=0.001, metadata={
        "gt": 0, "le": 0.02, "unit": "s", "doc": "design sample time (paper: 1000 Hz)"})
    filters: FilterParams = field(default_factory=FilterParams)
    model: AircraftModelParams = field(default_factory=AircraftModelParams)
    indi: IndiParams = field(default_factory=IndiParams)
    reference: ReferenceParams = field(default_factory=ReferenceParams)
    settings: VssSettings = field(default_factory=VssSettings)
    gains: LinearGains = field(default_factory=LinearGains)
    sideslip: SideslipGains = field(default_factory=SideslipGains)
    stick: StickParams = field(default_factory=StickParams)

    def __post_init__(self) -> None:
        if self.settings.stick_delay_s > self.stick.max_delay_s:
            raise ConfigError("settings.stick_delay_s",
                              f"expected <= stick.max_delay_s ({self.stick.max_delay_s}), "
                              f"got {self.settings.stick_delay_s}")


@dataclass(frozen=True)
class TrimInfo:
    """The trim condition the law is initialised at.

    Attributes
    ----------
    tas_m_s : float
        True airspeed, m/s (the CAP model's ``V``, eq. 15).
    alt_m : float
        Pressure altitude, m.
    de_rad, da_rad, dr_rad : float
        Trim surface deflections, rad.
    theta_rad, alpha_rad : float
        Trim pitch attitude and angle of attack, rad.
    k_theta, t_theta2_s : float, optional
        ``K_theta`` (> 0, per rad of nose-up elevator) and ``T_theta2`` of the bare aircraft's
        pitch-rate LOES at this condition (see :func:`vsis_hil.control.design.trim_info_from_plant`).
        Used unless :class:`ReferenceParams` overrides them.
    """

    tas_m_s: float
    alt_m: float
    de_rad: float = 0.0
    da_rad: float = 0.0
    dr_rad: float = 0.0
    theta_rad: float = 0.0
    alpha_rad: float = 0.0
    k_theta: Optional[float] = None
    t_theta2_s: Optional[float] = None
