"""Benchmark of the plant kernels: single-aircraft full steps/s, batch aircraft-steps/s, cold compile.

Run: ``python tools/bench_plant.py [--seconds S] [--no-compile] [--before REPO]``. Every figure has a
baseline measured in the same run:

- the same kernels interpreted (``NUMBA_DISABLE_JIT=1``, in a subprocess);
- with ``--before REPO`` (a checkout of the code before the kernels, e.g. ``/work/main`` while it
  is), that code's ``PlantSimulator.step`` in a subprocess;
- JSBSim's ``c172x`` at 1 kHz (``FGFDMExec.run``), when the optional ``jsbsim`` package is installed.

Also printed: the cold compile time of the plant kernels (their numba cache files deleted first,
measured in a subprocess; ``--no-compile`` skips it, as it throws the cache away). Goal:
plant full step with sensors >= 300 000 steps/s on one aircraft.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import time

RATE_HZ = 1000.0
ROOT = pathlib.Path(__file__).resolve().parents[1]


def _rate(fn, n_steps: int, repeat: int = 3) -> float:
    """Steps per second of ``fn(n_steps)``, best of ``repeat`` (the least disturbed on a shared host)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn(n_steps)
        best = min(best, time.perf_counter() - t0)
    return n_steps / best


def _setup():
    from sim_plant.params import PlantParams
    from sim_plant.trim import trim

    params = PlantParams()
    return params, trim(params, 4000.0, tas_m_s=110.0)


