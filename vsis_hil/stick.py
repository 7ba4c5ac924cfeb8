"""Stick sources: the pilot model, scripted inputs and replay of a recorded stick.

All sources are pure and seeded: ``step(t_s, observation) -> (pitch_deg, roll_deg, hands_on)`` at the
1 kHz tick, so offline, lock-step and real-time runs of the same scenario see the same stick.

Pilot model (McRuer's crossover model, DESIGN 3 / paper section IV): for each axis

    Y_p(s) = K_p (1 + T_L s) e^(-tau s) / ((1 + T_N s) (1 + T_I s) (1 + T_P s))

acting on the tracking error as displayed (``T_P``: the instrument's and the eye's lag, which also
keeps sensor noise out of the stick) (rate of climb error for pitch, bank angle error for roll), plus an
optional remnant (seeded band-limited noise). The gain is set automatically so that the open loop
``Y_p(jw) G(jw)`` crosses 0 dB at the requested crossover frequency, with ``G`` the controlled
element the pilot sees (stick to rate of climb through the VSS reference model:
:func:`roc_controlled_element`). The pilot's output is a **stick force** (N) on a force stick
(:class:`StickFeel`: breakout, gradient, stop), which sets the deflection the ``Stick`` frame
carries (degrees, positive aft / nose up and right / right wing down); with the law's
``stick.feel: travel`` the output is the deflection itself. :class:`CrossoverPilot` is the one
implementation of the pilot, vectorised over runs, that the stick node and the batch path share.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Literal, Sequence

import numpy as np
from numba import njit

from vsis_hil.errors import ConfigError, InputFileError

G0 = 9.80665
STICK_LIMIT_DEG = 30.0


@dataclass(frozen=True)
class PilotAxisParams:
    """One axis of the crossover pilot model.

    ``equalisation: adapt`` (the default) is McRuer's adaptive pilot: per condition it chooses its
    lead ``T_L`` (or, where the controlled element has phase to spare, its lag ``T_I``) so that the
    open loop has ``phase_margin_deg`` at the crossover frequency, and its gain so that it crosses
    over there (:func:`design_axis`); ``fixed`` flies ``lead_s`` and ``lag_s`` as given.
    """

    crossover_rad_s: float = field(default=2.0, metadata={"gt": 0, "le": 10, "unit": "rad/s",
                                                           "doc": "open-loop crossover frequency the gain is set for"})
    equalisation: Literal["adapt", "fixed"] = field(default="adapt", metadata={
        "doc": "adapt: lead or lag chosen per condition for phase_margin_deg at the crossover (McRuer); "
               "fixed: lead_s and lag_s as given"})
    phase_margin_deg: float | None = field(default=None, metadata={
        "gt": 0, "lt": 90, "unit": "deg",
        "doc": "phase margin the adapting pilot equalises for; null: McRuer's crossover law, "
               "90 deg - crossover * tau_e with tau_e = delay_s + neuromuscular_s + perception_s"})
    max_lead_s: float = field(default=5.0, metadata={
        "gt": 0, "le": 20, "unit": "s", "doc": "longest lead the adapting pilot generates (assumption)"})
    max_lag_s: float = field(default=5.0, metadata={
        "gt": 0, "le": 20, "unit": "s", "doc": "longest lag the adapting pilot generates (assumption)"})
    lead_s: float = field(default=0.5, metadata={"ge": 0, "unit": "s", "doc": "lead time constant T_L (fixed equalisation)"})
    lag_s: float = field(default=0.0, metadata={"ge": 0, "unit": "s", "doc": "lag time constant T_I (fixed equalisation)"})
    delay_s: float = field(default=0.2, metadata={"ge": 0, "le": 1, "unit": "s", "doc": "effective time delay tau"})
    neuromuscular_s: float = field(default=0.1, metadata={"gt": 0, "unit": "s", "doc": "neuromuscular lag T_N"})
    perception_s: float = field(default=0.05, metadata={"ge": 0, "unit": "s",
                                                        "doc": "first-order lag of the displayed error (instrument and eye: the pilot does not see sensor noise)"})
    command_lag_s: float = field(default=0.0, metadata={
        "ge": 0, "le": 10, "unit": "s",
        "doc": "precognitive shaping of a commanded change: the pilot flies towards the new command "
               "along a first-order transition of this time constant instead of answering the whole "
               "step of the error at once (0: pure compensatory tracking)"})
    gain: float | None = field(default=None, metadata={
        "doc": "fixed gain K_p (pilot output per unit error: N of stick force, or the stick unit with "
               "control.stick.feel travel); null = from the crossover"})
    remnant: float = field(default=0.0, metadata={
        "ge": 0, "doc": "remnant noise, standard deviation in the pilot's output unit (N of stick force)"})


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
    pitch: PilotAxisParams = field(default_factory=lambda: PilotAxisParams(command_lag_s=1.7), metadata={
        "doc": "rate-of-climb tracking; command_lag_s 1.7 s calibrated so the paper's trimmed CAP 0.9 run "
               "requests about 2.2 deg of elevator increment (docs/bench.md)"})
    roll: PilotAxisParams = field(default_factory=lambda: PilotAxisParams(crossover_rad_s=0.5, lead_s=1.0),
                                  metadata={"doc": "bank tracking (wings level, or the bank task's captures): a low crossover keeps "
                                                   "the bank loop well damped"})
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


def pilot_shape(omega_rad_s, p) -> np.ndarray:
    """Frequency response of the pilot without its gain: ``p`` a :class:`PilotAxisParams` or a
    :class:`PilotAxisDesign` (lead, lag, delay, neuromuscular and perception lags)."""
    s = 1j * np.asarray(omega_rad_s, dtype=float)
    return ((1 + p.lead_s * s) * np.exp(-p.delay_s * s)
            / ((1 + p.neuromuscular_s * s) * (1 + p.lag_s * s) * (1 + p.perception_s * s)))


# -- the adapting pilot: McRuer's crossover law ------------------------------------------------------------

#: frequencies on which the designed loop's margins are evaluated, rad/s
_MARGIN_GRID = np.logspace(-2, 2, 4001)


@dataclass(frozen=True)
class PilotLoop:
    """A pilot axis as designed for its controlled element, and the open loop it achieves."""

    design: "PilotAxisDesign"
    equalisation: str
    """one of lead, lag, none (adapt) or fixed"""
    crossover_rad_s: float
    """the configured crossover frequency (where the gain puts |Y_p Y_c| = 1)"""
    target_phase_margin_deg: float | None
    """the margin the adapting pilot equalises for (None: fixed equalisation)"""
    phase_margin_deg: float
    """achieved phase margin at the configured crossover"""
    limited: bool
    """the lead or lag it needed was longer than max_lead_s / max_lag_s (margin below target)"""
    crossovers_rad_s: tuple
    """every frequency where |Y_p Y_c| crosses 1 (0.01-100 rad/s)"""
    min_phase_margin_deg: float
    """smallest phase margin over those crossings"""
    gain_margin_db: float | None
    """smallest gain margin over the -180 deg phase crossings (None: none in 0.01-100 rad/s)"""

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["crossovers_rad_s"] = list(self.crossovers_rad_s)
        return d


def mcruer_phase_margin_deg(p: PilotAxisParams) -> float:
    """McRuer's crossover law: Y_p Y_c ~ w_c e^(-tau_e s) / s near crossover, so the phase margin is
    90 deg - w_c tau_e, with the pilot's effective delay tau_e = delay + neuromuscular + perception lag
    (each lag counted as the delay it costs at low frequency)."""
    tau_e = p.delay_s + p.neuromuscular_s + p.perception_s
    return 90.0 - math.degrees(p.crossover_rad_s * tau_e)


def design_axis(p: PilotAxisParams, element: Callable[[np.ndarray], np.ndarray]) -> PilotLoop:
    """The pilot of one axis for the controlled element ``element`` (frequency response of the
    displayed error's variable to the pilot's output).

    ``adapt``: the phase the loop needs at the crossover, ``-180 + margin``, less what the element
    and the pilot's fixed dynamics (delay, neuromuscular and perception lags) give, is made up by a
    lead ``T_L = tan(phi)/w_c`` (at most ``max_lead_s``) or, when negative, a lag ``T_I`` (at most
    ``max_lag_s``); then the gain puts the crossover at ``w_c``. ``fixed``: ``lead_s``, ``lag_s``.
    The achieved margins are evaluated on 0.01-100 rad/s.
    """
    wc = p.crossover_rad_s
    w = np.unique(np.append(_MARGIN_GRID, wc))
    ic = int(np.searchsorted(w, wc))
    el = np.asarray(element(w), dtype=complex)
    if not np.all(np.isfinite(el)) or abs(el[ic]) <= 0:
        raise ConfigError("stick.crossover_rad_s", f"controlled element has no gain at {wc} rad/s")
    target = None
    limited = False
    if p.equalisation == "fixed":
        lead, lag, kind = p.lead_s, p.lag_s, "fixed"
    else:
        target = p.phase_margin_deg if p.phase_margin_deg is not None else mcruer_phase_margin_deg(p)
        bare = PilotAxisDesign(gain=1.0, lead_s=0.0, lag_s=0.0, delay_s=p.delay_s, neuromuscular_s=p.neuromuscular_s,
                               perception_s=p.perception_s, remnant=p.remnant, command_lag_s=p.command_lag_s)
        phase = np.degrees(np.unwrap(np.angle(el * pilot_shape(w, bare))))
        need = (-180.0 + target) - phase[ic]
        lead = lag = 0.0
        kind = "none"
        if need > 0:
            phi = min(need, math.degrees(math.atan(p.max_lead_s * wc)))
            limited = need > phi + 1e-9
            lead, kind = math.tan(math.radians(phi)) / wc, "lead"
        elif need < 0:
            phi = min(-need, math.degrees(math.atan(p.max_lag_s * wc)))
            limited = -need > phi + 1e-9
            lag, kind = math.tan(math.radians(phi)) / wc, "lag"
    shape = PilotAxisDesign(gain=1.0, lead_s=lead, lag_s=lag, delay_s=p.delay_s, neuromuscular_s=p.neuromuscular_s,
                            perception_s=p.perception_s, remnant=p.remnant, command_lag_s=p.command_lag_s)
    loop = el * pilot_shape(w, shape)
    gain = p.gain if p.gain is not None else 1.0 / abs(loop[ic])
    loop = gain * loop
    mag = np.abs(loop)
    phase = np.degrees(np.unwrap(np.angle(loop)))
    # the unwrapped phase starts near the element's low-frequency phase (-90 for an integrator)
    pm_at = lambda i: 180.0 + phase[i]  # noqa: E731
    above = mag >= 1.0
    cross = np.flatnonzero(above[1:] != above[:-1])
    crossings = [(float(w[i]), pm_at(i + int(abs(mag[i + 1] - 1) < abs(mag[i] - 1)))) for i in cross]
    pms = [pm for _, pm in crossings] or [pm_at(ic)]
    below = phase <= -180.0
    pc = np.flatnonzero(below[1:] != below[:-1])
    gms = [-20.0 * math.log10(max(mag[i], 1e-300)) for i in pc]
    return PilotLoop(design=dataclasses.replace(shape, gain=float(gain)), equalisation=kind, crossover_rad_s=wc,
                     target_phase_margin_deg=target, phase_margin_deg=float(pm_at(ic)), limited=limited,
                     crossovers_rad_s=tuple(round(x, 4) for x, _ in crossings),
                     min_phase_margin_deg=float(min(pms)),
                     gain_margin_db=float(min(gms)) if gms else None)


# -- the stick's force feel, as the pilot pushes it -----------------------------------------------------

@dataclass(frozen=True)
class StickFeel:
    """One stick axis as the pilot model moves it: a breakout force holds it centred, then the
    force gradient, up to the stop at ``travel``.

    The pilot model's output is the force the pilot puts in beyond the breakout (it feels the
    breakout and pushes through it, as the law's command also starts only where the stick moves):
    the deflection for an output ``u`` is ``clip(u / gradient, +-travel)``, the force on the stick
    ``sign(u) (breakout + |u|)`` below the stop, and the pilot is at the stop when
    ``|u| >= gradient * travel``. ``breakout`` and ``gradient`` are N and N per stick unit for a
    force stick; breakout 0 and gradient 1 when the law reads the deflection (the output is then
    the deflection). Fields may be arrays (one entry per run of a batch).
    """

    travel: float
    breakout: float = 0.0
    gradient: float = 1.0

    @classmethod
    def of(cls, stick, axis: str, limit: float = STICK_LIMIT_DEG) -> "StickFeel":
        """The feel of ``axis`` ("pitch", "roll") of the law's :class:`~vsis_hil.control.params.StickParams`
        ``stick``; the travel at most ``limit`` (the DBC range of the stick frame)."""
        travel = getattr(stick, f"{axis}_full_travel")
        travel = min(travel, limit) if stick.unit == "deg" else limit
        if stick.feel == "travel":
            return cls(travel=travel)
        return cls(travel=travel, breakout=getattr(stick, f"{axis}_breakout_n"),
                   gradient=getattr(stick, f"{axis}_gradient_n"))

    @property
    def stop_output(self) -> float:
        """Pilot output (force beyond the breakout) that reaches the stop."""
        return self.gradient * self.travel

    def deflection(self, u):
        """Stick deflection for pilot output ``u`` (scalar or array)."""
        return np.clip(np.asarray(u, dtype=float) / self.gradient, -self.travel, self.travel)

    def force(self, u):
        """Force on the stick for pilot output ``u``: the breakout added in the direction pushed."""
        u = np.asarray(u, dtype=float)
        return np.sign(u) * (self.breakout + np.minimum(np.abs(u), self.stop_output))


# -- the discrete pilot ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class PilotAxisDesign:
    """The pilot of one axis as it flies: the shape of :class:`PilotAxisParams` with its gain (and,
    for an adapting pilot, the lead and lag it chose), in the pilot's output unit per unit error."""

    gain: float
    lead_s: float
    lag_s: float
    delay_s: float
    neuromuscular_s: float
    perception_s: float
    remnant: float
    command_lag_s: float = 0.0

    @classmethod
    def fixed(cls, p: "PilotAxisParams", gain: float) -> "PilotAxisDesign":
        return cls(gain=gain, lead_s=p.lead_s, lag_s=p.lag_s, delay_s=p.delay_s,
                   neuromuscular_s=p.neuromuscular_s, perception_s=p.perception_s, remnant=p.remnant,
                   command_lag_s=p.command_lag_s)


