"""The black-box tester: it plays every node around the servos and watches what the servos say.

:class:`BusTester` speaks only the bus protocol (the DBC). It acts as

* the VSS controller: ``SurfaceCmd`` every 1 ms and ``Heartbeat_CONTROLLER`` every 100 ms;
* the safety-pilot panel (``SafetyPilotPanel``: triggers, disconnect, column and wheel force), the
  experimenter station (``ExperimenterTriggers``: triggers, fault reset) and the evaluation pilot's
  stick (``Stick``: deflection, hands-on sensor);
* the plant on the simulation bus (``SurfaceLoads``, ``MechControls``, ``SensorAirData2``);

each at its DBC cycle time and, like an event-plus-cyclic sender, at once when a value changes. It
records ``ElevatorServoStatus``, ``AileronServoStatus`` and ``InterlockStatus`` with their times, and
checks their E2E protection. Every frame it sends goes through a
:class:`~vsis_hil.verify.faults.FaultInjectingBus`, so a scenario can damage any of them.

Two clocks, one scenario code:

``realtime``
    a 1 kHz loop thread sends and receives on the wall clock; times are wall-clock ms (frame
    timestamps where the interface gives them); the scenario thread waits on what arrives.
``lockstep``
    the tester is the bench clock (``Clock`` / ``ClockAck``, see :mod:`vsis_hil.runtime.lockstep`): a
    tick sends the stimulus of that tick, then ``Clock(k)``, and collects the target's frames up to
    its ``ClockAck(k)``. Times are ticks (1 ms each), exactly reproducible. The target sees the
    tester's tick-k frames in its tick k and answers in the same tick, so a "same tick" reaction
    measures 0 ms.
"""

from __future__ import annotations

import bisect
import threading
import time
from dataclasses import dataclass, field, fields, replace
from typing import Callable, Mapping

from vsis_hil.errors import NodeError
from vsis_hil.runtime.lockstep import STOP_TICK, TickTally, delivers_in_send
from vsis_hil.protocol.contract import NodeState
from vsis_hil.protocol.dbc import Protocol
from vsis_hil.protocol.e2e import E2EChecker, E2EOutcome
from vsis_hil.verify.buswrap import ReadFilteredBus
from vsis_hil.verify.faults import FaultInjectingBus

__all__ = ["Stimulus", "Obs", "Edge", "BusTester", "OBSERVED"]

#: node state name -> its DBC number (Heartbeat_<node>.NodeState)
NODE_STATES = {s.name: int(s) for s in NodeState}

#: what the tester records from the target
OBSERVED = ("ElevatorServoStatus", "AileronServoStatus", "InterlockStatus", "Heartbeat_SERVO_ELEV")
#: frames of a controller other than the tester (a stand-in process), watched to know it is alive
_WATCHED = ("SurfaceCmd", "Heartbeat_CONTROLLER")


@dataclass
class Stimulus:
    """Everything the tester puts on the buses, as held values (the DBC's Python signal names)."""

    sp_pitch: bool = False
    """safety-pilot pitch trigger"""
    sp_roll: bool = False
    disconnect: bool = False
    """safety-pilot disconnect"""
    column_force_n: float = 0.0
    """safety-pilot force on the column (overpowering the elevator servo)"""
    wheel_force_n: float = 0.0
    exp_pitch: bool = False
    """experimenter pitch trigger"""
    exp_roll: bool = False
    fault_reset: bool = False
    """experimenter latched-fault reset request"""
    stick_pitch_deg: float = 0.0
    stick_roll_deg: float = 0.0
    hands_on: bool = True
    """evaluation pilot's hand on the sidestick"""
    commands: bool = True
    """the tester sends SurfaceCmd (as the controller)"""
    de_cmd_rad: float = 0.0
    da_cmd_rad: float = 0.0
    dr_cmd_rad: float = 0.0
    heartbeat: bool = True
    """the tester sends Heartbeat_CONTROLLER"""
    controller_state: str = "RUNNING"
    """NodeState of the controller heartbeat (INIT, WAITING, RUNNING, STOPPING, FAULT)"""
    he_nm: float = 0.0
    """elevator hinge moment the plant reports"""
    ha_nm: float = 0.0
    hr_nm: float = 0.0
    de_mech_rad: float = 0.0
    """elevator position set by the mechanical controls"""
    da_mech_rad: float = 0.0
    dr_mech_rad: float = 0.0
    alt_m: float = 3962.0
    ias_m_s: float = 115.0
    roc_m_s: float = 0.0

    def triggers(self, held: bool) -> dict:
        return dict(sp_pitch=held, sp_roll=held, exp_pitch=held, exp_roll=held)


