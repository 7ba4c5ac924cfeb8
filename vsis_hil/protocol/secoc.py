"""SecOC-style authentication of the crew's, the settings' and the command frames.

E2E (:mod:`vsis_hil.protocol.e2e`) is made against faults; it does not stop a deliberate sender on
the same bus, which knows every data id from the DBC. Authentication does, after AUTOSAR SecOC: a
message authentication code over the frame and a *freshness value* that the receiver requires to
grow, computed with a key the sender and the receivers share and nobody else has.

The layout (the DBC's ``<message>Auth`` frames, a classic 8-byte frame on the id after the
message's own, so it keeps the message's priority order on a real bus):

=========  =====  ================================================================================
signal     bits   meaning
=========  =====  ================================================================================
Freshness  0..39  the complete freshness value (no truncation: the receiver needs no
                  reconstruction and no synchronisation message): time-based, the sender's wall
                  clock in ms since 2026-01-01 UTC, or its last value + 1 when that is not above it
Mac        40..63 AES-CMAC (RFC 4493, AUTOSAR SecOC's MAC) truncated to its first 24 bits (SecOC
                  profile 1's length), over ``data id (2 bytes, big-endian) || the message's frame
                  || freshness (5 bytes, big-endian)`` (SecOC's *DataToAuthenticator*)
=========  =====  ================================================================================

A sender transmits each frame of an authenticated message followed by its authenticator. A
receiver holds the frame until the authenticator comes, then checks the MAC and that the
freshness is above the last one it accepted (and, in real time, within ``window_ms`` of its own
clock); only then does the frame go on to E2E and the decoder. Time-based freshness keeps a
restarted sender's values above those of its earlier runs (a counter from 1 would let a capture of
yesterday's run outbid today's genuine frames at a restarted receiver). What fails is counted by
reason (:data:`REASONS`) and the frame is dropped:

- ``mac``: the MAC does not match (a frame or authenticator forged or corrupted, another key);
- ``stale``: the MAC matches but the freshness is not above the last accepted, or older than the
  window (a replay);
- ``future``: the MAC matches but the freshness is ahead of the receiver's clock by more than the
  window (a capture of a sender whose clock ran ahead);
- ``missing``: a frame of the message came before the authenticator of the one held (a frame
  without authenticator: a sender without the key, or a second sender's frame between the two);
- ``orphan``: an authenticator with no frame held;
- ``malformed``: an authenticator of the wrong length.

The MAC input of every message here is at most 15 bytes, one AES block; :class:`Cmac` keys the
cipher once and copies the keyed context per frame (checked against RFC 4493's test vectors).
A 24-bit MAC lets a forger
succeed with probability 2**-24 per frame; every failed attempt counts and reads as the stream
lost (triggers released), so guessing disengages long before it succeeds.

The key is 16 random bytes kept as 32 hex digits in a file the configuration names
(``security.key_file``), never in the repository: ``vsis-hil keygen FILE`` writes one, readable by
its owner only, and a key file that others can read is refused.
"""

from __future__ import annotations

import os
import secrets
import stat
import struct
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

from vsis_hil.errors import ConfigError, ProtocolError

KEY_BYTES = 16
MAC_BYTES = 3
FRESHNESS_BITS = 40
FRESHNESS_MAX = (1 << FRESHNESS_BITS) - 1
#: the freshness clock's epoch, 2026-01-01T00:00:00Z, in ms of the Unix epoch
FRESHNESS_EPOCH_MS = 1_767_225_600_000
AUTH_SUFFIX = "Auth"
#: failure reasons a receiver counts (see the module docstring)
REASONS = ("mac", "stale", "future", "missing", "orphan", "malformed")
_AUTH = struct.Struct("<Q")  # Freshness | Mac << 40: the DBC's little-endian signals


def freshness_clock_ms() -> int:
    """The freshness clock: ms since :data:`FRESHNESS_EPOCH_MS` on this host's wall clock."""
    return time.time_ns() // 1_000_000 - FRESHNESS_EPOCH_MS


