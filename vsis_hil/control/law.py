"""The VSS control law as one pure step: sensors, stick and servo status in, surface commands out.

Stages of one 1 kHz step (paper section III; the numbers are the stages in :func:`law_step`):

1. **Condition** the sensors: first-order low passes on rates, attitude, air data and lateral load
   factor; one second-order low pass (20 rad/s, zeta 1) on the angular accelerations *and* the
   measured surface deflections, so ``omega_dot_0`` and ``delta_0`` are equally delayed.
2. **Allocation** at the measured dynamic pressure (inverse cached, recomputed past a threshold).
3. **Stick** shaping: normalise, gate by hands-on, delay, scale by Kq / Kp: the requested input.
4. **Hedge** (eq. 13): ``nu_h`` from the previous command and the achieved deflection.
5. **Reference models** (eq. 14-17) advanced with the requested input and the hedge; while the
   servos are not active they track the aircraft instead (bumpless engage).
6. **Sideslip controller** (eq. 12): the yaw-rate demand ``r_mod``.
7. **Linear controller** (eq. 18-20): virtual control ``nu`` in Euler accelerations and body yaw
   acceleration, mapped to body accelerations.
8. **INDI** (eq. 11): ``u = Mc^-1 J (nu - omega_dot_0) + delta_0``; when not engaged the command is
   the measured surface position (zero increment), and at engage it fades into the INDI command.
9. **Integrators** advance unless not engaged or their actuator is saturated (anti-windup).

:class:`ControlLaw` wraps the pure :func:`law_step` with its coefficients and state, the run-time
settings (stage / commit, applied bumplessly at the next step) and reset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, NamedTuple

import numpy as np

from vsis_hil.control import indi, reference
from vsis_hil.control.filters import DiscreteFilter, low_pass_1, low_pass_2
from vsis_hil.control.indi import Allocation, allocation
from vsis_hil.control.model import AircraftModel, isa_density
from vsis_hil.control.outer import (body_accel_from_euler, euler_accels, euler_rates, hedge_to_euler,
                                    wrap_pi, yaw_rate_demand)
from vsis_hil.control.params import ControlParams, TrimInfo, VssSettings
from vsis_hil.control.reference import RateModel
from vsis_hil.control.settings import SettingAnswer, SettingsBuffer
from vsis_hil.errors import ConfigError

__all__ = ["LawInputs", "SurfaceCommands", "LawCoefficients", "LawState", "ControlLaw",
           "design_coefficients", "initial_state", "law_step", "stick_requests", "rebase_references", "SENSOR_NAMES"]

#: sensor readings the law consumes (the plant's and the DBC's Python names)
SENSOR_NAMES = ("p_rad_s", "q_rad_s", "r_rad_s", "p_dot_rad_s2", "q_dot_rad_s2", "r_dot_rad_s2",
                "phi_rad", "theta_rad", "psi_rad", "tas_m_s", "alpha_rad", "beta_rad", "ias_m_s",
                "alt_m", "roc_m_s", "nx_g", "ny_g", "nz_g")


@dataclass(frozen=True, slots=True)
class LawInputs:
    """Everything the law reads in one step.

    Sensor readings carry the plant's names and units. ``stick_pitch`` (positive aft) and
    ``stick_roll`` (positive right) are in :attr:`StickParams.unit` (deg by default, as on the bus).
    ``de_rad, da_rad, dr_rad`` are the achieved surface deflections the servos report (positive
    trailing edge down / right aileron down / trailing edge left, as the plant). ``servo_active`` is
    true while the experimental FBW drives the surfaces (both pitch and roll axes active); ``sat_*``
    are the servos' saturation flags.
    """

    p_rad_s: float = 0.0
    q_rad_s: float = 0.0
    r_rad_s: float = 0.0
    p_dot_rad_s2: float = 0.0
    q_dot_rad_s2: float = 0.0
    r_dot_rad_s2: float = 0.0
    phi_rad: float = 0.0
    theta_rad: float = 0.0
    psi_rad: float = 0.0
    tas_m_s: float = 100.0
    alpha_rad: float = 0.0
    beta_rad: float = 0.0
    ias_m_s: float = 100.0
    alt_m: float = 0.0
    roc_m_s: float = 0.0
    nx_g: float = 0.0
    ny_g: float = 0.0
    nz_g: float = 1.0
    stick_pitch: float = 0.0
    stick_roll: float = 0.0
    hands_on: bool = False
    de_rad: float = 0.0
    da_rad: float = 0.0
    dr_rad: float = 0.0
    servo_active: bool = False
    sat_de: bool = False
    sat_da: bool = False
    sat_dr: bool = False
    beta_cmd_rad: float = 0.0

    @classmethod
    def from_readings(cls, readings: Mapping[str, float] | Any, **others: Any) -> "LawInputs":
        """Build from sensor readings (a mapping, or an object with the names as attributes)."""
        if isinstance(readings, Mapping):
            values = {n: float(readings[n]) for n in SENSOR_NAMES if n in readings}
        else:
            values = {n: float(getattr(readings, n)) for n in SENSOR_NAMES if hasattr(readings, n)}
        values.update(others)
        return cls(**values)


class SurfaceCommands(NamedTuple):
    """Surface deflection commands, rad (DBC ``SurfaceCmd``)."""

    de_cmd_rad: float
    da_cmd_rad: float
    dr_cmd_rad: float


@dataclass(frozen=True, eq=False)
class LawCoefficients:
    """Everything precomputed from parameters, trim and the current settings."""

    params: ControlParams
    settings: VssSettings
    trim: TrimInfo
    model: AircraftModel
    lp1: DiscreteFilter
    lp2: DiscreteFilter
    pitch: RateModel
    roll: RateModel
    k_theta: float
    t_theta2_s: float
    delay_samples: int
    buffer_len: int
    pitch_scale: float
    roll_scale: float
    mc_per_qbar: tuple


class LawState(NamedTuple):
    """The law's explicit state between steps (treat as immutable)."""

    f1: tuple               # first-order filter state
    f2: tuple               # second-order filter state
    pitch: tuple            # pitch reference model (theta, theta_dot, x2)
    roll: tuple             # roll reference model (phi, phi_dot, x2)
    int_theta: float        # integral of theta_ref - theta, rad s
    int_phi: float          # integral of phi_ref - phi, rad s
    int_beta: float         # integral of beta_cmd - beta, rad s
    u_prev: tuple           # previous command (da, de, dr), rad
    u_hist: tuple           # commands in flight (oldest first), the actuator model's delay line
    u_model: tuple          # actuator model output: the deflection expected from the commands, rad
    alloc: Allocation
    stick_buf: np.ndarray   # (buffer_len, 2) normalised stick history
    stick_idx: int          # next write position in stick_buf
    engaged: bool           # engaged at the previous step
    u_req: tuple            # (pitch, roll) requested input of the previous step
    h_euler: tuple          # (theta_ddot_h, phi_ddot_h) hedge of the previous step
    fade: float             # engage fade-in factor of the previous step, 0 .. 1


