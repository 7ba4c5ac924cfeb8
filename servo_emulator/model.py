"""Non-linear model of one torque-limited autopilot servo, its cable run and its surface.

Implements the servo behaviour of Scholten et al. 2020, section VI (DESIGN 2.2): the servo is
position controlled, its motor current is clamped to the **torque-limited current band**
``[-I_max, +I_max]``, and when the current reaches the band edge the surface stops following the
command (saturation). The hinge moment the air exerts on the surface comes from the plant, so the
hold current, and hence the headroom to the band edges, depend on trim and flight condition.

Everything is referred to the surface hinge (see :mod:`servo_emulator.params`). Signal flow per
1 ms sample::

    cmd_rad ─▶ transport delay ─▶ position P (pos_gain) ─▶ rate limit ─▶ rate PI ─▶ clamp ±I_max
                                                                                     │ i
    mech. stops ◀── surface (J_d, b_d) ◀── cable (k_c, c_c) ◀── servo node (J_s, b_s) ◀┘ G·i
         ▲ hinge moment H (plant)                                ▲ safety-pilot force · gearing

with the hinge-referred motor torque ``G i``, ``G = kt_nm_a * gear_ratio``. The equations of the
two mechanical nodes (servo side ``x_s``, surface ``delta``) are linear::

    J_s x_s'' = G i + T_sp + k_c (delta - x_s) + c_c (delta' - x_s') - b_s x_s'     (M1)
    J_d delta'' = H + k_c (x_s - delta) + c_c (x_s' - delta') - b_d delta'          (M2)

so they are advanced by their exact zero-order-hold discretisation (matrix exponential computed
once per ``dt`` in :func:`prepare`), with ``i``, ``T_sp`` and ``H`` held over the sample. That is
unconditionally stable however stiff the cable, so **no numerical sub-stepping is used**; the
non-linear parts (delay, rate limit, current clamp with anti-windup, stops, flags) act between
samples. Statically (M1, M2) give the hold current ``i = -(H + T_sp)/G`` and the cable stretch
``delta - x_s = H / k_c``: the servo-to-surface transmission changes with the load.

Declutched (``engaged`` False) the servo node follows the safety pilot's mechanical controls
(``mech_rad``) and the surface follows them through the same cable (M2). At the first engaged
sample the servo takes over where it is: the delay line is filled with the present servo
position and the rate integrator with the current that holds the present cable tension, so the
surface does not jump.

The step is pure: ``step(coeffs, state, inputs, dt) -> (outputs, state)``. Its arithmetic is the
compiled kernel :func:`axis_step` (numba), which works in place on float64 rows laid out by the
``C_*`` (coefficients, :func:`pack_coeffs`), ``S_*`` (state), ``I_*`` (inputs) and ``O_*``
(outputs) constants; the node and the batch call it on preallocated arrays
(``tools/bench_servo.py`` measures both faces).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np
from numba import njit
from scipy.linalg import expm

from servo_emulator.params import ServoAxisParams

__all__ = ["AxisInputs", "AxisState", "AxisOutputs", "ServoAxisCoeffs", "prepare",
           "initial_state", "step", "delay_samples", "axis_step", "pack_coeffs", "state_size",
           "state_array", "state_from_array", "outputs_from_array", "write_inputs"]


class AxisInputs(NamedTuple):
    """Inputs of one servo axis for one sample."""

    cmd_rad: float = 0.0
    """surface deflection command, rad"""
    hinge_moment_nm: float = 0.0
    """moment of the air on the surface about its hinge, positive towards positive deflection, N m"""
    pressure_alt_m: float = 0.0
    """pressure altitude, m (torque reduction above FL135)"""
    engaged: bool = False
    """clutch in (the interlock is ACTIVE)"""
    mech_rad: float = 0.0
    """surface-equivalent position of the safety pilot's mechanical controls (used declutched), rad"""
    sp_force_n: float = 0.0
    """safety-pilot force on the mechanical controls, positive towards positive deflection, N"""
    hinge_gradient_nm_rad: float = math.nan
    """dH/d(delta) from the plant, N m/rad; NaN: use ``params.hinge_gradient_nm_rad``"""
    fault_inject: bool = False
    """built-in-test fault (fault injection from the bench)"""


