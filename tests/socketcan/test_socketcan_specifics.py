"""SocketCAN specifics: error frames read into bus states, bounded ENOBUFS retries, receive buffer
size, and per-node receive filters (kernel filters on SocketCAN)."""

from __future__ import annotations

import errno
import os
import socket

import can
import pytest

from tests.helpers.socketcan_rig import SOCKETCAN_CHANNELS, open_buses, run_lockstep, socketcan_only
from vsis_hil.config import load_config
from vsis_hil.errors import ConfigError
from vsis_hil.nodes.base import NodeLogic
from vsis_hil.protocol.buses import (SEND_BACKOFF_S, SEND_RETRIES, BusConfig, decode_error_frame, open_bus,
                                     send_frame, set_receive_buffer)


# -- error frames ----------------------------------------------------------------------------------

@pytest.mark.parametrize("can_id, data, state, classes, controller", [
    (0x004, [0, 0x08], "error_warning", ["controller"], ["tx_warning"]),
    (0x004, [0, 0x04], "error_warning", ["controller"], ["rx_warning"]),
    (0x004, [0, 0x20], "error_passive", ["controller"], ["tx_passive"]),
    (0x004, [0, 0x10], "error_passive", ["controller"], ["rx_passive"]),
    (0x004, [0, 0x40], "error_active", ["controller"], ["active"]),
    (0x004, [0, 0x01], None, ["controller"], ["rx_overflow"]),
    (0x040, [], "bus_off", ["bus_off"], []),
    (0x044, [0, 0x20], "bus_off", ["controller", "bus_off"], ["tx_passive"]),
    (0x100, [], "error_active", ["restarted"], []),
    (0x088, [0, 0x20, 0x04], None, ["protocol", "bus_error"], []),  # byte 1 means nothing without "controller"
    (0x020, [], None, ["no_ack"], []),
])
def test_error_frame_states(can_id, data, state, classes, controller):
    info = decode_error_frame(can_id, bytes(data))
    assert (info.state, list(info.classes), list(info.controller)) == (state, classes, controller)


@pytest.mark.parametrize("tx, rx, state", [(0, 0, "error_active"), (96, 3, "error_warning"), (5, 127, "error_warning"),
                                           (128, 0, "error_passive"), (200, 255, "error_passive")])
def test_error_counters_give_the_state_when_no_status_bit_does(tx, rx, state):
    info = decode_error_frame(0x200, bytes([0, 0, 0, 0, 0, 0, tx, rx]))
    assert (info.state, info.tx_errors, info.rx_errors) == (state, tx, rx)


# -- sending ---------------------------------------------------------------------------------------

class RefusingBus:
    """A bus whose first ``n`` sends fail with ``error``."""

    def __init__(self, n: int, error: Exception) -> None:
        self.n = n
        self.error = error
        self.sent: list[can.Message] = []
        self.calls = 0

    def send(self, msg, timeout=None):
        self.calls += 1
        if self.calls <= self.n:
            raise self.error
        self.sent.append(msg)


ENOBUFS = can.CanOperationError("Failed to transmit: No buffer space available", errno.ENOBUFS)


@pytest.mark.parametrize("failures", [0, 1, 2, SEND_RETRIES])
def test_full_transmit_queue_is_retried(failures):
    sleeps: list[float] = []
    bus = RefusingBus(failures, ENOBUFS)
    msg = can.Message(arbitration_id=0x40, data=b"\x01")
    assert send_frame(bus, msg, sleep=sleeps.append) == failures
    assert bus.sent == [msg]
    assert sleeps == [SEND_BACKOFF_S * 2 ** i for i in range(failures)]


def test_retries_are_bounded_and_reported():
    sleeps: list[float] = []
    bus = RefusingBus(SEND_RETRIES + 1, ENOBUFS)
    with pytest.raises(can.CanOperationError) as info:
        send_frame(bus, can.Message(arbitration_id=0x40), sleep=sleeps.append)
    assert info.value.retries == SEND_RETRIES and bus.calls == SEND_RETRIES + 1
    # a 1 kHz node must not lose more than a tick on one frame
    assert sum(sleeps) < 1e-3


