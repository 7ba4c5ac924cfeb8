"""The run log holds every frame the nodes sent, stamped with the tick it was sent in (issue: the
lock-step log once lost most frames and bunched the rest at the logger's tick).

Every run's summary carries the senders' own transmit counters (``log.sent_frames``); the MCAP's
per-message counts must equal them, and a frame the writer could not take must show as dropped in
the status, never as ``ok``.
"""

from __future__ import annotations

import os
import time
from collections import Counter

import numpy as np
import pytest

from tests.helpers.tiers import MULTICAST_OK, MULTICAST_WHY
from vsis_hil.bench.run import run_bench
from vsis_hil.config import load_config
from vsis_hil.mcaplog.reader import McapLog, read_metadata
from vsis_hil.mcaplog.recorder import FrameRecorder, LogWriterProcess, decode_tables
from vsis_hil.protocol import load_protocol
from vsis_hil.schema import merge

SHORT = {"scenario": {"duration_s": 1.5, "task": {"start_s": 1.0},
                      "engage": {"sp_triggers_s": 0.2, "exp_triggers_s": 0.3, "hands_off_s": 0.5, "hands_on_s": 0.7}}}


def _counts(path):
    raw = Counter()
    decoded = Counter()
    for m in McapLog(path).messages("/can/"):
        bus, name = m.topic.split("/")[2:4]
        if name == "raw":
            raw[bus] += 1
        else:
            decoded[(bus, name)] += 1
    return raw, decoded


def _check_complete(res):
    log = res.summary["log"]
    assert log["status"] == "ok", log["status"]
    assert log["missing_frames"] == {} and log["dropped_frames"] == {}
    sent = log["sent_frames"]
    raw, decoded = _counts(res.mcap_path)
    for bus, counts in sent.items():
        assert raw[bus] == sum(counts.values()), bus
        for name, n in counts.items():
            assert decoded[(bus, name)] == n, (bus, name)
    return sent


@pytest.mark.parametrize("mode,placement", [("lockstep", "executive"), ("lockstep", "threads"),
                                            ("offline", "executive")])
def test_every_sent_frame_is_in_the_log(tmp_path, mode, placement):
    cfg = load_config(overrides=merge(SHORT, {"deployment": {"mode": mode, "placement": placement}}))
    res = run_bench(cfg, tmp_path, figures=False)
    sent = _check_complete(res)
    n_ticks = round(cfg.scenario.duration_s / cfg.control.dt_s)
    # the 1 kHz messages: once per tick, every tick
    assert sent["fbw"]["SurfaceCmd"] == n_ticks
    assert sent["sim"]["SensorRates"] == n_ticks
    if mode == "lockstep" and placement == "threads":
        assert sent["fbw"]["Clock"] == n_ticks + 1  # and the stop frame
        assert sent["fbw"]["ClockAck"] == 6 * n_ticks
    else:  # every node stepped in this process: no clock protocol on its private buses
        assert "Clock" not in sent["fbw"] and "ClockAck" not in sent["fbw"]


@pytest.mark.parametrize("placement", ["executive", "threads"])
def test_lockstep_frames_carry_their_send_tick(tmp_path, placement):
    cfg = load_config(overrides=merge(SHORT, {"deployment": {"mode": "lockstep", "placement": placement}}))
    res = run_bench(cfg, tmp_path, figures=False)
    t0 = int(read_metadata(res.mcap_path)["run"]["t0_ns"])
    log = McapLog(res.mcap_path)
    cmd = np.array([m.log_time_ns for m in log.messages(topics=["/can/fbw/SurfaceCmd"])])
    assert len(cmd) == round(cfg.scenario.duration_s / cfg.control.dt_s) and cmd[0] == t0
    assert np.all(np.diff(cmd) == 1_000_000)  # one per 1 ms tick, none bunched
    if placement == "executive":
        return
    clocks = [(m.log_time_ns, m.data["Tick"]) for m in log.messages(topics=["/can/sim/Clock"])]
    for t, tick in clocks[:-1]:
        assert t == t0 + tick * 1_000_000
    stop_t, stop_tick = clocks[-1]
    assert stop_tick == 0xFFFFFFFF and stop_t == t0 + (len(clocks) - 1) * 1_000_000
    # a node's reply to tick k is logged at tick k
    acks = [(m.log_time_ns, m.data["Tick"]) for m in log.messages(topics=["/can/fbw/ClockAck"])]
    assert all(t == t0 + k * 1_000_000 for t, k in acks)