# filter channel layout
_LP1_NAMES = ("p_rad_s", "q_rad_s", "r_rad_s", "phi_rad", "theta_rad", "tas_m_s", "alpha_rad",
              "beta_rad", "alt_m", "ny_g")


def _resolve_pitch_loes(params: ControlParams, trim: TrimInfo) -> tuple[float, float]:
    k = params.reference.k_theta if params.reference.k_theta is not None else trim.k_theta
    t2 = params.reference.t_theta2_s if params.reference.t_theta2_s is not None else trim.t_theta2_s
    if k is None or t2 is None:
        raise ConfigError("reference.k_theta",
                          "expected K_theta and T_theta2 from the trim's LOES fit "
                          "(vsis_hil.control.design.trim_info_from_plant) or set in the parameters, got none")
    if not (k > 0 and t2 > 0):
        raise ConfigError("reference.k_theta", f"expected K_theta > 0 (nose-up convention) and "
                                               f"T_theta2 > 0, got {k!r}, {t2!r}")
    return float(k), float(t2)


def design_coefficients(params: ControlParams, trim: TrimInfo, settings: VssSettings | None = None
                        ) -> LawCoefficients:
    """Precompute filters, reference models, allocation model and stick scaling."""
    settings = params.settings if settings is None else settings
    dt = params.dt_s
    fp = params.filters
    cut = {"p_rad_s": fp.rate_cutoff_rad_s, "q_rad_s": fp.rate_cutoff_rad_s, "r_rad_s": fp.rate_cutoff_rad_s,
           "phi_rad": fp.rate_cutoff_rad_s, "theta_rad": fp.rate_cutoff_rad_s,
           "tas_m_s": fp.air_data_cutoff_rad_s, "alpha_rad": fp.air_data_cutoff_rad_s,
           "beta_rad": fp.air_data_cutoff_rad_s, "alt_m": fp.air_data_cutoff_rad_s,
           "ny_g": fp.load_factor_cutoff_rad_s}
    try:
        lp1 = low_pass_1([cut[n] for n in _LP1_NAMES], dt)
        lp2 = low_pass_2(fp.accel_omega_rad_s, fp.accel_zeta, dt, n_channels=6)
    except ValueError as err:
        raise ConfigError("filters", str(err)) from None
    k_theta, t2 = _resolve_pitch_loes(params, trim)
    if not trim.tas_m_s > 0:
        raise ConfigError("trim.tas_m_s", f"expected > 0, got {trim.tas_m_s!r}")
    pitch = reference.cap_model(settings.cap, settings.zeta_q, k_theta, t2, trim.tas_m_s, dt,
                                params.reference.g_m_s2)
    roll = reference.roll_model(settings.omega_p_rad_s, settings.zeta_p, dt)
    sp = params.stick
    if settings.stick_delay_s > sp.max_delay_s:
        raise ConfigError("stick_delay_s", f"expected <= stick.max_delay_s ({sp.max_delay_s}), "
                                           f"got {settings.stick_delay_s}")
    model = AircraftModel.from_params(params.model)
    m = model.mc_per_qbar
    return LawCoefficients(
        params=params, settings=settings, trim=trim, model=model, lp1=lp1, lp2=lp2, pitch=pitch,
        roll=roll, k_theta=k_theta, t_theta2_s=t2,
        delay_samples=int(round(settings.stick_delay_s / dt)),
        buffer_len=int(round(sp.max_delay_s / dt)) + 1,
        pitch_scale=1.0 / sp.pitch_full_travel, roll_scale=1.0 / sp.roll_full_travel,
        mc_per_qbar=(float(m[0, 0]), float(m[0, 2]), float(m[1, 1]), float(m[2, 0]), float(m[2, 2])))