class AxisState(NamedTuple):
    """Explicit state of one servo axis (surface-referred)."""

    servo_rad: float
    servo_rad_s: float
    surface_rad: float
    surface_rad_s: float
    integ_a: float
    """rate-loop integrator: the hold current"""
    delay_line: tuple
    """the last ``n`` commands, oldest first"""
    engaged: bool
    saturated: bool
    torque_limited: bool
    reduction_active: bool
    mech_rad: float
    monitor_s: float
    hinge_moment_nm: float
    """last finite hinge moment (replaces a non-finite input)"""


class AxisOutputs(NamedTuple):
    """Status of one servo axis after one sample."""

    surface_rad: float
    """achieved surface deflection, rad"""
    servo_rad: float
    """servo output in surface-equivalent rad (differs from the surface by the cable stretch)"""
    current_a: float
    """motor current, inside the band, A"""
    i_max_a: float
    """band edge now (reduced above FL135), A"""
    saturated: bool
    """current demand at the band edge (falls with hysteresis)"""
    torque_limited: bool
    """the static load (hinge moment and safety-pilot force) needs the band edge: beyond it the
    limiter slips and the surface is back-driven (falls with hysteresis)"""
    reduction_active: bool
    """FL135 torque reduction in effect"""
    overpowered: bool
    """torque-limited with the safety pilot pushing against the servo (at least
    ``overpower_min_fraction`` of the band's torque)"""
    fault: bool
    """servo fault: built-in test, non-finite input, or position monitor"""
    headroom_up_a: float
    """current margin to +I_max over the static load current, A (>= 0)"""
    headroom_down_a: float
    """current margin to -I_max, A (>= 0)"""
    headroom_up_rad: float
    """surface increment reachable upwards before the band edge (or the stop), rad (>= 0)"""
    headroom_down_rad: float
    """surface increment reachable downwards, rad (>= 0)"""
    cmd_delayed_rad: float
    """the command the position loop acts on now, rad"""
    rate_limited: bool
    """the rate demand is at the rate limit"""
    engaged: bool
    """clutch in"""
    load_current_a: float
    """current that statically holds the present hinge moment and safety-pilot force, A"""


class ServoAxisCoeffs(NamedTuple):
    """Precomputed per-``dt`` coefficients of one axis (:func:`prepare`)."""

    params: ServoAxisParams
    dt: float
    n_delay: int
    g_nm_a: float
    phi: tuple          # 4x4 engaged transition, row-major
    gam: tuple          # 4x2 engaged input matrix (T_node, H)
    phi_d: tuple        # 2x2 declutched transition
    gam_d: tuple        # 2x3 declutched input matrix (mech, mech', H)
    kp: float
    kv: float
    ki_dt: float
    rate: float
    lo: float
    hi: float
    hyst: float
    hyst_off: float
    op_min: float
    i_max: float
    red_on_m: float
    red_off_m: float
    red_factor: float
    gearing: float
    k_c: float
    c_c: float
    grad: float
    mon_err: float
    mon_time: float
    packed: np.ndarray | None = None
    """all of the above as one read-only float64 row for :func:`axis_step` (:func:`pack_coeffs`)"""


def delay_samples(delay_s: float, dt: float) -> int:
    """Transport delay in whole samples, ``round(delay_s / dt)``."""
    return int(round(delay_s / dt))


def _zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = b.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = a
    aug[:n, n:] = b
    e = expm(aug * dt)
    return e[:n, :n], e[:n, n:]


