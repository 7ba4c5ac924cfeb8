"""Logging off the hot loop: a send-side frame recorder and a log writer in its own process.

The bench's nodes record every frame they send (and, for nodes outside the process, a tap records
what it receives) into :class:`FrameRecorder`: one ``struct.pack_into`` into a preallocated block
per frame, stamped with the tick the frame was **sent** in and that tick's log time, plus the wall
time of the send. Node diagnostics and events go into the same recorder as plain tuples. Nothing
on that path takes a lock, writes a file or formats JSON.

Full blocks (or blocks older than ``handoff_s`` of wall time, so a killed run loses little) are
handed to :class:`LogWriterProcess`: a sender thread pickles them into the pipe of a child process
(``python -m vsis_hil.mcaplog.recorder``) that owns the MCAP file. The child writes every frame
raw (``/can/<bus>/raw``, in send order) and decoded (``/can/<bus>/<Message>``, DBC-named as
:mod:`vsis_hil.mcaplog.decoded` describes; the signals of all frames of one message id in a block are
unpacked at once with numpy), plus the diagnostics and
events, through :class:`~vsis_hil.mcaplog.writer.McapLogger`, so the file is the same ordinary
bench log every reader knows. The writer runs on the other CPU core; it never holds the
interpreter lock of the process that runs the nodes.

Bounded and honest
    A recorder made with ``max_blocks`` (real-time runs) never allocates past that many blocks in
    flight: when the writer falls behind, frames are counted as dropped, per bus, and the log's
    ``logger_stats`` status and the bench summary say so. Lock-step and offline recorders are
    lossless: the run waits for the writer instead.

Crash safety
    The child closes the file when its input ends, whatever the reason (the bench process was
    killed: status ``interrupted``); it ignores SIGINT so a Ctrl-C in the terminal cannot cut the
    file short. If the child itself is killed, the reader recovers every chunk it had closed
    (one second of wall time at most, as before), less the records still in the parent's blocks.
"""

from __future__ import annotations

import os
import pickle
import queue
import signal
import struct
import subprocess
import sys
import threading
import time
from typing import Any, Iterable, Mapping, Sequence

import can
import numpy as np

from vsis_hil.mcaplog.child import WriterChild
from vsis_hil.mcaplog.decoded import decode_tables

__all__ = ["FrameRecorder", "LogWriterProcess", "WriterChild", "BusTap", "RECORD", "FLAG_EXTENDED", "FLAG_FD", "FLAG_BRS",
           "FLAG_ERROR", "FLAG_REMOTE", "FLAG_RX", "decode_tables"]

#: one recorded frame: tick, log time ns, wall time ns, frame id, bus index, flags, dlc, pad, data
RECORD = struct.Struct("<qqqIBBBx64s")
_DTYPE = np.dtype([("tick", "<i8"), ("log_ns", "<i8"), ("wall_ns", "<i8"), ("id", "<u4"), ("bus", "u1"),
                   ("flags", "u1"), ("dlc", "u1"), ("pad", "u1"), ("data", "u1", (64,))])
assert _DTYPE.itemsize == RECORD.size

FLAG_EXTENDED = 1
FLAG_FD = 2
FLAG_BRS = 4
FLAG_ERROR = 8
FLAG_REMOTE = 16
FLAG_RX = 32  #: received by a tap (a node outside this process sent it), not sent here

_BLOCK_FRAMES = 8192
_RECORD_BYTES = RECORD.size


#: a recorder's record of many rows of one topic (:meth:`FrameRecorder.record_rows`)
ROWS_TOPIC = "__rows__"


