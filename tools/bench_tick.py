#!/usr/bin/env python3
"""CPU per tick of all bench nodes in one process, against a baseline revision in the same run.

One tick of the default scenario with every node in this process: the offline router (frames
encoded, protected, E2E-checked, decoded and logged raw + decoded) and the lock-step executive on
``vsis_local`` (the same plus the buses, the clock and its acknowledgements). The figure is the
CPU time of the bench process spent in the tick loop (``OfflineRouter.run`` /
``LockstepExecutive.run``, all its threads) divided by the ticks; the MCAP writer's CPU, where it
runs in a child process, is printed beside it. Also the whole run's wall time and speed.

    python tools/bench_tick.py [--duration 10] [--repeat 3] [--baseline REV] [--only offline,lockstep]

``--baseline REV`` checks REV (a git revision, e.g. ``HEAD~5``) out into a temporary worktree and
runs the same measurement on it in the same session, alternating with the current tree, so the
ratio holds on a shared, noisy machine; the table gives min and median of the repeats.

``--nodes`` also times each node logic's ``step`` inside the offline runs (wall time per tick),
which shows what the node glue costs apart from the frame path around it.

``--only realtime`` runs the default scenario in real time on the executive (every node on one
1 ms loop) and reports the loop's deadline-miss rate and compute time per tick (p50, p99) instead,
and the loop's lateness (p99, max) and skipped ticks, and the median compute by tick % 20 (where the 10 and 20 ms messages and the diagnostics fall).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

SNIPPET = r"""
import json, os, resource, sys, tempfile, time
mode, duration = sys.argv[1], float(sys.argv[2])
from vsis_hil.config import load_config
from vsis_hil.bench import run as runmod
import vsis_hil.nodes.offline as off
try:  # the schedulers' room; a baseline revision may keep them in vsis_hil.nodes.runner
    import vsis_hil.runtime.lockstep as ls
    import vsis_hil.runtime.realtime as rt
except ImportError:
    import vsis_hil.nodes.runner as ls
    rt = ls
loop = {}
def timed(cls, name):
    orig = getattr(cls, name)
    def wrapper(self, *a, **k):
        c0, w0 = time.process_time(), time.perf_counter()
        try:
            return orig(self, *a, **k)
        finally:
            loop["cpu_s"] = time.process_time() - c0
            loop["wall_s"] = time.perf_counter() - w0
    setattr(cls, name, wrapper)
timed(off.OfflineRouter, "run")
timed(ls.LockstepExecutive, "run")
executive = {}
def keep(cls):
    orig = cls.run
    def ex_run(self, *a, **k):
        executive["ex"] = self
        return orig(self, *a, **k)
    cls.run = ex_run
# the real-time executive over the buses, and (where the tree has it) the one that routes the frames itself
for cls in (getattr(rt, "Executive", None), getattr(rt, "RoutedExecutive", None)):
    if cls is not None:
        keep(cls)
steps = {}
if os.environ.get("BENCH_TICK_NODES"):  # each node logic's step, timed inside the offline router
    _router_init = off.OfflineRouter.__init__
    def router_init(self, *a, **k):
        _router_init(self, *a, **k)
        for lg in self.logics:
            def step(tick, inbox, f=lg.step, name=lg.name):
                t = time.perf_counter_ns()
                try:
                    return f(tick, inbox)
                finally:
                    steps[name] = steps.get(name, 0) + time.perf_counter_ns() - t
            lg.step = step
    off.OfflineRouter.__init__ = router_init
cfg = load_config(overrides={"scenario": {"duration_s": duration}, "deployment": {"mode": mode}})
with tempfile.TemporaryDirectory() as tmp:
    w0 = time.perf_counter()
    res = runmod.run_bench(cfg, tmp, figures=False)
    wall = time.perf_counter() - w0
children = resource.getrusage(resource.RUSAGE_CHILDREN)
ticks = round(duration / cfg.control.dt_s)
ex = res.summary.get("executive", {}).get("timing", {})
by_phase = []
if "ex" in executive:  # the executive's compute per tick, median by tick % 20 (the message schedule)
    timing = executive["ex"].timing
    by_phase = (timing.compute_by_phase(20) if hasattr(timing, "compute_by_phase")
                else [float(sum(timing._comp[r: timing.loops: 20]) / max(1, len(timing._comp[r: timing.loops: 20])) / 1e3)
                      for r in range(20)])  # a baseline without tick records: by loop index, means
print(json.dumps({"miss_pct": 100 * ex.get("deadline_miss_rate", 0.0), "compute_p50_us": ex.get("compute_p50_us", 0.0),
                  "compute_p99_us": ex.get("compute_p99_us", 0.0), "compute_by_phase_us": by_phase,
                  "late_p99_us": ex.get("jitter_p99_us", 0.0), "late_max_us": ex.get("jitter_max_us", 0.0),
                  "skipped": ex.get("ticks_skipped", 0),
                  "tick_cpu_us": loop.get("cpu_s", 0.0) / ticks * 1e6, "loop_wall_s": loop.get("wall_s", 0.0),
                  "child_cpu_us": (children.ru_utime + children.ru_stime) / ticks * 1e6,
                  "run_wall_s": wall, "speed_x": duration / wall,
                  "log_status": res.summary.get("log", {}).get("status", "n/a"),
                  "node_step_us": {n: v / ticks / 1e3 for n, v in steps.items()}}))