@functools.lru_cache(maxsize=64)
def prepare(params: ServoAxisParams, dt: float) -> ServoAxisCoeffs:
    """Discretise one axis for sample time ``dt`` (s): transition matrices and loop constants.

    Parameters
    ----------
    params : ServoAxisParams
    dt : float
        Sample time, s (the bench runs 1e-3).

    Returns
    -------
    ServoAxisCoeffs
        Exact ZOH transition of (M1, M2) for the engaged state ``[x_s, x_s', delta, delta']``
        with inputs ``[G i + T_sp, H]``, and of (M2) alone for the declutched state
        ``[delta, delta']`` with inputs ``[mech, mech', H]``.
    """
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt: expected > 0, got {dt!r}")
    p = params
    js, jd = p.servo_inertia_kgm2, p.surface_inertia_kgm2
    k, c = p.cable_stiffness_nm_rad, p.cable_damping_nms_rad
    bs, bd = p.servo_damping_nms_rad, p.surface_damping_nms_rad
    a = np.array([
        [0.0, 1.0, 0.0, 0.0],
        [-k / js, -(c + bs) / js, k / js, c / js],
        [0.0, 0.0, 0.0, 1.0],
        [k / jd, c / jd, -k / jd, -(c + bd) / jd],
    ])
    b = np.array([[0.0, 0.0], [1.0 / js, 0.0], [0.0, 0.0], [0.0, 1.0 / jd]])
    phi, gam = _zoh(a, b, dt)
    a_d = np.array([[0.0, 1.0], [-k / jd, -(c + bd) / jd]])
    b_d = np.array([[0.0, 0.0, 0.0], [k / jd, c / jd, 1.0 / jd]])
    phi_d, gam_d = _zoh(a_d, b_d, dt)
    coeffs = ServoAxisCoeffs(
        params=p, dt=float(dt), n_delay=delay_samples(p.cmd_delay_s, dt),
        g_nm_a=p.torque_per_amp_nm_a,
        phi=tuple(float(v) for v in phi.ravel()), gam=tuple(float(v) for v in gam.ravel()),
        phi_d=tuple(float(v) for v in phi_d.ravel()), gam_d=tuple(float(v) for v in gam_d.ravel()),
        kp=p.pos_gain_1_s, kv=p.rate_gain_a_s_rad, ki_dt=p.rate_int_gain_a_rad * dt,
        rate=p.rate_limit_rad_s, lo=p.stop_min_rad, hi=p.stop_max_rad,
        hyst=1.0 - p.sat_hysteresis, hyst_off=1.0 - 2.0 * p.sat_hysteresis,
        op_min=p.overpower_min_fraction, i_max=p.i_max_a,
        red_on_m=p.reduction_alt_m, red_off_m=p.reduction_alt_m - p.reduction_hysteresis_m,
        red_factor=p.reduction_factor, gearing=p.sp_gearing_m_rad,
        k_c=k, c_c=c, grad=p.hinge_gradient_nm_rad,
        mon_err=p.monitor_error_rad, mon_time=p.monitor_time_s,
    )
    return coeffs._replace(packed=pack_coeffs(coeffs))


def initial_state(params: ServoAxisParams, surface_rad: float = 0.0,
                  hinge_moment_nm: float = 0.0) -> AxisState:
    """Declutched and at rest with the surface at ``surface_rad`` (inside the stops).

    The mechanical controls (and the servo riding on them) sit off the surface by the cable
    stretch, ``surface - H / k_c``, holding the hinge moment ``hinge_moment_nm``.
    """
    surf = min(max(float(surface_rad), params.stop_min_rad), params.stop_max_rad)
    servo = surf - hinge_moment_nm / params.cable_stiffness_nm_rad
    return AxisState(servo_rad=servo, servo_rad_s=0.0, surface_rad=surf, surface_rad_s=0.0,
                     integ_a=0.0, delay_line=(), engaged=False, saturated=False,
                     torque_limited=False, reduction_active=False, mech_rad=servo,
                     monitor_s=0.0, hinge_moment_nm=float(hinge_moment_nm))