def _tustin_first_order(num_s: np.ndarray, den_s: np.ndarray, dt_s: float):
    """Tustin coefficients ``(b0, b1, a1)`` of (1 + num_s s)/(1 + den_s s), per run."""
    k = 2.0 / dt_s
    a0 = 1.0 + den_s * k
    return (1.0 + num_s * k) / a0, (1.0 - num_s * k) / a0, (1.0 - den_s * k) / a0


#: remnant noise drawn per run in blocks of this many ticks (one generator call per block)
_REMNANT_BLOCK = 1024


#: rows of :class:`CrossoverPilot`'s parameter array, per axis and run
_PILOT_ROWS = ("gain", "b0", "b1", "a1", "l0", "l1", "la1", "perc", "rem_sd", "cmd_a")


@njit(cache=True)
def pilot_axis_step(i, j, first, e, c_in, prm, nd, L, w, buf, st, noise, use_noise, rem, rem_a, rem_b):
    """Axis ``i`` of run ``j`` of :func:`pilot_tick` for one tick: the displayed error ``e`` and its
    command ``c_in``, write slot ``w`` of the delay line of length ``L``, ``first`` after a reset;
    returns the pilot output. The closed loop of :mod:`vsis_hil.hq.kernel` calls it per run."""
    ca = prm[i, 9, j]
    c = c_in - e if first else st[i, 0, j]
    c = ca * c + (1.0 - ca) * c_in
    e = e - (c_in - c)
    pf = prm[i, 7, j]
    p = pf * st[i, 1, j] + (1.0 - pf) * e
    buf[i, w, j] = p
    delayed = buf[i, (w - nd[i, j]) % L, j]
    y_old = st[i, 3, j]
    y = prm[i, 1, j] * delayed + prm[i, 2, j] * st[i, 2, j] - prm[i, 3, j] * y_old
    z = prm[i, 4, j] * y + prm[i, 5, j] * y_old - prm[i, 6, j] * st[i, 4, j]
    st[i, 0, j] = c
    st[i, 1, j] = p
    st[i, 2, j] = delayed
    st[i, 3, j] = y
    st[i, 4, j] = z
    o = prm[i, 0, j] * z
    if use_noise:
        r = rem_a * rem[i, j] + rem_b * prm[i, 8, j] * noise
        rem[i, j] = r
        o += r
    return o


