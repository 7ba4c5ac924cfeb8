"""Offline mode: every node's logic in one process, messages routed directly, 1 ms fixed step.

With ``quantise=True`` (the default) each message is encoded to its frame bytes, protected, and
decoded by its receivers exactly as on a bus, so an offline run reproduces a lock-step run frame for
frame; the frames can be logged as if they had been on the bus. ``quantise=False`` passes the
values unquantised and skips encoding for speed (batch studies).
"""

from __future__ import annotations

import time
from typing import Callable, Mapping, Sequence

import numpy as np

from vsis_hil.errors import EncodeError, NodeError
from vsis_hil.nodes.base import (HEARTBEAT_TICKS, Inbox, NodeContext, NodeLogic, RxStats, TICK_S, TxBank,
                                  fault_logger, send_schedule)
from vsis_hil.protocol.plane import OUTCOMES as _OUTCOMES
from vsis_hil.protocol.dbc import Protocol
from vsis_hil.protocol.contract import NodeState

#: node state name -> its DBC number (Heartbeat_<node>.NodeState)
_NODE_STATES = {s.name: int(s) for s in NodeState}

FrameSink = Callable[[str, int, bytes, int], None]  # (bus, frame id, data, tick)


def heartbeat_schedule(logic: NodeLogic) -> tuple[tuple[str, int, int], ...]:
    """(heartbeat, cycle, phase) of each heartbeat ``logic`` sends, on its DBC cycle and phase (a
    logic not yet initialised: every ``HEARTBEAT_TICKS``, phase 0)."""
    sched = logic.__dict__.get("_heartbeat_schedule")
    if sched is None:
        ctx = getattr(logic, "ctx", None)
        sched = tuple((hb, *(send_schedule(ctx.protocol, hb, ctx.dt_s) if ctx is not None else (HEARTBEAT_TICKS, 0)))
                      for hb in logic.heartbeat_messages())
        if ctx is not None:
            logic.__dict__["_heartbeat_schedule"] = sched
    return sched


def heartbeat_outputs(logic: NodeLogic, tick: int, state: str = "RUNNING") -> dict[str, dict]:
    """The heartbeats ``logic`` sends at ``tick`` (:func:`heartbeat_schedule`)."""
    sched = heartbeat_schedule(logic)
    beats = _NO_BEATS
    for hb, cycle, phase in sched:
        if tick % cycle == phase:
            if beats is _NO_BEATS:
                beats = {}
            beats[hb] = {"node_state": _NODE_STATES[state]}
    return beats


#: what :func:`heartbeat_outputs` returns on the ticks without a heartbeat (callers only read it)
_NO_BEATS: dict = {}


class PlaneInbox(Inbox):
    """An :class:`Inbox` whose frames a :class:`~vsis_hil.protocol.plane.FramePlane` checks and
    decodes (the router's, with every other receiver's in one compiled call per tick). Reads as
    any inbox; :meth:`deliver_frame` and :meth:`poll_timeouts` still take one frame or one poll at
    a time, through the plane, for callers that hand an inbox frames themselves."""

    __slots__ = ("_plane", "_slot_of", "_slot_range", "_rx_stats", "_apply", "_one_route")

    def bind(self, plane, slot_of: Mapping[str, int], apply: Callable[[tuple, int], None]) -> None:
        from vsis_hil.protocol.plane import PlaneChecker

        self._plane = plane
        self._slot_of = dict(slot_of)
        slots = sorted(self._slot_of.values())
        self._slot_range = (slots[0], slots[-1] + 1) if slots else (0, 0)
        self._apply = apply
        self._one_route: dict[int, tuple] = {}
        for name, chk in list(self._checkers.items()):
            self._checkers[name] = PlaneChecker(plane, self._slot_of[name], chk.data_id)
        self._polls = self._poll_all = ()  # the plane polls its own checkers
        self._unarmed = set()

    @property
    def stats(self) -> RxStats:
        st = self._rx_stats
        plane = getattr(self, "_plane", None)
        if plane is not None and self._slot_range[1] > self._slot_range[0]:
            from vsis_hil.protocol.plane import S_E2E_ERRORS, S_FRAMES, S_MALFORMED

            rows = plane.st[self._slot_range[0]:self._slot_range[1]]
            st.frames = int(rows[:, S_FRAMES].sum())
            st.malformed = int(rows[:, S_MALFORMED].sum())
            st.e2e_errors = int(rows[:, S_E2E_ERRORS].sum())
        return st

    @stats.setter
    def stats(self, value: RxStats) -> None:
        self._rx_stats = value

    def deliver_frame(self, name: str, data: bytes | bytearray, tick: int, now: float | None = None) -> None:
        s = self._slot_of[name]
        route = self._one_route.get(s)
        if route is None:
            route = self._one_route[s] = self._plane.route_to(s)
        res = self._plane.deliver([self._plane.msg_index[name]], [bytes(data)], self._clock() if now is None else now,
                                  poll=(0, 0), route=route)
        self._apply(res, tick)

    def poll_timeouts(self, now: float | None = None) -> None:
        self._apply(self._plane.deliver((), (), self._clock() if now is None else now, poll=self._slot_range), -1)