def pack_auth(freshness: int, mac: int) -> bytes:
    return _AUTH.pack(freshness | (mac << FRESHNESS_BITS))


def unpack_auth(data: bytes) -> tuple[int, int]:
    """(freshness, mac) of an authenticator's 8 bytes."""
    v = _AUTH.unpack(data)[0]
    return v & FRESHNESS_MAX, v >> FRESHNESS_BITS


# -- AES-CMAC -----------------------------------------------------------------------------------------
class Cmac:
    """AES-128 CMAC (RFC 4493) with the key schedule and subkeys made once: :meth:`tag` copies a
    CMAC context keyed at construction (``cryptography``'s ``CMAC.copy``) instead of keying a new
    one per frame: about a fifth of the time per tag (``tools/bench_secoc.py``)."""

    __slots__ = ("_base",)

    def __init__(self, key: bytes) -> None:
        from cryptography.hazmat.primitives.ciphers import algorithms
        from cryptography.hazmat.primitives.cmac import CMAC

        if len(key) != KEY_BYTES:
            raise ValueError(f"AES-128 key: expected {KEY_BYTES} bytes, got {len(key)}")
        self._base = CMAC(algorithms.AES(bytes(key)))

    def tag(self, msg: bytes) -> bytes:
        """The 16-byte CMAC of ``msg``."""
        c = self._base.copy()
        c.update(msg)
        return c.finalize()


# -- keys ---------------------------------------------------------------------------------------------
def generate_key_file(path: str | os.PathLike, *, force: bool = False) -> Path:
    """Write a new random key to ``path`` (32 hex digits and a newline, mode 0600). Refuses to
    replace an existing file unless ``force``."""
    p = Path(path)
    if p.is_dir():
        raise ConfigError("keygen", f"{p} is a directory, expected a file name")
    if p.exists() and not force:
        raise ConfigError("keygen", f"{p} exists; give --force to replace its key")
    flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC
    try:
        fd = os.open(p, flags, 0o600)
    except OSError as err:
        raise ConfigError("keygen", f"cannot write {p}: {err.strerror}") from err
    with os.fdopen(fd, "w") as f:
        os.fchmod(f.fileno(), 0o600)
        f.write(secrets.token_bytes(KEY_BYTES).hex() + "\n")
    return p


def read_key_file(path: str | os.PathLike, key_path: str = "security.key_file") -> bytes:
    """The key in ``path``; a :class:`ConfigError` naming ``key_path`` when the file is missing,
    readable by others, or not 32 hex digits."""
    p = Path(path).expanduser()
    try:
        st = p.stat()
    except FileNotFoundError:
        raise ConfigError(key_path, f"key file not found: {p} (make one with 'vsis-hil keygen {p}')") from None
    except OSError as err:
        raise ConfigError(key_path, f"cannot read key file {p}: {err.strerror}") from err
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(key_path, f"expected a key file, got {p} (not a regular file)")
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ConfigError(key_path, f"key file {p} is accessible by group or others (mode "
                                    f"{stat.S_IMODE(st.st_mode):04o}); expected 0600: chmod 600 {p}")
    try:
        text = p.read_bytes().decode("ascii").strip()
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(key_path, f"key file {p}: expected {2 * KEY_BYTES} hex digits, got unreadable "
                                    f"content ({err})") from err
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != KEY_BYTES:
        raise ConfigError(key_path, f"key file {p}: expected {2 * KEY_BYTES} hex digits, got "
                                    f"{len(text)} characters")
    return key


# -- the protocol's authenticated messages --------------------------------------------------------------
@dataclass(frozen=True)
class AuthPair:
    """An authenticated message and its authenticator frame, from the DBC."""

    message: str
    auth: str
    bus: str
    data_id: int
    frame_id: int
    auth_id: int


