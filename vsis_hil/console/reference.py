"""The pitch-rate reference the page draws against the pitch rate, replayed from the bus.

The controller's reference (eq. 14-15) is not on the bus, so the console runs the same model on
what the bus carries: the CAP model of :func:`vsis_hil.control.reference.cap_model` with the
settings in force (CAP, zeta_q, stick gain, stick delay) and the true airspeed of
``SensorAirData``, driven by the stick frames shaped as the law shapes them (normalised to full
travel, clipped, gated by hands-on, delayed). While the servos are not active the reference follows
the aircraft's pitch rate, as the law's does, so it starts from the aircraft at the engage. What it
leaves out is the pseudo-control hedge (the law subtracts what saturated servos could not deliver):
while the servos saturate, the controller's own reference is the lower one.

It steps once per strip row, discretised at the row's time step (exact zero-order hold).
"""

from __future__ import annotations

import collections
import math

from vsis_hil.control.reference import cap_coefficients, RateModel, track

__all__ = ["PitchReference"]


class PitchReference:
    """theta_dot_ref from the stick frames; ``step`` once per row of the strips."""

    def __init__(self, k_theta: float, t_theta2_s: float, *, pitch_full_travel: float, hands_required: bool,
                 g_m_s2: float = 9.80665) -> None:
        self.k_theta = k_theta
        self.t_theta2_s = t_theta2_s
        self.scale = 1.0 / pitch_full_travel
        self.hands_required = hands_required
        self.g = g_m_s2
        self.state = None
        self.t = None
        self._u = collections.deque()  # (t, requested input) for the stick delay
        self._u_prev = 0.0

    def _request(self, t: float, stick: float, hands_on: bool, gain: float, delay_s: float) -> float:
        sp = 0.0
        if hands_on or not self.hands_required:
            sp = max(-1.0, min(1.0, stick * self.scale))
        self._u.append((t, gain * sp))
        while len(self._u) > 1 and self._u[1][0] <= t - delay_s:
            self._u.popleft()
        return self._u[0][1] if delay_s > 0 else gain * sp

    def step(self, t: float, *, stick_deg: float | None, hands_on: bool, q_rad_s: float | None, active: bool,
             tas_m_s: float | None, settings: dict) -> float | None:
        """The reference rate at ``t`` [rad/s], or None while an input is missing."""
        if stick_deg is None or q_rad_s is None or not tas_m_s or tas_m_s <= 0:
            return None
        u = self._request(t, stick_deg, hands_on, settings["STICK_GAIN_PITCH"], settings["STICK_DELAY"])
        a1, a2, b1, b2 = cap_coefficients(settings["CAP"], settings["ZETA_Q"], self.k_theta, self.t_theta2_s,
                                          tas_m_s, self.g)
        dt = 0.0 if self.t is None else t - self.t
        self.t = t
        if self.state is None or not active:
            # not engaged: the law's reference follows the aircraft (bumpless engage)
            model = RateModel.design(a1, a2, b1, b2, 1e-3)
            self.state = track(model, 0.0, q_rad_s, 0.0, u)
            self._u_prev = u
            return q_rad_s
        if dt > 0:
            # exact zero-order hold of the input held since the last row
            _, self.state = RateModel.design(a1, a2, b1, b2, dt).step(self.state, self._u_prev, 0.0)
        self._u_prev = u
        rate = self.state[1]
        return rate if math.isfinite(rate) else None
