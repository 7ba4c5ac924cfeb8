#!/usr/bin/env python3
"""The real-time loop's figures with and without a live viewer attached, in the same session.

Runs the default scenario in real time (``vsis-hil bench --mode realtime``: every node on the
executive's one 1 ms loop) alternately without a viewer, and with ``--live 0`` and a Foxglove
WebSocket client that subscribes to the topics a plot of the pitch loop shows (``--topics``) or to
every channel the run advertises (the most a viewer can ask: every raw and decoded topic,
diagnostics and events), and reads everything it is sent. Prints, per case, the
min / median over the repeats of the loop's deadline-miss rate, lateness (p50, p99, max), compute
per tick (p50, p99) and skipped ticks from ``summary.json``, the CPU of the bench process and its
log writer child per simulated second, the log's status, and what the viewer received.

    python tools/bench_live.py [--duration 20] [--repeat 3] [--topics /can/sim/SensorRates,...]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SUBPROTOCOL = "foxglove.websocket.v1"


def viewer(url: str, stop: threading.Event, got: dict, topics: set | None) -> None:
    """Connect as Foxglove does, subscribe to ``topics`` (None: every channel) as they are advertised,
    count what comes."""
    from websockets.sync.client import connect

    end = time.monotonic() + 120
    while True:
        try:
            ws = connect(url, subprotocols=[SUBPROTOCOL], compression=None, max_queue=None)
            break
        except OSError:
            if time.monotonic() > end or stop.is_set():
                return
            time.sleep(0.05)
    got.update(messages=0, channels=0, subscribed=0)
    next_id = 0
    with ws:
        while not stop.is_set():
            try:
                msg = ws.recv(timeout=0.5)
            except TimeoutError:
                continue
            except Exception:  # the run ended and closed the connection
                break
            if isinstance(msg, str):
                doc = json.loads(msg)
                if doc.get("op") == "advertise":
                    subs = []
                    for ch in doc["channels"]:
                        if topics is not None and ch["topic"] not in topics:
                            continue
                        subs.append({"id": next_id, "channelId": ch["id"]})
                        next_id += 1
                    got["channels"] += len(doc["channels"])
                    if subs:
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    got["subscribed"] += len(subs)
            elif msg[:1] == b"\x01":
                got["messages"] += 1
                got["last_log_ns"] = struct.unpack_from("<Q", msg, 5)[0]


def run_once(duration: float, live: bool, topics: set | None = None) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    with tempfile.TemporaryDirectory() as tmp:
        argv = [sys.executable, "-m", "vsis_hil", "bench", "--mode", "realtime", "--duration", str(duration),
                "--out", tmp, "--no-figures", "--quiet", "--json"] + (["--live", "0"] if live else [])
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        proc = subprocess.Popen(argv, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        got: dict = {}
        stop = threading.Event()
        thread = None
        if live:
            line = proc.stderr.readline()
            if not line.startswith("live view: "):
                proc.kill()
                raise SystemExit(f"no live view line: {line}{proc.stderr.read()[-2000:]}")
            thread = threading.Thread(target=viewer, args=(line.split()[2], stop, got, topics), daemon=True)
            thread.start()
        out, err = proc.communicate()
        stop.set()
        if thread is not None:
            thread.join(10)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(argv)}: exit {proc.returncode}\n{err[-3000:]}")
    s = json.loads(out)
    t = s["executive"]["timing"]
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return {"miss_pct": 100 * t["deadline_miss_rate"], "late_p50_us": t["jitter_p50_us"],
            "late_p99_us": t["jitter_p99_us"], "late_max_us": t["jitter_max_us"],
            "compute_p50_us": t["compute_p50_us"], "compute_p99_us": t["compute_p99_us"],
            "skipped": t["ticks_skipped"], "cpu_per_sim_s": cpu / duration,
            "log_status": s["log"]["status"], "live": s.get("live"), "viewer": got}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=20.0, help="real-time seconds per run")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--topics", default="/can/sim/SensorRates,/can/sim/SensorAttitude,/can/fbw/SurfaceCmd,"
                                        "/can/fbw/ElevatorServoStatus,/diag/controller,/log",
                    help="the topics of the smaller viewer (comma-separated)")
    args = ap.parse_args()
    few = set(args.topics.split(","))
    cases = (("no viewer", False, None), (f"{len(few)} topics", True, few), ("every channel", True, None))
    results: dict[str, list[dict]] = {label: [] for label, _, _ in cases}
    for i in range(args.repeat):
        for label, live, topics in cases:
            r = run_once(args.duration, live, topics)
            results[label].append(r)
            print(f"run {i + 1} {label}: {json.dumps(r)}", file=sys.stderr, flush=True)
    keys = [("miss_pct", "misses %", "{:.3f}"), ("late_p50_us", "late p50 us", "{:.1f}"),
            ("late_p99_us", "late p99 us", "{:.1f}"), ("late_max_us", "late max us", "{:.0f}"),
            ("compute_p50_us", "compute p50 us", "{:.0f}"), ("compute_p99_us", "compute p99 us", "{:.0f}"),
            ("cpu_per_sim_s", "CPU s / sim s", "{:.2f}")]
    print(f"{args.duration:g} s of the default scenario in real time, {args.repeat} repeats alternating "
          f"(min / median)")
    print(f"{'case':16s}" + "".join(f"{h:>18s}" for _, h, _ in keys) + f"{'skipped':>9s}  log")
    for label, rs in results.items():
        cells = []
        for k, _, fmt in keys:
            v = [r[k] for r in rs]
            cells.append(f"{fmt.format(min(v))} / {fmt.format(statistics.median(v))}")
        print(f"{label:16s}" + "".join(f"{c:>18s}" for c in cells)
              + f"{max(r['skipped'] for r in rs):>9d}  {', '.join(sorted({r['log_status'] for r in rs}))}")
    for label, rs in results.items():
        for r in rs:
            if not r["live"]:
                continue
            lv, vw = r["live"], r["viewer"]
            print(f"{label}: {vw.get('subscribed', 0)} of {vw.get('channels', 0)} channels subscribed, "
                  f"{vw.get('messages', 0)} messages received; server sent {lv.get('messages_sent')}, "
                  f"dropped {lv.get('messages_dropped')}")


if __name__ == "__main__":
    main()