# --- the compiled kernel -------------------------------------------------------------------------
# Layouts of the float64 arrays the kernel works on (flags are 0.0 / 1.0). One coefficient row per
# axis comes from pack_coeffs; the state row ends in the transport-delay ring buffer, so its length
# is S_LINE + max(n_delay, 1) (state_size).

# coefficients (pack_coeffs)
C_DT, C_N_DELAY, C_G = 0, 1, 2
C_PHI = 3            # 16: engaged transition, row-major
C_GAM = 19           # 8: engaged input matrix (T_node, H)
C_PHI_D = 27         # 4: declutched transition
C_GAM_D = 31         # 6: declutched input matrix (mech, mech', H)
(C_KP, C_KV, C_KI_DT, C_RATE, C_LO, C_HI, C_HYST, C_HYST_OFF, C_OP_MIN, C_I_MAX, C_RED_ON_M,
 C_RED_OFF_M, C_RED_FACTOR, C_GEARING, C_K_C, C_C_C, C_GRAD, C_MON_ERR, C_MON_TIME) = range(37, 56)
N_COEFF = 56

# state (state_array / state_from_array)
(S_X, S_V, S_D, S_W, S_INTEG, S_ENGAGED, S_SAT, S_TL, S_RED, S_MECH, S_MON, S_H, S_PTR,
 S_LINE_SET) = range(14)
# the first-order model's slots (servo_emulator.first_order): its surface and whether it is selected
S_FO_D, S_FO_ON = 14, 15
S_LINE = 16

# inputs, one per AxisInputs field
I_CMD, I_H, I_ALT, I_ENGAGED, I_MECH, I_FORCE, I_GRAD, I_FAULT = range(8)
N_IN = 8

# outputs, in AxisOutputs field order
(O_SURFACE, O_SERVO, O_CURRENT, O_I_MAX, O_SAT, O_TL, O_RED, O_OVERPOWERED, O_FAULT, O_UP_A, O_DOWN_A,
 O_UP_RAD, O_DOWN_RAD, O_CMD_DELAYED, O_RATE_LIMITED, O_ENGAGED, O_LOAD) = range(17)
N_OUT = 17
_BOOL_OUT = (O_SAT, O_TL, O_RED, O_OVERPOWERED, O_FAULT, O_RATE_LIMITED, O_ENGAGED)


def pack_coeffs(c: ServoAxisCoeffs) -> np.ndarray:
    """The coefficients of :func:`prepare` as one float64 row, indexed by the ``C_*`` constants."""
    row = np.empty(N_COEFF)
    row[C_DT], row[C_N_DELAY], row[C_G] = c.dt, c.n_delay, c.g_nm_a
    row[C_PHI:C_PHI + 16] = c.phi
    row[C_GAM:C_GAM + 8] = c.gam
    row[C_PHI_D:C_PHI_D + 4] = c.phi_d
    row[C_GAM_D:C_GAM_D + 6] = c.gam_d
    row[C_KP:C_MON_TIME + 1] = (c.kp, c.kv, c.ki_dt, c.rate, c.lo, c.hi, c.hyst, c.hyst_off, c.op_min,
                                c.i_max, c.red_on_m, c.red_off_m, c.red_factor, c.gearing, c.k_c, c.c_c,
                                c.grad, c.mon_err, c.mon_time)
    return row


def state_size(n_delay: int) -> int:
    """Length of a state row for a transport delay of ``n_delay`` samples."""
    return S_LINE + max(int(n_delay), 1)


