"""SocketCAN throughput of the bench's bus path, against the in-process bus measured in the same run.

Figures (each on socketcan and on the baseline interface, with the ratio):

1. one-way burst: frames per second from one python-can bus to another on the same channel,
   receiver in a thread (what a logger or a node's receive path can take);
2. lock-step: ticks per second of a two-node exchange (a command out, its echo back, every tick)
   under the bench's clock node: the rate a lock-step bench run advances with.

Run it where vcan0/vcan1 exist, e.g. in the CI guest:

    bash ../shared/tools/vcan-vm python tools/bench_socketcan.py
    python tools/bench_socketcan.py --baseline virtual --frames 20000 --ticks 2000
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
import uuid
from pathlib import Path

import can

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vsis_hil.nodes.base import NodeLogic  # noqa: E402
from vsis_hil.runtime.busrunner import BusRunner  # noqa: E402
from vsis_hil.errors import NodeError  # noqa: E402
from vsis_hil.runtime.lockstep import STOP_TICK, ClockNode, NodeThreads  # noqa: E402
from vsis_hil.protocol import load_protocol  # noqa: E402

PROTOCOL = load_protocol()


def channels(interface: str) -> dict[str, dict]:
    if interface == "socketcan":
        return {"fbw": {"interface": "socketcan", "channel": "vcan0"},
                "sim": {"interface": "socketcan", "channel": "vcan1"}}
    tag = uuid.uuid4().hex[:8]
    return {"fbw": {"interface": interface, "channel": f"b_fbw_{tag}"},
            "sim": {"interface": interface, "channel": f"b_sim_{tag}"}}


def burst(interface: str, n: int) -> float:
    """Frames/s received of ``n`` frames sent back to back (the receiver must get them all)."""
    ch = channels(interface)["fbw"]
    tx, rx = can.Bus(**ch), can.Bus(**ch)
    if interface == "socketcan":
        from vsis_hil.protocol.buses import set_receive_buffer

        set_receive_buffer(rx.socket, 8 << 20)  # room for the whole burst: measure rate, not loss
    got = [0]
    done = threading.Event()

    def receive():
        while got[0] < n:
            if rx.recv(timeout=2.0) is None:
                break
            got[0] += 1
        done.set()

    msg = can.Message(arbitration_id=0x040, data=bytes(8), is_extended_id=False)
    t = threading.Thread(target=receive)
    t.start()
    t0 = time.perf_counter()
    for _ in range(n):
        tx.send(msg, timeout=1.0)
    done.wait()
    dt = time.perf_counter() - t0
    t.join()
    tx.shutdown()
    rx.shutdown()
    if got[0] != n:
        raise SystemExit(f"{interface}: received {got[0]} of {n} frames")
    return n / dt


class Commander(NodeLogic):
    name = "controller"
    dbc_nodes = ("CONTROLLER",)
    consumes = {"ElevatorServoStatus": "fbw"}

    def step(self, tick, inbox):
        return {"SurfaceCmd": {"de_cmd_rad": 0.0, "da_cmd_rad": 0.0, "dr_cmd_rad": 0.0}}


class Echo(NodeLogic):
    name = "servo"
    dbc_nodes = ("SERVO_ELEV",)
    consumes = {"SurfaceCmd": "fbw"}

    def step(self, tick, inbox):
        return {"ElevatorServoStatus": {"surface_rad": 0.0, "servo_rad": 0.0, "current_a": 0.0, "engaged": 0,
                                        "active": 0, "saturated": 0, "torque_limited": 0, "fault": 0,
                                        "reduction_active": 0}}


def lockstep(interface: str, n_ticks: int) -> float:
    ch = channels(interface)
    opened = []
    runners = []
    for logic in (Commander(), Echo()):
        b = can.Bus(**ch["fbw"])
        opened.append(b)
        runners.append(BusRunner(logic, PROTOCOL, {"fbw": b}, mode="lockstep"))
    cb = can.Bus(**ch["fbw"])
    opened.append(cb)
    clock = ClockNode(PROTOCOL, {"fbw": cb}, {"fbw": {"CONTROLLER", "SERVO_ELEV"}})
    threads = NodeThreads(runners, also_stop=(clock.stop,))
    try:
        with threads:
            try:
                clock.wait_heartbeats()
                t0 = time.perf_counter()
                for k in range(n_ticks):
                    clock.send_clock(k)
                    clock.wait_acks(k)
                dt = time.perf_counter() - t0
            finally:
                clock.send_clock(STOP_TICK)
        threads.raise_first()  # a node's failure, not the clock's stop that follows from it
    except NodeError:
        threads.raise_first()
        raise
    finally:
        for b in opened:
            b.shutdown()
    return n_ticks / dt


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="vsis_local", choices=("vsis_local", "virtual"))
    ap.add_argument("--frames", type=int, default=10_000, help="frames of the burst (default 10000)")
    ap.add_argument("--ticks", type=int, default=1000, help="lock-step ticks (default 1000)")
    args = ap.parse_args(argv)
    rows = []
    for label, fn, n, unit in (("one-way burst", burst, args.frames, "frames/s"),
                               ("lock-step exchange (2 nodes + clock)", lockstep, args.ticks, "ticks/s")):
        base = fn(args.baseline, n)
        sc = fn("socketcan", n)
        rows.append((label, unit, sc, base, sc / base))
    print(f"{'measure':<38} {'unit':<9} {'socketcan':>10} {args.baseline:>10} {'ratio':>7}")
    for label, unit, sc, base, ratio in rows:
        print(f"{label:<38} {unit:<9} {sc:>10.0f} {base:>10.0f} {ratio:>7.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
