"""The non-linear servo model of :mod:`servo_emulator.model`, stepped for N independent runs at once.

The same signal flow and the same order of operations as the scalar
:func:`servo_emulator.model.step` (transport delay, position P, rate limit, rate PI with the
current clamp and conditional integration, exact ZOH mechanics, stops, saturation and torque-limit
flags with hysteresis, FL135 torque reduction, position monitor), over arrays with a leading batch
axis. Each run has its own coefficients (:func:`servo_emulator.model.prepare` per run), so a batch
may mix servo parameters. The tests hold a batch to the scalar model within 1e-12 rad.

What is left out: non-finite inputs (the scalar model's built-in-test faults for a NaN command or
hinge moment; a batch run is numerically clean or it is wrong) and the headroom outputs (the
bench's status frames do not carry them to the law). The safety pilot's force is kept, so the
torque-limit and overpower flags are the scalar model's.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np

from servo_emulator import model as nl
from servo_emulator.params import ServoAxisParams

__all__ = ["BatchServoAxis", "BatchServoOutputs"]

_COEFF_SCALARS = ("g_nm_a", "kp", "kv", "ki_dt", "rate", "lo", "hi", "hyst", "hyst_off", "op_min", "i_max",
                  "red_on_m", "red_off_m", "red_factor", "gearing", "k_c", "c_c", "mon_err", "mon_time")


class BatchServoOutputs(NamedTuple):
    """One sample of N servo axes; every field shape ``(N,)``."""

    surface_rad: np.ndarray
    servo_rad: np.ndarray
    current_a: np.ndarray
    i_max_a: np.ndarray
    saturated: np.ndarray
    torque_limited: np.ndarray
    reduction_active: np.ndarray
    overpowered: np.ndarray
    fault: np.ndarray
    cmd_delayed_rad: np.ndarray
    rate_limited: np.ndarray
    engaged: np.ndarray
    load_current_a: np.ndarray


class BatchServoAxis:
    """N servo axes (one per run) with their state; :meth:`step` advances all by one sample.

    Parameters
    ----------
    params : ServoAxisParams or sequence of N
    n : int
        Batch size.
    dt : float
        Sample time, s (the same for every run).
    surface_rad, hinge_moment_nm : array_like, shape (N,) or scalar
        Initial state as :func:`servo_emulator.model.initial_state`: declutched, at rest.
    """

    def __init__(self, params: ServoAxisParams | Sequence[ServoAxisParams], n: int, dt: float = 1e-3,
                 surface_rad=0.0, hinge_moment_nm=0.0) -> None:
        plist = [params] * n if isinstance(params, ServoAxisParams) else list(params)
        if len(plist) != n:
            raise ValueError(f"params: expected {n} (one per run), got {len(plist)}")
        coeffs = [nl.prepare(p, float(dt)) for p in plist]
        delays = {c.n_delay for c in coeffs}
        if len(delays) != 1:
            raise ValueError(f"cmd_delay_s: expected one transport delay in samples for the whole batch, got {sorted(delays)}")
        self.n = n
        self.dt = float(dt)
        self.n_delay = delays.pop()
        for key in _COEFF_SCALARS:
            setattr(self, key, np.array([getattr(c, key) for c in coeffs], dtype=float))
        self.phi = np.array([c.phi for c in coeffs]).T.copy()      # (16, N)
        self.gam = np.array([c.gam for c in coeffs]).T.copy()      # (8, N)
        self.phi_d = np.array([c.phi_d for c in coeffs]).T.copy()  # (4, N)
        self.gam_d = np.array([c.gam_d for c in coeffs]).T.copy()  # (6, N)
        self.reset(surface_rad, hinge_moment_nm)

    def reset(self, surface_rad=0.0, hinge_moment_nm=0.0) -> None:
        """Declutched and at rest, as :func:`servo_emulator.model.initial_state`."""
        n = self.n
        surf = np.minimum(np.maximum(np.broadcast_to(np.asarray(surface_rad, dtype=float), (n,)), self.lo), self.hi)
        h0 = np.broadcast_to(np.asarray(hinge_moment_nm, dtype=float), (n,)).copy()
        self.x = surf - h0 / self.k_c
        self.v = np.zeros(n)
        self.d = surf.copy()
        self.w = np.zeros(n)
        self.integ = np.zeros(n)
        self.line = np.zeros((max(self.n_delay, 1), n))
        self.ptr = 0
        self.engaged = np.zeros(n, dtype=bool)
        self.saturated = np.zeros(n, dtype=bool)
        self.torque_limited = np.zeros(n, dtype=bool)
        self.reduction = np.zeros(n, dtype=bool)
        self.mech = self.x.copy()
        self.monitor_s = np.zeros(n)
        self.hinge = h0

    def step(self, cmd_rad, hinge_moment_nm, pressure_alt_m, engaged, mech_rad, sp_force_n=0.0,
             fault_inject=False) -> BatchServoOutputs:
        """Advance every axis by one sample; arguments are arrays of shape (N,) (or scalars).

        Same meaning as :class:`servo_emulator.model.AxisInputs`.
        """
        n = self.n
        cmd = np.asarray(cmd_rad, dtype=float)
        h = np.asarray(hinge_moment_nm, dtype=float)
        alt = np.asarray(pressure_alt_m, dtype=float)
        eng = np.broadcast_to(np.asarray(engaged, dtype=bool), (n,))
        mech_in = np.asarray(mech_rad, dtype=float)
        no_force = np.isscalar(sp_force_n) and sp_force_n == 0.0
        t_sp = 0.0 if no_force else np.asarray(sp_force_n, dtype=float) * self.gearing
        fault = np.zeros(n, dtype=bool) if fault_inject is False else np.array(
            np.broadcast_to(np.asarray(fault_inject, dtype=bool), (n,)))

        # torque reduction above FL135, with hysteresis
        red = np.where(self.reduction, alt > self.red_off_m, alt >= self.red_on_m)
        i_max = np.where(red, self.i_max * self.red_factor, self.i_max)
        g = self.g_nm_a
        x, v, d, w = self.x, self.v, self.d, self.w
        any_eng = bool(eng.any())
        all_eng = bool(eng.all())
        zeros = np.zeros(n, dtype=bool)
        load = -(h + t_sp) / g

        if any_eng:
            integ = self.integ
            first = eng & ~self.engaged
            if first.any():
                # bumpless take-over: hold the present cable tension, command the present position
                take = -(self.k_c * (d - x) + self.c_c * (w - v) + t_sp) / g
                take = np.minimum(np.maximum(take, -i_max), i_max)
                integ = np.where(first, take, integ)
                if self.n_delay:
                    self.line[:, first] = x[first]
            if self.n_delay:
                cmd_d = self.line[self.ptr].copy()
                self.line[self.ptr] = cmd
                ptr_next = (self.ptr + 1) % self.n_delay
            else:
                cmd_d = cmd
                ptr_next = 0
            v_ref = self.kp * (cmd_d - x)
            rate_lim_e = np.abs(v_ref) > self.rate
            v_ref = np.minimum(np.maximum(v_ref, -self.rate), self.rate)
            ev = v_ref - v
            i_dem = self.kv * ev + integ
            hi = i_dem > i_max
            lo = i_dem < -i_max
            i_e = np.where(hi, i_max, np.where(lo, -i_max, i_dem))
            clipped = hi | lo
            grow = ~((hi & (ev >= 0.0)) | (lo & (ev <= 0.0)))
            integ_e = np.where(grow, integ + self.ki_dt * ev, integ)
            integ_e = np.minimum(np.maximum(integ_e, -i_max), i_max)
            sat_e = clipped | (self.saturated & (np.abs(i_dem) > self.hyst * i_max))
            u = g * i_e + t_sp
            p_, q_ = self.phi, self.gam
            xe = p_[0] * x + p_[1] * v + p_[2] * d + p_[3] * w + q_[0] * u + q_[1] * h
            ve = p_[4] * x + p_[5] * v + p_[6] * d + p_[7] * w + q_[2] * u + q_[3] * h
            de = p_[8] * x + p_[9] * v + p_[10] * d + p_[11] * w + q_[4] * u + q_[5] * h
            we = p_[12] * x + p_[13] * v + p_[14] * d + p_[15] * w + q_[6] * u + q_[7] * h
            lmag = np.abs(load)
            tl_e = (lmag >= self.hyst * i_max) | (self.torque_limited & (lmag >= self.hyst_off * i_max))
            if no_force:
                op_e = zeros
            else:
                op_e = tl_e & (np.abs(t_sp) >= self.op_min * g * i_max) & ((t_sp > 0.0) == (load < 0.0))
            err = np.abs(cmd_d - xe)
            watch = ~(rate_lim_e | sat_e) & (err > self.mon_err)
            mon_e = np.where(watch, self.monitor_s + self.dt, 0.0)
            fault_e = watch & (mon_e >= self.mon_time)
        if not all_eng:
            vm = (mech_in - self.mech) / self.dt
            p_, q_ = self.phi_d, self.gam_d
            dd = p_[0] * d + p_[1] * w + q_[0] * mech_in + q_[1] * vm + q_[2] * h
            wd = p_[2] * d + p_[3] * w + q_[3] * mech_in + q_[4] * vm + q_[5] * h

        if all_eng:
            x, v, d, w = xe, ve, de, we
            integ, i, cmd_out = integ_e, i_e, cmd_d
            saturated, torque_limited, overpowered, rate_limited = sat_e, tl_e, op_e, rate_lim_e
            monitor_s = mon_e
            fault |= fault_e
            mech = xe
        elif not any_eng:
            x, v, d, w = np.array(np.broadcast_to(mech_in, (n,))), vm, dd, wd
            integ = np.zeros(n)
            i = np.zeros(n)
            cmd_out = np.array(np.broadcast_to(cmd, (n,)))
            saturated = torque_limited = overpowered = rate_limited = zeros
            monitor_s = np.zeros(n)
            mech = x.copy()
        else:
            x = np.where(eng, xe, mech_in)
            v = np.where(eng, ve, vm)
            d = np.where(eng, de, dd)
            w = np.where(eng, we, wd)
            integ = np.where(eng, integ_e, 0.0)
            i = np.where(eng, i_e, 0.0)
            cmd_out = np.where(eng, cmd_d, cmd)
            saturated, torque_limited = sat_e & eng, tl_e & eng
            overpowered, rate_limited = op_e & eng, rate_lim_e & eng
            monitor_s = np.where(eng, mon_e, 0.0)
            fault |= fault_e & eng
            mech = x.copy()
        if any_eng and self.n_delay:
            self.ptr = ptr_next

        # mechanical stops (inelastic)
        above = d > self.hi
        below = d < self.lo
        d = np.where(above, self.hi, np.where(below, self.lo, d))
        w = np.where((above & (w > 0.0)) | (below & (w < 0.0)), 0.0, w)

        self.x, self.v, self.d, self.w, self.integ = x, v, d, w, integ
        self.engaged = eng.copy()
        self.saturated, self.torque_limited, self.reduction = saturated, torque_limited, red
        self.mech, self.monitor_s, self.hinge = mech, monitor_s, np.array(np.broadcast_to(h, (n,)))
        return BatchServoOutputs(surface_rad=d, servo_rad=x, current_a=i, i_max_a=i_max, saturated=saturated,
                                 torque_limited=torque_limited, reduction_active=red, overpowered=overpowered,
                                 fault=fault, cmd_delayed_rad=cmd_out, rate_limited=rate_limited,
                                 engaged=self.engaged, load_current_a=load)
