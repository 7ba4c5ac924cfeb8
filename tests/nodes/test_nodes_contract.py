"""Node exchange contract, run on every available interface tier (virtual, udp_multicast, socketcan):
protected frames between nodes in lock-step, exact against the offline router, with faults counted."""

from __future__ import annotations

import threading

import can
import pytest

from vsis_hil.nodes.base import NodeLogic
from vsis_hil.nodes.offline import OfflineRouter
from vsis_hil.runtime.busrunner import BusRunner
from vsis_hil.runtime.lockstep import ClockNode, run_threads
from vsis_hil.protocol import load_protocol

PROTOCOL = load_protocol()


class Commander(NodeLogic):
    name = "controller"
    dbc_nodes = ("CONTROLLER",)
    consumes = {"ElevatorServoStatus": "fbw"}

    def init(self, ctx):
        super().init(ctx)
        self.seen = []

    def step(self, tick, inbox):
        st = inbox.get("ElevatorServoStatus")
        self.seen.append(None if st is None else round(st["surface_rad"], 5))
        return {"SurfaceCmd": {"de_cmd_rad": round(tick * 1e-5, 5), "da_cmd_rad": 0.0, "dr_cmd_rad": 0.0}}


class Follower(NodeLogic):
    name = "servo"
    dbc_nodes = ("SERVO_ELEV",)
    consumes = {"SurfaceCmd": "fbw", "SurfaceLoads": "sim"}

    def init(self, ctx):
        super().init(ctx)
        self.cmds = []
        self.errors = 0

    def step(self, tick, inbox):
        cmd = inbox.get("SurfaceCmd")
        self.errors += sum(len(v) for v in inbox.errors.values())
        self.cmds.append(None if cmd is None else round(cmd["de_cmd_rad"], 5))
        de = 0.0 if cmd is None else cmd["de_cmd_rad"]
        return {"ElevatorServoStatus": {"surface_rad": de, "servo_rad": de, "current_a": 0.0, "engaged": 0,
                                        "active": 0, "saturated": 0, "torque_limited": 0, "fault": 0,
                                        "reduction_active": 0}}


def _open(kwargs):
    return can.Bus(**kwargs)


def run_lockstep(interface, channels, n_ticks):
    logics = [Commander(), Follower()]
    buses = []
    runners = []
    for logic in logics:
        bs = {b: _open(channels[b]) for b in ("fbw", "sim")}
        buses += bs.values()
        runners.append(BusRunner(logic, PROTOCOL, bs, mode="lockstep"))
    cbuses = {b: _open(channels[b]) for b in ("fbw", "sim")}
    buses += cbuses.values()
    clock = ClockNode(PROTOCOL, cbuses, {"fbw": {"CONTROLLER", "SERVO_ELEV"}, "sim": {"CONTROLLER", "SERVO_ELEV"}})
    try:
        done = run_threads(clock, runners, n_ticks, join_timeout_s=10)
    finally:
        for b in buses:
            b.shutdown()
    return done, logics, runners


def test_lockstep_exchange_matches_offline(bus_interface, bus_channels):
    n = 300
    done, (cmdr, foll), runners = run_lockstep(bus_interface, bus_channels, n)
    assert done == n
    ref = [Commander(), Follower()]
    router = OfflineRouter(PROTOCOL, ref)
    router.run(n)
    assert foll.cmds == ref[1].cmds
    assert cmdr.seen == ref[0].seen
    # one tick of transport per link: the command of tick k reaches the servo at k+1, its echo at k+2
    assert foll.cmds[1] == 0.0 and foll.cmds[101] == pytest.approx(100e-5)
    assert cmdr.seen[102] == pytest.approx(100e-5)
    assert foll.errors == 0
    assert runners[1].summary["rx"]["e2e_errors"] == 0


def test_offline_router_counts_and_rejects_bad_frames():
    """A corrupted frame is counted and rejected; the receiver keeps its last valid value."""
    cmdr, foll = Commander(), Follower()
    router = OfflineRouter(PROTOCOL, [cmdr, foll])
    router.run(10)
    inbox = router.inbox(foll)
    good = inbox.get("SurfaceCmd")["de_cmd_rad"]
    bad = bytearray(PROTOCOL.message("SurfaceCmd").encode({"de_cmd_rad": 0.1, "da_cmd_rad": 0, "dr_cmd_rad": 0}, 3))
    bad[4] ^= 0x01
    inbox.deliver_frame("SurfaceCmd", bytes(bad), 10)
    inbox.deliver_frame("SurfaceCmd", b"\x01\x02", 10)
    assert inbox.get("SurfaceCmd")["de_cmd_rad"] == good
    assert inbox.stats.e2e_errors == 1 and inbox.stats.malformed == 1


