"""Benchmark of the servo emulator's cores: cost of one step per axis, in microseconds.

Run: ``python tools/bench_servo.py [--steps N]``. The servo runs at 1 kHz per axis, so a step must
cost a small fraction of 1000 us. Rows:

- node path: what :class:`vsis_hil.nodes.servo.ServoNode` does per tick, the input rows written
  field by field and one :meth:`ServoBank.step_arrays` call (2 axes, and 3 with the rudder);
- the public tuple API (:func:`servo_emulator.model.step`, :class:`ServoAxis` with the first order);
- batch path: :class:`vsis_hil.hq.vservo.BatchServoAxis` for N runs, per run;
- the engage interlock (:func:`servo_emulator.interlock.step`), the other model the node steps.

The baseline, measured in the same run, is the same code with the kernels interpreted: this
script re-runs itself in a subprocess under ``NUMBA_DISABLE_JIT=1``; the ratio is baseline / jit.
The cold compile time of the kernels is measured in a subprocess with an empty numba cache
(``NUMBA_CACHE_DIR`` pointed at a fresh directory, the project's cache untouched), then the load
time from that cache in a second one.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

DT = 1e-3
BATCH_SIZES = (1, 64, 512)

#: cold-start probe: import, prepare and one call of every kernel path, timed
_COMPILE_PROBE = r"""
import json, time
t0 = time.perf_counter()
c0 = time.process_time()
import numba
from servo_emulator import model
from servo_emulator.bank import ServoAxis, ServoBank
from servo_emulator.params import ServoParams, ElevatorServoParams
from vsis_hil.hq.vservo import BatchServoAxis
t1 = time.perf_counter()
bank = ServoBank(ServoParams(), 1e-3)
bank.step_arrays()
t2 = time.perf_counter()
p = ElevatorServoParams()
model.step(model.prepare(p, 1e-3), model.initial_state(p), model.AxisInputs(engaged=True), 1e-3)
ServoAxis(p, 1e-3, model="first_order").step(model.AxisInputs(engaged=True))
BatchServoAxis(p, 4, 1e-3).step(0.0, 0.0, 0.0, True, 0.0)
t3 = time.perf_counter()
c3 = time.process_time()
print(json.dumps({"import_s": t1 - t0, "bank_first_call_s": t2 - t1, "other_paths_s": t3 - t2,
                  "cpu_s": c3 - c0}))
