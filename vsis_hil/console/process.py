"""The console's station in a process of its own.

The page's server and the bus monitor are Python threads that hold the interpreter lock for a
while at a time (a page update, a burst of frames); on a loaded machine a thread of the same
process that waits for the lock can wait far longer than the 60 ms after which the servos drop an
experimenter station whose triggers stopped. So the station (:class:`ConsoleStation` on the bench's
:class:`~vsis_hil.runtime.busrunner.BusRunner`) runs in a child process with its own interpreter lock,
and the two sides share only the triggers (three floats in shared memory, the hold deadlines on the
system-wide monotonic clock) and two queues (the frames of each transaction out, what went on the
bus back).
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
import time

from vsis_hil.console.station import ConsoleStation, RemoteFeed, Transactions, Triggers

__all__ = ["StationProcess", "REALTIME_STATION_DT_S"]

#: the station's loop period in real time, s: enough for a station whose fastest message has a
#: 20 ms cycle, and it leaves the CPUs to the bench's 1 kHz loops
REALTIME_STATION_DT_S = 0.005


def _station_main(bus_cfg, mode: str, dt_s: float, startup_timeout_s: float, tick_timeout_s: float,
                  priority: int, storage, frames, sent, stop, results, parent_pid: int, security=None) -> None:
    from vsis_hil.errors import NodeError
    from vsis_hil.runtime.busrunner import BusRunner
    from vsis_hil.runtime.realtime import RealtimeSettings, RealtimeThread
    from vsis_hil.protocol import load_protocol
    from vsis_hil.protocol.buses import open_bus
    from vsis_hil.protocol.secoc import SecOC

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the console stops the station (a Ctrl-C reaches both)

    def watch() -> None:  # the console died, even by SIGKILL
        while not stop.is_set():
            if os.getppid() != parent_pid:
                stop.set()
                return
            time.sleep(0.2)
    threading.Thread(target=watch, daemon=True).start()
    station = ConsoleStation(Triggers(storage=storage), RemoteFeed(frames, sent))
    bus = open_bus("fbw", bus_cfg)
    summary: dict = {}
    try:
        protocol = load_protocol()
        # the station authenticates its triggers and settings as the scripted experimenter does
        runner = BusRunner(station, protocol, {"fbw": bus}, mode=mode, stop=stop,
                           startup_timeout_s=startup_timeout_s, tick_timeout_s=tick_timeout_s, dt_s=dt_s,
                           secoc=SecOC.from_config(protocol, security))
        if mode == "realtime":
            # SCHED_FIFO where permitted, below the bench's own loop
            with RealtimeThread(RealtimeSettings(priority=priority, spin_s=0.0)) as rt:
                summary = runner.run()
            summary["scheduler"] = rt.scheduler
        else:
            summary = runner.run()
    except NodeError as err:
        summary = {"error": str(err)}
    finally:
        bus.shutdown()
        results.put(summary)


class StationProcess:
    """Start the station for ``triggers`` and ``transactions`` on ``cfg``'s fbw bus; :meth:`wait`."""

    def __init__(self, cfg, mode: str, triggers: Triggers, transactions: Transactions) -> None:
        from vsis_hil.protocol import load_protocol
        from vsis_hil.protocol.secoc import SecOC

        SecOC.from_config(load_protocol(), cfg.security)  # a bad key file stops the console here, not in the child
        ctx = multiprocessing.get_context("spawn")
        storage = ctx.Array("d", 3, lock=False)
        for i, v in enumerate(triggers._until):
            storage[i] = v
        triggers._until = storage
        self._frames, self._sent, self._results = ctx.Queue(), ctx.Queue(), ctx.Queue()
        transactions.feed = self._frames
        self.transactions = transactions
        self.stop_event = ctx.Event()
        dt = cfg.control.dt_s if mode == "lockstep" else REALTIME_STATION_DT_S
        self.proc = ctx.Process(target=_station_main, name="console-station", daemon=True, args=(
            cfg.buses["fbw"], mode, dt, cfg.deployment.startup_timeout_s, cfg.deployment.tick_timeout_s,
            max(0, cfg.deployment.rt_priority - 10), storage, self._frames, self._sent, self.stop_event,
            self._results, os.getpid(), cfg.security))
        self._reader = threading.Thread(target=self._read_sent, name="console-station-sent", daemon=True)

    def start(self) -> "StationProcess":
        self.proc.start()
        self._reader.start()
        return self

    def _read_sent(self) -> None:
        while True:
            item = self._sent.get()
            if item is None:
                return
            self.transactions.sent_number(*item)

    def wait(self, stop: threading.Event) -> dict:
        """Until the station ends (the run's end in lock-step) or ``stop``; its summary."""
        summary = None
        while summary is None:
            if stop.is_set():
                self.stop_event.set()
            try:
                summary = self._results.get(timeout=0.2)
            except Exception:  # queue.Empty; or the station died without a word
                if not self.proc.is_alive() and self._results.empty():
                    summary = {"error": f"station process ended (exit {self.proc.exitcode})"}
        self.proc.join(timeout=5)
        self._sent.put(None)
        self._reader.join(timeout=2)
        return summary
