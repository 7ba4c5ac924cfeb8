"""The VSS control law as one pure step: sensors, stick and servo status in, surface commands out.

Stages of one 1 kHz step (paper section III; the numbers are the stages in :func:`law_step`):

1. **Condition** the sensors: first-order low passes on rates, attitude, air data and lateral load
   factor; one second-order low pass (20 rad/s, zeta 1) on the angular accelerations *and* the
   measured surface deflections, so ``omega_dot_0`` and ``delta_0`` are equally delayed.
2. **Allocation** at the measured dynamic pressure (inverse cached, recomputed past a threshold).
3. **Stick** shaping: normalise, gate by hands-on, delay, scale by Kq / Kp: the requested input.
4. **Hedge** (eq. 13): ``nu_h`` from the previous command and the achieved deflection.
5. **Reference models** (eq. 14-17) advanced with the requested input and the hedge, which enters
   their states and, unless ``indi.pch_feedforward`` makes it unhedged (eq. 13's form), the
   acceleration fed forward; while the servos are not active they track the aircraft instead
   (bumpless engage).
6. **Sideslip controller** (eq. 12): the yaw-rate demand ``r_mod``.
7. **Linear controller** (eq. 18-20): virtual control ``nu`` in Euler accelerations and body yaw
   acceleration, mapped to body accelerations.
8. **INDI** (eq. 11): ``u = Mc^-1 J (nu - omega_dot_0) + delta_0``; when not engaged the command is
   the measured surface position (zero increment), and at engage it fades into the INDI command.
9. **Integrators** advance unless not engaged or their actuator is saturated (anti-windup).

The step is compiled: :func:`law_tick` is a numba kernel (``njit(cache=True)``) on float64 arrays:
the coefficients packed once per settings (:func:`pack_coefficients`, ``C_*`` offsets), the state
stepped in place (``S_*``), the inputs in a fixed order (:data:`INPUT_NAMES`, ``X_*``), commands and
diagnostics written into preallocated arrays (``O_*``, :data:`DIAG_NAMES`, ``D_*``). The scalar law
and the batch over runs (:func:`law_tick_batch`, a compiled loop over runs; :mod:`vsis_hil.hq.vlaw`) call
the same kernel. :func:`law_step` is the pure form on :class:`LawState` (it packs, ticks and
unpacks). :class:`ControlLaw` wraps the kernel with its coefficients and state, the run-time settings
(stage / commit, applied bumplessly at the next step; a commit repacks the coefficients) and reset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, NamedTuple

import numpy as np
from numba import njit

from vsis_hil.control import indi, reference
from vsis_hil.control.filters import DiscreteFilter, low_pass_1, low_pass_2, tdf2_step_1, tdf2_step_2
from vsis_hil.control.indi import Allocation, allocation, hedge_at, increment_at
from vsis_hil.control.model import AircraftModel, isa_density
from vsis_hil.control.outer import (body_accel_from_euler, euler_accels, euler_rates, hedge_to_euler,
                                    wrap_pi, yaw_rate_demand)
from vsis_hil.control.params import ControlParams, TrimInfo, VssSettings
from vsis_hil.control.reference import RateModel, rate_model_step, rate_model_track
from vsis_hil.control.settings import SettingAnswer, SettingsBuffer
from vsis_hil.errors import ConfigError

__all__ = ["LawInputs", "SurfaceCommands", "LawCoefficients", "LawState", "ControlLaw",
           "design_coefficients", "initial_state", "law_step", "stick_requests", "rebase_references", "SENSOR_NAMES",
           "law_tick", "law_tick_batch", "stick_shape", "pack_coefficients", "pack_state", "unpack_state",
           "state_arrays", "inputs_array", "inputs_from_array", "diagnostics_dict", "INPUT_NAMES", "DIAG_NAMES",
           "N_INPUTS", "N_DIAG", "N_OUTPUTS", "N_STATE", "N_COEFFS"]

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
    #: stick shaping (:meth:`StickParams.shaping`): the paper's stick input is ``scale * x`` of the
    #: deflection ``x`` clipped to +-travel
    pitch_travel: float = 1.0
    roll_travel: float = 1.0
    #: everything :func:`law_tick` reads, packed once (:func:`pack_coefficients`)
    packed: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "packed", pack_coefficients(self))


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
    ps, pt = sp.shaping("pitch")
    rs, rt = sp.shaping("roll")
    return LawCoefficients(
        params=params, settings=settings, trim=trim, model=model, lp1=lp1, lp2=lp2, pitch=pitch,
        roll=roll, k_theta=k_theta, t_theta2_s=t2,
        delay_samples=int(round(settings.stick_delay_s / dt)),
        buffer_len=int(round(sp.max_delay_s / dt)) + 1,
        pitch_scale=ps, roll_scale=rs, pitch_travel=pt, roll_travel=rt,
        mc_per_qbar=(float(m[0, 0]), float(m[0, 2]), float(m[1, 1]), float(m[2, 0]), float(m[2, 2])))


def _measured_euler(x: LawInputs) -> tuple[float, float]:
    sphi, cphi = math.sin(x.phi_rad), math.cos(x.phi_rad)
    return euler_rates(x.p_rad_s, x.q_rad_s, x.r_rad_s, sphi, cphi, math.tan(x.theta_rad))


def _delay_line(params: ControlParams, u: tuple) -> tuple:
    n = int(round(params.indi.pch_delay_s / params.dt_s))
    return (u,) * n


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
    buf = buf.copy()
    sp_d, sr_d, sp, sr = stick_shape(c.packed, buf, idx, stick_pitch, stick_roll, bool(hands_on))
    return float(sp_d), float(sr_d), buf, (idx + 1) % c.buffer_len, float(sp), float(sr)


# -- compiled tick: fixed array layouts -----------------------------------------------------------
#: the law's inputs as one float64 array (:func:`law_tick`'s ``x``), in this order; flags are 0.0 / 1.0
INPUT_NAMES = SENSOR_NAMES + ("stick_pitch", "stick_roll", "hands_on", "de_rad", "da_rad", "dr_rad",
                              "servo_active", "sat_de", "sat_da", "sat_dr", "beta_cmd_rad")
N_INPUTS = len(INPUT_NAMES)
X_P, X_Q, X_R, X_P_DOT, X_Q_DOT, X_R_DOT, X_PHI, X_THETA, X_PSI, X_TAS, X_ALPHA, X_BETA, X_IAS, X_ALT, \
    X_ROC, X_NX, X_NY, X_NZ, X_STICK_PITCH, X_STICK_ROLL, X_HANDS_ON, X_DE, X_DA, X_DR, X_SERVO_ACTIVE, \
    X_SAT_DE, X_SAT_DA, X_SAT_DR, X_BETA_CMD = range(N_INPUTS)
_INPUT_FLAGS = frozenset(("hands_on", "servo_active", "sat_de", "sat_da", "sat_dr"))

#: :func:`law_tick`'s ``out``: the surface commands, rad (:class:`SurfaceCommands` order)
N_OUTPUTS = 3
O_DE, O_DA, O_DR = range(N_OUTPUTS)

#: :func:`law_tick`'s ``diag``, in the order of :func:`law_step`'s diagnostics dictionary
DIAG_NAMES = ("engaged", "capr_mode", "pch", "engage_fade", "nu_p", "nu_q", "nu_r", "nu_phi", "nu_theta",
              "nu_h_p", "nu_h_q", "nu_h_r", "theta_ref_rad", "theta_dot_ref_rad_s", "theta_ddot_ref_rad_s2",
              "phi_ref_rad", "phi_dot_ref_rad_s", "phi_ddot_ref_rad_s2", "r_mod_rad_s", "theta_dot_rad_s",
              "phi_dot_rad_s", "stick_pitch_norm", "stick_roll_norm", "u_req_q_rad", "u_req_p_rad_s",
              "qbar_pa", "qbar_alloc_pa", "mc_l_da", "mc_l_dr", "mc_m_de", "mc_n_da", "mc_n_dr",
              "p_dot0", "q_dot0", "r_dot0", "da0_rad", "de0_rad", "dr0_rad", "du_a_rad", "du_e_rad", "du_r_rad",
              "da_req_rad", "de_req_rad", "dr_req_rad", "da_ach_rad", "de_ach_rad", "dr_ach_rad",
              "int_theta", "int_phi", "int_beta")
N_DIAG = len(DIAG_NAMES)
D_ENGAGED, D_CAPR_MODE, D_PCH, D_FADE, D_NU_P, D_NU_Q, D_NU_R, D_NU_PHI, D_NU_THETA, D_NU_H_P, D_NU_H_Q, \
    D_NU_H_R, D_THETA_REF, D_THETA_DOT_REF, D_THETA_DDOT_REF, D_PHI_REF, D_PHI_DOT_REF, D_PHI_DDOT_REF, \
    D_R_MOD, D_THETA_DOT, D_PHI_DOT, D_STICK_PITCH_NORM, D_STICK_ROLL_NORM, D_U_REQ_Q, D_U_REQ_P, D_QBAR, \
    D_QBAR_ALLOC, D_MC_L_DA, D_MC_L_DR, D_MC_M_DE, D_MC_N_DA, D_MC_N_DR, D_P_DOT0, D_Q_DOT0, D_R_DOT0, \
    D_DA0, D_DE0, D_DR0, D_DU_A, D_DU_E, D_DU_R, D_DA_REQ, D_DE_REQ, D_DR_REQ, D_DA_ACH, D_DE_ACH, \
    D_DR_ACH, D_INT_THETA, D_INT_PHI, D_INT_BETA = range(N_DIAG)
_DIAG_FLAGS = frozenset(("engaged", "capr_mode", "pch"))

N_LP1 = len(_LP1_NAMES)
N_LP2 = 6
#: packed coefficients (:func:`pack_coefficients`): offsets of each block in the float64 array
C_LP1_B0 = 0
C_LP1_B1 = C_LP1_B0 + N_LP1
C_LP1_A1 = C_LP1_B1 + N_LP1
C_LP2_B0 = C_LP1_A1 + N_LP1
C_LP2_B1 = C_LP2_B0 + N_LP2
C_LP2_B2 = C_LP2_B1 + N_LP2
C_LP2_A1 = C_LP2_B2 + N_LP2
C_LP2_A2 = C_LP2_A1 + N_LP2
C_QBAR_MIN = C_LP2_A2 + N_LP2     # Pa
C_QBAR_THR = C_QBAR_MIN + 1       # relative
C_THREE_AXIS = C_QBAR_THR + 1     # 1.0: rudder servo, 3-axis allocation
C_B1 = C_THREE_AXIS + 1           # B = J^-1 Mc per Pa, 9 row-major
C_G1 = C_B1 + 9                   # increment gain times qbar, 9 row-major
C_MC = C_G1 + 9                   # Mc per Pa: l_da, l_dr, m_de, n_da, n_dr
C_PITCH_SCALE = C_MC + 5
C_ROLL_SCALE = C_PITCH_SCALE + 1
C_HANDS_REQUIRED = C_ROLL_SCALE + 1
C_DELAY_SAMPLES = C_HANDS_REQUIRED + 1
C_BUFFER_LEN = C_DELAY_SAMPLES + 1
C_GAIN_Q = C_BUFFER_LEN + 1       # Kq, rad per normalised stick
C_GAIN_P = C_GAIN_Q + 1           # Kp, rad/s per normalised stick
C_CAPR = C_GAIN_P + 1
C_PCH = C_CAPR + 1
C_PITCH = C_PCH + 1               # packed CAP model (reference.MODEL_SIZE)
C_ROLL = C_PITCH + reference.MODEL_SIZE
C_K_BETA = C_ROLL + reference.MODEL_SIZE
C_K_BETA_I = C_K_BETA + 1
C_G = C_K_BETA_I + 1
C_K_PHI = C_G + 1
C_K_PHI_I = C_K_PHI + 1
C_K_PHI_DOT = C_K_PHI_I + 1
C_K_PHI_DDOT = C_K_PHI_DOT + 1
C_K_THETA = C_K_PHI_DDOT + 1
C_K_THETA_I = C_K_THETA + 1
C_K_THETA_DOT = C_K_THETA_I + 1
C_K_THETA_DDOT = C_K_THETA_DOT + 1
C_K_R = C_K_THETA_DDOT + 1
C_COS_MIN = C_K_R + 1
C_FADE_S = C_COS_MIN + 1
C_PCH_TAU = C_FADE_S + 1          # s
C_PCH_DELAY = C_PCH_TAU + 1       # samples
C_PITCH_TRAVEL = C_PCH_DELAY + 1  # stick travel to the stop, stick unit
C_ROLL_TRAVEL = C_PITCH_TRAVEL + 1
C_PCH_EQ13 = C_ROLL_TRAVEL + 1    # 1.0: PCH per eq. 13, u_k-1 - delta_0 (filtered)
C_PCH_FF_UNHEDGED = C_PCH_EQ13 + 1  # 1.0: the hedge moves the reference states only, not the feed-forward
N_COEFFS = C_PCH_FF_UNHEDGED + 1

#: the law's state as one float64 array (:func:`law_tick`'s ``s``), beside the stick delay buffer
#: ``buf`` (buffer_len, 2) and the actuator model's delay line ``hist`` (max(pch delay, 1), 3)
S_F1 = 0                          # first-order filter state
S_F2A = S_F1 + N_LP1              # second-order filter state, first and second row
S_F2B = S_F2A + N_LP2
S_PITCH = S_F2B + N_LP2           # theta, theta_dot, x2
S_ROLL = S_PITCH + 3              # phi, phi_dot, x2
S_INT_THETA = S_ROLL + 3
S_INT_PHI = S_INT_THETA + 1
S_INT_BETA = S_INT_PHI + 1
S_U_PREV = S_INT_BETA + 1         # da, de, dr
S_U_MODEL = S_U_PREV + 3          # da, de, dr
S_ALLOC_QBAR = S_U_MODEL + 3      # dynamic pressure of the allocation in force, Pa
S_STICK_IDX = S_ALLOC_QBAR + 1
S_ENGAGED = S_STICK_IDX + 1
S_U_REQ = S_ENGAGED + 1           # pitch, roll
S_H_EULER = S_U_REQ + 2           # theta_ddot_h, phi_ddot_h
S_FADE = S_H_EULER + 2
S_HIST_PTR = S_FADE + 1           # oldest entry of hist
# work area, not state: this tick's filter inputs and outputs (kept here so the tick allocates nothing)
S_U1 = S_HIST_PTR + 1
S_Y1 = S_U1 + N_LP1
S_U2 = S_Y1 + N_LP1
S_Y2 = S_U2 + N_LP2
N_STATE = S_Y2 + N_LP2


def pack_coefficients(c: "LawCoefficients") -> np.ndarray:
    """Every number :func:`law_tick` reads, packed once into a float64 array (``C_*`` layout)."""
    prm = c.params
    if c.lp1.order != 1 or c.lp2.order != 2:
        raise ConfigError("filters", f"expected first- and second-order sensor filters, got orders "
                                     f"{c.lp1.order} and {c.lp2.order}")
    out = np.zeros(N_COEFFS)
    out[C_LP1_B0:C_LP1_B0 + N_LP1] = c.lp1.b[0]
    out[C_LP1_B1:C_LP1_B1 + N_LP1] = c.lp1.b[1]
    out[C_LP1_A1:C_LP1_A1 + N_LP1] = c.lp1.a[1]
    out[C_LP2_B0:C_LP2_B0 + N_LP2] = c.lp2.b[0]
    out[C_LP2_B1:C_LP2_B1 + N_LP2] = c.lp2.b[1]
    out[C_LP2_B2:C_LP2_B2 + N_LP2] = c.lp2.b[2]
    out[C_LP2_A1:C_LP2_A1 + N_LP2] = c.lp2.a[1]
    out[C_LP2_A2:C_LP2_A2 + N_LP2] = c.lp2.a[2]
    out[C_QBAR_MIN] = prm.indi.qbar_min_pa
    out[C_QBAR_THR] = prm.indi.qbar_threshold_rel
    out[C_THREE_AXIS] = float(prm.indi.rudder_servo)
    b1, g1 = indi.allocation_per_qbar(c.model, prm.indi.rudder_servo)
    out[C_B1:C_B1 + 9] = b1
    out[C_G1:C_G1 + 9] = g1
    out[C_MC:C_MC + 5] = c.mc_per_qbar
    out[C_PITCH_SCALE] = c.pitch_scale
    out[C_ROLL_SCALE] = c.roll_scale
    out[C_HANDS_REQUIRED] = float(prm.stick.requires_hands_on)
    out[C_DELAY_SAMPLES] = c.delay_samples
    out[C_BUFFER_LEN] = c.buffer_len
    out[C_GAIN_Q] = c.settings.stick_gain_pitch
    out[C_GAIN_P] = c.settings.stick_gain_roll
    out[C_CAPR] = float(c.settings.capr_mode)
    out[C_PCH] = float(c.settings.pch)
    out[C_PITCH:C_PITCH + reference.MODEL_SIZE] = c.pitch.packed()
    out[C_ROLL:C_ROLL + reference.MODEL_SIZE] = c.roll.packed()
    out[C_K_BETA] = prm.sideslip.k_beta
    out[C_K_BETA_I] = prm.sideslip.k_beta_i
    out[C_G] = prm.reference.g_m_s2
    g = prm.gains
    out[C_K_PHI:C_K_R + 1] = (g.k_phi, g.k_phi_i, g.k_phi_dot, g.k_phi_ddot, g.k_theta, g.k_theta_i,
                              g.k_theta_dot, g.k_theta_ddot, g.k_r)
    out[C_COS_MIN] = prm.indi.euler_cos_min
    out[C_FADE_S] = prm.indi.engage_fade_s
    out[C_PCH_TAU] = prm.indi.pch_actuator_tau_s
    out[C_PCH_DELAY] = pch_delay_samples(prm)
    out[C_PITCH_TRAVEL] = c.pitch_travel
    out[C_ROLL_TRAVEL] = c.roll_travel
    out[C_PCH_EQ13] = float(prm.indi.pch_form == "eq13")
    out[C_PCH_FF_UNHEDGED] = float(prm.indi.pch_feedforward_unhedged)
    return out


def pch_delay_samples(params: ControlParams) -> int:
    """Length of the actuator model's delay line, samples."""
    return int(round(params.indi.pch_delay_s / params.dt_s))


