"""The frame plane: one compiled call delivers a tick's frames to every in-process receiver.

Where the senders and receivers of a tick's frames are in one process and the process itself hands
the frames on (the offline router, the real-time executive of an all-in-process bench), each frame
used to cost a Python call per receiver: the E2E checker's state machine, the decode, the inbox's
bookkeeping. The plane keeps all of that in arrays and runs it for the whole tick in one numba
kernel, :func:`deliver_tick`: every frame goes to the receivers of its message (the *slots*: one per
receiving inbox and message), is checked by the slot's E2E state machine (the
:class:`~vsis_hil.protocol.e2e.E2EChecker` (AUTOSAR E2E profile 1), state for state and count for
count), decoded with the message's bit layout into the slot's row of latest values, and counted;
then every cyclic protected slot is polled for its timeout. What comes back to Python is the list of
slots that received a valid frame, the E2E outcomes that were errors (in the order the checkers
gave them) and the valid frames of event messages; :class:`PlaneInbox` turns those into the
:class:`~vsis_hil.nodes.base.Inbox` a node reads, so node logic cannot tell the two apart.

``tests/protocol/test_protocol_plane.py`` runs random frame streams (corrupted, repeated, lost,
reordered, missing) through both and compares every outcome, state, count and decoded record.
"""

from __future__ import annotations

import math
from typing import Callable, Mapping, Sequence

import numpy as np
from numba import njit

from vsis_hil.protocol.dbc import Protocol
from vsis_hil.protocol.e2e import (_TABLE, COUNTER_MODULO, STREAM_INIT, STREAM_LOST, STREAM_NODATA, STREAM_OK, E2EChecker,
                                   E2EOutcome, E2EState, crc_prefix)

#: outcome codes of the kernel, in :class:`E2EOutcome` order
OUTCOMES = (E2EOutcome.OK, E2EOutcome.WRONG_CRC, E2EOutcome.REPEATED, E2EOutcome.LOST, E2EOutcome.WRONG_SEQUENCE,
            E2EOutcome.TIMEOUT, E2EOutcome.SYNC)
_OK, _WRONG_CRC, _REPEATED, _LOST, _WRONG_SEQ, _TIMEOUT, _SYNC = range(7)
#: "malformed frame of an unprotected message": no outcome (an inbox records none)
_NO_OUTCOME = -1
STATES = (E2EState.NODATA, E2EState.INIT, E2EState.VALID, E2EState.INVALID)
_NODATA, _INIT, _VALID, _INVALID = range(4)

# slot configuration columns (int64)
C_MSG, C_DLC, C_PROT, C_CRC0, C_POLL, C_MAXD, C_MINOK, C_MAXERR, C_WINDOW, C_EVENT, C_SYNC, N_C = range(12)
# slot state columns (int64): the checker's, then its outcome counts, then the inbox's counts
S_STATE, S_LAST, S_OKRUN, S_RBITS, S_TIMED_OUT, S_HAS_OK, S_LOST_FRAMES, S_SYNC = range(8)
S_COUNTS = 8  # 7 outcome counts
S_FRAMES, S_MALFORMED, S_E2E_ERRORS = S_COUNTS + 7, S_COUNTS + 8, S_COUNTS + 9
N_S = S_COUNTS + 10
# layout columns per field (int64): start bit, length, signed, kind (0 raw, 1 raw * scale, 2 raw * scale + offset)
L_START, L_LEN, L_SIGNED, L_KIND = range(4)


# the workspaces' header (the first N_H ints of the int workspace): the sizes, then where each
# table starts, in the int workspace (cfg ... codes) or the float workspace (tmo ... ev_vals)
H_S, H_M, H_FMAX, H_CAP_E, H_CAP_V, H_CFG, H_ST, H_LAY, H_NF, H_TABLE, H_TOUCH, H_ERRS, H_EVS, \
    F_TMO, F_STF, F_LAYF, F_LATEST, F_TVALS, F_EVALS, N_H = range(20)


