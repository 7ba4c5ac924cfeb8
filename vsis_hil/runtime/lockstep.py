"""The lock-step scheduler: a clock frame per tick, and every node steps once per clock frame.

The clock node sends ``Clock(k)`` on every bus once every node has acknowledged tick ``k-1``
(``ClockAck`` on every bus it is attached to) and the clock has received every frame the
acknowledgements announce (``ClockAck.Frames``: what the node sent on that bus in the tick). A node
processes tick ``k`` after it has read ``Clock(k)`` on each of its buses, consuming only the frames
that came before it on that bus; frames after it belong to tick ``k``'s senders and wait for the
next tick. Every receiver on a host gets a frame in the same delivery pass, so once the clock holds
all of tick ``k-1``'s frames, every node holds them before ``Clock(k)``: every node sees exactly what
it would see offline, the run is deterministic whatever the scheduling. The count is what makes this
hold on loopback multicast and vcan, where the kernel may deliver a frame after a later frame of
another sender (or of the same sender after it moved to another CPU); on the in-process buses
(``virtual``, ``vsis_local``) a send delivers to every receiver before it returns, and the clock
skips the count. A frame lost on the way stops the run with an error naming the bus and the tick.

- :class:`ClockNode` is the clock; :func:`run_node` runs one bus runner against it (one thread or
  process per node), :func:`run_threads` a set of bus runners on threads of this process with the
  clock on the calling thread;
- :class:`LockstepExecutive` runs the clock and every runner on one thread, taking turns: the same
  frames on the same buses, without the thread switches.

The schedulers drive a :class:`~vsis_hil.runtime.busrunner.BusRunner` through its lock-step
interface: ``heartbeat``, ``read_clock`` / ``read_clocks``, ``lockstep_reset``, ``lockstep_step``,
``discard_pending``, ``finish_summary``.
"""

from __future__ import annotations

import threading
import time
from typing import Callable, Mapping, Sequence

from vsis_hil.errors import NodeError
from vsis_hil.nodes.base import TICK_S, send_schedule
from vsis_hil.protocol.buses import send_frame, set_receive_filters
from vsis_hil.protocol.codec import TxChannel
from vsis_hil.protocol.dbc import Protocol

__all__ = ["STOP_TICK", "ClockNode", "LockstepExecutive", "TickTally", "delivers_in_send", "run_node", "run_threads",
           "start_up_heartbeat", "NodeThreads"]

#: the clock frame's tick that ends a run
STOP_TICK = 0xFFFFFFFF


def delivers_in_send(bus) -> bool:
    """Whether a send on ``bus`` has reached every receiver when it returns (python-can's
    ``virtual`` bus and ``vsis_local``, in one process): there the lock-step clock need not count
    the frames its acknowledgements announce."""
    import can
    from can.interfaces.virtual import VirtualBus

    from vsis_hil.protocol.localbus import LocalBus

    return isinstance(bus, (VirtualBus, LocalBus)) if isinstance(bus, can.BusABC) else False


def start_up_heartbeat(protocol: Protocol, bus: str, frame_id: int, data) -> bool:
    """A ``WAITING`` heartbeat: a node announcing itself before its first clock frame, which may
    cross ``Clock(0)`` on the bus; no acknowledgement announces it."""
    contract = protocol.contract
    codec = protocol.bus(bus).by_id.get(frame_id)
    return codec is not None and frame_id in contract.heartbeat_nodes and len(data) == codec.dlc \
        and codec.decode(data).get("node_state") == contract.NodeState.WAITING


class TickTally:
    """One lock-step tick on one bus, as its clock sees it: the nodes that still owe their
    ``ClockAck``, and (when ``count``) the frames their acknowledgements announce against the
    frames that arrived. :attr:`done` once every node acknowledged and every announced frame came."""

    __slots__ = ("protocol", "bus", "tick", "pending", "count", "announced", "received", "rejected", "_ack",
                 "_ack_id", "_clock_ids")

    def __init__(self, protocol: Protocol, bus: str, tick: int, expected, count: bool) -> None:
        self.protocol = protocol
        self.bus = bus
        self.tick = tick
        self.pending = set(expected)
        self.count = count
        self.announced = 0
        self.received = 0
        self.rejected = 0
        self._ack = protocol.message("ClockAck", bus)
        contract = protocol.contract
        self._ack_id = contract.clock_ack_id
        # the clock's own frames (Clock, Heartbeat_CLOCK): never one of a tick's counted frames
        hb = contract.heartbeat_ids.get("CLOCK")
        self._clock_ids = (contract.clock_id,) if hb is None else (contract.clock_id, hb)
        if self._ack.fields != ("node_id", "tick", "frames"):
            raise ValueError(f"ClockAck: expected the signals NodeId, Tick, Frames, got {self._ack.fields}")

    @property
    def done(self) -> bool:
        return not self.pending and self.received >= self.announced

    def take(self, msg) -> bool:
        """Account for a received frame; True when it was an acknowledgement. A frame in a format
        no DBC message has (29-bit id, CAN FD, remote request) counts in :attr:`rejected`."""
        if msg.is_error_frame:
            return False
        if msg.is_extended_id or msg.is_fd or msg.is_remote_frame:
            self.rejected += 1
            return False
        return self.take_data(msg.arbitration_id, msg.data)

    def take_data(self, frame_id: int, data) -> bool:
        """:meth:`take` for a classic data frame given by its id and bytes. An acknowledgement of
        the wrong length counts in :attr:`rejected` (and is one, so True)."""
        if frame_id == self._ack_id:
            if len(data) != self._ack.dlc:
                self.rejected += 1
                return True
            node_id, tick, frames = self._ack.decode_record(data)
            if tick == self.tick and node_id in self.pending:
                self.pending.discard(node_id)
                if self.count:
                    self.announced += frames
            return True
        if (self.count and frame_id not in self._clock_ids
                and not start_up_heartbeat(self.protocol, self.bus, frame_id, data)):
            self.received += 1
        return False