def _measured_euler(x: LawInputs) -> tuple[float, float]:
    sphi, cphi = math.sin(x.phi_rad), math.cos(x.phi_rad)
    return euler_rates(x.p_rad_s, x.q_rad_s, x.r_rad_s, sphi, cphi, math.tan(x.theta_rad))


def _delay_line(params: ControlParams, u: tuple) -> tuple:
    n = int(round(params.indi.pch_delay_s / params.dt_s))
    return (u,) * n


def _actuator_model(params: ControlParams, s: "LawState", cmd: tuple, measured: tuple, engaged: bool,
                    dt: float) -> tuple[tuple, tuple]:
    """Advance the PCH actuator model one step: delay line, then first-order lag.

    Not engaged, the model follows the measured surfaces so the hedge starts from zero.
    """
    if not engaged:
        return _delay_line(params, measured), measured
    hist = s.u_hist
    if hist:
        delayed, hist = hist[0], hist[1:] + (cmd,)
    else:
        delayed = cmd
    tau = params.indi.pch_actuator_tau_s
    if tau <= 0.0:
        return hist, delayed
    a = math.exp(-dt / tau)
    m = s.u_model
    return hist, (a * m[0] + (1 - a) * delayed[0], a * m[1] + (1 - a) * delayed[1], a * m[2] + (1 - a) * delayed[2])


