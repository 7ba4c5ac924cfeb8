"""Stick sources: the pilot model, scripted inputs and replay of a recorded stick.

All sources are pure and seeded: ``step(t_s, observation) -> (pitch_deg, roll_deg, hands_on)`` at the
1 kHz tick, so offline, lock-step and real-time runs of the same scenario see the same stick.

Pilot model (McRuer's crossover model, DESIGN 3 / paper section IV): for each axis

    Y_p(s) = K_p (1 + T_L s) e^(-tau s) / ((1 + T_N s) (1 + T_P s))

acting on the tracking error as displayed (``T_P``: the instrument's and the eye's lag, which also
keeps sensor noise out of the stick) (rate of climb error for pitch, bank angle error for roll), plus an
optional remnant (seeded band-limited noise, a fraction of the control signal's scale). The gain is
set automatically so that the open loop ``Y_p(jw) G(jw)`` crosses 0 dB at the requested crossover
frequency, with ``G`` the controlled element the pilot sees (stick to rate of climb through the
VSS reference model: :func:`roc_controlled_element`). Stick unit: degrees of sidestick deflection,
positive aft (nose up) and right (right wing down), as in the DBC ``Stick`` frame.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Literal

import numpy as np

from vsis_hil.errors import ConfigError, InputFileError

G0 = 9.80665
STICK_LIMIT_DEG = 30.0


@dataclass(frozen=True)
class PilotAxisParams:
    """One axis of the crossover pilot model."""

    crossover_rad_s: float = field(default=2.0, metadata={"gt": 0, "le": 10, "unit": "rad/s",
                                                           "doc": "open-loop crossover frequency the gain is set for"})
    lead_s: float = field(default=0.5, metadata={"ge": 0, "unit": "s", "doc": "lead time constant T_L"})
    delay_s: float = field(default=0.2, metadata={"ge": 0, "le": 1, "unit": "s", "doc": "effective time delay tau"})
    neuromuscular_s: float = field(default=0.1, metadata={"gt": 0, "unit": "s", "doc": "neuromuscular lag T_N"})
    perception_s: float = field(default=0.3, metadata={"ge": 0, "unit": "s",
                                                       "doc": "first-order lag of the displayed error (instrument and eye: the pilot does not see sensor noise)"})
    gain: float | None = field(default=None, metadata={"doc": "fixed gain K_p (deg per unit error); null = from the crossover"})
    remnant: float = field(default=0.0, metadata={"ge": 0, "doc": "remnant noise, standard deviation in deg"})


@dataclass(frozen=True)
class ScriptedInput:
    """One scripted manoeuvre on one axis."""

    axis: Literal["pitch", "roll"] = "pitch"
    kind: Literal["step", "doublet", "3211", "sweep", "pulse"] = "doublet"
    start_s: float = field(default=5.0, metadata={"ge": 0, "unit": "s"})
    amplitude_deg: float = field(default=2.0, metadata={"ge": -30, "le": 30, "unit": "deg"})
    width_s: float = field(default=1.0, metadata={"gt": 0, "unit": "s", "doc": "unit pulse width (step: duration, 0 = hold)"})
    f0_rad_s: float = field(default=0.3, metadata={"gt": 0, "unit": "rad/s", "doc": "sweep start frequency"})
    f1_rad_s: float = field(default=12.0, metadata={"gt": 0, "unit": "rad/s", "doc": "sweep end frequency"})
    duration_s: float = field(default=30.0, metadata={"gt": 0, "unit": "s", "doc": "sweep duration"})


@dataclass(frozen=True)
class StickParams:
    """Where the evaluation pilot's stick comes from."""

    source: Literal["pilot", "script", "replay", "none"] = field(default="pilot", metadata={
        "doc": "pilot: crossover pilot model flying the task; script: scripted manoeuvres; replay: a recorded stick file"})
    pitch: PilotAxisParams = field(default_factory=PilotAxisParams)
    roll: PilotAxisParams = field(default_factory=lambda: PilotAxisParams(crossover_rad_s=0.5, lead_s=1.0),
                                  metadata={"doc": "wings-level regulation: a low crossover keeps the bank loop well damped"})
    script: tuple[ScriptedInput, ...] = ()
    replay_file: str | None = field(default=None, metadata={"doc": "CSV with columns t_s, pitch_deg, roll_deg[, hands_on]"})
    hands_on_from_s: float = field(default=0.0, metadata={"ge": 0, "unit": "s",
                                                          "doc": "the pilot takes the stick (hands on) at this time"})
    hands_off_window: tuple[float, float] = field(default=(0.0, 0.0), metadata={
        "unit": "s", "doc": "[start, end) in which the pilot keeps hands off (the engage initiation)"})
    seed: int = 1

    def __post_init__(self) -> None:
        if self.source == "replay" and not self.replay_file:
            raise ConfigError("replay_file", "expected a file for source 'replay', got none")
        if self.hands_off_window[1] < self.hands_off_window[0]:
            raise ConfigError("hands_off_window", f"expected start <= end, got {list(self.hands_off_window)}")


# -- transfer-function helpers ---------------------------------------------------------------------------