_FIELDS = {f.name for f in fields(Stimulus)}


def _b(v: bool) -> int:
    return 1 if v else 0


#: message -> (bus, stimulus fields it carries, values from the stimulus, enabled?)
_TX: dict[str, tuple[str, tuple[str, ...], Callable[[Stimulus], dict], Callable[[Stimulus], bool]]] = {
    "SurfaceCmd": ("fbw", ("commands", "de_cmd_rad", "da_cmd_rad", "dr_cmd_rad"),
                   lambda s: {"de_cmd_rad": s.de_cmd_rad, "da_cmd_rad": s.da_cmd_rad, "dr_cmd_rad": s.dr_cmd_rad},
                   lambda s: s.commands),
    "Heartbeat_CONTROLLER": ("fbw", ("heartbeat", "controller_state"),
                             lambda s: {"node_state": NODE_STATES[s.controller_state]}, lambda s: s.heartbeat),
    "SafetyPilotPanel": ("fbw", ("sp_pitch", "sp_roll", "disconnect", "column_force_n", "wheel_force_n"),
                         lambda s: {"trigger_pitch": _b(s.sp_pitch), "trigger_roll": _b(s.sp_roll),
                                    "disconnect": _b(s.disconnect), "column_force_n": s.column_force_n,
                                    "wheel_force_n": s.wheel_force_n}, lambda s: True),
    "ExperimenterTriggers": ("fbw", ("exp_pitch", "exp_roll", "fault_reset"),
                             lambda s: {"trigger_pitch": _b(s.exp_pitch), "trigger_roll": _b(s.exp_roll),
                                        "fault_reset": _b(s.fault_reset)}, lambda s: True),
    "Stick": ("fbw", ("stick_pitch_deg", "stick_roll_deg", "hands_on"),
              lambda s: {"pitch_deg": s.stick_pitch_deg, "roll_deg": s.stick_roll_deg, "hands_on": _b(s.hands_on)},
              lambda s: True),
    "Heartbeat_STICK": ("fbw", (), lambda s: {"node_state": NODE_STATES["RUNNING"]}, lambda s: True),
    "Heartbeat_SP_PANEL": ("fbw", (), lambda s: {"node_state": NODE_STATES["RUNNING"]}, lambda s: True),
    "Heartbeat_EXP_STATION": ("fbw", (), lambda s: {"node_state": NODE_STATES["RUNNING"]}, lambda s: True),
    "SurfaceLoads": ("sim", ("he_nm", "ha_nm", "hr_nm"),
                     lambda s: {"he_nm": s.he_nm, "ha_nm": s.ha_nm, "hr_nm": s.hr_nm}, lambda s: True),
    "MechControls": ("sim", ("de_mech_rad", "da_mech_rad", "dr_mech_rad"),
                     lambda s: {"de_mech_rad": s.de_mech_rad, "da_mech_rad": s.da_mech_rad,
                                "dr_mech_rad": s.dr_mech_rad}, lambda s: True),
    "SensorAirData2": ("sim", ("alt_m", "ias_m_s", "roc_m_s"),
                       lambda s: {"ias_m_s": s.ias_m_s, "alt_m": s.alt_m, "roc_m_s": s.roc_m_s}, lambda s: True),
    "Heartbeat_PLANT": ("sim", (), lambda s: {"node_state": NODE_STATES["RUNNING"]}, lambda s: True),
}
#: frames in sequence after a counter jump that the target's checker holds as SYNC
_SYNC_FRAMES = E2EChecker(0).sync_frames
_FIELD_MESSAGES: dict[str, tuple[str, ...]] = {}
for _name, (_bus, _flds, _v, _e) in _TX.items():
    for _f in _flds:
        _FIELD_MESSAGES[_f] = _FIELD_MESSAGES.get(_f, ()) + (_name,)


