#!/usr/bin/env python3
"""The HIL placement in real time: the servo emulators in their own process, every other node on
the bench's executive, over a real inter-process bus; against a baseline revision in the same run.

    python tools/bench_hil.py --interface udp_multicast [--duration 20] [--repeat 3] [--baseline REV] [--pin]

udp_multicast only inside a private loopback-only network namespace
(``VSIS_LOOPBACK_NS=1 loopback-ns python tools/bench_hil.py ...``); socketcan on a vcan0/vcan1
(``vcan-vm python tools/bench_hil.py --interface socketcan ...``). Each run starts
``vsis-hil node servo`` with the shipped ``hil`` preset (its buses moved to the interface), runs
the bench on the preset for ``--duration`` s, and reports:

- the executive's loop: deadline misses, lateness p99, tick compute p50 / p99, skipped ticks;
- the servo box's own loop: its deadline misses;
- watchdog trips: the servo interlock's transitions for a stale or failed command, a lost
  controller heartbeat or a lost crew stream (the bus or a loop too late, never the scenario)
  before the executive's last command (after it the bench has stopped: the servo box's
  watchdog ends every run), and the time the servos were engaged;
- the log's status.

``--baseline REV`` checks REV out into a temporary worktree and alternates its runs with the
current tree's; the table gives min / median of the repeats.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))
from bench_tick import run_snippet, trees as bench_trees  # noqa: E402  (the benchmarks' shared runner)

SNIPPET = r"""
import json, subprocess, sys, tempfile, time
from pathlib import Path
import yaml
iface, duration = sys.argv[1], float(sys.argv[2])
pin = len(sys.argv) > 3 and sys.argv[3] == "pin"
from vsis_hil.bench.run import run_bench
from vsis_hil.config import load_config, resolve_config_path
from vsis_hil.mcaplog.reader import McapLog
data = yaml.safe_load(resolve_config_path("hil").read_text())
if iface == "udp_multicast":
    data["buses"] = {"fbw": {"interface": "udp_multicast", "channel": "239.74.163.21", "kwargs": {"port": 43521}},
                     "sim": {"interface": "udp_multicast", "channel": "239.74.163.22", "kwargs": {"port": 43522}}}
else:
    data["buses"] = {"fbw": {"interface": "socketcan", "channel": "vcan0"},
                     "sim": {"interface": "socketcan", "channel": "vcan1"}}
