"""Benchmark of the plant: single-aircraft steps/s and batch aircraft-steps/s, against real time.

Run: ``python tools/bench_plant.py [--seconds S]``. The baseline of the batch figures is the
single-aircraft loop measured in the same run (N aircraft stepped one after another). Goals
(issue 3): one aircraft >= 50x real time at 1 kHz (50 000 steps/s), a batch of 1000 >= 5000x real
time in aggregate.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sim_plant.batch import batch_from_trims
from sim_plant.params import PlantParams
from sim_plant.simulator import PlantSimulator
from sim_plant.trim import trim

RATE_HZ = 1000.0


def _rate(fn, n_steps: int, repeat: int = 3) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn(n_steps)
        best = min(best, time.perf_counter() - t0)
    return n_steps / best


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per timing (default 2)")
    args = ap.parse_args(argv)
    n = int(args.seconds * RATE_HZ)
    params = PlantParams()
    t = trim(params, 4000.0, tas_m_s=110.0)
    u = t.inputs

    sim = PlantSimulator(params, t)

    def full(k):
        step = sim.step
        for _ in range(k):
            step(u)

    def dyn(k):
        sim.advance(u, k)

    rate_full = _rate(full, n)
    rate_dyn = _rate(dyn, n)
    print(f"single aircraft, dynamics only (PlantSimulator.advance): {rate_dyn:10.0f} steps/s = "
          f"{rate_dyn / RATE_HZ:6.1f}x real time (goal 50x)")
    print(f"single aircraft, full step with sensors (PlantSimulator.step): {rate_full:10.0f} steps/s = "
          f"{rate_full / RATE_HZ:6.1f}x real time")
    print()
    print(f"{'N':>6}  {'batch aircraft-steps/s':>22}  {'x real time':>11}  {'vs single loop':>14}")
    conds = [(2000.0, 90.0), (3000.0, 100.0), (4000.0, 110.0)]
    trims = [trim(params, a, tas_m_s=v) for a, v in conds]
    for N in (1, 100, 1000):
        model, X, U = batch_from_trims(params, [trims[i % 3] for i in range(N)])
        steps = max(20, int(n * 50 / N)) if N > 1 else max(200, n // 10)
        steps = min(steps, n)
        rate_b = N * _rate(lambda k: model.advance(X, U, k), steps)
        print(f"{N:>6}  {rate_b:>22.0f}  {rate_b / RATE_HZ:>11.1f}  {rate_b / rate_dyn:>13.2f}x")
    print()
    print("goal for N = 1000: 5000x real time in aggregate")


if __name__ == "__main__":
    main()
