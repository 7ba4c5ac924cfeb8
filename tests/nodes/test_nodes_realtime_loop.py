"""A node's own real-time loop (:class:`~vsis_hil.runtime.busrunner.BusRunner`, as ``vsis-hil node`` runs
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
from vsis_hil.nodes.bridge import catch_up_split
from vsis_hil.runtime.busrunner import BusRunner
from vsis_hil.runtime.realtime import RealtimeSettings, RealtimeThread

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
    """Four commands queued while the loop stalled: the first late tick (three periods behind)
    takes one and holds three, and each of the three ticks that catch up takes one, in order (the
    E2E checker sees no gap), instead of the first taking all four and the next three none."""
    world, runner, buses, sender = _servo_runner(uuid.uuid4().hex[:8])
    try:
        _commands(world, sender, 1)
        runner.realtime_tick(0)
        assert runner.inbox.fresh.get("SurfaceCmd", 0) == 1
        _commands(world, sender, 4, first_counter=1)
        fresh = []
        for k, behind in zip(range(1, 5), (3, 2, 1, 0)):
            runner.realtime_tick(k, behind)
            fresh.append(runner.inbox.fresh.get("SurfaceCmd", 0))
        assert fresh == [1, 1, 1, 1]
        chk = runner.inbox.checker("SurfaceCmd")
        assert chk.counts["WRONG_SEQUENCE"] == chk.counts["REPEATED"] == 0, chk.counts
        assert runner._held == []
    finally:
        _close(buses, sender)


def test_what_is_held_never_exceeds_the_ticks_still_to_catch_up():
    """A loop that stays late while more arrives each tick than it takes does not build a
    backlog: a tick ``behind`` periods late holds at most ``behind`` frames of a message, and an
    on-time tick takes whatever is still held."""
    world, runner, buses, sender = _servo_runner(uuid.uuid4().hex[:8])
    try:
        counter = 0
        for k in range(20):
            _commands(world, sender, 3, first_counter=counter)
            counter += 3
            runner.realtime_tick(k, 2)
            assert len(runner._held) <= 2
        runner.realtime_tick(20)
        assert runner._held == []
        assert runner.inbox.stats.frames == 60
    finally:
        _close(buses, sender)


def test_catch_up_split():
    a, b = ("fbw", 0x100), ("fbw", 0x200)
    # three of a, one of b, an error frame (None), two periods behind: a's first frame now, its
    # newest two for the next ticks; b's only frame and the error frame now
    assert catch_up_split([a, b, a, None, a], 2) == [True, True, False, True, False]
    # five of a, one behind: four now, the newest one later
    assert catch_up_split([a] * 5, 1) == [True, True, True, True, False]
    assert catch_up_split([a, a], 0) == [True, True]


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
