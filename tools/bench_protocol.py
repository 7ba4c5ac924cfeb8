#!/usr/bin/env python3
"""Benchmark of the frame path: cost per frame of encode + protect and of E2E check + decode with
the compiled codec, against the table-walking codec it replaced (kept below as the baseline, with
its per-byte CRC and the checker without a fast path) and against cantools, all in the same run;
then where an offline bench tick spends its time (a profile of ``run_bench`` offline with
``logging.raw_frames`` on and off), and frames/s through the MCAP logger.

    python tools/bench_protocol.py [--frames 20000] [--duration 5] [--baseline-tree DIR]
                                   [--only frames,profile,speed,logger]

``--baseline-tree DIR``: a checkout of the code before the change (``git archive <commit> | tar -x
-C DIR``); the offline run is then timed with it and with this tree in alternation, each in a
fresh process, and the ratio printed. ``--only profile`` with ``PYTHONPATH=DIR`` profiles the
baseline's offline run in the same categories. The machine is shared: compare ratios, not
microseconds.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import subprocess
import sys
import tempfile
import time

# -- the baseline: the frame path as it was (table walk per signal, CRC byte by byte) -------------

def _baseline_crc(data_id: int, frame) -> int:
    from vsis_hil.protocol.e2e import _TABLE as table

    crc = table[0xFF ^ (data_id & 0xFF)]
    crc = table[crc ^ ((data_id >> 8) & 0xFF)]
    for b in memoryview(frame)[1:]:
        crc = table[crc ^ b]
    return crc ^ 0xFF


def _baseline_encode(codec, values, counter: int = 0) -> bytearray:
    from vsis_hil.errors import EncodeError

    word = 0
    try:
        for py, dbc, start, mask, scale, offset, lo, hi, sig in codec._enc:
            v = values[py]
            if not lo <= v <= hi:
                raise EncodeError(codec._range_text(sig, v))
            word |= (round((v - offset) / scale) & mask) << start
    except KeyError as err:
        raise EncodeError(f"{codec.name}: signal {err.args[0]!r} missing") from None
    if len(values) != len(codec._enc):
        raise EncodeError(f"{codec.name}: unknown signal")
    data = bytearray(word.to_bytes(codec.dlc, "little"))
    if codec.data_id is not None:
        data[1] = (data[1] & 0xF0) | (counter % 15)
        data[0] = _baseline_crc(codec.data_id, data)
    return data


def _baseline_decode(codec, data) -> dict:
    word = int.from_bytes(data[: codec.dlc], "little")
    out = {}
    for py, start, mask, sign, span, scale, offset, as_int in codec._dec:
        raw = (word >> start) & mask
        if raw & sign:
            raw -= span
        out[py] = raw if as_int else raw * scale + offset
    return out


def _baseline_checker(data_id: int):
    from vsis_hil.protocol.e2e import E2EChecker, E2EOutcome

    class BaselineChecker(E2EChecker):
        # the old check: the table-walking CRC, then the state machine (shared with the checker)
        def check(self, frame, now=None):
            now = self.clock() if now is None else now
            if len(frame) < 2 or frame[0] != _baseline_crc(self.data_id, frame):
                return self._record(E2EOutcome.WRONG_CRC, now)
            return self._check_sequence(frame[1] & 0x0F, now)

    return BaselineChecker(data_id, timeout_s=1e9, clock=lambda: 0.0)


# -- timing ------------------------------------------------------------------------------------------

def per_call_us(fn, n: int, repeat: int = 7) -> float:
    """Best of ``repeat`` loops of ``n`` calls, in CPU time of this process (on a shared machine
    the wall clock also counts the time the other processes had the core)."""
    fn()
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        for _ in range(n):
            fn()
        best = min(best, (time.process_time() - t0) / n)
    return best * 1e6


def frame_costs(n: int) -> None:
    from vsis_hil.nodes.base import Inbox
    from vsis_hil.protocol import load_protocol
    from vsis_hil.protocol.codec import TxChannel
    from vsis_hil.protocol.e2e import E2EChecker

    p = load_protocol()
    m = p.message("ElevatorServoStatus")
    cm = p.bus("fbw").db.get_message_by_name(m.name)
    values = {"surface_rad": -0.01234, "servo_rad": -0.0125, "current_a": 1.23, "engaged": 1, "active": 1,
              "saturated": 0, "torque_limited": 0, "fault": 0, "reduction_active": 0}
    record = tuple(values[f] for f in m.fields)
    dbc_values = {"Crc": 0, "Counter": 0, "SurfacePos": -0.01234, "ServoPos": -0.0125, "Current": 1.23,
                  "Engaged": 1, "Active": 1, "Saturated": 0, "TorqueLimited": 0, "Fault": 0,
                  "ReductionActive": 0}
    tx = TxChannel(m)
    frames = [tx.encode_frame(values) for _ in range(15)]  # one counter cycle: every check is OK
    assert all(bytes(_baseline_encode(m, values, k)) == f for k, f in enumerate(frames))
    counter = [0]

    def base_encode():
        counter[0] = (counter[0] + 1) % 15
        return bytes(_baseline_encode(m, values, counter[0]))

    def cycle(fn):
        it = [0]

        def call():
            i = it[0] = (it[0] + 1) % 15
            return fn(frames[i])
        return call

    base_chk = _baseline_checker(m.data_id)
    chk = E2EChecker(m.data_id, timeout_s=1e9, clock=lambda: 0.0)
    inbox = Inbox(p, {m.name: "fbw"}, clock=lambda: 0.0)
    deliver = inbox.deliver_frame
    name = m.name
    rows = [
        ("encode + protect", [
            ("baseline: table-walking codec, CRC per byte", per_call_us(base_encode, n)),
            ("cantools encode (strict), no E2E", per_call_us(lambda: cm.encode(dbc_values, strict=True), n)),
            ("TxChannel.encode_frame (mapping)", per_call_us(lambda: tx.encode_frame(values), n)),
            ("TxChannel.encode_record (record)", per_call_us(lambda: tx.encode_record(record), n)),
        ]),
        ("E2E check + decode", [
            ("baseline: checker + table-walking decode", per_call_us(
                cycle(lambda f: (base_chk.check(f), _baseline_decode(m, f))), n)),
            ("cantools decode, no E2E", per_call_us(cycle(cm.decode), n)),
            ("check + decode (dict)", per_call_us(cycle(lambda f: (chk.check(f), m.decode(f))), n)),
            ("check + decode_record (tuple)", per_call_us(cycle(lambda f: (chk.check(f), m.decode_record(f))), n)),
            ("Inbox.deliver_frame (check, record, store)", per_call_us(cycle(lambda f: deliver(name, f, 0)), n)),
        ]),
    ]
    print(f"message {m.name} ({m.dlc} bytes, {len(m.fields)} payload signals, E2E protected); "
          f"best of 7 x {n} calls, CPU time")
    print(f"{'operation':48s} {'us/frame':>9s} {'vs baseline':>12s}")
    for title, entries in rows:
        print(f"-- {title}")
        base = entries[0][1]
        for label, us in entries:
            print(f"{label:48s} {us:9.3f} {us / base:11.2f}x")


# -- offline run -------------------------------------------------------------------------------------

_CATEGORIES = (
    ("logging (mcaplog, mcap, python-can Message)", ("vsis_hil/mcaplog", "/mcap/", "/can/message.py")),
    ("codec + E2E (vsis_hil/protocol, generated)", ("vsis_hil/protocol", "<codec ")),
    ("routing + inbox (nodes/base, nodes/offline)", ("vsis_hil/nodes/base.py", "vsis_hil/nodes/offline.py")),
    ("node glue (nodes/controller, plant, servo, cockpit)", ("vsis_hil/nodes/",)),
    ("control law", ("vsis_hil/control",)),
    ("plant model", ("sim_plant",)),
    ("servo model + interlock", ("servo_emulator",)),
    ("bench (run loop, progress, scenario)", ("vsis_hil/bench", "vsis_hil/stick", "vsis_hil/task")),
)


def _category(filename: str) -> str:
    for label, keys in _CATEGORIES:
        if any(k in filename for k in keys):
            return label
    return "other (numpy, builtins, interpreter)"


def offline_profile(duration_s: float) -> None:
    from vsis_hil.bench.run import run_bench
    from vsis_hil.config import load_config

    for raw in (True, False):
        cfg = load_config(overrides={"scenario": {"duration_s": duration_s}, "deployment": {"mode": "offline"},
                                     "logging": {"raw_frames": raw}})
        prof = cProfile.Profile()
        with tempfile.TemporaryDirectory() as d:
            # the profile covers the run itself: the metrics and figures after it are not the tick
            from vsis_hil.nodes import offline as offline_mod

            run = offline_mod.OfflineRouter.run

            def profiled(self, *a, **kw):
                prof.enable()
                try:
                    return run(self, *a, **kw)
                finally:
                    prof.disable()

            offline_mod.OfflineRouter.run = profiled
            try:
                res = run_bench(cfg, d, figures=False)
            finally:
                offline_mod.OfflineRouter.run = run
        st = pstats.Stats(prof)
        n_ticks = round(duration_s / cfg.control.dt_s)
        by_cat: dict[str, float] = {}
        total = 0.0
        funcs = []
        for (fname, line, func), (cc, nc, tt, ct, callers) in st.stats.items():
            cat = _category(fname)
            by_cat[cat] = by_cat.get(cat, 0.0) + tt
            total += tt
            funcs.append((tt, nc, f"{os.path.basename(fname)}:{line} {func}", cat))
        print(f"-- offline {duration_s:g} s, raw_frames {'on' if raw else 'off'}: "
              f"{res.summary['speed_x_realtime']:.2f}x real time under the profiler; "
              f"profiled tick {total / n_ticks * 1e6:.0f} us (profiler overhead included)")
        for cat, tt in sorted(by_cat.items(), key=lambda kv: -kv[1]):
            print(f"   {cat:52s} {tt / total * 100:5.1f} %  {tt / n_ticks * 1e6:6.1f} us/tick")
        print("   frame path (codec, E2E, routing, inbox), top 15 functions by own time:")
        frame_cats = {_CATEGORIES[1][0], _CATEGORIES[2][0]}
        top = [f for f in sorted(funcs, reverse=True) if f[3] in frame_cats][:15]
        for tt, nc, where, cat in top:
            print(f"     {where:60s} {nc / n_ticks:5.1f} calls/tick {tt / total * 100:5.1f} %")


_SPEED_SCRIPT = r"""
import json, sys, tempfile, time
from vsis_hil.bench.run import run_bench
from vsis_hil.config import load_config
raw = sys.argv[2] == "1"
cfg = load_config(overrides={"scenario": {"duration_s": float(sys.argv[1])}, "deployment": {"mode": "offline"},
                             "logging": {"raw_frames": raw}})