@njit(cache=True)
def pilot_tick(err, cmd, prm, nd, lens, buf, st, started, idx, noise, use_noise, rem, rem_a, rem_b, out):
    """One tick of the crossover pilot of every run, in place (:class:`CrossoverPilot`).

    ``err``, ``cmd``: (2, N) displayed errors and the commands they are errors from; ``prm``:
    (2, 10, N) rows of ``_PILOT_ROWS``; ``nd``: (2, N) delays in ticks; ``lens``: the delay line's
    length per axis; ``buf``: (2, max len, N) delay lines; ``st``: (2, 5, N) shaped command,
    perceived error, delayed input, lead output, lag output; ``started``: per axis, 0 after a reset
    (the shaped command then starts where the aircraft is); ``rem``: (2, N) remnant filter states,
    advanced with ``noise`` (2, N) when ``use_noise``; ``out``: (2, N) pilot outputs.
    """
    n = err.shape[1]
    for i in range(2):
        L = lens[i]
        w = idx % L
        first = started[i] == 0
        started[i] = 1
        for j in range(n):
            out[i, j] = pilot_axis_step(i, j, first, err[i, j], cmd[i, j], prm, nd, L, w, buf, st, noise[i, j],
                                        use_noise, rem, rem_a, rem_b)


class CrossoverPilot:
    """The crossover pilot of N runs, both axes, at a fixed step: the one implementation the
    stick node (N = 1) and the batch path use, on one compiled kernel (:func:`pilot_tick`).

    Per axis and run: the displayed error through the perception lag, the delay line, the lead
    over the neuromuscular lag ``(1 + T_L s)/(1 + T_N s)`` and the equalising lag ``1/(1 + T_I s)``
    (Tustin), times the gain, plus the remnant (white noise through a 10 rad/s first-order filter,
    scaled to the axis's standard deviation). Each run draws its remnant from its own generator,
    seeded with the run's stick seed, two numbers a tick (pitch, roll) whether an axis has remnant
    or not, so a run's noise does not depend on the batch it is in.
    """

    def __init__(self, pitch: Sequence[PilotAxisDesign], roll: Sequence[PilotAxisDesign], seeds: Sequence[int],
                 dt_s: float) -> None:
        self.n = n = len(seeds)
        if len(pitch) != n or len(roll) != n:
            raise ValueError(f"expected {n} designs per axis, got {len(pitch)} and {len(roll)}")
        self.dt = dt_s
        self.prm = np.zeros((2, len(_PILOT_ROWS), n))
        self.nd = np.zeros((2, n), dtype=np.int64)
        self.lens = np.ones(2, dtype=np.int64)
        for i, designs in enumerate((pitch, roll)):
            arr = {f: np.array([getattr(d, f) for d in designs], dtype=float)
                   for f in ("gain", "lead_s", "lag_s", "delay_s", "neuromuscular_s", "perception_s", "remnant",
                             "command_lag_s")}
            b0, b1, a1 = _tustin_first_order(arr["lead_s"], arr["neuromuscular_s"], dt_s)
            l0, l1, la1 = _tustin_first_order(np.zeros(n), arr["lag_s"], dt_s)
            self.nd[i] = [max(0, int(round(d / dt_s))) for d in arr["delay_s"]]
            if n:
                self.lens[i] = int(self.nd[i].max()) + 1
            rows = {"gain": arr["gain"], "b0": b0, "b1": b1, "a1": a1, "l0": l0, "l1": l1, "la1": la1,
                    "perc": _lag_factor(arr["perception_s"], dt_s), "rem_sd": arr["remnant"],
                    "cmd_a": _lag_factor(arr["command_lag_s"], dt_s)}
            for r, name in enumerate(_PILOT_ROWS):
                self.prm[i, r] = rows[name]
        self.any_remnant = bool((self.prm[:, _PILOT_ROWS.index("rem_sd")] > 0).any())
        self.rem_a = math.exp(-10.0 * dt_s)
        self.rem_b = math.sqrt(1.0 - self.rem_a ** 2)
        self.rngs = [np.random.default_rng(s) for s in seeds]
        self.noise = np.zeros((0, 2, n))
        self.noise_row = 0
        self.remnant_state = np.zeros((2, n))
        self.idx = 0
        self.buf = np.zeros((2, int(self.lens.max()), n))
        self.state = np.zeros((2, 5, n))
        self.started = np.zeros(2, dtype=np.int64)
        self._err = np.zeros((2, n))
        self._cmd = np.zeros((2, n))
        self._no_noise = np.zeros((2, n))
        self._stepped = False
        # load the kernel now, not at the task's start inside a real-time loop (~10 ms from the cache)
        pilot_tick(self._err, self._cmd, self.prm, self.nd, self.lens, self.buf.copy(), self.state.copy(),
                   self.started.copy(), 0, self._no_noise, False, self.remnant_state.copy(), self.rem_a, self.rem_b,
                   np.empty((2, n)))

    def reset(self) -> None:
        """Forget what was seen (the task is off or the hands are off the stick); the remnant runs on."""
        if not self._stepped:       # nothing seen since the last reset
            return
        self.buf[:] = 0.0
        self.state[:] = 0.0
        self.started[:] = 0
        self._stepped = False

    def _noise(self) -> np.ndarray:
        if self.noise_row >= self.noise.shape[0]:
            self.noise = np.stack([g.standard_normal((_REMNANT_BLOCK, 2)) for g in self.rngs], axis=2)
            self.noise_row = 0
        row = self.noise[self.noise_row]
        self.noise_row += 1
        return row

    def noise_rows(self, m: int) -> np.ndarray:
        """The remnant noise of the next ``m`` steps, shape (m, 2, N): the rows :meth:`step` would
        draw, in order (zeros without remnant); the batch's compiled loop takes them per chunk."""
        if not self.any_remnant:
            return np.zeros((m, 2, self.n))
        rows = np.empty((m, 2, self.n))
        got = 0
        while got < m:
            if self.noise_row >= self.noise.shape[0]:
                self.noise = np.stack([g.standard_normal((_REMNANT_BLOCK, 2)) for g in self.rngs], axis=2)
                self.noise_row = 0
            take = min(m - got, self.noise.shape[0] - self.noise_row)
            rows[got:got + take] = self.noise[self.noise_row:self.noise_row + take]
            self.noise_row += take
            got += take
        return rows

    def step(self, err_pitch, err_roll, cmd_pitch=None, cmd_roll=None) -> np.ndarray:
        """Pilot output (pitch, roll) of every run, shape (2, N), for the displayed errors and, for
        the command shaping (``command_lag_s``), the commands they are errors from (default 0)."""
        e, c = self._err, self._cmd
        e[0] = err_pitch
        e[1] = err_roll
        c[0] = 0.0 if cmd_pitch is None else cmd_pitch
        c[1] = 0.0 if cmd_roll is None else cmd_roll
        noise = self._noise() if self.any_remnant else self._no_noise
        out = np.empty((2, self.n))
        pilot_tick(e, c, self.prm, self.nd, self.lens, self.buf, self.state, self.started, self.idx, noise,
                   self.any_remnant, self.remnant_state, self.rem_a, self.rem_b, out)
        self.idx += 1
        self._stepped = True
        return out


