"""``vsis-hil console``: the experimenter station as a web page, a bus node in its own process."""

from __future__ import annotations

import argparse
import json
import sys

from vsis_hil.cli.common import CommandResult
from vsis_hil.protocol.buses import add_bus_arguments

EPILOG = """examples:
  vsis-hil console -i socketcan -c vcan0,vcan1             the station for a bench (or aircraft) on vcan0/vcan1
  vsis-hil console --config hil --port 8081
  vsis-hil bench --console --pace 1 -i socketcan -c vcan0,vcan1   a bench run with its console (lock-step at wall-clock speed)

The page is served on http://127.0.0.1:PORT/ only. The station joins the bus once a page is open
(so the run starts with the experimenter watching); a second console on the same bus, and every
page but the first on one console, is read-only.
"""


def register_cli(sub) -> None:
    p = sub.add_parser("console", help="the experimenter's console: a web page on the bus",
                       description="Run the experimenter station (DBC node EXP_STATION) as a web page on "
                                   "localhost: live strips, settings staged and committed, triggers per axis, "
                                   "interlock events, the CAP-zeta chart. Speaks only the DBC's frames.",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", help="bench configuration YAML (the buses, the task, the settings at the start)")
    p.add_argument("--port", type=int, default=8080, help="HTTP port on 127.0.0.1 (0: any free port)")
    p.add_argument("--mode", choices=("lockstep", "realtime"), help="time mode of the run (default from the configuration)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one configuration value (YAML value; repeatable)")
    p.add_argument("--category", choices=("A", "B", "C"), default="A",
                   help="flight-phase category of the CAP-zeta chart's level boundaries")
    p.add_argument("--update-hz", type=float, default=20.0, help="page updates per second")
    p.add_argument("--no-wait", action="store_true",
                   help="join the bus at once instead of when the first page is open")
    p.add_argument("--read-only", action="store_true", help="only watch: send nothing on the bus")
    p.add_argument("--summary", metavar="FILE", help="write the station's summary JSON to FILE at exit")
    p.add_argument("--parent-pid", type=int, metavar="PID", help="stop when process PID is no longer the parent")
    add_bus_arguments(p)
    p.set_defaults(func=cmd_console)


def cmd_console(args) -> CommandResult:
    from vsis_hil.cli.common import load_with_overrides, stop_on_signals
    from vsis_hil.console.monitor import BusMonitor, ConsoleModel, other_station
    from vsis_hil.console.reference import start_pitch_reference
    from vsis_hil.console.server import ConsoleApp, ConsoleServer, build_meta
    from vsis_hil.console.settings import initial_values, setting_specs
    from vsis_hil.console.process import StationProcess
    from vsis_hil.console.station import Transactions, Triggers
    from vsis_hil.errors import ConfigError
    from vsis_hil.protocol import load_protocol
    from vsis_hil.protocol.buses import open_bus

    extra = {"deployment": {"mode": args.mode}} if args.mode else None
    cfg = load_with_overrides(args, extra)
    mode = cfg.deployment.mode
    if mode == "offline":
        raise ConfigError("deployment.mode", "expected lockstep or realtime for the console on the bus, got 'offline'")
    if not 0 <= args.port <= 65535:
        raise ConfigError("--port", f"expected 0..65535, got {args.port}")
    if not 1.0 <= args.update_hz <= 60.0:
        raise ConfigError("--update-hz", f"expected 1..60 updates per second, got {args.update_hz:g}")
    protocol = load_protocol()
    model = ConsoleModel(protocol, initial_values(cfg.control.settings, cfg.servo.model), task=cfg.scenario.task,
                         roc_offset_m_s=cfg.condition.roc_m_s, dt_s=cfg.control.dt_s)
    start_pitch_reference(model, cfg)
    stop = stop_on_signals(args.parent_pid)
    opened = []
    server = None
    summary: dict = {}
    try:
        listen = {b: open_bus(b, cfg.buses[b]) for b in cfg.buses}
        opened.extend(listen.values())
        monitor = BusMonitor(model, listen).start()
        read_only = "started with --read-only" if args.read_only else None
        if read_only is None and other_station(model, 0.5):
            read_only = "another experimenter station (EXP_STATION) is already on the bus"
        triggers, transactions = Triggers(), Transactions()
        app = ConsoleApp(model, triggers, transactions, build_meta(cfg, mode, args.category, setting_specs()),
                         read_only=read_only)
        try:
            server = ConsoleServer(app, port=args.port, update_hz=args.update_hz).start()
        except OSError as err:
            raise ConfigError("--port", f"cannot serve on 127.0.0.1:{args.port}: {err.strerror or err}") from None
        print(f"console: {server.url}" + (f" (read-only: {read_only})" if read_only else ""), flush=True)
        if read_only is None:
            if not args.no_wait:
                print("console: waiting for a page to open before joining the bus", file=sys.stderr, flush=True)
                while not stop.is_set() and not app.controlled.wait(0.1):
                    pass
            if not stop.is_set():
                station = StationProcess(cfg, mode, triggers, transactions).start()
                model.note("run", f"station on the bus ({mode})")
                summary = station.wait(stop)
                if "error" in summary:
                    model.note("run", f"station stopped: {summary['error']}")
                    print(f"console: {summary['error']}", file=sys.stderr, flush=True)
                elif "scheduler" in summary:
                    model.note("run", f"station loop: {summary['scheduler']}")
                triggers.release_all()
                model.note("run", "station off the bus: the page stays until the console is stopped")
        # keep the page up (the run's end, the last values) until told to stop
        while not stop.wait(0.2):
            pass
        monitor.stop()
    finally:
        if server is not None:
            server.close()
        for b in opened:
            b.shutdown()
        summary["e2e_errors_heard"] = model.status()["e2e"]
        if args.summary:
            from pathlib import Path

            Path(args.summary).write_text(json.dumps(summary, default=str))
    return CommandResult(data=summary, text="console stopped")