def roc_controlled_element(omega_rad_s: np.ndarray, *, stick_gain: float, n1: float, n0: float, d1: float,
                           d0: float, t_theta2_s: float, tas_m_s: float, delay_s: float = 0.0) -> np.ndarray:
    """Frequency response of rate of climb (m/s) to pitch stick (deg) through the reference model.

    stick -> u_req = K_q * stick -> pitch rate (n1 s + n0)/(s^2 + d1 s + d0) -> theta = q/s
    -> flight-path angle gamma = theta / (1 + T_theta2 s) -> ROC = V gamma.
    """
    s = 1j * np.asarray(omega_rad_s, dtype=float)
    q = (n1 * s + n0) / (s * s + d1 * s + d0)
    return stick_gain * q / s / (1 + t_theta2_s * s) * tas_m_s * np.exp(-delay_s * s)


def bank_controlled_element(omega_rad_s: np.ndarray, *, stick_gain: float, c1: float, d1: float, d2: float,
                            delay_s: float = 0.0) -> np.ndarray:
    """Frequency response of bank angle (rad) to roll stick (deg) through the roll reference model."""
    s = 1j * np.asarray(omega_rad_s, dtype=float)
    return stick_gain * c1 / (s * s + d1 * s + d2) / s * np.exp(-delay_s * s)


def pilot_shape(omega_rad_s, p: PilotAxisParams) -> np.ndarray:
    s = 1j * np.asarray(omega_rad_s, dtype=float)
    return (1 + p.lead_s * s) * np.exp(-p.delay_s * s) / ((1 + p.neuromuscular_s * s) * (1 + p.perception_s * s))


def crossover_gain(p: PilotAxisParams, element: Callable[[np.ndarray], np.ndarray]) -> float:
    """K_p that makes |Y_p G| = 1 at the requested crossover frequency."""
    w = np.array([p.crossover_rad_s])
    mag = float(np.abs(pilot_shape(w, p) * element(w))[0])
    if not math.isfinite(mag) or mag <= 0:
        raise ConfigError("stick.crossover_rad_s", f"controlled element has no gain at {p.crossover_rad_s} rad/s")
    return 1.0 / mag


# -- the discrete pilot ----------------------------------------------------------------------------------

class PilotAxis:
    """Discrete crossover pilot for one axis at a fixed step (Tustin lead-lag, delay line)."""

    def __init__(self, p: PilotAxisParams, gain: float, dt_s: float, rng: np.random.Generator) -> None:
        self.p = p
        self.gain = gain
        self.dt = dt_s
        # lead-lag (1 + T_L s)/(1 + T_N s), Tustin
        k = 2.0 / dt_s
        a0 = 1 + p.neuromuscular_s * k
        self.b0 = (1 + p.lead_s * k) / a0
        self.b1 = (1 - p.lead_s * k) / a0
        self.a1 = (1 - p.neuromuscular_s * k) / a0
        self.n_delay = max(0, int(round(p.delay_s / dt_s)))
        self.buf = [0.0] * (self.n_delay + 1)
        self.idx = 0
        self.x_prev = 0.0
        self.y_prev = 0.0
        self.rng = rng
        self.perc_a = math.exp(-dt_s / p.perception_s) if p.perception_s > 0 else 0.0
        self.perceived = 0.0
        self.remnant = 0.0
        # remnant: white noise through a 10 rad/s first-order filter, scaled to the requested sd
        self.rem_a = math.exp(-10.0 * dt_s)
        self.rem_b = math.sqrt(1 - self.rem_a ** 2)

    def reset(self) -> None:
        self.buf = [0.0] * (self.n_delay + 1)
        self.x_prev = self.y_prev = 0.0
        self.perceived = 0.0

    def step(self, error: float) -> float:
        # perceive (lag), delay, then the lead-lag shaping
        self.perceived = self.perc_a * self.perceived + (1.0 - self.perc_a) * error
        self.buf[self.idx] = self.perceived
        self.idx = (self.idx + 1) % len(self.buf)
        delayed = self.buf[self.idx]
        y = self.b0 * delayed + self.b1 * self.x_prev - self.a1 * self.y_prev
        self.x_prev, self.y_prev = delayed, y
        out = self.gain * y
        if self.p.remnant > 0:
            self.remnant = self.rem_a * self.remnant + self.rem_b * self.p.remnant * float(self.rng.standard_normal())
            out += self.remnant
        return out


def scripted_value(inp: ScriptedInput, t_s: float) -> float:
    """Value (deg) of one scripted manoeuvre at time ``t_s``."""
    tau = t_s - inp.start_s
    a, w = inp.amplitude_deg, inp.width_s
    if tau < 0:
        return 0.0
    if inp.kind == "step":
        return a
    if inp.kind == "pulse":
        return a if tau < w else 0.0
    if inp.kind == "doublet":
        return a if tau < w else (-a if tau < 2 * w else 0.0)
    if inp.kind == "3211":
        for end, sign in ((3 * w, 1), (5 * w, -1), (6 * w, 1), (7 * w, -1)):
            if tau < end:
                return sign * a
        return 0.0
    # logarithmic frequency sweep with a 1 s cosine fade in and out
    if tau >= inp.duration_s:
        return 0.0
    f0, f1, T = inp.f0_rad_s, inp.f1_rad_s, inp.duration_s
    k = math.log(f1 / f0) / T
    phase = f0 * (math.exp(k * tau) - 1) / k
    fade = min(1.0, tau, T - tau)
    fade = 0.5 - 0.5 * math.cos(math.pi * max(0.0, fade))
    return a * fade * math.sin(phase)


