"""The routed executive joined to buses (:class:`~vsis_hil.nodes.bridge.BusBridge`): the in-process
nodes' frames go out on the bus byte for byte as the log records them, an external node's frames
come in, and whatever else arrives is counted and recorded, never a crash (python-can ``virtual``)."""

from __future__ import annotations

import threading
import uuid

import can
import numpy as np
import pytest

from vsis_hil.bench.world import build_world, make_logics
from vsis_hil.config import load_config
from vsis_hil.errors import NodeError
from vsis_hil.mcaplog.recorder import _DTYPE, FLAG_ERROR, FLAG_EXTENDED, FLAG_FD, FLAG_RX, FrameRecorder
from vsis_hil.nodes.bridge import BusBridge
from vsis_hil.nodes.offline import OfflineRouter
from vsis_hil.runtime.busrunner import BusRunner
from vsis_hil.runtime.realtime import RealtimeSettings, RoutedExecutive

SHORT = {"scenario": {"duration_s": 1.5, "task": {"start_s": 1.0},
                      "engage": {"sp_triggers_s": 0.2, "exp_triggers_s": 0.3, "hands_off_s": 0.5, "hands_on_s": 0.7}},
         "deployment": {"mode": "realtime", "external": ["servo"]}}


class Capture:
    """A recorder whose blocks are kept as records (every frame the router or the bridge logs)."""

    def __init__(self, buses):
        self.rows = []
        self.rec = FrameRecorder(self._sink, buses, lambda: None)

    def _sink(self, block, n, _records):
        if block is not None:
            self.rows.append(np.frombuffer(bytes(block[:n * _DTYPE.itemsize]), dtype=_DTYPE).copy())

    def records(self):
        self.rec.handoff()
        return np.concatenate(self.rows) if self.rows else np.zeros(0, dtype=_DTYPE)


def _world():
    return build_world(load_config(overrides=SHORT))


def _router(world, cap, external=("servo",)):
    logics = [lg for n, lg in make_logics(world).items() if n not in external]
    return OfflineRouter(world.protocol, logics, recorder=cap.rec, log_ns=lambda k: 1_000_000 * k, dt_s=0.001,
                         mode="realtime", wire=True)


def _buses(tag):
    return {b: can.Bus(interface="virtual", channel=f"{b}-{tag}") for b in ("fbw", "sim")}


def test_servo_box_on_the_bus_runs_with_the_routed_executive():
    """A servo node on its own runner (as `vsis-hil node servo` runs it) and the other nodes on the
    routed executive: they find each other at start-up, every frame the executive's nodes send is
    on the bus with the bytes the log holds, and the servo's frames reach the plant and the log."""
    world = _world()
    tag = uuid.uuid4().hex[:8]
    cap = Capture(["fbw", "sim"])
    router = _router(world, cap)
    buses, servo_buses, watch = _buses(tag), _buses(tag), _buses(tag)
    events = []
    bridge = BusBridge(router, buses, recorder=cap.rec, log_ns=lambda k: 1_000_000 * k,
                       event=lambda n, d: events.append((n, d)))
    servo = make_logics(world, names=("servo",))["servo"]
    stop = threading.Event()
    runner = BusRunner(servo, world.protocol, servo_buses, mode="realtime", stop=stop, duration_s=2.5,
                       startup_timeout_s=10.0)
    t = threading.Thread(target=runner.run, daemon=True)
    t.start()
    try:
        ex = RoutedExecutive(router, duration_s=1.5, bridge=bridge, external=("SERVO_ELEV",), startup_timeout_s=10.0,
                             settings=RealtimeSettings(priority=0))
        out = ex.run()
    finally:
        stop.set()
        t.join(timeout=10)
    try:
        assert out["executive"]["routing"] == "in-process, bridged to the buses"
        recs = cap.records()
        sent = recs[(recs["flags"] & FLAG_RX) == 0]
        # what the watcher saw of the executive's nodes is what their counters and the log say
        seen: dict[tuple[int, int], list[bytes]] = {}
        for bi, b in enumerate(("fbw", "sim")):
            while (msg := watch[b].recv(timeout=0.0)) is not None:
                seen.setdefault((bi, msg.arbitration_id), []).append(bytes(msg.data))
        logged: dict[tuple[int, int], list[bytes]] = {}
        for r in sent:
            logged.setdefault((int(r["bus"]), int(r["id"])), []).append(bytes(r["data"][:r["dlc"]]))
        servo_ids = {world.protocol.message(n).frame_id for n in ("ElevatorServoStatus", "AileronServoStatus",
                                                                   "InterlockStatus", "Heartbeat_SERVO_ELEV")}
        for key, got in logged.items():
            assert seen.get(key, []) == got, f"bus {key[0]} id {key[1]:#x}: bus != log"
        tx = out["executive"]["bridge"]["tx"]
        assert tx["fbw"]["send_errors"] == tx["sim"]["send_errors"] == 0
        counted = sum(sum(c.values()) for s in out.values() if isinstance(s, dict) for c in s.get("tx", {}).values())
        assert counted == len(sent) == tx["fbw"]["frames"] + tx["sim"]["frames"]
        # the servo box's frames came in: delivered, and recorded as received
        rx = recs[(recs["flags"] & FLAG_RX) != 0]
        assert {int(i) for i in rx["id"]} & servo_ids == servo_ids
        assert out["executive"]["bridge"]["rx"]["fbw"]["delivered"] > 0
        assert out["plant"]["rx"]["frames"] > 0
        # the servo saw the executive's heartbeats and commands (its peers started it)
        assert runner.summary["rx"]["frames"] > 300  # (a loaded machine skips ticks of both loops)
        assert not [e for e in events if e[0] == "send_error"]
    finally:
        for group in (buses, servo_buses, watch):
            for b in group.values():
                b.shutdown()