def measure_single(n: int) -> dict:
    """Single aircraft: ``step_into`` (the node's path), ``step`` (PlantOutputs) and ``advance``."""
    import numpy as np

    from sim_plant.simulator import PlantSimulator

    params, t = _setup()
    sim = PlantSimulator(params, t)
    u = t.inputs
    out = {}
    if hasattr(sim, "step_into"):
        ua = np.array(u.as_tuple())

        def fast(k):
            step_into = sim.step_into
            for _ in range(k):
                step_into(ua)

        fast(10)
        out["step_into"] = _rate(fast, n)

    def full(k):
        step = sim.step
        for _ in range(k):
            step(u)

    full(10)
    out["step"] = _rate(full, max(1000, n // 4))
    sim.advance(u, 10)
    out["advance"] = _rate(lambda k: sim.advance(u, k), n)
    return out


def measure_batch(n: int, sizes=(100, 1000)) -> dict:
    """Batch: :func:`sim_plant.kernels.batch_full_step` (outputs with sensors, then RK4) per tick, and
    :meth:`BatchPlantModel.advance` (dynamics only, held inputs), in aircraft-steps/s."""
    import numpy as np

    from sim_plant import kernels
    from sim_plant.batch import batch_from_trims
    from sim_plant.sensors import SensorModel
    from sim_plant.trim import trim

    params, _ = _setup()
    conds = [(2000.0, 90.0), (3000.0, 100.0), (4000.0, 110.0)]
    trims = [trim(params, a, tas_m_s=v) for a, v in conds]
    out = {}
    for N in sizes:
        model, X, U = batch_from_trims(params, [trims[i % 3] for i in range(N)])
        K = np.array([kernels.pack_plant(m.constants, trims[i % 3].reference.alpha_rad,
                                         params.sensors.accel_location_m, params.hinge)
                      for i, m in enumerate(model.models)])
        s = SensorModel(params.sensors)
        sbuf = np.zeros((N, s.buf.shape[1], 18))
        sst = np.zeros((N, 2))
        nb = np.zeros((N, 18))
        nb[:] = s.noise_row()
        G = np.zeros((N, 3))
        OUT = np.zeros((N, kernels.N_OUT))
        W = np.zeros((N, kernels.N_WORK))
        Xc = X.copy()

        steps = max(20, min(n, int(n * 50 / N)))
        for key, driver in (("full", kernels.batch_full_step), ("serial", kernels.batch_full_step_serial)):
            def full(k, driver=driver):
                for _ in range(k):
                    driver(Xc, U, G, nb, K, s.sp, sbuf, sst, 1e-3, OUT, W)

            full(2)
            out[f"{key}_{N}"] = N * _rate(full, steps)
        model.advance(X, U, 2)
        out[f"advance_{N}"] = N * _rate(lambda k: model.advance(X, U, k), steps)
    return out


def measure_jsbsim(n: int) -> float | None:
    """JSBSim c172x trimmed in cruise, steps/s of ``FGFDMExec.run`` at 1 kHz; ``None`` without jsbsim."""
    try:
        import jsbsim
    except ImportError:
        return None
    fdm = jsbsim.FGFDMExec(None)
    fdm.set_debug_level(0)
    if not fdm.load_model("c172x"):
        raise RuntimeError("jsbsim: the c172x model is not in the package's aircraft data")
    fdm.set_dt(1.0 / RATE_HZ)
    fdm["ic/h-sl-ft"] = 4000.0
    fdm["ic/vc-kts"] = 100.0
    fdm["ic/gamma-deg"] = 0.0
    fdm.run_ic()
    fdm["propulsion/set-running"] = -1
    fdm["fcs/throttle-cmd-norm"] = 0.7
    fdm["fcs/mixture-cmd-norm"] = 0.87
    run = fdm.run

    def steps(k):
        for _ in range(k):
            run()

    steps(100)
    return _rate(steps, n)


def compile_time() -> tuple[float, float, float]:
    """Wall and CPU seconds to import and first call every plant kernel with the numba cache of
    sim_plant deleted, and wall seconds of the same with the cache warm (CPU time is the honest
    figure on a shared host)."""
    code = ("import time; t0 = time.perf_counter(); c0 = time.process_time();"
            "from tools.bench_plant import warm_all; warm_all();"
            "print(time.perf_counter() - t0, time.process_time() - c0)")
    figures = []
    for cold in (True, False):
        if cold:
            for f in (ROOT / "sim_plant" / "__pycache__").glob("*.nb[ic]"):
                f.unlink()
        r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                           env={**os.environ, "PYTHONPATH": str(ROOT)}, check=True)
        figures.append([float(v) for v in r.stdout.strip().splitlines()[-1].split()])
    return figures[0][0], figures[0][1], figures[1][0]


def warm_all() -> None:
    """Call every compiled plant entry point once (what a bench run compiles)."""
    measure_single(20)
    measure_batch(2, sizes=(4,))
    from sim_plant.params import TurbulenceParams
    from sim_plant.turbulence import DrydenTurbulence

    DrydenTurbulence(TurbulenceParams(intensity="light"), 110.0, 4000.0, 1e-3).step()
    params, t = _setup()
    from sim_plant.linearise import model_for_trim

    model_for_trim(params, t).rhs(t.state, t.inputs.as_tuple(), (0.0, 0.0, 0.0), True)


def _child(what: str, n: int) -> dict:
    env = {**os.environ}
    cmd = [sys.executable, str(pathlib.Path(__file__).resolve()), "--child", what, "--steps", str(n)]
    if what == "interpreted":
        env["NUMBA_DISABLE_JIT"] = "1"
        env["PYTHONPATH"] = str(ROOT)
    else:
        env["PYTHONPATH"] = what
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT if what == "interpreted" else what)
    if r.returncode != 0:
        raise RuntimeError(f"baseline {what}: {r.stderr.strip()[-400:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per timing (default 2)")
    ap.add_argument("--no-compile", action="store_true", help="skip the cold compile measurement")
    ap.add_argument("--before", metavar="REPO", help="also time PlantSimulator.step of the code in REPO")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--steps", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(measure_single(args.steps)))
        return
    n = int(args.seconds * RATE_HZ)
    cold = None if args.no_compile else compile_time()
    single = measure_single(n)
    batch = measure_batch(n)
    interp = _child("interpreted", max(500, n // 10))
    before = _child(args.before, max(1000, n // 2)) if args.before else None
    jsb = measure_jsbsim(n)
    if cold is not None:
        print(f"plant kernels, import + first calls: cold (numba cache deleted) {cold[0]:.1f} s wall, "
              f"{cold[1]:.1f} s CPU; cached {cold[2]:.1f} s wall")
    print(f"{'single aircraft':52s} {'steps/s':>10}  {'x real time':>11}  {'vs interpreted':>14}")
    rows = [("full step with sensors, step_into (node path)", "step_into"),
            ("full step with sensors, step (PlantOutputs)", "step"),
            ("dynamics only, advance", "advance")]
    for label, key in rows:
        r = single[key]
        print(f"{label:52s} {r:10.0f}  {r / RATE_HZ:11.1f}  {r / interp[key]:13.1f}x")
    for label, key in rows:
        print(f"  baseline: same kernels, NUMBA_DISABLE_JIT=1, {key:10s} {interp[key]:10.0f}")
    if before:
        print(f"  baseline: {args.before} PlantSimulator.step {before['step']:10.0f} steps/s; "
              f"step_into is {single['step_into'] / before['step']:.1f}x, step {single['step'] / before['step']:.1f}x")
    if jsb is not None:
        print(f"  baseline: JSBSim c172x at 1 kHz (FGFDMExec.run) {jsb:10.0f} steps/s; "
              f"step_into is {single['step_into'] / jsb:.1f}x")
    else:
        print("  (jsbsim not installed: no JSBSim baseline)")
    print()
    print("batch, aircraft-steps/s: full step per tick (prange, and one thread), dynamics only (advance, prange)")
    print(f"{'N':>8}  {'full, prange':>14}  {'full, serial':>14}  {'advance':>12}  {'full prange vs single':>22}")
    for N in (100, 1000):
        f, fs, a = batch[f"full_{N}"], batch[f"serial_{N}"], batch[f"advance_{N}"]
        print(f"{N:>8}  {f:>14.0f}  {fs:>14.0f}  {a:>12.0f}  {f / single['step_into']:>21.1f}x")
    print(f"goal: single full step >= 300000 steps/s: {'met' if single['step_into'] >= 3e5 else 'NOT met'} "
          f"(host load {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")


if __name__ == "__main__":
    main()
