#!/usr/bin/env python3
"""``vsis-hil log info`` on a bench log: answered from the summary section against reading every
record (``--full``), and against a baseline revision's summary path, in the same run.

    python tools/bench_log_info.py [FILE] [--duration 60] [--repeat 3] [--baseline REV] [--no-full]

Without FILE it first writes the default bench's lock-step log of ``--duration`` s with the current
tree into a temporary folder (about half a minute for 60 s). Each way is timed in a fresh
interpreter on the tree's code (``summarize()`` in the process, and the whole ``vsis-hil log info``
command as a user starts it), the ways alternating in every repeat so that a shared, noisy machine
treats them alike. ``--baseline REV`` checks REV out into a temporary worktree and times its
summary path on the same file. Prints the file's size, min / median of each way, the ratios, and
whether every way gives the same summary.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_tick import ROOT, run_snippet, trees  # noqa: E402

SNIPPET = r"""
import hashlib, json, subprocess, sys, time
path, full = sys.argv[1], sys.argv[2] == "full"
t0 = time.perf_counter()
from vsis_hil.mcaplog.info import summarize
t1 = time.perf_counter()
info = summarize(path, full=full)
t2 = time.perf_counter()
cmd = [sys.executable, "-m", "vsis_hil", "log", "info", path] + (["--full"] if full else [])
t3 = time.perf_counter()
subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
t4 = time.perf_counter()
# the summary without what differs by design between revisions' files and readers: the logger's
# own counts, and the metadata names
key = {k: v for k, v in info.items() if k not in ("logger_stats", "metadata")}
print(json.dumps({"import_s": t1 - t0, "summarize_s": t2 - t1, "command_s": t4 - t3,
                  "messages": info["messages"], "duration_s": info["duration_s"],
                  "digest": hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("file", nargs="?", help="an MCAP bench log (default: write one)")
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of the log written without FILE")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline", help="git revision whose summary path is timed too (a temporary worktree)")
    ap.add_argument("--no-full", action="store_true", help="skip the full record walk (tens of seconds a repeat)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp, trees(args.baseline) as run_trees:
        path = Path(args.file).resolve() if args.file else Path(tmp) / "run" / "run.mcap"
        if not args.file:
            subprocess.run([sys.executable, "-m", "vsis_hil", "bench", "--mode", "lockstep", "--duration",
                            str(args.duration), "--out", str(path.parent), "--quiet", "--no-figures"],
                           check=True, stdout=subprocess.DEVNULL, cwd=ROOT, env=_env(ROOT))
        ways = [(label, tree, "summary") for label, tree in run_trees.items()]
        if not args.no_full:
            ways.append(("current --full", ROOT, "full"))
        times: dict[str, dict[str, list]] = {w[0]: {"summarize_s": [], "command_s": []} for w in ways}
        out: dict[str, dict] = {}
        for _ in range(args.repeat):
            for label, tree, how in ways:
                r = run_snippet(tree, SNIPPET, [str(path), how])
                out[label] = r
                for k in times[label]:
                    times[label][k].append(r[k])
        first = out[ways[0][0]]
        print(f"{path}: {path.stat().st_size / 1e6:.1f} MB, {first['messages']} messages, "
              f"{first['duration_s']:.1f} s; {args.repeat} repeats, min / median [s]")
        print(f"  {'way':34s} {'summarize()':>19s} {'vsis-hil log info':>19s}")
        for label, ts in times.items():
            print(f"  {label:34s} {min(ts['summarize_s']):8.3f} / {statistics.median(ts['summarize_s']):8.3f}"
                  f" {min(ts['command_s']):8.3f} / {statistics.median(ts['command_s']):8.3f}")
        cur = statistics.median(times["current"]["summarize_s"])
        for label, ts in times.items():
            if label != "current":
                print(f"  {label} / current (summarize, median): {statistics.median(ts['summarize_s']) / cur:.1f}x")
        print(f"  same summary every way: {len({r['digest'] for r in out.values()}) == 1}")


def _env(tree: Path) -> dict:
    return dict(os.environ, PYTHONPATH=str(tree))


if __name__ == "__main__":
    main()