def auth_pairs(protocol) -> dict[str, AuthPair]:
    """message name -> :class:`AuthPair` for every ``<message>Auth`` of the DBC; a
    :class:`ProtocolError` for an authenticator whose layout is not the one above."""
    pairs: dict[str, AuthPair] = {}
    for codec in protocol.all_messages():
        if not codec.name.endswith(AUTH_SUFFIX):
            continue
        base = codec.name[:-len(AUTH_SUFFIX)]
        bus = protocol.buses[codec.bus]
        data = bus.messages.get(base)
        if data is None:
            raise ProtocolError(f"{codec.name}: an authenticator needs the message {base} on bus {codec.bus}")
        layout = [(s.dbc_name, s.start, s.length, s.signed) for s in codec.signals]
        want = [("Freshness", 0, FRESHNESS_BITS, False), ("Mac", FRESHNESS_BITS, 8 * MAC_BYTES, False)]
        if codec.dlc != 8 or layout != want:
            raise ProtocolError(f"{codec.name}: expected 8 bytes with Freshness 0|{FRESHNESS_BITS} and Mac "
                                f"{FRESHNESS_BITS}|{8 * MAC_BYTES} unsigned, got {codec.dlc} bytes with {layout}")
        if data.data_id is None:
            raise ProtocolError(f"{codec.name}: the authenticated message {base} needs an E2EDataID")
        pairs[base] = AuthPair(base, codec.name, codec.bus, data.data_id, data.frame_id, codec.frame_id)
    return pairs


class SecOC:
    """The key and the messages it authenticates; makes a sender's :class:`Authenticator` and a
    receiver's :class:`Verifier`."""

    def __init__(self, protocol, key: bytes, messages: Iterable[str] | None = None, *,
                 window_ms: float | None = None) -> None:
        #: real time: the receivers' freshness window around their clock (None: counter check only)
        self.window_ms = window_ms
        pairs = auth_pairs(protocol)
        names = tuple(pairs) if messages is None else tuple(messages)
        unknown = [n for n in names if n not in pairs]
        if unknown:
            raise ConfigError("security.messages", f"expected messages with an authenticator in the DBC "
                                                   f"({', '.join(pairs)}), got {unknown[0]!r}")
        self.key = bytes(key)
        self.pairs: dict[str, AuthPair] = {n: pairs[n] for n in names}
        #: authenticator name -> its message
        self.by_auth: dict[str, str] = {p.auth: n for n, p in self.pairs.items()}

    @classmethod
    def from_config(cls, protocol, security) -> "SecOC | None":
        """From the configuration's ``security`` section; None when authentication is off."""
        if security is None or not security.authentication:
            return None
        if not security.key_file:
            raise ConfigError("security.key_file", "expected the path of a key file when authentication is on, "
                                                   "got none (make one with 'vsis-hil keygen FILE')")
        return cls(protocol, read_key_file(security.key_file), security.messages,
                   window_ms=security.freshness_window_ms)

    def cmac(self) -> Cmac:
        return Cmac(self.key)

    def authenticator(self, clock=freshness_clock_ms) -> "Authenticator":
        return Authenticator(self, clock)

    def verifier(self, consumes: Iterable[str], *, window_ms: float | None = None,
                 clock=freshness_clock_ms) -> "Verifier":
        return Verifier(self, [n for n in consumes if n in self.pairs], window_ms=window_ms, clock=clock)


