"""The routed executive's link to real buses: the in-process nodes' frames out, the others' in.

A real-time bench whose nodes all run in this process routes their frames itself
(:class:`~vsis_hil.runtime.realtime.RoutedExecutive`). When some node sits outside (a servo box in its
own process, the HIL placement, or a real device) or a bus is one others can reach (SocketCAN,
udp_multicast, a CAN adapter), a :class:`BusBridge` joins that routing to the buses, one bus
object per bus:

- every frame the in-process nodes send goes on its bus after the tick, in the order they sent
  them (the compiled send side's wire copy: the bytes the log records);
- at the start of each tick the bridge takes what arrived (at most ``max_frames`` per bus and
  tick; the rest waits for the next tick) and hands each frame of a message an in-process node
  consumes to the router, which checks and decodes it with the node's own frames. Every frame it
  takes is recorded in the log as received (``FLAG_RX``).

Frames of messages an in-process node sends are the router's: the bridge's own datagrams that
``udp_multicast`` loops back are recognised and counted in ``echoes``; any other copy (a second
sender on such an id) is counted in ``own_ids``; neither is delivered or recorded. Error frames are counted by
class and state (an event when either changes), frames in a format no DBC message has (29-bit id,
CAN FD, remote) and unknown ids are counted and recorded, never delivered; a frame the interface
refuses to send is counted (``send_errors``, an event for the first ``_EVENTS`` per bus) and stays
in the log, which holds what the nodes sent.
"""

from __future__ import annotations

import struct
import time
from typing import Callable, Mapping, Sequence

from vsis_hil.errors import NodeError
from vsis_hil.mcaplog.recorder import FLAG_BRS, FLAG_ERROR, FLAG_EXTENDED, FLAG_FD, FLAG_REMOTE, FLAG_RX
from vsis_hil.protocol.buses import decode_error_frame, note_error_frame, send_frame
from vsis_hil.protocol.dbc import Protocol
from vsis_hil.protocol.plane import wire_fields

#: events per bus and kind (send errors, rejected formats) before they are only counted
_EVENTS = 10


def _can_error() -> type:
    """python-can's send error, imported where a send failed (the send loop stays import-free)."""
    import can

    return can.CanError


def catch_up_split(keys: Sequence, behind: int) -> list[bool]:
    """Which of the frames that queued up while a loop stalled a tick ``behind`` periods late takes
    now (True) and which wait for the next tick (False).

    ``keys``: each frame's message (bus and id) in arrival order; None for one that is never held
    (an error frame, an odd format). Every ``behind`` ticks that follow catch up back to back, so
    of ``q`` frames of one message this tick takes the first ``q - behind`` (at least one) and
    leaves the newest ``behind`` for them, one each: a periodic stream reaches the node as it was
    sent, and what is held never exceeds the ticks still to catch up.
    """
    total: dict = {}
    for k in keys:
        if k is not None:
            total[k] = total.get(k, 0) + 1
    seen: dict = {}
    out = []
    for k in keys:
        if k is None:
            out.append(True)
            continue
        n = seen[k] = seen.get(k, 0) + 1
        out.append(n <= max(1, total[k] - behind))
    return out