def test_what_the_bridge_cannot_deliver_is_counted_and_recorded():
    """Frames no DBC message has (29-bit, CAN FD, unknown id), an error frame, and a copy of a
    message an in-process node sends: counted, the first four recorded as received, none handed to
    a node; a message nobody here consumes is recorded but not delivered."""
    world = _world()
    tag = uuid.uuid4().hex[:8]
    cap = Capture(["fbw", "sim"])
    router = _router(world, cap)
    buses, rogue = _buses(tag), _buses(tag)
    events = []
    bridge = BusBridge(router, buses, recorder=cap.rec, log_ns=lambda k: 1_000_000 * k,
                       event=lambda n, d: events.append((n, d)))
    p = world.protocol
    cmd = p.message("SurfaceCmd")  # the controller's: in-process here
    status = p.message("ElevatorServoStatus")  # the servo box's: consumed by the plant
    f = rogue["fbw"]
    f.send(can.Message(arbitration_id=0x40, data=bytes(8), is_extended_id=True))
    f.send(can.Message(arbitration_id=status.frame_id, data=bytes(8), is_fd=True, is_extended_id=False))
    f.send(can.Message(arbitration_id=0x5A5, data=bytes(2), is_extended_id=False))
    f.send(can.Message(arbitration_id=0x20000004, data=bytes([0, 0x10, 0, 0, 0, 0, 0, 0]), is_error_frame=True,
                      is_extended_id=True))
    f.send(can.Message(arbitration_id=cmd.frame_id, data=bytes(cmd.dlc), is_extended_id=False))
    f.send(can.Message(arbitration_id=status.frame_id, data=bytes(status.dlc), is_extended_id=False))
    try:
        assert bridge.take(0) == 1
        st = bridge.summary()["rx"]["fbw"]
        assert (st["frames"], st["delivered"]) == (6, 1)
        assert (st["extended_id"], st["fd_frame"], st["unknown_id"], st["error_frames"], st["own_ids"]) == (1, 1, 1, 1, 1)
        assert bridge.summary()["bus_errors"]["fbw"]["error_frames"] == 1
        assert {e[0] for e in events} == {"frame_rejected", "bus_error"}
        recs = cap.records()
        assert (recs["flags"] & FLAG_RX != 0).all() and len(recs) == 5
        kinds = sorted((int(r["id"]), int(r["flags"])) for r in recs)
        assert kinds == sorted([(0x40, FLAG_RX | FLAG_EXTENDED), (status.frame_id, FLAG_RX | FLAG_FD),
                                (0x5A5, FLAG_RX), (0x20000004, FLAG_RX | FLAG_ERROR | FLAG_EXTENDED), (status.frame_id, FLAG_RX)])
        # (the router's own SurfaceCmd read back from the bus is in none of them)
        # the one deliverable frame reaches the plant at the next step (its checker sees it)
        router.step()
        assert router.inbox(next(lg for lg in router.logics if lg.name == "plant")).stats.frames >= 1
        # a flood: at most max_frames a tick, the rest waits
        for _ in range(bridge.max_frames + 5):
            f.send(can.Message(arbitration_id=status.frame_id, data=bytes(status.dlc), is_extended_id=False))
        assert bridge.take(1) == bridge.max_frames
        assert bridge.summary()["rx"]["fbw"]["held_over"] == 1
        assert bridge.take(2) == 5
    finally:
        for group in (buses, rogue):
            for b in group.values():
                b.shutdown()


