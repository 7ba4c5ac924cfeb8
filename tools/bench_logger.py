"""Frames per second through the MCAP logger, against baselines measured in the same run.

The bench sends about 6000 frames/s at 1 kHz (several buses), so the logger must take that with a
wide margin on one core. Measured here, each on the same pre-built ``can.Message`` frames:

* baseline A: ``list.append`` of the frames (the floor of any Python listener);
* baseline B: the bare ``mcap.writer.Writer.add_message`` of a fixed 200-byte payload, zstd
  chunks (the floor of writing MCAP from Python);
* the logger, raw frames only (no decoder);
* the logger, raw + decoded with a trivial decoder (8 signals from the data bytes);
* the same, from three threads on three named buses at once (lock contention).

Usage::

    python tools/bench_logger.py [--frames 60000] [--repeat 3]

Prints frames/s (best of ``--repeat``) and each figure's ratio to the baselines.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import threading
import time

import can
from mcap.writer import CompressionType, Writer

from vsis_hil.mcaplog import McapLogger


def make_frames(n: int) -> list[can.Message]:
    return [can.Message(arbitration_id=0x100 + (i % 6), is_extended_id=False,
                        data=bytes(((i + k) & 0xFF) for k in range(8)), timestamp=1e9 + i * 1e-4)
            for i in range(n)]


def trivial_decoder(msg: can.Message):
    d = msg.data
    return (f"Msg{msg.arbitration_id:03X}",
            {"s0": d[0] * 0.01, "s1": d[1] * 0.01, "s2": d[2] * 0.01, "s3": d[3] * 0.01,
             "s4": d[4] * 0.01, "s5": d[5] * 0.01, "s6": d[6] * 0.01, "s7": d[7] * 0.01})


def best(fn, repeat: int) -> float:
    """Best wall time of ``fn()`` over ``repeat`` runs, seconds."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    frames = make_frames(args.frames)
    n = len(frames)
    tmp = tempfile.mkdtemp(prefix="bench_logger_")
    path = os.path.join(tmp, "bench.mcap")

    def list_append():
        out = []
        for m in frames:
            out.append(m)

    def bare_writer():
        payload = b"x" * 200
        with open(path, "wb") as f:
            w = Writer(f, compression=CompressionType.ZSTD)
            w.start()
            sid = w.register_schema("s", "jsonschema", b"{}")
            cid = w.register_channel("/t", "json", sid)
            t = time.time_ns
            for i in range(n):
                now = t()
                w.add_message(cid, now, payload, now, i)
            w.finish()

    def logger(decoder):
        def run():
            with McapLogger(path, decoder=decoder) as lg:
                on = lg.listener_for("bus0").on_message_received
                for m in frames:
                    on(m)
        return run

    def threaded():
        with McapLogger(path, decoder=trivial_decoder) as lg:
            parts = [frames[k::3] for k in range(3)]
            threads = [threading.Thread(target=lambda p=p, b=f"bus{k}": [
                lg.listener_for(b).on_message_received(m) for m in p])
                for k, p in enumerate(parts)]
            for th in threads:
                th.start()
            for th in threads:
                th.join()

    rows = [
        ("baseline A: list.append", best(list_append, args.repeat)),
        ("baseline B: bare Writer.add_message", best(bare_writer, args.repeat)),
        ("logger, raw only", best(logger(None), args.repeat)),
        ("logger, raw + decoded", best(logger(trivial_decoder), args.repeat)),
        ("logger, raw + decoded, 3 threads", best(threaded, args.repeat)),
    ]
    size = os.path.getsize(path)
    base_a, base_b = rows[0][1], rows[1][1]
    print(f"{n} frames, best of {args.repeat}; file of the last run {size / 1e6:.2f} MB")
    print(f"{'case':38s} {'frames/s':>12s} {'us/frame':>9s} {'x list':>8s} {'x writer':>9s}")
    for name, t in rows:
        print(f"{name:38s} {n / t:12.0f} {t / n * 1e6:9.2f} {t / base_a:8.1f} {t / base_b:9.2f}")
    print("(raw + decoded writes two MCAP messages per frame: its writer floor is 2x baseline B)")
    decoded = rows[3][1]
    print(f"headroom at the bench's 6000 frames/s (raw + decoded): {n / decoded / 6000:.1f}x")
    os.remove(path)
    os.rmdir(tmp)


if __name__ == "__main__":
    main()
