"""Benchmark: one step of the VSS control law against a plain numpy 3x3 solve, same run.

The control law must leave room for bus I/O in its 1 ms period (goal: step under 50 us mean). The
inputs are a recorded closed-loop pitch-and-roll manoeuvre (plant with sensor noise, ideal
actuators, servos active), so every stage runs as in flight, including the occasional
recomputation of the effectiveness inverse. The baseline is ``numpy.linalg.solve`` of one 3x3
system, the matrix work eq. 11 would need without a cached inverse, timed the same way.

Run: ``python tools/bench_control.py [--steps N]``
"""

from __future__ import annotations

import argparse
import gc
import time

import numpy as np


def record_inputs(n: int):
    """Law inputs of a closed-loop manoeuvre: pitch doublet and roll pulse from trim."""
    from sim_plant.params import PlantParams
    from sim_plant.simulator import PlantSimulator
    from sim_plant.trim import trim

    from vsis_hil.control.design import trim_info_from_plant
    from vsis_hil.control.law import ControlLaw, LawInputs
    from vsis_hil.control.params import ControlParams

    pp = PlantParams()
    tr = trim(pp, 4000.0, tas_m_s=110.0)
    info, _ = trim_info_from_plant(pp, tr)
    law = ControlLaw(ControlParams(), info)
    sim = PlantSimulator(pp, tr)
    u = list(tr.inputs.as_tuple())
    out = sim.step(u)
    law.reset(LawInputs.from_readings(out.sensors, de_rad=u[0], da_rad=u[1], dr_rad=u[2]))
    inputs = []
    for k in range(n):
        t = k * 1e-3 % 10.0
        sp = 10.0 if 1.0 <= t < 2.0 else (-10.0 if 2.0 <= t < 3.0 else 0.0)
        sr = 4.0 if 4.0 <= t < 6.0 else 0.0
        x = LawInputs.from_readings(out.sensors, de_rad=u[0], da_rad=u[1], dr_rad=u[2], stick_pitch=sp,
                                    stick_roll=sr, hands_on=True, servo_active=True)
        inputs.append(x)
        cmd, _ = law.step(x, 1e-3)
        u[0], u[1], u[2] = cmd.de_cmd_rad, cmd.da_cmd_rad, cmd.dr_cmd_rad
        out = sim.step(u)
    return info, inputs


def time_calls(fn, args_list) -> np.ndarray:
    """Per-call wall time, ns (garbage collector off while timing, as in the 1 kHz loop's budget)."""
    clock = time.perf_counter_ns
    out = np.empty(len(args_list))
    gc.disable()
    try:
        for i, a in enumerate(args_list):
            t0 = clock()
            fn(a)
            out[i] = clock() - t0
    finally:
        gc.enable()
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000, help="law steps to time (default 20000)")
    args = ap.parse_args(argv)

    from vsis_hil.control.law import ControlLaw
    from vsis_hil.control.params import ControlParams

    info, inputs = record_inputs(args.steps)
    law = ControlLaw(ControlParams(), info)
    law.reset(inputs[0])
    for x in inputs[:1000]:          # warm-up
        law.step(x, 1e-3)
    law.reset(inputs[0])
    step_ns = time_calls(lambda x: law.step(x, 1e-3), inputs)

    rng = np.random.default_rng(0)
    mats = [rng.standard_normal((3, 3)) + 3 * np.eye(3) for _ in range(64)]
    vecs = [rng.standard_normal(3) for _ in range(64)]
    pairs = [(mats[i % 64], vecs[i % 64]) for i in range(args.steps)]
    solve = np.linalg.solve
    solve_ns = time_calls(lambda mv: solve(mv[0], mv[1]), pairs)

    def row(name, ns):
        return f"{name:<34} {ns.mean() / 1e3:8.2f} {np.percentile(ns, 50) / 1e3:8.2f} " \
               f"{np.percentile(ns, 99) / 1e3:8.2f} {ns.max() / 1e3:9.1f}"

    print(f"control law step vs numpy 3x3 solve, {args.steps} calls each (us)")
    print(f"{'':<34} {'mean':>8} {'median':>8} {'p99':>8} {'max':>9}")
    print(row("ControlLaw.step (full law)", step_ns))
    print(row("numpy.linalg.solve 3x3 (baseline)", solve_ns))
    print(f"ratio step / solve: mean {step_ns.mean() / solve_ns.mean():.1f}x, "
          f"p99 {np.percentile(step_ns, 99) / np.percentile(solve_ns, 99):.1f}x")
    goal = 50.0
    verdict = "meets" if step_ns.mean() / 1e3 < goal else "misses"
    print(f"goal: step under {goal:.0f} us mean -> {verdict} it ({step_ns.mean() / 1e3:.1f} us, "
          f"{100 * step_ns.mean() / 1e6:.1f} % of the 1 ms period)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