"""


def run_snippet(tree: Path, snippet: str, argv: list[str], env_extra: dict | None = None) -> dict:
    """Run ``snippet`` with ``argv`` in a fresh interpreter on ``tree``'s code; its last output line
    is JSON (the benchmarks under tools/ share this and :func:`trees`)."""
    env = dict(os.environ, PYTHONPATH=str(tree), **(env_extra or {}))
    out = subprocess.run([sys.executable, "-c", snippet, *argv], cwd=tree, env=env, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"{tree} {' '.join(argv)}: failed\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


@contextlib.contextmanager
def trees(baseline: str | None):
    """``{label: tree}``: the current tree, and with ``baseline`` that revision checked out into a
    temporary worktree first (removed afterwards)."""
    if not baseline:
        yield {"current": ROOT}
        return
    tmp = tempfile.mkdtemp(prefix="vsis-baseline-")
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", tmp, baseline], check=True)
    try:
        yield {f"baseline {baseline}": Path(tmp), "current": ROOT}
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", tmp], check=False)


def measure(tree: Path, mode: str, duration: float, nodes: bool = False) -> dict:
    return run_snippet(tree, SNIPPET, [mode, str(duration)], {"BENCH_TICK_NODES": "1"} if nodes else None)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline", help="git revision to compare against (checked out into a temporary worktree)")
    ap.add_argument("--only", default="offline,lockstep")
    ap.add_argument("--nodes", action="store_true",
                    help="also time each node logic's step in the offline runs (wall time per tick, "
                         "its wrapper ~0.3 us included)")
    args = ap.parse_args()
    modes = args.only.split(",")
    with trees(args.baseline) as run_trees:
        _report(args, modes, run_trees)


def _report(args, modes, by_label: dict) -> None:
    # a fresh checkout (the baseline's worktree) compiles the numeric kernels on its first run,
    # partly inside the tick loop: one short run per tree fills its cache before anything counts
    for tree in by_label.values():
        measure(tree, "offline", 0.5)
    results: dict[tuple[str, str], list[dict]] = {}
    for _ in range(args.repeat):
        for mode in modes:
            for label, tree in by_label.items():
                results.setdefault((label, mode), []).append(
                    measure(tree, mode, args.duration, nodes=args.nodes and mode == "offline"))
    print(f"{args.duration:g} s of the default scenario, {args.repeat} repeats (min / median)")
    rt = [(k, rs) for k, rs in results.items() if k[1] == "realtime"]
    results = {k: rs for k, rs in results.items() if k[1] != "realtime"}
    if rt:
        print(f"{'tree':24s} {'mode':9s} {'misses %':>16s} {'late p99 us':>16s} {'late max us':>18s} "
              f"{'compute p50 us':>16s} {'compute p99 us':>16s} {'skipped':>10s}")
        for (label, mode), rs in rt:
            def mr(key):
                v = [r.get(key, float("nan")) for r in rs]
                return f"{min(v):7.2f} / {statistics.median(v):6.2f}"
            print(f"{label:24s} {mode:9s} {mr('miss_pct'):>16s} {mr('late_p99_us'):>16s} {mr('late_max_us'):>18s} "
                  f"{mr('compute_p50_us'):>16s} {mr('compute_p99_us'):>16s} "
                  f"{max(r.get('skipped', 0) for r in rs):>10d}")
        for (label, mode), rs in rt:
            phases = [statistics.median(r["compute_by_phase_us"][i] for r in rs) for i in range(20)]
            print(f"{label:24s} compute p50 us by tick % 20: " + " ".join(f"{v:.0f}" for v in phases))
        if args.baseline:
            b = statistics.median(r["compute_p50_us"] for r in rt[0][1])
            c = statistics.median(r["compute_p50_us"] for r in rt[1][1])
            print(f"realtime: compute p50 current / baseline = {c / b:.3f}")
        modes = [m for m in modes if m != "realtime"]
    if results:
        print(f"{'tree':24s} {'mode':9s} {'tick CPU us':>16s} {'writer CPU us':>16s} {'run x real time':>18s}  log")
        for (label, mode), rs in results.items():
            def mm(key):
                v = [r[key] for r in rs]
                return f"{min(v):7.1f} / {statistics.median(v):6.1f}"
            best = max(r["speed_x"] for r in rs)
            print(f"{label:24s} {mode:9s} {mm('tick_cpu_us'):>16s} {mm('child_cpu_us'):>16s} "
                  f"{best:8.2f} / {statistics.median(r['speed_x'] for r in rs):5.2f}  {rs[-1]['log_status']}")
        for (label, mode), rs in results.items():
            names = sorted({n for r in rs for n in r.get("node_step_us", {})})
            if names:
                cells = []
                for n in names:
                    v = [r["node_step_us"].get(n, 0.0) for r in rs]
                    cells.append(f"{n} {min(v):.1f} / {statistics.median(v):.1f}")
                print(f"{label:24s} node step us (min / median): " + ", ".join(cells))
        if args.baseline:
            for mode in modes:
                base = statistics.median(r["tick_cpu_us"] for r in results[(f"baseline {args.baseline}", mode)])
                cur = statistics.median(r["tick_cpu_us"] for r in results[("current", mode)])
                print(f"{mode}: tick CPU current / baseline = {cur / base:.3f} ({base / cur:.1f}x less)")


if __name__ == "__main__":
    main()
