"""The node contract: logic that consumes decoded messages and produces messages to send.

Tick semantics, identical in every time mode: at tick ``k`` every node steps once, seeing in its
:class:`Inbox` the messages the other nodes sent at ticks ``< k`` (each link adds one tick of
transport delay, as a real bus schedule does). The inbox also carries, per protected message, the
E2E outcomes of this tick's frames, so a consumer such as the servo interlock can tell a valid
command from a corrupted, repeated or missing one.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

from vsis_hil.protocol.codec import MessageCodec, TxChannel
from vsis_hil.protocol.dbc import Protocol
from vsis_hil.protocol.e2e import E2EChecker, E2EOutcome

TICK_S = 0.001
HEARTBEAT_TICKS = 100


def send_schedule(protocol: Protocol, name: str, dt_s: float = TICK_S) -> tuple[int, int]:
    """``(cycle, phase)`` in ticks of cyclic message ``name``: sent on the ticks ``k`` with
    ``k % cycle == phase`` (DBC ``GenMsgCycleTime`` and ``GenMsgStartDelayTime``, read by
    :meth:`~vsis_hil.protocol.contract.Contract.cycle_ticks`)."""
    return protocol.contract.cycle_ticks(name, dt_s)


def diag_due(tick: int, every: int) -> bool:
    """Whether the nodes log their diagnostics at ``tick`` (every ``every`` ticks): in the middle
    of each period, ``tick % every == every // 2``, away from the ticks on which the DBC's 5, 10 and
    20 ms messages all go out (``tick % 10 == 0``), so a real-time tick never carries both."""
    return tick % every == every // 2


@dataclass
class RxStats:
    """What a node received, by outcome. ``frames`` are the frames of consumed messages (checked
    and decoded or rejected); the others were rejected before: ``extended_id``, ``fd_frame``,
    ``remote_frame`` are frames in a format no message of the DBC has (a 29-bit id, CAN FD, a
    remote request) whatever their id; ``malformed_clock`` are lock-step clock frames of the wrong
    length. ``auth_ok`` / ``auth_failed``: frames of authenticated messages whose SecOC
    authenticator passed / failed (the failures by reason in the runner's summary, ``secoc``)."""

    frames: int = 0
    unknown_id: int = 0
    malformed: int = 0
    e2e_errors: int = 0
    ignored: int = 0
    extended_id: int = 0
    fd_frame: int = 0
    remote_frame: int = 0
    malformed_clock: int = 0
    auth_ok: int = 0
    auth_failed: int = 0


class Inbox:
    """What a node has received: latest valid values per message, and this tick's E2E outcomes.

    The latest valid values of a message are a fixed-layout record, a tuple in the order of the
    message codec's ``fields`` (:meth:`record`; :meth:`index` gives the positions), decoded
    straight from the frame without a dict. :meth:`get` gives the same values as a dict, built
    on first use after each new frame and kept until the next, so node code that reads by name
    works unchanged and a message nobody reads by name never costs a dict. A record or dict once
    handed out never changes: the next frame brings a new one. Event messages (settings,
    acknowledgements) also keep every valid frame of the tick, as dicts, in :attr:`events`.

    With ``secoc`` (a :class:`~vsis_hil.protocol.secoc.SecOC`), the frames of the authenticated
    messages it consumes wait for their authenticator and go on to E2E and the decoder only with
    a valid one; a failure is counted, reported to :attr:`on_auth_fault`, and marks the message
    in this tick's :attr:`auth_failures` (which the servos read as the stream lost).
    ``auth_window_ms``: the verifier's freshness window around the wall clock (real time).
    """

    __slots__ = ("fresh", "errors", "last_tick", "_checkers", "_codecs", "stats", "_clock",
                 "_timeouts", "on_fault", "events", "_event_names", "_latest", "_views", "_rx", "_polls", "_poll_all",
                 "_unarmed", "verifier", "_secured", "_auth_of", "auth_failures", "on_auth_fault")

    def __init__(self, protocol: Protocol, consumes: Mapping[str, str], clock: Callable[[], float],
                 timeout_cycles: float = 3.0, secoc=None, auth_window_ms: float | None = None) -> None:
        self.fresh: dict[str, int] = {}
        self.errors: dict[str, list[E2EOutcome]] = {}
        self.last_tick: dict[str, int] = {}
        self._codecs: dict[str, MessageCodec] = {}
        self._checkers: dict[str, E2EChecker] = {}
        self.stats = RxStats()
        self._clock = clock
        self.on_fault: Callable[[str, E2EOutcome], None] | None = None
        #: every valid frame of an event message (settings, acknowledgements) received this tick, in order
        self.events: dict[str, list[dict]] = {}
        self._event_names: set[str] = set()
        #: message -> latest valid record (tuple, from a frame) or dict (values delivered unquantised)
        self._latest: dict[str, tuple | dict] = {}
        #: message -> (the record a view was built from, the view): get()'s cache
        self._views: dict[str, tuple] = {}
        #: message -> (dlc, checker or None, decode_record, event?, codec): deliver_frame's lookup
        self._rx: dict[str, tuple] = {}
        for name, bus in consumes.items():
            codec = protocol.message(name, bus)
            self._codecs[name] = codec
            if codec.send_type == "Event":
                self._event_names.add(name)
            checker = None
            if codec.protected:
                period = (codec.cycle_time_ms or codec.min_interval_ms or 100) / 1000.0
                # event messages have no freshness requirement: only their sequence is checked
                timeout = timeout_cycles * period if codec.send_type == "Cyclic" else float("inf")
                checker = self._checkers[name] = E2EChecker(codec.data_id, timeout_s=timeout, clock=clock)
            self._rx[name] = (codec.dlc, checker, codec.decode_record, name in self._event_names, codec)
        # an event message's checker has no timeout (inf): polling it can never give TIMEOUT; nor
        # can polling a checker before its first frame: the polls are those of the messages that
        # have arrived, in the checkers' order (values delivered unquantised never arm one)
        self._poll_all = tuple((name, chk.poll) for name, chk in self._checkers.items()
                               if chk.timeout_s != float("inf"))
        self._polls: tuple = ()
        self._unarmed = {name for name, _poll in self._poll_all}
        #: authenticated messages this tick whose frames failed their authenticator: message -> count
        self.auth_failures: dict[str, int] = {}
        self.on_auth_fault: Callable[[str, str], None] | None = None
        self.verifier = secoc.verifier(consumes, window_ms=auth_window_ms) if secoc is not None else None
        #: authenticator name -> its message
        self._auth_of: dict[str, str] = {}
        if self.verifier is not None:
            self._auth_of = {secoc.pairs[n].auth: n for n in self.verifier.messages}
        #: the names deliver_frame hands to the verifier: authenticated messages and their authenticators
        self._secured = frozenset((*self._auth_of, *self._auth_of.values()))

    def auth_names(self) -> Mapping[str, str]:
        """authenticator name -> its message, for the authenticated messages this inbox consumes."""
        return self._auth_of

    @property
    def codecs(self) -> Mapping[str, MessageCodec]:
        return self._codecs

    @property
    def latest(self) -> dict[str, dict]:
        """Every message's latest valid values as dicts (see :meth:`get`)."""
        return {name: self.get(name) for name in self._latest}

    def checker(self, name: str) -> E2EChecker | None:
        return self._checkers.get(name)

    def begin_tick(self) -> None:
        self.fresh.clear()
        self.errors.clear()
        self.events.clear()
        if self.auth_failures:
            self.auth_failures.clear()

    def deliver_frame(self, name: str, data: bytes | bytearray, tick: int, now: float | None = None) -> None:
        """A received frame of message ``name`` (or of an authenticator): check, decode, store.
        Never raises.

        ``now``: the E2E clock's reading, when the caller has it (the offline router's simulated
        time); by default the checker reads its clock."""
        if name in self._secured:
            verifier = self.verifier
            message = self._auth_of.get(name)
            if message is None:  # a frame of an authenticated message: held for its authenticator
                if verifier.frame(name, data) is not None:
                    self._auth_fail(name, "missing")
                return
            held, reason = verifier.auth(message, data)
            if held is None:
                self._auth_fail(message, reason)
                return
            self.stats.auth_ok += 1
            name, data = message, held
        self._deliver(name, data, tick, now)

    def _auth_fail(self, name: str, reason: str) -> None:
        self.stats.auth_failed += 1
        self.auth_failures[name] = self.auth_failures.get(name, 0) + 1
        if self.on_auth_fault is not None:
            self.on_auth_fault(name, reason)

    def _deliver(self, name: str, data: bytes | bytearray, tick: int, now: float | None) -> None:
        dlc, checker, decode_record, event, codec = self._rx[name]
        self.stats.frames += 1
        if len(data) != dlc:
            self.stats.malformed += 1
            self._error(name, E2EOutcome.WRONG_CRC if checker is not None else None)
            return
        if checker is not None:
            if name in self._unarmed:
                self._unarmed.discard(name)
                self._polls = tuple(e for e in self._poll_all if e[0] not in self._unarmed)
            outcome = checker.check(data, now)
            if outcome is not _OK and outcome is not _LOST:
                if outcome is _SYNC:  # following a new counter: not data yet, not an error
                    return
                self.stats.e2e_errors += 1
                self._error(name, outcome)
                return
        record = decode_record(data)
        self._latest[name] = record
        fresh = self.fresh
        fresh[name] = fresh.get(name, 0) + 1
        self.last_tick[name] = tick
        if event:
            self.events.setdefault(name, []).append(codec.as_dict(record))

    def deliver_values(self, name: str, values: Mapping[str, Any] | tuple, tick: int,
                       now: float | None = None) -> None:
        """Values straight from another node (offline mode without quantisation): a mapping, or a
        record tuple in the codec's ``fields`` order."""
        self.stats.frames += 1
        stored = values if type(values) is tuple else dict(values)
        self._latest[name] = stored
        self.fresh[name] = self.fresh.get(name, 0) + 1
        self.last_tick[name] = tick
        if name in self._event_names:
            self.events.setdefault(name, []).append(
                self._codecs[name].as_dict(stored) if type(stored) is tuple else stored)

    def poll_timeouts(self, now: float | None = None) -> None:
        # one clock reading for every checker: they share the inbox's clock
        if now is None:
            now = self._clock()
        for name, poll in self._polls:
            if poll(now) is _TIMEOUT:
                self._error(name, _TIMEOUT)

    def get(self, name: str) -> dict | None:
        """The latest valid values of ``name`` by Python signal name, or None before the first."""
        rec = self._latest.get(name)
        if rec is None or type(rec) is dict:
            return rec
        view = self._views.get(name)
        if view is not None and view[0] is rec:
            return view[1]
        d = self._codecs[name].as_dict(rec)
        self._views[name] = (rec, d)
        return d

    def record(self, name: str) -> tuple | None:
        """The latest valid values of ``name`` as a record (``index(name)`` gives the positions),
        or None before the first."""
        rec = self._latest.get(name)
        if type(rec) is dict:
            # values delivered unquantised: the record from the dict, which stays get()'s answer
            d = rec
            rec = self._latest[name] = tuple(d.get(f) for f in self._codecs[name].fields)
            self._views[name] = (rec, d)
        return rec

    def index(self, name: str) -> Mapping[str, int]:
        """Python signal name -> position in ``name``'s record."""
        return self._codecs[name].index

    def age_ticks(self, name: str, tick: int) -> int | None:
        last = self.last_tick.get(name)
        return None if last is None else tick - last

    def _error(self, name: str, outcome: E2EOutcome | None) -> None:
        if outcome is None:
            return
        self.errors.setdefault(name, []).append(outcome)
        if self.on_fault is not None:
            self.on_fault(name, outcome)


_OK = E2EOutcome.OK
_LOST = E2EOutcome.LOST
_TIMEOUT = E2EOutcome.TIMEOUT
_SYNC = E2EOutcome.SYNC


def fault_logger(event: Callable[[str, dict], None], cap: int = 50) -> Callable[[str, E2EOutcome], None]:
    """An ``Inbox.on_fault`` that logs each E2E fault as an ``e2e_fault`` event, at most ``cap``
    per message (the counts in :class:`RxStats` keep counting past it)."""
    seen: dict[str, int] = {}

    def on_fault(name: str, outcome: E2EOutcome) -> None:
        n = seen.get(name, 0)
        if n < cap:
            seen[name] = n + 1
            event("e2e_fault", {"message": name, "outcome": outcome.name, "capped": n + 1 == cap})
    return on_fault


def auth_fault_logger(event: Callable[[str, dict], None], cap: int = 50) -> Callable[[str, str], None]:
    """An ``Inbox.on_auth_fault`` that logs each authentication failure as an ``auth_fault`` event
    (message, reason), at most ``cap`` per message and reason."""
    seen: dict[tuple[str, str], int] = {}

    def on_auth_fault(name: str, reason: str) -> None:
        n = seen.get((name, reason), 0)
        if n < cap:
            seen[name, reason] = n + 1
            event("auth_fault", {"message": name, "reason": reason, "capped": n + 1 == cap})
    return on_auth_fault


@dataclass
class NodeContext:
    """What a node's logic gets at start-up."""

    protocol: Protocol
    dt_s: float = TICK_S
    mode: str = "lockstep"
    log: Callable[[str, dict], None] = field(default=lambda topic, data: None)
    event: Callable[[str, dict], None] = field(default=lambda name, data: None)
    wall_clock: Callable[[], float] = time.monotonic


class NodeLogic:
    """Base of every node's logic.

    Subclasses set :attr:`name` (process-level name: ``controller``, ``servo``, ``plant``, ...),
    :attr:`dbc_nodes` (the DBC node names it speaks for; the first is its identity for heartbeats
    and clock acknowledgements), :attr:`consumes` (message name -> bus) and :attr:`peers` (DBC nodes
    whose heartbeat it waits for), and implement :meth:`step`.
    """

    name: str = "node"
    dbc_nodes: tuple[str, ...] = ()
    consumes: Mapping[str, str] = {}
    peers: tuple[str, ...] = ()
    #: DBC heartbeats this logic sends, default one per DBC node it speaks for
    heartbeats: tuple[str, ...] | None = None

    def init(self, ctx: NodeContext) -> None:
        self.ctx = ctx

    def step(self, tick: int, inbox: Inbox) -> Mapping[str, Mapping[str, float] | tuple]:
        """One tick: read ``inbox``, return ``{message name: values}`` to send now; the values of
        a message are a mapping of Python signal names or a record (a tuple in the order of the
        codec's ``fields``, what the bench's own nodes return)."""
        raise NotImplementedError

    def finish(self) -> dict:
        """Called once at the end of a run; returns the node's summary figures."""
        return {}

    def heartbeat_messages(self) -> tuple[str, ...]:
        if self.heartbeats is not None:
            return self.heartbeats
        return tuple(f"Heartbeat_{n}" for n in self.dbc_nodes)


class TxBank:
    """Alive counters of every message a node sends."""

    def __init__(self, protocol: Protocol) -> None:
        self._protocol = protocol
        self._tx: dict[tuple[str, str | None], TxChannel] = {}

    def channel(self, name: str, bus: str | None = None) -> TxChannel:
        key = (name, bus)
        ch = self._tx.get(key)
        if ch is None:
            ch = self._tx[key] = TxChannel(self._protocol.message(name, bus))
        return ch