def initial_state(c: LawCoefficients, x: LawInputs) -> LawState:
    """State at a steady condition given by the measurement ``x`` (filters settled, reference
    models tracking the measured attitude and rates, integrators zero, increments zero)."""
    lp1_in = np.array([getattr(x, n) for n in _LP1_NAMES], dtype=float)
    lp2_in = np.array([x.p_dot_rad_s2, x.q_dot_rad_s2, x.r_dot_rad_s2, x.da_rad, x.de_rad, x.dr_rad])
    phi_dot, theta_dot = _measured_euler(x)
    qbar = max(0.5 * isa_density(x.alt_m) * x.tas_m_s ** 2, c.params.indi.qbar_min_pa)
    return LawState(
        f1=c.lp1.init(lp1_in), f2=c.lp2.init(lp2_in),
        pitch=reference.track(c.pitch, x.theta_rad, theta_dot, 0.0, 0.0),
        roll=reference.track(c.roll, x.phi_rad, phi_dot, 0.0, 0.0),
        int_theta=0.0, int_phi=0.0, int_beta=0.0,
        u_prev=(x.da_rad, x.de_rad, x.dr_rad),
        u_hist=_delay_line(c.params, (x.da_rad, x.de_rad, x.dr_rad)),
        u_model=(x.da_rad, x.de_rad, x.dr_rad),
        alloc=allocation(c.model, qbar, c.params.indi.rudder_servo),
        stick_buf=np.zeros((c.buffer_len, 2)), stick_idx=0, engaged=False,
        u_req=(0.0, 0.0), h_euler=(0.0, 0.0), fade=0.0)


def stick_requests(c: LawCoefficients, buf: np.ndarray, idx: int, stick_pitch: float,
                   stick_roll: float, hands_on: bool) -> tuple[float, float, np.ndarray, int, float, float]:
    """Stick shaping: normalise to full travel (clipped to +-1), gate by hands-on, delay.

    Returns ``(pitch, roll)`` delayed normalised stick, the new delay buffer and write index (the
    inputs are not modified) and the undelayed normalised stick.
    """
    if hands_on or not c.params.stick.requires_hands_on:
        sp = stick_pitch * c.pitch_scale
        sr = stick_roll * c.roll_scale
        sp = 1.0 if sp > 1.0 else (-1.0 if sp < -1.0 else sp)
        sr = 1.0 if sr > 1.0 else (-1.0 if sr < -1.0 else sr)
    else:
        sp = sr = 0.0
    buf = buf.copy()
    n = c.buffer_len
    buf[idx, 0] = sp
    buf[idx, 1] = sr
    if c.delay_samples:
        j = (idx - c.delay_samples) % n
        sp_d, sr_d = float(buf[j, 0]), float(buf[j, 1])
    else:
        sp_d, sr_d = sp, sr
    return sp_d, sr_d, buf, (idx + 1) % n, sp, sr


