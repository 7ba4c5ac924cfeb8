"""Benchmark of the servo emulator's cores: cost of one step per axis, in microseconds.

Run: ``python tools/bench_servo.py [--steps N]``. The servo runs at 1 kHz per axis, so a step must
cost a small fraction of 1000 us. The baseline, measured in the same run, is a trivial numpy step
of the same size: a 4x4 state transition ``x = Phi @ x + Gamma @ u`` on float64 arrays (what a
straightforward numpy implementation of the mechanical part alone would cost per call). The
ratio is servo step / baseline. Each servo figure includes building the step's input tuple, as a
node does every tick.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from servo_emulator import interlock, model
from servo_emulator.first_order import ServoAxis, ServoBank
from servo_emulator.interlock import InterlockInputs
from servo_emulator.model import AxisInputs
from servo_emulator.params import ElevatorServoParams, InterlockParams, RudderServoParams, ServoParams

DT = 1e-3


def _best_us(fn, n: int, repeat: int = 5) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn(n)
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000, help="steps per timing (default 20000)")
    args = ap.parse_args(argv)
    n = args.steps

    # baseline: one numpy 4x4 transition per call
    phi = np.eye(4) * 0.99
    gam = np.ones((4, 2)) * 1e-3
    u = np.array([1.0, -2.0])

    def baseline(k):
        x = np.zeros(4)
        for _ in range(k):
            x = phi @ x + gam @ u

    p = ElevatorServoParams()
    coeffs = model.prepare(p, DT)
    cmds = [0.02 * math.sin(0.01 * i) for i in range(n)]

    def nonlinear(k):
        s = model.initial_state(p)
        step = model.step
        for i in range(k):
            out, s = step(coeffs, s, AxisInputs(cmd_rad=cmds[i], hinge_moment_nm=-8560.0 * s.surface_rad,
                                                pressure_alt_m=3962.0, engaged=True), DT)

    def declutched(k):
        s = model.initial_state(p)
        step = model.step
        for i in range(k):
            out, s = step(coeffs, s, AxisInputs(mech_rad=cmds[i], hinge_moment_nm=0.0), DT)

    def first_order(k):
        axis = ServoAxis(p, DT, model="first_order")
        for i in range(k):
            axis.step(AxisInputs(cmd_rad=cmds[i], hinge_moment_nm=-10.0, engaged=True))

    bank = ServoBank(ServoParams(rudder=RudderServoParams()), DT)

    def bank3(k):
        for i in range(k):
            c = cmds[i]
            bank.step({"elevator": AxisInputs(cmd_rad=c, engaged=True),
                       "aileron": AxisInputs(cmd_rad=c, engaged=True),
                       "rudder": AxisInputs(cmd_rad=c, engaged=True)})

    ip = InterlockParams()
    active = InterlockInputs(True, True, True, True, hands_on=False, cmd_ok=True, heartbeat_ok=True)

    def lock(k):
        st = interlock.initial_state()
        step = interlock.step
        for _ in range(k):
            out, st = step(ip, st, active)

    base = _best_us(baseline, n)
    rows = [
        ("baseline: numpy 4x4 x = Phi x + Gamma u", base, 1),
        ("non-linear axis, engaged (model.step)", _best_us(nonlinear, n), 1),
        ("non-linear axis, declutched (model.step)", _best_us(declutched, n), 1),
        ("first order + non-linear beside it (ServoAxis)", _best_us(first_order, n), 1),
        ("bank of 3 axes, non-linear (ServoBank.step)", _best_us(bank3, n), 3),
        ("engage interlock (interlock.step)", _best_us(lock, n), 1),
    ]
    print(f"{'':48} {'us/step':>8} {'us/axis':>8} {'vs baseline':>11} {'% of 1 ms':>9}")
    for name, us, axes in rows:
        print(f"{name:48} {us:8.2f} {us / axes:8.2f} {us / base:11.2f} {us / 10.0:9.2f}")


if __name__ == "__main__":
    main()
