"""Offline mode: every node's logic in one process, messages routed directly, 1 ms fixed step.

With ``quantise=True`` (the default) each message is encoded to its frame bytes, protected, and
decoded by its receivers exactly as on a bus, so an offline run reproduces a lock-step run frame for
frame; the frames can be logged as if they had been on the bus. ``quantise=False`` passes the
values unquantised and skips encoding for speed (batch studies).
"""

from __future__ import annotations

from typing import Callable, Iterable, Mapping, Sequence

from vsis_hil.errors import NodeError
from vsis_hil.nodes.base import (HEARTBEAT_TICKS, Inbox, NodeContext, NodeLogic, TICK_S, TxBank, fault_logger,
                                  send_schedule)
from vsis_hil.protocol.dbc import Protocol
from vsis_hil.protocol.names import NODE_STATES

FrameSink = Callable[[str, int, bytes, int], None]  # (bus, frame id, data, tick)


def heartbeat_outputs(logic: NodeLogic, tick: int, state: str = "RUNNING") -> dict[str, dict]:
    """The heartbeats ``logic`` sends at ``tick``, each on its DBC cycle and phase (a logic not yet
    initialised: every ``HEARTBEAT_TICKS``, phase 0)."""
    sched = logic.__dict__.get("_heartbeat_schedule")
    if sched is None:
        ctx = getattr(logic, "ctx", None)
        sched = tuple((hb, *(send_schedule(ctx.protocol, hb, ctx.dt_s) if ctx is not None else (HEARTBEAT_TICKS, 0)))
                      for hb in logic.heartbeat_messages())
        if ctx is not None:
            logic.__dict__["_heartbeat_schedule"] = sched
    beats = _NO_BEATS
    for hb, cycle, phase in sched:
        if tick % cycle == phase:
            if beats is _NO_BEATS:
                beats = {}
            beats[hb] = {"node_state": NODE_STATES[state]}
    return beats


#: what :func:`heartbeat_outputs` returns on the ticks without a heartbeat (callers only read it)
_NO_BEATS: dict = {}


class OfflineRouter:
    """Step a set of node logics together and route their messages."""

    def __init__(self, protocol: Protocol, logics: Sequence[NodeLogic], *, quantise: bool = True,
                 frame_sink: FrameSink | None = None, log: Callable[[str, dict, int], None] | None = None,
                 dt_s: float = TICK_S) -> None:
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
        for i, logic in enumerate(self.logics):
            inbox = Inbox(protocol, logic.consumes, clock=self._sim_time)
            self._inboxes.append(inbox)
            for name in logic.consumes:
                self._routes.setdefault(name, []).append(i)
            inbox.on_fault = fault_logger(self._event_for(logic))
            logic.init(NodeContext(protocol=protocol, dt_s=dt_s, mode="offline",
                                   log=self._logger_for(logic), event=self._event_for(logic)))
        # message -> its receivers' deliver methods, for frames and for unquantised values
        self._to_frames = {n: [self._inboxes[i].deliver_frame for i in r] for n, r in self._routes.items()}
        self._to_values = {n: [self._inboxes[i].deliver_values for i in r] for n, r in self._routes.items()}
        self._nodes = list(zip(self.logics, self._inboxes))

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

    def step(self) -> None:
        tick = self.tick
        pending, self._pending = self._pending, []
        for inbox in self._inboxes:
            inbox.begin_tick()
        routes = self._to_frames if self.quantise else self._to_values
        now = self._sim_time()  # the inboxes' E2E clock, read once for the tick
        for name, payload in pending:
            for deliver in routes.get(name, ()):
                deliver(name, payload, tick, now)
        for inbox in self._inboxes:
            inbox.poll_timeouts(now)
        emit = self._emit
        for logic, inbox in self._nodes:
            try:
                out = logic.step(tick, inbox)
                items = out.items()
            except Exception as err:
                raise NodeError(f"node {logic.name} failed at tick {tick}: {err}") from err
            beat = heartbeat_outputs(logic, tick)
            if beat:
                # a heartbeat the logic also returned is sent once, with the heartbeat's values
                out = dict(out)
                out.update(beat)
                items = out.items()
            for name, values in items:
                emit(name, values, tick)
        self.tick += 1

    def _emit(self, name: str, values: Mapping[str, float] | tuple, tick: int) -> None:
        tx = self._out.get(name)
        if tx is None:
            ch = self._tx.channel(name)
            tx = self._out[name] = (ch.encode_frame, ch.codec.bus, ch.codec.frame_id)
        if self.quantise:
            # the bytes the receivers decode are the bytes the log records: encoded once
            data = tx[0](values)
            if self.frame_sink is not None:
                self.frame_sink(tx[1], tx[2], data, tick)
            self._pending.append((name, data))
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
        for logic, inbox in zip(self.logics, self._inboxes):
            summary = dict(logic.finish() or {})
            summary["rx"] = vars(inbox.stats).copy()
            out[logic.name] = summary
        return out


def run_offline(protocol: Protocol, logics: Iterable[NodeLogic], n_ticks: int, **kw) -> dict[str, dict]:
    router = OfflineRouter(protocol, list(logics), **kw)
    router.run(n_ticks)
    return router.finish()
