"""The control law's step (:func:`vsis_hil.control.law.law_step`) for N independent runs at once.

Every run keeps the coefficients the scalar code designs for it
(:func:`vsis_hil.control.law.design_coefficients`: filters, reference models, stick scaling,
allocation model), stacked into arrays with a trailing batch axis; the stages are those of
:func:`~vsis_hil.control.law.law_step`, in the same order, with the same formulas:

1. sensor filters (first order; the one second-order filter shared by the angular accelerations
   and the measured deflections, so ``omega_dot_0`` and ``delta_0`` stay synchronised);
2. allocation at the measured dynamic pressure, recomputed past the threshold. ``B = J^-1 Mc`` is
   linear in the dynamic pressure, so ``B = qbar B_1`` and its inverse ``B_1^-1 / qbar`` (equal to the
   scalar inverse to round-off);
3. stick shaping and delay; 4. pseudo-control hedging (eq. 13) against the actuator model;
5. reference models (eq. 14-17), tracking the aircraft until engaged; (6. the sideslip controller
feeds only the rudder, which the 2-axis allocation does not command); 7. linear controller (eq. 18-20) and the Euler-to-body mapping; 8. INDI (eq. 11) with the engage
fade; 9. integrators with anti-windup.

Scope: the 2-axis allocation (aileron and elevator servos, no rudder servo: the bench's default
servo fit), no CAPR mode (the batch flies FULL; CAPR is the reference model alone) and no
run-time settings changes (each run's settings are fixed for the run). The tests hold a batch to
N scalar :class:`~vsis_hil.control.law.ControlLaw` runs within 1e-12 rad.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from vsis_hil.control.law import LawCoefficients, LawInputs, initial_state
from vsis_hil.errors import ConfigError

__all__ = ["BatchLaw", "LP1_CHANNELS"]

#: first-order filter channels, in the scalar law's order
LP1_CHANNELS = ("p_rad_s", "q_rad_s", "r_rad_s", "phi_rad", "theta_rad", "tas_m_s", "alpha_rad",
                "beta_rad", "alt_m", "ny_g")

_RHO0 = 1.225
_T0 = 288.15
_LAPSE = 0.0065
_G0 = 9.80665
_R = 287.05287
_H_TROP = 11000.0
_EXP_TROP = _G0 / (_R * _LAPSE) - 1.0
_T_TROP = _T0 - _LAPSE * _H_TROP
_RHO_TROP = _RHO0 * (_T_TROP / _T0) ** _EXP_TROP
_TWO_PI = 2.0 * math.pi


def isa_density_array(alt_m: np.ndarray) -> np.ndarray:
    """:func:`vsis_hil.control.model.isa_density` over an array (same constants)."""
    if alt_m.max() <= _H_TROP:
        return _RHO0 * (1.0 - _LAPSE * alt_m / _T0) ** _EXP_TROP
    return np.where(alt_m <= _H_TROP, _RHO0 * (1.0 - _LAPSE * np.minimum(alt_m, _H_TROP) / _T0) ** _EXP_TROP,
                    _RHO_TROP * np.exp(-_G0 * (np.maximum(alt_m, _H_TROP) - _H_TROP) / (_R * _T_TROP)))


def _wrap_pi(a: np.ndarray) -> np.ndarray:
    inside = (a > -math.pi) & (a <= math.pi)
    if inside.all():
        return a
    return np.where(inside, a, a - _TWO_PI * np.round(a / _TWO_PI))


def _floor_cos(c: np.ndarray, cos_min: np.ndarray) -> np.ndarray:
    return np.where(np.abs(c) >= cos_min, c, np.where(c >= 0, cos_min, -cos_min))


class BatchLaw:
    """N control laws with their coefficients and state.

    Parameters
    ----------
    coeffs : sequence of N LawCoefficients
        One per run, from :func:`~vsis_hil.control.law.design_coefficients`.
    measured : sequence of N LawInputs
        The first measurement of each run (the scalar law's :meth:`ControlLaw.reset` at its first step).
    """

    def __init__(self, coeffs: Sequence[LawCoefficients], measured: Sequence[LawInputs]) -> None:
        n = len(coeffs)
        if n == 0 or len(measured) != n:
            raise ValueError(f"expected one measurement per run, got {len(measured)} for {n} runs")
        self.n = n
        c0 = coeffs[0]
        for c in coeffs:
            if c.params.indi.rudder_servo:
                raise ConfigError("control.indi.rudder_servo", "expected the 2-axis allocation (no rudder servo) "
                                                               "in the batch path, got a rudder servo")
            if c.settings.capr_mode:
                raise ConfigError("control.settings.capr_mode", "expected FULL in the batch path, got CAPR mode")
            if c.params.dt_s != c0.params.dt_s:
                raise ConfigError("control.dt_s", f"expected one sample time for the batch, got {c.params.dt_s} "
                                                  f"and {c0.params.dt_s}")
        self.dt_s = c0.params.dt_s
        col = lambda f: np.array([f(c) for c in coeffs], dtype=float)  # noqa: E731

        # 1. filters: coefficient rows (order + 1) of shape (channels, N)
        self.lp1_b = np.stack([c.lp1.b for c in coeffs], axis=-1)
        self.lp1_a = np.stack([c.lp1.a for c in coeffs], axis=-1)
        self.lp2_b = np.stack([c.lp2.b for c in coeffs], axis=-1)
        self.lp2_a = np.stack([c.lp2.a for c in coeffs], axis=-1)
        if c0.lp1.order != 1 or c0.lp2.order != 2:
            raise ConfigError("filters", "expected first- and second-order sensor filters")
        # 2. allocation: B_1 = J^-1 Mc per Pa; its 2-axis inverse per Pa
        b1 = []
        g1 = []
        for c in coeffs:
            b = np.linalg.solve(c.model.j, c.model.mc_per_qbar)
            b1.append(b)
            g1.append(np.linalg.inv(b[:2, :2]))
        self.b1 = np.stack(b1, axis=-1)   # (3, 3, N)
        self.g1 = np.stack(g1, axis=-1)   # (2, 2, N)
        self.qbar_min = col(lambda c: c.params.indi.qbar_min_pa)
        self.qbar_thr = col(lambda c: c.params.indi.qbar_threshold_rel)
        # 3. stick
        self.pitch_scale = col(lambda c: c.pitch_scale)
        self.roll_scale = col(lambda c: c.roll_scale)
        self.gain_q = col(lambda c: c.settings.stick_gain_pitch)
        self.gain_p = col(lambda c: c.settings.stick_gain_roll)
        self.need_hands = np.array([c.params.stick.requires_hands_on for c in coeffs])
        self.delay = np.array([c.delay_samples for c in coeffs], dtype=int)
        self.buffer_len = max(c.buffer_len for c in coeffs)
        self.pch = col(lambda c: float(c.settings.pch))
        # 5. reference models: continuous coefficients and the discrete matrices
        for axis in ("pitch", "roll"):
            ms = [getattr(c, axis) for c in coeffs]
            setattr(self, f"{axis}_n1", np.array([m.n1 for m in ms]))
            setattr(self, f"{axis}_d1", np.array([m.d1 for m in ms]))
            setattr(self, f"{axis}_ad", np.stack([np.array(m.ad) for m in ms], axis=-1))  # (3, 3, N)
            setattr(self, f"{axis}_bd", np.stack([np.array(m.bd) for m in ms], axis=-1))  # (3, 2, N)
        # 6.-9.
        g = [c.params.gains for c in coeffs]
        self.k_phi = np.array([x.k_phi for x in g])
        self.k_phi_i = np.array([x.k_phi_i for x in g])
        self.k_phi_dot = np.array([x.k_phi_dot for x in g])
        self.k_phi_ddot = np.array([x.k_phi_ddot for x in g])
        self.k_theta = np.array([x.k_theta for x in g])
        self.k_theta_i = np.array([x.k_theta_i for x in g])
        self.k_theta_dot = np.array([x.k_theta_dot for x in g])
        self.k_theta_ddot = np.array([x.k_theta_ddot for x in g])
        self.cos_min = col(lambda c: c.params.indi.euler_cos_min)
        self.fade_s = col(lambda c: c.params.indi.engage_fade_s)
        delays = {int(round(c.params.indi.pch_delay_s / c.params.dt_s)) for c in coeffs}
        if len(delays) != 1:
            raise ConfigError("control.indi.pch_delay_s", f"expected one PCH delay for the batch, got {sorted(delays)}")
        self.pch_delay = delays.pop()
        tau = col(lambda c: c.params.indi.pch_actuator_tau_s)
        self.pch_lag = tau > 0.0
        self.pch_a = np.where(self.pch_lag, np.exp(-self.dt_s / np.where(self.pch_lag, tau, 1.0)), 0.0)
        self.reset(coeffs, measured)

    def reset(self, coeffs: Sequence[LawCoefficients], measured: Sequence[LawInputs]) -> None:
        """State of each run at its first measurement (the scalar :func:`initial_state`)."""
        states = [initial_state(c, x) for c, x in zip(coeffs, measured)]
        self.f1 = np.stack([s.f1[0] for s in states], axis=-1)                 # (10, N)
        self.f2a = np.stack([s.f2[0] for s in states], axis=-1)                # (6, N)
        self.f2b = np.stack([s.f2[1] for s in states], axis=-1)
        self.pitch = np.array([s.pitch for s in states]).T.copy()              # (3, N)
        self.roll = np.array([s.roll for s in states]).T.copy()
        self.int_theta = np.zeros(self.n)
        self.int_phi = np.zeros(self.n)
        self.u_model = np.array([s.u_model for s in states]).T.copy()          # (3, N): da, de, dr
        self.u_hist = np.repeat(self.u_model[None], max(self.pch_delay, 1), axis=0)
        self.hist_ptr = 0
        self.alloc_qbar = np.array([s.alloc.qbar_pa for s in states])
        self.stick_buf = np.zeros((self.buffer_len, 2, self.n))
        self.stick_idx = 0
        self.engaged = np.zeros(self.n, dtype=bool)
        self.fade = np.zeros(self.n)

    def step(self, s1: np.ndarray, s2: np.ndarray, stick_pitch: np.ndarray, stick_roll: np.ndarray,
             hands_on: np.ndarray, defl: np.ndarray, servo_active: np.ndarray, sat_de: np.ndarray,
             sat_da: np.ndarray, dt: float | None = None) -> dict:
        """One step of every run.

        Parameters
        ----------
        s1 : ndarray, shape (10, N)
            Readings of the first-order filter channels, :data:`LP1_CHANNELS` order.
        s2 : ndarray, shape (3, N)
            Angular accelerations ``p_dot, q_dot, r_dot``, rad/s^2.
        stick_pitch, stick_roll : ndarray, shape (N,)
            Stick in the law's stick unit (deg by default).
        hands_on, servo_active, sat_de, sat_da : ndarray of bool, shape (N,)
        defl : ndarray, shape (3, N)
            Achieved deflections ``da, de, dr`` the servos report, rad.
        dt : float, optional
            Integrator step, s (default the design sample time).

        Returns
        -------
        dict of ndarray, shape (N,)
            ``de_cmd_rad, da_cmd_rad, dr_cmd_rad`` and the diagnostics the analyses use
            (``u_req_q_rad``, ``u_req_p_rad_s``, ``theta_dot_ref_rad_s``, ``phi_dot_ref_rad_s``,
            ``nu_q``, ``nu_h_q``, ``engaged``).
        """
        dt = self.dt_s if dt is None else dt
        da_m, de_m, dr_m = defl[0], defl[1], defl[2]
        # 1. conditioning
        b, a = self.lp1_b, self.lp1_a
        y1 = b[0] * s1 + self.f1
        self.f1 = b[1] * s1 - a[1] * y1
        u2 = np.concatenate((s2, defl), axis=0)
        b, a = self.lp2_b, self.lp2_a
        y2 = b[0] * u2 + self.f2a
        self.f2a = b[1] * u2 - a[1] * y2 + self.f2b
        self.f2b = b[2] * u2 - a[2] * y2
        p, q, r, phi, theta, tas, alpha, beta, alt, ny = y1
        pd0, qd0, rd0, da0, de0, dr0 = y2
        sphi, cphi = np.sin(phi), np.cos(phi)
        ctheta = np.cos(theta)
        ttheta = np.sin(theta) / ctheta
        phi_dot = p + (q * sphi + r * cphi) * ttheta
        theta_dot = q * cphi - r * sphi

        # 2. allocation
        qbar = 0.5 * isa_density_array(alt) * tas * tas
        qbar = np.where(qbar < self.qbar_min, self.qbar_min, qbar)
        redo = np.abs(qbar - self.alloc_qbar) > self.qbar_thr * self.alloc_qbar
        if redo.any():
            self.alloc_qbar = np.where(redo, qbar, self.alloc_qbar)
        aq = self.alloc_qbar

        # 3. stick
        gate = hands_on | ~self.need_hands
        sp = np.where(gate, np.clip(stick_pitch * self.pitch_scale, -1.0, 1.0), 0.0)
        sr = np.where(gate, np.clip(stick_roll * self.roll_scale, -1.0, 1.0), 0.0)
        L = self.buffer_len
        idx = self.stick_idx
        self.stick_buf[idx, 0] = sp
        self.stick_buf[idx, 1] = sr
        if self.delay.any():
            j = (idx - self.delay) % L
            cols = np.arange(self.n)
            sp_d = np.where(self.delay > 0, self.stick_buf[j, 0, cols], sp)
            sr_d = np.where(self.delay > 0, self.stick_buf[j, 1, cols], sr)
        else:
            sp_d, sr_d = sp, sr
        self.stick_idx = (idx + 1) % L
        u_q = self.gain_q * sp_d
        u_p = self.gain_p * sr_d
        engaged = servo_active.copy()

        # 4. hedge against the actuator model
        both = engaged & self.engaged
        if both.any():
            dda = self.u_model[0] - da_m
            dde = self.u_model[1] - de_m
            b1 = self.b1
            ph = aq * (b1[0, 0] * dda + b1[0, 1] * dde)
            qh = aq * (b1[1, 0] * dda + b1[1, 1] * dde)
            rh = aq * (b1[2, 0] * dda + b1[2, 1] * dde)
            ph = np.where(both, ph, 0.0)
            qh = np.where(both, qh, 0.0)
            rh = np.where(both, rh, 0.0)
            phi_hc = ph + (qh * sphi + rh * cphi) * ttheta
            theta_hc = qh * cphi - rh * sphi
        else:
            ph = qh = rh = phi_hc = theta_hc = np.zeros(self.n)
        phi_h = phi_hc * self.pch
        theta_h = theta_hc * self.pch

        # 5. reference models, tracking until engaged and at the engage edge
        retrack = ~both
        if retrack.any():
            phi_dd_m = (pd0 + (qd0 * sphi + rd0 * cphi) * ttheta + (q * cphi - r * sphi) * phi_dot * ttheta
                        + (q * sphi + r * cphi) * theta_dot / (ctheta * ctheta))
            theta_dd_m = qd0 * cphi - rd0 * sphi - (q * sphi + r * cphi) * phi_dot
            tp = np.stack((theta, theta_dot, theta_dd_m + self.pitch_d1 * theta_dot - self.pitch_n1 * u_q + theta_h))
            tr = np.stack((phi, phi_dot, phi_dd_m + self.roll_d1 * phi_dot - self.roll_n1 * u_p + phi_h))
            self.pitch = np.where(retrack, tp, self.pitch)
            self.roll = np.where(retrack, tr, self.roll)
        theta_ref, theta_dot_ref, theta_dd_ref, self.pitch = _ref_step(self.pitch, self.pitch_ad, self.pitch_bd,
                                                                        self.pitch_d1, self.pitch_n1, u_q, theta_h)
        phi_ref, phi_dot_ref, phi_dd_ref, self.roll = _ref_step(self.roll, self.roll_ad, self.roll_bd,
                                                                 self.roll_d1, self.roll_n1, u_p, phi_h)

        # 6. the sideslip controller's yaw-rate demand feeds only the rudder channel, which the
        #    2-axis allocation does not command (its integrator stays at zero): nothing to compute

        # 7. linear controller (eq. 18-20), Euler -> body (2-axis: the yaw acceleration is the airframe's)
        e_phi = _wrap_pi(phi_ref - phi)
        e_theta = theta_ref - theta
        nu_phi = (self.k_phi * e_phi + self.k_phi_i * self.int_phi + self.k_phi_dot * (phi_dot_ref - phi_dot)
                  + self.k_phi_ddot * phi_dd_ref)
        nu_theta = (self.k_theta * e_theta + self.k_theta_i * self.int_theta
                    + self.k_theta_dot * (theta_dot_ref - theta_dot) + self.k_theta_ddot * theta_dd_ref)
        r_dot = rd0
        cphi_f = _floor_cos(cphi, self.cos_min)
        ctheta_f = _floor_cos(ctheta, self.cos_min)
        nu_q = (nu_theta + r_dot * sphi + (q * sphi + r * cphi) * phi_dot) / cphi_f
        nu_p = (nu_phi - (nu_q * sphi + r_dot * cphi) * ttheta - (q * cphi - r * sphi) * phi_dot * ttheta
                - (q * sphi + r * cphi) * theta_dot / (ctheta_f * ctheta_f))

        # 8. INDI (eq. 11), 2-axis increment, engage fade
        e_p = nu_p - pd0
        e_q = nu_q - qd0
        g1 = self.g1
        du_a = (g1[0, 0] * e_p + g1[0, 1] * e_q) / aq
        du_e = (g1[1, 0] * e_p + g1[1, 1] * e_q) / aq
        fade = np.where(engaged, np.where(self.fade_s <= 0.0, 1.0,
                                          np.minimum(1.0, self.fade + dt / np.where(self.fade_s > 0, self.fade_s, 1.0))),
                        0.0)
        req_a = da0 + du_a
        req_e = de0 + du_e
        part = fade < 1.0
        cmd_a = np.where(engaged, np.where(part, da_m + fade * (req_a - da_m), req_a), da_m)
        cmd_e = np.where(engaged, np.where(part, de_m + fade * (req_e - de_m), req_e), de_m)
        cmd_r = np.where(engaged, np.where(part, dr_m + fade * (dr0 - dr_m), dr0), dr_m)

        # 9. integrators with anti-windup
        self.int_theta = np.where(engaged & ~sat_de, self.int_theta + e_theta * dt, np.where(engaged, self.int_theta, 0.0))
        self.int_phi = np.where(engaged & ~sat_da, self.int_phi + e_phi * dt, np.where(engaged, self.int_phi, 0.0))

        # actuator model of the hedge: delay line, then first-order lag; not engaged it follows the surfaces
        cmd = np.stack((cmd_a, cmd_e, cmd_r))
        if self.pch_delay:
            delayed = self.u_hist[self.hist_ptr].copy()
            self.u_hist[self.hist_ptr] = cmd
            self.hist_ptr = (self.hist_ptr + 1) % self.pch_delay
        else:
            delayed = cmd
        lagged = np.where(self.pch_lag, self.pch_a * self.u_model + (1 - self.pch_a) * delayed, delayed)
        if engaged.all():
            self.u_model = lagged
        else:
            meas = np.stack((da_m, de_m, dr_m))
            self.u_model = np.where(engaged, lagged, meas)
            if self.pch_delay:
                self.u_hist = np.where(engaged, self.u_hist, meas[None])
        self.engaged = engaged
        self.fade = fade
        return {"de_cmd_rad": cmd_e, "da_cmd_rad": cmd_a, "dr_cmd_rad": cmd_r, "u_req_q_rad": u_q,
                "u_req_p_rad_s": u_p, "theta_dot_ref_rad_s": theta_dot_ref, "phi_dot_ref_rad_s": phi_dot_ref,
                "theta_ref_rad": theta_ref, "phi_ref_rad": phi_ref, "nu_q": nu_q, "nu_h_q": qh,
                "de_req_rad": req_e, "da_req_rad": req_a, "engaged": engaged}


def _ref_step(state: np.ndarray, ad: np.ndarray, bd: np.ndarray, d1: np.ndarray, n1: np.ndarray,
              u: np.ndarray, h: np.ndarray):
    """:meth:`vsis_hil.control.reference.RateModel.step` over the batch (state (3, N))."""
    att, rate, x2 = state
    acc = -d1 * rate + x2 + n1 * u - h
    new = np.stack((ad[0, 0] * att + ad[0, 1] * rate + ad[0, 2] * x2 + bd[0, 0] * u + bd[0, 1] * h,
                    ad[1, 0] * att + ad[1, 1] * rate + ad[1, 2] * x2 + bd[1, 0] * u + bd[1, 1] * h,
                    ad[2, 0] * att + ad[2, 1] * rate + ad[2, 2] * x2 + bd[2, 0] * u + bd[2, 1] * h))
    return att, rate, acc, new