class BusBridge:
    """Join an :class:`~vsis_hil.nodes.offline.OfflineRouter` (built with ``wire=True``) to buses.

    Parameters
    ----------
    router : the router whose logics run in this process.
    buses : open python-can buses by bus name (the router's recorder's bus names).
    recorder : the router's :class:`~vsis_hil.mcaplog.recorder.FrameRecorder`; received frames are
        recorded into it.
    log_ns : the log time of a tick.
    event : ``(name, data)`` of an event record (bus errors, send errors, rejected frames).
    max_frames : frames taken from one bus in one tick.
    publish : which of the router's frames go on the buses. ``"all"``: every frame, as the real
        buses carry them (a bus monitor sees everything). ``"receivers"``: the heartbeats and the
        messages a DBC receiver outside this process reads; frames only the nodes here read stay
        in the process (they are recorded and delivered all the same). A udp_multicast datagram
        costs its sender about 20-30 us (the loopback delivers it to every member socket inside
        the send), so on that interface this halves the executive's bus time in the HIL
        placement.
    secoc : a :class:`~vsis_hil.protocol.secoc.SecOC`: every frame of its messages this bridge
        puts on a bus is followed by its authenticator (recorded in the log as well). The frames
        the bridge takes in are not verified: a configuration whose external nodes send an
        authenticated message is refused (:class:`~vsis_hil.errors.ConfigError`).
    """

    PUBLISH = ("all", "receivers")

    def __init__(self, router, buses: Mapping[str, object], *, recorder, log_ns: Callable[[int], int],
                 event: Callable[[str, dict], None] | None = None, max_frames: int = 64,
                 publish: str = "all", secoc=None) -> None:
        from vsis_hil.protocol.localbus import LocalBus

        if router.wire is None:
            raise ValueError("BusBridge: the router needs wire=True (the compiled send side's wire copy)")
        if publish not in self.PUBLISH:
            raise ValueError(f"BusBridge: publish expected one of {', '.join(self.PUBLISH)}, got {publish!r}")
        self.publish = publish
        self.router = router
        protocol: Protocol = router.protocol
        self.protocol = protocol
        self.recorder = recorder
        self.log_ns = log_ns
        self._event = event
        self.max_frames = max_frames
        #: frames a catch-up tick held over for the next: (bus, bus index, ids, counters, frame)
        self._held: list[tuple] = []
        mine = {n for lg in router.logics for n in lg.dbc_nodes}
        #: per bus: (name, its link, recorder bus index, frame id -> (message, from an in-process
        #: sender, an in-process consumer)); per recorder bus index its link's send
        self._buses = []
        self._links: list = []
        self._send: dict[int, Callable[[int, bytes], int]] = {}
        #: per recorder bus index: the frame ids kept off that bus (publish="receivers")
        self._private: dict[int, frozenset[int]] = {}
        consumed = {n for lg in router.logics for n in lg.consumes}
        for name, bus in buses.items():
            bi = recorder.bus_index[name]
            ids = {}
            private = set()
            for codec in protocol.bus(name).messages.values():
                own = bool(codec.senders) and set(codec.senders) <= mine
                ids[codec.frame_id] = (codec.name, own, codec.name in consumed)
                if (publish == "receivers" and own and codec.receivers and set(codec.receivers) <= mine
                        and not codec.name.startswith("Heartbeat_")):
                    private.add(codec.frame_id)
            self._private[bi] = frozenset(private)
            link = link_for(bus, LocalBus)
            self._links.append(link)
            self._buses.append((name, link, bi, ids))
            self._send[bi] = link.send
        self._bus_names = {bi: name for name, _b, bi, _i in self._buses}
        self.rx: dict[str, dict[str, int]] = {
            name: {"frames": 0, "delivered": 0, "own_ids": 0, "not_consumed": 0, "unknown_id": 0,
                   "extended_id": 0, "fd_frame": 0, "remote_frame": 0, "error_frames": 0, "held_over": 0,
                   "echoes": 0, "malformed": 0}
            for name, *_ in self._buses}
        self.tx: dict[str, dict[str, int]] = {name: {"frames": 0, "send_errors": 0, "send_retries": 0}
                                              for name, *_ in self._buses}
        self.bus_errors: dict[str, dict] = {}
        #: the sender's side of authentication; per recorder bus index: frame id -> message
        self._auth = None
        self._auth_ids: dict[int, dict[int, str]] = {}
        if secoc is not None:
            from vsis_hil.errors import ConfigError

            self._auth = secoc.authenticator()
            for name, _link, bi, ids in self._buses:
                self._auth_ids[bi] = {p.frame_id: n for n, p in secoc.pairs.items() if p.bus == name}
                foreign = [ids[p.frame_id][0] for n, p in secoc.pairs.items()
                           if p.bus == name and not ids[p.frame_id][1]]
                if foreign:
                    self.close()
                    raise ConfigError("security.authentication", f"expected the senders of the authenticated "
                                      f"messages in this process with the executive's bus bridge, got "
                                      f"{', '.join(foreign)} from outside it (the bridge does not verify): "
                                      f"use placement threads or processes")
            for v in self.tx.values():
                v["authenticators"] = 0

    # -- sending -----------------------------------------------------------------------------------
    def send_wire(self) -> int:
        """Put the router's last send (its :attr:`~vsis_hil.nodes.offline.OfflineRouter.wire`) on
        the buses; returns the frames sent."""
        router = self.router
        n = router.wire_n
        if not n:
            return 0
        raw = router.wire[:8 * n].tobytes()
        sent = 0
        private = self._private
        for j, code in enumerate(router.wire_codes[:n].tolist()):
            fid, dlc, bi = wire_fields(code)
            send = self._send.get(bi)
            if send is None or fid in private[bi]:  # a bus this bridge does not join, a frame kept here
                continue
            tx = self.tx[self._bus_names[bi]]
            try:
                tx["send_retries"] += send(fid, raw[8 * j:8 * j + dlc])
            except _can_error() as err:
                self._send_failed(bi, fid, err, tx)
                continue
            tx["frames"] += 1
            sent += 1
            if self._auth is not None:
                auth_of = self._auth_ids.get(bi)
                name = auth_of.get(fid) if auth_of else None
                if name is not None:
                    sent += self._send_auth(bi, name, raw[8 * j:8 * j + dlc], send, tx)
        return sent

    def _send_failed(self, bi: int, fid: int, err: Exception, tx: dict) -> None:
        """A frame the interface refused: counted, and an event for the first few of a bus."""
        tx["send_retries"] += getattr(err, "retries", 0)
        tx["send_errors"] += 1
        if tx["send_errors"] <= _EVENTS:
            self._emit("send_error", {"bus": self._bus_names[bi], "id": fid, "error": str(err),
                                      "capped": tx["send_errors"] == _EVENTS})

    def _send_auth(self, bi: int, name: str, data: bytes, send, tx: dict) -> int:
        """The authenticator of the frame ``data`` of ``name`` just sent: on the bus and in the log."""
        _n, fid, auth = self._auth.auth_frame(name, data)
        try:
            tx["send_retries"] += send(fid, auth)
        except _can_error() as err:
            self._send_failed(bi, fid, err, tx)
            return 0
        tick = max(0, self.router.tick - 1)  # the router's step has moved on to the next tick
        self.recorder.frame(bi, fid, auth, tick, self.log_ns(tick))
        tx["authenticators"] += 1
        return 1

    # -- receiving ---------------------------------------------------------------------------------
    def take(self, tick: int, behind: int = 0) -> int:
        """What arrived since the last call, into the router for its next step and into the log;
        returns the frames delivered.

        ``behind``: whole periods the tick started after its scheduled time (the loop stalled and
        is catching up). The frames that queued up meanwhile are then spread over the catch-up
        ticks (:func:`catch_up_split`), the rest held for the next tick: the external node kept
        time, and its stream should reach the nodes here as it was sent, not as one burst
        followed by ticks without a frame."""
        router = self.router
        log_ns = self.log_ns(tick)
        delivered = 0
        entries, self._held = self._held, []
        if entries and not behind:
            for i, (name, bi, ids, st, frame) in enumerate(entries):
                if router.room() == 0:  # the rest waits for the next tick, in order
                    self._held.extend(entries[i:])
                    break
                delivered += self._take(name, bi, ids, st, frame, tick, log_ns, True)
            entries = []
        for name, link, bi, ids in self._buses:
            st = self.rx[name]
            room = min(self.max_frames, router.room()) - len(entries)
            recv = link.recv
            taken = 0
            while taken < room:
                frame = recv()
                if frame is None:
                    break
                if frame is ECHO:
                    st["echoes"] += 1
                    continue
                taken += 1
                if behind:
                    entries.append((name, bi, ids, st, frame))
                else:
                    delivered += self._take(name, bi, ids, st, frame, tick, log_ns, True)
            if taken >= room:
                st["held_over"] += 1
            st["malformed"] = link.malformed
        if entries:
            keys = [None if e[4][2] else (e[1], e[4][0]) for e in entries]
            for entry, now in zip(entries, catch_up_split(keys, behind)):
                if now:
                    name, bi, ids, st, frame = entry
                    delivered += self._take(name, bi, ids, st, frame, tick, log_ns, True)
                else:
                    self._held.append(entry)
        return delivered

    def _take(self, name: str, bi: int, ids: dict, st: dict, frame: tuple, tick: int, log_ns: int,
              deliver: bool) -> int:
        """One received frame ``(id, data, kind)``: counted, recorded unless it is a message of an
        in-process sender, and with ``deliver`` handed to the router when an in-process node
        consumes it (returns 1 then)."""
        st["frames"] += 1
        fid, data, kind = frame
        if kind:
            self._odd(name, bi, fid, data, kind, tick, log_ns, st)
            return 0
        entry = ids.get(fid)
        if entry is None:
            st["unknown_id"] += 1
            self.recorder.frame(bi, fid, data, tick, log_ns, FLAG_RX)
            return 0
        mname, own, consumed = entry
        if own:
            st["own_ids"] += 1
            return 0
        self.recorder.frame(bi, fid, data, tick, log_ns, FLAG_RX)
        if consumed and deliver:
            self.router.inject(mname, data)
            st["delivered"] += 1
            return 1
        if not consumed:
            st["not_consumed"] += 1
        return 0

    def _odd(self, name: str, bi: int, fid: int, data: bytes, kind: int, tick: int, log_ns: int, st: dict) -> None:
        """An error frame, or a frame in a format no DBC message has: counted and recorded."""
        self.recorder.frame(bi, fid, data, tick, log_ns, FLAG_RX | kind)
        if kind & FLAG_ERROR:
            st["error_frames"] += 1
            self._bus_error(name, fid, data)
            return
        reason = "extended_id" if kind & FLAG_EXTENDED else "fd_frame" if kind & FLAG_FD else "remote_frame"
        st[reason] += 1
        if st[reason] <= _EVENTS:
            self._emit("frame_rejected", {"bus": name, "reason": reason, "id": fid, "dlc": len(data),
                                          "capped": st[reason] == _EVENTS})

    def _bus_error(self, name: str, fid: int, data: bytes) -> None:
        info = decode_error_frame(fid, data)
        if note_error_frame(self.bus_errors, name, info):
            self._emit("bus_error", {"bus": name, **info.as_dict()})

    def _emit(self, name: str, data: dict) -> None:
        if self._event is not None:
            self._event(name, data)

    # -- start-up ------------------------------------------------------------------------------------
    def wait_for(self, external: tuple[str, ...], timeout_s: float, stop=None, every_s: float = 0.05) -> None:
        """Announce the in-process nodes (WAITING heartbeats, on their own alive counters) until
        every DBC node in ``external`` has sent a heartbeat, so the time line starts with everyone
        on the bus. What arrives meanwhile is start-up traffic: counted and recorded (at tick 0),
        not delivered."""
        want = self.protocol.contract.heartbeats(external)
        deadline = time.monotonic() + timeout_s
        next_hb = 0.0
        while want:
            now = time.monotonic()
            if now > deadline:
                raise NodeError(f"executive: no heartbeat from {', '.join(sorted(want.values()))} within "
                                f"{timeout_s:g} s (is the external node running on these buses?)")
            if stop is not None and stop.is_set():
                raise NodeError("executive: stopped before start-up completed")
            if now >= next_hb:
                self.router.announce("WAITING")
                self.send_wire()
                next_hb = now + every_s
            log_ns = self.log_ns(0)
            for name, link, bi, ids in self._buses:
                while (frame := link.recv()) is not None:
                    if frame is ECHO:
                        self.rx[name]["echoes"] += 1
                        continue
                    if not frame[2]:
                        want.pop(frame[0], None)
                    self._take(name, bi, ids, self.rx[name], frame, 0, log_ns, False)
            time.sleep(0.002)

    def close(self) -> None:
        """Let go of the links' own sockets (the buses stay open: their owner shuts them down)."""
        for link in self._links:
            link.close()

    def summary(self) -> dict:
        return {"buses": sorted(self.rx), "rx": {b: dict(v) for b, v in self.rx.items()},
                "tx": {b: dict(v) for b, v in self.tx.items()},
                "bus_errors": {b: dict(v) for b, v in self.bus_errors.items()}}