def _lag_factor(tau_s: np.ndarray, dt_s: float) -> np.ndarray:
    """Discrete first-order lag factor ``exp(-dt/tau)`` per run; 0 (no lag) where ``tau`` is 0."""
    return np.where(tau_s > 0, np.exp(-dt_s / np.where(tau_s > 0, tau_s, 1.0)), 0.0)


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
    roc_command_m_s: float = 0.0
    phi_error_rad: float = 0.0
    #: the bank angle the task commands (the roll axis's command shaping starts from it)
    phi_command_rad: float = 0.0
    task_active: bool = False


class StickSource:
    """Stick value per tick from the configured source.

    The pilot model pushes the stick through its force feel (``feel``, per axis: the law's stick
    parameters, :meth:`StickFeel.of`); scripted and replayed sticks are deflections, clipped to
    the travel.
    """

    def __init__(self, params: StickParams, dt_s: float, *, pitch_gain: float | None = None,
                 roll_gain: float | None = None, limit_deg: float = STICK_LIMIT_DEG,
                 feel: tuple[StickFeel, StickFeel] | None = None,
                 design: tuple[PilotAxisDesign, PilotAxisDesign] | None = None) -> None:
        self.params = params
        self.dt = dt_s
        self.limit = min(limit_deg, STICK_LIMIT_DEG)
        self.feel = feel or (StickFeel(self.limit), StickFeel(self.limit))
        self.feel = tuple(dataclasses.replace(f, travel=min(f.travel, self.limit)) for f in self.feel)
        self.pitch_gain = params.pitch.gain if params.pitch.gain is not None else pitch_gain
        self.roll_gain = params.roll.gain if params.roll.gain is not None else roll_gain
        self.pilot = None
        self.pilot_output = (0.0, 0.0)
        if params.source == "pilot":
            if design is None:
                if self.pitch_gain is None or self.roll_gain is None:
                    raise ConfigError("stick", "expected pilot gains (fixed, or set from the crossover), got none")
                design = (PilotAxisDesign.fixed(params.pitch, self.pitch_gain),
                          PilotAxisDesign.fixed(params.roll, self.roll_gain))
            self.design = design
            self.pilot = CrossoverPilot([design[0]], [design[1]], [params.seed], dt_s)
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
        lim_q, lim_r = self.feel[0].travel, self.feel[1].travel
        if p.source == "replay":
            pq, pr, ho = self.recording.at(t_s)
            return _clip(pq, lim_q), _clip(pr, lim_r), ho
        if p.source == "script":
            pq = sum(scripted_value(s, t_s) for s in p.script if s.axis == "pitch")
            pr = sum(scripted_value(s, t_s) for s in p.script if s.axis == "roll")
            return _clip(pq, lim_q), _clip(pr, lim_r), hands
        if not (obs.task_active and hands):
            self.pilot.reset()
            self.pilot_output = (0.0, 0.0)
            return 0.0, 0.0, hands
        out = self.pilot.step(obs.roc_error_m_s, obs.phi_error_rad, obs.roc_command_m_s, obs.phi_command_rad)
        fq, fr = float(out[0, 0]), float(out[1, 0])
        self.pilot_output = (fq, fr)
        feel_q, feel_r = self.feel
        return _clip(fq / feel_q.gradient, feel_q.travel), _clip(fr / feel_r.gradient, feel_r.travel), hands


def _clip(v: float, limit: float) -> float:
    """The stick's travel: a pilot cannot push past the stops."""
    return max(-limit, min(limit, v))
