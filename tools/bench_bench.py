#!/usr/bin/env python3
"""Benchmark of the bench's time modes on the default scenario.

Prints simulated seconds per wall second, two ways: the run's own figure (``speed_x_realtime``:
the log's opening to its close, after the world is built) and the whole run "with the build"
(the log writer's process started ahead, as ``vsis-hil bench`` starts it, the configuration
loaded, the world built, the run, the measures). Rows: offline (frames through the codec and
logged; unquantised without frame logging, on the nodes and on the compiled engine), lock-step
(threads on vsis_local and on python-can virtual), and the real-time loop figures (deadline-miss
rate, p99 jitter per node) for the executive and thread placements. Inside a loopback-only
namespace (``loopback-ns``, ``VSIS_LOOPBACK_NS=1``) it adds lock-step and real time over
udp_multicast with one process per node.

    python tools/bench_bench.py [--duration 20] [--realtime 20] [--only offline,lockstep,realtime]
    VSIS_LOOPBACK_NS=1 bash ../shared/tools/loopback-ns python tools/bench_bench.py --only multicast

The machine is shared: run it on a quiet machine and compare figures of one run with each other.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import vsis_hil.hq.offline  # noqa: F401  (deployment.engine: compiled)
from vsis_hil.bench.run import run_bench
from vsis_hil.config import load_config
from vsis_hil.mcaplog.child import WriterChild

MC = {"fbw": {"interface": "udp_multicast", "channel": "239.74.163.1", "kwargs": {"port": 43401}},
      "sim": {"interface": "udp_multicast", "channel": "239.74.163.2", "kwargs": {"port": 43402}}}


def run(label: str, overrides: dict, out_root: str) -> dict:
    t0 = time.perf_counter()
    writer = WriterChild()  # started ahead, as `vsis-hil bench` starts it
    try:
        cfg = load_config(overrides=overrides)
        res = run_bench(cfg, os.path.join(out_root, label.replace(" ", "_")), figures=False, writer=writer)
    finally:
        writer.kill()  # (reaps it; stops it if the run never started)
    res.summary["call_s"] = time.perf_counter() - t0
    return res.summary


def show_speed(label: str, s: dict) -> None:
    m = s["metrics"]
    whole = s["scenario"]["duration_s"] / s["call_s"]
    print(f"{label:44s} {s['speed_x_realtime']:7.2f}x real time ({whole:6.2f}x with the build)   "
          f"perf ratio {m['performance_ratio']:.3f}")


def show_rt(label: str, s: dict) -> None:
    print(f"{label}:")
    for node, t in s.get("realtime", {}).items():
        if t.get("loops"):
            print(f"  {node:13s} misses {t['deadline_miss_rate']:8.3%}  jitter p99 {t['jitter_p99_us']:8.0f} us  "
                  f"mean {t['jitter_mean_us']:6.0f} us  compute {t['compute_mean_us']:5.0f} us")
    ev = [e["reason"] for e in s["metrics"].get("interlock_events", [])]
    print(f"  interlock events: {', '.join(ev) or 'none'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds of the speed runs")
    ap.add_argument("--realtime", type=float, default=20.0, help="wall seconds of the real-time runs")
    ap.add_argument("--only", default="offline,lockstep,realtime,multicast")
    args = ap.parse_args()
    parts = set(args.only.split(","))
    d = args.duration
    in_ns = os.environ.get("VSIS_LOOPBACK_NS") == "1"
    with tempfile.TemporaryDirectory() as tmp:
        if "offline" in parts:
            show_speed("offline, frames coded and logged", run("off q", {"scenario": {"duration_s": d},
                       "deployment": {"mode": "offline"}}, tmp))
            show_speed("offline, unquantised, no frame log", run("off raw", {"scenario": {"duration_s": d},
                       "deployment": {"mode": "offline", "quantise_offline": False}, "logging": {"raw_frames": False}}, tmp))
            show_speed("offline, unquantised, no frame log, compiled", run("off compiled", {"scenario": {"duration_s": d},
                       "deployment": {"mode": "offline", "quantise_offline": False, "engine": "compiled"},
                       "logging": {"raw_frames": False}}, tmp))
        if "lockstep" in parts:
            show_speed("lockstep, executive on vsis_local (default)", run("ls exec", {"scenario": {"duration_s": d},
                       "deployment": {"mode": "lockstep", "placement": "executive"}}, tmp))
            show_speed("lockstep, threads on vsis_local", run("ls local", {"scenario": {"duration_s": d},
                       "deployment": {"mode": "lockstep", "placement": "threads"}}, tmp))
            show_speed("lockstep, threads on python-can virtual", run("ls virtual", {"scenario": {"duration_s": d},
                       "deployment": {"mode": "lockstep", "placement": "threads"},
                       "buses": {"fbw": {"interface": "virtual", "channel": "b_fbw"},
                                 "sim": {"interface": "virtual", "channel": "b_sim"}}}, tmp))
        if "realtime" in parts:
            for placement in ("executive", "threads"):
                show_rt(f"realtime, {placement}, {args.realtime:g} s", run(f"rt {placement}", {
                    "scenario": {"duration_s": args.realtime},
                    "deployment": {"mode": "realtime", "placement": placement}}, tmp))
        if "multicast" in parts:
            if not in_ns:
                print("multicast: skipped (run inside loopback-ns with VSIS_LOOPBACK_NS=1)")
            else:
                show_speed("lockstep, processes over udp_multicast", run("ls mc", {"scenario": {"duration_s": d},
                           "buses": MC, "deployment": {"mode": "lockstep", "placement": "processes"}}, tmp))
                show_rt(f"realtime, processes over udp_multicast, {args.realtime:g} s", run("rt mc", {
                    "scenario": {"duration_s": args.realtime}, "buses": MC,
                    "deployment": {"mode": "realtime", "placement": "processes"}}, tmp))


if __name__ == "__main__":
    main()