# -- links: one bus's frames without a can.Message per frame --------------------------------------

#: what a link's ``recv`` returns for a datagram that is its own frame looped back by the bus
ECHO = ("echo",)


def _kind(msg) -> int:
    """A can.Message's format as recorder flags (0: a classic data frame with an 11-bit id)."""
    return (FLAG_EXTENDED if msg.is_extended_id else 0) | (FLAG_ERROR if msg.is_error_frame else 0) \
        | (FLAG_REMOTE if msg.is_remote_frame else 0) \
        | ((FLAG_FD | (FLAG_BRS if msg.bitrate_switch else 0)) if msg.is_fd else 0)


class _MessageLink:
    """Any python-can bus: ``bus.send`` (retrying a full queue) and ``bus.recv(0)``."""

    def __init__(self, bus) -> None:
        import can

        self.bus = bus
        self._message = can.Message
        self.malformed = 0

    def send(self, frame_id: int, data: bytes) -> int:
        return send_frame(self.bus, self._message(arbitration_id=frame_id, data=data, is_extended_id=False))

    def recv(self):
        msg = self.bus.recv(timeout=0.0)
        if msg is None:
            return None
        return msg.arbitration_id, bytes(msg.data), _kind(msg)

    def close(self) -> None:
        """Nothing of its own to release: the bus belongs to whoever opened it."""