def law_step(c: LawCoefficients, s: LawState, x: LawInputs, dt: float
             ) -> tuple[SurfaceCommands, LawState, dict[str, Any]]:
    """One step of the control law; pure (``s`` is not modified).

    Parameters
    ----------
    c : LawCoefficients
    s : LawState
    x : LawInputs
    dt : float
        Time since the previous step, s: integrates the linear controller's and the sideslip
        controller's integrators. Filters and reference models run on their design sample time
        ``c.params.dt_s`` (the 1 kHz loop's nominal period).

    Returns
    -------
    commands : SurfaceCommands
    state : LawState
    diagnostics : dict
        Plain floats and bools: ``nu_*`` (virtual control, body, rad/s^2), ``nu_h_*`` (hedge),
        reference attitude / rate / acceleration, ``r_mod``, requested input ``u_req_*`` and the
        normalised stick, dynamic pressure and ``Mc`` entries, requested increment ``du_*``,
        commanded vs achieved deflection, the integrators, and the flags.
    """
    prm = c.params
    st = c.settings
    # 1. conditioning: one second-order filter for angular accelerations and deflections (sync)
    y1, f1 = c.lp1.step(s.f1, np.array((x.p_rad_s, x.q_rad_s, x.r_rad_s, x.phi_rad, x.theta_rad,
                                        x.tas_m_s, x.alpha_rad, x.beta_rad, x.alt_m, x.ny_g)))
    y2, f2 = c.lp2.step(s.f2, np.array((x.p_dot_rad_s2, x.q_dot_rad_s2, x.r_dot_rad_s2,
                                        x.da_rad, x.de_rad, x.dr_rad)))
    p, q, r, phi, theta, tas, alpha, beta, alt, ny = y1.tolist()
    pd0, qd0, rd0, da0, de0, dr0 = y2.tolist()
    sphi, cphi = math.sin(phi), math.cos(phi)
    ctheta = math.cos(theta)
    ttheta = math.sin(theta) / ctheta
    phi_dot, theta_dot = euler_rates(p, q, r, sphi, cphi, ttheta)

    # 2. allocation at the measured dynamic pressure
    qbar = 0.5 * isa_density(alt) * tas * tas
    if qbar < prm.indi.qbar_min_pa:
        qbar = prm.indi.qbar_min_pa
    alloc = s.alloc
    if abs(qbar - alloc.qbar_pa) > prm.indi.qbar_threshold_rel * alloc.qbar_pa:
        alloc = allocation(c.model, qbar, prm.indi.rudder_servo)

    # 3. stick: requested input (eq. 14 and 16 inputs)
    sp, sr, buf, idx, sp_now, sr_now = stick_requests(c, s.stick_buf, s.stick_idx, x.stick_pitch,
                                                      x.stick_roll, x.hands_on)
    u_q = st.stick_gain_pitch * sp
    u_p = st.stick_gain_roll * sr

    engaged = x.servo_active and not st.capr_mode
    free_reference = engaged or st.capr_mode

    # 4. pseudo-control hedging (eq. 13): the deflection the commands should have produced by now
    #    (actuator model: transport delay and the servo's nominal lag) vs the achieved deflection.
    #    Comparing the raw previous command instead closes a one-tick loop through the hedge and the
    #    acceleration feed-forward whose gain is K_ddot: with K_phi_ddot = 1.05 and any actuator lag
    #    the command then oscillates at the Nyquist frequency and diverges. Computed whenever the
    #    previous command went to active servos, applied only with PCH on (a switch of PCH is then
    #    rebased with the hedge it removes or adds)
    if engaged and s.engaged:
        ua, ue, ur = s.u_model
        ph, qh, rh = indi.hedge(alloc, ua - x.da_rad, ue - x.de_rad, ur - x.dr_rad)
        phi_hc, theta_hc = hedge_to_euler(ph, qh, rh, sphi, cphi, ttheta)
    else:
        ph = qh = rh = 0.0
        phi_hc = theta_hc = 0.0
    if st.pch:
        phi_h, theta_h = phi_hc, theta_hc
    else:
        phi_h = theta_h = 0.0

    # 5. reference models; tracking the aircraft while not engaged, and re-tracking at the engage
    #    edge so a switch from CAPR (whose reference ran free) to FULL starts from the aircraft
    pitch_state, roll_state = s.pitch, s.roll
    if not free_reference or (engaged and not s.engaged):
        phi_dd_m, theta_dd_m = euler_accels(pd0, qd0, rd0, q, r, sphi, cphi, ttheta, ctheta, phi_dot, theta_dot)
        pitch_state = reference.track(c.pitch, theta, theta_dot, theta_dd_m, u_q, theta_h)
        roll_state = reference.track(c.roll, phi, phi_dot, phi_dd_m, u_p, phi_h)
    (theta_ref, theta_dot_ref, theta_dd_ref), pitch_next = c.pitch.step(pitch_state, u_q, theta_h)
    (phi_ref, phi_dot_ref, phi_dd_ref), roll_next = c.roll.step(roll_state, u_p, phi_h)

    # 6. sideslip controller (eq. 12)
    sb = prm.sideslip
    beta_err = x.beta_cmd_rad - beta
    r_mod = yaw_rate_demand(sb.k_beta, sb.k_beta_i, beta_err, s.int_beta, p, tas, alpha, beta, ny,
                            sphi, ctheta, prm.reference.g_m_s2)

    # 7. linear controller (eq. 18-20) and the Euler-to-body mapping
    g = prm.gains
    e_phi = wrap_pi(phi_ref - phi)
    e_theta = theta_ref - theta
    nu_phi = (g.k_phi * e_phi + g.k_phi_i * s.int_phi + g.k_phi_dot * (phi_dot_ref - phi_dot)
              + g.k_phi_ddot * phi_dd_ref)
    nu_theta = (g.k_theta * e_theta + g.k_theta_i * s.int_theta + g.k_theta_dot * (theta_dot_ref - theta_dot)
                + g.k_theta_ddot * theta_dd_ref)
    nu_r = g.k_r * (r_mod - r)
    # without a rudder the yaw acceleration is the airframe's: map with the measured one
    nu_p, nu_q, _ = body_accel_from_euler(nu_phi, nu_theta, nu_r if alloc.three_axis else rd0, q, r,
                                          sphi, cphi, ttheta, ctheta, phi_dot, theta_dot,
                                          prm.indi.euler_cos_min)

    # 8. INDI (eq. 11); not engaged, the command follows the measured surfaces (zero increment),
    #    and at engage it fades from them to the INDI command
    du_a, du_e, du_r = indi.increment(alloc, nu_p - pd0, nu_q - qd0, nu_r - rd0)
    if engaged:
        t_fade = prm.indi.engage_fade_s
        fade = 1.0 if t_fade <= 0.0 else min(1.0, s.fade + dt / t_fade)
        req_r = dr0 + du_r if alloc.three_axis else dr0
        if fade < 1.0:
            cmd_a = x.da_rad + fade * (da0 + du_a - x.da_rad)
            cmd_e = x.de_rad + fade * (de0 + du_e - x.de_rad)
            cmd_r = x.dr_rad + fade * (req_r - x.dr_rad)
        else:
            cmd_a, cmd_e, cmd_r = da0 + du_a, de0 + du_e, req_r
    else:
        fade = 0.0
        cmd_a, cmd_e, cmd_r = x.da_rad, x.de_rad, x.dr_rad

    # 9. integrators with anti-windup (frozen while not engaged or their actuator saturates)
    if engaged:
        int_theta = s.int_theta if x.sat_de else s.int_theta + e_theta * dt
        int_phi = s.int_phi if x.sat_da else s.int_phi + e_phi * dt
        int_beta = s.int_beta if (x.sat_dr or not alloc.three_axis) else s.int_beta + beta_err * dt
    else:
        int_theta = int_phi = int_beta = 0.0

    u_hist, u_model = _actuator_model(prm, s, (cmd_a, cmd_e, cmd_r), (x.da_rad, x.de_rad, x.dr_rad),
                                      engaged, dt)
    state = LawState(f1=f1, f2=f2, pitch=pitch_next, roll=roll_next, int_theta=int_theta,
                     int_phi=int_phi, int_beta=int_beta, u_prev=(cmd_a, cmd_e, cmd_r),
                     u_hist=u_hist, u_model=u_model, alloc=alloc,
                     stick_buf=buf, stick_idx=idx, engaged=engaged, u_req=(u_q, u_p),
                     h_euler=(theta_hc, phi_hc), fade=fade)
    mq = alloc.qbar_pa
    m = c.mc_per_qbar
    diag = {
        "engaged": engaged, "capr_mode": st.capr_mode, "pch": st.pch, "engage_fade": fade,
        "nu_p": nu_p, "nu_q": nu_q, "nu_r": nu_r, "nu_phi": nu_phi, "nu_theta": nu_theta,
        "nu_h_p": ph, "nu_h_q": qh, "nu_h_r": rh,
        "theta_ref_rad": theta_ref, "theta_dot_ref_rad_s": theta_dot_ref, "theta_ddot_ref_rad_s2": theta_dd_ref,
        "phi_ref_rad": phi_ref, "phi_dot_ref_rad_s": phi_dot_ref, "phi_ddot_ref_rad_s2": phi_dd_ref,
        "r_mod_rad_s": r_mod, "theta_dot_rad_s": theta_dot, "phi_dot_rad_s": phi_dot,
        "stick_pitch_norm": sp_now, "stick_roll_norm": sr_now, "u_req_q_rad": u_q, "u_req_p_rad_s": u_p,
        "qbar_pa": qbar, "qbar_alloc_pa": mq,
        "mc_l_da": mq * m[0], "mc_l_dr": mq * m[1], "mc_m_de": mq * m[2], "mc_n_da": mq * m[3],
        "mc_n_dr": mq * m[4],
        "p_dot0": pd0, "q_dot0": qd0, "r_dot0": rd0, "da0_rad": da0, "de0_rad": de0, "dr0_rad": dr0,
        "du_a_rad": du_a, "du_e_rad": du_e, "du_r_rad": du_r,
        "da_req_rad": da0 + du_a, "de_req_rad": de0 + du_e, "dr_req_rad": dr0 + du_r,
        "da_ach_rad": x.da_rad, "de_ach_rad": x.de_rad, "dr_ach_rad": x.dr_rad,
        "int_theta": int_theta, "int_phi": int_phi, "int_beta": int_beta,
    }
    return SurfaceCommands(cmd_e, cmd_a, cmd_r), state, diag