class FrameRecorder:
    """Append frames and records of one thread to preallocated blocks; hand full blocks on.

    Parameters
    ----------
    sink : callable
        ``sink(block, n_frames, records)``, called from the recording thread when a block is
        handed on; must not block (a queue put).
    buses : sequence of str
        Bus names; frames are recorded with the bus's index in this sequence.
    pool : callable
        ``pool() -> bytearray or None``: a free block, or None when none is free.
    max_blocks : int or None
        Blocks this recorder may take beyond the pool's free ones; None: unbounded (lossless).
    handoff_s : float
        Hand a block on when its first record is older than this (wall time, s).
    """

    __slots__ = ("_sink", "bus_index", "buses", "_pool", "_block", "_n", "_cap", "_records",
                 "dropped", "recorded", "_extra", "_max_extra", "_opened", "handoff_s", "_pack", "_since",
                 "_view", "_view_of", "tee")

    def __init__(self, sink, buses: Sequence[str], pool, *, max_blocks: int | None = None,
                 handoff_s: float = 0.25) -> None:
        self._sink = sink
        self.buses = tuple(buses)
        self.bus_index = {b: i for i, b in enumerate(self.buses)}
        self._pool = pool
        self._cap = _BLOCK_FRAMES
        self._extra = 0
        self._max_extra = max_blocks
        self._block = self._new_block()
        self._n = 0
        self._records: list = []
        self.dropped = [0] * len(self.buses)
        self.recorded = [0] * len(self.buses)
        self._opened = None
        self.handoff_s = handoff_s
        self._pack = RECORD.pack_into
        self._since = 0
        #: :meth:`reserve`'s byte view of the current block, and the block it views
        self._view = None
        self._view_of = None
        #: ``tee(block, n)``: shown each block's frames before it is handed on (it may copy rows)
        self.tee = None

    def _new_block(self) -> bytearray | None:
        block = self._pool()
        if block is not None:
            return block
        if self._max_extra is not None:
            if self._extra >= self._max_extra:
                return None
            self._extra += 1
        return bytearray(_BLOCK_FRAMES * RECORD.size)

    def frame(self, bus: int, frame_id: int, data, tick: int, log_ns: int, flags: int = 0) -> None:
        """Record one frame of bus index ``bus``, sent (or seen) at ``tick``, log time ``log_ns``."""
        block = self._block
        if block is None:  # the writer is behind and the recorder is bounded: count, never block
            block = self._block = self._new_block()
            if block is None:
                self.dropped[bus] += 1
                return
        n = self._n
        self._pack(block, n * _RECORD_BYTES, tick, log_ns, time.time_ns(), frame_id, bus, flags, len(data), data)
        self.recorded[bus] += 1
        n += 1
        self._n = n
        if n == 1:
            self._opened = time.monotonic()
        if n >= self._cap:
            self.handoff()

    def reserve(self, k: int) -> tuple[np.ndarray, int] | None:
        """Room for ``k`` frames written by the caller (a compiled sender writes whole records):
        the block as bytes and the first record index, after which the caller calls
        :meth:`commit`; None when the writer is behind and the recorder is bounded (the caller
        counts the frames with :meth:`drop`). ``k`` is at most a block's capacity."""
        if self._block is not None and self._n + k > self._cap:
            self.handoff()
        block = self._block
        if block is None:
            block = self._block = self._new_block()
            if block is None:
                return None
        if self._view_of is not block:
            self._view, self._view_of = np.frombuffer(block, dtype=np.uint8), block
        return self._view, self._n

    def commit(self, k: int, by_bus: Sequence[int]) -> None:
        """``k`` frames written after :meth:`reserve`, ``by_bus[i]`` of them on bus ``i``."""
        for i, c in enumerate(by_bus):
            self.recorded[i] += c
        n = self._n + k
        self._n = n
        if n and self._opened is None:
            self._opened = time.monotonic()
        if n >= self._cap:
            self.handoff()

    def drop(self, by_bus: Sequence[int]) -> None:
        """Frames that found no room (see :meth:`reserve`), counted per bus."""
        for i, c in enumerate(by_bus):
            self.dropped[i] += c

    def record(self, topic: str, data: Mapping[str, Any], log_ns: int) -> None:
        """A diagnostics record (``/diag/...``) or an event (``/events/<node>``, field ``event``)."""
        self._records.append((topic, data, log_ns))
        if self._opened is None:
            self._opened = time.monotonic()

    def record_rows(self, topic: str, names: Sequence[str], times_ns, table, int_fields: Sequence[str] = ()) -> None:
        """Many diagnostics records of one topic (:meth:`McapLogger.log_rows`): row ``i`` of
        ``table`` (copied), fields ``names``, at ``times_ns[i]``."""
        self._records.append((ROWS_TOPIC, (topic, list(names), np.array(table), tuple(int_fields)),
                              np.array(times_ns, dtype=np.int64)))
        if self._opened is None:
            self._opened = time.monotonic()

    def poll(self) -> None:
        """Hand the block on if it has been open longer than ``handoff_s``; cheap, call every tick."""
        self._since += 1
        if self._since < 32:
            return
        self._since = 0
        if self._opened is not None and time.monotonic() - self._opened >= self.handoff_s:
            self.handoff()

    def handoff(self) -> None:
        """Hand the frames and records so far to the writer."""
        if self._n == 0 and not self._records:
            return
        block, n, records = self._block, self._n, self._records
        self._records = []
        self._n = 0
        self._opened = None
        self._block = self._new_block() if n else block
        if n:
            if self.tee is not None:
                self.tee(block, n)
            self._sink(block, n, records)
        else:
            self._sink(None, 0, records)

    @property
    def dropped_by_bus(self) -> dict[str, int]:
        return {b: self.dropped[i] for i, b in enumerate(self.buses) if self.dropped[i]}