@njit(cache=True)
def _record(ib, cs, ss, outcome):
    """The checker's bookkeeping of one outcome (``E2EChecker._record``); ``cs`` / ``ss``: where
    the slot's configuration and state rows start in the int workspace ``ib``."""
    ib[ss + S_COUNTS + outcome] += 1
    good = outcome == _OK or outcome == _LOST
    window = ib[cs + C_WINDOW]
    # the last ``window`` outcomes as bits, newest lowest: their popcount is the checker's sum(recent)
    ib[ss + S_RBITS] = ((ib[ss + S_RBITS] << 1) | (0 if good else 1)) & ((1 << window) - 1)
    state = ib[ss + S_STATE]
    if good:
        ib[ss + S_OKRUN] += 1
        if state == _VALID:
            return
        if state == _NODATA:
            ib[ss + S_STATE] = _INIT
        if ib[ss + S_OKRUN] >= ib[cs + C_MINOK]:
            ib[ss + S_STATE] = _VALID
            ib[ss + S_RBITS] = 0
    else:
        ib[ss + S_OKRUN] = 0
        if outcome == _TIMEOUT:
            if state != _NODATA:
                ib[ss + S_STATE] = _INVALID
        elif state == _VALID:
            bits = ib[ss + S_RBITS]
            n = 0
            while bits:
                n += bits & 1
                bits >>= 1
            if n >= ib[cs + C_MAXERR]:
                ib[ss + S_STATE] = _INVALID


@njit(cache=True)
def _check(ib, fb, cs, ss, fs, tab, frames, fo, n, now):
    """One received frame (``n`` bytes of ``frames`` from ``fo``) through a slot's checker
    (``E2EChecker.check``); ``fs``: the slot's last-valid time in ``fb``, ``tab``: the CRC table in
    ``ib``. Returns the outcome."""
    crc = ib[cs + C_CRC0]
    for i in range(1, n):
        crc = ib[tab + (crc ^ frames[fo + i])]
    if n < 2 or frames[fo] != crc:
        _record(ib, cs, ss, _WRONG_CRC)
        return _WRONG_CRC
    counter = frames[fo + 1] & 0x0F
    last = ib[ss + S_LAST]
    if counter >= COUNTER_MODULO:
        _record(ib, cs, ss, _WRONG_SEQ)
        return _WRONG_SEQ
    if last < 0:
        outcome = _OK
    else:
        delta = (counter - last) % COUNTER_MODULO
        if delta == 0:
            _record(ib, cs, ss, _REPEATED)
            return _REPEATED
        if delta == 1:
            outcome = _OK
        elif delta <= ib[cs + C_MAXD]:
            outcome = _LOST
            ib[ss + S_LOST_FRAMES] += delta - 1
        else:
            outcome = _WRONG_SEQ
    ib[ss + S_LAST] = counter
    if outcome == _WRONG_SEQ:
        ib[ss + S_SYNC] = ib[cs + C_SYNC]
        _record(ib, cs, ss, outcome)
        return outcome
    if ib[ss + S_SYNC] > 0:
        ib[ss + S_SYNC] -= 1
        ib[ss + S_COUNTS + _SYNC] += 1
        return _SYNC
    fb[fs] = now
    ib[ss + S_HAS_OK] = 1
    ib[ss + S_TIMED_OUT] = 0
    _record(ib, cs, ss, outcome)
    return outcome


@njit(cache=True)
def _decode(ib, fb, lo, lfo, nfields, frames, fo, n, ro):
    """``n`` frame bytes (``frames`` from ``fo``) into the float workspace from ``ro`` (the fields in
    codec order), as the codec's ``decode_record`` computes them; ``lo`` / ``lfo``: the message's
    layout rows (4 ints, 2 floats per field)."""
    w = np.uint64(0)
    for i in range(n):
        w |= np.uint64(frames[fo + i]) << np.uint64(8 * i)
    for f in range(nfields):
        q = lo + 4 * f
        length = ib[q + L_LEN]
        raw = np.int64((w >> np.uint64(ib[q + L_START])) & np.uint64((1 << length) - 1))
        if ib[q + L_SIGNED] != 0:
            sign = np.int64(1) << np.int64(length - 1)
            raw = (raw ^ sign) - sign
        kind = ib[q + L_KIND]
        if kind == 0:
            fb[ro + f] = float(raw)
        elif kind == 1:
            fb[ro + f] = float(raw) * fb[lfo + 2 * f]
        else:
            fb[ro + f] = float(raw) * fb[lfo + 2 * f] + fb[lfo + 2 * f + 1]


