"""End-to-end protection of safety-relevant frames: AUTOSAR E2E profile 1 (P01).

Layout used by every protected message of the DBC (P01's default offsets): byte 0 is the CRC, the
low nibble of byte 1 the alive counter (0..14, 15 never sent), the payload follows from bit 12. The
CRC is P01's: the SAE J1850 polynomial 0x1D with start value 0x00 and no final XOR, over the
16-bit data id (low byte, then high byte: data id mode BOTH) and then bytes 1..n-1 of the frame,
bit for bit what the ``autosar-e2e`` package's ``e2e_p01_protect`` writes
(``tests/protocol/test_protocol_e2e.py`` checks every message against it). The data id is per message (DBC attribute ``E2EDataID``), so a frame copied onto
another id (masquerade) fails its CRC. :func:`crc8_j1850` is the plain SAE J1850 CRC (start and
final XOR 0xFF, check value 0x4B for "123456789"), kept for its check values.

The receiver side runs one :class:`E2EChecker` per message. Each received frame gives an outcome
(OK, WRONG_CRC, REPEATED, LOST, WRONG_SEQUENCE, SYNC) and :meth:`E2EChecker.poll` gives TIMEOUT when
no valid frame came within the timeout, measured on an injected monotonic clock
(``time.monotonic`` by default, the simulated clock in lock-step runs), never on frame timestamps.
As profile 1's check does, a counter jump beyond ``max_delta_counter`` (WRONG_SEQUENCE) is followed:
the checker takes the new counter, but the next ``sync_frames`` frames in sequence with it are SYNC,
neither an error nor data (their values are not used, they do not refresh the timeout); only the
frame after them is OK. So one frame out of sequence followed by one in sequence with it (a second
sender, a replay of captured frames) delivers nothing, and a sender that resumes after a gap is
back after ``sync_frames + 1`` frames. The state machine:

    NODATA --first valid frame--> INIT --min_ok consecutive OK--> VALID
    VALID --error budget spent or timeout--> INVALID --min_ok consecutive OK--> VALID
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass, field
from typing import Callable

COUNTER_MODULO = 15  # profile 1: counter 0..14


def _make_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_TABLE = _make_table()


#: profile 1's CRC start value (and, the same, its final XOR: none)
P01_START = 0x00


def crc_prefix(data_id: int) -> int:
    """P01 CRC state after the data id (low byte, then high byte): constant per message, so a
    message computes it once and :func:`crc_tail` continues from it."""
    return _TABLE[_TABLE[P01_START ^ (data_id & 0xFF)] ^ ((data_id >> 8) & 0xFF)]


def crc_tail(state: int, frame: bytes | bytearray) -> int:
    """P01 CRC from the data-id ``state`` of :func:`crc_prefix` over bytes 1..n-1 of ``frame``.

    An 8-byte frame is one expression of seven table lookups (no loop, no iterator), the common
    case on classic CAN; other lengths take the loop.
    """
    t = _TABLE
    if len(frame) == 8:
        return t[t[t[t[t[t[t[state ^ frame[1]] ^ frame[2]] ^ frame[3]] ^ frame[4]] ^ frame[5]]
                   ^ frame[6]] ^ frame[7]]
    for b in memoryview(frame)[1:]:
        state = t[state ^ b]
    return state


def crc8_j1850(data: bytes | bytearray, crc: int = 0xFF, final_xor: bool = True) -> int:
    """CRC-8 SAE J1850 of ``data`` (poly 0x1D, init 0xFF, xorout 0xFF)."""
    table = _TABLE
    for b in data:
        crc = table[crc ^ b]
    return crc ^ 0xFF if final_xor else crc


def frame_crc(data_id: int, frame: bytes | bytearray) -> int:
    """P01 CRC of a protected frame: over the data id (low, high) then bytes 1..n-1."""
    return crc_tail(crc_prefix(data_id), frame)


class E2EOutcome(enum.Enum):
    OK = "OK"
    WRONG_CRC = "WRONG_CRC"
    REPEATED = "REPEATED"
    LOST = "LOST"  # valid frame, but 1..max_delta-1 frames were lost before it
    WRONG_SEQUENCE = "WRONG_SEQUENCE"
    TIMEOUT = "TIMEOUT"
    SYNC = "SYNC"  # in sequence with a counter taken after WRONG_SEQUENCE: neither an error nor data


class E2EState(enum.Enum):
    NODATA = "NODATA"
    INIT = "INIT"
    VALID = "VALID"
    INVALID = "INVALID"


_OK = E2EOutcome.OK
_VALID = E2EState.VALID
_NODATA_STATE = E2EState.NODATA
_INIT_STATE = E2EState.INIT

#: a checker's :meth:`~E2EChecker.stream` codes: no frame yet, starting up, valid and fresh, lost
STREAM_NODATA, STREAM_INIT, STREAM_OK, STREAM_LOST = range(4)


@dataclass
class E2EChecker:
    """Receiver-side check of one protected message.

    Parameters
    ----------
    data_id : the message's E2E data id.
    timeout_s : longest accepted gap between valid frames (e.g. 3 cycle times).
    max_delta_counter : largest accepted counter step; a step of 2..max_delta_counter is LOST(n-1),
        a larger one WRONG_SEQUENCE.
    min_ok : consecutive good frames needed to leave INIT or INVALID.
    sync_frames : frames in sequence after a WRONG_SEQUENCE that are SYNC before one is OK again
        (profile 1's ``SyncCounterInit``).
    max_errors : errors within ``window`` frames that make a VALID channel INVALID.
    clock : monotonic time source in seconds.
    """

    data_id: int
    timeout_s: float = 0.003
    max_delta_counter: int = 3
    min_ok: int = 2
    sync_frames: int = 3
    max_errors: int = 3
    window: int = 10
    clock: Callable[[], float] = time.monotonic
    state: E2EState = E2EState.NODATA
    counts: dict = field(default_factory=lambda: {o.name: 0 for o in E2EOutcome})
    lost_frames: int = 0
    _last_counter: int | None = None
    _last_ok_time: float | None = None
    _ok_run: int = 0
    _recent: list = field(default_factory=list)
    _timed_out: bool = False
    _sync: int = 0
    _crc0: int = field(default=0, init=False, repr=False)

    def __post_init__(self) -> None:
        self._crc0 = crc_prefix(self.data_id)

    def check(self, frame: bytes | bytearray, now: float | None = None) -> E2EOutcome:
        """Check one received frame; returns its outcome and updates the state machine."""
        now = self.clock() if now is None else now
        n = len(frame)
        if n == 8:
            t = _TABLE
            if frame[0] != t[t[t[t[t[t[t[self._crc0 ^ frame[1]] ^ frame[2]] ^ frame[3]] ^ frame[4]] ^ frame[5]]
                               ^ frame[6]] ^ frame[7]]:
                return self._record(E2EOutcome.WRONG_CRC, now)
        elif n < 2 or frame[0] != crc_tail(self._crc0, frame):
            return self._record(E2EOutcome.WRONG_CRC, now)
        counter = frame[1] & 0x0F
        last = self._last_counter
        if self.state is _VALID and last is not None and counter == (last + 1) % COUNTER_MODULO and not self._sync:
            # the steady state, one frame after the other on a valid channel: what the general
            # path below and _record do for an OK frame in VALID, without the branches
            self._last_counter = counter
            self._last_ok_time = now
            self._timed_out = False
            self.counts["OK"] += 1
            recent = self._recent
            recent.append(False)
            if len(recent) > self.window:
                del recent[0]
            self._ok_run += 1
            return _OK
        return self._check_sequence(counter, now)

    def _check_sequence(self, counter: int, now: float) -> E2EOutcome:
        """The state machine as specified, for a frame whose CRC is right (the general path)."""
        last = self._last_counter
        if counter >= COUNTER_MODULO:
            return self._record(E2EOutcome.WRONG_SEQUENCE, now)
        if last is None:
            outcome = E2EOutcome.OK
        else:
            delta = (counter - last) % COUNTER_MODULO
            if delta == 0:
                return self._record(E2EOutcome.REPEATED, now)
            if delta == 1:
                outcome = E2EOutcome.OK
            elif delta <= self.max_delta_counter:
                outcome = E2EOutcome.LOST
                self.lost_frames += delta - 1
            else:
                outcome = E2EOutcome.WRONG_SEQUENCE
        self._last_counter = counter
        if outcome is E2EOutcome.WRONG_SEQUENCE:
            self._sync = self.sync_frames
            return self._record(outcome, now)
        if self._sync:
            self._sync -= 1
            self.counts["SYNC"] += 1
            return E2EOutcome.SYNC
        self._last_ok_time = now
        self._timed_out = False
        return self._record(outcome, now)

    def poll(self, now: float | None = None) -> E2EOutcome | None:
        """TIMEOUT (once per gap) when no valid frame arrived within ``timeout_s``."""
        now = self.clock() if now is None else now
        if self._last_ok_time is None or self._timed_out:
            return None
        if now - self._last_ok_time > self.timeout_s:
            self._timed_out = True
            return self._record(E2EOutcome.TIMEOUT, now)
        return None

    @property
    def valid(self) -> bool:
        return self.state is E2EState.VALID

    @property
    def fresh(self) -> bool:
        """A valid frame arrived within the timeout (as of the last check or poll)."""
        return self._last_ok_time is not None and not self._timed_out

    def stream(self) -> int:
        """What a receiver may make of the stream, in one call: :data:`STREAM_NODATA` (no frame
        yet), :data:`STREAM_INIT` (starting up), :data:`STREAM_OK` (VALID and fresh) or
        :data:`STREAM_LOST` (INVALID, or timed out)."""
        state = self.state
        if state is _NODATA_STATE:
            return STREAM_NODATA
        if state is _INIT_STATE:
            return STREAM_INIT
        if state is _VALID and self._last_ok_time is not None and not self._timed_out:
            return STREAM_OK
        return STREAM_LOST

    def _record(self, outcome: E2EOutcome, now: float) -> E2EOutcome:
        self.counts[outcome.name] += 1
        good = outcome is E2EOutcome.OK or outcome is E2EOutcome.LOST
        recent = self._recent
        recent.append(not good)
        if len(recent) > self.window:
            del recent[0]
        state = self.state
        if good:
            self._ok_run += 1
            if state is E2EState.VALID:
                return outcome
            if state is E2EState.NODATA:
                self.state = state = E2EState.INIT
            if self._ok_run >= self.min_ok:
                self.state = E2EState.VALID
                recent.clear()
        else:
            self._ok_run = 0
            if outcome is E2EOutcome.TIMEOUT:
                if state is not E2EState.NODATA:
                    self.state = E2EState.INVALID
            elif state is E2EState.VALID and sum(recent) >= self.max_errors:
                self.state = E2EState.INVALID
        return outcome

    def reset(self) -> None:
        self.state = E2EState.NODATA
        self._sync = 0
        self._last_counter = None
        self._last_ok_time = None
        self._ok_run = 0
        self._recent = []
        self._timed_out = False