def test_realtime_frames_are_complete_and_on_tick_times(tmp_path):
    cfg = load_config(overrides=merge(SHORT, {"deployment": {"mode": "realtime"}}))
    res = run_bench(cfg, tmp_path, figures=False)
    _check_complete(res)
    times = np.array([m.log_time_ns for m in McapLog(res.mcap_path).messages(topics=["/can/fbw/SurfaceCmd"])])
    steps = np.diff(times)
    # one frame per tick that ran; a tick skipped by a late loop leaves a gap of whole ticks
    assert np.all(steps % 1_000_000 == 0) and np.all(steps > 0)
    assert res.summary["executive"]["timing"]["loops"] > 0


def test_a_frame_the_writer_cannot_take_is_counted_and_named(tmp_path):
    protocol = load_protocol()
    w = LogWriterProcess(tmp_path / "x.mcap", ["fbw", "sim"], decode_tables(protocol, ["fbw", "sim"]))
    rec = w.recorder()
    # a recorder with no free block and no allowance: the bounded real-time case with the writer behind
    bounded = FrameRecorder(lambda *a: None, ["fbw", "sim"], lambda: None, max_blocks=0)
    w._recorders.append(bounded)
    for k in range(10):
        rec.frame(0, 0x709, bytes(2), k, k * 1_000_000)
        bounded.frame(1, 0x705, bytes(2), k, k * 1_000_000)
    stats = w.close()
    assert stats["dropped_frames"] == {"sim": 10}
    assert stats["status"].startswith("frames dropped: 10 (sim 10)")
    assert "frames dropped" in read_metadata(tmp_path / "x.mcap")["logger_stats"]["status"]
    assert stats["frames"] == {"fbw": 10}


def test_an_unknown_frame_is_logged_raw_and_counted(tmp_path):
    protocol = load_protocol()
    w = LogWriterProcess(tmp_path / "x.mcap", ["fbw"], decode_tables(protocol, ["fbw"]))
    rec = w.recorder()
    rec.frame(0, 0x7FF, b"\x01\x02", 0, 5000)    # not in the DBC
    rec.frame(0, 0x040, b"\x01\x02", 1, 6000)    # SurfaceCmd with the wrong length
    stats = w.close()
    assert stats["undecodable_frames"] == {"fbw": 2}
    raw, decoded = _counts(tmp_path / "x.mcap")
    assert raw["fbw"] == 2 and not decoded
    # each reported at its frame's log time (a lock-step log's timeline, not the writer's clock)
    events = {m.data["id"]: m.log_time_ns for m in McapLog(tmp_path / "x.mcap").messages(topics=["/events/logger"])}
    assert events == {0x7FF: 5000, 0x040: 6000}


def test_the_writer_finishes_the_file_when_the_bench_process_dies(tmp_path):
    protocol = load_protocol()
    w = LogWriterProcess(tmp_path / "x.mcap", ["fbw"], decode_tables(protocol, ["fbw"]))
    rec = w.recorder()
    for k in range(100):
        rec.frame(0, 0x709, bytes(2), k, k * 1_000_000)
    rec.handoff()
    w.abort()  # as when the bench is killed: the child sees its input end
    w._sender.join(5)
    w._proc.wait(10)
    log = McapLog(tmp_path / "x.mcap")
    assert log.complete
    assert read_metadata(tmp_path / "x.mcap")["logger_stats"]["status"].startswith("interrupted")


def test_a_writer_that_stops_answering_is_named_not_waited_for(tmp_path):
    """A writer child that hangs (stopped here) does not hang the bench's close: after its timeout
    it is killed and the error says so."""
    import signal

    from vsis_hil.errors import VsisError

    protocol = load_protocol()
    w = LogWriterProcess(tmp_path / "x.mcap", ["fbw"], decode_tables(protocol, ["fbw"]))
    w.recorder().frame(0, 0x709, bytes(2), 0, 0)
    os.kill(w._proc.pid, signal.SIGSTOP)
    t0 = time.monotonic()
    with pytest.raises(VsisError, match=r"writer exit -9\): no answer within 1 s, killed"):
        w.close(timeout_s=1.0)
    assert time.monotonic() - t0 < 30  # a hang guard: the close returns after its 1 s timeout

@pytest.mark.multicast
@pytest.mark.skipif(not MULTICAST_OK, reason=MULTICAST_WHY)
def test_processes_lockstep_log_is_complete(tmp_path):
    buses = {"fbw": {"interface": "udp_multicast", "channel": "239.74.163.5", "kwargs": {"port": 43505}},
             "sim": {"interface": "udp_multicast", "channel": "239.74.163.6", "kwargs": {"port": 43506}}}
    cfg = load_config(overrides=merge(SHORT, {"deployment": {"mode": "lockstep", "placement": "processes",
                                                             "startup_timeout_s": 60.0},
                                              "buses": buses}))
    res = run_bench(cfg, tmp_path, figures=False)
    _check_complete(res)
