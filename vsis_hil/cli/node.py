"""``vsis-hil node``: one bench node alone on the configured buses, so a real device can replace any other."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from vsis_hil.cli.common import (DEFAULT_LIVE_PORT, CommandResult, bind_live, load_with_overrides,
                                 stop_on_signals)
from vsis_hil.config import BENCH_NODES
from vsis_hil.protocol.buses import add_bus_arguments


def register_cli(sub) -> None:
    n = sub.add_parser("node", help="run one bench node alone on the configured buses",
                       description=f"Run one node ({', '.join(BENCH_NODES)}; or the logger, which records every "
                                   "frame) on the buses of the configuration, so a real device can replace any "
                                   "other.",
                       epilog="examples:\n  vsis-hil node servo --config bench.yaml -i socketcan -c vcan0,vcan1\n"
                              "  vsis-hil node controller --mode realtime --duration 30",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    n.add_argument("name", choices=(*BENCH_NODES, "logger"))
    n.add_argument("--config", help="bench configuration YAML")
    n.add_argument("--mode", choices=("lockstep", "realtime"), help="time mode (default from the configuration)")
    n.add_argument("--duration", type=float, metavar="S", help="real-time duration, s (default: the configuration's scenario.duration_s)")
    n.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one configuration value, e.g. interlock.cmd_timeout_ticks=25 (YAML value; repeatable)")
    n.add_argument("--t0-ns", type=int, help="log time of tick 0 (lock-step), ns since the Unix epoch")
    n.add_argument("--log", metavar="FILE", help="write this node's diagnostics (logger: every frame) to FILE")
    n.add_argument("--summary", metavar="FILE", help="write the node's summary JSON to FILE at exit")
    n.add_argument("--live", type=int, nargs="?", const=DEFAULT_LIVE_PORT, metavar="PORT",
                   help=f"serve the --log file's topics live over the Foxglove WebSocket protocol on "
                        f"ws://127.0.0.1:PORT (default port {DEFAULT_LIVE_PORT}); needs the 'live' extra")
    n.add_argument("--parent-pid", type=int, metavar="PID",
                   help="stop (as on SIGTERM) when process PID is no longer this node's parent: the bench "
                        "that started it died, even by SIGKILL")
    add_bus_arguments(n)
    n.set_defaults(func=cmd_node)


def cmd_node(args) -> CommandResult:
    from vsis_hil.bench.run import node_buses
    from vsis_hil.bench.world import build_world, make_logics
    from vsis_hil.config import effective_config
    from vsis_hil.runtime.busrunner import BusRunner
    from vsis_hil.runtime.realtime import RealtimeSettings
    from vsis_hil.protocol.buses import open_bus

    extra = {}
    if args.mode:
        extra["deployment"] = {"mode": args.mode}
    if args.duration is not None:
        extra.setdefault("scenario", {})["duration_s"] = args.duration
    cfg = load_with_overrides(args, extra)
    mode = cfg.deployment.mode
    if mode == "offline":
        from vsis_hil.errors import ConfigError
        raise ConfigError("deployment.mode", "expected lockstep or realtime for a node on the bus, got 'offline'")
    if args.live is not None and not args.log:
        from vsis_hil.errors import ConfigError
        raise ConfigError("--live", "expected --log FILE with it (the live view serves the log being written), got none")
    live = bind_live(args.live)
    url = f"ws://127.0.0.1:{live.getsockname()[1]}" if live is not None else None
    server = None
    world = build_world(cfg)
    stop = stop_on_signals(args.parent_pid)
    opened = []
    summary: dict = {}
    logger = None
    writer = None
    try:
        if args.log and args.name == "logger":
            from vsis_hil.mcaplog import McapLogger
            from vsis_hil.mcaplog.decoded import log_schemas
            if live is not None:
                from vsis_hil.mcaplog.live import LiveServer
                server = LiveServer(live)
                live = None
                print(f"live view: {server.url} (Foxglove WebSocket)", file=sys.stderr, flush=True)
            logger = McapLogger(args.log, config=None, chunk_seconds=cfg.logging.chunk_seconds,
                                schemas=log_schemas(world.protocol), live=server)
        elif args.log:
            # the node's diagnostics and events are recorded in its loop and written by a child
            # process, as the bench's own log: no file, lock or JSON on the node's tick
            from vsis_hil.mcaplog.recorder import LogWriterProcess

            writer = LogWriterProcess(args.log, list(node_buses(world.protocol, args.name)), {},
                                      logger_kwargs={"config": effective_config(cfg),
                                                     "chunk_seconds": cfg.logging.chunk_seconds,
                                                     "metadata": {"node": {"name": args.name, "mode": mode}}},
                                      max_blocks=cfg.logging.realtime_buffer_blocks if mode == "realtime" else None,
                                      live=live)
            if live is not None:
                print(f"live view: {url} (Foxglove WebSocket)", file=sys.stderr, flush=True)
                live = None
        if args.name == "logger":
            import can

            from vsis_hil.mcaplog.decoded import log_decoder

            if logger is None:
                from vsis_hil.errors import ConfigError
                raise ConfigError("--log", "expected a file for the logger node, got none")
            notifiers = []
            for b in cfg.buses:
                bus = open_bus(b, cfg.buses[b])
                opened.append(bus)
                notifiers.append(can.Notifier(bus, [logger.listener_for(b, decoder=log_decoder(world.protocol, b))]))
            end = None if args.duration is None else time.monotonic() + args.duration
            while not stop.is_set() and (end is None or time.monotonic() < end):
                time.sleep(0.1)
            for n in notifiers:
                n.stop()
            summary = {"frames": logger.stats}
        else:
            from vsis_hil.protocol.secoc import SecOC

            logic = make_logics(world, [args.name])[args.name]
            buses = {}
            for b in node_buses(world.protocol, args.name):
                buses[b] = open_bus(b, cfg.buses[b])
                opened.append(buses[b])

            rec = writer.recorder() if writer is not None else None
            # the node has its process to itself: its loop runs as the executive's does (SCHED_FIFO
            # when permitted, deployment.rt_*, the collector off)
            runner = BusRunner(logic, world.protocol, buses, mode=mode, log=rec.record if rec is not None else None,
                               t0_ns=args.t0_ns, stop=stop,
                               startup_timeout_s=cfg.deployment.startup_timeout_s,
                               tick_timeout_s=cfg.deployment.tick_timeout_s,
                               duration_s=cfg.scenario.duration_s if mode == "realtime" else None,
                               dt_s=cfg.control.dt_s, poll=rec.poll if rec is not None else None,
                               realtime=RealtimeSettings.from_config(cfg.deployment) if mode == "realtime" else None,
                               secoc=SecOC.from_config(world.protocol, cfg.security))
            # a node alone on its buses waits for the others: say for whom and how long, rather than seem to hang
            waits_for = ("the clock frame" if mode == "lockstep"
                         else "the heartbeats of " + ", ".join(sorted(logic.peers)) if logic.peers else "")
            if waits_for:
                print(f"node {args.name}: waiting up to {cfg.deployment.startup_timeout_s:g} s for {waits_for}",
                      file=sys.stderr, flush=True)
            summary = runner.run()
    finally:
        if logger is not None:
            logger.close()
        if server is not None:
            summary["live"] = server.close()
        if live is not None:
            live.close()
        if writer is not None:
            res = writer.close("ok" if summary else "interrupted: the node stopped before its summary")
            summary["log"] = {"status": res.get("status", "n/a"), "dropped_records": writer.dropped()}
        for b in opened:
            b.shutdown()
        if args.summary:
            Path(args.summary).write_text(json.dumps(summary, default=str))
    return CommandResult(data=summary, text=json.dumps(summary, default=str, indent=1))
