"""CAPR: the reference models alone, driven by the stick (paper section IV).

In the paper's simulator experiment, CAPR showed the pilot the motion of the CAP reference model
alone (no INDI, no actuators, no saturation), against FULL (reference model + INDI + actuators +
aircraft). The bench uses CAPR as the ideal the full system is measured against, and as an
"aircraft" for a pilot model when only the commanded handling qualities matter.

:class:`CaprModel` runs the same stick shaping and the same discretised reference models as the
control law (so CAPR and FULL share every setting and its bumpless switch) without hedging. Its pitch
attitude starts at the trim attitude (or the one given to :meth:`CaprModel.reset`). The law itself
offers the same outputs in its diagnostics when the ``capr_mode`` setting is on.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from vsis_hil.control import reference
from vsis_hil.control.law import LawCoefficients, design_coefficients, rebase_references, stick_requests
from vsis_hil.control.params import ControlParams, TrimInfo, VssSettings
from vsis_hil.control.settings import SettingAnswer, SettingsBuffer

__all__ = ["CaprModel", "CaprOutputs", "CaprState", "capr_step"]


class CaprOutputs(NamedTuple):
    """Reference motion from the stick: attitudes rad, Euler rates rad/s, accelerations rad/s^2,
    and the requested inputs (``u_req_q`` rad of nose-up equivalent elevator, ``u_req_p`` rad/s)."""

    theta_rad: float
    theta_dot_rad_s: float
    theta_ddot_rad_s2: float
    phi_rad: float
    phi_dot_rad_s: float
    phi_ddot_rad_s2: float
    u_req_q: float
    u_req_p: float


class CaprState(NamedTuple):
    pitch: tuple
    roll: tuple
    stick_buf: np.ndarray
    stick_idx: int


def capr_step(c: LawCoefficients, s: CaprState, stick_pitch: float, stick_roll: float, hands_on: bool
              ) -> tuple[CaprOutputs, CaprState]:
    """One step of the reference models alone (pure; ``s`` is not modified)."""
    sp, sr, buf, idx, _, _ = stick_requests(c, s.stick_buf, s.stick_idx, stick_pitch, stick_roll, hands_on)
    u_q = c.settings.stick_gain_pitch * sp
    u_p = c.settings.stick_gain_roll * sr
    (th, thd, thdd), pitch = c.pitch.step(s.pitch, u_q, 0.0)
    (ph, phd, phdd), roll = c.roll.step(s.roll, u_p, 0.0)
    return CaprOutputs(th, thd, thdd, ph, phd, phdd, u_q, u_p), CaprState(pitch, roll, buf, idx)


class CaprModel:
    """The CAPR model with its state and the same stage / commit settings as the law.

    Parameters
    ----------
    params : ControlParams
    trim_info : TrimInfo
        Gives ``V`` of the CAP model, ``K_theta``, ``T_theta2`` and the initial pitch attitude.
    """

    def __init__(self, params: ControlParams, trim_info: TrimInfo) -> None:
        self._coeffs = design_coefficients(params, trim_info)
        self._pending: LawCoefficients | None = None
        self._buffer = SettingsBuffer(params.settings, validate=self._validate)
        self.reset(trim_info.theta_rad, 0.0)

    def reset(self, theta_rad: float = 0.0, phi_rad: float = 0.0) -> None:
        """Start at rest at the given attitude, stick history cleared."""
        c = self._coeffs
        self._state = CaprState(reference.track(c.pitch, theta_rad, 0.0, 0.0, 0.0),
                                reference.track(c.roll, phi_rad, 0.0, 0.0, 0.0),
                                np.zeros((c.buffer_len, 2)), 0)

    @property
    def settings(self) -> VssSettings:
        return (self._pending or self._coeffs).settings

    def stage(self, key: str | int, value: Any) -> SettingAnswer:
        return self._buffer.stage(key, value)

    def commit(self) -> SettingAnswer:
        answer, new = self._buffer.commit()
        if new is not None:
            base = self._pending or self._coeffs
            self._pending = design_coefficients(base.params, base.trim, new)
        return answer

    def step(self, stick_pitch: float, stick_roll: float, hands_on: bool = True) -> CaprOutputs:
        """Advance one sample (the design sample time) with the stick in its configured unit."""
        if self._pending is not None:
            s = self._state
            pitch, roll = rebase_references(self._coeffs, self._pending, s.pitch, s.roll, s.stick_buf,
                                            s.stick_idx, (0.0, 0.0), stick_pitch, stick_roll, hands_on)
            self._state = s._replace(pitch=pitch, roll=roll)
            self._coeffs, self._pending = self._pending, None
        out, self._state = capr_step(self._coeffs, self._state, stick_pitch, stick_roll, hands_on)
        return out

    def _validate(self, new: VssSettings) -> None:
        base = self._pending or self._coeffs
        design_coefficients(base.params, base.trim, new)
