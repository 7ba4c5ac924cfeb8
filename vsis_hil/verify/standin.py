"""A stand-in controller process: protected frames at fixed rates, until it is killed.

``python -m vsis_hil.verify.standin --frames JSON (--bus-json JSON | --stdout)``

``--frames`` lists ``{"id": arbitration id, "data_id": E2E data id, "payload": hex of a frame
encoded with counter 0, "period_ms": cycle}``; each frame goes out on its cycle with its alive
counter advanced and its CRC recomputed, as the controller's ``TxChannel`` does. With
``--bus-json`` the process opens the bus itself (cross-process interfaces); with ``--stdout`` it
writes ``<u16 id><u8 length><data>`` records to stdout and the parent puts them on an in-process bus
(:class:`vsis_hil.verify.controller.ControllerProcess`). It imports nothing but python-can (bus
mode) and the E2E helpers, so it starts fast; killing it (SIGKILL) stops the frames at once, which is
the point.
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
import time


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m vsis_hil.verify.standin")
    p.add_argument("--frames", required=True)
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--bus-json", help="python-can keyword arguments of the bus")
    g.add_argument("--stdout", action="store_true", help="write frame records to stdout")
    args = p.parse_args(argv)

    from vsis_hil.protocol.e2e import COUNTER_MODULO, frame_crc

    specs = json.loads(args.frames)
    frames = [(int(s["id"]), int(s["data_id"]), bytearray(bytes.fromhex(s["payload"])), float(s["period_ms"]) / 1000.0)
              for s in specs]
    if args.stdout:
        out = sys.stdout.buffer

        def send(fid: int, data: bytes) -> None:
            out.write(struct.pack("<HB", fid, len(data)) + data)
            out.flush()
    else:
        import can

        bus = can.Bus(**json.loads(args.bus_json))

        def send(fid: int, data: bytes) -> None:
            bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))

    counters = [0] * len(frames)
    start = time.monotonic()
    due = [start] * len(frames)
    period = min(f[3] for f in frames)
    k = 0
    while True:
        now = time.monotonic()
        for i, (fid, did, data, cyc) in enumerate(frames):
            if now >= due[i]:
                data[1] = (data[1] & 0xF0) | counters[i]
                data[0] = frame_crc(did, data)
                counters[i] = (counters[i] + 1) % COUNTER_MODULO
                send(fid, bytes(data))
                due[i] += cyc
                if due[i] < now:
                    due[i] = now + cyc
        k += 1
        wait = start + k * period - time.monotonic()
        if wait > 0:
            time.sleep(wait)


if __name__ == "__main__":  # pragma: no cover - run as a child process
    sys.exit(main())