class ClockNode:
    """The lock-step clock: ticks every node through ``n_ticks`` steps, then stops them.

    It waits for the heartbeat of every expected DBC node, sends ``Clock(k)`` on every bus, and
    waits for a ``ClockAck`` of tick ``k`` from every expected node on every bus, and for every frame
    those acknowledgements announce, before the next (see the module's description). A node that
    does not acknowledge within ``tick_timeout_s``, or frames that do not arrive, stop the run with
    a :class:`NodeError` naming them.

    count_frames : count the announced frames on every bus (True), on none (False), or on the buses
        whose sends do not deliver before they return (None, the default: all but ``virtual`` and
        ``vsis_local``).
    """

    def __init__(self, protocol: Protocol, buses: Mapping[str, object], expected: Mapping[str, set[str]], *,
                 startup_timeout_s: float = 20.0, tick_timeout_s: float = 10.0,
                 stop: threading.Event | None = None, progress: Callable[[int], None] | None = None,
                 recorder=None, t0_ns: int = 0, dt_s: float = TICK_S,
                 count_frames: bool | None = None) -> None:
        self.protocol = protocol
        self._rec = recorder
        self.t0_ns = t0_ns
        self.dt_ns = round(dt_s * 1e9)
        #: frames sent, per bus and message name
        self.tx_frames: dict[str, dict[str, int]] = {b: {} for b in buses}
        self.buses = dict(buses)
        contract = protocol.contract
        self._clock_id, self._ack_id, self._node_state = contract.clock_id, contract.clock_ack_id, contract.NodeState
        self.expected = {b: {contract.node_id(n) for n in nodes} for b, nodes in expected.items()}
        self.startup_timeout_s = startup_timeout_s
        self.tick_timeout_s = tick_timeout_s
        self.stop = stop or threading.Event()
        self.progress = progress
        self.ticks_done = 0
        self._names = dict(contract.node_names)
        #: heartbeat frame id -> node id, of the nodes the clock waits for
        self._hb_node_ids = {contract.heartbeat_id(n): contract.node_id(n) for nodes in expected.values() for n in nodes}
        #: per bus: whether each tick waits for the frames the acknowledgements announce
        self.count_frames = {b: (not delivers_in_send(bus)) if count_frames is None else bool(count_frames)
                             for b, bus in self.buses.items()}
        #: per bus: frames received beyond what the acknowledgements announced (a sender the clock
        #: does not tick, or a node sending outside its ticks)
        self.unannounced_frames = {b: 0 for b in self.buses}
        #: per bus: frames the clock rejected (a malformed acknowledgement, a frame in a format no
        #: DBC message has)
        self.rejected_frames = {b: 0 for b in self.buses}
        wanted = sorted({self._ack_id, *self._hb_node_ids})
        for b, bus in self.buses.items():
            if not self.count_frames[b]:  # counting needs every frame
                set_receive_filters(bus, wanted)
        #: the clock's own heartbeat (bus, channel, cycle, phase), on its DBC cycle while it runs
        self._hb = None
        try:
            hb = protocol.message("Heartbeat_CLOCK")
        except Exception:  # a DBC without one
            hb = None
        if hb is not None and hb.bus in self.buses:
            self._hb = (hb.bus, TxChannel(hb), *send_schedule(protocol, hb.name, dt_s))

    def send_clock(self, tick: int) -> None:
        import can

        from vsis_hil.protocol.localbus import LocalBus

        # the stop frame belongs to the tick after the last one run
        at = self.ticks_done if tick == STOP_TICK else tick
        for b, bus in self.buses.items():
            data = self.protocol.message("Clock", b).encode_record((tick,))
            if isinstance(bus, LocalBus):
                bus.send_data(self._clock_id, data)
            else:
                send_frame(bus, can.Message(arbitration_id=self._clock_id, data=data, is_extended_id=False))
            counts = self.tx_frames[b]
            counts["Clock"] = counts.get("Clock", 0) + 1
            if self._rec is not None:
                self._rec.frame(self._rec.bus_index[b], self._clock_id, data, at, self.t0_ns + at * self.dt_ns)
        if self._hb is not None and tick != STOP_TICK and tick % self._hb[2] == self._hb[3]:
            self._heartbeat("RUNNING", at)
        if self._rec is not None:
            self._rec.poll()

    def _heartbeat(self, state: str, tick: int) -> None:
        """``Heartbeat_CLOCK`` with ``state``, its alive counter running on from the last one."""
        import can

        from vsis_hil.protocol.localbus import LocalBus

        b, ch = self._hb[0], self._hb[1]
        data = ch.encode_record((int(self._node_state[state]),))
        bus = self.buses[b]
        if isinstance(bus, LocalBus):
            bus.send_data(ch.codec.frame_id, data)
        else:
            send_frame(bus, can.Message(arbitration_id=ch.codec.frame_id, data=data, is_extended_id=False))
        counts = self.tx_frames[b]
        counts[ch.codec.name] = counts.get(ch.codec.name, 0) + 1
        if self._rec is not None:
            self._rec.frame(self._rec.bus_index[b], ch.codec.frame_id, data, tick, self.t0_ns + tick * self.dt_ns)

    def wait_heartbeats(self) -> None:
        # a node's heartbeat is on its home bus: wait for each node on any bus
        want = set().union(*self.expected.values())
        deadline = time.monotonic() + self.startup_timeout_s
        next_hb = 0.0
        while want:
            if self._hb is not None and time.monotonic() >= next_hb:
                self._heartbeat("WAITING", 0)
                next_hb = time.monotonic() + 0.05
            if time.monotonic() > deadline:
                missing = sorted(self._names[i] for i in want)
                raise NodeError(f"clock: no heartbeat from {', '.join(missing)} within {self.startup_timeout_s:g} s")
            if self.stop.is_set():
                raise NodeError("clock: stopped before start-up completed")
            for b, bus in self.buses.items():
                msg = bus.recv(timeout=0.01)
                while msg is not None:
                    want.discard(self._hb_node_ids.get(msg.arbitration_id))
                    msg = bus.recv(timeout=0.0)

    def wait_acks(self, tick: int) -> None:
        from vsis_hil.protocol.localbus import LocalBus

        deadline = time.monotonic() + self.tick_timeout_s
        for b, bus in self.buses.items():
            tally = TickTally(self.protocol, b, tick, self.expected[b], self.count_frames[b])
            raw = bus.recv_raw if isinstance(bus, LocalBus) else None
            while not tally.done:
                if self.stop.is_set():
                    raise NodeError(f"clock: stopped at tick {tick}")
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    if tally.pending:
                        names = ", ".join(sorted(self._names[i] for i in tally.pending))
                        raise NodeError(f"clock: {names} did not finish tick {tick} within "
                                        f"{self.tick_timeout_s:g} s on bus {b} (node died or hung)")
                    raise NodeError(f"clock: bus {b} lost frames in tick {tick}: the nodes' acknowledgements "
                                    f"announce {tally.announced}, {tally.received} arrived within "
                                    f"{self.tick_timeout_s:g} s")
                entry = raw() if raw is not None else None
                if entry is not None:
                    if type(entry) is tuple:
                        tally.take_data(entry[1], entry[2])
                    else:
                        tally.take(entry)
                    continue
                msg = bus.recv(timeout=min(remaining, 0.1))
                if msg is not None:
                    tally.take(msg)
            if tally.received > tally.announced:
                self.unannounced_frames[b] += tally.received - tally.announced
            self.rejected_frames[b] += tally.rejected

    def run(self, n_ticks: int) -> int:
        try:
            self.wait_heartbeats()
            for k in range(n_ticks):
                if self.stop.is_set():
                    break
                self.send_clock(k)
                self.wait_acks(k)
                self.ticks_done = k + 1
                if self.progress is not None:
                    self.progress(self.ticks_done)
        finally:
            self.send_clock(STOP_TICK)
        return self.ticks_done