"""


def _best_us(fn, n: int, repeat: int) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn(n)
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


def measure(steps: int, repeat: int) -> dict[str, tuple[float, int]]:
    """{row: (us per call, axes per call)} for every benchmark row."""
    from servo_emulator import interlock, model
    from servo_emulator.bank import ServoAxis, ServoBank
    from servo_emulator.interlock import InterlockInputs
    from servo_emulator.model import I_ALT, I_CMD, I_ENGAGED, I_FAULT, I_FORCE, I_H, I_MECH, AxisInputs
    from servo_emulator.params import ElevatorServoParams, InterlockParams, RudderServoParams, ServoParams
    from vsis_hil.hq.vservo import BatchServoAxis

    cmds = [0.02 * math.sin(0.01 * i) for i in range(steps)]
    rows: dict[str, tuple[float, int]] = {}

    def node_path(bank):
        u, o = bank.inputs, bank.outputs
        axes = range(len(bank.names))

        def run(k):
            for i in range(k):
                c = cmds[i]
                for a in axes:
                    u[a, I_CMD] = c
                    u[a, I_H] = -8560.0 * o.item(a, 0)
                    u[a, I_ALT] = 3962.0
                    u[a, I_ENGAGED] = 1.0
                    u[a, I_MECH] = 0.0
                    u[a, I_FAULT] = 0.0
                    u[a, I_FORCE] = 0.0
                bank.step_arrays()
        return run

    bank2 = ServoBank(ServoParams(), DT)
    bank3 = ServoBank(ServoParams(rudder=RudderServoParams()), DT)
    rows["node path, 2 axes (inputs rows + ServoBank.step_arrays)"] = (_best_us(node_path(bank2), steps, repeat), 2)
    rows["node path, 3 axes (inputs rows + ServoBank.step_arrays)"] = (_best_us(node_path(bank3), steps, repeat), 3)

    p = ElevatorServoParams()
    coeffs = model.prepare(p, DT)

    def tuple_api(k):
        s = model.initial_state(p)
        step = model.step
        for i in range(k):
            out, s = step(coeffs, s, AxisInputs(cmd_rad=cmds[i], hinge_moment_nm=-8560.0 * s.surface_rad,
                                                pressure_alt_m=3962.0, engaged=True), DT)

    def first_order(k):
        axis = ServoAxis(p, DT, model="first_order")
        for i in range(k):
            axis.step(AxisInputs(cmd_rad=cmds[i], hinge_moment_nm=-10.0, engaged=True))

    rows["non-linear axis, engaged (model.step, tuples)"] = (_best_us(tuple_api, steps, repeat), 1)
    rows["first order + non-linear (ServoAxis.step, tuples)"] = (_best_us(first_order, steps, repeat), 1)

    for n in BATCH_SIZES:
        batch = BatchServoAxis(p, n, DT)
        cmd = np.linspace(-0.05, 0.05, n)
        alt = np.full(n, 3962.0)

        def batch_run(k, batch=batch, cmd=cmd, alt=alt):
            for _ in range(k):
                batch.step(cmd, -8560.0 * cmd, alt, True, 0.0)

        k = max(20, steps // n)
        rows[f"batch path, N = {n} (BatchServoAxis.step)"] = (_best_us(batch_run, k, repeat), n)

    ip = InterlockParams()
    active = InterlockInputs(True, True, True, True, hands_on=False, cmd_ok=True, heartbeat_ok=True)

    def lock(k):
        st = interlock.initial_state()
        step = interlock.step
        for _ in range(k):
            out, st = step(ip, st, active)

    rows["engage interlock (interlock.step, not compiled)"] = (_best_us(lock, steps, repeat), 1)
    return rows


def _child(args: list[str], env_extra: dict[str, str]) -> str:
    env = dict(os.environ, **env_extra)
    res = subprocess.run([sys.executable, *args], env=env, capture_output=True, text=True, check=True)
    return res.stdout.strip().splitlines()[-1]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000, help="axis steps per timing (default 20000)")
    ap.add_argument("--repeat", type=int, default=5, help="timings per row, best kept (default 5)")
    ap.add_argument("--child", action="store_true", help="print this process's rows as JSON (used for the baseline)")
    args = ap.parse_args(argv)

    if args.child:
        print(json.dumps(measure(args.steps, args.repeat)))
        return

    with tempfile.TemporaryDirectory(prefix="numba-cold-") as cache:
        cold = json.loads(_child(["-c", _COMPILE_PROBE], {"NUMBA_CACHE_DIR": cache}))
        warm = json.loads(_child(["-c", _COMPILE_PROBE], {"NUMBA_CACHE_DIR": cache}))
    jit = measure(args.steps, args.repeat)
    base = json.loads(_child([os.path.abspath(__file__), "--child", "--steps", str(args.steps),
                              "--repeat", str(max(1, args.repeat // 2))], {"NUMBA_DISABLE_JIT": "1"}))

    print(f"{'':58} {'jit us/axis':>11} {'interp us/axis':>14} {'ratio':>7} {'% of 1 ms':>9}")
    for name, (us, axes) in jit.items():
        b_us, b_axes = base[name]
        print(f"{name:58} {us / axes:11.3f} {b_us / b_axes:14.2f} {b_us / us:7.1f} {us / 10.0:9.3f}")
    for label, t in (("cold (empty cache)", cold), ("warm (from the cache)", warm)):
        print(f"kernels {label}: import {t['import_s']:.2f} s, first bank call {t['bank_first_call_s']:.2f} s, "
              f"tuple/first-order/batch paths {t['other_paths_s']:.2f} s (wall); {t['cpu_s']:.2f} s CPU in all")


if __name__ == "__main__":
    main()
