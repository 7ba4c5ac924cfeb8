"""What authentication costs: the per-frame CMAC on the 1 kHz path, and the bus load in a run's log.

    python tools/bench_secoc.py                       per-frame cost of the authenticator and the check
    python tools/bench_secoc.py --log run.mcap        bus load per bus and message, measured from the log

The cost figures time, per SurfaceCmd frame (8 bytes, the 1 kHz command): the CMAC of a freshly keyed
context (what a naive implementation pays), the CMAC from the context keyed once and copied
(:class:`vsis_hil.protocol.secoc.Cmac`), and the bench's whole sender step (freshness, MAC, the
authenticator's bytes) and receiver step (hold, MAC, freshness check). The median of ``--repeat``
runs of ``--number`` calls each.

The bus load takes every raw frame of the log (``/can/<bus>/raw``) and counts its exact length on
the wire: the classic CAN bit stream from SOF to the CRC with its stuff bits (the CRC-15 computed
from the frame), then CRC delimiter, ACK, EOF and intermission (13 bits). The load of a message is
its bits over the log's duration at the bus's bitrate; the worst-case column is the DBC budget's
``vsis-hil busload`` figure for the same frames (every frame stuffed worst case). Lock-step-only
frames (Clock, ClockAck, Heartbeat_CLOCK) are left out, as in the real-time budget.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import timeit
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vsis_hil.protocol import load_protocol  # noqa: E402
from vsis_hil.protocol.busload import classic_frame_bits  # noqa: E402
from vsis_hil.protocol.secoc import Cmac, SecOC  # noqa: E402


def _median_us(fn, number: int, repeat: int) -> float:
    runs = timeit.repeat(fn, number=number, repeat=repeat)
    return statistics.median(runs) / number * 1e6


def cost(number: int, repeat: int) -> dict:
    from cryptography.hazmat.primitives.ciphers import algorithms
    from cryptography.hazmat.primitives.cmac import CMAC

    protocol = load_protocol()
    key = os.urandom(16)
    secoc = SecOC(protocol, key, ["SurfaceCmd"])
    frame = os.urandom(8)
    msg = (64).to_bytes(2, "big") + frame + (1).to_bytes(4, "big")

    def fresh_context():
        c = CMAC(algorithms.AES(key))
        c.update(msg)
        return c.finalize()

    cmac = Cmac(key)
    auth = secoc.authenticator()
    names = []

    def send():
        names.append(auth.auth_frame("SurfaceCmd", frame))

    send()
    verifier = secoc.verifier(["SurfaceCmd"])
    pairs = [auth.auth_frame("SurfaceCmd", frame)[2] for _ in range(number * repeat + 10)]
    it = iter(pairs)

    def receive():
        verifier.frame("SurfaceCmd", frame)
        held, reason = verifier.auth("SurfaceCmd", next(it))
        if held is None:
            raise RuntimeError(f"the benchmark's own frame failed its check: {reason}")

    return {
        "cmac_fresh_context_us": _median_us(fresh_context, number, repeat),
        "cmac_copied_context_us": _median_us(lambda: cmac.tag(msg), number, repeat),
        "sender_step_us": _median_us(lambda: auth.auth_frame("SurfaceCmd", frame), number, repeat),
        "receiver_step_us": _median_us(receive, number, repeat),
        "number": number, "repeat": repeat,
    }


# -- exact classic CAN frame length ------------------------------------------------------------------
def _crc15(bits: list[int]) -> int:
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599
    return crc


def frame_bits(frame_id: int, data: bytes, extended: bool = False) -> int:
    """The length on the wire of a classic data frame, with its actual stuff bits."""
    def bits_of(v: int, n: int) -> list[int]:
        return [(v >> (n - 1 - i)) & 1 for i in range(n)]

    if extended:
        head = [0] + bits_of(frame_id >> 18, 11) + [1, 1] + bits_of(frame_id & 0x3FFFF, 18) + [0, 0, 0]
    else:
        head = [0] + bits_of(frame_id, 11) + [0, 0, 0]  # SOF, id, RTR, IDE, r0
    stream = head + bits_of(len(data), 4) + [b for byte in data for b in bits_of(byte, 8)]
    stream += bits_of(_crc15(stream), 15)
    stuffed, run, last = 0, 0, None
    for b in stream:
        if b == last:
            run += 1
            if run == 5:
                stuffed += 1
                last, run = 1 - b, 1  # the stuff bit starts a new run
                continue
        else:
            last, run = b, 1
    return len(stream) + stuffed + 13


def load_from_log(path: str) -> dict:
    from vsis_hil.mcaplog.reader import McapLog, raw_frames

    protocol = load_protocol()
    log = McapLog(path)
    topics = log.topics()
    first = min(t.first_log_time_ns for t in topics.values() if t.first_log_time_ns is not None)
    last = max(t.last_log_time_ns for t in topics.values() if t.last_log_time_ns is not None)
    duration_s = (last - first) / 1e9
    out: dict = {"log": str(path), "duration_s": round(duration_s, 3), "buses": {}}
    for bus_name, bus in protocol.buses.items():
        rows: dict[str, dict] = {}
        for msg in raw_frames(path, bus_name):
            codec = bus.by_id.get(msg.arbitration_id) if not msg.is_extended_id else None
            name = codec.name if codec is not None else f"0x{msg.arbitration_id:X}"
            if codec is not None and codec.lockstep_only:
                continue
            r = rows.setdefault(name, {"frames": 0, "bits": 0, "worst_bits": 0})
            r["frames"] += 1
            r["bits"] += frame_bits(msg.arbitration_id, bytes(msg.data), msg.is_extended_id)
            r["worst_bits"] += classic_frame_bits(len(msg.data), msg.is_extended_id)
        rate = bus.nominal_bitrate
        for r in rows.values():
            r["frames_per_s"] = round(r["frames"] / duration_s, 1)
            r["load_pct"] = round(100.0 * r["bits"] / duration_s / rate, 3)
            r["worst_pct"] = round(100.0 * r["worst_bits"] / duration_s / rate, 3)
        auth = {n: r for n, r in rows.items() if n.endswith("Auth")}
        out["buses"][bus_name] = {
            "bitrate": rate, "messages": rows,
            "load_pct": round(sum(r["load_pct"] for r in rows.values()), 2),
            "worst_pct": round(sum(r["worst_pct"] for r in rows.values()), 2),
            "authenticators_load_pct": round(sum(r["load_pct"] for r in auth.values()), 2),
            "authenticators_worst_pct": round(sum(r["worst_pct"] for r in auth.values()), 2),
        }
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--log", help="a run's run.mcap: bus load measured from its frames")
    ap.add_argument("--number", type=int, default=20000, help="calls per timing run")
    ap.add_argument("--repeat", type=int, default=5, help="timing runs (the median is printed)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.log:
        res = load_from_log(args.log)
        if args.json:
            print(json.dumps(res, indent=2))
            return 0
        print(f"{res['log']}: {res['duration_s']} s")
        for b, r in res["buses"].items():
            print(f"\nbus {b} at {r['bitrate']} bit/s: {r['load_pct']} % measured, {r['worst_pct']} % worst-case "
                  f"stuffing; authenticators {r['authenticators_load_pct']} % ({r['authenticators_worst_pct']} %)")
            print(f"  {'message':26s} {'frames/s':>9s} {'load %':>8s} {'worst %':>8s}")
            for n, m in sorted(r["messages"].items(), key=lambda kv: -kv[1]["load_pct"]):
                print(f"  {n:26s} {m['frames_per_s']:9.1f} {m['load_pct']:8.3f} {m['worst_pct']:8.3f}")
        return 0
    res = cost(args.number, args.repeat)
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    print(f"per SurfaceCmd frame, median of {args.repeat} x {args.number} calls:")
    print(f"  AES-CMAC, context keyed per frame     {res['cmac_fresh_context_us']:7.2f} us")
    print(f"  AES-CMAC, context keyed once, copied  {res['cmac_copied_context_us']:7.2f} us")
    print(f"  sender: freshness + MAC + frame       {res['sender_step_us']:7.2f} us")
    print(f"  receiver: hold + MAC + freshness      {res['receiver_step_us']:7.2f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