data["scenario"]["duration_s"] = duration
data["deployment"]["startup_timeout_s"] = 60.0
with tempfile.TemporaryDirectory() as tmp:
    tmp = Path(tmp)
    cfg_path = tmp / "hil.yaml"
    servo_cfg = tmp / "servo.yaml"
    servo_cfg.write_text(yaml.safe_dump({**data, "deployment": {**data["deployment"], "rt_cpus": [1]}} if pin else data))
    if pin:
        data["deployment"]["rt_cpus"] = [0]
    cfg_path.write_text(yaml.safe_dump(data))
    servo = subprocess.Popen([sys.executable, "-m", "vsis_hil", "node", "servo", "--config", str(servo_cfg),
                              "--duration", str(duration + 15), "--log", str(tmp / "servo.mcap"),
                              "--summary", str(tmp / "servo.json")],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        res = run_bench(load_config(cfg_path), tmp / "run", figures=False)
    finally:
        servo.terminate()
        _, err = servo.communicate(timeout=60)
    sv = json.loads((tmp / "servo.json").read_text()) if (tmp / "servo.json").exists() else {}
    events = [(m.log_time_ns, m.data) for m in McapLog(tmp / "servo.mcap").messages(topics=["/events/servo"])
              if m.data.get("name") == "interlock"]
    # the executive's last command: a watchdog after it is the run's end (the bench stopped
    # sending), not a trip
    last_cmd_ns = McapLog(tmp / "run" / "run.mcap").topics()["/can/fbw/SurfaceCmd"].last_log_time_ns
ex = res.summary.get("executive", {}).get("timing", {})
watchdogs = {"COMMAND_STALE", "COMMAND_E2E_FAILED", "CONTROLLER_HEARTBEAT_LOST", "SP_PANEL_LOST", "EXP_STATION_LOST"}
trips = [e["reason"] for t, e in events if e.get("reason") in watchdogs and t < last_cmd_ns]
timing = sv.get("timing", {})
print(json.dumps({"miss_pct": 100 * ex.get("deadline_miss_rate", 0.0), "late_p99_us": ex.get("jitter_p99_us", 0.0),
                  "compute_p50_us": ex.get("compute_p50_us", 0.0), "compute_p99_us": ex.get("compute_p99_us", 0.0),
                  "skipped": ex.get("ticks_skipped", 0), "servo_miss_pct": 100 * timing.get("deadline_miss_rate", 0.0),
                  "trips": trips, "engaged_s": sv.get("active_s", 0.0),
                  "log_status": res.summary.get("log", {}).get("status", "n/a"),
                  "routing": res.summary.get("executive", {}).get("routing", "over the buses")}))
"""


def measure(tree: Path, iface: str, duration: float, pin: bool = False) -> dict:
    return run_snippet(tree, SNIPPET, [iface, str(duration)] + (["pin"] if pin else []))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--interface", choices=("udp_multicast", "socketcan"), default="udp_multicast")
    ap.add_argument("--duration", type=float, default=20.0, help="seconds per run")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline", help="git revision to compare against (checked out into a temporary worktree)")
    ap.add_argument("--pin", action="store_true",
                    help="pin the executive's loop to CPU 0 and the servo box's to CPU 1 (deployment.rt_cpus)")
    args = ap.parse_args()
    if args.interface == "udp_multicast" and os.environ.get("VSIS_LOOPBACK_NS") != "1":
        raise SystemExit("udp_multicast runs only inside a loopback-only network namespace: "
                         "VSIS_LOOPBACK_NS=1 loopback-ns python tools/bench_hil.py ...")
    if args.interface == "socketcan" and not Path("/sys/class/net/vcan0").exists():
        raise SystemExit("no vcan0 here: run it under vcan-vm (or after `vsis-hil vcan up`)")
    with bench_trees(args.baseline) as trees:
        _report(args, trees)


def _report(args, trees: dict) -> None:
    for tree in trees.values():  # a fresh checkout compiles its kernels first: not in a timed run
        measure(tree, args.interface, 2.0)
    results: dict[str, list[dict]] = {}
    for _ in range(args.repeat):
        for label, tree in trees.items():
            results.setdefault(label, []).append(measure(tree, args.interface, args.duration, args.pin))
    print(f"HIL preset over {args.interface}, {args.duration:g} s, {args.repeat} repeats (min / median); "
          f"load {os.getloadavg()[0]:.1f}" + ("; loops pinned: executive CPU 0, servo box CPU 1" if args.pin else ""))
    cols = [("miss_pct", "misses %", 2), ("late_p99_us", "late p99 us", 0), ("compute_p50_us", "compute p50", 0),
            ("compute_p99_us", "compute p99", 0), ("skipped", "skipped", 0), ("servo_miss_pct", "servo misses %", 2),
            ("engaged_s", "engaged s", 1)]
    print(f"{'tree':24s} " + " ".join(f"{h:>18s}" for _, h, _ in cols) + "  trips / log")
    for label, rs in results.items():
        cells = []
        for key, _h, d in cols:
            v = [r[key] for r in rs]
            cells.append(f"{min(v):.{d}f} / {statistics.median(v):.{d}f}")
        trips = [len(r["trips"]) for r in rs]
        print(f"{label:24s} " + " ".join(f"{c:>18s}" for c in cells)
              + f"  {trips} {sorted({t for r in rs for t in r['trips']})} / {rs[-1]['log_status']}")
        print(f"{'':24s} routing: {rs[-1]['routing']}")


if __name__ == "__main__":
    main()
