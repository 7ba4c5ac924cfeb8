"""Replay timing: which frames are sent, when, and how late they actually went out.

Scheduling is absolute: the send time of frame ``i`` is ``t0 + (t_i - t_first) / speed`` on the
monotonic clock, computed from the log times and never accumulated from sleeps, so a late frame
does not push the ones after it (no drift over a long replay). Each wait sleeps until shortly
before the deadline and spins the rest (``spin_s``): ``time.sleep`` alone overshoots by tens to
hundreds of microseconds on a loaded host, which would eat most of a 1 ms frame period.

The timing error of a frame is its actual send time (when ``send`` returned) minus its scheduled
time; :class:`TimingReport` gives its p50/p99/max over the replay. As-fast-as-possible replay
(``afap``) has no schedule and reports only the achieved speed.

On a loaded host the scheduler, not the sleep, dominates: a time slice of another process is
milliseconds. :func:`realtime_thread` sets the thread's timer slack to 1 ns and, on request
(``rt_priority``), SCHED_FIFO for the duration of the replay; the spin is kept short (0.5 ms by
default) so a real-time thread still sleeps most of the time and is not throttled by the kernel.

This module imports neither ``can`` nor ``mcap``; the sender is a callable.
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import os
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from vsis_hil.errors import ConfigError, VsisError
from vsis_hil.schema import check_constraints

__all__ = ["TimingOptions", "TimingReport", "schedule", "run_schedule", "realtime_thread"]


@dataclass(frozen=True)
class TimingOptions:
    """How a recording is played out in time."""

    speed: float = field(default=1.0, metadata={
        "gt": 0, "doc": "replay speed factor: 2 plays a 10 s log in 5 s"})
    afap: bool = field(default=False, metadata={"doc": "as fast as possible: no waiting at all"})
    start_s: float | None = field(default=None, metadata={
        "ge": 0, "unit": "s", "doc": "window start, log time after the first frame of the file"})
    end_s: float | None = field(default=None, metadata={
        "ge": 0, "unit": "s", "doc": "window end (inclusive), log time after the first frame"})
    loop: int = field(default=1, metadata={"ge": 1, "doc": "play the window this many times"})
    spin_s: float = field(default=0.0005, metadata={
        "ge": 0, "unit": "s", "doc": "busy-wait this long before each deadline instead of sleeping"})
    rt_priority: int | None = field(default=None, metadata={
        "ge": 1, "le": 99, "doc": "SCHED_FIFO priority of the sending thread while replaying "
                                  "(Linux; needs root or CAP_SYS_NICE); null: normal scheduling"})
    lead_s: float = field(default=0.005, metadata={
        "ge": 0, "unit": "s", "doc": "delay between the start call and the first scheduled send"})

    def __post_init__(self) -> None:
        for f in self.__dataclass_fields__.values():
            value = getattr(self, f.name)
            if value is not None:
                check_constraints(f.name, value, f.metadata)
        if self.start_s is not None and self.end_s is not None and self.end_s < self.start_s:
            raise ConfigError("end_s", f"expected >= start_s ({self.start_s:g} s), got {self.end_s:g}")


@dataclass
class TimingReport:
    """Figures of one replay.

    Attributes
    ----------
    frames : int
        Frames sent.
    log_duration_s : float
        Log time spanned by the sent frames, all loops, at speed 1.
    wall_duration_s : float
        Wall time from the first scheduled send to the last actual one.
    error_s : ndarray, shape (frames,)
        Actual minus scheduled send time per frame, s (empty for ``afap``).
    frames_per_bus : dict
        Frames sent per bus (filled by the sender, e.g. :func:`~vsis_hil.replay.player.replay_frames`).
    """

    frames: int
    log_duration_s: float
    wall_duration_s: float
    afap: bool
    speed: float
    error_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    frames_per_bus: dict = field(default_factory=dict)

    @property
    def achieved_speed(self) -> float | None:
        """Log time replayed per wall second (``None`` when nothing took any time)."""
        if self.wall_duration_s <= 0:
            return None
        return self.log_duration_s / self.wall_duration_s

    def summary(self) -> dict:
        """JSON-able figures; timing errors in microseconds."""
        out = {"frames": self.frames, "log_duration_s": self.log_duration_s,
               "wall_duration_s": self.wall_duration_s, "afap": self.afap,
               "speed": None if self.afap else self.speed,
               "achieved_speed": self.achieved_speed, "frames_per_bus": dict(self.frames_per_bus)}
        if self.error_s.size:
            e = self.error_s * 1e6
            out.update(timing_error_p50_us=float(np.percentile(e, 50)),
                       timing_error_p99_us=float(np.percentile(e, 99)),
                       timing_error_max_us=float(e.max()),
                       timing_error_min_us=float(e.min()))
        return out


def schedule(times_s: Sequence[float], options: TimingOptions) -> tuple[np.ndarray, np.ndarray]:
    """Frames to send and their send offsets.

    Parameters
    ----------
    times_s : sequence of float, shape (n,)
        Log time of every frame of the recording, s, in file order.
    options : TimingOptions

    Returns
    -------
    index : ndarray of int, shape (m,)
        Position in ``times_s`` of each frame to send, in send order (the window repeated
        ``loop`` times).
    offset_s : ndarray of float, shape (m,)
        Send time of each, s after the replay's start, already divided by ``speed``. Loop ``k``
        starts one window length plus one median frame interval after loop ``k-1``, so a looped
        periodic log keeps its period across the seam.
    """
    t = np.asarray(times_s, dtype=float)
    if t.ndim != 1:
        raise ConfigError("times_s", f"expected a 1-D sequence, got shape {t.shape}")
    if t.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    rel = t - t[0]
    keep = np.ones(t.size, dtype=bool)
    if options.start_s is not None:
        keep &= rel >= options.start_s
    if options.end_s is not None:
        keep &= rel <= options.end_s
    index = np.flatnonzero(keep)
    if index.size == 0:
        return index, np.zeros(0)
    w = rel[index]
    base = w - w[0]
    gaps = np.diff(w)
    gaps = gaps[gaps > 0]
    period = (base[-1] + (float(np.median(gaps)) if gaps.size else 0.0))
    n = options.loop
    all_index = np.tile(index, n)
    offsets = (np.tile(base, n) + np.repeat(np.arange(n) * period, index.size)) / options.speed
    return all_index, offsets


def run_schedule(offset_s: np.ndarray, send: Callable[[int], None], options: TimingOptions, *,
                 clock: Callable[[], float] = time.perf_counter,
                 sleep: Callable[[float], None] = time.sleep) -> TimingReport:
    """Call ``send(j)`` for each ``j`` at ``t0 + offset_s[j]`` (or at once for ``afap``).

    Parameters
    ----------
    offset_s : ndarray, shape (m,)
        Scheduled send offsets from :func:`schedule`, s.
    send : callable
        ``send(j)`` sends the ``j``-th scheduled frame; its exceptions propagate.
    clock, sleep
        Monotonic clock in seconds and its sleep (injectable for tests).
    """
    m = int(offset_s.size)
    log_duration = float(offset_s[-1] * options.speed) if m else 0.0
    # a full collection over a long recording's frame objects takes milliseconds: none while
    # sending (the loop itself allocates nothing that lives)
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        if options.afap:
            start = clock()
            for j in range(m):
                send(j)
            return TimingReport(m, log_duration, clock() - start, True, options.speed)
        with realtime_thread(options.rt_priority):
            return _timed(offset_s, send, options, clock, sleep, log_duration)
    finally:
        if was_enabled:
            gc.enable()


_PR_SET_TIMERSLACK, _PR_GET_TIMERSLACK = 29, 30


@contextlib.contextmanager
def realtime_thread(priority: int | None):
    """Tighten the calling thread's timing while the block runs, then restore it.

    Linux: the timer slack (how late the kernel may wake a sleeper, 50 us by default) is set to
    1 ns, and with ``priority`` the thread runs SCHED_FIFO at that priority, so other processes on
    a loaded host do not delay its wake-ups by a time slice (milliseconds). Elsewhere, or where the
    timer slack cannot be set, the block runs unchanged; a refused ``priority`` is an error.
    """
    libc = None
    old_slack = None
    if hasattr(os, "sched_setscheduler"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            old_slack = libc.prctl(_PR_GET_TIMERSLACK, 0, 0, 0, 0)
            if old_slack < 0 or libc.prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0) != 0:
                old_slack = None
        except (OSError, AttributeError):
            libc = old_slack = None
    old_policy = None
    try:
        if priority is not None:
            if not hasattr(os, "sched_setscheduler"):
                raise VsisError("rt_priority: SCHED_FIFO needs Linux")
            old_policy = (os.sched_getscheduler(0), os.sched_getparam(0))
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            except PermissionError as err:
                old_policy = None
                raise VsisError(f"rt_priority {priority}: SCHED_FIFO refused ({err.strerror}); "
                                f"run as root or with CAP_SYS_NICE, or leave it out") from err
        yield
    finally:
        if old_policy is not None:
            os.sched_setscheduler(0, old_policy[0], old_policy[1])
        if old_slack is not None:
            libc.prctl(_PR_SET_TIMERSLACK, old_slack, 0, 0, 0)


def _timed(offset_s, send, options, clock, sleep, log_duration) -> TimingReport:
    m = int(offset_s.size)
    errors = np.empty(m)
    spin = options.spin_s
    t0 = clock() + options.lead_s
    offsets = offset_s.tolist()  # float arithmetic on Python floats is faster in this loop
    now = clock()
    for j in range(m):
        target = t0 + offsets[j]
        wait = target - now
        if wait > spin:
            sleep(wait - spin)
        while clock() < target:
            pass
        send(j)
        now = clock()
        errors[j] = now - target
    wall = (now - t0) if m else 0.0
    return TimingReport(m, log_duration, wall, False, options.speed, errors)
