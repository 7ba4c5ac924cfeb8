"""The console's bus side: the experimenter station's node logic (DBC node EXP_STATION).

:class:`ConsoleStation` is a :class:`~vsis_hil.nodes.base.NodeLogic`, so the bench's own
:class:`~vsis_hil.runtime.busrunner.BusRunner` drives it: heartbeats, the lock-step clock's
acknowledgements or the real-time loop, and the E2E counters and CRCs of every frame it sends, as
for every other node. It sends ``ExperimenterTriggers`` on the DBC's cycle with the page's triggers
(:class:`Triggers`), and each submitted transaction as ``VssSetting`` frames, one per the DBC's
minimum interval, ``COMMIT`` last (:class:`Transactions` follows each to its acknowledgement).

A trigger is held only while the page keeps holding it: the page renews a held trigger several
times a second, and a trigger not renewed within ``hold_s`` is released, as a real trigger is when
the hand lets go (a page that closes, a browser that hangs, a lost connection all disarm).
"""

from __future__ import annotations

import collections
import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Mapping

from vsis_hil.console.settings import COMMIT_ID
from vsis_hil.nodes.base import Inbox, NodeLogic, send_schedule

__all__ = ["Triggers", "Transaction", "Transactions", "ConsoleStation", "AXES"]

AXES = ("pitch", "roll")


class Triggers:
    """The experimenter's triggers per axis, held while renewed (a dead man's grip).

    ``storage``: three floats (pitch and roll held until, fault reset until; monotonic seconds),
    e.g. a ``multiprocessing`` array the console's page side and its station process share."""

    def __init__(self, hold_s: float = 2.0, clock: Callable[[], float] = time.monotonic, storage=None) -> None:
        self.hold_s = hold_s
        self.clock = clock
        self._until = storage if storage is not None else [0.0, 0.0, 0.0]
        self._index = {a: i for i, a in enumerate(AXES)}

    def press(self, axis: str) -> None:
        self._until[self._index[axis]] = self.clock() + self.hold_s

    def release(self, axis: str) -> None:
        self._until[self._index[axis]] = 0.0

    def release_all(self) -> None:
        for a in AXES:
            self.release(a)

    def held(self, axis: str) -> bool:
        return self.clock() < self._until[self._index[axis]]

    def fault_reset(self, hold_s: float = 0.1) -> None:
        """Pulse FaultReset for ``hold_s`` (a few of the message's cycles)."""
        self._until[2] = self.clock() + hold_s

    def resetting(self) -> bool:
        return self.clock() < self._until[2]


@dataclass
class Transaction:
    """One staged set of values on its way: frames sent, then the COMMIT's answer."""

    number: int
    pairs: list[tuple[int, float]]
    names: list[str]
    submitted: float
    status: str = "queued"       #: queued, sent, APPLIED, REJECTED_..., NO_ANSWER
    reason: str = ""
    sequences: list[int] = field(default_factory=list)
    answers: list[dict] = field(default_factory=list)
    sent_at: float | None = None

    @property
    def open(self) -> bool:
        return self.status in ("queued", "sent")

    def as_dict(self) -> dict:
        return {"number": self.number, "names": self.names, "status": self.status, "reason": self.reason,
                "sequences": self.sequences, "answers": self.answers}


