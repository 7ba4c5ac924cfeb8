"""Fault injection on the tester's send side: a python-can bus proxy that damages chosen frames.

The tester sends every frame through a :class:`FaultInjectingBus` wrapped around its real bus. A
:class:`FaultRule` picks frames by arbitration id (every ``every``-th one, ``count`` times or until
removed) and applies one fault to them, as a faulty or hostile node on the aircraft's bus would:

========================  ==============================================================================
``corrupt_crc``           the E2E CRC byte is inverted (a bit error the CAN CRC missed, or a bad sender)
``repeat``                the frame is sent twice: the second copy repeats the alive counter
``skip_counter``          the sender's counter jumps ahead by ``amount`` from this frame on (re-protected)
``masquerade``            the frame is replaced by a valid frame of another message (its own data id
                          and counter) copied onto this id
``wrong_data_id``         the payload is protected with another message's data id (a node using its own
                          E2E configuration on a frame id it should not send)
``drop``                  the frame is not sent
``delay``                 the frame is held back ``delay_ms`` and released later, order kept
``preempt``               a second sender's frame goes out just before this one, carrying its alive
                          counter plus ``amount`` with a valid CRC (``forge``); the genuine frame that
                          follows is then REPEATED (amount 0) at the receiver
``follow``                ``burst`` frames of a second sender go out right after this one, counters
                          ``amount``, ``amount + 1``, ... above its own, each with a valid CRC
========================  ==============================================================================

:class:`RogueSource` adds frames a node that should not send them puts on an id (a second sender).
:meth:`FaultInjectingBus.send_error_frame` puts an error frame on the bus where the interface can.

Every frame that left (or was meant to leave) is recorded with its time and what was done to it,
so a scenario can prove what the target saw; the record also shows the tester's own send gaps.
The proxy never imports anything but python-can and the protocol's E2E helpers; time comes from
the tester's clock (wall-clock ms in real time, ticks in lock-step), given to :meth:`service`.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Callable, Literal

from vsis_hil.errors import BusError
from vsis_hil.protocol.e2e import COUNTER_MODULO, frame_crc

__all__ = ["FaultRule", "RogueSource", "FaultInjectingBus", "SentFrame", "FAULT_KINDS", "send_times", "max_gap_ms"]

FaultKind = Literal["corrupt_crc", "repeat", "skip_counter", "masquerade", "wrong_data_id", "drop", "delay",
                    "preempt", "follow"]
FAULT_KINDS: tuple[str, ...] = ("corrupt_crc", "repeat", "skip_counter", "masquerade", "wrong_data_id",
                                "drop", "delay", "preempt", "follow")


@dataclass
class FaultRule:
    """One fault applied to the frames of one arbitration id.

    Parameters
    ----------
    kind : one of :data:`FAULT_KINDS`.
    frame_id : arbitration id of the frames to damage.
    every : apply to every ``every``-th frame of that id (1: each frame), counting from the first
        frame sent after the rule was added.
    count : number of frames to damage, ``None`` for no limit (until removed).
    amount : counter jump of ``skip_counter`` (1..14).
    data_id : the foreign data id of ``wrong_data_id``.
    delay_ms : hold-back time of ``delay``, in the tester's clock (ms).
    replacement : ``masquerade``: called once per damaged frame, returns the frame bytes of the other
        message (valid for that message).
    forge : ``preempt`` / ``follow``: the second sender's frame for a given alive counter (E2E
        protected with the message's own data id, so its CRC is valid); for ``preempt`` also a
        list of ``(frame_id, data)`` sent back to back (a frame and an authenticator of its own).
    burst : ``follow``: frames sent after each genuine one.
    """

    kind: FaultKind
    frame_id: int
    every: int = 1
    count: int | None = None
    amount: int = 0
    data_id: int | None = None
    delay_ms: float = 0.0
    replacement: Callable[[], bytes] | None = None
    forge: Callable[[int], bytes] | None = None
    burst: int = 1
    seen: int = 0
    applied: int = 0

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"fault kind: expected one of {', '.join(FAULT_KINDS)}, got {self.kind!r}")
        if self.every < 1:
            raise ValueError(f"every: expected >= 1, got {self.every}")
        if self.kind == "skip_counter" and not 1 <= self.amount < COUNTER_MODULO:
            raise ValueError(f"skip_counter amount: expected 1..{COUNTER_MODULO - 1}, got {self.amount}")
        if self.kind == "wrong_data_id" and self.data_id is None:
            raise ValueError("wrong_data_id: expected a data_id, got None")
        if self.kind == "masquerade" and self.replacement is None:
            raise ValueError("masquerade: expected a replacement frame source, got None")
        if self.kind in ("preempt", "follow"):
            if self.forge is None:
                raise ValueError(f"{self.kind}: expected a forge(counter) frame source, got None")
            if not 0 <= self.amount < COUNTER_MODULO:
                raise ValueError(f"{self.kind} amount: expected 0..{COUNTER_MODULO - 1}, got {self.amount}")
            if self.burst < 1:
                raise ValueError(f"burst: expected >= 1, got {self.burst}")
        if self.kind == "delay" and self.delay_ms <= 0:
            raise ValueError(f"delay_ms: expected > 0, got {self.delay_ms}")

    @property
    def exhausted(self) -> bool:
        return self.count is not None and self.applied >= self.count

    def select(self) -> bool:
        """Count one frame; True when this one is to be damaged."""
        if self.exhausted:
            return False
        self.seen += 1
        if (self.seen - 1) % self.every:
            return False
        self.applied += 1
        return True


@dataclass
class RogueSource:
    """Frames from a node that should not send them: ``build()`` every ``period_ms`` on ``frame_id``
    (``error_frame``: an error frame instead, ``build`` unused).

    ``build`` may also return ``(frame_id, data)`` (a replay of frames of several ids), a list of
    those (sent back to back: a frame and its authenticator) or ``None`` (the source has nothing
    more to send). ``extended`` sends 29-bit frames, ``fd`` CAN FD frames
    (look-alikes of an 11-bit classic frame with the same id number)."""

    frame_id: int
    build: Callable[[], "bytes | tuple[int, bytes] | None"]
    period_ms: float
    error_frame: bool = False
    extended: bool = False
    fd: bool = False
    next_ms: float | None = None
    sent: int = 0
    done: bool = False


@dataclass(frozen=True)
class SentFrame:
    t_ms: float
    """tester time the frame left (for a delayed frame: when it was released)"""
    frame_id: int
    data: bytes
    action: str
    """"ok", a fault kind, "rogue", "error_frame", or "dropped" (not on the bus)"""


@dataclass
class _Held:
    due_ms: float
    msg: object
    action: str


class FaultInjectingBus:
    """A python-can bus proxy that applies :class:`FaultRule` s to the frames sent through it.

    Parameters
    ----------
    bus : the real python-can bus (receive calls pass straight through).
    data_ids : arbitration id -> E2E data id of the protected messages on this bus (needed to
        re-protect frames for ``skip_counter``).
    clock : the tester's time in ms.
    record : keep a :class:`SentFrame` of every frame (the tester clears it per scenario).
    authenticator : a :class:`~vsis_hil.protocol.secoc.Authenticator`: the tester's genuine
        frames of the messages it covers (``auth_ids``: frame id -> message) are followed by their
        authenticator, as the genuine node's SecOC layer would; the faults here act below that
        layer (a faulty node authenticates what it sends), while the frames of an attack
        (``preempt`` and ``follow`` forgeries, rogue sources) go out without one.
    """

    def __init__(self, bus, data_ids: dict[int, int], clock: Callable[[], float], *, record: bool = True,
                 authenticator=None, auth_ids: dict[int, str] | None = None) -> None:
        self.bus = bus
        self.authenticator = authenticator
        self.auth_ids = dict(auth_ids or {})
        self.data_ids = dict(data_ids)
        self.clock = clock
        self.record = record
        self.sent: list[SentFrame] = []
        self._rules: list[FaultRule] = []
        self._rogues: list[RogueSource] = []
        self._held: dict[int, list[_Held]] = {}
        self._offset: dict[int, int] = {}
        self._lock = threading.RLock()
        self.error_frames_sent = 0

    # -- python-can surface -----------------------------------------------------------------------
    @property
    def channel_info(self) -> str:
        return f"fault injection over {getattr(self.bus, 'channel_info', self.bus)}"

    def recv(self, timeout: float | None = None):
        return self.bus.recv(timeout=timeout)

    def set_filters(self, filters=None) -> None:
        self.bus.set_filters(filters)

    def shutdown(self) -> None:
        self.bus.shutdown()

    def send(self, msg, timeout: float | None = None) -> None:
        """Send ``msg`` with the faults of its id applied (at most one rule per frame, first match)."""
        import can

        with self._lock:
            now = self.clock()
            fid = msg.arbitration_id
            rule = next((r for r in self._rules if r.frame_id == fid and r.select()), None)
            if rule is not None and rule.kind == "skip_counter":
                self._offset[fid] = (self._offset.get(fid, 0) + rule.amount) % COUNTER_MODULO
            msg = self._reprotect(msg)
            held = self._held.get(fid)
            if rule is None:
                if held:
                    # frames behind a delayed one wait for it: a delay never reorders
                    held.append(_Held(held[-1].due_ms, msg, "ok"))
                else:
                    self._emit(msg, now, "ok")
                return
            kind = rule.kind
            if kind == "drop":
                self._log(now, fid, bytes(msg.data), "dropped")
            elif kind == "delay":
                due = max(now + rule.delay_ms, held[-1].due_ms if held else now)
                self._held.setdefault(fid, []).append(_Held(due, msg, "delay"))
            elif kind == "repeat":
                self._emit(msg, now, "ok")
                self._emit(_copy(msg, bytes(msg.data)), now, "repeat")
            elif kind == "corrupt_crc":
                data = bytearray(msg.data)
                data[0] ^= 0xFF
                self._emit(_copy(msg, bytes(data)), now, kind)
            elif kind == "skip_counter":
                self._emit(msg, now, kind)
            elif kind == "wrong_data_id":
                data = bytearray(msg.data)
                data[0] = frame_crc(rule.data_id, data)
                self._emit(_copy(msg, bytes(data)), now, kind)
            elif kind == "masquerade":
                self._emit(_copy(msg, bytes(rule.replacement())), now, kind)
            elif kind == "preempt":
                forged = rule.forge(self._counter_plus(msg, rule.amount))
                if isinstance(forged, list):
                    for fid_f, data_f in forged:
                        self._emit(can.Message(arbitration_id=fid_f, data=bytes(data_f), is_extended_id=False),
                                   now, kind)
                else:
                    self._emit(_copy(msg, bytes(forged)), now, kind)
                self._emit(msg, now, "ok")
            elif kind == "follow":
                self._emit(msg, now, "ok")
                for j in range(rule.burst):
                    self._emit(_copy(msg, bytes(rule.forge(self._counter_plus(msg, rule.amount + j)))), now, kind)
            else:  # pragma: no cover - kinds are checked in FaultRule
                raise can.CanOperationError(f"unknown fault {kind!r}")

    def send_error_frame(self) -> None:
        """Put one error frame on the bus; :class:`BusError` when the interface refuses it."""
        import can

        msg = can.Message(arbitration_id=0, is_error_frame=True, is_extended_id=False, dlc=0, data=b"")
        try:
            self.bus.send(msg)
        except (can.CanError, OSError, ValueError, NotImplementedError) as err:
            raise BusError(f"{self.channel_info}: cannot send an error frame: {err}") from err
        with self._lock:
            self.error_frames_sent += 1
            self._log(self.clock(), 0, b"", "error_frame")

    # -- rules ------------------------------------------------------------------------------------
    def add(self, rule: FaultRule) -> FaultRule:
        with self._lock:
            self._rules.append(rule)
        return rule

    def add_rogue(self, rogue: RogueSource) -> RogueSource:
        with self._lock:
            self._rogues.append(rogue)
        return rogue

    def remove(self, item) -> None:
        with self._lock:
            if item in self._rules:
                self._rules.remove(item)
            if item in self._rogues:
                self._rogues.remove(item)

    def clear(self) -> None:
        """Remove every rule and rogue source and release held frames now (counter offsets stay:
        a sender that skipped counter values does not go back)."""
        with self._lock:
            self._rules.clear()
            self._rogues.clear()
            self.service(float("inf"))

    def service(self, now_ms: float | None = None) -> None:
        """Release delayed frames that are due and send the rogue frames that are due."""
        with self._lock:
            now = self.clock() if now_ms is None else now_ms
            stamp = self.clock()
            for fid, held in list(self._held.items()):
                while held and held[0].due_ms <= now:
                    h = held.pop(0)
                    self._emit(h.msg, stamp, h.action)
                if not held:
                    del self._held[fid]
            for r in self._rogues:
                if r.next_ms is None:
                    r.next_ms = stamp
                if stamp >= r.next_ms and not r.done:
                    import can

                    if r.error_frame:
                        self.send_error_frame()
                    else:
                        built = r.build()
                        if built is None:
                            r.done = True
                            continue
                        frames = built if isinstance(built, list) else [
                            built if isinstance(built, tuple) else (r.frame_id, built)]
                        for fid, data in frames:
                            self._emit(can.Message(arbitration_id=fid, data=bytes(data), is_extended_id=r.extended,
                                                   is_fd=r.fd), stamp, "rogue")
                    r.sent += 1
                    r.next_ms += r.period_ms
                    if r.next_ms < stamp:
                        r.next_ms = stamp + r.period_ms

    @property
    def pending(self) -> int:
        return sum(len(h) for h in self._held.values())

    # -- internals --------------------------------------------------------------------------------
    @staticmethod
    def _counter_plus(msg, amount: int) -> int:
        """The alive counter of protected frame ``msg`` plus ``amount`` (mod 15)."""
        return ((msg.data[1] & 0x0F) + amount) % COUNTER_MODULO

    def _reprotect(self, msg):
        """``msg`` with its alive counter moved by the id's accumulated skips (CRC recomputed)."""
        fid = msg.arbitration_id
        off = self._offset.get(fid, 0)
        if not off:
            return msg
        did = self.data_ids.get(fid)
        if did is None:
            return msg
        data = bytearray(msg.data)
        counter = data[1] & 0x0F
        if counter >= COUNTER_MODULO:
            return msg
        data[1] = (data[1] & 0xF0) | ((counter + off) % COUNTER_MODULO)
        data[0] = frame_crc(did, data)
        return _copy(msg, bytes(data))

    def _emit(self, msg, now: float, action: str) -> None:
        self.bus.send(msg)
        self._log(now, msg.arbitration_id, bytes(msg.data), action)
        auth = self.authenticator
        if auth is None or action in _FORGED or msg.is_extended_id or msg.is_fd:
            return
        name = self.auth_ids.get(msg.arbitration_id)
        if name is not None:
            import can

            _n, fid, data = auth.auth_frame(name, bytes(msg.data))
            self.bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
            self._log(now, fid, data, "auth")

    def _log(self, now: float, fid: int, data: bytes, action: str) -> None:
        if self.record:
            self.sent.append(SentFrame(now, fid, data, action))


#: actions whose frames come from an attacker, who has no key: sent without an authenticator
_FORGED = frozenset(("preempt", "follow", "rogue"))


def _copy(msg, data: bytes):
    import can

    return can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=msg.is_extended_id,
                       dlc=len(data))


def send_times(frames: list[SentFrame], frame_id: int, *, valid_only: bool = True) -> list[float]:
    """Times the frames of ``frame_id`` left; ``valid_only`` keeps the undamaged ones."""
    keep = ("ok", "delay") if valid_only else None
    return [f.t_ms for f in frames if f.frame_id == frame_id and (keep is None or f.action in keep)]


def max_gap_ms(times: list[float], start_ms: float = float("-inf"), end_ms: float = float("inf")) -> float:
    """Largest interval between consecutive ``times`` inside [start_ms, end_ms] (0 with fewer than two)."""
    ts = [t for t in times if start_ms <= t <= end_ms]
    return max((b - a for a, b in zip(ts, ts[1:])), default=0.0)

