"""Benchmark: the compiled control law per step, alone and through the controller node, and the batch.

Timed on the same inputs, a recorded closed-loop pitch-and-roll manoeuvre (plant with sensor noise,
servos active from 0.2 s, the commands reaching the plant through the actuator model's 77 ms lag),
so every stage runs as in flight, including the occasional recomputation of the allocation:

- ``ControlLaw.step`` (LawInputs in, SurfaceCommands and a diagnostics dict out);
- ``ControlLaw.step_array`` (the allocation-free path: input array in, preallocated arrays out);
- ``law_tick`` called directly (the kernel alone, no Python wrapper);
- ``ControllerNode.step`` on an inbox holding the decoded frames (what the 1 kHz node costs);
- ``BatchLaw.step`` over N runs (``law_tick_batch``, one compiled loop over runs), per run and step.

Baselines in the same run: the same code in a subprocess with ``NUMBA_DISABLE_JIT=1`` (the kernels
as plain Python) and, with ``--before PATH``, the public API of another checkout (for example the
pre-numba main) in a subprocess. The cold compile time is measured in a subprocess with an empty
numba cache (``NUMBA_CACHE_DIR``), then once more with that cache filled.

Run: ``python tools/bench_control.py [--steps N] [--batch N] [--before /path/to/checkout]``
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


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
    # the surfaces follow the commands with the servo's nominal lag (the actuator model PCH
    # assumes); surfaces equal to the commands make the hedge see a lag that is not there
    lag = math.exp(-1e-3 / 0.077)
    inputs = []
    for k in range(n):
        t = k * 1e-3 % 10.0
        sp = 10.0 if 1.0 <= t < 2.0 else (-10.0 if 2.0 <= t < 3.0 else 0.0)
        sr = 4.0 if 4.0 <= t < 6.0 else 0.0
        x = LawInputs.from_readings(out.sensors, de_rad=u[0], da_rad=u[1], dr_rad=u[2], stick_pitch=sp,
                                    stick_roll=sr, hands_on=True, servo_active=k >= 200)
        inputs.append(x)
        cmd, _ = law.step(x, 1e-3)
        for i, c in enumerate((cmd.de_cmd_rad, cmd.da_cmd_rad, cmd.dr_cmd_rad)):
            u[i] = lag * u[i] + (1.0 - lag) * c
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


def _node_frames(inputs):
    """The controller's inbox content per tick (decoded frames as the node API gives them)."""
    frames = []
    for x in inputs:
        frames.append({
            "SensorRates": {"p_rad_s": x.p_rad_s, "q_rad_s": x.q_rad_s, "r_rad_s": x.r_rad_s},
            "SensorAngAccel": {"p_dot_rad_s2": x.p_dot_rad_s2, "q_dot_rad_s2": x.q_dot_rad_s2,
                               "r_dot_rad_s2": x.r_dot_rad_s2},
            "SensorAttitude": {"phi_rad": x.phi_rad, "theta_rad": x.theta_rad, "psi_rad": x.psi_rad},
            "SensorAirData": {"tas_m_s": x.tas_m_s, "alpha_rad": x.alpha_rad, "beta_rad": x.beta_rad},
            "SensorAirData2": {"ias_m_s": x.ias_m_s, "alt_m": x.alt_m, "roc_m_s": x.roc_m_s},
            "SensorLoadFactor": {"nx_g": x.nx_g, "ny_g": x.ny_g, "nz_g": x.nz_g},
            "Stick": {"pitch_deg": x.stick_pitch, "roll_deg": x.stick_roll, "hands_on": float(x.hands_on)},
            "ElevatorServoStatus": {"surface_rad": x.de_rad, "active": float(x.servo_active), "saturated": 0.0},
            "AileronServoStatus": {"surface_rad": x.da_rad, "active": float(x.servo_active), "saturated": 0.0},
        })
    return frames