class _LocalLink(_MessageLink):
    """``vsis_local``: its raw send and receive."""

    def __init__(self, bus) -> None:
        super().__init__(bus)
        self._send_data = bus.send_data
        self._raw = bus.recv_raw

    def send(self, frame_id: int, data: bytes) -> int:
        self._send_data(frame_id, data)
        return 0

    def recv(self):
        entry = self._raw()
        if entry is None:
            return None
        if type(entry) is tuple:
            return entry[1], bytes(entry[2]), 0
        return entry.arbitration_id, bytes(entry.data), _kind(entry)


class _SocketcanLink:
    """SocketCAN: the bus's raw CAN socket (a duplicate of its descriptor), ``struct can_frame``
    in and out, non-blocking reads (``MSG_DONTWAIT``); a full transmit queue (``ENOBUFS``) is
    retried as :func:`~vsis_hil.protocol.buses.send_frame` does."""

    _EFF, _RTR, _ERR = 0x80000000, 0x40000000, 0x20000000

    def __init__(self, bus) -> None:
        import socket
        import struct

        self.sock = socket.fromfd(bus.fileno(), socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        self._frame = struct.Struct("=IB3x8s")
        self._head = struct.Struct("=IBB")
        self._dontwait = socket.MSG_DONTWAIT
        self.malformed = 0

    def send(self, frame_id: int, data: bytes) -> int:
        import can
        import errno

        from vsis_hil.protocol.buses import SEND_BACKOFF_S, SEND_RETRIES

        raw = self._frame.pack(frame_id, len(data), data)
        delay = SEND_BACKOFF_S
        for attempt in range(SEND_RETRIES + 1):
            try:
                self.sock.send(raw)
                return attempt
            except OSError as err:
                if attempt == SEND_RETRIES or err.errno not in (errno.ENOBUFS, errno.EAGAIN):
                    e = can.CanOperationError(f"Failed to transmit: {err.strerror}", err.errno)
                    e.retries = attempt
                    raise e from err
            time.sleep(delay)
            delay *= 2
        raise AssertionError("unreachable")  # pragma: no cover

    def recv(self):
        while True:
            try:
                raw = self.sock.recv(72, self._dontwait)
            except BlockingIOError:
                return None
            if len(raw) in (16, 72):
                break
            self.malformed += 1
        can_id, n, fd_flags = self._head.unpack_from(raw)
        ext = can_id & self._EFF
        kind = (FLAG_EXTENDED if ext else 0) | (FLAG_REMOTE if can_id & self._RTR else 0) \
            | (FLAG_ERROR if can_id & self._ERR else 0)
        if len(raw) == 72:
            kind |= FLAG_FD | (FLAG_BRS if fd_flags & 1 else 0)
        return can_id & (0x1FFFFFFF if ext else 0x7FF), raw[8:8 + n], kind

    def close(self) -> None:
        self.sock.close()


class DatagramPacker:
    """python-can's ``udp_multicast`` datagram of a classic data frame (a msgpack map with the keys
    of :func:`can.interfaces.udp_multicast.utils.pack_message`), from a template per frame id and
    length: only the send time (a float64) and the data change between two frames of a message,
    and packing the map for every frame cost ~5 us of a send's ~12 here.

    :meth:`parse` reads a datagram laid out by such a template (any sender using this class, the
    bench's own nodes) without unpacking the map, once :meth:`learn` has seen its message: a
    datagram byte for byte a template around its send time and data can mean nothing else.
    """

    def __init__(self) -> None:
        import msgpack

        self._pack = msgpack.packb
        self._time = struct.Struct(">d").pack
        self._templates: dict[tuple[int, int], tuple[bytes, bytes]] = {}
        #: the bytes between a learnt template's send time and data -> its frame id
        self._known: dict[bytes, int] = {}
        self._head = self._template(0, 0)[0]  # the same for every frame: the map, the key, the type

    def _template(self, frame_id: int, dlc: int) -> tuple[bytes, bytes]:
        whole = self._pack({"timestamp": 0.0, "arbitration_id": frame_id, "is_extended_id": False,
                            "is_remote_frame": False, "is_error_frame": False, "channel": None, "dlc": dlc,
                            "is_fd": False, "bitrate_switch": False, "error_state_indicator": False,
                            "data": bytes(dlc)}, use_bin_type=True)
        at = whole.index(b"\xa9timestamp\xcb") + 11  # the float64 after the key and its type byte
        t = self._templates[(frame_id, dlc)] = (whole[:at], whole[at + 8:len(whole) - dlc])
        return t

    def __call__(self, frame_id: int, data: bytes, timestamp: float) -> bytes:
        t = self._templates.get((frame_id, len(data)))
        if t is None:
            t = self._template(frame_id, len(data))
        return t[0] + self._time(timestamp) + t[1] + data

    def learn(self, frame_id: int, dlc: int) -> None:
        """Let :meth:`parse` read classic frames ``frame_id`` of ``dlc`` bytes laid out by a template."""
        t = self._templates.get((frame_id, dlc)) or self._template(frame_id, dlc)
        self._known[t[1]] = frame_id

    def parse(self, raw: bytes) -> tuple[int, bytes] | None:
        """``(frame id, data)`` of a datagram laid out by a learnt template, else None."""
        head = self._head
        h = len(head)
        if raw[:h] != head:
            return None
        n = len(raw)
        # the map's last entry is the data: bin 8 (0xc4), its length, its bytes
        for dlc in range(min(8, n - h - 10), -1, -1):
            if raw[n - dlc - 1] == dlc and raw[n - dlc - 2] == 0xC4:
                fid = self._known.get(raw[h + 8:n - dlc])
                if fid is not None:
                    return fid, raw[n - dlc:]
        return None


#: classic BPF: a socket filter dropping UDP datagrams from one source port (``k`` of the second
#: instruction); a UDP socket's filter sees the datagram from its UDP header on
_DROP_PORT = ((0x28, 0, 0, 0),            # ldh [0]: the source port
              (0x15, 0, 1, 0),            # jeq #port: next, else skip one
              (0x06, 0, 0, 0),            # ret #0: drop
              (0x06, 0, 0, 0xFFFF))       # ret #65535: keep the whole datagram
_SO_ATTACH_FILTER, _SO_DETACH_FILTER = 26, 27


def _own_sender(rx, dest):
    """A socket of its own for a link's sends, and the receive socket ``rx`` told by a filter to
    drop what it sends: the group then no longer loops the link's own datagrams back to it (they
    cost a receive call and a lookup each), while every other member still gets them. None where
    that cannot be set up (IPv6 groups, a kernel without socket filters): the link then sends on
    ``rx`` and recognises its echoes instead."""
    import ctypes
    import socket

    if rx.family != socket.AF_INET:
        return None
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL,
                      rx.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL))
        tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        tx.bind(("", 0))
        tx.connect(dest[:2])
        port = tx.getsockname()[1]
        prog = [(c, jt, jf, port if i == 1 else k) for i, (c, jt, jf, k) in enumerate(_DROP_PORT)]
        code = ctypes.create_string_buffer(b"".join(struct.pack("HBBI", *ins) for ins in prog))
        rx.setsockopt(socket.SOL_SOCKET, _SO_ATTACH_FILTER, struct.pack("HL", len(prog), ctypes.addressof(code)))
    except OSError:
        tx.close()
        return None
    return tx


