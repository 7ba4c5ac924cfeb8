#!/usr/bin/env python3
"""Benchmark of the batch path (``hq limits``) against the node path, and against a baseline revision.

Prints, for the default 10 x 10 CAP x zeta grid at crossovers 1 and 2 rad/s (200 runs of a 35 s
ROC task, no cache): the wall time of the map against the 120 s goal, its aggregate real-time
factor (simulated run-seconds per wall second; goal 2,000x on 2 cores), the share of the
wall time spent in the batch's compiled loop (the rest is the set-up: configurations, trims,
reference models and pilot designs per run), and as the baseline measured in the same run the
single-aircraft node path (the offline bench, unquantised, one run of 3 s) in run-ticks per
second, with the ratio. ``--verify`` adds the default ``hq verify`` (12 settings + roll) against
its 60 s goal.

    python tools/bench_hq.py [--grid 10x10] [--duration 35] [--workers 1] [--repeat 1] [--baseline REV] [--verify]

``--baseline REV`` checks REV out into a temporary worktree and alternates its maps with the
current tree's (each in a fresh interpreter, warmed by one small map first so neither pays the
kernels' compilation inside the timing); the table gives min / median of the repeats.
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
import json, sys, tempfile, time
grid, duration, workers, verify = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), sys.argv[4] == "1"
from vsis_hil.bench.run import run_bench
from vsis_hil.config import load_config
from vsis_hil.hq import batch as hb
from vsis_hil.hq.limits import grid_values, settings_map
n_cap, n_zeta = (int(x) for x in grid.split("x"))
cfg = load_config()
# warm: one small map (kernels loaded or compiled outside the timing)
settings_map(cfg, [0.5], [0.5], (2.0,), duration_s=1.0, workers=1, cache_dir=None)
kernel_s = []
orig = hb.BatchBench.run
def timed(self, *a, **k):
    res = orig(self, *a, **k)
    kernel_s.append(res.wall_s)
    return res
hb.BatchBench.run = timed
base_cfg = load_config(overrides={"scenario": {"duration_s": 3.0}, "deployment": {"mode": "offline",
                                  "quantise_offline": False}, "logging": {"raw_frames": False}})
with tempfile.TemporaryDirectory() as tmp:
    run_bench(base_cfg, tmp, figures=False)      # warm the node path
    t0 = time.perf_counter()
    run_bench(base_cfg, tmp, figures=False)
    node_s = time.perf_counter() - t0
t0 = time.perf_counter()
m = settings_map(cfg, grid_values(0.1, 2.0, n_cap), grid_values(0.1, 2.0, n_zeta), (1.0, 2.0),
                 duration_s=duration, workers=workers, cache_dir=None)
wall = time.perf_counter() - t0
out = {"node_rate": 3000 / node_s, "wall_s": wall, "kernel_s": sum(kernel_s), "runs": n_cap * n_zeta * 2,
       "limited": int((m.longest_s >= 0.2).sum())}
if verify:
    from vsis_hil.hq.verify import verify as hq_verify
    t0 = time.perf_counter()
    hq_verify(cfg)
    out["verify_s"] = time.perf_counter() - t0
print(json.dumps(out))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--grid", default="10x10")
    ap.add_argument("--duration", type=float, default=35.0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--baseline", help="git revision to compare against (checked out into a temporary worktree)")
    ap.add_argument("--verify", action="store_true")
    args = ap.parse_args()
    argv = [args.grid, str(args.duration), str(args.workers), "1" if args.verify else "0"]
    results: dict[str, list[dict]] = {}
    with bench_trees(args.baseline) as tr:
        for _ in range(args.repeat):
            for label, tree in tr.items():
                results.setdefault(label, []).append(run_snippet(tree, SNIPPET, argv))
    load = os.getloadavg()[0]

    def mm(vals, fmt):
        return f"{fmt.format(min(vals))} / {fmt.format(statistics.median(vals))}"

    print(f"hq limits {args.grid} x 2 crossovers, {args.duration:g} s runs, {args.repeat} repeats (min / median); "
          f"load {load:.1f} on {os.cpu_count()} CPUs")
    print(f"{'tree':28s} {'map wall s':>15s} {'x real time':>17s} {'in the loop':>15s} {'node path tick/s':>18s} "
          f"{'batch / node':>15s}")
    for label, rs in results.items():
        runs = rs[0]["runs"]
        walls = [r["wall_s"] for r in rs]
        xrt = [runs * args.duration / w for w in walls]
        share = [100 * r["kernel_s"] / r["wall_s"] for r in rs]
        node = [r["node_rate"] for r in rs]
        ratio = [runs * args.duration * 1000 / r["wall_s"] / r["node_rate"] for r in rs]
        print(f"{label:28s} {mm(walls, '{:6.1f}'):>15s} {mm(xrt, '{:6.0f}'):>17s} {mm(share, '{:4.0f} %'):>15s} "
              f"{mm(node, '{:7.0f}'):>18s} {mm(ratio, '{:5.0f}x'):>15s}")
        if args.verify:
            print(f"{'':28s} hq verify: {mm([r['verify_s'] for r in rs], '{:.1f}')} s (goal 60 s)")
    best = min(r["wall_s"] for r in results["current"])
    print(f"goal: default map <= 120 s: {'met' if best <= 120 else 'NOT met'}; aggregate >= 2000x real time: "
          f"{'met' if results['current'][0]['runs'] * args.duration / best >= 2000 else 'NOT met'}")
    print(f"runs with elevator saturation of 0.2 s or more: {results['current'][0]['limited']} of "
          f"{results['current'][0]['runs']}")


if __name__ == "__main__":
    main()