class OfflineRouter:
    """Step a set of node logics together and route their messages.

    With ``quantise`` (the default) the frames go through a :class:`~vsis_hil.protocol.plane.FramePlane`:
    each tick's frames are checked and decoded for every receiver in one compiled call. With a
    ``recorder`` (a :class:`~vsis_hil.mcaplog.recorder.FrameRecorder`; ``log_ns(tick)`` gives a
    tick's log time) the send side is compiled too (:class:`~vsis_hil.protocol.plane.TxPlane`):
    the logics' records are collected as they come and, once every logic has stepped, encoded,
    protected, recorded and handed to the plane in one call; a value the encoder refuses raises the
    codec's :class:`~vsis_hil.errors.EncodeError` then. ``frame_sink`` instead gets every frame's
    bytes as it is sent (the per-frame path).
    """

    def __init__(self, protocol: Protocol, logics: Sequence[NodeLogic], *, quantise: bool = True,
                 frame_sink: FrameSink | None = None, log: Callable[[str, dict, int], None] | None = None,
                 dt_s: float = TICK_S, mode: str = "offline", recorder=None,
                 log_ns: Callable[[int], int] | None = None, wire: bool = False) -> None:
        if recorder is not None and (frame_sink is not None or not quantise or log_ns is None):
            raise ValueError("OfflineRouter: a recorder needs quantise=True, log_ns and no frame_sink")
        if wire and recorder is None:
            raise ValueError("OfflineRouter: wire copies come from the compiled send side, which needs a recorder")
        self.protocol = protocol
        self.logics = list(logics)
        self.quantise = quantise
        self.frame_sink = frame_sink
        self.dt_s = dt_s
        self.tick = 0
        self._log = log
        self._tx = TxBank(protocol)
        self._inboxes: list[Inbox] = []
        self._routes: dict[str, list[int]] = {}
        self._pending: list[tuple[str, object]] = []
        #: message -> (encode_frame of its TxChannel, bus, frame id): the send side's one lookup
        self._out: dict[str, tuple] = {}
        #: per logic: message -> frames it sent (the log is checked against these)
        self._tx_counts: list[dict[str, int]] = [{} for _ in self.logics]
        self._counts: dict[str, int] = {}
        for i, logic in enumerate(self.logics):
            inbox = (PlaneInbox if quantise else Inbox)(protocol, logic.consumes, clock=self._sim_time)
            self._inboxes.append(inbox)
            for name in logic.consumes:
                self._routes.setdefault(name, []).append(i)
            inbox.on_fault = fault_logger(self._event_for(logic))
            logic.init(NodeContext(protocol=protocol, dt_s=dt_s, mode=mode,
                                   log=self._logger_for(logic), event=self._event_for(logic)))
        # message -> its receivers' deliver methods, for unquantised values
        self._to_values = {n: [self._inboxes[i].deliver_values for i in r] for n, r in self._routes.items()}
        self._nodes = list(zip(self.logics, self._inboxes, self._tx_counts))
        #: per logic, the (cycle, phase) of its heartbeats: the tick asks for them only when one is due
        self._beat_ticks = [tuple((c, p) for _hb, c, p in heartbeat_schedule(lg)) for lg in self.logics]
        self._plane = None
        #: this tick's frames for the plane: message indices and bytes
        self._pm: list[int] = []
        self._pd: list[bytes] = []
        #: message -> its plane index (-1: no receiver here)
        self._plane_msg: dict[str, int] = {}
        if quantise:
            from vsis_hil.protocol.plane import FramePlane

            plane = self._plane = FramePlane(protocol, [lg.consumes for lg in self.logics])
            self._frames_mv = memoryview(plane.frames)  # inject's byte copy without an array per frame
            self._plane_msg = dict(plane.msg_index)
            # slot -> (inbox, message, record builder, codec)
            self._slot_py = []
            for s, (i, name) in enumerate(plane.slots):
                m = plane.msg_index[name]
                self._slot_py.append((self._inboxes[i], name, plane.builders[m], plane.codecs[m]))
            for i, inbox in enumerate(self._inboxes):
                inbox.bind(plane, {name: s for s, (j, name) in enumerate(plane.slots) if j == i}, self._apply)
        #: the compiled send side (with a recorder): the tick's records, flat, and per frame
        #: (message row, offset of its values); frames waiting in the plane for the next tick
        self._rec = recorder
        self._log_ns = log_ns
        self._txp = None
        self._vals: list = []
        self._plan: list[int] = []
        self._waiting = 0
        #: message -> (its send-plane row, its fields, its codec)
        self._enc: dict[str, tuple] = {}
        if recorder is not None:
            from vsis_hil.protocol.plane import TxPlane

            self._txp = TxPlane(protocol, self._plane, recorder.buses)
            self._emit = self._emit_record
        #: with ``wire``: every frame of the last send (tick or :meth:`announce`) for a bus, as
        #: :func:`~vsis_hil.protocol.plane.encode_tick` writes them; ``wire_n`` frames
        self.wire = self.wire_codes = None
        self.wire_n = 0
        if wire:
            m = self._txp.max_frames
            self.wire = np.zeros(8 * m, dtype=np.uint8)
            self.wire_codes = np.zeros(m, dtype=np.int64)
            self._aside = (np.zeros(8 * m, dtype=np.uint8), np.zeros(m, dtype=np.int64))

    def _apply(self, res: tuple[int, int, int], tick: int) -> None:
        """A plane call's results into the receivers' inboxes (``tick``: the frames' tick)."""
        n_t, n_e, n_v = res
        plane = self._plane
        slot_py = self._slot_py
        if n_t:
            for (s, count), row in zip(plane.touched[:n_t].tolist(), plane.tvals[:n_t].tolist()):
                inbox, name, build, _codec = slot_py[s]
                f = inbox.fresh
                f[name] = f.get(name, 0) + count
                inbox.last_tick[name] = tick
                inbox._latest[name] = build(row)
        if n_e:
            outcomes = _OUTCOMES
            for s, code in plane.errs[:n_e].tolist():
                inbox, name, _b, _c = slot_py[s]
                inbox._error(name, outcomes[code])
        if n_v:
            for s, row in zip(plane.ev_slot[:n_v].tolist(), plane.ev_vals[:n_v].tolist()):
                inbox, name, build, codec = slot_py[s]
                inbox.events.setdefault(name, []).append(codec.as_dict(build(row)))

    def _sim_time(self) -> float:
        return self.tick * self.dt_s

    def _logger_for(self, logic: NodeLogic):
        def log(topic: str, data: dict) -> None:
            if self._log is not None:
                self._log(topic, data, self.tick)
        return log

    def _event_for(self, logic: NodeLogic):
        def event(name: str, data: dict) -> None:
            if self._log is not None:
                self._log(f"/events/{logic.name}", {"event": name, **data}, self.tick)
        return event

    def inbox(self, logic: NodeLogic) -> Inbox:
        return self._inboxes[self.logics.index(logic)]

    def step(self, marks: list[int] | None = None, clock: Callable[[], int] | None = None) -> None:
        """One tick: deliver what was sent in the last one, step every logic in order, send.

        ``marks`` (with ``clock``, an integer clock such as :func:`time.monotonic_ns`): filled with
        the clock's reading before the first logic steps and after each logic has stepped (and, on
        the per-frame path, sent), so ``marks[i + 1] - marks[i]`` is logic ``i``'s share of the tick
        (a real-time loop's figures).
        """
        tick = self.tick
        for inbox in self._inboxes:
            inbox.begin_tick()
        now = self._sim_time()  # the inboxes' E2E clock, read once for the tick
        plane = self._plane
        if self._txp is not None:
            n, self._waiting = self._waiting, 0
            self._apply(plane.deliver_prepared(n, now), tick)
        elif plane is not None:
            pm, pd = self._pm, self._pd
            self._pm, self._pd = [], []
            self._apply(plane.deliver(pm, pd, now), tick)
        else:
            pending, self._pending = self._pending, []
            routes = self._to_values
            for name, payload in pending:
                for deliver in routes.get(name, ()):
                    deliver(name, payload, tick, now)
            for inbox in self._inboxes:
                inbox.poll_timeouts(now)
        emit = self._emit
        if marks is not None:
            marks[0] = clock()
        beat_ticks = self._beat_ticks
        for i, (logic, inbox, counts) in enumerate(self._nodes):
            self._counts = counts
            try:
                out = logic.step(tick, inbox)
                items = out.items()
            except Exception as err:
                raise NodeError(f"node {logic.name} failed at tick {tick}: {err}") from err
            beat = None
            for cycle, phase in beat_ticks[i]:
                if tick % cycle == phase:
                    beat = heartbeat_outputs(logic, tick)
                    break
            if beat:
                # a heartbeat the logic also returned is sent once, with the heartbeat's values
                out = dict(out)
                out.update(beat)
                items = out.items()
            for name, values in items:
                emit(name, values, tick)
            if marks is not None:
                marks[i + 1] = clock()
        if self._txp is not None:
            self._send_tick(tick)
        self.tick += 1

    def inject(self, name: str, data: bytes) -> None:
        """Frame bytes of message ``name`` (from outside the router: a recording, a device) for
        its consumers at the next :meth:`step`, after the frames the logics sent in this tick."""
        if self._txp is not None:
            m = self._plane_msg.get(name, -1)
            if m >= 0:
                plane, k = self._plane, self._waiting
                if k == plane.max_frames:
                    raise ValueError(f"router: more than {k} frames for one tick")
                n = len(data)
                self._frames_mv[8 * k:8 * k + 8] = data if n == 8 else bytes(data[:8]).ljust(8, b"\0")
                plane.codes[k] = m << 4 | min(n, 15)
                self._waiting = k + 1
        elif self._plane is not None:
            m = self._plane_msg.get(name, -1)
            if m >= 0:
                self._pm.append(m)
                self._pd.append(bytes(data))
        else:
            self._pending.append((name, bytes(data)))

    def _emit_record(self, name: str, values: Mapping[str, float] | tuple, tick: int) -> None:
        """The compiled send side's :meth:`_emit`: the values join the tick's records."""
        counts = self._counts
        counts[name] = counts.get(name, 0) + 1
        e = self._enc.get(name)
        if e is None:
            m = self._txp.index(name)
            codec = self._txp.codecs[m]
            e = self._enc[name] = (m, codec.fields, codec)
        if type(values) is not tuple:
            mapping, fields = values, e[1]
            try:
                values = tuple([mapping[f] for f in fields]) if len(mapping) == len(fields) else None
            except KeyError:
                values = None
            if values is None:  # a signal missing or unknown: the codec names it
                e[2].encode_frame(mapping)
                raise EncodeError(f"{name}: expected the signals {', '.join(fields)}, got {sorted(mapping)}")
        elif len(values) != len(e[1]):
            e[2].encode_record(values)  # raises the codec's error
        plan = self._plan
        plan.append(e[0])
        plan.append(len(self._vals))
        self._vals.extend(values)

    def room(self) -> int:
        """Frames :meth:`inject` can still take for the next step."""
        plane = self._plane
        if plane is None:
            return 1 << 30
        return plane.max_frames - (self._waiting if self._txp is not None else len(self._pm))

    def announce(self, state: str, tick: int = 0) -> int:
        """Every logic's heartbeats with node state ``state`` (start-up, before the first step):
        encoded and protected on the messages' own alive counters, recorded and counted as sent,
        and left in :attr:`wire` for a bus; the logics here do not receive them. Returns the
        number of frames."""
        if self._txp is None:
            raise ValueError("router: announce needs the compiled send side (a recorder)")
        values = {"node_state": _NODE_STATES[state]}
        for logic, _inbox, counts in self._nodes:
            self._counts = counts
            for hb in logic.heartbeat_messages():
                self._emit_record(hb, values, tick)
        return self._send_tick(tick, deliver=False)

    def _send_tick(self, tick: int, deliver: bool = True) -> int:
        """Encode, protect, record and hand on the tick's records (see the class docstring);
        ``deliver=False``: not to this router's logics. Returns the number of frames."""
        plan = self._plan
        n = len(plan) // 2
        self.wire_n = 0
        if not n:
            return 0
        if n > self._txp.max_frames or (self._plane is not None and n > self._plane.max_frames):
            raise ValueError(f"router: {n} frames in tick {tick}, room for {self._txp.max_frames}")
        vals, self._vals = self._vals, []
        self._plan = []
        txp, plane, rec = self._txp, self._plane, self._rec
        try:
            arr = np.array(vals, dtype=np.float64)
        except (TypeError, ValueError):
            self._raise_refused(plan, vals, 0)
        pa = np.array(plan, dtype=np.int64)
        room = rec.reserve(n)
        block, r0 = room if room is not None else (None, 0)
        if not deliver:
            out, codes = self._aside if self.wire is not None else (np.zeros(8 * n, dtype=np.uint8),
                                                                    np.zeros(n, dtype=np.int64))
        elif plane is not None:
            out, codes = plane.frames, plane.codes
        else:
            out, codes = txp._no_block, pa
        k = txp.encode(arr, pa, n, out, codes, block, r0, tick, self._log_ns(tick), time.time_ns(),
                       self.wire, self.wire_codes)
        if k < 0:
            self._raise_refused(plan, vals, -k - 1)
        if room is not None:
            rec.commit(n, txp.by_bus.tolist())
        else:
            rec.drop(txp.by_bus.tolist())
        if deliver:
            self._waiting = k
        if self.wire is not None:
            self.wire_n = n
        return n

    def _raise_refused(self, plan: list[int], vals: list, j: int) -> None:
        """The codec's error for the first frame from ``j`` on the compiled encoder refused."""
        txp = self._txp
        for i in range(j, len(plan) // 2):
            m, o = plan[2 * i], plan[2 * i + 1]
            codec = txp.codecs[m]
            codec.encode_record(tuple(vals[o:o + len(codec.fields)]), txp.counter(m))
        raise EncodeError(f"frames of tick {self.tick}: refused by the compiled encoder")

    def _emit(self, name: str, values: Mapping[str, float] | tuple, tick: int) -> None:
        counts = self._counts
        counts[name] = counts.get(name, 0) + 1
        tx = self._out.get(name)
        if tx is None:
            ch = self._tx.channel(name)
            tx = self._out[name] = (ch.encode_frame, ch.codec.bus, ch.codec.frame_id, self._plane_msg.get(name, -1))
        if self.quantise:
            # the bytes the receivers decode are the bytes the log records: encoded once
            data = tx[0](values)
            if self.frame_sink is not None:
                self.frame_sink(tx[1], tx[2], data, tick)
            if tx[3] >= 0:
                self._pm.append(tx[3])
                self._pd.append(data)
        elif self.frame_sink is not None:
            self.frame_sink(tx[1], tx[2], tx[0](values), tick)
            self._pending.append((name, values if type(values) is tuple else dict(values)))
        else:
            self._pending.append((name, values))

    def run(self, n_ticks: int, progress: Callable[[int], None] | None = None,
            should_stop: Callable[[], bool] | None = None) -> int:
        for _ in range(n_ticks):
            if should_stop is not None and should_stop():
                break
            self.step()
            if progress is not None:
                progress(self.tick)
        return self.tick

    def finish(self) -> dict[str, dict]:
        out = {}
        for logic, inbox, counts in self._nodes:
            summary = dict(logic.finish() or {})
            summary["rx"] = vars(inbox.stats).copy()
            tx: dict[str, dict[str, int]] = {}
            for name, n in counts.items():
                tx.setdefault(self.protocol.message(name).bus, {})[name] = n
            summary["tx"] = tx
            out[logic.name] = summary
        return out