def state_arrays(c: "LawCoefficients") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Zeroed ``(s, buf, hist)`` arrays of the shapes :func:`law_tick` takes for ``c``."""
    return (np.zeros(N_STATE), np.zeros((c.buffer_len, 2)), np.zeros((max(pch_delay_samples(c.params), 1), 3)))


def pack_state(c: "LawCoefficients", st: "LawState", s: np.ndarray, buf: np.ndarray, hist: np.ndarray) -> None:
    """Write the :class:`LawState` ``st`` into the arrays ``s, buf, hist`` (``S_*`` layout)."""
    s[S_F1:S_F1 + N_LP1] = st.f1[0]
    s[S_F2A:S_F2A + N_LP2] = st.f2[0]
    s[S_F2B:S_F2B + N_LP2] = st.f2[1]
    s[S_PITCH:S_PITCH + 3] = st.pitch
    s[S_ROLL:S_ROLL + 3] = st.roll
    s[S_INT_THETA] = st.int_theta
    s[S_INT_PHI] = st.int_phi
    s[S_INT_BETA] = st.int_beta
    s[S_U_PREV:S_U_PREV + 3] = st.u_prev
    s[S_U_MODEL:S_U_MODEL + 3] = st.u_model
    s[S_ALLOC_QBAR] = st.alloc.qbar_pa
    s[S_STICK_IDX] = st.stick_idx
    s[S_ENGAGED] = float(st.engaged)
    s[S_U_REQ:S_U_REQ + 2] = st.u_req
    s[S_H_EULER:S_H_EULER + 2] = st.h_euler
    s[S_FADE] = st.fade
    s[S_HIST_PTR] = 0.0
    n = len(st.u_hist)
    if n != pch_delay_samples(c.params) or st.stick_buf.shape[0] > buf.shape[0]:
        raise ValueError(f"expected a state of these coefficients (delay line {pch_delay_samples(c.params)}, "
                         f"stick buffer {c.buffer_len}), got {n} and {st.stick_buf.shape[0]}")
    if n:
        hist[:n] = st.u_hist
    buf[:st.stick_buf.shape[0]] = st.stick_buf


def unpack_state(c: "LawCoefficients", s: np.ndarray, buf: np.ndarray, hist: np.ndarray,
                 alloc: Allocation | None = None) -> "LawState":
    """The :class:`LawState` held in the arrays (copies); ``alloc`` is reused when it is the
    allocation in force (same dynamic pressure), else recomputed."""
    qbar = float(s[S_ALLOC_QBAR])
    if alloc is None or alloc.qbar_pa != qbar:
        alloc = allocation(c.model, qbar, c.params.indi.rudder_servo)
    n = pch_delay_samples(c.params)
    ptr = int(s[S_HIST_PTR])
    f = lambda i, k: tuple(float(v) for v in s[i:i + k])  # noqa: E731
    return LawState(
        f1=(s[S_F1:S_F1 + N_LP1].copy(),), f2=(s[S_F2A:S_F2A + N_LP2].copy(), s[S_F2B:S_F2B + N_LP2].copy()),
        pitch=f(S_PITCH, 3), roll=f(S_ROLL, 3), int_theta=float(s[S_INT_THETA]), int_phi=float(s[S_INT_PHI]),
        int_beta=float(s[S_INT_BETA]), u_prev=f(S_U_PREV, 3),
        u_hist=tuple(tuple(float(v) for v in hist[(ptr + k) % n]) for k in range(n)),
        u_model=f(S_U_MODEL, 3), alloc=alloc, stick_buf=buf[:c.buffer_len].copy(),
        stick_idx=int(s[S_STICK_IDX]), engaged=bool(s[S_ENGAGED]), u_req=f(S_U_REQ, 2),
        h_euler=f(S_H_EULER, 2), fade=float(s[S_FADE]))


def inputs_array(x: LawInputs, out: np.ndarray | None = None) -> np.ndarray:
    """:class:`LawInputs` as the float64 input array (:data:`INPUT_NAMES` order)."""
    out = np.empty(N_INPUTS) if out is None else out
    for i, name in enumerate(INPUT_NAMES):
        out[i] = float(getattr(x, name))
    return out


def inputs_from_array(x: np.ndarray) -> LawInputs:
    """The :class:`LawInputs` an input array holds."""
    return LawInputs(**{n: (bool(v) if n in _INPUT_FLAGS else float(v)) for n, v in zip(INPUT_NAMES, x)})


def diagnostics_dict(d: np.ndarray) -> dict[str, Any]:
    """:func:`law_tick`'s diagnostics array as :func:`law_step`'s dictionary (flags as bools)."""
    return {n: (bool(v) if n in _DIAG_FLAGS else float(v)) for n, v in zip(DIAG_NAMES, d.tolist())}


@njit(cache=True)
def stick_shape(c, buf, idx: int, stick_pitch: float, stick_roll: float, hands_on: bool
                ) -> tuple[float, float, float, float]:
    """Stick shaping: the deflection clipped to the stops, read as the paper's stick input (the
    feel system's force beyond the breakout per force unit, or the deflection per full travel),
    gated by hands-on, delayed.

    Writes the shaped stick into ``buf[idx]`` and returns ``(pitch, roll)`` delayed by the
    setting's stick delay and ``(pitch, roll)`` undelayed; ``c`` the packed coefficients.
    """
    if hands_on or c[C_HANDS_REQUIRED] == 0.0:
        tq = c[C_PITCH_TRAVEL]
        tp = c[C_ROLL_TRAVEL]
        sp = c[C_PITCH_SCALE] * (tq if stick_pitch > tq else (-tq if stick_pitch < -tq else stick_pitch))
        sr = c[C_ROLL_SCALE] * (tp if stick_roll > tp else (-tp if stick_roll < -tp else stick_roll))
    else:
        sp = 0.0
        sr = 0.0
    buf[idx, 0] = sp
    buf[idx, 1] = sr
    delay = int(c[C_DELAY_SAMPLES])
    if delay:
        j = (idx - delay) % int(c[C_BUFFER_LEN])
        return buf[j, 0], buf[j, 1], sp, sr
    return sp, sr, sp, sr


@njit(cache=True)
def law_tick(c, s, buf, hist, x, dt: float, out, diag) -> None:
    """One step of the control law on arrays, in place; the stages of :func:`law_step`.

    Parameters
    ----------
    c : ndarray, shape (N_COEFFS,)
        Packed coefficients (:func:`pack_coefficients`, ``C_*`` layout).
    s : ndarray, shape (N_STATE,)
        State (``S_*`` layout), advanced in place.
    buf : ndarray, shape (buffer_len, 2)
        Stick delay buffer, normalised stick (pitch, roll); written in place.
    hist : ndarray, shape (max(pch delay, 1), 3)
        The actuator model's delay line (da, de, dr), rad; written in place.
    x : ndarray, shape (N_INPUTS,)
        Inputs in :data:`INPUT_NAMES` order (flags 0.0 / 1.0).
    dt : float
        Time since the previous step, s (the integrators' and the actuator model's step).
    out : ndarray, shape (3,)
        Receives ``de_cmd, da_cmd, dr_cmd``, rad.
    diag : ndarray, shape (N_DIAG,)
        Receives the diagnostics, :data:`DIAG_NAMES` order.
    """
    three_axis = c[C_THREE_AXIS] != 0.0
    x_da = x[X_DA]
    x_de = x[X_DE]
    x_dr = x[X_DR]
    # 1. conditioning: one second-order filter for angular accelerations and deflections (sync)
    u1 = s[S_U1:S_U1 + N_LP1]
    y1 = s[S_Y1:S_Y1 + N_LP1]
    u1[0] = x[X_P]
    u1[1] = x[X_Q]
    u1[2] = x[X_R]
    u1[3] = x[X_PHI]
    u1[4] = x[X_THETA]
    u1[5] = x[X_TAS]
    u1[6] = x[X_ALPHA]
    u1[7] = x[X_BETA]
    u1[8] = x[X_ALT]
    u1[9] = x[X_NY]
    tdf2_step_1(c[C_LP1_B0:C_LP1_B0 + N_LP1], c[C_LP1_B1:C_LP1_B1 + N_LP1], c[C_LP1_A1:C_LP1_A1 + N_LP1],
                s[S_F1:S_F1 + N_LP1], u1, y1)
    p, q, r, phi, theta, tas, alpha, beta, alt, ny = y1[0], y1[1], y1[2], y1[3], y1[4], y1[5], y1[6], y1[7], \
        y1[8], y1[9]
    u2 = s[S_U2:S_U2 + N_LP2]
    y2 = s[S_Y2:S_Y2 + N_LP2]
    u2[0] = x[X_P_DOT]
    u2[1] = x[X_Q_DOT]
    u2[2] = x[X_R_DOT]
    u2[3] = x_da
    u2[4] = x_de
    u2[5] = x_dr
    tdf2_step_2(c[C_LP2_B0:C_LP2_B0 + N_LP2], c[C_LP2_B1:C_LP2_B1 + N_LP2], c[C_LP2_B2:C_LP2_B2 + N_LP2],
                c[C_LP2_A1:C_LP2_A1 + N_LP2], c[C_LP2_A2:C_LP2_A2 + N_LP2], s[S_F2A:S_F2A + N_LP2],
                s[S_F2B:S_F2B + N_LP2], u2, y2)
    pd0, qd0, rd0, da0, de0, dr0 = y2[0], y2[1], y2[2], y2[3], y2[4], y2[5]
    sphi = math.sin(phi)
    cphi = math.cos(phi)
    ctheta = math.cos(theta)
    ttheta = math.sin(theta) / ctheta
    phi_dot, theta_dot = euler_rates(p, q, r, sphi, cphi, ttheta)

    # 2. allocation at the measured dynamic pressure (recomputed past the threshold: B = qbar B_1)
    qbar = 0.5 * isa_density(alt) * tas * tas
    if qbar < c[C_QBAR_MIN]:
        qbar = c[C_QBAR_MIN]
    aq = s[S_ALLOC_QBAR]
    if abs(qbar - aq) > c[C_QBAR_THR] * aq:
        aq = qbar
        s[S_ALLOC_QBAR] = qbar

    # 3. stick: requested input (eq. 14 and 16 inputs)
    idx = int(s[S_STICK_IDX])
    sp, sr, sp_now, sr_now = stick_shape(c, buf, idx, x[X_STICK_PITCH], x[X_STICK_ROLL], x[X_HANDS_ON] != 0.0)
    s[S_STICK_IDX] = (idx + 1) % int(c[C_BUFFER_LEN])
    u_q = c[C_GAIN_Q] * sp
    u_p = c[C_GAIN_P] * sr

    capr = c[C_CAPR] != 0.0
    engaged = x[X_SERVO_ACTIVE] != 0.0 and not capr
    was_engaged = s[S_ENGAGED] != 0.0
    free_reference = engaged or capr

    # 4. pseudo-control hedging (eq. 13): the deflection the commands should have produced by now
    #    (actuator model: transport delay and the servo's nominal lag) vs the achieved deflection.
    #    Comparing the raw previous command instead closes a one-tick loop through the hedge and the
    #    acceleration feed-forward whose gain is K_ddot: with K_phi_ddot = 1.05 and any actuator lag
    #    the command then oscillates at the Nyquist frequency and diverges. Computed whenever the
    #    previous command went to active servos, applied only with PCH on (a switch of PCH is then
    #    rebased with the hedge it removes or adds)
    #    With pch_form eq13 the paper's form instead: the previous command against delta_0, the
    #    deflection through the synchronisation filter, so the filter's lag is hedged too
    if engaged and was_engaged and c[C_PCH_EQ13] != 0.0:
        ph, qh, rh = hedge_at(c[C_B1:C_B1 + 9], aq, three_axis, s[S_U_PREV] - da0, s[S_U_PREV + 1] - de0,
                              s[S_U_PREV + 2] - dr0)
        phi_hc, theta_hc = hedge_to_euler(ph, qh, rh, sphi, cphi, ttheta)
    elif engaged and was_engaged:
        ph, qh, rh = hedge_at(c[C_B1:C_B1 + 9], aq, three_axis, s[S_U_MODEL] - x_da, s[S_U_MODEL + 1] - x_de,
                              s[S_U_MODEL + 2] - x_dr)
        phi_hc, theta_hc = hedge_to_euler(ph, qh, rh, sphi, cphi, ttheta)
    else:
        ph = qh = rh = 0.0
        phi_hc = theta_hc = 0.0
    if c[C_PCH] != 0.0:
        phi_h = phi_hc
        theta_h = theta_hc
    else:
        phi_h = theta_h = 0.0

    # 5. reference models; tracking the aircraft while not engaged, and re-tracking at the engage
    #    edge so a switch from CAPR (whose reference ran free) to FULL starts from the aircraft
    pitch_m = c[C_PITCH:C_PITCH + reference.MODEL_SIZE]
    roll_m = c[C_ROLL:C_ROLL + reference.MODEL_SIZE]
    pitch_s = s[S_PITCH:S_PITCH + 3]
    roll_s = s[S_ROLL:S_ROLL + 3]
    if not free_reference or (engaged and not was_engaged):
        phi_dd_m, theta_dd_m = euler_accels(pd0, qd0, rd0, q, r, sphi, cphi, ttheta, ctheta, phi_dot, theta_dot)
        rate_model_track(pitch_m, pitch_s, theta, theta_dot, theta_dd_m, u_q, theta_h)
        rate_model_track(roll_m, roll_s, phi, phi_dot, phi_dd_m, u_p, phi_h)
    theta_ref, theta_dot_ref, theta_dd_ref = rate_model_step(pitch_m, pitch_s, u_q, theta_h)
    phi_ref, phi_dot_ref, phi_dd_ref = rate_model_step(roll_m, roll_s, u_p, phi_h)
    if c[C_PCH_FF_UNHEDGED] != 0.0:
        # the hedge moves the reference models' states only and the acceleration fed forward is the
        # model's own (Johnson & Calise): eq. 13's hedge holds last tick's command itself (delta_0 is
        # filtered and cannot cancel it), so a hedge in the fed-forward acceleration would close a
        # one-tick loop of gain -K_ddot (nu_h,k+1 = -K_ddot nu_h,k + ...), which diverges at the
        # Nyquist frequency with K_phi_ddot = 1.05 and rings with K_theta_ddot = 0.70
        theta_dd_ref = theta_dd_ref + theta_h
        phi_dd_ref = phi_dd_ref + phi_h

    # 6. sideslip controller (eq. 12)
    beta_err = x[X_BETA_CMD] - beta
    r_mod = yaw_rate_demand(c[C_K_BETA], c[C_K_BETA_I], beta_err, s[S_INT_BETA], p, tas, alpha, beta, ny,
                            sphi, ctheta, c[C_G])

    # 7. linear controller (eq. 18-20) and the Euler-to-body mapping
    e_phi = wrap_pi(phi_ref - phi)
    e_theta = theta_ref - theta
    nu_phi = (c[C_K_PHI] * e_phi + c[C_K_PHI_I] * s[S_INT_PHI] + c[C_K_PHI_DOT] * (phi_dot_ref - phi_dot)
              + c[C_K_PHI_DDOT] * phi_dd_ref)
    nu_theta = (c[C_K_THETA] * e_theta + c[C_K_THETA_I] * s[S_INT_THETA]
                + c[C_K_THETA_DOT] * (theta_dot_ref - theta_dot) + c[C_K_THETA_DDOT] * theta_dd_ref)
    nu_r = c[C_K_R] * (r_mod - r)
    # without a rudder the yaw acceleration is the airframe's: map with the measured one
    nu_p, nu_q, _ = body_accel_from_euler(nu_phi, nu_theta, nu_r if three_axis else rd0, q, r,
                                          sphi, cphi, ttheta, ctheta, phi_dot, theta_dot, c[C_COS_MIN])

    # 8. INDI (eq. 11); not engaged, the command follows the measured surfaces (zero increment),
    #    and at engage it fades from them to the INDI command
    du_a, du_e, du_r = increment_at(c[C_G1:C_G1 + 9], aq, nu_p - pd0, nu_q - qd0, nu_r - rd0)
    if engaged:
        t_fade = c[C_FADE_S]
        if t_fade <= 0.0:
            fade = 1.0
        else:
            fade = s[S_FADE] + dt / t_fade
            fade = fade if fade < 1.0 else 1.0   # min(1.0, .), as Python's min
        req_r = dr0 + du_r if three_axis else dr0
        if fade < 1.0:
            cmd_a = x_da + fade * (da0 + du_a - x_da)
            cmd_e = x_de + fade * (de0 + du_e - x_de)
            cmd_r = x_dr + fade * (req_r - x_dr)
        else:
            cmd_a = da0 + du_a
            cmd_e = de0 + du_e
            cmd_r = req_r
    else:
        fade = 0.0
        cmd_a = x_da
        cmd_e = x_de
        cmd_r = x_dr

    # 9. integrators with anti-windup (frozen while not engaged or their actuator saturates)
    if engaged:
        if x[X_SAT_DE] == 0.0:
            s[S_INT_THETA] = s[S_INT_THETA] + e_theta * dt
        if x[X_SAT_DA] == 0.0:
            s[S_INT_PHI] = s[S_INT_PHI] + e_phi * dt
        if not (x[X_SAT_DR] != 0.0 or not three_axis):
            s[S_INT_BETA] = s[S_INT_BETA] + beta_err * dt
    else:
        s[S_INT_THETA] = 0.0
        s[S_INT_PHI] = 0.0
        s[S_INT_BETA] = 0.0

    # the PCH actuator model: delay line, then first-order lag; not engaged, it follows the
    # measured surfaces so the hedge starts from zero
    n_delay = int(c[C_PCH_DELAY])
    if not engaged:
        for k in range(n_delay):
            hist[k, 0] = x_da
            hist[k, 1] = x_de
            hist[k, 2] = x_dr
        s[S_HIST_PTR] = 0.0
        s[S_U_MODEL] = x_da
        s[S_U_MODEL + 1] = x_de
        s[S_U_MODEL + 2] = x_dr
    else:
        if n_delay:
            ptr = int(s[S_HIST_PTR])
            del_a = hist[ptr, 0]
            del_e = hist[ptr, 1]
            del_r = hist[ptr, 2]
            hist[ptr, 0] = cmd_a
            hist[ptr, 1] = cmd_e
            hist[ptr, 2] = cmd_r
            s[S_HIST_PTR] = (ptr + 1) % n_delay
        else:
            del_a = cmd_a
            del_e = cmd_e
            del_r = cmd_r
        tau = c[C_PCH_TAU]
        if tau <= 0.0:
            s[S_U_MODEL] = del_a
            s[S_U_MODEL + 1] = del_e
            s[S_U_MODEL + 2] = del_r
        else:
            a = math.exp(-dt / tau)
            s[S_U_MODEL] = a * s[S_U_MODEL] + (1 - a) * del_a
            s[S_U_MODEL + 1] = a * s[S_U_MODEL + 1] + (1 - a) * del_e
            s[S_U_MODEL + 2] = a * s[S_U_MODEL + 2] + (1 - a) * del_r
    s[S_U_PREV] = cmd_a
    s[S_U_PREV + 1] = cmd_e
    s[S_U_PREV + 2] = cmd_r
    s[S_ENGAGED] = 1.0 if engaged else 0.0
    s[S_U_REQ] = u_q
    s[S_U_REQ + 1] = u_p
    s[S_H_EULER] = theta_hc
    s[S_H_EULER + 1] = phi_hc
    s[S_FADE] = fade

    out[O_DE] = cmd_e
    out[O_DA] = cmd_a
    out[O_DR] = cmd_r
    diag[D_ENGAGED] = 1.0 if engaged else 0.0
    diag[D_CAPR_MODE] = c[C_CAPR]
    diag[D_PCH] = c[C_PCH]
    diag[D_FADE] = fade
    diag[D_NU_P] = nu_p
    diag[D_NU_Q] = nu_q
    diag[D_NU_R] = nu_r
    diag[D_NU_PHI] = nu_phi
    diag[D_NU_THETA] = nu_theta
    diag[D_NU_H_P] = ph
    diag[D_NU_H_Q] = qh
    diag[D_NU_H_R] = rh
    diag[D_THETA_REF] = theta_ref
    diag[D_THETA_DOT_REF] = theta_dot_ref
    diag[D_THETA_DDOT_REF] = theta_dd_ref
    diag[D_PHI_REF] = phi_ref
    diag[D_PHI_DOT_REF] = phi_dot_ref
    diag[D_PHI_DDOT_REF] = phi_dd_ref
    diag[D_R_MOD] = r_mod
    diag[D_THETA_DOT] = theta_dot
    diag[D_PHI_DOT] = phi_dot
    diag[D_STICK_PITCH_NORM] = sp_now
    diag[D_STICK_ROLL_NORM] = sr_now
    diag[D_U_REQ_Q] = u_q
    diag[D_U_REQ_P] = u_p
    diag[D_QBAR] = qbar
    diag[D_QBAR_ALLOC] = aq
    diag[D_MC_L_DA] = aq * c[C_MC]
    diag[D_MC_L_DR] = aq * c[C_MC + 1]
    diag[D_MC_M_DE] = aq * c[C_MC + 2]
    diag[D_MC_N_DA] = aq * c[C_MC + 3]
    diag[D_MC_N_DR] = aq * c[C_MC + 4]
    diag[D_P_DOT0] = pd0
    diag[D_Q_DOT0] = qd0
    diag[D_R_DOT0] = rd0
    diag[D_DA0] = da0
    diag[D_DE0] = de0
    diag[D_DR0] = dr0
    diag[D_DU_A] = du_a
    diag[D_DU_E] = du_e
    diag[D_DU_R] = du_r
    diag[D_DA_REQ] = da0 + du_a
    diag[D_DE_REQ] = de0 + du_e
    diag[D_DR_REQ] = dr0 + du_r
    diag[D_DA_ACH] = x_da
    diag[D_DE_ACH] = x_de
    diag[D_DR_ACH] = x_dr
    diag[D_INT_THETA] = s[S_INT_THETA]
    diag[D_INT_PHI] = s[S_INT_PHI]
    diag[D_INT_BETA] = s[S_INT_BETA]


@njit(cache=True)
def law_tick_batch(c, s, buf, hist, x, dt: float, out, diag) -> None:
    """:func:`law_tick` for N independent runs, a compiled loop over the leading (run) axis of every
    array: ``c`` (N, N_COEFFS), ``s`` (N, N_STATE), ``buf`` (N, L, 2), ``hist`` (N, D, 3),
    ``x`` (N, N_INPUTS), ``out`` (N, 3), ``diag`` (N, N_DIAG); L and D at least each run's own.

    A serial loop: ``parallel=True`` with ``prange`` costs about 3 s more of cold compile (CPU) for
    at most a factor 2 on this 2-core host; a compiled closed loop can call it inside its own prange.
    """
    for i in range(x.shape[0]):
        law_tick(c[i], s[i], buf[i], hist[i], x[i], dt, out[i], diag[i])


def law_step(c: LawCoefficients, s: LawState, x: LawInputs, dt: float
             ) -> tuple[SurfaceCommands, LawState, dict[str, Any]]:
    """One step of the control law; pure (``s`` is not modified): :func:`law_tick` on copies.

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
        commanded vs achieved deflection, the integrators, and the flags (:data:`DIAG_NAMES`).
    """
    sa, buf, hist = state_arrays(c)
    pack_state(c, s, sa, buf, hist)
    out = np.empty(N_OUTPUTS)
    diag = np.empty(N_DIAG)
    law_tick(c.packed, sa, buf, hist, inputs_array(x), dt, out, diag)
    cmd = SurfaceCommands(float(out[O_DE]), float(out[O_DA]), float(out[O_DR]))
    return cmd, unpack_state(c, sa, buf, hist, s.alloc), diagnostics_dict(diag)


class ControlLaw:
    """The VSS control law with its state: init, reset, step, and run-time settings.

    The state lives in preallocated arrays stepped in place by the compiled :func:`law_tick`.
    :meth:`step` takes and gives Python objects; :meth:`step_array` is the allocation-free path
    (inputs as a float64 array in :data:`INPUT_NAMES` order, commands and diagnostics in
    :attr:`commands` and :attr:`diagnostics`, :data:`DIAG_NAMES` order).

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
        self._pending: LawCoefficients | None = None
        self._buffer: SettingsBuffer | None = None
        self._has_state = False
        self._alloc: Allocation | None = None
        #: the surface commands of the last step, rad (``de, da, dr``)
        self.commands = np.zeros(N_OUTPUTS)
        #: the diagnostics of the last step (:data:`DIAG_NAMES` order)
        self.diagnostics = np.zeros(N_DIAG)
        #: whether the last step applied committed settings
        self.settings_applied = False
        self._x = np.zeros(N_INPUTS)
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
        # the array shapes depend on parameters only, never on settings
        self._s, self._buf, self._hist = state_arrays(self._coeffs)
        self._has_state = False

    def reset(self, measured: LawInputs) -> None:
        """(Re)start from a steady condition at ``measured``: filters settled on it, references on
        the measured attitude and rates, integrators zero, commands equal to the measured
        deflections. Engaging needs no reset: the law tracks the aircraft while not active."""
        c = self._require()
        if self._pending is not None:
            self._coeffs, self._pending = self._pending, None
            c = self._coeffs
        st = initial_state(c, measured)
        self._buf[:] = 0.0
        pack_state(c, st, self._s, self._buf, self._hist)
        self._alloc = st.alloc
        self._has_state = True

    def step(self, inputs: LawInputs, dt: float) -> tuple[SurfaceCommands, dict[str, Any]]:
        """One control step; applies committed settings bumplessly first."""
        self.step_array(inputs_array(inputs, self._x), dt)
        out = self.commands
        diag = diagnostics_dict(self.diagnostics)
        diag["settings_applied"] = self.settings_applied
        return SurfaceCommands(float(out[O_DE]), float(out[O_DA]), float(out[O_DR])), diag

    def step_array(self, x: np.ndarray, dt: float) -> np.ndarray:
        """One control step on the input array ``x`` (float64, :data:`INPUT_NAMES` order); applies
        committed settings bumplessly first. Returns :attr:`commands` (``de, da, dr``, rad), which
        the next step overwrites; the diagnostics are in :attr:`diagnostics`."""
        c = self._require()
        if not self._has_state:
            self.reset(inputs_from_array(x))
            c = self._coeffs
        applied = False
        if self._pending is not None:
            c = self._apply_pending(x)
            applied = True
        law_tick(c.packed, self._s, self._buf, self._hist, x, dt, self.commands, self.diagnostics)
        self.settings_applied = applied
        return self.commands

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
        """A copy of the state as a :class:`LawState` (None before the first reset or step)."""
        if not self._has_state:
            return None
        st = unpack_state(self._coeffs, self._s, self._buf, self._hist, self._alloc)
        self._alloc = st.alloc
        return st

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

    def discard_staged(self) -> None:
        """Drop the staged settings unapplied (another node's part of the transaction was
        rejected, so its COMMIT applies nothing)."""
        self._require()
        self._buffer.clear()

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
    def _apply_pending(self, x: np.ndarray) -> LawCoefficients:
        """Switch to the committed coefficients, reference states rebased on the inputs ``x``."""
        old, new = self._coeffs, self._pending
        rebase_state_arrays(old, new, self._s, self._buf, x)
        self._coeffs, self._pending = new, None
        return new

    def _validate_settings(self, new: VssSettings) -> None:
        base = self._pending or self._coeffs
        design_coefficients(base.params, base.trim, new)

    def _require(self) -> LawCoefficients:
        if self._coeffs is None:
            raise ConfigError("trim_info", "expected init(params, trim_info) before use, got no trim")
        return self._coeffs