class _UdpMulticastLink:
    """python-can's ``udp_multicast``: its socket (a duplicate of the descriptor) and its wire
    format (one msgpack map per frame, :func:`can.interfaces.udp_multicast.utils.pack_message`'s
    keys), non-blocking reads. The group loops every datagram back to its sender's socket too:
    the link sends from a socket of its own whose datagrams a filter on the bus's socket drops
    (:func:`_own_sender`; ``own_sender=False``, or where no filter can be set, it sends on the
    bus's socket and reports a datagram byte for byte one it sent, each carrying its send time,
    as :data:`ECHO`, unparsed). A datagram that is not a frame is counted in ``malformed``."""

    def __init__(self, bus, *, own_sender: bool = True) -> None:
        import collections
        import socket

        import msgpack

        group, port = bus._multicast._send_destination[:2]
        family = socket.AF_INET6 if ":" in group else socket.AF_INET
        self.sock = socket.fromfd(bus.fileno(), family, socket.SOCK_DGRAM)
        self._dest = bus._multicast._send_destination
        self._max = bus._multicast.max_buffer
        self._dontwait = socket.MSG_DONTWAIT
        self._datagram = DatagramPacker()
        self._tx = _own_sender(self.sock, self._dest) if own_sender else None
        if self._tx is not None:
            self.send = self._send_own
        self._unpack = msgpack.unpackb
        self._sent: dict[bytes, int] = {}
        self._order: collections.deque = collections.deque()
        self._keep = 4096
        self.malformed = 0

    def _send_own(self, frame_id: int, data: bytes) -> int:
        """:meth:`send` from the link's own socket (no echo to keep track of)."""
        try:
            self._tx.send(self._datagram(frame_id, data, time.time()))
        except OSError as err:
            import can

            raise can.CanOperationError(f"failed to send via socket: {err}") from err
        return 0

    def send(self, frame_id: int, data: bytes) -> int:
        raw = self._datagram(frame_id, data, time.time())
        try:
            self.sock.sendto(raw, self._dest)
        except OSError as err:
            import can

            raise can.CanOperationError(f"failed to send via socket: {err}") from err
        sent = self._sent
        sent[raw] = sent.get(raw, 0) + 1
        order = self._order
        order.append(raw)
        if len(order) > self._keep:
            old = order.popleft()
            c = sent.get(old, 0) - 1
            if c > 0:
                sent[old] = c
            else:
                sent.pop(old, None)
        return 0

    def recv(self):
        sent = self._sent
        while True:
            try:
                raw = self.sock.recv(self._max, self._dontwait)
            except BlockingIOError:
                return None
            c = sent.get(raw)
            if c is not None:
                if c > 1:
                    sent[raw] = c - 1
                else:
                    del sent[raw]
                return ECHO
            known = self._datagram.parse(raw)
            if known is not None:
                return known[0], known[1], 0
            try:
                d = self._unpack(raw, raw=False)
                fid = int(d["arbitration_id"])
                data = bytes(d["data"])
                kind = (FLAG_EXTENDED if d.get("is_extended_id") else 0) | (FLAG_ERROR if d.get("is_error_frame") else 0) \
                    | (FLAG_REMOTE if d.get("is_remote_frame") else 0) \
                    | ((FLAG_FD | (FLAG_BRS if d.get("bitrate_switch") else 0)) if d.get("is_fd") else 0)
            except Exception:
                self.malformed += 1
                continue
            if not kind and 0 <= fid <= 0x7FF and len(data) <= 8:
                # the next frame of this message from a sender using the same layout: no unpacking
                self._datagram.learn(fid, len(data))
            return fid, data, kind

    def close(self) -> None:
        if self._tx is not None:
            import socket

            self._tx.close()
            try:  # the bus's socket outlives the link: its filter must not drop a later owner of the port
                self.sock.setsockopt(socket.SOL_SOCKET, _SO_DETACH_FILTER, 0)
            except OSError:
                pass
        self.sock.close()


def raw_link(bus):
    """A link on ``bus``'s own socket for SocketCAN and udp_multicast; None for other interfaces
    (or a python-can whose bus does not expose what the link needs)."""
    kind = type(bus).__name__
    try:
        if kind == "SocketcanBus":
            return _SocketcanLink(bus)
        if kind == "UdpMulticastBus":
            return _UdpMulticastLink(bus)
    except (AttributeError, ImportError, OSError):
        pass  # another python-can layout: its own methods still work
    return None


def link_for(bus, local_bus_type):
    """The fastest link this module has for ``bus``'s interface (python-can's own methods for the
    others)."""
    if isinstance(bus, local_bus_type):
        return _LocalLink(bus)
    return raw_link(bus) or _MessageLink(bus)