@njit(cache=True)
def deliver_tick(ib, fb, frames, o_codes, n_frames, now, poll_lo, poll_hi, route_ptr, route_slots):
    """Deliver ``n_frames`` frames to their slots along ``route_ptr`` / ``route_slots``, then poll
    the timeout of every cyclic protected slot ``poll_lo <= s < poll_hi`` at ``now``.

    Frame ``j`` is bytes ``8 j .. 8 j + 7`` of ``frames``; its code ``message index << 4 | length``
    is ``ib[o_codes + j]``. Everything else is in the two workspaces (``ib`` int64, ``fb``
    float64, laid out by the header, see :class:`FramePlane`), indexed flat, so a call unboxes four
    arrays and builds no views. Results: the slots that got a valid frame, in first-arrival order,
    with their count (touched) and their latest values (touched values), the (slot, outcome) of each
    error in order (deliveries, then timeouts by slot), and every valid frame of an event message
    with its values. Returns the counts ``(touched, errors, events)``.
    """
    fmax = ib[H_FMAX]
    cap_e, cap_v = ib[H_CAP_E], ib[H_CAP_V]
    o_cfg, o_st, o_lay, o_nf, o_tab = ib[H_CFG], ib[H_ST], ib[H_LAY], ib[H_NF], ib[H_TABLE]
    o_touch, o_errs, o_evs = ib[H_TOUCH], ib[H_ERRS], ib[H_EVS]
    o_tmo, o_stf, o_layf, o_latest, o_tvals, o_evals = ib[F_TMO], ib[F_STF], ib[F_LAYF], ib[F_LATEST], ib[F_TVALS], \
        ib[F_EVALS]
    n_t = 0
    n_e = 0
    n_v = 0
    for j in range(n_frames):
        code = ib[o_codes + j]
        m = code >> 4
        n = code & 15
        fo = 8 * j
        for r in range(route_ptr[m], route_ptr[m + 1]):
            s = route_slots[r]
            cs = o_cfg + s * N_C
            ss = o_st + s * N_S
            ib[ss + S_FRAMES] += 1
            if n != ib[cs + C_DLC]:
                ib[ss + S_MALFORMED] += 1
                if ib[cs + C_PROT] != 0 and n_e < cap_e:
                    ib[o_errs + 2 * n_e] = s
                    ib[o_errs + 2 * n_e + 1] = _WRONG_CRC
                    n_e += 1
                continue
            if ib[cs + C_PROT] != 0:
                outcome = _check(ib, fb, cs, ss, o_stf + s, o_tab, frames, fo, n, now)
                if outcome != _OK and outcome != _LOST:
                    if outcome == _SYNC:  # following a new counter: not data yet, not an error
                        continue
                    ib[ss + S_E2E_ERRORS] += 1
                    if n_e < cap_e:
                        ib[o_errs + 2 * n_e] = s
                        ib[o_errs + 2 * n_e + 1] = outcome
                        n_e += 1
                    continue
            ro = o_latest + s * fmax
            nfields = ib[o_nf + m]
            _decode(ib, fb, o_lay + m * fmax * 4, o_layf + m * fmax * 2, nfields, frames, fo, n, ro)
            k = -1
            for t in range(n_t):
                if ib[o_touch + 2 * t] == s:
                    k = t
                    break
            if k < 0:
                k = n_t
                ib[o_touch + 2 * k] = s
                ib[o_touch + 2 * k + 1] = 0
                n_t += 1
            ib[o_touch + 2 * k + 1] += 1
            tv = o_tvals + k * fmax
            for f in range(nfields):
                fb[tv + f] = fb[ro + f]
            if ib[cs + C_EVENT] != 0 and n_v < cap_v:
                ib[o_evs + n_v] = s
                ev = o_evals + n_v * fmax
                for f in range(nfields):
                    fb[ev + f] = fb[ro + f]
                n_v += 1
    for s in range(poll_lo, poll_hi):
        cs = o_cfg + s * N_C
        ss = o_st + s * N_S
        if ib[cs + C_POLL] == 0 or ib[ss + S_HAS_OK] == 0 or ib[ss + S_TIMED_OUT] != 0:
            continue
        if now - fb[o_stf + s] > fb[o_tmo + s]:
            ib[ss + S_TIMED_OUT] = 1
            _record(ib, cs, ss, _TIMEOUT)
            if n_e < cap_e:
                ib[o_errs + 2 * n_e] = s
                ib[o_errs + 2 * n_e + 1] = _TIMEOUT
                n_e += 1
    return n_t, n_e, n_v