@dataclass
class RecordedStick:
    t_s: np.ndarray
    pitch_deg: np.ndarray
    roll_deg: np.ndarray
    hands_on: np.ndarray

    @classmethod
    def from_csv(cls, path: str | Path) -> "RecordedStick":
        p = Path(path)
        try:
            with p.open(newline="") as f:
                rows = list(csv.DictReader(f))
        except FileNotFoundError:
            raise InputFileError(f"{p}: stick recording not found") from None
        need = ("t_s", "pitch_deg", "roll_deg")
        if not rows:
            raise InputFileError(f"{p}: no data rows")
        missing = [c for c in need if c not in rows[0]]
        if missing:
            raise InputFileError(f"{p}: expected columns {', '.join(need)}, missing {', '.join(missing)}")
        t, pq, pr, ho = [], [], [], []
        for i, row in enumerate(rows, start=2):
            try:
                t.append(float(row["t_s"]))
                pq.append(float(row["pitch_deg"]))
                pr.append(float(row["roll_deg"]))
                ho.append(float(row.get("hands_on") or 1.0))
            except (TypeError, ValueError):
                raise InputFileError(f"{p}: line {i}: expected numbers, got {row}") from None
            if not all(math.isfinite(v) for v in (t[-1], pq[-1], pr[-1], ho[-1])):
                raise InputFileError(f"{p}: line {i}: expected finite numbers, got {row}")
            if len(t) > 1 and t[-1] <= t[-2]:
                raise InputFileError(f"{p}: line {i}: time must increase, got {t[-1]} after {t[-2]}")
        return cls(np.array(t), np.array(pq), np.array(pr), np.array(ho))

    def at(self, t_s: float) -> tuple[float, float, bool]:
        pq = float(np.interp(t_s, self.t_s, self.pitch_deg, left=0.0, right=0.0))
        pr = float(np.interp(t_s, self.t_s, self.roll_deg, left=0.0, right=0.0))
        i = int(np.searchsorted(self.t_s, t_s, side="right")) - 1
        ho = bool(self.hands_on[i] >= 0.5) if 0 <= i < len(self.t_s) else False
        return pq, pr, ho


@dataclass
class StickObservation:
    """What the pilot perceives at a tick."""

    roc_error_m_s: float = 0.0
    phi_error_rad: float = 0.0
    task_active: bool = False


class StickSource:
    """Stick value per tick from the configured source."""

    def __init__(self, params: StickParams, dt_s: float, *, pitch_gain: float | None = None,
                 roll_gain: float | None = None, limit_deg: float = STICK_LIMIT_DEG) -> None:
        self.params = params
        self.dt = dt_s
        self.limit = min(limit_deg, STICK_LIMIT_DEG)
        rng = np.random.default_rng(params.seed)
        self.pitch_gain = params.pitch.gain if params.pitch.gain is not None else pitch_gain
        self.roll_gain = params.roll.gain if params.roll.gain is not None else roll_gain
        self.pitch = self.roll = None
        if params.source == "pilot":
            if self.pitch_gain is None or self.roll_gain is None:
                raise ConfigError("stick", "expected pilot gains (fixed, or set from the crossover), got none")
            self.pitch = PilotAxis(params.pitch, self.pitch_gain, dt_s, rng)
            self.roll = PilotAxis(params.roll, self.roll_gain, dt_s, rng)
        self.recording = RecordedStick.from_csv(params.replay_file) if params.source == "replay" else None

    def hands_on(self, t_s: float) -> bool:
        lo, hi = self.params.hands_off_window
        if lo <= t_s < hi:
            return False
        return t_s >= self.params.hands_on_from_s

    def step(self, t_s: float, obs: StickObservation) -> tuple[float, float, bool]:
        p = self.params
        hands = self.hands_on(t_s)
        if p.source == "none":
            return 0.0, 0.0, hands
        lim = self.limit
        if p.source == "replay":
            pq, pr, ho = self.recording.at(t_s)
            return _clip(pq, lim), _clip(pr, lim), ho
        if p.source == "script":
            pq = sum(scripted_value(s, t_s) for s in p.script if s.axis == "pitch")
            pr = sum(scripted_value(s, t_s) for s in p.script if s.axis == "roll")
            return _clip(pq, lim), _clip(pr, lim), hands
        if not (obs.task_active and hands):
            self.pitch.reset()
            self.roll.reset()
            return 0.0, 0.0, hands
        return _clip(self.pitch.step(obs.roc_error_m_s), lim), _clip(self.roll.step(obs.phi_error_rad), lim), hands


def _clip(v: float, limit: float) -> float:
    """The stick's travel: a pilot cannot push past the stops."""
    return max(-limit, min(limit, v))
