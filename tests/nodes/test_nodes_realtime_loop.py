"""A node's own real-time loop (:class:`~vsis_hil.nodes.runner.BusRunner`, as ``vsis-hil node`` runs
a servo box): after a stall of its loop, the frames that queued up are spread over the ticks that
catch up, so the servo interlock's command watchdog sees the controller's stream as it was sent;
and the loop's settings reach the process's other threads (python-can ``virtual``)."""

from __future__ import annotations

import os
import threading
import uuid

import can
import pytest

from vsis_hil.bench.world import build_world, make_logics
from vsis_hil.config import load_config
from vsis_hil.nodes.runner import BusRunner, RealtimeSettings, RealtimeThread

SHORT = {"scenario": {"duration_s": 1.0}, "deployment": {"mode": "realtime"}}


def _servo_runner(tag: str):
    world = build_world(load_config(overrides=SHORT))
    servo = make_logics(world, names=("servo",))["servo"]
    buses = {b: can.Bus(interface="virtual", channel=f"{b}-{tag}") for b in ("fbw", "sim")}
    sender = {b: can.Bus(interface="virtual", channel=f"{b}-{tag}") for b in ("fbw", "sim")}
    runner = BusRunner(servo, world.protocol, buses, mode="realtime", duration_s=1.0)
    return world, runner, buses, sender


def _commands(world, sender, n: int, first_counter: int = 0) -> None:
    codec = world.protocol.message("SurfaceCmd")
    values = {f: 0.0 for f in codec.fields}
    for i in range(n):
        data = codec.encode(values, counter=(first_counter + i) % 15)
        sender["fbw"].send(can.Message(arbitration_id=codec.frame_id, data=bytes(data), is_extended_id=False))


def _close(*groups) -> None:
    for g in groups:
        for b in g.values():
            b.shutdown()


def test_catch_up_ticks_take_one_frame_of_a_message_each():
    """Four commands queued while the loop stalled: each of the four late ticks that catch up
    takes one, in order (the E2E checker sees no gap), instead of the first taking all four and
    the next three none; an on-time tick then takes whatever is still held, at once."""
    world, runner, buses, sender = _servo_runner(uuid.uuid4().hex[:8])
    try:
        _commands(world, sender, 1)
        runner.realtime_tick(0)
        assert runner.inbox.fresh.get("SurfaceCmd", 0) == 1
        _commands(world, sender, 4, first_counter=1)
        fresh = []
        for k in range(1, 5):
            runner.realtime_tick(k, late=True)
            fresh.append(runner.inbox.fresh.get("SurfaceCmd", 0))
        assert fresh == [1, 1, 1, 1]
        chk = runner.inbox.checker("SurfaceCmd")
        assert chk.counts.get("WRONG_SEQUENCE", 0) == 0 and chk.counts.get("REPEATED", 0) == 0, chk.counts
        # three more queue up during one late tick: it takes one and holds two; the next, on time,
        # takes both
        _commands(world, sender, 3, first_counter=5)
        runner.realtime_tick(5, late=True)
        assert runner.inbox.fresh.get("SurfaceCmd", 0) == 1
        runner.realtime_tick(6)
        assert runner.inbox.fresh.get("SurfaceCmd", 0) == 2
        assert runner._held == []
    finally:
        _close(buses, sender)


def test_an_on_time_tick_takes_everything_that_arrived():
    world, runner, buses, sender = _servo_runner(uuid.uuid4().hex[:8])
    try:
        _commands(world, sender, 3)
        runner.realtime_tick(0)
        assert runner.inbox.fresh.get("SurfaceCmd", 0) == 3
    finally:
        _close(buses, sender)


def _fifo_permitted() -> bool:
    try:
        old = (os.sched_getscheduler(0), os.sched_getparam(0))
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, *old)
        return True
    except (OSError, AttributeError):
        return False


@pytest.mark.skipif(not _fifo_permitted(), reason="SCHED_FIFO is not permitted here")
def test_the_process_other_threads_run_just_below_the_loop():
    """A thread that takes the interpreter lock (the log's sender) must not be preempted by
    normal-priority work while the loop waits for the lock: it runs under SCHED_FIFO one below
    the loop while the loop runs, and goes back to its own policy after."""
    done = threading.Event()
    t = threading.Thread(target=done.wait, daemon=True)
    t.start()
    before = os.sched_getscheduler(t.native_id)
    result = {}

    def loop():
        with RealtimeThread(RealtimeSettings(priority=20)) as rt:
            result["scheduler"] = rt.scheduler
            result["policy"] = os.sched_getscheduler(t.native_id)
            result["priority"] = os.sched_getparam(t.native_id).sched_priority

    lt = threading.Thread(target=loop)
    lt.start()
    lt.join()
    try:
        assert result["policy"] == os.SCHED_FIFO and result["priority"] == 19
        assert "other thread(s) at priority 19" in result["scheduler"]
        assert os.sched_getscheduler(t.native_id) == before
    finally:
        done.set()
        t.join()


def test_a_loop_sharing_its_process_leaves_the_rest_alone():
    """``process_wide=False`` (a node on its own thread in the threads placement): the collector,
    the switch interval and the other threads stay as they are."""
    import gc
    import sys

    switch = sys.getswitchinterval()
    with RealtimeThread(RealtimeSettings(priority=0), process_wide=False) as rt:
        assert gc.isenabled() and sys.getswitchinterval() == switch
        assert rt.scheduler == "normal scheduler"
    assert gc.isenabled()