def measure(steps: int, batch: int, api_only: bool) -> dict:
    """Every timing of this process's code, us per call (median, mean, p99)."""
    from vsis_hil.control.law import ControlLaw
    from vsis_hil.control.params import ControlParams

    def stats(ns):
        return {"median": float(np.median(ns)) / 1e3, "mean": float(ns.mean()) / 1e3,
                "p99": float(np.percentile(ns, 99)) / 1e3}

    res: dict = {}
    info, inputs = record_inputs(steps)
    law = ControlLaw(ControlParams(), info)
    law.reset(inputs[0])
    for x in inputs[:200]:
        law.step(x, 1e-3)
    law.reset(inputs[0])
    res["ControlLaw.step"] = stats(time_calls(lambda x: law.step(x, 1e-3), inputs))

    # the node on an inbox that holds this tick's decoded frames
    from vsis_hil.nodes.base import Inbox, NodeContext
    from vsis_hil.nodes.controller import ControllerNode
    from vsis_hil.protocol.dbc import load_protocol

    protocol = load_protocol()
    node = ControllerNode(ControlParams(), info)
    node.init(NodeContext(protocol))
    inbox = Inbox(protocol, node.consumes, clock=time.monotonic)
    frames = _node_frames(inputs)
    node.step(0, inbox)
    latest = inbox.latest
    ticks = list(range(1, len(frames) + 1))

    def node_tick(k):
        latest.update(frames[k - 1])
        node.step(k, inbox)

    res["ControllerNode.step"] = stats(time_calls(node_tick, ticks))
    if api_only:
        return res

    from vsis_hil.control import law as L

    xs = [L.inputs_array(x) for x in inputs]
    law.reset(inputs[0])
    res["ControlLaw.step_array"] = stats(time_calls(lambda x: law.step_array(x, 1e-3), xs))
    c = law.coefficients.packed
    s, buf, hist = L.state_arrays(law.coefficients)
    L.pack_state(law.coefficients, L.initial_state(law.coefficients, inputs[0]), s, buf, hist)
    out, diag = np.zeros(L.N_OUTPUTS), np.zeros(L.N_DIAG)
    tick = L.law_tick
    res["law_tick"] = stats(time_calls(lambda x: tick(c, s, buf, hist, x, 1e-3, out, diag), xs))

    # the batch: N runs of the same law (2-axis, as the HQ batch flies), the recorded inputs
    import dataclasses

    from vsis_hil.control.law import design_coefficients
    from vsis_hil.hq.vlaw import LP1_CHANNELS, BatchLaw

    p2 = dataclasses.replace(ControlParams(), indi=dataclasses.replace(ControlParams().indi, rudder_servo=False))
    coeffs = [design_coefficients(p2, info)] * batch
    bl = BatchLaw(coeffs, [inputs[0]] * batch)
    n_b = min(len(inputs), max(200, 200_000 // batch))
    args = []
    for x in inputs[:n_b]:
        args.append((np.array([[getattr(x, nm)] * batch for nm in LP1_CHANNELS]),
                     np.array([[x.p_dot_rad_s2] * batch, [x.q_dot_rad_s2] * batch, [x.r_dot_rad_s2] * batch]),
                     np.full(batch, x.stick_pitch), np.full(batch, x.stick_roll), np.full(batch, x.hands_on),
                     np.array([[x.da_rad] * batch, [x.de_rad] * batch, [x.dr_rad] * batch]),
                     np.full(batch, x.servo_active), np.zeros(batch, bool), np.zeros(batch, bool)))
    bl.step(*args[0])
    ns = time_calls(lambda a: bl.step(*a), args)
    res["BatchLaw.step per run"] = stats(ns / batch)
    res["batch_n"] = batch
    return res


def compile_child() -> dict:
    """First-call times of this process (the cache may be empty or filled)."""
    c0 = time.process_time()
    t0 = time.perf_counter()
    import vsis_hil.control.law as L  # noqa: F401  (imports the kernel modules)
    from vsis_hil.control.law import ControlLaw, LawInputs
    from vsis_hil.control.params import ControlParams, TrimInfo
    from vsis_hil.hq.vlaw import BatchLaw

    t_import = time.perf_counter() - t0
    info = TrimInfo(tas_m_s=110.0, alt_m=4000.0, k_theta=10.0, t_theta2_s=0.8)
    t1 = time.perf_counter()
    law = ControlLaw(ControlParams(), info)
    x = LawInputs(tas_m_s=110.0, alt_m=4000.0)
    law.step(x, 1e-3)
    t_scalar = time.perf_counter() - t1
    t2 = time.perf_counter()
    bl = BatchLaw([law.coefficients] * 2, [x] * 2)
    z = np.zeros(2)
    bl.step(np.array([[getattr(x, n)] * 2 for n in ("p_rad_s", "q_rad_s", "r_rad_s", "phi_rad", "theta_rad",
                                                    "tas_m_s", "alpha_rad", "beta_rad", "alt_m", "ny_g")]),
            np.zeros((3, 2)), z, z, np.zeros(2, bool), np.zeros((3, 2)), np.zeros(2, bool), np.zeros(2, bool),
            np.zeros(2, bool))
    t_batch = time.perf_counter() - t2
    return {"import_s": t_import, "first_step_s": t_scalar, "first_batch_s": t_batch,
            "total_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}


def _child(args: list[str], env_extra: dict, pythonpath: str | None = None) -> dict:
    env = dict(os.environ, **env_extra)
    env["PYTHONPATH"] = pythonpath or str(ROOT)
    script = str(Path(__file__).resolve())
    done = subprocess.run([sys.executable, script, *args], env=env, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"child {args} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000, help="law steps to time (default 20000)")
    ap.add_argument("--batch", type=int, default=1000, help="runs in the batch (default 1000)")
    ap.add_argument("--before", default=None, help="also time the public API of this checkout (a path)")
    ap.add_argument("--child", choices=("measure", "api", "compile"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child == "compile":
        print(json.dumps(compile_child()))
        return 0
    if args.child in ("measure", "api"):
        print(json.dumps(measure(args.steps, args.batch, api_only=args.child == "api")))
        return 0

    with tempfile.TemporaryDirectory() as cache:
        cold = _child(["--child", "compile"], {"NUMBA_CACHE_DIR": cache})
        warm = _child(["--child", "compile"], {"NUMBA_CACHE_DIR": cache})
    common = ["--steps", str(args.steps), "--batch", str(args.batch)]
    jit = _child(["--child", "measure", *common], {})
    nojit = _child(["--child", "measure", *common], {"NUMBA_DISABLE_JIT": "1"})
    before = _child(["--child", "api", *common], {}, pythonpath=args.before) if args.before else None

    print(f"control law, {args.steps} recorded steps (us per call; batch: per run and step, N = {args.batch})")
    head = f"{'':<26} {'median':>8} {'mean':>8} {'p99':>8} | {'no-JIT med':>10} {'ratio':>7}"
    if before:
        head += f" | {'before med':>10} {'ratio':>7}"
    print(head)
    for key in ("ControlLaw.step", "ControlLaw.step_array", "law_tick", "ControllerNode.step",
                "BatchLaw.step per run"):
        a, b = jit[key], nojit[key]
        line = (f"{key:<26} {a['median']:8.2f} {a['mean']:8.2f} {a['p99']:8.2f} | {b['median']:10.2f} "
                f"{b['median'] / a['median']:6.1f}x")
        if before:
            old = before.get(key)
            line += (f" | {old['median']:10.2f} {old['median'] / a['median']:6.1f}x" if old else
                     f" | {'-':>10} {'-':>7}")
        print(line)
    rt = 1e3 / jit["BatchLaw.step per run"]["mean"]
    print(f"batch of {args.batch}: {rt:,.0f} law steps per ms of wall time = {rt:,.0f}x real time in aggregate")
    print(f"cold compile (empty cache): import {cold['import_s']:.2f} s, first ControlLaw.step "
          f"{cold['first_step_s']:.2f} s, first BatchLaw.step {cold['first_batch_s']:.2f} s, "
          f"total {cold['total_s']:.2f} s wall, {cold['cpu_s']:.2f} s CPU")
    print(f"cached: import {warm['import_s']:.2f} s, first step {warm['first_step_s']:.3f} s, "
          f"first batch step {warm['first_batch_s']:.3f} s, total {warm['total_s']:.2f} s wall, "
          f"{warm['cpu_s']:.2f} s CPU")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
