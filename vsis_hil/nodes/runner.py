"""Running node logic over python-can buses: lock-step on the clock frame, or in real time.

Lock-step: the clock node sends ``Clock(k)`` on every bus once every node has acknowledged tick
``k-1`` (``ClockAck`` on every bus it is attached to) and the clock has received every frame the
acknowledgements announce (``ClockAck.Frames``: what the node sent on that bus in the tick). A node
processes tick ``k`` after it has read ``Clock(k)`` on each of its buses, consuming only the frames
that came before it on that bus; frames after it belong to tick ``k``'s senders and wait for the
next tick. Every receiver on a host gets a frame in the same delivery pass, so once the clock holds
all of tick ``k-1``'s frames, every node holds them before ``Clock(k)``: every node sees exactly what
it would see offline, the run is deterministic whatever the scheduling. The count is what makes this
hold on loopback multicast and vcan, where the kernel may deliver a frame after a later frame of
another sender (or of the same sender after it moved to another CPU); on the in-process buses
(``virtual``, ``vsis_local``) a send delivers to every receiver before it returns, and the clock
skips the count. A frame lost on the way stops the run with an error naming the bus and the tick.

Real time: each node runs its own 1 ms loop on the monotonic clock, drains whatever arrived, steps
and sends; lateness of each loop start (jitter), compute time and deadline misses are measured.
Stale data is the watchdogs' business (E2E timeouts, the servo interlock), as on the aircraft.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np

from vsis_hil.errors import NodeError
from vsis_hil.nodes.bridge import ECHO, catch_up_split, raw_link
from vsis_hil.nodes.base import (Inbox, NodeContext, NodeLogic, TICK_S, TxBank, auth_fault_logger, fault_logger,
                                 send_schedule)
from vsis_hil.nodes.offline import heartbeat_outputs
from vsis_hil.protocol.buses import decode_error_frame, note_error_frame, send_frame
from vsis_hil.protocol.codec import TxChannel
from vsis_hil.protocol.dbc import Protocol

STOP_TICK = 0xFFFFFFFF
#: rejected frames of one reason reported as events, per node (the counts go on)
_FORMAT_EVENTS = 20

LogFn = Callable[[str, dict, int], None]  # (topic, data, log_time_ns)


def delivers_in_send(bus) -> bool:
    """Whether a send on ``bus`` has reached every receiver when it returns (python-can's
    ``virtual`` bus and ``vsis_local``, in one process): there the lock-step clock need not count
    the frames its acknowledgements announce."""
    import can
    from can.interfaces.virtual import VirtualBus

    from vsis_hil.protocol.localbus import LocalBus

    return isinstance(bus, (VirtualBus, LocalBus)) if isinstance(bus, can.BusABC) else False


def start_up_heartbeat(protocol: Protocol, bus: str, frame_id: int, data) -> bool:
    """A ``WAITING`` heartbeat: a node announcing itself before its first clock frame, which may
    cross ``Clock(0)`` on the bus; no acknowledgement announces it."""
    contract = protocol.contract
    codec = protocol.bus(bus).by_id.get(frame_id)
    return codec is not None and frame_id in contract.heartbeat_nodes and len(data) == codec.dlc \
        and codec.decode(data).get("node_state") == contract.NodeState.WAITING


def _as_message(frame_id: int, data: bytes, kind: int):
    """A link's frame that is not a classic 11-bit data frame, as the can.Message
    :meth:`BusRunner._handle` reports it from."""
    import can

    from vsis_hil.mcaplog.recorder import FLAG_BRS, FLAG_ERROR, FLAG_EXTENDED, FLAG_FD, FLAG_REMOTE

    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=bool(kind & FLAG_EXTENDED),
                       is_fd=bool(kind & FLAG_FD), bitrate_switch=bool(kind & FLAG_BRS),
                       is_error_frame=bool(kind & FLAG_ERROR), is_remote_frame=bool(kind & FLAG_REMOTE),
                       check=False)


class TickTally:
    """One lock-step tick on one bus, as its clock sees it: the nodes that still owe their
    ``ClockAck``, and (when ``count``) the frames their acknowledgements announce against the
    frames that arrived. :attr:`done` once every node acknowledged and every announced frame came."""

    __slots__ = ("protocol", "bus", "tick", "pending", "count", "announced", "received", "rejected", "_ack",
                 "_ack_id", "_clock_ids")

    def __init__(self, protocol: Protocol, bus: str, tick: int, expected, count: bool) -> None:
        self.protocol = protocol
        self.bus = bus
        self.tick = tick
        self.pending = set(expected)
        self.count = count
        self.announced = 0
        self.received = 0
        self.rejected = 0
        self._ack = protocol.message("ClockAck", bus)
        contract = protocol.contract
        self._ack_id = contract.clock_ack_id
        # the clock's own frames (Clock, Heartbeat_CLOCK): never one of a tick's counted frames
        hb = contract.heartbeat_ids.get("CLOCK")
        self._clock_ids = (contract.clock_id,) if hb is None else (contract.clock_id, hb)
        if self._ack.fields != ("node_id", "tick", "frames"):
            raise ValueError(f"ClockAck: expected the signals NodeId, Tick, Frames, got {self._ack.fields}")

    @property
    def done(self) -> bool:
        return not self.pending and self.received >= self.announced

    def take(self, msg) -> bool:
        """Account for a received frame; True when it was an acknowledgement. A frame in a format
        no DBC message has (29-bit id, CAN FD, remote request) counts in :attr:`rejected`."""
        if msg.is_error_frame:
            return False
        if msg.is_extended_id or msg.is_fd or msg.is_remote_frame:
            self.rejected += 1
            return False
        return self.take_data(msg.arbitration_id, msg.data)

    def take_data(self, frame_id: int, data) -> bool:
        """:meth:`take` for a classic data frame given by its id and bytes. An acknowledgement of
        the wrong length counts in :attr:`rejected` (and is one, so True)."""
        if frame_id == self._ack_id:
            if len(data) != self._ack.dlc:
                self.rejected += 1
                return True
            node_id, tick, frames = self._ack.decode_record(data)
            if tick == self.tick and node_id in self.pending:
                self.pending.discard(node_id)
                if self.count:
                    self.announced += frames
            return True
        if (self.count and frame_id not in self._clock_ids
                and not start_up_heartbeat(self.protocol, self.bus, frame_id, data)):
            self.received += 1
        return False


def set_receive_filters(bus, ids) -> bool:
    """Receive only ``ids`` where the interface filters before the reader (SocketCAN's kernel
    filters, vsis_local's send-side filters). Where python-can would filter in ``recv`` itself the
    filters are left off: ``recv(timeout=0)`` returns None at the first rejected frame even with
    accepted frames queued behind it, which would leave frames waiting a tick; the node's own
    dispatch ignores what it does not consume anyway. Returns whether filters were set."""
    import can

    if isinstance(bus, can.BusABC) and type(bus)._apply_filters is can.BusABC._apply_filters:
        return False
    set_filters = getattr(bus, "set_filters", None)  # wrappers around a bus filter as they see fit
    if set_filters is None:
        return False
    set_filters([{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in sorted(ids)])
    return True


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


def _message_key(entry: tuple):
    """An arrival's message for :func:`catch_up_split` (bus, id), None for one never held back:
    error frames and frames in a format no DBC message has."""
    if len(entry) == 4:
        return None if entry[3] else (entry[0], entry[1])
    msg = entry[1]
    if msg.is_error_frame or msg.is_extended_id or msg.is_fd or msg.is_remote_frame:
        return None
    return entry[0], msg.arbitration_id


class BusRunner:
    """Drive one node's logic on python-can buses.

    Parameters
    ----------
    logic : the node's logic.
    protocol : the compiled DBC.
    buses : open python-can buses by bus name (only those the node is attached to).
    mode : "lockstep" or "realtime".
    log : diagnostics sink ``(topic, data, log_time_ns)``; the node's logic logs through it.
    t0_ns : log time of tick 0 (lock-step) on the Unix epoch.
    stop : set it to end a real-time run (lock-step runs end on the clock's stop frame).
    recorder : a :class:`~vsis_hil.mcaplog.recorder.FrameRecorder`: every frame this node sends
        is recorded with the tick it is sent in and that tick's log time.
    poll : called once per tick after the sends (a recorder's hand-off; by default the
        ``recorder``'s own).
    realtime : real time: the loop under :class:`RealtimeThread` with these settings (SCHED_FIFO,
        CPU affinity, spin, the garbage collector frozen and off) and its figures on
        ``/diag/<node>/loop``, as the executives' loop; for a node in a process of its own
        (``vsis-hil node``). None: the normal scheduler and ``spin_s``.
    realtime_process_wide : False when the node's loop shares its process with other loops (a
        thread beside a tester): the loop thread alone gets the settings (see
        :class:`RealtimeThread`).
    secoc : a :class:`~vsis_hil.protocol.secoc.SecOC`: every frame of its messages this node sends
        is followed by its authenticator, and the frames of its messages this node consumes are
        delivered only with a valid one (:class:`~vsis_hil.nodes.base.Inbox`).
    """

    def __init__(self, logic: NodeLogic, protocol: Protocol, buses: Mapping[str, object], *,
                 mode: str = "lockstep", log: LogFn | None = None, t0_ns: int | None = None,
                 stop: threading.Event | None = None, startup_timeout_s: float = 20.0,
                 tick_timeout_s: float = 10.0, duration_s: float | None = None, spin_s: float = 0.0,
                 dt_s: float = TICK_S, recorder=None, realtime: RealtimeSettings | None = None,
                 realtime_process_wide: bool = True, poll: Callable[[], None] | None = None,
                 secoc=None) -> None:
        if mode not in ("lockstep", "realtime"):
            raise ValueError(f"mode: expected 'lockstep' or 'realtime', got {mode!r}")
        self.logic = logic
        self.protocol = protocol
        self.buses = dict(buses)
        self.mode = mode
        self.dt_s = dt_s
        self.stop = stop or threading.Event()
        self.startup_timeout_s = startup_timeout_s
        self.tick_timeout_s = tick_timeout_s
        self.duration_s = duration_s
        self.spin_s = spin_s
        #: the real-time loop's settings (:class:`RealtimeSettings`, for a node that has its process
        #: to itself); None: the normal scheduler, ``spin_s``, and the process's collector untouched
        self.realtime = realtime
        self.realtime_process_wide = realtime_process_wide
        self.scheduler = ""
        self.t0_ns = time.time_ns() if t0_ns is None else t0_ns
        self.loop_t0_ns = self.t0_ns
        self._log = log
        self._rec = recorder
        self._rec_bus = {b: recorder.bus_index[b] for b in self.buses} if recorder is not None else {}
        self._poll = poll if poll is not None else (recorder.poll if recorder is not None else None)
        #: frames a catch-up tick held over for the next (see :meth:`_drain_catching_up`)
        self._held: list[tuple] = []
        #: frames sent, per bus and message name (the log is checked against these)
        self.tx_frames: dict[str, dict[str, int]] = {b: {} for b in self.buses}
        #: frames sent per bus, all messages (a lock-step acknowledgement announces a tick's share)
        self._bus_sent: dict[str, int] = {b: 0 for b in self.buses}
        from vsis_hil.protocol.localbus import LocalBus

        #: per bus: vsis_local's send without a sender-side can.Message, else None
        self._send_data = {b: bus.send_data if isinstance(bus, LocalBus) else None for b, bus in self.buses.items()}
        self._clock_codecs = {b: protocol.message("Clock", b) for b in self.buses}
        self._ack_codec = protocol.message("ClockAck", next(iter(self.buses))) if self.buses else None
        if self._ack_codec is not None and self._ack_codec.fields != ("node_id", "tick", "frames"):
            raise ValueError(f"ClockAck: expected the signals NodeId, Tick, Frames, got {self._ack_codec.fields}")
        #: per bus: vsis_local's receive of (timestamp, id, data) entries without a can.Message, else None
        self._recv_raw = {b: bus.recv_raw if isinstance(bus, LocalBus) else None for b, bus in self.buses.items()}
        #: per bus: its frames as (id, data, format) without a can.Message per frame, where the
        #: interface allows (SocketCAN, udp_multicast; :mod:`vsis_hil.nodes.bridge`), else None:
        #: the real-time loop's receive and every send
        self._links = {b: None if isinstance(bus, LocalBus) else raw_link(bus) for b, bus in self.buses.items()}
        self.dt_ns = round(dt_s * 1e9)
        self._on_my_buses: dict[str, bool] = {}
        self.tick = 0
        self._tx = TxBank(protocol)
        #: message -> (its channel's encode_frame, bus, frame id, vsis_local send_data or None)
        self._tx_of: dict[str, tuple] = {}
        clock = self._sim_time if mode == "lockstep" else time.monotonic
        self._secoc = secoc
        #: real time: the freshness window of the authenticated frames around the wall clock
        self._auth_window = secoc.window_ms if secoc is not None and mode == "realtime" else None
        self.inbox = Inbox(protocol, logic.consumes, clock=clock, secoc=secoc, auth_window_ms=self._auth_window)
        self.inbox.on_fault = fault_logger(self._event)
        self.inbox.on_auth_fault = auth_fault_logger(self._event)
        #: the sender's side of authentication (None: this node authenticates nothing it sends)
        self._auth = secoc.authenticator() if secoc is not None else None
        self.timing = TimingStats(period_s=dt_s, expected_loops=round((duration_s or 0) / dt_s) + 1)
        self.error_frames = 0
        self.send_errors = 0
        self.send_retries = 0
        #: per bus: error frames, their classes, the last and the worst fault confinement state
        self.bus_errors: dict[str, dict] = {}
        self.summary: dict = {}
        # frame id -> message name, per bus, for the messages this node consumes
        self._dispatch: dict[str, dict[int, str]] = {b: {} for b in self.buses}
        for name, bus in logic.consumes.items():
            if bus in self._dispatch:
                self._dispatch[bus][protocol.message(name, bus).frame_id] = name
        for auth, name in self.inbox.auth_names().items():
            bus = logic.consumes[name]
            if bus in self._dispatch:
                self._dispatch[bus][protocol.message(auth, bus).frame_id] = auth
        contract = protocol.contract
        self._node_id = contract.node_id(logic.dbc_nodes[0]) if logic.dbc_nodes else 0
        self._clock_id, self._ack_id = contract.clock_id, contract.clock_ack_id
        self._node_state = contract.NodeState
        # receive only what this node consumes, the clock, and its peers' heartbeats (kernel filters
        # on SocketCAN; send-side on vsis_local; read-side elsewhere)
        peer_hb = list(contract.heartbeats(logic.peers))
        for b, bus in self.buses.items():
            ids = sorted({*self._dispatch[b], self._clock_id, *peer_hb})
            set_receive_filters(bus, ids)
        logic.init(NodeContext(protocol=protocol, dt_s=dt_s, mode=mode, log=self._diag, event=self._event))

    # -- time and logging --------------------------------------------------------------------------------
    def _sim_time(self) -> float:
        return self.tick * self.dt_s

    def log_time_ns(self) -> int:
        """Lock-step: tick 0 at ``t0_ns``. Real time: the tick's scheduled time on the wall clock,
        from the loop's start, so records line up with the tick-based timeline every node runs
        (the scenario, the task) rather than with when the record happened to be written."""
        if self.mode == "lockstep":
            return self.t0_ns + self.tick * self.dt_ns
        return self.loop_t0_ns + self.tick * self.dt_ns

    def _diag(self, topic: str, data: dict) -> None:
        if self._log is not None:
            self._log(topic, data, self.log_time_ns())


    def _event(self, name: str, data: dict) -> None:
        if self._log is not None:
            self._log(f"/events/{self.logic.name}", {"event": name, **data}, self.log_time_ns())

    # -- frames ----------------------------------------------------------------------------------------
    def _send(self, name: str, values: Mapping[str, float] | tuple) -> None:
        import can

        tx = self._tx_of.get(name)
        if tx is None:
            ch = self._tx.channel(name)
            tx = self._tx_of[name] = (ch.encode_frame, ch.codec.bus, ch.codec.frame_id, self._send_data[ch.codec.bus])
        encode, bus, frame_id, fast = tx
        data = encode(values)  # encoded once: these bytes go on the bus and into the log
        try:
            if fast is not None:
                fast(frame_id, data)
            elif self._links[bus] is not None:
                self.send_retries += self._links[bus].send(frame_id, data)
            else:
                msg = can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)
                self.send_retries += send_frame(self.buses[bus], msg)
        except can.CanError as err:
            self.send_retries += getattr(err, "retries", 0)
            self.send_errors += 1
            self._event("send_error", {"message": name, "error": str(err)})
            return
        self._sent(bus, name, frame_id, data)
        auth = self._auth
        if auth is not None and auth.covers(name):
            auth_name, auth_id, auth_data = auth.auth_frame(name, data)
            try:
                self._send_raw(bus, auth_id, auth_data, auth_name)
            except can.CanError as err:
                self.send_retries += getattr(err, "retries", 0)
                self.send_errors += 1
                self._event("send_error", {"message": auth_name, "error": str(err)})

    def _sent(self, bus: str, name: str, frame_id: int, data: bytes) -> None:
        counts = self.tx_frames[bus]
        counts[name] = counts.get(name, 0) + 1
        self._bus_sent[bus] += 1
        if self._rec is not None:
            self._rec.frame(self._rec_bus[bus], frame_id, data, self.tick, self.log_time_ns())

    def _send_outputs(self, outputs: Mapping[str, Mapping[str, float]]) -> None:
        mine = self._on_my_buses
        for name, values in outputs.items():
            on = mine.get(name)
            if on is None:
                on = mine[name] = self.protocol.message(name).bus in self.buses
            if on:
                self._send(name, values)

    def _send_raw(self, bus: str, frame_id: int, data: bytes, name: str) -> None:
        fast = self._send_data[bus]
        if fast is not None:
            fast(frame_id, data)
        elif self._links[bus] is not None:
            self.send_retries += self._links[bus].send(frame_id, data)
        else:
            import can

            self.send_retries += send_frame(self.buses[bus], can.Message(arbitration_id=frame_id, data=data,
                                                                          is_extended_id=False))
        self._sent(bus, name, frame_id, data)

    def _bus_error(self, bus: str, msg) -> None:
        """Count an error frame; an event when the bus's state or its error classes change."""
        self.error_frames += 1
        info = decode_error_frame(msg.arbitration_id, msg.data)
        if note_error_frame(self.bus_errors, bus, info):
            self._event("bus_error", {"bus": bus, **info.as_dict()})

    def _wrong_format(self, bus: str, msg) -> bool:
        """Count and report a frame in a format the DBC has no message in (every message is a
        classic data frame with an 11-bit id); True when ``msg`` is one. Interfaces that do not
        filter by format (``virtual``, ``udp_multicast``) would otherwise hand a 29-bit 0x40 or an
        FD frame on as the message with that id."""
        if msg.is_extended_id:
            reason = "extended_id"
        elif msg.is_fd:
            reason = "fd_frame"
        elif msg.is_remote_frame:
            reason = "remote_frame"
        else:
            return False
        stats = self.inbox.stats
        n = getattr(stats, reason) + 1
        setattr(stats, reason, n)
        if n <= _FORMAT_EVENTS:
            self._event("frame_rejected", {"bus": bus, "reason": reason, "id": msg.arbitration_id,
                                           "dlc": msg.dlc, "capped": n == _FORMAT_EVENTS})
        return True

    def _handle(self, bus: str, msg) -> None:
        if msg.is_error_frame:
            self._bus_error(bus, msg)
            return
        if self._wrong_format(bus, msg):
            return
        name = self._dispatch[bus].get(msg.arbitration_id)
        if name is None:
            if msg.arbitration_id not in self.protocol.bus(bus).by_id:
                self.inbox.stats.unknown_id += 1
            else:
                self.inbox.stats.ignored += 1
            return
        self.inbox.deliver_frame(name, msg.data, self.tick)

    def _handle_data(self, bus: str, frame_id: int, data: bytes) -> None:
        """:meth:`_handle` for a classic standard-id data frame taken raw from ``vsis_local``."""
        name = self._dispatch[bus].get(frame_id)
        if name is None:
            if frame_id not in self.protocol.bus(bus).by_id:
                self.inbox.stats.unknown_id += 1
            else:
                self.inbox.stats.ignored += 1
            return
        self.inbox.deliver_frame(name, data, self.tick)

    def _heartbeat(self, state: str) -> None:
        for hb in self.logic.heartbeat_messages():
            if self.protocol.message(hb).bus in self.buses:
                self._send(hb, {"node_state": int(self._node_state[state])})

    # -- lock-step -------------------------------------------------------------------------------------
    def _read_until_clock(self, bus_name: str, deadline: float) -> int | None:
        """Consume frames of ``bus_name`` up to the next clock frame; return its tick."""
        bus = self.buses[bus_name]
        clock_codec = self._clock_codecs[bus_name]
        raw = self._recv_raw[bus_name]
        if raw is not None:
            # what is queued already, without message objects; then wait as below
            handle = self._handle_data
            while True:
                entry = raw()
                if entry is None:
                    break
                if type(entry) is not tuple:
                    tick = self._clock_tick(bus_name, entry)
                    if tick is not None:
                        return tick
                elif entry[1] == self._clock_id:
                    if len(entry[2]) == clock_codec.dlc:
                        return int(clock_codec.decode_record(entry[2])[0])
                    self._malformed_clock(bus_name, entry[2])
                else:
                    handle(bus_name, entry[1], entry[2])
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            msg = bus.recv(timeout=min(remaining, 0.5))
            if msg is None:
                if self.stop.is_set():
                    return STOP_TICK
                continue
            tick = self._clock_tick(bus_name, msg)
            if tick is not None:
                return tick

    def _clock_tick(self, bus_name: str, msg) -> int | None:
        """The tick of a clock frame; any other frame (and a malformed clock frame, which is
        counted and reported) is handled as received, and gives None."""
        if msg.arbitration_id != self._clock_id or msg.is_error_frame:
            self._handle(bus_name, msg)
            return None
        if self._wrong_format(bus_name, msg):
            return None
        codec = self._clock_codecs[bus_name]
        if len(msg.data) != codec.dlc:
            self._malformed_clock(bus_name, msg.data)
            return None
        return int(codec.decode_record(msg.data)[0])

    def _malformed_clock(self, bus_name: str, data) -> None:
        stats = self.inbox.stats
        stats.malformed_clock += 1
        if stats.malformed_clock <= _FORMAT_EVENTS:
            self._event("frame_rejected", {"bus": bus_name, "reason": "malformed_clock", "id": self._clock_id,
                                           "dlc": len(data), "capped": stats.malformed_clock == _FORMAT_EVENTS})

    def _run_lockstep(self) -> None:
        # announce readiness until the first clock frame arrives on every bus
        start_deadline = time.monotonic() + self.startup_timeout_s
        ticks: dict[str, int] = {}
        next_hb = 0.0
        while len(ticks) < len(self.buses):
            now = time.monotonic()
            if now > start_deadline:
                raise NodeError(f"node {self.logic.name}: no clock frame within {self.startup_timeout_s:g} s "
                                f"on bus(es) {', '.join(b for b in self.buses if b not in ticks)}")
            # once a clock frame is in, the clock has heard us: a heartbeat now would land after it
            if now >= next_hb and not ticks:
                self._heartbeat("WAITING")
                next_hb = now + 0.05
            for b in self.buses:
                if b in ticks:
                    continue
                t = self._read_until_clock(b, time.monotonic() + 0.05)
                if t is not None:
                    ticks[b] = t
        self.lockstep_reset()
        while self.lockstep_step(ticks):
            ticks = self.read_clocks(time.monotonic() + self.tick_timeout_s)

    def discard_pending(self) -> int:
        """Drop every frame queued on this node's buses; returns how many."""
        n = 0
        for bus in self.buses.values():
            while bus.recv(timeout=0.0) is not None:
                n += 1
        return n

    def lockstep_reset(self) -> None:
        """What came before tick 0 was start-up traffic: start from a clean slate, as offline does,
        except for the heartbeats' alive counters, which run on from the start-up heartbeats (a
        receiver that saw those would count the restarted counter as REPEATED)."""
        # the senders' freshness runs on: a receiver's last accepted value starts again from 0
        self.inbox = Inbox(self.protocol, self.logic.consumes, clock=self._sim_time, secoc=self._secoc,
                           auth_window_ms=self._auth_window)
        self.inbox.on_fault = fault_logger(self._event)
        self.inbox.on_auth_fault = auth_fault_logger(self._event)
        old = self._tx
        self._tx = TxBank(self.protocol)
        for hb in self.logic.heartbeat_messages():
            self._tx.channel(hb).counter = old.channel(hb).counter
        self._tx_of = {}

    def read_clocks(self, deadline: float) -> dict[str, int]:
        """The next clock frame of each bus, consuming the frames before it."""
        ticks = {}
        for b in self.buses:
            t = self._read_until_clock(b, deadline)
            if t is None:
                raise NodeError(f"node {self.logic.name}: clock stopped after tick {self.tick} "
                                f"(no clock frame on bus {b} for {self.tick_timeout_s:g} s)")
            ticks[b] = t
        return ticks

    def lockstep_step(self, ticks: dict[str, int]) -> bool:
        """Step the tick the clock frames name, send, acknowledge; False on the stop frame."""
        ks = set(ticks.values())
        if len(ks) != 1:
            raise NodeError(f"node {self.logic.name}: clock frames disagree across buses: {ticks}")
        k = ks.pop()
        if k == STOP_TICK:
            return False
        self.tick = k
        sent0 = dict(self._bus_sent)
        self.inbox.poll_timeouts()
        outputs = self._step_logic(k)
        self._send_outputs(outputs)
        self.inbox.begin_tick()
        encode = self._ack_codec.encode_record  # a record (node_id, tick, frames), checked at init
        payloads: dict[int, bytes] = {}
        for b in self.buses:
            n = self._bus_sent[b] - sent0[b]
            payload = payloads.get(n)
            if payload is None:
                if n > 255:  # a 1 Mbit/s bus carries about eight frames a millisecond
                    raise NodeError(f"node {self.logic.name}: {n} frames on bus {b} in tick {k}; "
                                    f"an acknowledgement announces at most 255")
                payload = payloads[n] = encode((self._node_id, k, n))
            self._send_raw(b, self._ack_id, payload, "ClockAck")
        if self._poll is not None:
            self._poll()
        return True

    # -- real time -------------------------------------------------------------------------------------
    def _arrivals(self):
        """Every frame that arrived since the last call, bus by bus in arrival order: ``(bus, id,
        data, kind)`` (``kind``: the recorder's format flags, 0 for a classic data frame), or
        ``(bus, can.Message)`` where only python-can's message says what it is."""
        for b, bus in self.buses.items():
            link = self._links[b]
            if link is not None:
                recv = link.recv
                while (frame := recv()) is not None:
                    if frame is not ECHO:
                        yield (b, *frame)
                continue
            raw = self._recv_raw[b]
            while True:
                if raw is not None:
                    entry = raw()
                    if entry is None:
                        break
                    if type(entry) is tuple:
                        yield b, entry[1], entry[2], 0
                        continue
                    yield b, entry
                    continue
                msg = bus.recv(timeout=0.0)
                if msg is None:
                    break
                yield b, msg

    def _drain(self) -> None:
        take = self._take_entry
        for entry in self._arrivals():
            take(entry)

    def _drain_catching_up(self, behind: int) -> None:
        """:meth:`_drain` for a tick that started ``behind`` periods late, after a stall of this
        loop: the frames that queued up meanwhile are spread over the ticks that catch up (see
        :func:`catch_up_split`), the rest held for the next tick.

        The senders kept time while this loop did not; taken all in the first late tick, the
        catch-up ticks that follow it back to back would see no frame at all, and the servo
        interlock's command watchdog (counting ticks) would report the controller's commands
        stale although none was missing."""
        entries = self._held + list(self._arrivals())
        self._held = []
        keys = [_message_key(e) for e in entries]
        for entry, take in zip(entries, catch_up_split(keys, behind)):
            if take:
                self._take_entry(entry)
            else:
                self._held.append(entry)

    def _take_entry(self, entry: tuple) -> None:
        if len(entry) == 2:  # (bus, can.Message)
            self._handle(*entry)
            return
        b, fid, data, kind = entry
        if kind:
            self._handle(b, _as_message(fid, data, kind))
        else:
            self._handle_data(b, fid, data)

    def _release_held(self) -> None:
        """Frames held over by catch-up ticks, all at once (the loop is on time again)."""
        held, self._held = self._held, []
        for entry in held:
            self._take_entry(entry)

    def wait_for_peers(self) -> None:
        peers = set(self.logic.peers)
        seen: set[str] = set()
        hb_ids = self.protocol.contract.heartbeats(peers)
        deadline = time.monotonic() + self.startup_timeout_s
        next_hb = 0.0
        while not peers <= seen:
            now = time.monotonic()
            if now > deadline:
                raise NodeError(f"node {self.logic.name}: peers {', '.join(sorted(peers - seen))} "
                                f"sent no heartbeat within {self.startup_timeout_s:g} s")
            if self.stop.is_set():
                return
            if now >= next_hb:
                self._heartbeat("WAITING")
                next_hb = now + 0.05
            for bus in self.buses.values():
                msg = bus.recv(timeout=0.01)
                while msg is not None:
                    if msg.arbitration_id in hb_ids:
                        seen.add(hb_ids[msg.arbitration_id])
                    msg = bus.recv(timeout=0.0)

    def _run_realtime(self) -> None:
        self.wait_for_peers()
        loop = _RunnerLoop(self)
        try:
            loop._loop()
        finally:
            self.scheduler = loop.scheduler

    def realtime_tick(self, k: int, behind: int = 0) -> None:
        """One real-time tick: take what arrived, step the logic, send. ``behind``: whole periods
        the tick started after its scheduled time (see :meth:`_drain_catching_up`)."""
        self.tick = k
        self.inbox.begin_tick()
        if behind > 0:
            self._drain_catching_up(behind)
        else:
            if self._held:
                self._release_held()
            self._drain()
        self.inbox.poll_timeouts()
        self._send_outputs(self._step_logic(k))
        if self._poll is not None:
            self._poll()

    def _step_logic(self, k: int) -> dict:
        try:
            outputs = dict(self.logic.step(k, self.inbox))
        except NodeError:
            raise
        except Exception as err:
            raise NodeError(f"node {self.logic.name} failed at tick {k}: {type(err).__name__}: {err}") from err
        outputs.update(heartbeat_outputs(self.logic, k))
        return outputs

    def finish_summary(self) -> dict:
        self.summary = dict(self.logic.finish() or {})
        self.summary["rx"] = vars(self.inbox.stats).copy()
        self.summary["tx"] = {b: dict(c) for b, c in self.tx_frames.items() if c}
        verifier = self.inbox.verifier
        sent = self._auth.freshness if self._auth is not None else {}
        if (verifier is not None and verifier.messages) or sent:
            self.summary["secoc"] = {**(verifier.summary() if verifier is not None and verifier.messages else {}),
                                     **({"sent_freshness": sent} if sent else {})}
        for key in ("error_frames", "send_errors", "send_retries", "bus_errors"):
            if hasattr(self, key):
                self.summary[key] = getattr(self, key)
        if self.mode == "realtime":
            self.summary["timing"] = self.timing.summary()
            if self.scheduler:
                self.summary["scheduler"] = self.scheduler
        return self.summary

    def run(self) -> dict:
        """Run until the clock stops the run (lock-step) or the duration/stop event (real time)."""
        try:
            if self.mode == "lockstep":
                self._run_lockstep()
            else:
                self._run_realtime()
        finally:
            self.finish_summary()
            self.close_links()
        return self.summary

    def close_links(self) -> None:
        """Let go of the links' duplicate sockets (the buses themselves stay open)."""
        for b, link in self._links.items():
            if link is not None:
                link.close()
                self._links[b] = None


class LockstepExecutive:
    """Lock-step with every node on one thread: the clock and the nodes take turns each tick.

    The frames, the clock and the acknowledgements go over the buses exactly as with one thread per
    node (the result is the same frame for frame); only the thread switches are gone.
    """

    def __init__(self, clock: "ClockNode", runners: list[BusRunner]) -> None:
        self.clock = clock
        self.runners = list(runners)

    def run(self, n_ticks: int) -> dict[str, dict]:
        clock = self.clock
        try:
            for r in self.runners:
                r._heartbeat("WAITING")
            clock._wait_heartbeats()
            for r in self.runners:
                r.discard_pending()  # start-up traffic, as a threaded node reads it before Clock(0)
                r.lockstep_reset()
            for k in range(n_ticks):
                if clock.stop.is_set():
                    break
                clock._send_clock(k)
                deadline = time.monotonic() + clock.tick_timeout_s
                for r in self.runners:
                    r.lockstep_step(r.read_clocks(deadline))
                clock._wait_acks(k)
                clock.ticks_done = k + 1
                if clock.progress is not None:
                    clock.progress(k + 1)
        finally:
            clock._send_clock(STOP_TICK)
            out = {r.logic.name: r.finish_summary() for r in self.runners}
        return out


class _PacedLoop:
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


class _RunnerLoop(_PacedLoop):
    """A :class:`BusRunner`'s real-time loop: each tick is the runner's :meth:`BusRunner.realtime_tick`."""

    def __init__(self, runner: BusRunner) -> None:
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
        self.runner._diag(topic, data)


class RoutedExecutive(_PacedLoop):
    """The real-time executive of a bench whose every node is in this process on in-process buses.

    Nothing outside the process can see such a bus (``vsis_local`` and ``virtual`` channels are
    private to the run), so the loop hands the frames on itself: an
    :class:`~vsis_hil.nodes.offline.OfflineRouter` paced by :class:`_PacedLoop`. Every frame is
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


class ClockNode:
    """The lock-step clock: ticks every node through ``n_ticks`` steps, then stops them.

    It waits for the heartbeat of every expected DBC node, sends ``Clock(k)`` on every bus, and
    waits for a ``ClockAck`` of tick ``k`` from every expected node on every bus, and for every frame
    those acknowledgements announce, before the next (see the module's description). A node that
    does not acknowledge within ``tick_timeout_s``, or frames that do not arrive, stop the run with
    a :class:`NodeError` naming them.

    count_frames : count the announced frames on every bus (True), on none (False), or on the buses
        whose sends do not deliver before they return (None, the default: all but ``virtual`` and
        ``vsis_local``).
    """

    def __init__(self, protocol: Protocol, buses: Mapping[str, object], expected: Mapping[str, set[str]], *,
                 startup_timeout_s: float = 20.0, tick_timeout_s: float = 10.0,
                 stop: threading.Event | None = None, progress: Callable[[int], None] | None = None,
                 recorder=None, t0_ns: int = 0, dt_s: float = TICK_S,
                 count_frames: bool | None = None) -> None:
        self.protocol = protocol
        self._rec = recorder
        self.t0_ns = t0_ns
        self.dt_ns = round(dt_s * 1e9)
        #: frames sent, per bus and message name
        self.tx_frames: dict[str, dict[str, int]] = {b: {} for b in buses}
        self.buses = dict(buses)
        contract = protocol.contract
        self._clock_id, self._ack_id, self._node_state = contract.clock_id, contract.clock_ack_id, contract.NodeState
        self.expected = {b: {contract.node_id(n) for n in nodes} for b, nodes in expected.items()}
        self.startup_timeout_s = startup_timeout_s
        self.tick_timeout_s = tick_timeout_s
        self.stop = stop or threading.Event()
        self.progress = progress
        self.ticks_done = 0
        self._names = dict(contract.node_names)
        #: heartbeat frame id -> node id, of the nodes the clock waits for
        self._hb_node_ids = {contract.heartbeat_id(n): contract.node_id(n) for nodes in expected.values() for n in nodes}
        #: per bus: whether each tick waits for the frames the acknowledgements announce
        self.count_frames = {b: (not delivers_in_send(bus)) if count_frames is None else bool(count_frames)
                             for b, bus in self.buses.items()}
        #: per bus: frames received beyond what the acknowledgements announced (a sender the clock
        #: does not tick, or a node sending outside its ticks)
        self.unannounced_frames = {b: 0 for b in self.buses}
        #: per bus: frames the clock rejected (a malformed acknowledgement, a frame in a format no
        #: DBC message has)
        self.rejected_frames = {b: 0 for b in self.buses}
        wanted = sorted({self._ack_id, *self._hb_node_ids})
        for b, bus in self.buses.items():
            if not self.count_frames[b]:  # counting needs every frame
                set_receive_filters(bus, wanted)
        #: the clock's own heartbeat (bus, channel, cycle, phase), on its DBC cycle while it runs
        self._hb = None
        try:
            hb = protocol.message("Heartbeat_CLOCK")
        except Exception:  # a DBC without one
            hb = None
        if hb is not None and hb.bus in self.buses:
            self._hb = (hb.bus, TxChannel(hb), *send_schedule(protocol, hb.name, dt_s))

    def _send_clock(self, tick: int) -> None:
        import can

        from vsis_hil.protocol.localbus import LocalBus

        # the stop frame belongs to the tick after the last one run
        at = self.ticks_done if tick == STOP_TICK else tick
        for b, bus in self.buses.items():
            data = self.protocol.message("Clock", b).encode_record((tick,))
            if isinstance(bus, LocalBus):
                bus.send_data(self._clock_id, data)
            else:
                send_frame(bus, can.Message(arbitration_id=self._clock_id, data=data, is_extended_id=False))
            counts = self.tx_frames[b]
            counts["Clock"] = counts.get("Clock", 0) + 1
            if self._rec is not None:
                self._rec.frame(self._rec.bus_index[b], self._clock_id, data, at, self.t0_ns + at * self.dt_ns)
        if self._hb is not None and tick != STOP_TICK and tick % self._hb[2] == self._hb[3]:
            self._heartbeat("RUNNING", at)
        if self._rec is not None:
            self._rec.poll()

    def _heartbeat(self, state: str, tick: int) -> None:
        """``Heartbeat_CLOCK`` with ``state``, its alive counter running on from the last one."""
        import can

        from vsis_hil.protocol.localbus import LocalBus

        b, ch = self._hb[0], self._hb[1]
        data = ch.encode_record((int(self._node_state[state]),))
        bus = self.buses[b]
        if isinstance(bus, LocalBus):
            bus.send_data(ch.codec.frame_id, data)
        else:
            send_frame(bus, can.Message(arbitration_id=ch.codec.frame_id, data=data, is_extended_id=False))
        counts = self.tx_frames[b]
        counts[ch.codec.name] = counts.get(ch.codec.name, 0) + 1
        if self._rec is not None:
            self._rec.frame(self._rec.bus_index[b], ch.codec.frame_id, data, tick, self.t0_ns + tick * self.dt_ns)

    def _wait_heartbeats(self) -> None:
        # a node's heartbeat is on its home bus: wait for each node on any bus
        want = set().union(*self.expected.values())
        deadline = time.monotonic() + self.startup_timeout_s
        next_hb = 0.0
        while want:
            if self._hb is not None and time.monotonic() >= next_hb:
                self._heartbeat("WAITING", 0)
                next_hb = time.monotonic() + 0.05
            if time.monotonic() > deadline:
                missing = sorted(self._names[i] for i in want)
                raise NodeError(f"clock: no heartbeat from {', '.join(missing)} within {self.startup_timeout_s:g} s")
            if self.stop.is_set():
                raise NodeError("clock: stopped before start-up completed")
            for b, bus in self.buses.items():
                msg = bus.recv(timeout=0.01)
                while msg is not None:
                    want.discard(self._hb_node_ids.get(msg.arbitration_id))
                    msg = bus.recv(timeout=0.0)

    def _wait_acks(self, tick: int) -> None:
        from vsis_hil.protocol.localbus import LocalBus

        deadline = time.monotonic() + self.tick_timeout_s
        for b, bus in self.buses.items():
            tally = TickTally(self.protocol, b, tick, self.expected[b], self.count_frames[b])
            raw = bus.recv_raw if isinstance(bus, LocalBus) else None
            while not tally.done:
                if self.stop.is_set():
                    raise NodeError(f"clock: stopped at tick {tick}")
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    if tally.pending:
                        names = ", ".join(sorted(self._names[i] for i in tally.pending))
                        raise NodeError(f"clock: {names} did not finish tick {tick} within "
                                        f"{self.tick_timeout_s:g} s on bus {b} (node died or hung)")
                    raise NodeError(f"clock: bus {b} lost frames in tick {tick}: the nodes' acknowledgements "
                                    f"announce {tally.announced}, {tally.received} arrived within "
                                    f"{self.tick_timeout_s:g} s")
                entry = raw() if raw is not None else None
                if entry is not None:
                    if type(entry) is tuple:
                        tally.take_data(entry[1], entry[2])
                    else:
                        tally.take(entry)
                    continue
                msg = bus.recv(timeout=min(remaining, 0.1))
                if msg is not None:
                    tally.take(msg)
            if tally.received > tally.announced:
                self.unannounced_frames[b] += tally.received - tally.announced
            self.rejected_frames[b] += tally.rejected

    def run(self, n_ticks: int) -> int:
        try:
            self._wait_heartbeats()
            for k in range(n_ticks):
                if self.stop.is_set():
                    break
                self._send_clock(k)
                self._wait_acks(k)
                self.ticks_done = k + 1
                if self.progress is not None:
                    self.progress(self.ticks_done)
        finally:
            self._send_clock(STOP_TICK)
        return self.ticks_done