class Authenticator:
    """A sender's side: per message, the last freshness value; :meth:`auth_frame` gives the
    authenticator of a frame about to be sent. ``clock``: the freshness clock (ms)."""

    __slots__ = ("_cmac", "_tx", "_clock")

    def __init__(self, secoc: SecOC, clock=freshness_clock_ms) -> None:
        self._cmac = secoc.cmac()
        self._clock = clock
        #: message -> [data id prefix, last freshness, authenticator name, authenticator id]
        self._tx = {n: [p.data_id.to_bytes(2, "big"), 0, p.auth, p.auth_id] for n, p in secoc.pairs.items()}

    def covers(self, name: str) -> bool:
        return name in self._tx

    def auth_frame(self, name: str, data: bytes) -> tuple[str, int, bytes]:
        """(authenticator name, its frame id, its 8 bytes) for the frame ``data`` of ``name``."""
        tx = self._tx[name]
        fv = max(tx[1] + 1, self._clock())
        if fv > FRESHNESS_MAX:
            raise ProtocolError(f"{name}: freshness value {fv} beyond {FRESHNESS_BITS} bits (the sender's clock?)")
        tx[1] = fv
        tag = self._cmac.tag(tx[0] + bytes(data) + fv.to_bytes(5, "big"))
        return tx[2], tx[3], pack_auth(fv, int.from_bytes(tag[:MAC_BYTES], "big"))

    @property
    def freshness(self) -> dict[str, int]:
        """The last freshness value sent per message, for the messages sent so far."""
        return {n: tx[1] for n, tx in self._tx.items() if tx[1]}


class Verifier:
    """A receiver's side: per message, the frame held for its authenticator and the last accepted
    freshness (and with ``window_ms``, freshness within that many ms of the receiver's clock);
    counts of what passed (``ok``) and failed by reason."""

    __slots__ = ("_cmac", "_rx", "_held", "counts", "per_message", "window_ms", "_clock")

    def __init__(self, secoc: SecOC, messages: Iterable[str], *, window_ms: float | None = None,
                 clock=freshness_clock_ms) -> None:
        self._cmac = secoc.cmac()
        #: real time: accept only freshness within this many ms of ``clock`` (None: no clock check)
        self.window_ms = window_ms
        self._clock = clock
        #: message -> [data id prefix, last accepted freshness]
        self._rx = {n: [secoc.pairs[n].data_id.to_bytes(2, "big"), 0] for n in messages}
        self._held: dict[str, bytes] = {}
        self.counts = dict.fromkeys(("ok", *REASONS), 0)
        #: message -> reason -> count (failures only)
        self.per_message: dict[str, dict[str, int]] = {}

    @property
    def messages(self) -> tuple[str, ...]:
        return tuple(self._rx)

    def last_freshness(self, name: str) -> int:
        return self._rx[name][1]

    def frame(self, name: str, data: bytes) -> str | None:
        """A frame of authenticated message ``name`` arrived: held for its authenticator. Returns
        ``"missing"`` when it displaced a frame whose authenticator never came."""
        displaced = self._held.get(name)
        self._held[name] = bytes(data)
        if displaced is not None:
            self._fail(name, "missing")
            return "missing"
        return None

    def auth(self, name: str, data: bytes) -> tuple[bytes | None, str | None]:
        """The authenticator of message ``name`` arrived: ``(frame, None)`` with the frame it
        authenticates, or ``(None, reason)``."""
        held = self._held.pop(name, None)
        if len(data) != 8:
            if held is not None:
                self._held[name] = held  # its own authenticator may still come
            return None, self._fail(name, "malformed")
        if held is None:
            return None, self._fail(name, "orphan")
        fv, mac = unpack_auth(data)
        rx = self._rx[name]
        tag = self._cmac.tag(rx[0] + held + fv.to_bytes(5, "big"))
        if int.from_bytes(tag[:MAC_BYTES], "big") != mac:
            return None, self._fail(name, "mac")
        if fv <= rx[1]:
            return None, self._fail(name, "stale")
        if self.window_ms is not None:
            now = self._clock()
            if fv < now - self.window_ms:
                return None, self._fail(name, "stale")
            if fv > now + self.window_ms:
                return None, self._fail(name, "future")
        rx[1] = fv
        self.counts["ok"] += 1
        return held, None

    def _fail(self, name: str, reason: str) -> str:
        self.counts[reason] += 1
        per = self.per_message.setdefault(name, {})
        per[reason] = per.get(reason, 0) + 1
        return reason

    def summary(self) -> dict:
        return {"counts": dict(self.counts), "failures": {n: dict(r) for n, r in self.per_message.items()},
                "last_freshness": {n: rx[1] for n, rx in self._rx.items()}}