with tempfile.TemporaryDirectory() as d:
    c0 = time.process_time()
    res = run_bench(cfg, d, figures=False)
    cpu = time.process_time() - c0
print(json.dumps({"speed": res.summary["speed_x_realtime"], "cpu_s": cpu}))
"""


def offline_speed(duration_s: float, baseline_tree: str | None, repeat: int) -> None:
    trees = [("this tree", os.path.dirname(os.path.dirname(os.path.abspath(__file__))))]
    if baseline_tree:
        trees.insert(0, ("baseline", os.path.abspath(baseline_tree)))
    print(f"-- offline run speed, {duration_s:g} s simulated, fresh process each, alternating, median of {repeat}")
    for raw in (True, False):
        results: dict[str, list] = {label: [] for label, _ in trees}
        for _ in range(repeat):
            for label, tree in trees:
                env = dict(os.environ, PYTHONPATH=tree)
                out = subprocess.run([sys.executable, "-c", _SPEED_SCRIPT, str(duration_s), "1" if raw else "0"],
                                     env=env, capture_output=True, text=True, cwd=tree, check=True)
                results[label].append(json.loads(out.stdout.strip().splitlines()[-1]))
        med = {}
        for label, rs in results.items():
            speeds = sorted(r["speed"] for r in rs)
            cpus = sorted(r["cpu_s"] for r in rs)
            med[label] = (speeds[len(speeds) // 2], cpus[len(cpus) // 2])
            print(f"   raw_frames {'on ' if raw else 'off'} {label:10s} {med[label][0]:6.2f}x real time "
                  f"(min {speeds[0]:.2f}, max {speeds[-1]:.2f}); CPU {med[label][1]:.2f} s per run "
                  f"(run_bench, metrics included)")
        if baseline_tree:
            b, a = med["baseline"], med["this tree"]
            print(f"   raw_frames {'on ' if raw else 'off'} speed-up {a[0] / b[0]:.2f}x (wall), {b[1] / a[1]:.2f}x (CPU)")


def logger_rate(n: int) -> None:
    import can

    from vsis_hil.protocol import load_protocol
    from vsis_hil.protocol.codec import TxChannel

    try:
        from vsis_hil.mcaplog import McapLogger
    except ImportError:
        print("logger: vsis_hil.mcaplog not available")
        return
    p = load_protocol()
    m = p.message("ElevatorServoStatus")
    tx = TxChannel(m)
    values = {"surface_rad": -0.01234, "servo_rad": -0.0125, "current_a": 1.23, "engaged": 1, "active": 1,
              "saturated": 0, "torque_limited": 0, "fault": 0, "reduction_active": 0}
    msgs = [can.Message(arbitration_id=m.frame_id, data=tx.encode_frame(values), is_extended_id=False,
                        timestamp=i * 1e-3, channel="fbw") for i in range(n)]

    def decoder(msg):
        return m.name, m.decode(msg.data)

    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "bench.mcap")
        with McapLogger(path, decoder=decoder) as log:
            listener = log.listener_for("fbw")
            t0 = time.perf_counter()
            for msg in msgs:
                listener.on_message_received(msg)
            t_log = time.perf_counter() - t0
        size = os.path.getsize(path)
    print(f"-- logger: {n / t_log:,.0f} frames/s (raw + decoded) into MCAP, {size / n:.0f} bytes/frame; "
          f"the bench at 1 kHz needs ~7,300 frames/s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=20000)
    ap.add_argument("--duration", type=float, default=5.0, help="simulated seconds of the offline runs")
    ap.add_argument("--baseline-tree", default=None, help="checkout of the code before, for the offline speed")
    ap.add_argument("--repeat", type=int, default=3, help="offline speed runs per tree and setting")
    ap.add_argument("--only", default="frames,profile,speed,logger")
    args = ap.parse_args()
    parts = set(args.only.split(","))
    if "frames" in parts:
        frame_costs(args.frames)
    if "profile" in parts:
        offline_profile(args.duration)
    if "speed" in parts:
        offline_speed(args.duration, args.baseline_tree, args.repeat)
    if "logger" in parts:
        logger_rate(args.frames)


if __name__ == "__main__":
    main()