def rebase_state_arrays(old: LawCoefficients, new: LawCoefficients, s: np.ndarray, buf: np.ndarray,
                        x: np.ndarray) -> None:
    """:func:`rebase_references` on the state array ``s`` (``S_*`` layout, reference states
    rewritten in place) with the stick of the input array ``x``, at a switch from ``old`` to ``new``."""
    pitch, roll = rebase_references(
        old, new, tuple(float(v) for v in s[S_PITCH:S_PITCH + 3]), tuple(float(v) for v in s[S_ROLL:S_ROLL + 3]),
        buf[:old.buffer_len], int(s[S_STICK_IDX]), (float(s[S_H_EULER]), float(s[S_H_EULER + 1])),
        float(x[X_STICK_PITCH]), float(x[X_STICK_ROLL]), bool(x[X_HANDS_ON]))
    s[S_PITCH:S_PITCH + 3] = pitch
    s[S_ROLL:S_ROLL + 3] = roll


def rebase_references(old: LawCoefficients, new: LawCoefficients, pitch: tuple, roll: tuple,
                      stick_buf: np.ndarray, stick_idx: int, h_euler: tuple, stick_pitch: float,
                      stick_roll: float, hands_on: bool) -> tuple[tuple, tuple]:
    """Bumpless switch of settings: reference attitude, rate and acceleration stay continuous.

    The requested input and the hedge under the new settings can differ from the old (stick gain,
    stick delay, PCH switch), and the reference models' coefficients change; the hidden states are
    moved so both models' outputs at this sample equal what the old settings would have given.
    ``h_euler`` is the (pitch, roll) hedge of the previous sample, applied or not by each setting's
    PCH switch. With an unhedged feed-forward (``indi.pch_feedforward``) the acceleration kept
    continuous is the model's own, which the hedge does not enter. Returns the new ``(pitch, roll)``
    reference states.
    """
    sp_o, sr_o, *_ = stick_requests(old, stick_buf, stick_idx, stick_pitch, stick_roll, hands_on)
    sp_n, sr_n, *_ = stick_requests(new, stick_buf, stick_idx, stick_pitch, stick_roll, hands_on)
    th_h, ph_h = h_euler
    on_o, on_n = old.settings.pch, new.settings.pch
    if old.params.indi.pch_feedforward_unhedged:
        # the acceleration fed forward is the model's own: keep that one continuous (the hedge
        # then moves only the states' derivative at the switch)
        on_o = on_n = False
    pitch = reference.rebase(old.pitch, new.pitch, pitch, old.settings.stick_gain_pitch * sp_o,
                             new.settings.stick_gain_pitch * sp_n, th_h if on_o else 0.0,
                             th_h if on_n else 0.0)
    roll = reference.rebase(old.roll, new.roll, roll, old.settings.stick_gain_roll * sr_o,
                            new.settings.stick_gain_roll * sr_n, ph_h if on_o else 0.0,
                            ph_h if on_n else 0.0)
    return pitch, roll