class LateDelivery:
    """A node's bus on which its data frames reach the others ``delay_s`` after its ``ClockAck``:
    what the kernel may do on loopback multicast or vcan when a sender moves between CPUs.
    ``drop_tick`` loses that tick's data frames instead."""

    def __init__(self, bus, *, delay_s: float = 0.02, drop_tick: int | None = None) -> None:
        self.bus = bus
        self.delay_s = delay_s
        self.drop_tick = drop_tick
        self.tick = None
        self.held: list = []
        self.timers: list[threading.Timer] = []

    def recv(self, timeout=None):
        msg = self.bus.recv(timeout=timeout)
        if msg is not None and msg.arbitration_id == 0x010:
            self.tick = int.from_bytes(bytes(msg.data[:4]), "little")
        return msg

    def send(self, msg, timeout=None):
        if msg.arbitration_id == 0x011:
            self.bus.send(msg)
            held, self.held = self.held, []
            if self.tick != self.drop_tick:
                t = threading.Timer(self.delay_s, lambda: [self.bus.send(m) for m in held])
                t.start()
                self.timers.append(t)
        elif self.tick is None or msg.arbitration_id >= 0x700:
            self.bus.send(msg)  # start-up and heartbeats: in order
        else:
            self.held.append(msg)

    def shutdown(self):
        for t in self.timers:
            t.join()
        self.bus.shutdown()


def _late_lockstep(n_ticks, *, count_frames, drop_tick=None, tick_timeout_s=10.0):
    """Commander and Follower in lock-step on python-can virtual buses, the Follower's frames late."""
    ch = {b: f"late-{b}-{count_frames}-{drop_tick}" for b in ("fbw", "sim")}
    logics = [Commander(), Follower()]
    buses, runners = [], []
    for logic in logics:
        bs = {b: can.Bus(interface="virtual", channel=ch[b]) for b in ch}
        if logic.name == "servo":
            bs = {b: LateDelivery(bus, drop_tick=drop_tick) for b, bus in bs.items()}
        buses += bs.values()
        # the nodes outwait the clock: the clock names the loss, then stops them
        runners.append(BusRunner(logic, PROTOCOL, bs, mode="lockstep", tick_timeout_s=tick_timeout_s + 10.0))
    cbuses = {b: can.Bus(interface="virtual", channel=ch[b]) for b in ch}
    buses += cbuses.values()
    clock = ClockNode(PROTOCOL, cbuses, {b: {"CONTROLLER", "SERVO_ELEV"} for b in ch}, count_frames=count_frames,
                      tick_timeout_s=tick_timeout_s)
    try:
        run_threads(clock, runners, n_ticks, join_timeout_s=10)
    finally:
        for b in buses:
            b.shutdown()
    return logics, clock


def test_lockstep_waits_for_frames_that_arrive_after_their_ack():
    """A frame delivered after its sender's ClockAck (by 20 ms, far longer than the clock takes to
    start the next tick) still reaches its receiver in the tick offline gives it: the clock counts
    what the acknowledgements announce. Without the count the same delivery shifts the commands the
    controller sees by a tick, so the comparison can fail."""
    n = 30
    ref = [Commander(), Follower()]
    OfflineRouter(PROTOCOL, ref).run(n)
    (cmdr, _), clock = _late_lockstep(n, count_frames=True)
    assert cmdr.seen == ref[0].seen
    assert clock.unannounced_frames == {"fbw": 0, "sim": 0}
    (cmdr, _), _ = _late_lockstep(n, count_frames=False)
    assert cmdr.seen != ref[0].seen


def test_lockstep_names_the_tick_that_lost_frames():
    from vsis_hil.errors import NodeError

    with pytest.raises(NodeError, match=r"clock: bus fbw lost frames in tick 4: the nodes' acknowledgements "
                                        r"announce 2, 1 arrived"):
        _late_lockstep(10, count_frames=True, drop_tick=4, tick_timeout_s=1.0)