class Transactions:
    """Transactions of this station: one at a time, each followed to its COMMIT's acknowledgement.

    ``answer_timeout_s``: a transaction whose COMMIT got no acknowledgement within it (wall clock)
    ends as ``NO_ANSWER`` (no controller on the bus, or the frame was lost).
    """

    def __init__(self, answer_timeout_s: float = 3.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.lock = threading.Lock()
        self.clock = clock
        self.answer_timeout_s = answer_timeout_s
        self._queue: collections.deque = collections.deque()
        #: where submitted frames go instead of the local queue (the station's own process), or None
        self.feed = None
        self._by_number: dict[int, Transaction] = {}
        self.current: Transaction | None = None
        self.history: collections.deque = collections.deque(maxlen=50)
        self._n = 0

    def busy(self) -> bool:
        with self.lock:
            self._expire()
            return self.current is not None and self.current.open

    def submit(self, pairs: list[tuple[int, float]], names: list[str]) -> Transaction:
        """Queue a transaction (COMMIT last in ``pairs``); raises RuntimeError while one is open."""
        with self.lock:
            self._expire()
            if self.current is not None and self.current.open:
                raise RuntimeError(f"transaction {self.current.number} is still waiting for its answer")
            self._n += 1
            tr = Transaction(self._n, list(pairs), list(names), self.clock())
            self.current = tr
            self.history.append(tr)
            self._by_number[tr.number] = tr
            if self.feed is not None:
                for sid, value in pairs:
                    self.feed.put((tr.number, sid, value))
            else:
                self._queue.extend((tr, sid, value) for sid, value in pairs)
            return tr

    def next_frame(self):
        """``(transaction, setting id, value)`` of the next frame to send, or None."""
        with self.lock:
            return self._queue.popleft() if self._queue else None

    def sent_number(self, number: int, setting_id: int, sequence: int) -> None:
        """A frame of transaction ``number`` went out (reported by the station's process)."""
        tr = self._by_number.get(number)
        if tr is not None:
            self.sent(tr, setting_id, sequence)

    def sent(self, tr: Transaction, setting_id: int, sequence: int) -> None:
        with self.lock:
            tr.sequences.append(sequence)
            if setting_id == COMMIT_ID:
                tr.status = "sent"
                tr.sent_at = self.clock()

    def answer(self, ack: Mapping) -> None:
        """An acknowledgement heard on the bus (any station's): ours if its sequence is."""
        with self.lock:
            tr = self.current
            if tr is None or not tr.open or ack.get("sequence") not in tr.sequences:
                return
            tr.answers.append(dict(ack))
            if ack.get("setting") == "COMMIT" and ack.get("sequence") == tr.sequences[-1] and tr.status == "sent":
                tr.status = str(ack.get("status"))
                tr.reason = str(ack.get("reason", ""))

    def _expire(self) -> None:
        tr = self.current
        if tr is not None and tr.status == "sent" and self.clock() - (tr.sent_at or 0.0) > self.answer_timeout_s:
            tr.status = "NO_ANSWER"
            tr.reason = f"no acknowledgement of the COMMIT within {self.answer_timeout_s:g} s (is the controller on the bus?)"


class RemoteFeed:
    """The station's side of :class:`Transactions` in its own process: frames to send come in on
    ``frames`` as ``(transaction number, setting id, value)``, what went out goes back on ``sent``
    as ``(number, setting id, sequence)``."""

    def __init__(self, frames, sent) -> None:
        self._frames = frames
        self._sent = sent
        self.history: list = []

    def next_frame(self):
        try:
            return self._frames.get_nowait()
        except queue.Empty:
            return None

    def sent(self, number, setting_id: int, sequence: int) -> None:
        self._sent.put((number, setting_id, sequence))


class ConsoleStation(NodeLogic):
    """The experimenter station: the page's triggers and transactions as DBC frames."""

    name = "console"
    dbc_nodes = ("EXP_STATION",)
    consumes: dict = {}

    def __init__(self, triggers: Triggers, transactions: Transactions) -> None:
        self.triggers = triggers
        self.transactions = transactions
        self.sequence = 0
        self.frames_sent = 0

    def init(self, ctx) -> None:
        super().init(ctx)
        self.cycle, self.phase = send_schedule(ctx.protocol, "ExperimenterTriggers", ctx.dt_s)
        self.gap = max(1, round((ctx.protocol.message("VssSetting").min_interval_ms or 10) / (ctx.dt_s * 1000)))
        self._next_setting_tick = 0
        self._next_triggers_tick = self.phase

    def step(self, tick: int, inbox: Inbox) -> Mapping[str, Mapping[str, float]]:
        out: dict[str, dict] = {}
        if tick >= self._next_setting_tick:
            nxt = self.transactions.next_frame()
            if nxt is not None:
                tr, sid, value = nxt
                seq = self.sequence
                self.sequence = (seq + 1) % 256
                out["VssSetting"] = {"setting_id": sid, "value": value, "sequence": seq}
                self.transactions.sent(tr, sid, seq)
                self._next_setting_tick = tick + self.gap
                self.frames_sent += 1
        if tick >= self._next_triggers_tick:
            t = self.triggers
            out["ExperimenterTriggers"] = {"trigger_pitch": int(t.held("pitch")), "trigger_roll": int(t.held("roll")),
                                           "fault_reset": int(t.resetting())}
            # the next tick of the DBC's schedule: a real-time loop that skipped ticks (a loaded
            # machine) sends at its first tick after one was due, not a cycle later
            self._next_triggers_tick = tick + 1 + (self.phase - tick - 1) % self.cycle
        return out

    def finish(self) -> dict:
        return {"setting_frames": self.frames_sent}
