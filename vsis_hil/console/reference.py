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
import threading

from vsis_hil.control.reference import cap_coefficients, RateModel, track

__all__ = ["PitchReference", "start_pitch_reference"]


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


def start_pitch_reference(model, cfg) -> None:
    """Give ``model`` the pitch-rate reference (:mod:`vsis_hil.console.reference`): K_theta and
    T_theta2 from the configuration when it sets them (``vsis-hil bench --console`` passes the
    run's), else from the trim's LOES fit, computed in a thread (the page shows q alone until then)."""
    stick = cfg.control.stick
    ref = cfg.control.reference

    def make(k_theta: float, t2: float) -> None:
        model.pitch_reference = PitchReference(k_theta, t2, pitch_full_travel=stick.pitch_full_travel,
                                               hands_required=stick.requires_hands_on, g_m_s2=ref.g_m_s2)

    if ref.k_theta is not None and ref.t_theta2_s is not None:
        make(ref.k_theta, ref.t_theta2_s)
        return

    def fit() -> None:
        try:
            from vsis_hil.bench.world import seeded, trim_for
            from vsis_hil.control.design import trim_info_from_plant

            c = seeded(cfg)
            info, _ = trim_info_from_plant(c.plant, trim_for(c), c.control.reference)
            make(ref.k_theta if ref.k_theta is not None else info.k_theta,
                 ref.t_theta2_s if ref.t_theta2_s is not None else info.t_theta2_s)
        except Exception as err:  # the strips go on without the reference
            model.note("run", f"no pitch-rate reference: {type(err).__name__}: {err}")
    threading.Thread(target=fit, name="console-loes", daemon=True).start()