def state_array(state: AxisState, n_delay: int, out: np.ndarray | None = None) -> np.ndarray:
    """Write ``state`` into a state row (oldest delayed command first in the ring buffer)."""
    row = np.zeros(state_size(n_delay)) if out is None else out
    line = state.delay_line
    if line and len(line) != n_delay:
        raise ValueError(f"delay_line: expected {n_delay} commands (or none), got {len(line)}")
    row[:S_LINE_SET + 1] = (state.servo_rad, state.servo_rad_s, state.surface_rad, state.surface_rad_s,
                            state.integ_a, state.engaged, state.saturated, state.torque_limited,
                            state.reduction_active, state.mech_rad, state.monitor_s, state.hinge_moment_nm,
                            0.0, 1.0 if line else 0.0)
    if line:
        row[S_LINE:S_LINE + n_delay] = line
    return row


def state_from_array(row: np.ndarray, n_delay: int) -> AxisState:
    """The :class:`AxisState` of a state row."""
    v = row.tolist()
    if v[S_LINE_SET] and n_delay:
        ptr = int(v[S_PTR])
        ring = v[S_LINE:S_LINE + n_delay]
        line = tuple(ring[ptr:] + ring[:ptr])
    else:
        line = ()
    return AxisState(servo_rad=v[S_X], servo_rad_s=v[S_V], surface_rad=v[S_D], surface_rad_s=v[S_W],
                     integ_a=v[S_INTEG], delay_line=line, engaged=v[S_ENGAGED] != 0.0,
                     saturated=v[S_SAT] != 0.0, torque_limited=v[S_TL] != 0.0,
                     reduction_active=v[S_RED] != 0.0, mech_rad=v[S_MECH], monitor_s=v[S_MON],
                     hinge_moment_nm=v[S_H])


def outputs_from_array(row: np.ndarray) -> AxisOutputs:
    """The :class:`AxisOutputs` of an output row."""
    v = row.tolist()
    for k in _BOOL_OUT:
        v[k] = v[k] != 0.0
    return AxisOutputs._make(v)


def write_inputs(row: np.ndarray, inputs: AxisInputs) -> None:
    """Write ``inputs`` into an input row (``I_*``)."""
    row[:] = inputs  # the AxisInputs fields are in I_* order; booleans become 0.0 / 1.0