class ControlLaw:
    """The VSS control law with its state: init, reset, step, and run-time settings.

    Parameters
    ----------
    params : ControlParams, optional
        Default :class:`ControlParams()`.
    trim_info : TrimInfo, optional
        The trim condition; required before :meth:`reset` / :meth:`step` (``init`` can be called
        later).

    Examples
    --------
    >>> law = ControlLaw(ControlParams(), TrimInfo(tas_m_s=110, alt_m=4000, k_theta=9.0, t_theta2_s=1.0))
    >>> law.reset(LawInputs(tas_m_s=110, alt_m=4000))
    >>> cmd, diag = law.step(LawInputs(tas_m_s=110, alt_m=4000), 0.001)
    """

    def __init__(self, params: ControlParams | None = None, trim_info: TrimInfo | None = None) -> None:
        self._coeffs: LawCoefficients | None = None
        self._state: LawState | None = None
        self._pending: LawCoefficients | None = None
        self._buffer: SettingsBuffer | None = None
        if trim_info is not None:
            self.init(params or ControlParams(), trim_info)
        else:
            self._params = params or ControlParams()

    # -- lifecycle -------------------------------------------------------------------------------
    def init(self, params: ControlParams, trim_info: TrimInfo) -> None:
        """Precompute every coefficient for ``params`` at ``trim_info``; state is set by :meth:`reset`."""
        self._params = params
        self._coeffs = design_coefficients(params, trim_info)
        self._pending = None
        self._buffer = SettingsBuffer(params.settings, validate=self._validate_settings)
        self._state = None

    def reset(self, measured: LawInputs) -> None:
        """(Re)start from a steady condition at ``measured``: filters settled on it, references on
        the measured attitude and rates, integrators zero, commands equal to the measured
        deflections. Engaging needs no reset: the law tracks the aircraft while not active."""
        c = self._require()
        if self._pending is not None:
            self._coeffs, self._pending = self._pending, None
            c = self._coeffs
        self._state = initial_state(c, measured)

    def step(self, inputs: LawInputs, dt: float) -> tuple[SurfaceCommands, dict[str, Any]]:
        """One control step; applies committed settings bumplessly first."""
        c = self._require()
        if self._state is None:
            self.reset(inputs)
            c = self._coeffs
        applied = False
        if self._pending is not None:
            new = self._pending
            st = self._state
            pitch, roll = rebase_references(c, new, st.pitch, st.roll, st.stick_buf, st.stick_idx,
                                            st.h_euler, inputs.stick_pitch, inputs.stick_roll,
                                            inputs.hands_on)
            self._state = st._replace(pitch=pitch, roll=roll)
            self._coeffs, self._pending = new, None
            c = new
            applied = True
        cmd, self._state, diag = law_step(c, self._state, inputs, dt)
        diag["settings_applied"] = applied
        return cmd, diag

    # -- settings --------------------------------------------------------------------------------
    @property
    def settings(self) -> VssSettings:
        """The settings in force (or committed, to be applied at the next step)."""
        self._require()
        return (self._pending or self._coeffs).settings

    @property
    def coefficients(self) -> LawCoefficients:
        return self._require()

    @property
    def state(self) -> LawState | None:
        return self._state

    def stage(self, key: str | int, value: Any) -> SettingAnswer:
        """Stage one setting (DBC name such as ``"CAP"``, DBC id, or field name); range checked."""
        self._require()
        return self._buffer.stage(key, value)

    def commit(self) -> SettingAnswer:
        """Apply every staged setting at the next step, or none (answer says which and why)."""
        self._require()
        answer, new = self._buffer.commit()
        if new is not None:
            base = self._pending or self._coeffs
            self._pending = design_coefficients(base.params, base.trim, new)
        return answer

    def apply_settings(self, **values: Any) -> SettingAnswer:
        """Stage ``values`` by field name and commit; the first rejection aborts (nothing applied)."""
        self._require()
        self._buffer.clear()
        for k, v in values.items():
            answer = self._buffer.stage(k, v)
            if not answer.ok:
                self._buffer.clear()
                return answer
        return self.commit()

    # -- internals -------------------------------------------------------------------------------
    def _validate_settings(self, new: VssSettings) -> None:
        base = self._pending or self._coeffs
        design_coefficients(base.params, base.trim, new)

    def _require(self) -> LawCoefficients:
        if self._coeffs is None:
            raise ConfigError("trim_info", "expected init(params, trim_info) before use, got no trim")
        return self._coeffs