@pytest.mark.parametrize("error, retried", [
    (can.CanOperationError("Transmit buffer full"), True),  # python-can socketcan: socket not writable
    (can.CanOperationError("Failed to transmit: Network is down", errno.ENETDOWN), False),
    (can.CanOperationError("Failed to transmit: Invalid argument", errno.EINVAL), False),
])
def test_only_a_full_queue_is_retried(error, retried):
    bus = RefusingBus(1, error)
    msg = can.Message(arbitration_id=0x40)
    if retried:
        assert send_frame(bus, msg, sleep=lambda s: None) == 1
    else:
        with pytest.raises(can.CanOperationError):
            send_frame(bus, msg, sleep=lambda s: None)
        assert bus.calls == 1


class QueueFull:
    """Wraps a bus: every ``every``-th send of frame ``frame_id`` (all frames: None) fails with
    ENOBUFS, ``times`` times in a row (``times`` > the retry bound: the frame is lost)."""

    def __init__(self, bus, every: int, times: int = 1, frame_id: int | None = None) -> None:
        self.bus = bus
        self.every = every
        self.times = times
        self.frame_id = frame_id
        self.count = 0
        self.pending = 0
        self.injected = 0

    def send(self, msg, timeout=None):
        if self.frame_id is None or msg.arbitration_id == self.frame_id:
            if self.pending == 0:
                self.count += 1
                if self.count % self.every == 0:
                    self.pending = self.times
            if self.pending:
                self.pending -= 1
                self.injected += 1
                raise ENOBUFS
        self.bus.send(msg, timeout)

    def __getattr__(self, name):
        return getattr(self.bus, name)


class Talker(NodeLogic):
    name = "controller"
    dbc_nodes = ("CONTROLLER",)
    consumes: dict = {}

    def step(self, tick, inbox):
        return {"SurfaceCmd": {"de_cmd_rad": round(tick * 1e-5, 5), "da_cmd_rad": 0.0, "dr_cmd_rad": 0.0}}


class Listener(NodeLogic):
    name = "servo"
    dbc_nodes = ("SERVO_ELEV",)
    consumes = {"SurfaceCmd": "fbw"}

    def init(self, ctx):
        super().init(ctx)
        self.cmds: list = []

    def step(self, tick, inbox):
        cmd = inbox.get("SurfaceCmd") if inbox.fresh.get("SurfaceCmd") else None
        self.cmds.append(None if cmd is None else round(cmd["de_cmd_rad"], 5))
        return {}


def test_runner_retries_a_full_queue_and_counts_it(bus_interface, bus_channels):
    """Every 7th frame a node sends meets a full queue once: the run is unchanged, the retries counted."""
    wrappers: list[QueueFull] = []

    def wrap(name, bus):
        wrappers.append(QueueFull(bus, every=7))
        return wrappers[-1]

    n = 120
    talker, listener = Talker(), Listener()
    done, runners = run_lockstep(bus_channels, {talker: ("fbw",), listener: ("fbw",)}, n, wrap=wrap)
    assert done == n
    assert listener.cmds == [None] + [round(k * 1e-5, 5) for k in range(n - 1)]
    assert sum(r.summary["send_retries"] for r in runners) == sum(w.injected for w in wrappers) > 0
    assert all(r.summary["send_errors"] == 0 for r in runners)


