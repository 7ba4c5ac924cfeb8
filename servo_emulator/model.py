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

The step is pure: ``step(coeffs, state, inputs, dt) -> (outputs, state)``; it costs a few
microseconds (``tools/bench_servo.py``).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np
from scipy.linalg import expm

from servo_emulator.params import ServoAxisParams

__all__ = ["AxisInputs", "AxisState", "AxisOutputs", "ServoAxisCoeffs", "prepare",
           "initial_state", "step", "delay_samples"]

_isfinite = math.isfinite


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
    return ServoAxisCoeffs(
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


def step(coeffs: ServoAxisCoeffs | ServoAxisParams, state: AxisState, inputs: AxisInputs,
         dt: float) -> tuple[AxisOutputs, AxisState]:
    """Advance one axis by one sample ``dt`` (s).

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

    fault = bool(inputs.fault_inject)
    cmd = inputs.cmd_rad
    h = inputs.hinge_moment_nm
    if not _isfinite(h):
        fault = True
        h = state.hinge_moment_nm
    force = inputs.sp_force_n
    if not _isfinite(force):
        fault = True
        force = 0.0
    t_sp = force * c.gearing

    # torque reduction above FL135, with hysteresis (DESIGN 2.1)
    alt = inputs.pressure_alt_m
    red = state.reduction_active
    if _isfinite(alt):
        red = alt > c.red_off_m if red else alt >= c.red_on_m
    i_max = c.i_max * c.red_factor if red else c.i_max
    g = c.g_nm_a

    x, v, d, w = state.servo_rad, state.servo_rad_s, state.surface_rad, state.surface_rad_s
    engaged = bool(inputs.engaged)
    rate_limited = False
    saturated = False
    torque_limited = False
    overpowered = False
    monitor_s = 0.0
    line = state.delay_line

    if engaged:
        integ = state.integ_a
        if not state.engaged:
            # bumpless take-over: hold the present cable tension, command the present position
            integ = -(c.k_c * (d - x) + c.c_c * (w - v) + t_sp) / g
            integ = i_max if integ > i_max else (-i_max if integ < -i_max else integ)
            line = (x,) * c.n_delay
        if not _isfinite(cmd):
            # hold the last good command (or, without a delay line, the present position)
            fault = True
            cmd = line[-1] if line else x
        if c.n_delay:
            cmd_d = line[0]
            line = line[1:] + (cmd,)
        else:
            cmd_d = cmd

        # position loop -> rate demand, rate limit
        v_ref = c.kp * (cmd_d - x)
        if v_ref > c.rate:
            v_ref = c.rate
            rate_limited = True
        elif v_ref < -c.rate:
            v_ref = -c.rate
            rate_limited = True
        # rate PI -> current demand, clamp to the band with conditional integration
        ev = v_ref - v
        i_dem = c.kv * ev + integ
        if i_dem > i_max:
            i = i_max
            clipped = True
            if ev < 0.0:
                integ += c.ki_dt * ev
        elif i_dem < -i_max:
            i = -i_max
            clipped = True
            if ev > 0.0:
                integ += c.ki_dt * ev
        else:
            i = i_dem
            clipped = False
            integ += c.ki_dt * ev
        if integ > i_max:
            integ = i_max
        elif integ < -i_max:
            integ = -i_max
        mag = i_dem if i_dem >= 0.0 else -i_dem
        saturated = clipped or (state.saturated and mag > c.hyst * i_max)

        # mechanics (M1, M2), exact ZOH
        u = g * i + t_sp
        p_, q_ = c.phi, c.gam
        x, v, d, w = (
            p_[0] * x + p_[1] * v + p_[2] * d + p_[3] * w + q_[0] * u + q_[1] * h,
            p_[4] * x + p_[5] * v + p_[6] * d + p_[7] * w + q_[2] * u + q_[3] * h,
            p_[8] * x + p_[9] * v + p_[10] * d + p_[11] * w + q_[4] * u + q_[5] * h,
            p_[12] * x + p_[13] * v + p_[14] * d + p_[15] * w + q_[6] * u + q_[7] * h,
        )

        # torque limit: the static load (air and safety pilot) needs the band edge
        load = -(h + t_sp) / g
        lmag = load if load >= 0.0 else -load
        torque_limited = lmag >= c.hyst * i_max or (state.torque_limited
                                                    and lmag >= c.hyst_off * i_max)
        # overpowered: at the limit, with the safety pilot pushing against the servo
        if torque_limited and (t_sp if t_sp >= 0.0 else -t_sp) >= c.op_min * g * i_max:
            overpowered = (t_sp > 0.0) == (load < 0.0)

        # position monitor: a servo that misses its command while nothing limits it is faulty
        err = cmd_d - x
        if not (rate_limited or saturated) and (err if err >= 0.0 else -err) > c.mon_err:
            monitor_s = state.monitor_s + c.dt
            if monitor_s >= c.mon_time:
                fault = True
        mech = x
    else:
        mech = inputs.mech_rad
        if not _isfinite(mech):
            fault = True
            mech = state.mech_rad
        vm = (mech - state.mech_rad) / c.dt
        p_, q_ = c.phi_d, c.gam_d
        d, w = (p_[0] * d + p_[1] * w + q_[0] * mech + q_[1] * vm + q_[2] * h,
                p_[2] * d + p_[3] * w + q_[3] * mech + q_[4] * vm + q_[5] * h)
        x, v = mech, vm
        integ = 0.0
        i = 0.0
        cmd_d = cmd if _isfinite(cmd) else x
        load = -(h + t_sp) / g

    # mechanical stops (inelastic)
    if d > c.hi:
        d = c.hi
        if w > 0.0:
            w = 0.0
    elif d < c.lo:
        d = c.lo
        if w < 0.0:
            w = 0.0

    # headroom to the band edges over the static load, in A and in surface rad
    up_a = i_max - load
    dn_a = i_max + load
    up_a = up_a if up_a > 0.0 else 0.0
    dn_a = dn_a if dn_a > 0.0 else 0.0
    grad = inputs.hinge_gradient_nm_rad
    if not (_isfinite(grad) and grad < 0.0):
        grad = c.grad
    up_rad = up_a * g / -grad
    dn_rad = dn_a * g / -grad
    room = c.hi - d
    up_rad = up_rad if up_rad < room else room
    room = d - c.lo
    dn_rad = dn_rad if dn_rad < room else room

    out = AxisOutputs(
        surface_rad=d, servo_rad=x, current_a=i, i_max_a=i_max,
        saturated=saturated, torque_limited=torque_limited, reduction_active=red,
        overpowered=overpowered, fault=fault,
        headroom_up_a=up_a, headroom_down_a=dn_a, headroom_up_rad=up_rad, headroom_down_rad=dn_rad,
        cmd_delayed_rad=cmd_d, rate_limited=rate_limited, engaged=engaged, load_current_a=load,
    )
    new = AxisState(servo_rad=x, servo_rad_s=v, surface_rad=d, surface_rad_s=w, integ_a=integ,
                    delay_line=line, engaged=engaged, saturated=saturated,
                    torque_limited=torque_limited, reduction_active=red, mech_rad=mech,
                    monitor_s=monitor_s, hinge_moment_nm=h)
    return out, new
