#!/usr/bin/env python3
"""``vsis-hil log info`` on a bench log: answered from the summary section against reading every
record (``--full``), in the same run.

    python tools/bench_log_info.py [FILE] [--duration 60] [--repeat 3]

Without FILE it first writes the default bench's lock-step log of ``--duration`` s into a temporary
folder (about a minute for 60 s). Prints the file's size, min / median wall time of each way, the
ratio, and whether both give the same summary.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("file", nargs="?", help="an MCAP bench log (default: write one)")
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of the log written without FILE")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(args.file) if args.file else Path(tmp) / "run" / "run.mcap"
        if not args.file:
            subprocess.run([sys.executable, "-m", "vsis_hil", "bench", "--mode", "lockstep", "--duration",
                            str(args.duration), "--out", str(path.parent), "--quiet"], check=True,
                           stdout=subprocess.DEVNULL)
        from vsis_hil.mcaplog.info import summarize

        times = {"summary": [], "full": []}
        out = {}
        for _ in range(args.repeat):
            for way in times:
                t0 = time.perf_counter()
                out[way] = summarize(path, full=way == "full")
                times[way].append(time.perf_counter() - t0)
        print(f"{path}: {path.stat().st_size / 1e6:.1f} MB, {out['full']['messages']} messages, "
              f"{out['full']['duration_s']:.1f} s; {args.repeat} repeats (min / median)")
        for way, ts in times.items():
            print(f"  {way:8s} {min(ts):8.3f} / {statistics.median(ts):8.3f} s")
        ratio = statistics.median(times["full"]) / statistics.median(times["summary"])
        print(f"  full / summary = {ratio:.0f}x; same summary: {out['summary'] == out['full']}")


if __name__ == "__main__":
    main()
