"""``vsis-hil bench``: run a scenario end to end."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vsis_hil.cli.common import (DEFAULT_LIVE_PORT, CommandResult, add_json_flag, bind_live, load_with_overrides,
                                 parse_sets, table)
from vsis_hil.protocol.buses import add_bus_arguments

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
    p.add_argument("--engine", choices=("nodes", "compiled"),
                   help="offline: nodes (each node's logic in Python; the configuration's deployment.engine, nodes "
                        "in the shipped scenario) or compiled (the same closed loop as one compiled kernel, about "
                        "10x the nodes' speed: offline, unquantised, no frame log; sets those three unless given)")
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


def cmd_bench(args) -> CommandResult:
    from vsis_hil.mcaplog.child import WriterChild

    live = bind_live(args.live)
    live_url = f"ws://127.0.0.1:{live.getsockname()[1]}" if live is not None else None
    # the log writer's process loads its imports while this one loads the bench's (~1 s)
    writer = WriterChild(live)
    try:
        return _bench(args, writer, live_url)
    finally:
        writer.kill()  # (reaps it after a run; stops it when the run never started)


def _bench(args, writer, live_url: str | None) -> CommandResult:
    import vsis_hil.hq.offline  # noqa: F401  (registers deployment.engine 'compiled')
    from vsis_hil.bench.run import offline_engine, run_bench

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
    if args.engine:
        extra.setdefault("deployment", {})["engine"] = args.engine
        if args.engine == "compiled":
            # what the compiled loop flies: offline, values unquantised, no frames, unless --mode or
            # --set says otherwise (then the run is refused naming the key)
            sets = parse_sets(args.set or [])
            for section, key, value in (("deployment", "mode", "offline"), ("deployment", "quantise_offline", False),
                                        ("logging", "raw_frames", False)):
                if key not in sets.get(section, {}):
                    extra.setdefault(section, {}).setdefault(key, value)
    cfg = load_with_overrides(args, extra)
    if cfg.deployment.pace > 0 and cfg.deployment.mode != "lockstep":
        from vsis_hil.errors import ConfigError
        raise ConfigError("--pace" if args.pace is not None else "deployment.pace",
                          f"expected lock-step mode for a paced run (real time is paced by itself; offline "
                          f"has no clock), got mode {cfg.deployment.mode!r}")
    offline_engine(cfg)  # an engine's refusal before the live view is announced
    console = world = None
    if live_url is not None:
        print(f"live view: {live_url} (Foxglove WebSocket; Foxglove or Lichtblick: open connection)",
              file=sys.stderr, flush=True)
    if args.console:
        from vsis_hil.bench.world import build_world
        from vsis_hil.console.launch import start_console, with_console

        world = build_world(with_console(cfg))
        Path(args.out).mkdir(parents=True, exist_ok=True)
        console = start_console(world.cfg, Path(args.out), port=args.console_port, trim_info=world.trim_info,
                                open_browser=not (args.quiet or args.json))
    try:
        res = run_bench(world.cfg if world is not None else cfg, args.out, progress=not (args.quiet or args.json),
                        figures=not args.no_figures, world=world, writer=writer)
    finally:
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
    where = "compiled engine" if sc.get("engine") == "compiled" else sc["placement"]
    head = (f"{sc['model']} {sc['mode']} ({where}): {sc['duration_s']:g} s at {sc['alt_m']:.0f} m, "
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