def test_catch_up_ticks_spread_what_queued_up_during_a_stall():
    """The executive stalled while the servo box kept sending: each late tick that catches up
    takes one frame of each message, in arrival order; an on-time tick takes what is held."""
    world = _world()
    tag = uuid.uuid4().hex[:8]
    cap = Capture(["fbw", "sim"])
    router = _router(world, cap)
    buses, box = _buses(tag), _buses(tag)
    bridge = BusBridge(router, buses, recorder=cap.rec, log_ns=lambda k: 1_000_000 * k, event=lambda n, d: None)
    p = world.protocol
    elev, ail = p.message("ElevatorServoStatus"), p.message("AileronServoStatus")

    def send(codec, n):
        for _ in range(n):
            box["fbw"].send(can.Message(arbitration_id=codec.frame_id, data=bytes(codec.dlc), is_extended_id=False))
    try:
        send(elev, 3)
        send(ail, 3)
        # two periods behind, then one, then on time: one of each message per tick
        assert [bridge.take(k, behind) for k, behind in zip(range(3), (2, 1, 0))] == [2, 2, 2]
        send(elev, 4)
        assert bridge.take(3, 3) == 1
        assert bridge.take(4) == 3  # on time again: the three held, at once
        assert bridge.summary()["rx"]["fbw"]["delivered"] == 10
    finally:
        for group in (buses, box):
            for b in group.values():
                b.shutdown()


def test_a_missing_external_node_is_named_and_a_refused_send_is_counted():
    world = _world()
    cap = Capture(["fbw", "sim"])
    router = _router(world, cap)

    class Refusing(can.BusABC):
        def __init__(self):
            super().__init__(channel="refusing")

        def send(self, msg, timeout=None):
            raise can.CanOperationError("transmit buffer full (no ENOBUFS: not retried)")

        def _recv_internal(self, timeout):
            return None, False

    buses = {"fbw": Refusing(), "sim": Refusing()}
    events = []
    bridge = BusBridge(router, buses, recorder=cap.rec, log_ns=lambda k: 1_000_000 * k,
                       event=lambda n, d: events.append((n, d)))
    with pytest.raises(NodeError, match=r"no heartbeat from SERVO_ELEV within 0.3 s"):
        bridge.wait_for(("SERVO_ELEV",), 0.3)
    tx = bridge.summary()["tx"]
    assert tx["fbw"]["send_errors"] > 0 and tx["fbw"]["frames"] == 0
    assert events and events[0][0] == "send_error" and "transmit buffer full" in events[0][1]["error"]
    assert sum(1 for e in events if e[0] == "send_error" and e[1]["bus"] == "fbw") <= 10
    # the heartbeats it announced are in the log, on the nodes' own counters, as sent
    recs = cap.records()
    assert len(recs) > 0 and (recs["flags"] & FLAG_RX == 0).all()


def test_publish_receivers_keeps_frames_only_this_process_reads_off_the_buses():
    """publish="receivers" (the HIL preset): the sensor frames only the controller reads stay in
    the process, while what the servo box reads (commands, loads, controls, air data 2) and every
    heartbeat go on the bus; the log still holds every frame the nodes sent. "all" sends every
    frame; anything else is refused with the choices named."""
    world = _world()
    p = world.protocol
    private = {p.message(n).frame_id for n in ("SensorRates", "SensorAngAccel", "SensorAttitude", "SensorAirData",
                                                 "SensorLoadFactor")}
    public = {p.message(n).frame_id for n in ("SurfaceCmd", "SurfaceLoads", "MechControls", "SensorAirData2",
                                                "Stick", "Heartbeat_PLANT", "Heartbeat_CONTROLLER")}
    seen = {}
    logged = {}
    for publish in ("receivers", "all"):
        tag = uuid.uuid4().hex[:8]
        cap = Capture(["fbw", "sim"])
        router = _router(world if publish == "receivers" else _world(), cap)
        buses, watch = _buses(tag), _buses(tag)
        bridge = BusBridge(router, buses, recorder=cap.rec, log_ns=lambda k: 1_000_000 * k, publish=publish)
        try:
            for k in range(300):
                router.tick = k
                router.step()
                bridge.send_wire()
            ids = set()
            for b in watch.values():
                while (msg := b.recv(timeout=0.0)) is not None:
                    ids.add(msg.arbitration_id)
            seen[publish] = ids
            recs = cap.records()
            logged[publish] = {int(i) for i in recs["id"]}
        finally:
            for group in (buses, watch):
                for b in group.values():
                    b.shutdown()
    assert public <= seen["receivers"] and not (private & seen["receivers"])
    assert (public | private) <= seen["all"]
    assert logged["receivers"] == logged["all"] >= public | private
    buses = _buses(uuid.uuid4().hex[:8])
    try:
        with pytest.raises(ValueError, match="publish expected one of all, receivers, got 'some'"):
            BusBridge(_router(_world(), Capture(["fbw", "sim"])), buses, recorder=None, log_ns=lambda k: 0,
                      publish="some")
    finally:
        for b in buses.values():
            b.shutdown()
