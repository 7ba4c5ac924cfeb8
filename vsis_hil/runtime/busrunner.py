"""A node's logic on python-can buses: the bus runner, and the tick interface its schedulers drive.

A :class:`BusRunner` owns one node's buses, inbox and send side; a scheduler of its time mode drives
it tick by tick: lock-step (:mod:`vsis_hil.runtime.lockstep`: ``read_clock`` / ``read_clocks``,
``lockstep_reset``, ``lockstep_step``) or real time (:mod:`vsis_hil.runtime.realtime`:
``wait_for_peers``, ``realtime_tick``). :meth:`BusRunner.run` runs the node under its mode's
scheduler.
"""

from __future__ import annotations

import threading
import time
from typing import Callable, Mapping

from vsis_hil.errors import NodeError
from vsis_hil.nodes.base import Inbox, NodeContext, NodeLogic, TICK_S, TxBank, auth_fault_logger, fault_logger
from vsis_hil.nodes.bridge import ECHO, catch_up_split, raw_link
from vsis_hil.nodes.offline import heartbeat_outputs
from vsis_hil.protocol.buses import decode_error_frame, note_error_frame, send_frame, set_receive_filters
from vsis_hil.protocol.dbc import Protocol
from vsis_hil.runtime import lockstep, realtime
from vsis_hil.runtime.lockstep import STOP_TICK
from vsis_hil.runtime.realtime import RealtimeSettings, TimingStats

__all__ = ["BusRunner"]

#: rejected frames of one reason reported as events, per node (the counts go on)
_FORMAT_EVENTS = 20

LogFn = Callable[[str, dict, int], None]  # (topic, data, log_time_ns)

#: time mode -> the scheduler that runs a bus runner in it
_SCHEDULERS = {"lockstep": lockstep.run_node, "realtime": realtime.run_node}


def _as_message(frame_id: int, data: bytes, kind: int):
    """A link's frame that is not a classic 11-bit data frame, as the can.Message
    :meth:`BusRunner._handle` reports it from."""
    import can

    from vsis_hil.mcaplog.recorder import FLAG_BRS, FLAG_ERROR, FLAG_EXTENDED, FLAG_FD, FLAG_REMOTE

    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=bool(kind & FLAG_EXTENDED),
                       is_fd=bool(kind & FLAG_FD), bitrate_switch=bool(kind & FLAG_BRS),
                       is_error_frame=bool(kind & FLAG_ERROR), is_remote_frame=bool(kind & FLAG_REMOTE),
                       check=False)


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
        logic.init(NodeContext(protocol=protocol, dt_s=dt_s, mode=mode, log=self.diag, event=self._event))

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

    def diag(self, topic: str, data: dict) -> None:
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

    def heartbeat(self, state: str) -> None:
        for hb in self.logic.heartbeat_messages():
            if self.protocol.message(hb).bus in self.buses:
                self._send(hb, {"node_state": int(self._node_state[state])})

    # -- lock-step -------------------------------------------------------------------------------------
    def read_clock(self, bus_name: str, deadline: float) -> int | None:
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
            t = self.read_clock(b, deadline)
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
                self.heartbeat("WAITING")
                next_hb = now + 0.05
            for bus in self.buses.values():
                msg = bus.recv(timeout=0.01)
                while msg is not None:
                    if msg.arbitration_id in hb_ids:
                        seen.add(hb_ids[msg.arbitration_id])
                    msg = bus.recv(timeout=0.0)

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
        """Run this node under its time mode's scheduler (:func:`vsis_hil.runtime.lockstep.run_node`:
        until the clock's stop frame; :func:`vsis_hil.runtime.realtime.run_node`: until the duration
        or ``stop``); returns its summary."""
        try:
            _SCHEDULERS[self.mode](self)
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