def test_a_frame_still_refused_after_the_retries_is_counted_lost(bus_interface, bus_channels):
    events = []
    sc = 0x040

    def wrap(name, bus):
        return QueueFull(bus, every=10, times=SEND_RETRIES + 1, frame_id=sc)

    n = 60
    talker, listener = Talker(), Listener()
    _, runners = run_lockstep(bus_channels, {talker: ("fbw",), listener: ("fbw",)}, n, wrap=wrap,
                              log=lambda topic, data, t: events.append((topic, data)))
    lost = [k for k in range(n) if (k + 1) % 10 == 0]  # the 10th, 20th, ... command
    assert runners[0].summary["send_errors"] == len(lost)
    assert runners[0].summary["send_retries"] == len(lost) * SEND_RETRIES
    # the command of tick k is read at k + 1; the last one is never read
    assert [k - 1 for k, c in enumerate(listener.cmds) if c is None] == [-1] + lost[:-1]
    sent = [e for t, e in events if t == "/events/controller" and e["event"] == "send_error"]
    assert [e["message"] for e in sent] == ["SurfaceCmd"] * len(lost)


# -- receive filters -------------------------------------------------------------------------------

class Chatter(NodeLogic):
    """Sends, every tick, two fbw messages the Listener does not consume."""

    name = "panel"
    dbc_nodes = ("SP_PANEL",)
    consumes: dict = {}

    def step(self, tick, inbox):
        return {"InterlockStatus": {"state": 0, "reason": 0, "armed_pitch": 0, "armed_roll": 0, "fault_latched": 0,
                                    "event_count": 0},
                "Stick": {"pitch_deg": 0.0, "roll_deg": 0.0, "hands_on": 1}}


def test_a_node_receives_only_what_it_consumes(bus_interface, bus_channels):
    """Frames a node does not consume never reach its logic. Where the interface filters before the
    reader (SocketCAN's kernel filters, vsis_local's send-side filters) they never reach the node's
    runner either; elsewhere the runner's dispatch drops them."""
    n = 40
    talker, listener, chatter = Talker(), Listener(), Chatter()
    _, runners = run_lockstep(bus_channels, {talker: ("fbw",), listener: ("fbw",), chatter: ("fbw",)}, n)
    rx = runners[1].summary["rx"]
    assert rx["frames"] == n  # the commands of every tick, nothing else decoded
    assert listener.cmds == [None] + [round(k * 1e-5, 5) for k in range(n - 1)]
    if bus_interface in ("socketcan", "vsis_local"):
        assert rx["ignored"] == 0 and rx["unknown_id"] == 0
    else:
        assert rx["ignored"] >= 2 * n  # the chatter's frames reached the runner and were dropped there


def _kernel_filters(bus) -> list[tuple[int, int]]:
    """The CAN_RAW_FILTER list the kernel holds for a socketcan bus: (can_id, can_mask) pairs."""
    import struct

    SOL_CAN_RAW, CAN_RAW_FILTER = 101, 1
    raw = bus.socket.getsockopt(SOL_CAN_RAW, CAN_RAW_FILTER, 8 * 64)
    return [struct.unpack_from("=II", raw, i) for i in range(0, len(raw), 8)]


@socketcan_only
def test_node_filters_are_kernel_filters():
    """BusRunner's per-node filters land in the kernel: the socket's CAN_RAW_FILTER lists exactly the
    ids the node consumes, the clock and its peers' heartbeats."""
    from vsis_hil.runtime.busrunner import BusRunner
    from tests.helpers.socketcan_rig import PROTOCOL

    buses = open_buses(SOCKETCAN_CHANNELS, ["fbw"])
    try:
        BusRunner(Listener(), PROTOCOL, buses, mode="lockstep")
        got = _kernel_filters(buses["fbw"])
    finally:
        buses["fbw"].shutdown()
    # python-can packs a standard-id filter with CAN_EFF_FLAG in the mask (match standard frames only)
    assert got == [(0x010, 0x7FF | 0x80000000), (0x040, 0x7FF | 0x80000000)]


# -- receive buffer --------------------------------------------------------------------------------