def _record_builder(codec) -> Callable[[list], tuple]:
    """``row -> record``: a slot's row of floats as the tuple ``codec.decode_record`` gives (an
    integer field as ``int``), generated once per message."""
    sample = codec.decode_record(bytes(codec.dlc))
    items = [f"int(r[{i}])" if type(v) is int else f"r[{i}]" for i, v in enumerate(sample)]
    src = "def build(r):\n    return (" + "".join(f"{x}, " for x in items) + ")\n"
    ns: dict = {}
    exec(compile(src, f"<plane record {codec.name}>", "exec"), ns)
    return ns["build"]


class FramePlane:
    """The slots and compiled state of a set of in-process receivers.

    Parameters
    ----------
    protocol : the compiled DBC.
    consumers : per receiver, its ``consumes`` mapping (message name -> bus), in receiver order.
    timeout_cycles : E2E timeout of a cyclic protected message, in cycles (as :class:`Inbox`).
    """

    def __init__(self, protocol: Protocol, consumers: Sequence[Mapping[str, str]], timeout_cycles: float = 3.0,
                 max_frames: int = 256) -> None:
        self.protocol = protocol
        names: list[str] = []
        codecs = []
        self.msg_index: dict[str, int] = {}
        slots: list[tuple[int, str]] = []
        for i, consumes in enumerate(consumers):
            for name, bus in consumes.items():
                if name not in self.msg_index:
                    self.msg_index[name] = len(names)
                    names.append(name)
                    codecs.append(protocol.message(name, bus))
                slots.append((i, name))
        self.names = names
        self.slots = slots
        self.codecs = codecs
        n_m, n_s = len(names), len(slots)
        fmax = max([len(c.fields) for c in codecs] + [1])
        s1, m1 = max(n_s, 1), max(n_m, 1)
        cap_e = 4 * s1 + max_frames
        cap_v = max_frames
        sizes_i = [("cfg", s1 * N_C), ("st", s1 * N_S), ("lay", m1 * fmax * 4), ("nf", m1), ("table", 256),
                   ("touched", 2 * s1), ("errs", 2 * cap_e), ("ev_slot", cap_v), ("codes", cap_v),
                   ("codes1", cap_v)]
        sizes_f = [("tmo", s1), ("stf", s1), ("layf", m1 * fmax * 2), ("latest", s1 * fmax), ("tvals", s1 * fmax),
                   ("ev_vals", cap_v * fmax)]
        offs_i, o = {}, N_H
        for key, n in sizes_i:
            offs_i[key], o = o, o + n
        self.ib = np.zeros(o, dtype=np.int64)
        offs_f, o = {}, 0
        for key, n in sizes_f:
            offs_f[key], o = o, o + n
        self.fb = np.zeros(o, dtype=np.float64)
        ib = self.ib
        ib[H_S], ib[H_M], ib[H_FMAX], ib[H_CAP_E], ib[H_CAP_V] = s1, m1, fmax, cap_e, cap_v
        for h, key in ((H_CFG, "cfg"), (H_ST, "st"), (H_LAY, "lay"), (H_NF, "nf"), (H_TABLE, "table"),
                       (H_TOUCH, "touched"), (H_ERRS, "errs"), (H_EVS, "ev_slot")):
            ib[h] = offs_i[key]
        for h, key in ((F_TMO, "tmo"), (F_STF, "stf"), (F_LAYF, "layf"), (F_LATEST, "latest"), (F_TVALS, "tvals"),
                       (F_EVALS, "ev_vals")):
            ib[h] = offs_f[key]

        def iv(key, shape):
            n = int(np.prod(shape))
            return self.ib[offs_i[key]:offs_i[key] + n].reshape(shape)

        def fv(key, shape):
            n = int(np.prod(shape))
            return self.fb[offs_f[key]:offs_f[key] + n].reshape(shape)

        # views of the workspaces: what Python reads and sets up
        self.cfg, self.st = iv("cfg", (s1, N_C)), iv("st", (s1, N_S))
        lay, self.nf = iv("lay", (m1, fmax, 4)), iv("nf", (m1,))
        iv("table", (256,))[:] = _TABLE
        self.touched, self.errs = iv("touched", (s1, 2)), iv("errs", (cap_e, 2))
        self.ev_slot, self.codes, self._codes1 = iv("ev_slot", (cap_v,)), iv("codes", (cap_v,)), iv("codes1", (cap_v,))
        self._o_codes, self._o_codes1 = offs_i["codes"], offs_i["codes1"]
        self.tmo, self.stf, layf = fv("tmo", (s1,)), fv("stf", (s1,)), fv("layf", (m1, fmax, 2))
        self.latest, self.tvals = fv("latest", (s1, fmax)), fv("tvals", (s1, fmax))
        self.ev_vals = fv("ev_vals", (cap_v, fmax))
        self.lay, self.layf = lay, layf
        for m, codec in enumerate(codecs):
            self.nf[m] = len(codec.fields)
            for f, sig in enumerate(codec._payload):
                kind = 0 if (sig.scale == 1 and sig.offset == 0) else (
                    1 if (sig.offset == 0 and sig.scale > 0) else 2)
                lay[m, f] = (sig.start, sig.length, int(sig.signed), kind)
                layf[m, f] = (float(sig.scale), float(sig.offset))
        self.tmo[:] = math.inf
        d = E2EChecker(0)  # the checker's parameters, as every inbox's checker has them
        budget = (d.max_delta_counter, d.min_ok, d.max_errors, d.window)
        routes: list[list[int]] = [[] for _ in names]
        for s, (i, name) in enumerate(slots):
            m = self.msg_index[name]
            codec = codecs[m]
            routes[m].append(s)
            period = (codec.cycle_time_ms or codec.min_interval_ms or 100) / 1000.0
            cyclic = codec.send_type == "Cyclic"
            self.cfg[s] = (m, codec.dlc, int(codec.protected), crc_prefix(codec.data_id) if codec.protected else 0,
                           int(codec.protected and cyclic), *budget, int(codec.send_type == "Event"), d.sync_frames)
            if codec.protected and cyclic:
                self.tmo[s] = timeout_cycles * period
        self.st[:, S_LAST] = -1
        self.route_ptr = np.zeros(n_m + 1, dtype=np.int64)
        self.route_ptr[1:] = np.cumsum([len(r) for r in routes]) if routes else []
        self.route_slots = np.array([s for r in routes for s in r] or [0], dtype=np.int64)
        self.max_frames = max_frames
        #: the frames a sender prepared for the next delivery (:meth:`deliver_prepared`), 8 bytes each
        #: (a shorter frame padded), their codes in :attr:`codes`
        self.frames = np.zeros(8 * max_frames, dtype=np.uint8)
        # frames handed over one call at a time (:meth:`deliver`): their own buffer
        self._frame_bytes1 = bytearray(8 * max_frames)
        self._frames1 = np.frombuffer(self._frame_bytes1, dtype=np.uint8)
        self.builders = [_record_builder(c) for c in codecs]
        self._all = (0, len(slots))
        # the kernel's load (or first compile) now, not in a real-time loop's first tick
        deliver_tick(self.ib, self.fb, self.frames, self._o_codes, 0, 0.0, 0, 0, self.route_ptr, self.route_slots)

    def deliver(self, msgs: Sequence[int], datas: Sequence[bytes], now: float, poll: tuple[int, int] | None = None,
                route: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[int, int, int]:
        """Deliver the frames ``datas`` of messages ``msgs`` (plane message indices) in order, then
        poll the timeouts of the slots ``poll = (lo, hi)`` (default all) at ``now``; ``route``
        overrides the routes (``route_ptr``, ``route_slots``). The results are in :attr:`touched`
        (slot, count) with :attr:`tvals`, :attr:`errs`, :attr:`ev_slot` / :attr:`ev_vals` (see
        :func:`deliver_tick`)."""
        n = len(datas)
        if n > self.max_frames:
            raise ValueError(f"frame plane: {n} frames in one tick, room for {self.max_frames}")
        if n:
            # a frame longer than 8 bytes never comes from the bench's encoders; it keeps a length no
            # message has (15), so every receiver counts it as malformed
            self._codes1[:n] = [m << 4 | min(len(d), 15) for m, d in zip(msgs, datas)]
            self._frame_bytes1[:8 * n] = b"".join(d if len(d) == 8 else bytes(d[:8]).ljust(8, b"\0") for d in datas)
        lo, hi = self._all if poll is None else poll
        rp, rs = (self.route_ptr, self.route_slots) if route is None else route
        return deliver_tick(self.ib, self.fb, self._frames1, self._o_codes1, n, now, lo, hi, rp, rs)

    def deliver_prepared(self, n: int, now: float) -> tuple[int, int, int]:
        """:meth:`deliver` of the ``n`` frames a sender put into :attr:`frames` (8 bytes each) and
        :attr:`codes` (``message index << 4 | length``), to every slot, then every timeout."""
        return deliver_tick(self.ib, self.fb, self.frames, self._o_codes, n, now, 0, self._all[1], self.route_ptr,
                            self.route_slots)

    def route_to(self, s: int) -> tuple[np.ndarray, np.ndarray]:
        """Routes that take slot ``s``'s message to slot ``s`` only (a frame handed to one inbox)."""
        m = int(self.cfg[s, C_MSG])
        ptr = np.zeros_like(self.route_ptr)
        ptr[m + 1:] = 1
        return ptr, np.array([s], dtype=np.int64)


class PlaneChecker:
    """The E2E checker of one plane slot, read-only (what :class:`E2EChecker` shows)."""

    __slots__ = ("_st", "_stf", "_s", "data_id", "timeout_s")

    def __init__(self, plane: FramePlane, s: int, data_id: int) -> None:
        self._st = plane.st
        self._stf = plane.stf
        self._s = s
        self.data_id = data_id
        self.timeout_s = float(plane.tmo[s])

    @property
    def state(self) -> E2EState:
        return STATES[self._st.item(self._s, S_STATE)]

    @property
    def valid(self) -> bool:
        return self._st.item(self._s, S_STATE) == _VALID

    @property
    def fresh(self) -> bool:
        return self._st.item(self._s, S_HAS_OK) != 0 and self._st.item(self._s, S_TIMED_OUT) == 0

    def stream(self) -> int:
        """:meth:`vsis_hil.protocol.e2e.E2EChecker.stream` (the state's number indexes :data:`STATES`)."""
        st, s = self._st, self._s
        state = st.item(s, S_STATE)
        if state == _NODATA:
            return STREAM_NODATA
        if state == _INIT:
            return STREAM_INIT
        if state == _VALID and st.item(s, S_HAS_OK) != 0 and st.item(s, S_TIMED_OUT) == 0:
            return STREAM_OK
        return STREAM_LOST

    @property
    def counts(self) -> dict[str, int]:
        return {o.name: int(self._st[self._s, S_COUNTS + k]) for k, o in enumerate(OUTCOMES)}

    @property
    def lost_frames(self) -> int:
        return int(self._st[self._s, S_LOST_FRAMES])


# ---- the send side ---------------------------------------------------------------------------------
# per message (int64 row): dlc, protected, CRC prefix, frame id, bus index, field count, plane
# message index (-1: no receiver in the plane), counter; per field (int64): start, length, kind
# (0 round(v), 1 round(v / scale), 2 round(v - offset), 3 round((v - offset) / scale));
# per field (float64): lowest and highest accepted value, scale, offset
T_DLC, T_PROT, T_CRC0, T_ID, T_BUS, T_NF, T_PLANE, T_COUNTER, N_T = range(9)
E_START, E_LEN, E_KIND = range(3)
#: one recorded frame in a recorder block (:data:`vsis_hil.mcaplog.recorder.RECORD`): offsets
R_TICK, R_LOG, R_WALL, R_ID, R_BUS, R_FLAGS, R_DLC, R_DATA, R_SIZE = 0, 8, 16, 24, 28, 29, 30, 32, 96
#: a wire code (:func:`encode_tick`'s ``wcode``): frame id in bits 0..11, dlc from bit 12, bus index from 16
WIRE_DLC_SHIFT, WIRE_BUS_SHIFT = 12, 16


def wire_fields(code: int) -> tuple[int, int, int]:
    """``(frame id, dlc, bus index)`` of a wire code."""
    return code & 0xFFF, (code >> WIRE_DLC_SHIFT) & 0xF, code >> WIRE_BUS_SHIFT


@njit(cache=True)
def _put_i64(buf, o, v):
    for i in range(8):
        buf[o + i] = (v >> (8 * i)) & 0xFF


@njit(cache=True)
def encode_tick(ti, tf, te, table, vals, plan, n, out, codes, block, r0, tick, log_ns, wall_ns, by_bus, wire,
                wcode):
    """Encode the ``n`` frames of ``plan`` (per frame: message index, offset of its values in
    ``vals``) as the codec's ``encode_record`` does, with each message's alive counter and CRC;
    append each frame with a receiver to ``out`` / ``codes`` (the frame plane's delivery buffer),
    and write every frame as a recorder record into ``block`` from record ``r0`` (none when
    ``block`` is empty); ``by_bus`` counts the frames per bus. With a non-empty ``wire`` every
    frame also goes there for a bus (frame ``j``'s bytes at ``8 j``, ``wcode[j]`` its id, dlc and
    bus index: :func:`wire_fields`).

    Returns the number of frames for the plane, or ``-(j + 1)`` when frame ``j`` has a value out of
    its range (or not finite): nothing of frame ``j`` or later is sent then, the caller raises the
    codec's error for it.
    """
    k = 0
    rec = block.shape[0] > 0
    for j in range(n):
        m = plan[2 * j]
        vo = plan[2 * j + 1]
        nf = ti[m, T_NF]
        for f in range(nf):
            v = vals[vo + f]
            if not (tf[m, f, 0] <= v <= tf[m, f, 1]):
                return -(j + 1)
        w = np.int64(0)
        for f in range(nf):
            v = vals[vo + f]
            kind = te[m, f, E_KIND]
            if kind == 0:
                q = np.rint(v)
            elif kind == 1:
                q = np.rint(v / tf[m, f, 2])
            elif kind == 2:
                q = np.rint(v - tf[m, f, 3])
            else:
                q = np.rint((v - tf[m, f, 3]) / tf[m, f, 2])
            w |= (np.int64(q) & ((np.int64(1) << te[m, f, E_LEN]) - 1)) << te[m, f, E_START]
        dlc = ti[m, T_DLC]
        if ti[m, T_PROT] != 0:
            c = ti[m, T_COUNTER]
            w |= np.int64(c % COUNTER_MODULO) << 8  # bits 8..11 are free: index() refuses a payload there
            ti[m, T_COUNTER] = (c + 1) % COUNTER_MODULO
            crc = ti[m, T_CRC0]
            for i in range(1, dlc):
                crc = table[crc ^ ((w >> (8 * i)) & 0xFF)]
            w |= crc
        pm = ti[m, T_PLANE]
        if pm >= 0:
            o = 8 * k
            for i in range(dlc):
                out[o + i] = (w >> (8 * i)) & 0xFF
            for i in range(dlc, 8):
                out[o + i] = 0
            codes[k] = (pm << 4) | dlc
            k += 1
        if rec:
            ro = (r0 + j) * R_SIZE
            _put_i64(block, ro + R_TICK, tick)
            _put_i64(block, ro + R_LOG, log_ns)
            _put_i64(block, ro + R_WALL, wall_ns)
            fid = ti[m, T_ID]
            for i in range(4):
                block[ro + R_ID + i] = (fid >> (8 * i)) & 0xFF
            block[ro + R_BUS] = ti[m, T_BUS]
            block[ro + R_FLAGS] = 0
            block[ro + R_DLC] = dlc
            block[ro + R_DLC + 1] = 0
            for i in range(dlc):
                block[ro + R_DATA + i] = (w >> (8 * i)) & 0xFF
            for i in range(dlc, 64):
                block[ro + R_DATA + i] = 0
        if wire.shape[0] > 0:
            o = 8 * j
            for i in range(8):
                wire[o + i] = (w >> (8 * i)) & 0xFF if i < dlc else 0
            wcode[j] = ti[m, T_ID] | (dlc << WIRE_DLC_SHIFT) | (ti[m, T_BUS] << WIRE_BUS_SHIFT)
        by_bus[ti[m, T_BUS]] += 1
    return k


class TxPlane:
    """The send side of a router: the tick's frames encoded, protected, recorded and handed to the
    :class:`FramePlane` in one compiled call (:func:`encode_tick`).

    A message enters at its first frame (:meth:`index`); its tables come from its codec, and an
    encoding the compiled path refuses (a value out of range, not finite, or not a number) is
    raised by the codec's own encoder with the codec's error.
    """

    def __init__(self, protocol: Protocol, plane: "FramePlane | None", buses: Sequence[str],
                 max_messages: int = 128, max_frames: int = 256) -> None:
        self.protocol = protocol
        self.plane = plane
        self.bus_index = {b: i for i, b in enumerate(buses)}
        fmax = max(len(c.fields) for b in protocol.buses for c in protocol.bus(b).messages.values())
        self.ti = np.zeros((max_messages, N_T), dtype=np.int64)
        self.tf = np.zeros((max_messages, fmax, 4), dtype=np.float64)
        self.te = np.zeros((max_messages, fmax, 3), dtype=np.int64)
        self.table = np.array(_TABLE, dtype=np.int64)
        self.codecs: list = []
        self._index: dict[str, int] = {}
        self.max_frames = max_frames
        self.by_bus = np.zeros(max(1, len(buses)), dtype=np.int64)
        self._no_block = np.zeros(0, dtype=np.uint8)
        # the kernel's load (or first compile) now, not in a real-time loop's first tick
        nothing = np.zeros(0, dtype=np.int64)
        encode_tick(self.ti, self.tf, self.te, self.table, np.zeros(0), nothing, 0, self._no_block, nothing,
                    self._no_block, 0, 0, 0, 0, self.by_bus, self._no_block, nothing)

    def index(self, name: str) -> int:
        """The message's row (added at its first frame)."""
        m = self._index.get(name)
        if m is not None:
            return m
        codec = self.protocol.message(name)
        if codec.protected and any(sig.start < 12 for sig in codec._payload):
            raise ValueError(f"{name}: a payload signal inside the E2E header")
        m = len(self.codecs)
        if m == self.ti.shape[0]:
            raise ValueError(f"send plane: more than {m} messages")
        self.codecs.append(codec)
        self._index[name] = m
        plane_m = self.plane.msg_index.get(name, -1) if self.plane is not None else -1
        self.ti[m] = (codec.dlc, int(codec.protected), crc_prefix(codec.data_id) if codec.protected else 0,
                      codec.frame_id, self.bus_index.get(codec.bus, 0), len(codec.fields), plane_m, 0)
        for f, sig in enumerate(codec._payload):
            exact_int = max(abs(sig.minimum), abs(sig.maximum)) < 2.0 ** 53
            if sig.scale == 1 and sig.offset == 0 and exact_int:
                kind = 0
            elif sig.offset == 0:
                kind = 1
            elif sig.scale == 1 and exact_int:
                kind = 2
            else:
                kind = 3
            eps = abs(sig.scale) * 1e-6
            self.te[m, f] = (sig.start, sig.length, kind)
            self.tf[m, f] = (sig.minimum - eps, sig.maximum + eps, float(sig.scale), float(sig.offset))
        return m

    def counter(self, m: int) -> int:
        return int(self.ti[m, T_COUNTER])

    def encode(self, vals: np.ndarray, plan: np.ndarray, n: int, out: np.ndarray, codes: np.ndarray,
               block: np.ndarray | None, r0: int, tick: int, log_ns: int, wall_ns: int,
               wire: np.ndarray | None = None, wcode: np.ndarray | None = None) -> int:
        """:func:`encode_tick` with this plane's tables (``wire``/``wcode`` None: no wire copy)."""
        self.by_bus[:] = 0
        if wire is None:
            wire, wcode = self._no_block, codes
        return encode_tick(self.ti, self.tf, self.te, self.table, vals, plan, n, out, codes,
                           self._no_block if block is None else block, r0, tick, log_ns, wall_ns, self.by_bus,
                           wire, wcode)