class LockstepExecutive:
    """Lock-step with every node on one thread: the clock and the nodes take turns each tick.

    The frames, the clock and the acknowledgements go over the buses exactly as with one thread per
    node (the result is the same frame for frame); only the thread switches are gone.
    """

    def __init__(self, clock: "ClockNode", runners: list) -> None:
        self.clock = clock
        self.runners = list(runners)

    def run(self, n_ticks: int) -> dict[str, dict]:
        clock = self.clock
        try:
            for r in self.runners:
                r.heartbeat("WAITING")
            clock.wait_heartbeats()
            for r in self.runners:
                r.discard_pending()  # start-up traffic, as a threaded node reads it before Clock(0)
                r.lockstep_reset()
            for k in range(n_ticks):
                if clock.stop.is_set():
                    break
                clock.send_clock(k)
                deadline = time.monotonic() + clock.tick_timeout_s
                for r in self.runners:
                    r.lockstep_step(r.read_clocks(deadline))
                clock.wait_acks(k)
                clock.ticks_done = k + 1
                if clock.progress is not None:
                    clock.progress(k + 1)
        finally:
            clock.send_clock(STOP_TICK)
            out = {r.logic.name: r.finish_summary() for r in self.runners}
        return out


def run_node(runner) -> None:
    """A bus runner in lock-step: announce the node (``WAITING`` heartbeats) until the first clock
    frame is in on every bus, then one tick per clock frame until the stop frame."""
    start_deadline = time.monotonic() + runner.startup_timeout_s
    ticks: dict[str, int] = {}
    next_hb = 0.0
    while len(ticks) < len(runner.buses):
        now = time.monotonic()
        if now > start_deadline:
            raise NodeError(f"node {runner.logic.name}: no clock frame within {runner.startup_timeout_s:g} s "
                            f"on bus(es) {', '.join(b for b in runner.buses if b not in ticks)}")
        # once a clock frame is in, the clock has heard us: a heartbeat now would land after it
        if now >= next_hb and not ticks:
            runner.heartbeat("WAITING")
            next_hb = now + 0.05
        for b in runner.buses:
            if b in ticks:
                continue
            t = runner.read_clock(b, time.monotonic() + 0.05)
            if t is not None:
                ticks[b] = t
    runner.lockstep_reset()
    while runner.lockstep_step(ticks):
        ticks = runner.read_clocks(time.monotonic() + runner.tick_timeout_s)