def test_lockstep_counts_only_where_delivery_is_not_in_send():
    buses = {"fbw": can.Bus(interface="virtual", channel="count-fbw")}
    try:
        assert ClockNode(PROTOCOL, buses, {"fbw": {"CONTROLLER"}}).count_frames == {"fbw": False}
        assert ClockNode(PROTOCOL, buses, {"fbw": {"CONTROLLER"}}, count_frames=True).count_frames == {"fbw": True}
    finally:
        buses["fbw"].shutdown()


def test_timing_groups_compute_by_the_tick_it_ran_not_the_loop_index():
    """A loop that skipped ticks keeps its figures on the right phase of the message schedule."""
    from vsis_hil.runtime.realtime import TimingStats

    t = TimingStats(period_s=0.001, expected_loops=4)
    ticks = [0, 1, 2, 3, 20, 21, 40, 45]  # ticks 4..19 and 22..39 skipped
    for k in ticks:
        t.add(0, (900_000 if k % 20 == 0 else 500_000) + 1000 * (k % 20), k)
    by = t.compute_by_phase(20)
    assert by[0] == 900.0 and by[1] == 501.0 and by[5] == 505.0 and by[7] == 0.0
    assert t.loops == len(ticks)  # the arrays grew past expected_loops


def test_lockstep_refuses_frames_in_formats_the_dbc_does_not_have_and_malformed_clock_frames():
    """An intruder on the bus sends SurfaceCmd look-alikes (29-bit id 0x40, CAN FD, a remote
    request), a Clock frame without data and a one-byte ClockAck mid-run: python-can's ``virtual``
    bus, like ``udp_multicast``, hands every one of them to the readers. Each is counted by reason
    and refused; the run goes on to its end and equals offline frame for frame."""
    n = 200
    ch = {b: f"intruder-{b}" for b in ("fbw", "sim")}
    logics = [Commander(), Follower()]
    buses, runners = [], []
    for logic in logics:
        bs = {b: can.Bus(interface="virtual", channel=ch[b]) for b in ch}
        buses += bs.values()
        runners.append(BusRunner(logic, PROTOCOL, bs, mode="lockstep"))
    cbuses = {b: can.Bus(interface="virtual", channel=ch[b]) for b in ch}
    intruder = can.Bus(interface="virtual", channel=ch["fbw"])
    buses += [*cbuses.values(), intruder]
    clock = ClockNode(PROTOCOL, cbuses, {b: {"CONTROLLER", "SERVO_ELEV"} for b in ch})
    cmd = PROTOCOL.message("SurfaceCmd")
    forged = cmd.encode_frame({"de_cmd_rad": 0.2, "da_cmd_rad": 0.0, "dr_cmd_rad": 0.0}, 5)
    bad = [can.Message(arbitration_id=cmd.frame_id, data=forged, is_extended_id=True),
           can.Message(arbitration_id=cmd.frame_id, data=forged, is_extended_id=False, is_fd=True),
           can.Message(arbitration_id=cmd.frame_id, is_remote_frame=True, dlc=8, is_extended_id=False),
           can.Message(arbitration_id=0x010, data=b"", is_extended_id=False),
           can.Message(arbitration_id=0x011, data=b"\x01", is_extended_id=False)]

    def intrude():
        while clock.ticks_done < 50:
            threading.Event().wait(0.001)
        for m in bad:
            intruder.send(m)

    intruding = threading.Thread(target=intrude, daemon=True)
    intruding.start()
    try:
        done = run_threads(clock, runners, n, join_timeout_s=10)
    finally:
        intruding.join(timeout=10)
        for b in buses:
            b.shutdown()
    assert done == n
    ref = [Commander(), Follower()]
    OfflineRouter(PROTOCOL, ref).run(n)
    assert logics[1].cmds == ref[1].cmds and logics[0].seen == ref[0].seen
    rx = runners[1].summary["rx"]
    assert (rx["extended_id"], rx["fd_frame"], rx["remote_frame"], rx["malformed_clock"]) == (1, 1, 1, 1)
    assert rx["e2e_errors"] == 0
    assert runners[0].summary["rx"]["malformed_clock"] == 1
    # the clock reads everything on virtual: the three look-alikes and the short acknowledgement
    assert clock.rejected_frames == {"fbw": 4, "sim": 0}