@njit(cache=True)
def axis_step(c, s, cmd, h, alt, engaged, mech, force, grad, fault_inject, out):
    """Advance one axis by one sample in place: the kernel of :func:`step`.

    Parameters
    ----------
    c : float64 array (N_COEFF,)
        :func:`pack_coeffs` of the axis (its ``dt`` is the sample time).
    s : float64 array (state_size(n_delay),)
        State row, advanced in place.
    cmd, h, alt, engaged, mech, force, grad, fault_inject : float
        The :class:`AxisInputs` fields (``engaged`` and ``fault_inject`` non-zero for true).
    out : float64 array (N_OUT,)
        Receives the :class:`AxisOutputs` fields.
    """
    fault = fault_inject != 0.0
    if not math.isfinite(h):
        fault = True
        h = s[S_H]
    if not math.isfinite(force):
        fault = True
        force = 0.0
    t_sp = force * c[C_GEARING]

    # torque reduction above FL135, with hysteresis (DESIGN 2.1)
    red = s[S_RED] != 0.0
    if math.isfinite(alt):
        red = alt > c[C_RED_OFF_M] if red else alt >= c[C_RED_ON_M]
    i_max = c[C_I_MAX] * c[C_RED_FACTOR] if red else c[C_I_MAX]
    g = c[C_G]
    lo = c[C_LO]
    hi = c[C_HI]

    x, v, d, w = s[S_X], s[S_V], s[S_D], s[S_W]
    eng = engaged != 0.0
    rate_limited = False
    saturated = False
    torque_limited = False
    overpowered = False
    monitor_s = 0.0

    if eng:
        n_delay = int(c[C_N_DELAY])
        integ = s[S_INTEG]
        if s[S_ENGAGED] == 0.0:
            # bumpless take-over: hold the present cable tension, command the present position
            integ = -(c[C_K_C] * (d - x) + c[C_C_C] * (w - v) + t_sp) / g
            integ = i_max if integ > i_max else (-i_max if integ < -i_max else integ)
            for k in range(n_delay):
                s[S_LINE + k] = x
            s[S_PTR] = 0.0
            s[S_LINE_SET] = 1.0
        ptr = int(s[S_PTR])
        if not math.isfinite(cmd):
            # hold the last good command (or, without a delay line, the present position)
            fault = True
            if n_delay:
                cmd = s[S_LINE + (ptr - 1) % n_delay]
            else:
                cmd = x
        if n_delay:
            cmd_d = s[S_LINE + ptr]
            s[S_LINE + ptr] = cmd
            s[S_PTR] = (ptr + 1) % n_delay
        else:
            cmd_d = cmd

        # position loop -> rate demand, rate limit
        rate = c[C_RATE]
        v_ref = c[C_KP] * (cmd_d - x)
        if v_ref > rate:
            v_ref = rate
            rate_limited = True
        elif v_ref < -rate:
            v_ref = -rate
            rate_limited = True
        # rate PI -> current demand, clamp to the band with conditional integration
        ev = v_ref - v
        i_dem = c[C_KV] * ev + integ
        if i_dem > i_max:
            i = i_max
            clipped = True
            if ev < 0.0:
                integ += c[C_KI_DT] * ev
        elif i_dem < -i_max:
            i = -i_max
            clipped = True
            if ev > 0.0:
                integ += c[C_KI_DT] * ev
        else:
            i = i_dem
            clipped = False
            integ += c[C_KI_DT] * ev
        if integ > i_max:
            integ = i_max
        elif integ < -i_max:
            integ = -i_max
        mag = i_dem if i_dem >= 0.0 else -i_dem
        saturated = clipped or (s[S_SAT] != 0.0 and mag > c[C_HYST] * i_max)

        # mechanics (M1, M2), exact ZOH
        u = g * i + t_sp
        p, q = C_PHI, C_GAM
        x, v, d, w = (
            c[p] * x + c[p + 1] * v + c[p + 2] * d + c[p + 3] * w + c[q] * u + c[q + 1] * h,
            c[p + 4] * x + c[p + 5] * v + c[p + 6] * d + c[p + 7] * w + c[q + 2] * u + c[q + 3] * h,
            c[p + 8] * x + c[p + 9] * v + c[p + 10] * d + c[p + 11] * w + c[q + 4] * u + c[q + 5] * h,
            c[p + 12] * x + c[p + 13] * v + c[p + 14] * d + c[p + 15] * w + c[q + 6] * u + c[q + 7] * h,
        )

        # torque limit: the static load (air and safety pilot) needs the band edge
        load = -(h + t_sp) / g
        lmag = load if load >= 0.0 else -load
        torque_limited = lmag >= c[C_HYST] * i_max or (s[S_TL] != 0.0 and lmag >= c[C_HYST_OFF] * i_max)
        # overpowered: at the limit, with the safety pilot pushing against the servo
        if torque_limited and (t_sp if t_sp >= 0.0 else -t_sp) >= c[C_OP_MIN] * g * i_max:
            overpowered = (t_sp > 0.0) == (load < 0.0)

        # position monitor: a servo that misses its command while nothing limits it is faulty
        err = cmd_d - x
        if not (rate_limited or saturated) and (err if err >= 0.0 else -err) > c[C_MON_ERR]:
            monitor_s = s[S_MON] + c[C_DT]
            if monitor_s >= c[C_MON_TIME]:
                fault = True
        mech = x
    else:
        if not math.isfinite(mech):
            fault = True
            mech = s[S_MECH]
        vm = (mech - s[S_MECH]) / c[C_DT]
        p, q = C_PHI_D, C_GAM_D
        d, w = (c[p] * d + c[p + 1] * w + c[q] * mech + c[q + 1] * vm + c[q + 2] * h,
                c[p + 2] * d + c[p + 3] * w + c[q + 3] * mech + c[q + 4] * vm + c[q + 5] * h)
        x, v = mech, vm
        integ = 0.0
        i = 0.0
        cmd_d = cmd if math.isfinite(cmd) else x
        load = -(h + t_sp) / g

    # mechanical stops (inelastic)
    if d > hi:
        d = hi
        if w > 0.0:
            w = 0.0
    elif d < lo:
        d = lo
        if w < 0.0:
            w = 0.0

    # headroom to the band edges over the static load, in A and in surface rad
    up_a = i_max - load
    dn_a = i_max + load
    up_a = up_a if up_a > 0.0 else 0.0
    dn_a = dn_a if dn_a > 0.0 else 0.0
    if not (math.isfinite(grad) and grad < 0.0):
        grad = c[C_GRAD]
    up_rad = up_a * g / -grad
    dn_rad = dn_a * g / -grad
    room = hi - d
    up_rad = up_rad if up_rad < room else room
    room = d - lo
    dn_rad = dn_rad if dn_rad < room else room

    out[O_SURFACE] = d
    out[O_SERVO] = x
    out[O_CURRENT] = i
    out[O_I_MAX] = i_max
    out[O_SAT] = 1.0 if saturated else 0.0
    out[O_TL] = 1.0 if torque_limited else 0.0
    out[O_RED] = 1.0 if red else 0.0
    out[O_OVERPOWERED] = 1.0 if overpowered else 0.0
    out[O_FAULT] = 1.0 if fault else 0.0
    out[O_UP_A] = up_a
    out[O_DOWN_A] = dn_a
    out[O_UP_RAD] = up_rad
    out[O_DOWN_RAD] = dn_rad
    out[O_CMD_DELAYED] = cmd_d
    out[O_RATE_LIMITED] = 1.0 if rate_limited else 0.0
    out[O_ENGAGED] = 1.0 if eng else 0.0
    out[O_LOAD] = load

    s[S_X] = x
    s[S_V] = v
    s[S_D] = d
    s[S_W] = w
    s[S_INTEG] = integ
    s[S_ENGAGED] = out[O_ENGAGED]
    s[S_SAT] = out[O_SAT]
    s[S_TL] = out[O_TL]
    s[S_RED] = out[O_RED]
    s[S_MECH] = mech
    s[S_MON] = monitor_s
    s[S_H] = h