class LogWriterProcess:
    """The run's MCAP file, written by a child process fed with recorder blocks.

    Parameters
    ----------
    path : path of the MCAP file.
    buses : bus names (the recorders' bus indices).
    tables : :func:`decode_tables` of the protocol (frames of other ids are logged raw only).
    logger_kwargs : keyword arguments of :class:`~vsis_hil.mcaplog.writer.McapLogger`
        (``config``, ``metadata``, ``chunk_seconds``, ...); must pickle.
    max_blocks : per recorder, see :class:`FrameRecorder` (None: lossless).
    live : a listening socket (:func:`vsis_hil.mcaplog.live.bind_live`), or None: the child serves
        the log live from it (:class:`~vsis_hil.mcaplog.live.LiveServer`, threads of the child, so
        the recording threads do no work for a viewer); this process closes its copy.
    child : a :class:`WriterChild` started earlier (with the ``live`` socket, if any), or None:
        start one now.
    """

    def __init__(self, path, buses: Sequence[str], tables: Mapping, *, logger_kwargs: Mapping | None = None,
                 max_blocks: int | None = None, handoff_s: float = 0.25, live=None,
                 child: WriterChild | None = None) -> None:
        self.path = os.fspath(path)
        self.buses = tuple(buses)
        self.max_blocks = max_blocks
        self.handoff_s = handoff_s
        self._free: list[bytearray] = []
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._recorders: list[FrameRecorder] = []
        self._closed = False
        self.result: dict | None = None
        self._error: BaseException | None = None
        if child is None:
            child = WriterChild(live)
        elif live is not None:
            raise ValueError("the live socket goes to the WriterChild when one is given")
        live_fd = child.live_fd
        self._proc = child.proc
        try:
            pickle.dump(("open", self.path, self.buses, dict(tables), dict(logger_kwargs or {}), live_fd),
                        self._proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
            self._proc.stdin.flush()
        except BaseException:
            self._proc.kill()
            raise
        self._sender = threading.Thread(target=self._send_loop, name="mcaplog-sender", daemon=True)
        self._sender.start()

    # -- recording side ------------------------------------------------------------------------------
    def recorder(self) -> FrameRecorder:
        """A recorder for one thread (each recording thread needs its own)."""
        rec = FrameRecorder(self._put, self.buses, self._take_free, max_blocks=self.max_blocks,
                            handoff_s=self.handoff_s)
        self._recorders.append(rec)
        return rec

    def _take_free(self) -> bytearray | None:
        try:
            return self._free.pop()  # list.pop is atomic under the interpreter lock
        except IndexError:
            return None

    def _put(self, block, n, records) -> None:
        self._queue.put((block, n, records))

    def _send_loop(self) -> None:
        out = self._proc.stdin
        try:
            while True:
                item = self._queue.get()
                if item is None:
                    return
                block, n, records = item
                data = bytes(memoryview(block)[: n * RECORD.size]) if block is not None else b""
                if block is not None:
                    self._free.append(block)
                pickle.dump(("block", data, n, records), out, protocol=pickle.HIGHEST_PROTOCOL)
                out.flush()  # whole blocks at once: the file, and a live view, are at most a handoff behind
        except BaseException as err:  # reported by close(); later blocks are recycled unsent
            self._error = err
            while True:
                item = self._queue.get()
                if item is None:
                    return
                if item[0] is not None:
                    self._free.append(item[0])

    def add_metadata(self, name: str, record: Mapping[str, Any]) -> None:
        self._queue.put((None, 0, [("__metadata__", {"name": name, "record": dict(record)}, 0)]))

    # -- end -----------------------------------------------------------------------------------------
    def dropped(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for r in self._recorders:
            for b, n in r.dropped_by_bus.items():
                out[b] = out.get(b, 0) + n
        return out

    def recorded(self) -> dict[str, int]:
        out = {b: 0 for b in self.buses}
        for r in self._recorders:
            for i, b in enumerate(self.buses):
                out[b] += r.recorded[i]
        return out

    def close(self, status: str = "ok", timeout_s: float = 300.0) -> dict:
        """Hand on what the recorders hold, let the writer finish the file; the writer's stats.

        ``status`` goes into the file's ``logger_stats``; frames dropped make it ``frames dropped``
        whatever was asked.
        """
        if self._closed:
            return self.result or {}
        self._closed = True
        for r in self._recorders:
            r.handoff()
        dropped = self.dropped()
        if dropped:
            status = f"frames dropped: {sum(dropped.values())} ({', '.join(f'{b} {n}' for b, n in dropped.items())})" \
                + ("" if status == "ok" else f"; {status}")
        self._queue.put(None)
        self._sender.join(timeout_s)
        result: dict = {}
        # a writer that neither answers nor exits within timeout_s is killed: close() always returns
        hung = threading.Event()

        def kill_hung() -> None:
            if self._proc.poll() is None:
                hung.set()
                self._proc.kill()

        watchdog = threading.Timer(timeout_s, kill_hung)
        watchdog.daemon = True
        watchdog.start()
        try:
            if self._error is None:
                pickle.dump(("close", status, {"dropped_frames": dropped, "recorded_frames": self.recorded()}),
                            self._proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
            self._proc.stdin.close()
            result = pickle.load(self._proc.stdout)
        except (EOFError, OSError, pickle.UnpicklingError) as err:
            self._error = self._error or err
        finally:
            try:
                self._proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                hung.set()
                self._proc.kill()
                self._proc.wait()
            watchdog.cancel()
        self.result = result
        if self._error is not None or self._proc.returncode != 0:
            from vsis_hil.errors import VsisError

            why = result.get("status", "") if isinstance(result, dict) else ""
            if hung.is_set():
                why = f"no answer within {timeout_s:g} s, killed"
            raise VsisError(f"writing {self.path} failed (writer exit {self._proc.returncode})"
                            + (f": {why}" if why else "")) from self._error
        return result

    def abort(self) -> None:
        """End without waiting (an error path): the child still closes what it has."""
        if self._closed:
            return
        self._closed = True
        self._queue.put(None)
        try:
            self._proc.stdin.close()
        except OSError:
            pass


class BusTap:
    """A python-can Listener recording the frames it receives on one bus (``is_rx`` set).

    For frames this process does not send itself: a node in another process or a real device.
    Lock-step: each frame is stamped with the tick of the last ``Clock`` frame seen on the bus
    (a node sends tick ``k``'s frames after ``Clock(k)`` and before ``Clock(k+1)``, so this is the
    tick it sent them in), log time ``t0_ns + tick * dt``. Real time: the receive time.

    Parameters
    ----------
    recorder : the tap's own :class:`FrameRecorder` (the listener runs on the notifier's thread).
    bus : bus name.
    ids : frame ids to record (None: all).
    lockstep, t0_ns, dt_ns : the lock-step clock, as above.
    clock_id : the ``Clock`` frame's id (:attr:`vsis_hil.protocol.contract.Contract.clock_id`; no default, so
        that the id is the DBC's, never a copy).
    """

    def __init__(self, recorder: FrameRecorder, bus: str, *, ids: Iterable[int] | None = None, lockstep: bool,
                 t0_ns: int, dt_ns: int, clock_id: int, stop_tick: int = 0xFFFFFFFF) -> None:
        self.recorder = recorder
        self.bus_i = recorder.bus_index[bus]
        self.ids = None if ids is None else frozenset(ids)
        self.lockstep = lockstep
        self.t0_ns = t0_ns
        self.dt_ns = dt_ns
        self.clock_id = clock_id
        self.stop_tick = stop_tick
        self.tick = 0
        self.stopped = threading.Event()
        self.listener = _TapListener(self)

    def on_frame(self, msg) -> None:
        fid = msg.arbitration_id
        if self.lockstep and fid == self.clock_id and not msg.is_error_frame and not msg.is_extended_id \
                and len(msg.data) >= 4:
            tick = int.from_bytes(bytes(msg.data[:4]), "little")
            if tick == self.stop_tick:
                self.tick += 1
                if self.ids is None or fid in self.ids:
                    self._record(msg)
                self.stopped.set()
                return
            self.tick = tick
        if self.ids is None or fid in self.ids:
            self._record(msg)

    def _record(self, msg) -> None:
        flags = FLAG_RX | (FLAG_EXTENDED if msg.is_extended_id else 0) | (FLAG_FD if msg.is_fd else 0) \
            | (FLAG_BRS if msg.bitrate_switch else 0) | (FLAG_ERROR if msg.is_error_frame else 0) \
            | (FLAG_REMOTE if msg.is_remote_frame else 0)
        t = self.t0_ns + self.tick * self.dt_ns if self.lockstep else time.time_ns()
        self.recorder.frame(self.bus_i, msg.arbitration_id, bytes(msg.data), self.tick, t, flags)
        self.recorder.poll()


class _TapListener(can.Listener):
    def __init__(self, tap: BusTap) -> None:
        self.tap = tap

    def on_message_received(self, msg) -> None:
        self.tap.on_frame(msg)



# -- the child process ---------------------------------------------------------------------------------

def _raw_template(flags: int) -> str:
    tf = ("false", "true")
    return ('{"id":%d,"is_extended":' + tf[bool(flags & FLAG_EXTENDED)] + ',"dlc":%d,"data":"%s","is_fd":'
            + tf[bool(flags & FLAG_FD)] + ',"is_error_frame":' + tf[bool(flags & FLAG_ERROR)]
            + ',"is_remote":' + tf[bool(flags & FLAG_REMOTE)] + ',"bitrate_switch":' + tf[bool(flags & FLAG_BRS)]
            + ',"is_rx":' + tf[bool(flags & FLAG_RX)] + ',"timestamp_s":%r}')


class _BlockWriter:
    """Turns recorder blocks into MCAP records (runs in the child)."""

    def __init__(self, log, buses, tables) -> None:
        self.log = log
        self.buses = buses
        self.tables = tables
        self.templates: dict[int, str] = {}
        self.decoded_templates: dict[tuple[str, int], tuple[str, tuple]] = {}
        self.undecodable: dict[str, int] = {}
        #: raw frames written, per bus and frame id
        self.counts: dict[tuple[int, int], int] = {}

    def frames_by_message(self) -> dict[str, dict[str, int]]:
        """Raw frames written per bus and message name (``0x...`` for ids not in the DBC)."""
        out: dict[str, dict[str, int]] = {}
        for (bi, fid), n in sorted(self.counts.items()):
            b = self.buses[bi]
            entry = self.tables.get(b, {}).get(fid)
            out.setdefault(b, {})[entry[0] if entry else f"0x{fid:X}"] = n
        return out

    def write(self, data: bytes, n: int, records) -> None:
        if n:
            self._frames(np.frombuffer(data, dtype=_DTYPE, count=n))
        for topic, rec, t in records:
            if topic == ROWS_TOPIC:
                self.log.log_rows(rec[0], rec[1], t, rec[2], int_fields=rec[3])
            elif topic == "__metadata__":
                self.log.add_metadata(rec["name"], rec["record"])
            elif topic.startswith("/events/"):
                fields = dict(rec)
                name = fields.pop("event", "event")
                self.log.event(topic[len("/events/"):], name, log_time_ns=int(t), **fields)
            else:
                self.log.log(topic, rec, int(t))

    def _frames(self, a: np.ndarray) -> None:
        n = a.size
        ids = a["id"].tolist()
        flags = a["flags"].tolist()
        dlc = a["dlc"].tolist()
        log_ns = a["log_ns"].tolist()
        wall_s = (a["wall_ns"] / 1e9).tolist()
        hexes = a["data"].tobytes().hex()
        raws = []
        templates = self.templates
        for i in range(n):
            f = flags[i]
            tmpl = templates.get(f)
            if tmpl is None:
                tmpl = templates[f] = _raw_template(f)
            d = dlc[i]
            raws.append((tmpl % (ids[i], d, hexes[i * 128: i * 128 + 2 * d], wall_s[i])).encode())
        # raw records of each bus in send order
        bus_arr = a["bus"]
        for bi, b in enumerate(self.buses):
            sel = np.flatnonzero(bus_arr == bi)
            if sel.size == 0:
                continue
            self.log.write_raw(b, [log_ns[i] for i in sel.tolist()], [raws[i] for i in sel.tolist()])
        # decoded records, one message id at a time
        keys = a["bus"].astype(np.int64) << 32 | a["id"].astype(np.int64)
        good = (a["flags"] & (FLAG_ERROR | FLAG_REMOTE)) == 0
        uniq, counts = np.unique(keys, return_counts=True)
        for key, cnt in zip(uniq.tolist(), counts.tolist()):
            bi, fid = key >> 32, key & 0xFFFFFFFF
            self.counts[(bi, fid)] = self.counts.get((bi, fid), 0) + cnt
            b = self.buses[bi]
            sel_mask = keys == key
            entry = self.tables.get(b, {}).get(fid)
            rows = np.flatnonzero(sel_mask & good & (a["dlc"] == (entry[1] if entry else -1)))
            bad = int(sel_mask.sum()) - rows.size
            if bad:
                self.undecodable[b] = self.undecodable.get(b, 0) + bad
                first_bad = int(np.flatnonzero(sel_mask & ~(good & (a["dlc"] == (entry[1] if entry else -1))))[0])
                self.log.note_undecodable(b, fid, bad, "not in the DBC of this bus" if entry is None
                                          else f"not a {entry[0]} frame (dlc {entry[1]})",
                                          log_time_ns=log_ns[first_bad])
            if rows.size == 0:
                continue
            name, dlcn, sigs, schema = entry
            cols = _unpack(a["data"][rows], dlcn, sigs)
            tmpl = self.decoded_templates.get((b, fid))
            if tmpl is None:
                tmpl = ("{" + ",".join(f'"{s[0]}":%r' for s in sigs) + "}", tuple(s[0] for s in sigs))
                self.decoded_templates[(b, fid)] = tmpl
            fmt, names = tmpl
            payloads = [(fmt % row).encode() for row in zip(*cols)] if sigs else [b"{}"] * rows.size
            first = dict(zip(names, (c[0] for c in cols)))
            self.log.write_decoded(b, name, [log_ns[i] for i in rows.tolist()], payloads, first, schema=schema)


def _unpack(data: np.ndarray, dlc: int, sigs) -> list[list]:
    """Columns of physical values (lists, ints for integer signals) of the frames in ``data``."""
    raw8 = np.zeros((data.shape[0], 8), dtype=np.uint8)
    raw8[:, :min(dlc, 8)] = data[:, :min(dlc, 8)]
    word = raw8.view("<u8")[:, 0]
    cols = []
    for _name, start, length, signed, scale, offset, as_int in sigs:
        v = (word >> np.uint64(start)) & np.uint64((1 << length) - 1)
        v = v.astype(np.int64)
        if signed:
            v = np.where(v & (1 << (length - 1)), v - (1 << length), v)
        if as_int:
            cols.append(v.tolist())
        else:
            cols.append((v.astype(np.float64) * scale + offset).tolist())
    return cols


def _child_main() -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from vsis_hil.mcaplog.writer import McapLogger

    inp = sys.stdin.buffer
    out = sys.stdout.buffer
    head = pickle.load(inp)
    _, path, buses, tables, kwargs, live_fd = head
    server = None
    if live_fd is not None:
        import socket

        from vsis_hil.mcaplog.live import LiveServer

        server = LiveServer(socket.socket(fileno=live_fd))
        kwargs = {**kwargs, "live": server}
    log = McapLogger(path, **kwargs)
    writer = _BlockWriter(log, buses, tables)
    status = "interrupted: the bench process ended without closing the log"
    extra: dict = {}
    failed = False
    try:
        while True:
            try:
                item = pickle.load(inp)
            except (EOFError, pickle.UnpicklingError):  # the bench process died, perhaps mid-write
                break
            if item[0] == "block":
                try:
                    writer.write(item[1], item[2], item[3])
                except Exception as err:  # the file is finished with the cause; the parent sees it at close
                    status = f"writer error: {type(err).__name__}: {err}"
                    failed = True
                    break
            elif item[0] == "close":
                status, extra = item[1], item[2]
                break
    finally:
        extra = {**extra, "frames_by_message": writer.frames_by_message()}
        if server is not None:
            extra["live"] = server.close()
        stats = log.stats
        log.close(status, extra=extra)
    pickle.dump({**stats, **extra, "status": status}, out)
    out.flush()
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(_child_main())