def test_receive_buffer_size_is_set_and_reported():
    """SO_RCVBUF as asked when root (SO_RCVBUFFORCE), else capped at net.core.rmem_max."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        want = 3 << 20
        got = set_receive_buffer(sock, want)
    finally:
        sock.close()
    if os.geteuid() == 0:
        assert got == want
    else:
        rmem_max = int(open("/proc/sys/net/core/rmem_max").read())
        assert got == min(want, rmem_max)


def test_receive_buffer_configuration():
    assert BusConfig().receive_buffer_bytes == 1 << 20
    buses = {"fbw": {"interface": "socketcan", "channel": "vcan0", "receive_buffer_bytes": None},
             "sim": {"interface": "socketcan", "channel": "vcan1", "receive_buffer_bytes": 4 << 20}}
    cfg = load_config(None, overrides={"buses": buses})
    assert (cfg.buses["fbw"].receive_buffer_bytes, cfg.buses["sim"].receive_buffer_bytes) == (None, 4 << 20)
    buses["sim"]["receive_buffer_bytes"] = -1
    with pytest.raises(ConfigError, match=r"^buses.sim.receive_buffer_bytes: expected > 0, got -1$"):
        load_config(None, overrides={"buses": buses})


@socketcan_only
@pytest.mark.parametrize("nbytes", [None, 1 << 20, 4 << 20])
def test_socketcan_bus_gets_its_receive_buffer(nbytes):
    rmem_max = int(open("/proc/sys/net/core/rmem_max").read())
    if nbytes and nbytes > rmem_max and os.geteuid() != 0:
        pytest.skip(f"{nbytes} B is over net.core.rmem_max ({rmem_max} B): only root may set it")
    bus = open_bus("fbw", BusConfig(interface="socketcan", channel="vcan0", receive_buffer_bytes=nbytes))
    try:
        got = bus.socket.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    finally:
        bus.shutdown()
    # the kernel reports a size it set as twice the request (bookkeeping), its default as is
    default = int(open("/proc/sys/net/core/rmem_default").read())
    assert got == (default if nbytes is None else 2 * nbytes)


@socketcan_only
def test_a_capped_receive_buffer_is_warned_about_once(monkeypatch, caplog):
    import vsis_hil.protocol.buses as buses

    monkeypatch.setattr(buses, "set_receive_buffer", lambda sock, n: 212992)
    monkeypatch.setattr(buses, "_warned", set())
    cfg = BusConfig(interface="socketcan", channel="vcan0", receive_buffer_bytes=1 << 20)
    for name in ("fbw", "fbw2"):
        open_bus(name, cfg).shutdown()
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert warnings == ["bus 'fbw': receive buffer 212992 B, asked for 1048576 B "
                        "(raise net.core.rmem_max or run as root)"]


# -- error frames on the bus -----------------------------------------------------------------------

@socketcan_only
def test_error_frames_surface_in_the_node_summary_and_events():
    """Error frames on vcan0 (as a controller's driver sends them) reach the nodes through their
    kernel filters and become bus states: the summary's last and worst state, class counts, and an
    event at each state change."""
    inject = can.Bus(interface="socketcan", channel="vcan0")
    frames = [(0x004, [0, 0x08]), (0x004, [0, 0x08]), (0x004, [0, 0x20]), (0x040, []), (0x100, []),
              (0x004, [0, 0x40])]

    def before_start(runners):
        for cid, data in frames:
            inject.send(can.Message(arbitration_id=cid, data=bytes(data) + bytes(8 - len(data)),
                                    is_error_frame=True, is_extended_id=False))

    events = []
    talker, listener = Talker(), Listener()
    try:
        _, runners = run_lockstep(SOCKETCAN_CHANNELS, {talker: ("fbw",), listener: ("fbw",)}, 20,
                                  before_start=before_start, log=lambda t, d, ns: events.append((t, d)))
    finally:
        inject.shutdown()
    for r in runners:
        be = r.summary["bus_errors"]["fbw"]
        assert be["error_frames"] == len(frames) == r.summary["error_frames"]
        assert be["classes"] == {"controller": 4, "bus_off": 1, "restarted": 1}
        assert (be["state"], be["worst_state"]) == ("error_active", "bus_off")
        states = [d["state"] for t, d in events if t == f"/events/{r.logic.name}" and d["event"] == "bus_error"]
        assert states == ["error_warning", "error_passive", "bus_off", "error_active"]
