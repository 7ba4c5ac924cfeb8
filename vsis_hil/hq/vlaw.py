"""The control law's step for N independent runs at once: the scalar law's kernel over the batch.

There is one implementation of the law: :func:`vsis_hil.control.law.law_tick`, the compiled tick
the controller node runs. :class:`BatchLaw` packs each run's coefficients
(:func:`~vsis_hil.control.law.design_coefficients`, packed by
:func:`~vsis_hil.control.law.pack_coefficients`) and state into arrays with a leading run axis and
steps them all with :func:`~vsis_hil.control.law.law_tick_batch` (one compiled loop over runs), so a run of
the batch is the scalar law bit for bit, whatever its allocation (2- or 3-axis), mode (FULL or
CAPR), stick delay or PCH delay line. Settings can change during a run: :meth:`BatchLaw.change_settings`
repacks one run's coefficients and rebases its reference models exactly as
:class:`~vsis_hil.control.law.ControlLaw` does at a commit.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from vsis_hil.control import law as L
from vsis_hil.control.law import LawCoefficients, LawInputs, initial_state
from vsis_hil.errors import ConfigError

__all__ = ["BatchLaw", "LP1_CHANNELS"]

#: first-order filter channels, in the scalar law's order (the rows of :meth:`BatchLaw.step`'s ``s1``)
LP1_CHANNELS = ("p_rad_s", "q_rad_s", "r_rad_s", "phi_rad", "theta_rad", "tas_m_s", "alpha_rad",
                "beta_rad", "alt_m", "ny_g")
_LP1_X = np.array([L.INPUT_NAMES.index(n) for n in LP1_CHANNELS])
_ACC_X = np.array([L.X_P_DOT, L.X_Q_DOT, L.X_R_DOT])
_DEFL_X = np.array([L.X_DA, L.X_DE, L.X_DR])
#: diagnostics :meth:`BatchLaw.step` returns (beside the commands), by name
_OUT_DIAG = ("u_req_q_rad", "u_req_p_rad_s", "theta_dot_ref_rad_s", "phi_dot_ref_rad_s", "theta_ref_rad",
             "phi_ref_rad", "nu_q", "nu_h_q", "de_req_rad", "da_req_rad")


class BatchLaw:
    """N control laws with their coefficients and state.

    Parameters
    ----------
    coeffs : sequence of N LawCoefficients
        One per run, from :func:`~vsis_hil.control.law.design_coefficients`; one sample time.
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
            if c.params.dt_s != c0.params.dt_s:
                raise ConfigError("control.dt_s", f"expected one sample time for the batch, got {c.params.dt_s} "
                                                  f"and {c0.params.dt_s}")
        self.dt_s = c0.params.dt_s
        self.coeffs = list(coeffs)
        self.c = np.stack([c.packed for c in coeffs])                                  # (N, N_COEFFS)
        self.buffer_len = max(c.buffer_len for c in coeffs)
        self.hist_len = max(max(L.pch_delay_samples(c.params), 1) for c in coeffs)
        self.s = np.zeros((n, L.N_STATE))
        self.buf = np.zeros((n, self.buffer_len, 2))
        self.hist = np.zeros((n, self.hist_len, 3))
        self.x = np.zeros((n, L.N_INPUTS))
        self.out = np.zeros((n, L.N_OUTPUTS))
        self.diag = np.zeros((n, L.N_DIAG))
        self._diag_idx = {k: L.DIAG_NAMES.index(k) for k in _OUT_DIAG}
        self.reset(coeffs, measured)

    def reset(self, coeffs: Sequence[LawCoefficients], measured: Sequence[LawInputs]) -> None:
        """State of each run at its first measurement (the scalar :func:`initial_state`)."""
        if len(coeffs) != self.n or len(measured) != self.n:
            raise ValueError(f"expected {self.n} coefficients and measurements, got {len(coeffs)} and {len(measured)}")
        self.coeffs = list(coeffs)
        self.c[:] = np.stack([c.packed for c in coeffs])
        self.buf[:] = 0.0
        self.hist[:] = 0.0
        for i, (c, x) in enumerate(zip(coeffs, measured)):
            L.pack_state(c, initial_state(c, x), self.s[i], self.buf[i], self.hist[i])
        # inputs no step sets stay at their LawInputs defaults (beta_cmd, psi, ias, roc, nx, nz)
        self.x[:] = L.inputs_array(LawInputs())

    def change_settings(self, run: int, new: LawCoefficients, stick_pitch: float, stick_roll: float,
                        hands_on: bool) -> None:
        """Switch run ``run`` to the coefficients ``new`` (new settings, same parameters) before the
        next step, bumplessly: :func:`~vsis_hil.control.law.rebase_references` with the stick that
        step will see, as :meth:`ControlLaw.step` does for a committed setting."""
        old = self.coeffs[run]
        if new.params is not old.params and new.params != old.params:
            raise ConfigError("control", "expected a change of run-time settings only, got other parameters")
        x = L.inputs_array(LawInputs(stick_pitch=stick_pitch, stick_roll=stick_roll, hands_on=hands_on))
        L.rebase_state_arrays(old, new, self.s[run], self.buf[run], x)
        self.c[run] = new.packed
        self.coeffs[run] = new

    def step(self, s1: np.ndarray, s2: np.ndarray, stick_pitch: np.ndarray, stick_roll: np.ndarray,
             hands_on: np.ndarray, defl: np.ndarray, servo_active: np.ndarray, sat_de: np.ndarray,
             sat_da: np.ndarray, dt: float | None = None, sat_dr: np.ndarray | None = None) -> dict:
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
        sat_dr : ndarray of bool, shape (N,), optional
            Rudder servo saturated (default none).

        Returns
        -------
        dict of ndarray, shape (N,)
            ``de_cmd_rad, da_cmd_rad, dr_cmd_rad`` and the diagnostics the analyses use
            (``u_req_q_rad``, ``u_req_p_rad_s``, ``theta_dot_ref_rad_s``, ``phi_dot_ref_rad_s``,
            ``theta_ref_rad``, ``phi_ref_rad``, ``nu_q``, ``nu_h_q``, ``de_req_rad``, ``da_req_rad``,
            and ``engaged`` as bool).
        """
        dt = self.dt_s if dt is None else dt
        x = self.x
        x[:, _LP1_X] = s1.T
        x[:, _ACC_X] = s2.T
        x[:, _DEFL_X] = defl.T
        x[:, L.X_STICK_PITCH] = stick_pitch
        x[:, L.X_STICK_ROLL] = stick_roll
        x[:, L.X_HANDS_ON] = hands_on
        x[:, L.X_SERVO_ACTIVE] = servo_active
        x[:, L.X_SAT_DE] = sat_de
        x[:, L.X_SAT_DA] = sat_da
        x[:, L.X_SAT_DR] = False if sat_dr is None else sat_dr
        L.law_tick_batch(self.c, self.s, self.buf, self.hist, x, float(dt), self.out, self.diag)
        res = {"de_cmd_rad": self.out[:, L.O_DE].copy(), "da_cmd_rad": self.out[:, L.O_DA].copy(),
               "dr_cmd_rad": self.out[:, L.O_DR].copy()}
        for k, i in self._diag_idx.items():
            res[k] = self.diag[:, i].copy()
        res["engaged"] = self.diag[:, L.D_ENGAGED] != 0.0
        return res