def step(coeffs: ServoAxisCoeffs | ServoAxisParams, state: AxisState, inputs: AxisInputs,
         dt: float) -> tuple[AxisOutputs, AxisState]:
    """Advance one axis by one sample ``dt`` (s).

    The pure, tuple-in tuple-out face of :func:`axis_step` (a hot loop keeps its state in an array
    and calls the kernel itself, see :class:`servo_emulator.bank.ServoBank`).

    Parameters
    ----------
    coeffs : ServoAxisCoeffs or ServoAxisParams
        From :func:`prepare` (parameters are prepared, and cached, on the fly).
    state : AxisState
    inputs : AxisInputs
    dt : float
        Sample time, s; must be the one ``coeffs`` were prepared for (else re-prepared).

    Returns
    -------
    (AxisOutputs, AxisState)
    """
    c = coeffs
    if type(c) is not ServoAxisCoeffs:
        c = prepare(c, dt)
    elif dt != c.dt:
        c = prepare(c.params, dt)
    s = state_array(state, c.n_delay)
    out = np.empty(N_OUT)
    u = inputs
    axis_step(c.packed, s, float(u.cmd_rad), float(u.hinge_moment_nm), float(u.pressure_alt_m),
              1.0 if u.engaged else 0.0, float(u.mech_rad), float(u.sp_force_n), float(u.hinge_gradient_nm_rad),
              1.0 if u.fault_inject else 0.0, out)
    return outputs_from_array(out), state_from_array(s, c.n_delay)
