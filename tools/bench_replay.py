"""Benchmark of frames-mode replay: real-time timing error and as-fast-as-possible speed.

Figures (goals from issue 8):

* real-time timing error, actual minus scheduled send time, p50/p99/max (goal: p99 within 1 ms),
  of ``vsis_hil.replay.player.replay_frames`` with normal scheduling and with SCHED_FIFO, against
  the baseline measured in the same run: python-can's own ``can.MessageSync`` (what ``can_player``
  uses) sending the same frames onto the same bus;
* as-fast-as-possible replay speed in frames/s and times real time (goal: >= 20x), against the bare
  send loop ``for m in frames: bus.send(m)`` on the same bus: python-can's ``virtual`` with and
  without a receiver on the channel (it deep-copies every frame once per receiver, which
  dominates), and the bench's ``vsis_local`` interface (one shared frame per send).

The recording is the synthetic climb/descent task (all periodic DBC messages at their cycle
times, about 7200 frames/s, both buses) unless ``--from FILE`` gives one. The host load average is
printed: on a shared host the scheduler, not the replay, sets the normal-priority figures.

Usage::

    python tools/bench_replay.py                  # 10 s real-time runs, 60 s AFAP
    python tools/bench_replay.py --duration 30 --from run.mcap
"""

from __future__ import annotations

import argparse
import os
import time
import uuid

import can
import numpy as np

from vsis_hil.replay.inputs import load_recording
from vsis_hil.replay.player import replay_frames
from vsis_hil.replay.synth import scripted_frames
from vsis_hil.replay.timing import TimingOptions


def buses(receivers: bool, interface: str = "virtual"):
    tag = uuid.uuid4().hex[:8]
    tx = {b: can.Bus(interface=interface, channel=f"bench_{b}_{tag}") for b in ("fbw", "sim")}
    rx = [can.Bus(interface=interface, channel=f"bench_{b}_{tag}") for b in ("fbw", "sim")] \
        if receivers else []
    return tx, rx


def close(*groups):
    for g in groups:
        for b in (g.values() if isinstance(g, dict) else g):
            b.shutdown()


def drain(rx) -> int:
    n = 0
    for b in rx:
        while b.recv(0) is not None:
            n += 1
    return n


def pct(e_s: np.ndarray) -> str:
    e = e_s * 1e6
    return (f"p50 {np.percentile(e, 50):8.0f} us   p99 {np.percentile(e, 99):8.0f} us   "
            f"max {e.max():8.0f} us")


def baseline_message_sync(frames, tx, gc_off: bool) -> np.ndarray:
    """python-can's MessageSync onto the same buses; error of each send against the schedule
    anchored at the first send. ``gc_off``: without the garbage collector, as replay_frames runs
    (a full collection over the frames of a long recording takes a good part of a second)."""
    import gc

    sent = np.empty(len(frames))
    t_first = frames[0].timestamp
    offsets = np.array([m.timestamp - t_first for m in frames])
    if gc_off:
        gc.disable()
    try:
        for i, m in enumerate(can.MessageSync(frames, timestamps=True, skip=3600.0)):
            tx[m.channel].send(m)
            sent[i] = time.perf_counter()
    finally:
        gc.enable()
    return sent - (sent[0] + offsets)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=10.0, help="real-time replay length, s")
    ap.add_argument("--afap-duration", type=float, default=60.0, help="log length of the AFAP runs, s")
    ap.add_argument("--from", dest="source", help="recording to replay instead of the synthetic task")
    args = ap.parse_args()

    if args.source:
        frames_all = load_recording(args.source).frames
    else:
        frames_all = scripted_frames(max(args.duration, args.afap_duration), noise=1.0, seed=1)
    t0 = frames_all[0].timestamp
    rt = [m for m in frames_all if m.timestamp - t0 <= args.duration]
    afap = [m for m in frames_all if m.timestamp - t0 <= args.afap_duration]
    rate = len(rt) / max(rt[-1].timestamp - t0, 1e-9)
    print(f"recording: {args.source or 'synthetic climb/descent task'}, {rate:.0f} frames/s "
          f"on {', '.join(sorted({m.channel for m in rt}))}")
    print(f"host: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start\n")

    print(f"real time, {args.duration:g} s of log ({len(rt)} frames), virtual buses with a receiver:")
    tx, rx = buses(True)
    try:
        base = baseline_message_sync(rt, tx, gc_off=False)
        drain(rx)
        print(f"  baseline can.MessageSync (can_player)   {pct(base)}")
        base = baseline_message_sync(rt, tx, gc_off=True)
        drain(rx)
        print(f"  baseline can.MessageSync, gc off        {pct(base)}")
        ours = replay_frames(rt, tx, TimingOptions())
        drain(rx)
        print(f"  replay_frames, normal scheduling        {pct(ours.error_s)}")
        fifo = None
        try:
            fifo = replay_frames(rt, tx, TimingOptions(rt_priority=20))
            drain(rx)
            print(f"  replay_frames, SCHED_FIFO 20            {pct(fifo.error_s)}")
        except Exception as err:  # no privilege for SCHED_FIFO on this host
            print(f"  replay_frames, SCHED_FIFO: not available ({err})")
        best = fifo if fifo is not None else ours
        p99_base = np.percentile(base, 99)
        p99 = np.percentile(best.error_s, 99)
        print(f"  p99 ratio baseline (gc off) / replay ({'FIFO' if fifo is not None else 'normal'}): "
              f"{p99_base / p99 if p99 > 0 else float('inf'):.1f}x; goal p99 <= 1000 us: "
              f"{'met' if p99 <= 1e-3 else 'NOT met'}")
    finally:
        close(tx, rx)

    print(f"\nas fast as possible, {args.afap_duration:g} s of log ({len(afap)} frames):")
    log_s = afap[-1].timestamp - afap[0].timestamp
    for interface, receivers in (("virtual", True), ("virtual", False), ("vsis_local", True)):
        tx, rx = buses(receivers, interface)
        try:
            sends = [tx[m.channel].send for m in afap]
            start = time.perf_counter()
            for s, m in zip(sends, afap):
                s(m)
            bare = time.perf_counter() - start
            drain(rx)
            rep = replay_frames(afap, tx, afap=True)
            drain(rx)
            ours = rep.wall_duration_s
            label = f"{interface}, {'a receiver' if receivers else 'no receiver'}"
            print(f"  {label:<24} bare send loop {len(afap) / bare:9.0f} frames/s ({log_s / bare:6.1f}x real time)"
                  f"   replay_frames {len(afap) / ours:9.0f} frames/s ({log_s / ours:6.1f}x real time)"
                  f"   overhead {ours / bare:4.2f}x")
        finally:
            close(tx, rx)
    print(f"\nhost load average {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
