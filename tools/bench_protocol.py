#!/usr/bin/env python3
"""Benchmark of the protocol layer: cost per frame of encode+protect and check+decode with the
bench codec, against plain cantools encode/decode of the same message measured in the same run,
and frames/s through the MCAP logger.

    python tools/bench_protocol.py [--frames 20000]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time


def per_call_us(fn, n: int) -> float:
    fn()  # warm
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=20000)
    args = ap.parse_args()
    import can

    from vsis_hil.protocol import load_protocol
    from vsis_hil.protocol.codec import TxChannel
    from vsis_hil.protocol.e2e import E2EChecker

    p = load_protocol()
    m = p.message("ElevatorServoStatus")
    cm = p.bus("fbw").db.get_message_by_name(m.name)
    values = {"surface_rad": -0.01234, "servo_rad": -0.0125, "current_a": 1.23, "engaged": 1, "active": 1,
              "saturated": 0, "torque_limited": 0, "fault": 0, "reduction_active": 0}
    dbc_values = {"Crc": 0, "Counter": 0, "SurfacePos": -0.01234, "ServoPos": -0.0125, "Current": 1.23,
                  "Engaged": 1, "Active": 1, "Saturated": 0, "TorqueLimited": 0, "Fault": 0,
                  "ReductionActive": 0}
    tx = TxChannel(m)
    frame = bytes(tx.encode(values))
    n = args.frames

    base_enc_strict = per_call_us(lambda: cm.encode(dbc_values, strict=True), n)
    base_enc_loose = per_call_us(lambda: cm.encode(dbc_values, strict=False), n)
    base_dec = per_call_us(lambda: cm.decode(frame), n)
    ours_enc = per_call_us(lambda: tx.encode(values), n)

    frames = [bytes(tx.encode(values)) for _ in range(n)]
    it = iter(range(10**9))

    def check_decode():
        i = next(it) % n
        chk.check(frames[i])
        m.decode(frames[i])

    chk = E2EChecker(m.data_id, timeout_s=1e9)
    ours_dec = per_call_us(check_decode, n)
    print(f"message {m.name} (8 bytes, {len(m.signals)} signals)")
    print(f"{'operation':42s} {'us/frame':>9s} {'ratio':>7s}")
    print(f"{'cantools encode (strict) [baseline]':42s} {base_enc_strict:9.2f} {1.0:7.2f}")
    print(f"{'cantools encode (strict=False)':42s} {base_enc_loose:9.2f} {base_enc_loose / base_enc_strict:7.2f}")
    print(f"{'bench encode + E2E protect (strict)':42s} {ours_enc:9.2f} {ours_enc / base_enc_strict:7.2f}")
    print(f"{'cantools decode [baseline]':42s} {base_dec:9.2f} {1.0:7.2f}")
    print(f"{'bench E2E check + decode':42s} {ours_dec:9.2f} {ours_dec / base_dec:7.2f}")

    try:
        from vsis_hil.mcaplog import McapLogger
    except ImportError:
        print("logger: vsis_hil.mcaplog not available")
        return
    msgs = [can.Message(arbitration_id=m.frame_id, data=f, is_extended_id=False, timestamp=i * 1e-3, channel="fbw")
            for i, f in enumerate(frames)]

    def decoder(msg):
        return m.name, m.decode(msg.data)

    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        baseline = []
        for msg in msgs:
            baseline.append((msg.arbitration_id, bytes(msg.data), msg.timestamp))
        t_list = time.perf_counter() - t0
        path = os.path.join(d, "bench.mcap")
        with McapLogger(path, decoder=decoder) as log:
            listener = log.listener_for("fbw")
            t0 = time.perf_counter()
            for msg in msgs:
                listener.on_message_received(msg)
            t_log = time.perf_counter() - t0
        size = os.path.getsize(path)
    print(f"logger: {n / t_log:,.0f} frames/s (raw + decoded) into MCAP, {size / n:.0f} bytes/frame; "
          f"list-append baseline {n / t_list:,.0f} frames/s; the bench at 1 kHz needs ~7,300 frames/s")


if __name__ == "__main__":
    main()
