"""The paper's evaluation tasks and their dependent measures (DESIGN 3).

Pitch task (``kind: roc``, the paper's): rate of climb +/-1000 ft/min, switching between climb and
descent every 10 s; performance band +/-10 % of the commanded rate. Roll task (``kind: bank``, the
flight tests' bank captures): bank angle +/-``bank_deg`` (first to the right), reversing every
``switch_s``, performance band +/-``bank_band_deg``, the rate of climb held at the trim's meanwhile.
Measures: performance ratio (fraction of task time inside the band), control activity (variance of
the stick), saturation-flag and combined-flag durations (longest continuous and total), achieved vs
requested surface increments, tracking error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

FT_MIN_TO_M_S = 0.3048 / 60.0


@dataclass(frozen=True)
class RocTaskParams:
    """Rate-of-climb task."""

    kind: str = field(default="roc", metadata={
        "choices": ("roc", "bank", "none"),
        "doc": "roc: the paper's rate-of-climb task; bank: bank-angle captures (the roll task, rate of climb "
               "held); none: no task"})
    start_s: float = field(default=5.0, metadata={"ge": 0, "unit": "s", "doc": "task start (after the engage sequence)"})
    roc_ft_min: float = field(default=1000.0, metadata={"gt": 0, "unit": "ft/min"})
    switch_s: float = field(default=10.0, metadata={"gt": 0, "unit": "s", "doc": "climb/descent switch period"})
    band_frac: float = field(default=0.10, metadata={"gt": 0, "lt": 1, "doc": "performance band, fraction of the commanded rate"})
    first: str = field(default="climb", metadata={"choices": ("climb", "descent")})
    bank_deg: float = field(default=30.0, metadata={
        "gt": 0, "le": 60, "unit": "deg", "doc": "bank task: the bank angle captured, alternately right and left"})
    bank_band_deg: float = field(default=5.0, metadata={
        "gt": 0, "le": 30, "unit": "deg", "doc": "bank task: performance band about the commanded bank"})

    def _sign(self, t_s: float) -> float:
        n = int((t_s - self.start_s) // self.switch_s)
        return 1.0 if (n % 2 == 0) == (self.first == "climb") else -1.0

    def command_m_s(self, t_s: float) -> float:
        """Commanded rate of climb at ``t_s`` (0 before the task starts and in the bank task)."""
        if self.kind != "roc" or t_s < self.start_s:
            return 0.0
        return self._sign(t_s) * self.roc_ft_min * FT_MIN_TO_M_S

    def bank_command_rad(self, t_s: float) -> float:
        """Commanded bank angle at ``t_s`` (0 before the task starts and in the rate-of-climb task);
        ``first: climb`` banks right first."""
        if self.kind != "bank" or t_s < self.start_s:
            return 0.0
        return self._sign(t_s) * math.radians(self.bank_deg)

    def active(self, t_s: float) -> bool:
        return self.kind != "none" and t_s >= self.start_s

    def time_line(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`active`, :meth:`command_m_s` and :meth:`bank_command_rad` at every time of
        ``t_s`` at once (the same values)."""
        t = np.asarray(t_s, dtype=float)
        started = t >= self.start_s
        n = np.floor_divide(t - self.start_s, self.switch_s)
        sign = np.where((np.mod(n, 2) == 0) == (self.first == "climb"), 1.0, -1.0)
        zero = np.zeros_like(t)
        roc = np.where(started, sign * (self.roc_ft_min * FT_MIN_TO_M_S), 0.0) if self.kind == "roc" else zero
        bank = np.where(started, sign * math.radians(self.bank_deg), 0.0) if self.kind == "bank" else zero.copy()
        return started & (self.kind != "none"), roc, bank


def longest_run_s(flag: np.ndarray, dt_s: float) -> float:
    """Longest continuous stretch of True in ``flag``, in seconds."""
    f = np.asarray(flag, dtype=bool)
    if not f.any():
        return 0.0
    padded = np.concatenate(([False], f, [False]))
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return float((edges[1::2] - edges[0::2]).max() * dt_s)


def performance_ratio(roc_m_s: np.ndarray, cmd_m_s: np.ndarray, band_frac: float, active: np.ndarray) -> float:
    """Fraction of task time with the rate of climb inside the band around the command."""
    act = np.asarray(active, dtype=bool)
    if not act.any():
        return float("nan")
    inside = np.abs(roc_m_s - cmd_m_s) <= band_frac * np.abs(cmd_m_s)
    return float(inside[act].mean())


def normalised_rms(error: np.ndarray, reference: np.ndarray) -> float:
    ref = np.asarray(reference)
    den = float(np.sqrt(np.mean(ref ** 2)))
    if den == 0:
        return float("nan")
    return float(np.sqrt(np.mean(np.asarray(error) ** 2)) / den)
