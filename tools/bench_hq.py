"""Benchmark of the handling-qualities batch path: the default limit map and ``hq verify``.

Prints, for the default 10 x 10 CAP x zeta grid at crossovers 1 and 2 rad/s (200 runs of a 35 s
ROC task, no cache) the wall time against the 120 s goal, the run-ticks per second of the batch,
and as the baseline measured in the same run the single-aircraft node path (the offline bench,
unquantised, one run of 3 s) in run-ticks per second, with the ratio. ``--verify`` adds the default
``hq verify`` (12 settings + roll) against its 60 s goal.

    python tools/bench_hq.py [--grid 10x10] [--duration 35] [--workers 1] [--verify]
"""

from __future__ import annotations

import argparse
import tempfile
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", default="10x10")
    ap.add_argument("--duration", type=float, default=35.0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--verify", action="store_true")
    args = ap.parse_args()

    from vsis_hil.bench.run import run_bench
    from vsis_hil.config import load_config
    from vsis_hil.hq.limits import grid_values, settings_map

    # baseline: the node path, one aircraft, offline without quantisation
    base_cfg = load_config(overrides={"scenario": {"duration_s": 3.0}, "deployment": {"mode": "offline",
                                                                                       "quantise_offline": False},
                                      "logging": {"raw_frames": False}})
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        run_bench(base_cfg, tmp, figures=False)
        node_s = time.perf_counter() - t0
    node_rate = 3000 / node_s
    print(f"baseline  node path (run_bench offline, 1 run x 3 s):  {node_s:6.2f} s  {node_rate:9.0f} run-ticks/s")

    n_cap, n_zeta = (int(x) for x in args.grid.split("x"))
    cfg = load_config()
    t0 = time.perf_counter()
    m = settings_map(cfg, grid_values(0.1, 2.0, n_cap), grid_values(0.1, 2.0, n_zeta), (1.0, 2.0),
                     duration_s=args.duration, workers=args.workers, cache_dir=None, progress=True)
    wall = time.perf_counter() - t0
    runs = n_cap * n_zeta * 2
    rate = runs * args.duration * 1000 / wall
    print(f"hq limits {args.grid} x 2 crossovers ({runs} runs x {args.duration:g} s): {wall:6.1f} s "
          f"(goal 120 s: {'met' if wall <= 120 else 'NOT met'})  {rate:9.0f} run-ticks/s  "
          f"ratio to the node path {rate / node_rate:6.1f}x")
    limited = int((m.longest_s >= 0.2).sum())
    print(f"          runs with elevator saturation of 0.2 s or more: {limited} of {runs}")
    if args.verify:
        from vsis_hil.hq.verify import verify

        t0 = time.perf_counter()
        verify(cfg)
        wall = time.perf_counter() - t0
        print(f"hq verify, paper's 12 settings + roll:  {wall:6.1f} s (goal 60 s: {'met' if wall <= 60 else 'NOT met'})")


if __name__ == "__main__":
    main()