def rebase_references(old: LawCoefficients, new: LawCoefficients, pitch: tuple, roll: tuple,
                      stick_buf: np.ndarray, stick_idx: int, h_euler: tuple, stick_pitch: float,
                      stick_roll: float, hands_on: bool) -> tuple[tuple, tuple]:
    """Bumpless switch of settings: reference attitude, rate and acceleration stay continuous.

    The requested input and the hedge under the new settings can differ from the old (stick gain,
    stick delay, PCH switch), and the reference models' coefficients change; the hidden states are
    moved so both models' outputs at this sample equal what the old settings would have given.
    ``h_euler`` is the (pitch, roll) hedge of the previous sample, applied or not by each setting's
    PCH switch. Returns the new ``(pitch, roll)`` reference states.
    """
    sp_o, sr_o, *_ = stick_requests(old, stick_buf, stick_idx, stick_pitch, stick_roll, hands_on)
    sp_n, sr_n, *_ = stick_requests(new, stick_buf, stick_idx, stick_pitch, stick_roll, hands_on)
    th_h, ph_h = h_euler
    on_o, on_n = old.settings.pch, new.settings.pch
    pitch = reference.rebase(old.pitch, new.pitch, pitch, old.settings.stick_gain_pitch * sp_o,
                             new.settings.stick_gain_pitch * sp_n, th_h if on_o else 0.0,
                             th_h if on_n else 0.0)
    roll = reference.rebase(old.roll, new.roll, roll, old.settings.stick_gain_roll * sr_o,
                            new.settings.stick_gain_roll * sr_n, ph_h if on_o else 0.0,
                            ph_h if on_n else 0.0)
    return pitch, roll
