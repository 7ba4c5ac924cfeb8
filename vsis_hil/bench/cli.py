"""``vsis-hil bench``, ``vsis-hil node`` and ``vsis-hil config show``."""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path

import yaml

from vsis_hil.cliutil import CommandResult, add_json_flag, table
from vsis_hil.protocol.buses import add_bus_arguments, apply_bus_arguments

#: Foxglove's usual port for a WebSocket data source (``vsis_hil.mcaplog.live.DEFAULT_PORT``)
DEFAULT_LIVE_PORT = 8765

BENCH_EPILOG = """examples:
  vsis-hil bench                                  default scenario, lock-step on the in-process buses, ./vsis-run
  vsis-hil bench --mode offline --duration 20 --out /tmp/run
  vsis-hil bench --model CAPR --json
  vsis-hil bench --set control.settings.cap=0.25 --set control.settings.zeta_q=0.15
  vsis-hil bench --mode realtime --duration 60
  vsis-hil bench --live --pace 1                  watch it in Foxglove / Lichtblick: ws://127.0.0.1:8765
  vsis-hil bench -i socketcan -c vcan0,vcan1 --placement processes
  vsis-hil bench --console --pace 1 -i socketcan -c vcan0,vcan1   fly it from the experimenter's console
"""


def register_cli(sub) -> None:
    p = sub.add_parser("bench", help="run a scenario end to end (the bench's main job)",
                       description="Run a bench scenario: trim, engage sequence, task; writes run.mcap, "
                                   "summary.json and run.png into the output folder.",
                       epilog=BENCH_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", help="bench configuration YAML (default: the shipped default scenario)")
    p.add_argument("--mode", choices=("offline", "lockstep", "realtime"), help="time mode (default: the configuration's deployment.mode, lockstep in the shipped scenario)")
    p.add_argument("--placement", choices=("threads", "executive", "processes"), help="node placement (default: the configuration's deployment.placement, executive in the shipped scenario)")
    p.add_argument("--duration", type=float, metavar="S", help="scenario duration, s (default: the configuration's scenario.duration_s, 60 in the shipped scenario)")
    p.add_argument("--model", choices=("FULL", "CAPR"), help="FULL (servos + aircraft) or CAPR (reference model alone) "
                   "(default: the configuration's scenario.model, FULL in the shipped scenario)")
    p.add_argument("--out", default="vsis-run", metavar="DIR", help="output folder (default ./vsis-run)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one configuration value, e.g. control.settings.cap=0.45 (YAML value)")
    p.add_argument("--pace", type=float, metavar="X",
                   help="lock-step: at most X simulated seconds per wall-clock second (1: wall-clock speed; "
                        "default: the configuration's deployment.pace, 0 = as fast as the nodes go)")
    p.add_argument("--console", action="store_true",
                   help="run the experimenter's console for this run (vsis-hil console, a web page on localhost) "
                        "in place of the scripted experimenter; needs a cross-process bus (-i socketcan, udp_multicast)")
    p.add_argument("--console-port", type=int, default=8080, metavar="PORT", help="the console's HTTP port")
    p.add_argument("--live", type=int, nargs="?", const=DEFAULT_LIVE_PORT, metavar="PORT",
                   help=f"serve the run's topics live over the Foxglove WebSocket protocol on ws://127.0.0.1:PORT "
                        f"(Foxglove, Lichtblick; default port {DEFAULT_LIVE_PORT}, 0: any free port); needs the 'live' extra")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    add_bus_arguments(p)
    add_json_flag(p)
    p.set_defaults(func=cmd_bench)

    n = sub.add_parser("node", help="run one bench node alone on the configured buses",
                       description="Run one node (controller, servo, plant, stick, panel, experimenter) on the "
                                   "buses of the configuration, so a real device can replace any other.",
                       epilog="examples:\n  vsis-hil node servo --config bench.yaml -i socketcan -c vcan0,vcan1\n"
                              "  vsis-hil node controller --mode realtime --duration 30",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    n.add_argument("name", choices=("controller", "servo", "plant", "stick", "panel", "experimenter", "logger"))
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

    c = sub.add_parser("config", help="show the effective configuration",
                       description="Print the effective configuration (defaults, file, overrides) as YAML.",
                       epilog="examples:\n  vsis-hil config show\n  vsis-hil config show --config bench.yaml --json",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    csub = c.add_subparsers(dest="config_command", metavar="ACTION", required=True)
    s = csub.add_parser("show", help="print the effective configuration")
    s.add_argument("--config", help="bench configuration YAML (default: the shipped default scenario)")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one configuration value, e.g. scenario.duration_s=20 (YAML value; repeatable)")
    add_json_flag(s)
    s.set_defaults(func=cmd_config_show)


def parse_sets(items) -> dict:
    from vsis_hil.errors import ConfigError
    from vsis_hil.schema import merge

    out: dict = {}
    for item in items:
        if "=" not in item:
            raise ConfigError("--set", f"expected KEY=VALUE, got {item!r}")
        key, raw = item.split("=", 1)
        from vsis_hil.config import load_yaml

        try:
            value = load_yaml(raw)
        except yaml.YAMLError:
            value = raw
        node: dict = {}
        cur = node
        parts = key.strip().split(".")
        for p in parts[:-1]:
            cur[p] = {}
            cur = cur[p]
        cur[parts[-1]] = value
        out = merge(out, node)
    return out


def load_with_overrides(args, extra: dict | None = None):
    from dataclasses import replace

    from vsis_hil.config import load_config
    from vsis_hil.schema import merge

    over = parse_sets(getattr(args, "set", []) or [])
    if extra:
        over = merge(over, extra)
    cfg = load_config(args.config, overrides=over)
    buses = apply_bus_arguments(cfg.buses, args)
    if buses != cfg.buses:
        cfg = replace(cfg, buses=buses)
    return cfg


def cmd_bench(args) -> CommandResult:
    from vsis_hil.bench.run import run_bench

    extra: dict = {}
    if args.mode:
        extra.setdefault("deployment", {})["mode"] = args.mode
    if args.placement:
        extra.setdefault("deployment", {})["placement"] = args.placement
    if args.duration is not None:
        extra.setdefault("scenario", {})["duration_s"] = args.duration
    if args.model:
        extra.setdefault("scenario", {})["model"] = args.model
    if args.pace is not None:
        extra.setdefault("deployment", {})["pace"] = args.pace
    cfg = load_with_overrides(args, extra)
    live = _bind_live(args.live)
    if cfg.deployment.pace > 0 and cfg.deployment.mode != "lockstep":
        from vsis_hil.errors import ConfigError
        raise ConfigError("--pace" if args.pace is not None else "deployment.pace",
                          f"expected lock-step mode for a paced run (real time is paced by itself; offline "
                          f"has no clock), got mode {cfg.deployment.mode!r}")
    console = world = None
    if live is not None:
        print(f"live view: ws://127.0.0.1:{live.getsockname()[1]} (Foxglove WebSocket; Foxglove or Lichtblick: "
              f"open connection)", file=sys.stderr, flush=True)
    if args.console:
        from vsis_hil.bench.world import build_world
        from vsis_hil.console.launch import start_console, with_console

        world = build_world(with_console(cfg))
        Path(args.out).mkdir(parents=True, exist_ok=True)
        console = start_console(world.cfg, Path(args.out), port=args.console_port, trim_info=world.trim_info,
                                open_browser=not (args.quiet or args.json))
    try:
        res = run_bench(world.cfg if world is not None else cfg, args.out, progress=not (args.quiet or args.json),
                        figures=not args.no_figures, world=world, live=live)
    finally:
        if live is not None and live.fileno() != -1:
            live.close()  # the run did not get as far as its log writer
        if console is not None:
            console.stop()
    s = res.summary
    m = s["metrics"]
    if "error" in m:
        from vsis_hil.errors import NodeError
        raise NodeError(f"run gave no measures ({m['error']}); outputs in {res.out_dir}")
    task = m.get("task", {})
    band = {"roc": "rate of climb", "bank": "bank"}.get(task.get("kind"), "-")
    rows = [[f"performance ratio ({band} in band, task time)", m.get("performance_ratio")],
            ["pitch / roll control activity [deg^2] (task time)",
             f"{_num(m.get('pitch_control_activity_deg2'))} / {_num(m.get('roll_control_activity_deg2'))}"],
            ["elevator saturation max / total [s]",
             f"{m['saturation']['elevator']['max_continuous_s']:.2f} / {m['saturation']['elevator']['total_s']:.2f}"],
            ["elevator combined flag max / total [s]",
             f"{m['saturation']['elevator']['combined_max_continuous_s']:.2f} / {m['saturation']['elevator']['combined_total_s']:.2f}"],
            ["aileron saturation max / total [s]",
             f"{m['saturation']['aileron']['max_continuous_s']:.2f} / {m['saturation']['aileron']['total_s']:.2f}"],
            ["elevator increment achieved / requested [deg]",
             f"{m['increment']['elevator']['max_achieved_deg']:.2f} / {m['increment']['elevator']['max_requested_deg']:.2f}"],
            ["aileron increment achieved / requested [deg]",
             f"{m['increment']['aileron']['max_achieved_deg']:.2f} / {m['increment']['aileron']['max_requested_deg']:.2f}"],
            ["pitch tracking NRMS", m["tracking"]["pitch"]["nrms"]],
            ["pitch / roll attitude error RMS [deg]",
             f"{_num(m['tracking']['pitch'].get('attitude_rms_deg'))} / {_num(m['tracking']['roll'].get('attitude_rms_deg'))}"],
            *([["rudder saturation max / total [s]",
                f"{m['saturation']['rudder']['max_continuous_s']:.2f} / {m['saturation']['rudder']['total_s']:.2f}"],
               ["rudder increment achieved [deg], max sideslip [deg]",
                f"{_num(m['increment'].get('rudder', {}).get('max_achieved_deg'))}, {_num(m.get('max_beta_deg'))}"]]
              if "rudder" in m["saturation"] else []),
            *_pilot_rows(s.get("pilot"), m.get("stick")),
            ["engaged [s]", m.get("engaged_s")],
            ["interlock events", len(m.get("interlock_events", []))],
            ["speed [x real time]", s.get("speed_x_realtime")],
            ["log", _log_row(s.get("log", {}))]]
    ex = s.get("executive", {})
    if ex.get("timing", {}).get("loops"):
        t = ex["timing"]
        rows.append(["tick misses / skipped", f"{t['deadline_miss_rate']:.4%} / {t['ticks_skipped']}"])
        rows.append(["tick lateness p50 / p99 / max [us]",
                     f"{t['jitter_p50_us']:.0f} / {t['jitter_p99_us']:.0f} / {t['jitter_max_us']:.0f}"])
        rows.append(["tick compute p50 / p99 [us]", f"{t['compute_p50_us']:.0f} / {t['compute_p99_us']:.0f}"])
        rows.append(["scheduler", ex.get("scheduler", "")])
    if "realtime" in s:
        for node, t in s["realtime"].items():
            if t.get("loops"):
                rows.append([f"{node}: misses / p99 jitter [us]",
                             f"{t['deadline_miss_rate']:.4%} / {t['jitter_p99_us']:.0f}"])
    sc = s["scenario"]
    head = (f"{sc['model']} {sc['mode']} ({sc['placement']}): {sc['duration_s']:g} s at {sc['alt_m']:.0f} m, "
            f"{sc['tas_m_s']:.0f} m/s TAS, CAP {sc['cap']}, zeta_q {sc['zeta_q']}")
    files = [f"  {res.mcap_path}", f"  {res.out_dir / 'summary.json'}"] + [f"  {f}" for f in res.figures]
    text = head + "\n" + table(["measure", "value"], rows) + "\noutputs:\n" + "\n".join(files)
    return CommandResult(data=s, text=text)


def _num(v, fmt: str = ".3g") -> str:
    return "-" if v is None else format(v, fmt)


def _pilot_rows(pilot, stick) -> list:
    """The pilot model's pitch loop as designed and its time at the stick's stops."""
    rows = []
    if pilot:
        q = pilot["pitch"]
        rows.append(["pilot pitch: lead / lag [s], gain", f"{q['design']['lead_s']:.2f} / {q['design']['lag_s']:.2f}, "
                                                        f"{q['design']['gain']:.3g} {pilot['output_unit']} per m/s"])
        rows.append(["pilot pitch: crossover [rad/s], phase margin [deg]",
                     f"{q['crossover_rad_s']:g}, {q['phase_margin_deg']:.1f}"])
    if stick:
        pct = [("-" if stick[a]["at_stop_frac"] is None else f"{100 * stick[a]['at_stop_frac']:.1f}")
               for a in ("pitch", "roll")]
        rows.append(["stick at a stop, pitch / roll [% of task]", " / ".join(pct)])
    return rows


def _log_row(log: dict) -> str:
    """The log's completeness in one cell: frames logged, and what is missing or dropped."""
    n = sum((log.get("frames") or {}).values())
    status = log.get("status", "-")
    return f"{n} frames, complete" if status == "ok" else f"{n} frames, {status}"


def _bind_live(port):
    """The live view's listening socket for ``--live PORT``, or None without ``--live``."""
    if port is None:
        return None
    from vsis_hil.mcaplog.live import bind_live

    return bind_live(port, "--live")


def cmd_config_show(args) -> CommandResult:
    from vsis_hil.config import effective_config

    cfg = load_with_overrides(args)
    data = effective_config(cfg)
    return CommandResult(data=data, text=yaml.safe_dump(data, sort_keys=False).rstrip())


def _watch_parent(pid: int, stop: threading.Event, period_s: float = 0.05) -> threading.Thread:
    """Stop this node once ``pid`` is no longer its parent (the bench died, even by SIGKILL, and
    the node was handed to another process).

    Two mechanisms, so that neither depends on the other. The kernel's parent-death signal
    (``PR_SET_PDEATHSIG``, SIGTERM, set here by the node itself: no ``preexec_fn`` in the bench,
    which forks from a process with threads) tells the node at once. It is one signal, handled by a
    Python handler that only runs when the main thread returns to the interpreter, and it is sent
    when the thread that started the node ends. So a thread also watches ``getppid()`` every
    ``period_s``; once the bench is gone it sets ``stop`` itself (the node's loop ends at its next
    tick and finishes its log, whatever the main thread is blocked in), signals SIGTERM to the
    process, and arms, from this thread, the 5 s alarm that ends the process if finishing hangs
    (SIGALRM has no handler: the kernel ends the process without Python code)."""
    _set_parent_death_signal(pid)

    def watch() -> None:
        while not stop.is_set():
            if os.getppid() != pid:
                signal.alarm(5)
                stop.set()
                os.kill(os.getpid(), signal.SIGTERM)
                return
            time.sleep(period_s)

    t = threading.Thread(target=watch, name="parent-watch", daemon=True)
    t.start()
    return t


def _set_parent_death_signal(pid: int) -> bool:
    """SIGTERM from the kernel when the parent ends (Linux); checked against ``pid`` after the
    call, which closes the race with a parent that died before it (the watch then sees it)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(1, int(signal.SIGTERM), 0, 0, 0) != 0:  # PR_SET_PDEATHSIG
            return False
    except (OSError, AttributeError):
        return False
    return os.getppid() == pid


def stop_on_signals(parent_pid: int | None) -> threading.Event:
    """The stop event of a process the bench may start (a node, the console): set on SIGINT and
    SIGTERM, and once ``parent_pid`` (if given) is no longer this process's parent."""
    stop = threading.Event()

    def on_signal(signum, frame):
        stop.set()
        if signum == signal.SIGTERM:
            # told to stop (by the bench, or by the kernel when the bench died): finish the log,
            # but end within seconds whatever blocks
            signal.alarm(5)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    if parent_pid is not None:
        _watch_parent(parent_pid, stop)
    return stop


def cmd_node(args) -> CommandResult:
    from vsis_hil.bench.run import NODE_BUSES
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
    live = _bind_live(args.live)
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

            writer = LogWriterProcess(args.log, list(NODE_BUSES[args.name]), {},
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
            for b in NODE_BUSES[args.name]:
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
