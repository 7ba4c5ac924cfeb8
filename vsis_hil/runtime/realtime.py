"""The real-time scheduler: a 1 ms loop on the monotonic clock, and the loop's figures.

:class:`PacedLoop` is the one real-time loop: each tick starts at its scheduled time, under
:class:`RealtimeThread` (SCHED_FIFO when permitted, CPU affinity, the garbage collector frozen and off,
sleep then spin), its lateness and compute time kept in :class:`TimingStats`. Two loops run on it:

- :class:`RoutedExecutive`: every node of the bench in this process, their frames routed by an
  :class:`~vsis_hil.nodes.offline.OfflineRouter` (joined to real buses by a
  :class:`~vsis_hil.nodes.bridge.BusBridge` where a node sits outside);
- :class:`NodeLoop`: one node on its buses, a :class:`~vsis_hil.runtime.busrunner.BusRunner`'s
  ``realtime_tick`` per tick (``vsis-hil node``, one thread per node); :func:`run_node` starts it.

Stale data is the watchdogs' business (E2E timeouts, the servo interlock), as on the aircraft.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from vsis_hil.errors import NodeError
from vsis_hil.nodes.base import TICK_S

__all__ = ["TimingStats", "RealtimeSettings", "RealtimeThread", "PacedLoop", "NodeLoop", "RoutedExecutive",
           "run_node"]


class TimingStats:
    """Real-time loop figures of one node (or of a whole executive), kept in preallocated arrays.

    ``add`` stores one loop's lateness (loop or slot start after its scheduled time), compute
    time in integer nanoseconds and the tick it ran; the arrays grow only when a run outlasts its
    expected length.
    """

    def __init__(self, period_s: float, expected_loops: int = 0) -> None:
        self.period_s = period_s
        self._late = np.zeros(max(16, expected_loops), dtype=np.int64)
        self._comp = np.zeros_like(self._late)
        self._tick = np.zeros_like(self._late)
        self.loops = 0
        self.misses = 0
        self.skipped = 0  # ticks never run: the loop fell behind and skipped ahead

    def add(self, late_ns: int, compute_ns: int, tick: int = -1) -> None:
        n = self.loops
        if n == self._late.size:
            self._late = np.concatenate([self._late, np.zeros_like(self._late)])
            self._comp = np.concatenate([self._comp, np.zeros_like(self._comp)])
            self._tick = np.concatenate([self._tick, np.zeros_like(self._tick)])
        self._late[n] = late_ns
        self._comp[n] = compute_ns
        self._tick[n] = tick
        self.loops = n + 1

    def compute_by_phase(self, cycle: int) -> list[float]:
        """Median compute time (us) of the loops whose tick is ``r`` modulo ``cycle``, for each
        ``r``: where a message schedule loads some ticks more than others."""
        comp = self._comp[: self.loops] / 1e3
        phase = self._tick[: self.loops] % cycle
        return [float(np.median(comp[phase == r])) if np.any(phase == r) else 0.0 for r in range(cycle)]

    def summary(self) -> dict:
        if not self.loops:
            return {"loops": 0}
        late = self._late[: self.loops] / 1e3
        comp = self._comp[: self.loops] / 1e3
        return {
            "loops": int(self.loops),
            "deadline_misses": int(self.misses),
            "ticks_skipped": int(self.skipped),
            "deadline_miss_rate": float((self.misses + self.skipped) / (self.loops + self.skipped)),
            "jitter_mean_us": float(late.mean()),
            "jitter_p50_us": float(np.percentile(late, 50)),
            "jitter_p99_us": float(np.percentile(late, 99)),
            "jitter_max_us": float(late.max()),
            "compute_mean_us": float(comp.mean()),
            "compute_p50_us": float(np.percentile(comp, 50)),
            "compute_p99_us": float(np.percentile(comp, 99)),
            "compute_max_us": float(comp.max()),
        }


@dataclass(frozen=True)
class RealtimeSettings:
    """How a real-time loop asks the system for determinism (``deployment.rt_*``)."""

    priority: int = 50  #: SCHED_FIFO priority; 0 keeps the normal scheduler
    cpus: tuple[int, ...] = ()  #: CPU affinity of the loop thread; empty: any
    spin_s: float = 200e-6  #: sleep until this long before a tick, then spin

    @classmethod
    def from_config(cls, dep) -> "RealtimeSettings":
        return cls(priority=dep.rt_priority, cpus=tuple(dep.rt_cpus), spin_s=dep.rt_spin_us * 1e-6)


class RealtimeThread:
    """Context manager: the calling thread under SCHED_FIFO (when permitted), pinned to CPUs, with the
    garbage collector frozen and off; everything restored on exit.

    ``scheduler`` says what was obtained, in one line (also when SCHED_FIFO was refused).
    ``process_wide=False`` leaves the garbage collector, the interpreter's switch interval and the
    process's other threads alone (a loop that shares its process with other loop threads, each on
    its own thread).

    With SCHED_FIFO the process's other threads (the log's sender, a parent watch) run under
    SCHED_FIFO one priority below the loop while it runs. Each of them takes the interpreter lock
    now and then; one that normal-priority work (another process's log writer) preempted while it
    held the lock would stall the loop until it ran again, for milliseconds, and a servo box would
    see its commands stop. Below the loop they never delay it otherwise.
    """

    def __init__(self, settings: RealtimeSettings, *, process_wide: bool = True) -> None:
        import gc
        import os

        self.settings = settings
        self.process_wide = process_wide
        self._gc = gc
        self._os = os
        self._old_policy = None
        self._old_affinity = None
        self._gc_was = None
        self._switch = 0.005
        #: (native thread id, old policy, old parameters) of the other threads raised to SCHED_FIFO
        self._raised: list[tuple[int, int, object]] = []
        self.scheduler = "normal scheduler"

    def __enter__(self) -> "RealtimeThread":
        os, st = self._os, self.settings
        if st.priority > 0 and hasattr(os, "sched_setscheduler"):
            try:
                self._old_policy = (os.sched_getscheduler(0), os.sched_getparam(0))
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(st.priority))
                self.scheduler = f"SCHED_FIFO priority {st.priority}"
            except (OSError, PermissionError) as err:
                self._old_policy = None
                self.scheduler = (f"normal scheduler (SCHED_FIFO priority {st.priority} refused: "
                                  f"{err.strerror or err}; run as root or grant CAP_SYS_NICE / an rtprio limit)")
        if st.cpus and hasattr(os, "sched_setaffinity"):
            try:
                self._old_affinity = os.sched_getaffinity(0)
                os.sched_setaffinity(0, st.cpus)
                self.scheduler += f", CPUs {','.join(map(str, st.cpus))}"
            except OSError as err:
                self._old_affinity = None
                self.scheduler += f", CPU affinity {st.cpus} refused: {err.strerror or err}"
        if not self.process_wide:
            return self
        if self._old_policy is not None:
            self._raise_others(max(1, st.priority - 1))
        import sys

        # other threads of this process (the log's sender, bus taps) must hand the interpreter lock
        # back within 100 us, not the default 5 ms, when the loop wakes
        self._switch = sys.getswitchinterval()
        sys.setswitchinterval(1e-4)
        gc = self._gc
        self._gc_was = gc.isenabled()
        gc.collect()
        gc.freeze()  # what exists now is never scanned again
        gc.disable()  # no collection pause inside the loop; reference counting still frees
        return self

    def _raise_others(self, priority: int) -> None:
        import threading

        os = self._os
        me = threading.get_ident()
        for t in threading.enumerate():
            tid = t.native_id
            if t.ident == me or tid is None:
                continue
            try:
                old = (os.sched_getscheduler(tid), os.sched_getparam(tid))
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            except OSError:  # the thread ended meanwhile
                continue
            self._raised.append((tid, *old))
        if self._raised:
            self.scheduler += f"; {len(self._raised)} other thread(s) at priority {priority}"

    def __exit__(self, *exc) -> None:
        import sys

        os, gc = self._os, self._gc
        for tid, policy, param in self._raised:
            try:
                os.sched_setscheduler(tid, policy, param)
            except OSError:
                pass
        self._raised = []
        if self.process_wide:
            sys.setswitchinterval(self._switch)
            if self._gc_was:
                gc.enable()
            gc.unfreeze()
        if self._old_affinity is not None:
            try:
                os.sched_setaffinity(0, self._old_affinity)
            except OSError:
                pass
        if self._old_policy is not None:
            try:
                os.sched_setscheduler(0, self._old_policy[0], self._old_policy[1])
            except OSError:
                pass


class PacedLoop:
    """The executives' 1 ms loop: each tick starts at its scheduled time on the monotonic clock.

    The loop thread runs under :class:`RealtimeThread` (SCHED_FIFO when permitted, optional CPU
    affinity, garbage collector frozen and off), sleeps until ``spin_s`` before each tick and spins
    the rest. A loop that fell more than 10 ticks behind skips ahead (the skipped ticks are
    counted) instead of bursting. Subclasses step the tick (:meth:`_tick`).
    """

    #: topic of the loop's figures every ``diag_every_ticks``
    loop_topic = "/diag/executive"
    #: the loop has its process to itself (see :class:`RealtimeThread`)
    process_wide = True

    def _init_loop(self, *, duration_s: float | None, dt_s: float, stop: threading.Event | None,
                   spin_s: float | None, settings: RealtimeSettings | None, diag_every_ticks: int) -> None:
        self.duration_s = duration_s
        self.dt_s = dt_s
        self.stop = stop or threading.Event()
        settings = settings or RealtimeSettings()
        if spin_s is not None:
            settings = RealtimeSettings(priority=settings.priority, cpus=settings.cpus, spin_s=spin_s)
        self.settings = settings
        self.diag_every = diag_every_ticks
        n = round((duration_s or 0.0) / dt_s) + 1
        self.period_ns = round(dt_s * 1e9)
        self.timing = TimingStats(period_s=dt_s, expected_loops=n)
        self.scheduler = ""
        self.misses = 0
        self.loops = 0

    def _tick(self, k: int, scheduled: int, deadline: int, t_tick: int) -> int:
        """Run tick ``k`` (scheduled at ``scheduled``, due by ``deadline``, started at ``t_tick``,
        all monotonic ns); returns the clock's reading at its end."""
        raise NotImplementedError

    def _started(self, t0_ns: int) -> None:
        """The loop starts now: tick 0 is at ``t0_ns`` on the Unix epoch (the records' log time)."""

    def _skipped(self, n: int) -> None:
        """``n`` ticks were skipped."""

    def _diag(self, topic: str, data: dict) -> None:
        """A diagnostics record at the current tick."""

    def _loop(self) -> None:
        period = round(self.dt_s * 1e9)
        spin = round(self.settings.spin_s * 1e9)
        now_ns = time.monotonic_ns
        sleep = time.sleep
        timing = self.timing
        every = self.diag_every
        with RealtimeThread(self.settings, process_wide=self.process_wide) as rt:
            self.scheduler = rt.scheduler
            start = now_ns()
            self._started(time.time_ns())
            end = None if self.duration_s is None else start + round(self.duration_s * 1e9)
            k = 0
            tick = self._tick
            while not self.stop.is_set():
                scheduled = start + k * period
                if end is not None and scheduled >= end:
                    break
                wait = scheduled - now_ns() - spin
                if wait > 0:
                    sleep(wait / 1e9)
                while now_ns() < scheduled:
                    pass
                t_tick = now_ns()
                deadline = scheduled + period
                t_end = tick(k, scheduled, deadline, t_tick)
                timing.add(t_tick - scheduled, t_end - t_tick, k)
                if t_end > deadline:
                    timing.misses += 1
                k += 1
                self.loops += 1
                if every and k % every == 0:
                    self._diag_window(k, every)
                behind = (now_ns() - start) // period - k
                if behind > 10:
                    self._skipped(behind)
                    timing.skipped += behind
                    k += behind
        self.misses = timing.misses

    def _diag_window(self, k: int, n: int) -> None:
        """The loop's figures over the last ``n`` ticks on ``/diag/executive``."""
        t = self.timing
        lo = max(0, t.loops - n)
        late = t._late[lo: t.loops]
        comp = t._comp[lo: t.loops]
        self._diag(self.loop_topic, {"tick": k, "misses": t.misses, "ticks_skipped": t.skipped,
                                       "lateness_max_us": float(late.max()) / 1e3,
                                       "compute_max_us": float(comp.max()) / 1e3,
                                       "compute_mean_us": float(comp.mean()) / 1e3})


class NodeLoop(PacedLoop):
    """A bus runner's own real-time loop (:class:`~vsis_hil.runtime.busrunner.BusRunner`): each tick is
    the runner's ``realtime_tick``."""

    def __init__(self, runner) -> None:
        self.runner = runner
        rt = runner.realtime
        self.process_wide = rt is not None and runner.realtime_process_wide
        if rt is None:
            rt = RealtimeSettings(priority=0, cpus=(), spin_s=runner.spin_s)
        self.loop_topic = f"/diag/{runner.logic.name}/loop"
        self._init_loop(duration_s=runner.duration_s, dt_s=runner.dt_s, stop=runner.stop, spin_s=None,
                        settings=rt, diag_every_ticks=1000 if runner.realtime is not None else 0)
        self.timing = runner.timing

    def _started(self, t0_ns: int) -> None:
        self.runner.loop_t0_ns = t0_ns

    def _tick(self, k: int, scheduled: int, deadline: int, t_tick: int) -> int:
        self.runner.realtime_tick(k, (t_tick - scheduled) // self.period_ns)
        return time.monotonic_ns()

    def _diag(self, topic: str, data: dict) -> None:
        self.runner.diag(topic, data)


class RoutedExecutive(PacedLoop):
    """The real-time executive of a bench whose every node is in this process on in-process buses.

    Nothing outside the process can see such a bus (``vsis_local`` and ``virtual`` channels are
    private to the run), so the loop hands the frames on itself: an
    :class:`~vsis_hil.nodes.offline.OfflineRouter` paced by :class:`PacedLoop`. Every frame is
    encoded, protected, recorded, E2E-checked and decoded exactly as on a bus, and every node sees at
    tick ``k`` what was sent before it, as in lock-step and offline: a real-time run is the offline
    run frame for frame as long as no tick is skipped (a late tick still delivers by tick; a skipped
    one is missing, and the E2E timeouts and the interlock's watchdogs, which count ticks, see the
    gap). Each node's timing is its share of the tick (its step); the delivery of the tick's frames
    before the first node and their encoding after the last count in the tick's :attr:`timing`
    only.

    With a ``bridge`` (:class:`~vsis_hil.nodes.bridge.BusBridge`) the routing is joined to buses:
    each tick starts by taking what arrived from outside the process (a servo box in its own
    process, a real device) into the router, and ends by putting the tick's frames on their buses.
    Before the loop the executive announces its nodes until every DBC node in ``external`` has sent
    a heartbeat (within ``startup_timeout_s``).

    ``poll`` is called once per tick after the nodes (the log recorder's hand-off);
    ``on_start(t0_ns)`` when the loop starts, with tick 0's time on the Unix epoch.
    """

    def __init__(self, router, *, duration_s: float, dt_s: float = TICK_S, stop: threading.Event | None = None,
                 spin_s: float | None = None, settings: RealtimeSettings | None = None,
                 diag_every_ticks: int = 1000, poll: Callable[[], None] | None = None,
                 on_start: Callable[[int], None] | None = None,
                 diag: Callable[[str, dict, int], None] | None = None, bridge=None,
                 external: tuple[str, ...] = (), startup_timeout_s: float = 20.0) -> None:
        self.router = router
        self.bridge = bridge
        self.external = tuple(external)
        self.startup_timeout_s = startup_timeout_s
        self._poll = poll
        self._on_start = on_start
        self._log = diag
        n = len(router.logics)
        self._marks = [0] * (n + 1)
        self.node_timing = [TimingStats(period_s=dt_s, expected_loops=round(duration_s / dt_s) + 1)
                            for _ in range(n)]
        self._tick_now = 0
        self._init_loop(duration_s=duration_s, dt_s=dt_s, stop=stop, spin_s=spin_s, settings=settings,
                        diag_every_ticks=diag_every_ticks)

    def _started(self, t0_ns: int) -> None:
        if self._on_start is not None:
            self._on_start(t0_ns)

    def _tick(self, k: int, scheduled: int, deadline: int, t_tick: int) -> int:
        router = self.router
        router.tick = k
        self._tick_now = k
        marks = self._marks
        bridge = self.bridge
        try:
            if bridge is not None:
                bridge.take(k, (t_tick - scheduled) // self.period_ns)
            router.step(marks, time.monotonic_ns)
            if bridge is not None:
                bridge.send_wire()
        except NodeError:
            raise
        except Exception as err:
            raise NodeError(f"executive failed at tick {k}: {type(err).__name__}: {err}") from err
        t0 = marks[0]
        for i, nt in enumerate(self.node_timing):
            t1 = marks[i + 1]
            nt.add(t0 - scheduled, t1 - t0, k)
            if t1 > deadline:
                nt.misses += 1
            t0 = t1
        if self._poll is not None:
            self._poll()
        return time.monotonic_ns()

    def _skipped(self, n: int) -> None:
        for nt in self.node_timing:
            nt.skipped += n

    def _diag(self, topic: str, data: dict) -> None:
        if self._log is not None:
            self._log(topic, data, self._tick_now)

    def run(self) -> dict[str, dict]:
        try:
            if self.bridge is not None and self.external:
                self.bridge.wait_for(self.external, self.startup_timeout_s, self.stop)
            self._loop()
        finally:
            out = self.router.finish()
            for logic, nt in zip(self.router.logics, self.node_timing):
                out[logic.name]["timing"] = nt.summary()
        out["executive"] = {"timing": self.timing.summary(), "scheduler": self.scheduler,
                            "routing": "in-process" if self.bridge is None else "in-process, bridged to the buses"}
        if self.bridge is not None:
            out["executive"]["bridge"] = self.bridge.summary()
        return out


def run_node(runner) -> None:
    """A bus runner in real time: announce the node until its peers' heartbeats are in, then its
    :class:`NodeLoop` until the runner's duration ends or its ``stop`` is set."""
    runner.wait_for_peers()
    loop = NodeLoop(runner)
    try:
        loop._loop()
    finally:
        runner.scheduler = loop.scheduler
