"""Node exchange contract, run on every available interface tier (virtual, udp_multicast, socketcan):
protected frames between nodes in lock-step, exact against the offline router, with faults counted."""

from __future__ import annotations

import threading

import can
import pytest

from vsis_hil.nodes.base import NodeLogic
from vsis_hil.nodes.offline import OfflineRouter
from vsis_hil.nodes.runner import BusRunner, ClockNode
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
    errors = []

    def target(r):
        try:
            r.run()
        except Exception as err:  # surfaced below
            errors.append(err)

    threads = [threading.Thread(target=target, args=(r,), name=f"node-{r.logic.name}") for r in runners]
    try:
        for t in threads:
            t.start()
        done = clock.run(n_ticks)
    finally:
        for t in threads:
            t.join(timeout=10)
        for b in buses:
            b.shutdown()
    assert not errors, errors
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