@dataclass(frozen=True)
class Obs:
    """One received frame of the target, decoded."""

    t_ms: float
    v: Mapping[str, float]

    def __getitem__(self, key: str) -> float:
        return self.v[key]


@dataclass
class Edge:
    """A stimulus change; ``t_ms`` is when the first frame carrying it left (or was due, for a
    message switched off)."""

    changes: dict
    messages: set = field(default_factory=set)
    t_ms: float | None = None


@dataclass
class _TxState:
    name: str
    bus: str
    cycle: int
    last_k: int | None = None
    dirty: bool = False


class BusTester:
    """Drive and observe a servo target over the ``fbw`` and ``sim`` buses.

    Parameters
    ----------
    protocol : the compiled DBC.
    buses : open python-can buses ``{"fbw": ..., "sim": ...}`` (the tester's own bus objects).
    mode : "realtime" or "lockstep".
    target_nodes : DBC nodes whose ``ClockAck`` a lock-step tick waits for (the servo emulator
        acknowledges as ``SERVO_ELEV``).
    tick_timeout_s : lock-step: longest wait for the target's acknowledgement of a tick.
    bus_kwargs : the python-can keyword arguments the buses were opened with, when known; a
        controller process started for a scenario joins the same channels with them.
    secoc : a :class:`~vsis_hil.protocol.secoc.SecOC` with the target's key: the tester's frames
        of its messages go out with their authenticators (the attack scenarios' forged frames
        without); None: no authentication.
    """

    def __init__(self, protocol: Protocol, buses: Mapping[str, object], *, mode: str = "realtime",
                 target_nodes: tuple[str, ...] = ("SERVO_ELEV",), tick_timeout_s: float = 5.0,
                 bus_kwargs: Mapping[str, Mapping] | None = None, realtime=None, secoc=None) -> None:
        if mode not in ("realtime", "lockstep"):
            raise ValueError(f"mode: expected 'realtime' or 'lockstep', got {mode!r}")
        import can  # noqa: F401  (fail early without python-can)

        self.protocol = protocol
        self.mode = mode
        self.tick_timeout_s = tick_timeout_s
        self.bus_kwargs = {b: dict(kw) for b, kw in bus_kwargs.items()} if bus_kwargs else None
        #: real time: the 1 kHz loop thread under these RealtimeSettings (SCHED_FIFO when
        #: permitted, sleep then spin); None: the normal scheduler, sleeping to each tick
        self.realtime = realtime
        self._wall0 = time.time()
        self._k = 0
        #: tester time from which every stream switched back on is valid at the target again
        self.resync_due_ms = 0.0
        self.stim = Stimulus()
        self._lock = threading.RLock()
        self._cond = threading.Condition(self._lock)
        self.buses: dict[str, FaultInjectingBus] = {}
        self.secoc = secoc
        authenticator = secoc.authenticator() if secoc is not None else None
        # lock-step: count the frames the target's acknowledgements announce (as the bench clock does)
        self._count = {b: not delivers_in_send(bus) for b, bus in buses.items()}
        for b, bus in buses.items():
            ids = {m.frame_id: m.data_id for m in protocol.bus(b).messages.values() if m.protected}
            auth_ids = {p.frame_id: n for n, p in secoc.pairs.items() if p.bus == b} if secoc is not None else {}
            self.buses[b] = FaultInjectingBus(ReadFilteredBus(bus), ids, self.now_ms, authenticator=authenticator,
                                              auth_ids=auth_ids)
        from vsis_hil.nodes.base import TxBank

        self._txbank = TxBank(protocol)
        self._tx = {n: _TxState(n, b, self._cycle_ticks(n)) for n, (b, *_r) in _TX.items() if b in self.buses}
        self._edges: list[Edge] = []
        # what the tester receives
        self._rx: dict[str, dict[int, str]] = {b: {} for b in self.buses}
        for name in (*OBSERVED, *_WATCHED):
            m = protocol.message(name)
            if m.bus in self._rx:
                self._rx[m.bus][m.frame_id] = name
        self.history: dict[str, list[Obs]] = {n: [] for n in (*OBSERVED, *_WATCHED)}
        self._times: dict[str, list[float]] = {n: [] for n in self.history}
        self._checkers = {n: E2EChecker(protocol.message(n).data_id, timeout_s=float("inf"), clock=lambda: 0.0)
                          for n in OBSERVED if protocol.message(n).protected}
        self.target_e2e_errors: dict[str, int] = {n: 0 for n in self._checkers}
        self.error_frames_seen = 0
        contract = protocol.contract
        self._ack_ids = {contract.node_id(n) for n in target_nodes}
        self._clock_id = contract.clock_id
        for b, bus in self.buses.items():
            if mode == "lockstep" and self._count[b]:
                continue  # counting needs every frame
            wanted = sorted({*self._rx[b], contract.clock_ack_id})
            try:
                bus.set_filters([{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in wanted])
            except (AttributeError, NotImplementedError):
                pass
        self.loop_lateness_ms: list[float] = []
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._ticking = False

    # -- time -------------------------------------------------------------------------------------
    def now_ms(self) -> float:
        """Tester time: wall-clock ms since start (real time), or the current tick (lock-step)."""
        if self.mode == "lockstep":
            return float(self._k)
        return (time.time() - self._wall0) * 1000.0

    def authenticated(self, message: str) -> bool:
        """Whether the tester authenticates ``message`` (and the target is taken to verify it)."""
        return self.secoc is not None and message in self.secoc.pairs

    def _cycle_ticks(self, name: str) -> int:
        return self.protocol.contract.cycle_ticks(name)[0]

    # -- life cycle -------------------------------------------------------------------------------
    def start(self) -> None:
        """Begin sending (real time: start the 1 kHz loop; lock-step: nothing runs between ticks)."""
        if self.mode == "realtime" and self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._loop, name="verify-tester", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Stop the loop (real time) or send the clock's stop frame (lock-step)."""
        if self._thread is not None:
            self._stop.set()
            self._thread.join(timeout=5.0)
            self._thread = None
        self.pause_clock()

    def close(self) -> None:
        self.stop()
        for bus in self.buses.values():
            bus.shutdown()

    def __enter__(self) -> "BusTester":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- stimulus ---------------------------------------------------------------------------------
    def set(self, **changes) -> float:
        """Change held stimulus values; returns the tester time the change went on the bus.

        Real time waits (at most 1 s) for the loop to send it; lock-step runs one tick.
        """
        unknown = sorted(set(changes) - _FIELDS)
        if unknown:
            raise KeyError(f"unknown stimulus {unknown[0]!r}; expected one of {', '.join(sorted(_FIELDS))}")
        if "controller_state" in changes and changes["controller_state"] not in NODE_STATES:
            raise KeyError(f"controller_state: expected one of {', '.join(NODE_STATES)}, "
                           f"got {changes['controller_state']!r}")
        with self._lock:
            old = self.stim
            self.stim = replace(self.stim, **changes)
            # a stream switched back on continues the tester's own counter, which the target's
            # checker takes as a new sequence: WRONG_SEQUENCE, then SYNC frames before it is data
            # again (profile 1); ``resync_due_ms`` is when its frames are valid at the target
            for m, (_bus, _f, _v, enabled) in _TX.items():
                if m in self._tx and not enabled(old) and enabled(self.stim):
                    due = self.now_ms() + (_SYNC_FRAMES + 2) * self._cycle_ticks(m)
                    self.resync_due_ms = max(self.resync_due_ms, due)
            msgs = {m for f in changes for m in _FIELD_MESSAGES.get(f, ()) if m in self._tx}
            edge = Edge(dict(changes), set(msgs))
            for m in msgs:
                self._tx[m].dirty = True
            if msgs:
                self._edges.append(edge)
            else:
                edge.t_ms = self.now_ms()
        if edge.t_ms is None:
            if self.mode == "lockstep":
                self.tick()
            else:
                with self._cond:
                    if not self._cond.wait_for(lambda: edge.t_ms is not None or self._error is not None, timeout=1.0):
                        raise NodeError("tester: the send loop did not send a stimulus change within 1 s")
                    self._raise_loop_error()
        return float(edge.t_ms)

    def _service_tx(self, k: int) -> None:
        """Send what is due at loop iteration / tick ``k`` (caller holds the lock)."""
        import can

        now = self.now_ms()
        s = self.stim
        sent_names = set()
        for name, st in self._tx.items():
            bus_name, _f, values, enabled = _TX[name]
            due = st.dirty or st.last_k is None or k - st.last_k >= st.cycle
            if not due:
                continue
            st.dirty = False
            st.last_k = k
            sent_names.add(name)
            if not enabled(s):
                continue
            ch = self._txbank.channel(name)
            data = ch.encode(values(s))
            self.buses[bus_name].send(can.Message(arbitration_id=ch.codec.frame_id, data=data, is_extended_id=False))
        if self._edges:
            for e in self._edges:
                e.messages -= sent_names
                if not e.messages and e.t_ms is None:
                    e.t_ms = now
            self._edges = [e for e in self._edges if e.t_ms is None]
        for bus in self.buses.values():
            bus.service(now)

    # -- faults -----------------------------------------------------------------------------------
    def bus_of(self, message: str) -> FaultInjectingBus:
        return self.buses[self.protocol.message(message).bus]

    def clear_faults(self) -> None:
        for bus in self.buses.values():
            bus.clear()

    def sent_frames(self, message: str, *, since_ms: float = float("-inf"), valid_only: bool = True) -> list[float]:
        """Times the tester sent frames of ``message`` (undamaged ones by default)."""
        from vsis_hil.verify.faults import send_times

        bus = self.bus_of(message)
        with self._lock:
            frames = list(bus.sent)
        fid = self.protocol.message(message).frame_id
        return [t for t in send_times(frames, fid, valid_only=valid_only) if t >= since_ms]

    def clear_records(self) -> None:
        """Forget sent and received frames (each scenario attempt starts clean)."""
        with self._lock:
            for bus in self.buses.values():
                bus.sent.clear()
            for n in self.history:
                self.history[n] = []
                self._times[n] = []
            self.loop_lateness_ms = []

    # -- receive ----------------------------------------------------------------------------------
    def _on_frame(self, bus: str, msg, t_ms: float) -> None:
        if msg.is_error_frame:
            self.error_frames_seen += 1
            return
        name = self._rx[bus].get(msg.arbitration_id)
        if name is None:
            return
        codec = self.protocol.message(name)
        if len(msg.data) != codec.dlc:
            if name in self.target_e2e_errors:
                self.target_e2e_errors[name] += 1
            return
        checker = self._checkers.get(name)
        # an observer: the frames in sequence after a counter jump (SYNC) are the target's too
        if checker is not None and checker.check(msg.data) not in (E2EOutcome.OK, E2EOutcome.LOST, E2EOutcome.SYNC):
            self.target_e2e_errors[name] += 1
            return
        obs = Obs(t_ms, codec.decode(msg.data))
        times = self._times[name]
        hist = self.history[name]
        if times and t_ms < times[-1]:
            # a frame timestamped before the previous one (clock granularity): keep the order of arrival
            obs = Obs(times[-1], obs.v)
        hist.append(obs)
        times.append(obs.t_ms)

    def reset_target_checks(self) -> None:
        """Restart the E2E checks of the target's frames (after a target power cycle)."""
        for c in self._checkers.values():
            c.reset()

    def _rx_time_ms(self, msg, drained_ms: float) -> float:
        ts = getattr(msg, "timestamp", None)
        if ts:
            t = (ts - self._wall0) * 1000.0
            # trust the frame's timestamp when it is on this host's wall clock
            if drained_ms - 1000.0 <= t <= drained_ms + 1.0:
                return t
        return drained_ms

    def _drain(self) -> None:
        for b, bus in self.buses.items():
            while True:
                msg = bus.recv(timeout=0.0)
                if msg is None:
                    break
                self._on_frame(b, msg, self._rx_time_ms(msg, self.now_ms()))

    # -- the real-time loop -----------------------------------------------------------------------
    def _loop(self) -> None:
        import contextlib

        from vsis_hil.runtime.realtime import RealtimeThread

        rt = self.realtime
        spin = rt.spin_s if rt is not None else 0.0
        with RealtimeThread(rt, process_wide=False) if rt is not None else contextlib.nullcontext():
            self._run_loop(spin)

    def _run_loop(self, spin: float) -> None:
        period = 0.001
        start = time.monotonic()
        k = 0
        try:
            while not self._stop.is_set():
                scheduled = start + k * period
                wait = scheduled - time.monotonic() - spin
                if wait > 0:
                    time.sleep(wait)
                while time.monotonic() < scheduled:
                    pass
                late = time.monotonic() - scheduled
                with self._cond:
                    self.loop_lateness_ms.append(late * 1000.0)
                    self._service_tx(k)
                    self._drain()
                    self._cond.notify_all()
                k += 1
                behind = int((time.monotonic() - start) / period) - k
                if behind > 10:
                    k += behind
        except BaseException as err:  # surfaced to the scenario thread by _raise_loop_error
            with self._cond:
                self._error = err
                self._cond.notify_all()

    def _raise_loop_error(self) -> None:
        if self._error is not None:
            raise NodeError(f"tester loop failed: {self._error!r}") from self._error

    # -- lock-step --------------------------------------------------------------------------------
    def send_clock(self, tick: int) -> None:
        import can

        for b, bus in self.buses.items():
            data = bytes(self.protocol.message("Clock", b).encode({"tick": tick}))
            bus.bus.send(can.Message(arbitration_id=self._clock_id, data=data, is_extended_id=False))

    def pause_clock(self) -> None:
        """Lock-step: stop the target's runner (clock stop frame); :meth:`wait_target_ready` resumes."""
        if self.mode == "lockstep" and self._ticking:
            self.send_clock(STOP_TICK)
            self._ticking = False

    def wait_target_ready(self, timeout_s: float = 20.0) -> None:
        """Wait until the target is on the bus: a heartbeat (lock-step: it waits for the clock) or a
        status frame (real time)."""
        deadline = time.monotonic() + timeout_s
        if self.mode == "lockstep":
            hb = self.protocol.message("Heartbeat_SERVO_ELEV")
            while time.monotonic() < deadline:
                for b, bus in self.buses.items():
                    msg = bus.recv(timeout=0.01)
                    while msg is not None:
                        if msg.arbitration_id == hb.frame_id:
                            self._ticking = True
                            # the target discards what came before its first clock frame: an empty
                            # first tick, so the stimulus starts in a tick the target counts
                            self.tick(1, stimulus=False)
                            return
                        msg = bus.recv(timeout=0.0)
            raise NodeError(f"target: no heartbeat of SERVO_ELEV within {timeout_s:g} s (is the servo on the bus, "
                            f"in lock-step mode?)")
        with self._cond:
            ok = self._cond.wait_for(lambda: bool(self.history["ElevatorServoStatus"]) or self._error is not None,
                                     timeout=timeout_s)
            self._raise_loop_error()
        if not ok:
            raise NodeError(f"target: no ElevatorServoStatus within {timeout_s:g} s (nothing answers on the bus)")

    def tick(self, n: int = 1, *, stimulus: bool = True) -> None:
        """Lock-step: run ``n`` ticks (stimulus, clock, collect up to the target's acknowledgements)."""
        for _ in range(n):
            k = self._k
            if stimulus:
                with self._lock:
                    self._service_tx(k)
            self.send_clock(k)
            deadline = time.monotonic() + self.tick_timeout_s
            for b, bus in self.buses.items():
                tally = TickTally(self.protocol, b, k, self._ack_ids, self._count[b])
                while not tally.done:
                    remaining = deadline - time.monotonic()
                    if remaining <= 0:
                        if tally.pending:
                            raise NodeError(f"target did not finish tick {k} within {self.tick_timeout_s:g} s "
                                            f"on bus {b}")
                        raise NodeError(f"bus {b} lost frames in tick {k}: the target's acknowledgement announces "
                                        f"{tally.announced}, {tally.received} arrived within "
                                        f"{self.tick_timeout_s:g} s")
                    msg = bus.recv(timeout=min(remaining, 0.5))
                    if msg is None or tally.take(msg):
                        continue
                    with self._lock:
                        self._on_frame(b, msg, float(k))
            self._k = k + 1

    # -- observation ------------------------------------------------------------------------------
    def sleep(self, ms: float) -> None:
        """Let ``ms`` of tester time pass."""
        if self.mode == "lockstep":
            self.tick(max(0, round(ms)))
        else:
            end = self.now_ms() + ms
            with self._cond:
                while self.now_ms() < end:
                    self._cond.wait(timeout=max(0.0005, (end - self.now_ms()) / 1000.0))
                    self._raise_loop_error()

    def latest(self, name: str) -> Obs | None:
        h = self.history[name]
        return h[-1] if h else None

    def frames(self, name: str, start_ms: float, end_ms: float = float("inf")) -> list[Obs]:
        times = self._times[name]
        i = bisect.bisect_left(times, start_ms)
        j = bisect.bisect_right(times, end_ms)
        return self.history[name][i:j]

    def _first(self, name: str, pred: Callable[[Obs], bool], start_ms: float, end_ms: float) -> Obs | None:
        for o in self.frames(name, start_ms, end_ms):
            if pred(o):
                return o
        return None

    def wait(self, name: str, pred: Callable[[Obs], bool], *, after: float, within_ms: float) -> Obs | None:
        """The first frame of ``name`` at or after ``after`` (tester ms) satisfying ``pred``,
        waiting until ``after + within_ms``; ``None`` when none came."""
        end = after + within_ms
        if self.mode == "lockstep":
            while True:
                found = self._first(name, pred, after, end)
                if found is not None or self._k > end:
                    return found
                self.tick()
        grace_ms = 3.0  # frames stamped before the deadline may still be in the receive queue
        with self._cond:
            while True:
                found = self._first(name, pred, after, end)
                if found is not None or self.now_ms() > end + grace_ms:
                    return found
                self._cond.wait(timeout=0.002)
                self._raise_loop_error()

    def hold(self, name: str, pred: Callable[[Obs], bool], *, start: float, for_ms: float
             ) -> tuple[Obs | None, int]:
        """Watch ``name`` from ``start`` for ``for_ms``: (first frame violating ``pred`` or None,
        number of frames seen)."""
        end = start + for_ms
        self.sleep(max(0.0, end - self.now_ms()))
        if self.mode == "realtime":
            self.sleep(3.0)
        seen = self.frames(name, start, end)
        bad = next((o for o in seen if not pred(o)), None)
        return bad, len(seen)