class NodeThreads:
    """Bus runners each on a thread of its own, running its time mode's scheduler (``runner.run()``).

    A context manager: the threads start on entry; on exit every runner's ``stop`` (and the
    ``also_stop`` events) are set and the threads joined (``join_timeout_s`` each). A runner that
    fails sets them too, so the others and a clock stop rather than wait for it; :meth:`raise_first`
    raises the first failure as a :class:`~vsis_hil.errors.NodeError` naming the node.
    """

    def __init__(self, runners: Sequence, *, join_timeout_s: float = 20.0,
                 also_stop: Sequence[threading.Event] = ()) -> None:
        self.runners = list(runners)
        self.join_timeout_s = join_timeout_s
        self._stops = [r.stop for r in self.runners] + list(also_stop)
        self._lock = threading.Lock()
        #: (node name, exception) of every runner that failed, in order
        self.errors: list[tuple[str, BaseException]] = []
        self.threads = [threading.Thread(target=self._target, args=(r,), name=f"node-{r.logic.name}", daemon=True)
                        for r in self.runners]

    def _target(self, runner) -> None:
        try:
            runner.run()
        except BaseException as err:  # raised by the caller's thread (raise_first)
            with self._lock:
                self.errors.append((runner.logic.name, err))
            self.stop()

    def stop(self) -> None:
        for ev in self._stops:
            ev.set()

    def alive(self) -> bool:
        return any(t.is_alive() for t in self.threads)

    def __enter__(self) -> "NodeThreads":
        for t in self.threads:
            t.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
        for t in self.threads:
            t.join(timeout=self.join_timeout_s)

    def raise_first(self) -> None:
        """The first failure: a runner's :class:`~vsis_hil.errors.NodeError` (which names its node)
        as it was, any other exception as a NodeError naming the node."""
        if self.errors:
            name, err = self.errors[0]
            if isinstance(err, NodeError):
                raise err
            raise NodeError(f"node {name} failed: {type(err).__name__}: {err}") from err


def run_threads(clock: ClockNode, runners: Sequence, n_ticks: int, *, join_timeout_s: float = 20.0) -> int:
    """Lock-step with each runner on its own thread and ``clock`` on the calling thread, for
    ``n_ticks``; returns the ticks done. A node's failure is raised (naming the node) before the
    clock's error that follows from it; the clock's own error (a node that never answered) after."""
    clock_error: NodeError | None = None
    threads = NodeThreads(runners, join_timeout_s=join_timeout_s, also_stop=(clock.stop,))
    done = 0
    with threads:
        try:
            done = clock.run(n_ticks)
        except NodeError as err:
            # the clock sees the whole bench: its error names the node that is missing
            clock_error = err
        except BaseException:
            threads.stop()
            raise
    threads.raise_first()
    if clock_error is not None:
        raise clock_error
    return done
