"""``vsis-hil replay frames|sensors|commands|synth``: recorded flight data through the bus protocol."""

from __future__ import annotations

import argparse
import sys
from typing import Any, Mapping

from vsis_hil.cli.common import CommandResult, add_json_flag, table
from vsis_hil.errors import ConfigError

EXAMPLES = """examples:
  vsis-hil replay frames flight.log                      candump log onto the configured buses, real time
  vsis-hil replay frames run.mcap --speed 4 --start 10 --end 40
  vsis-hil replay frames run.mcap --afap -i socketcan -c vcan0,vcan1
  vsis-hil replay frames trace.asc --map 0=fbw --map 1=sim --loop 3
  vsis-hil replay frames flight.csv --mapping flight.yaml
  vsis-hil replay sensors flight.csv --mapping flight.yaml --plot run.png
                                                         a bench run with the plant replaced by the recording
  vsis-hil replay sensors run.mcap --mode realtime       the same on the 1 kHz wall-clock loop
  vsis-hil replay sensors run.mcap --open-loop           the live controller alone, open loop
  vsis-hil replay commands run.mcap --plot cmp.png       recorded surface commands into the live servos + plant
  vsis-hil replay synth --out data/                      synthetic recording in every input format
  vsis-hil replay synth --from run.mcap --noise 2 --out data/
"""

def register_cli(subparsers) -> None:
    rp = subparsers.add_parser("replay", help="replay recorded flight data through the bus protocol",
                               description="Replay recordings (CAN logs, MCAP, CSV + mapping, .mat) "
                                           "as bus frames, or open loop into the live node logics.",
                               epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = rp.add_subparsers(dest="replay_command", metavar="MODE")

    fr = sub.add_parser("frames", help="the recording's frames onto the buses with their timing",
                        epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    _input_arguments(fr)
    _timing_arguments(fr)
    fr.add_argument("--skip", action="append", default=[], metavar="MESSAGE",
                    help="leave out this DBC message (repeatable), e.g. --skip Clock --skip ClockAck "
                         "so a lock-step log does not step lock-step nodes on the bus")
    fr.add_argument("--config", help="bench configuration YAML whose buses to use (default: shipped)")
    from vsis_hil.protocol.buses import add_bus_arguments

    add_bus_arguments(fr)
    add_json_flag(fr)
    fr.set_defaults(func=cmd_frames)

    for mode, text in (("sensors", "a bench run with the plant replaced by the recording: the live "
                                   "controller, servos and crew stations; engage, fail-silent ticks, "
                                   "sensor age, commands against the recorded ones"),
                       ("commands", "recorded surface commands into the live servo emulator and "
                                    "plant, compare deflections and currents")):
        p = sub.add_parser(mode, help=text, epilog=EXAMPLES,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        _input_arguments(p)
        p.add_argument("--start", type=float, help="window start, s of log time after the first frame")
        p.add_argument("--end", type=float, help="window end, s of log time after the first frame")
        p.add_argument("--config", help="bench configuration YAML of the recorded run (default: the "
                                        "configuration stored in the MCAP log, else the shipped one)")
        p.add_argument("--plot", metavar="PNG", help="write a comparison plot")
        p.add_argument("--no-plausibility", action="store_true",
                       help="replay a recording whose air data fails the plausibility check (units)")
        if mode == "sensors":
            p.add_argument("--open-loop", action="store_true",
                           help="the live controller alone in the offline router, every other recorded "
                                "message delivered as recorded (default: a bench run with the plant "
                                "replaced by the recording)")
            p.add_argument("--out", metavar="PATH",
                           help="bench run: its output folder (default ./vsis-replay: run.mcap, "
                                "summary.json, run.png, replay.json); --open-loop: an MCAP file for the "
                                "live node's frames")
            p.add_argument("--mode", choices=("offline", "lockstep", "realtime"),
                           help="bench run: time mode (default: the configuration's, lockstep)")
            p.add_argument("--placement", choices=("threads", "executive"),
                           help="bench run: node placement (default: the configuration's, executive)")
            p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                           help="bench run: override one configuration value (repeatable), e.g. "
                                "scenario.engage.sp_triggers_s=3")
            p.add_argument("--quiet", action="store_true", help="bench run: no progress display")
            from vsis_hil.protocol.buses import add_bus_arguments

            add_bus_arguments(p)
        else:
            p.add_argument("--out", metavar="MCAP", help="log the live node's frames to this MCAP file")
        add_json_flag(p)
        p.set_defaults(func=cmd_sensors if mode == "sensors" else cmd_commands)

    sy = sub.add_parser("synth", help="write a synthetic flight recording in every input format",
                        epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    sy.add_argument("--out", required=True, metavar="DIR", help="output directory")
    sy.add_argument("--from", dest="source", metavar="FILE",
                    help="a recording (e.g. a bench run's MCAP) to add noise to, instead of the "
                         "scripted climb/descent task")
    sy.add_argument("--duration", type=float, default=20.0, help="scripted task length, s (default 20)")
    sy.add_argument("--noise", type=float, default=1.0, help="factor on the sensor noise (0: none)")
    sy.add_argument("--seed", type=int, default=0, help="noise seed")
    sy.add_argument("--stem", default="flight", help="file name stem (default flight)")
    sy.add_argument("--formats", help="comma separated subset of candump,asc,blf,trc,mcap,mat,csv,flight_csv")
    add_json_flag(sy)
    sy.set_defaults(func=cmd_synth)


def _input_arguments(p) -> None:
    p.add_argument("file", metavar="FILE", help="recording: .log .asc .blf .trc .mcap .csv .mat .yaml")
    p.add_argument("--mapping", metavar="YAML", help="column mapping of a CSV or .mat file")
    p.add_argument("--clip", action="store_true",
                   help="CSV/.mat: clamp values outside a signal's DBC range to it (counted) instead of refusing")
    p.add_argument("--no-resample", action="store_true",
                   help="CSV/.mat: one frame per recorded row, even for a message recorded less often than "
                        "its DBC cycle (default: resampled to the cycle by linear interpolation)")
    p.add_argument("--map", action="append", default=[], metavar="CHANNEL=BUS",
                   help="put the log's channel CHANNEL on bus BUS (repeatable)")
    p.add_argument("--mcap-source", choices=("auto", "raw", "decoded"), default="auto",
                   help="MCAP: replay raw frames or re-encode decoded topics (default: raw if any)")
    p.add_argument("--salvage", action="store_true",
                   help="MCAP damaged in the middle (it has its footer but a record is corrupt): replay "
                        "what comes before the damage instead of refusing the file")


def _timing_arguments(p) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--speed", type=float, default=1.0, help="speed factor (default 1: real time)")
    g.add_argument("--afap", action="store_true", help="as fast as possible")
    p.add_argument("--start", type=float, help="window start, s of log time after the first frame")
    p.add_argument("--end", type=float, help="window end, s of log time after the first frame")
    p.add_argument("--loop", type=int, default=1, help="play the window N times (default 1)")
    p.add_argument("--rt-priority", type=int, metavar="N",
                   help="send from a SCHED_FIFO thread of priority N (Linux, root or CAP_SYS_NICE): "
                        "sub-millisecond timing on a loaded host")


def _channel_map(items) -> dict[str, str]:
    out = {}
    for item in items:
        if "=" not in item:
            raise ConfigError("--map", f"expected CHANNEL=BUS, got {item!r}")
        src, bus = item.split("=", 1)
        out[src] = bus
    return out


def _load(args):
    from vsis_hil.replay.inputs import load_recording

    rec = load_recording(args.file, mapping=args.mapping, channel_map=_channel_map(args.map),
                         mcap_source=args.mcap_source, salvage=getattr(args, "salvage", False),
                         clip=getattr(args, "clip", False), resample=not getattr(args, "no_resample", False))
    warn_recording(rec.path, rec.resampled, rec.clipped)
    return rec


def warn_recording(path, resampled, clipped) -> None:
    for name, r in resampled.items():
        print(f"warning: {path}: {name} recorded every {r['recorded_ms']:g} ms, its DBC cycle is "
              f"{r['cycle_ms']:g} ms: resampled by linear interpolation ({r['rows']} rows -> {r['frames']} "
              f"frames; --no-resample sends one frame per row)", file=sys.stderr)
    if clipped:
        print(f"warning: {path}: clamped to the DBC range (--clip): "
              + ", ".join(f"{k} {n} rows" for k, n in clipped.items()), file=sys.stderr)


def cmd_frames(args) -> CommandResult:
    from vsis_hil.config import load_config
    from vsis_hil.protocol.buses import apply_bus_arguments
    from vsis_hil.replay.player import open_buses, replay_frames
    from vsis_hil.replay.timing import TimingOptions

    options = TimingOptions(speed=args.speed, afap=args.afap, start_s=args.start, end_s=args.end,
                            loop=args.loop, rt_priority=args.rt_priority)
    rec = _load(args)
    if args.skip:
        from vsis_hil.replay.frames import without_messages
        from vsis_hil.protocol import load_protocol

        rec.frames = without_messages(rec.frames, load_protocol(), args.skip)
    if not rec.frames:  # as the other modes: an empty recording is an error, not a replay of nothing
        from vsis_hil.errors import InputFileError

        raise InputFileError(f"{rec.path}: no frames to replay"
                             + (" (after --skip)" if args.skip else ""))
    configs = apply_bus_arguments(load_config(args.config).buses, args)
    needed = sorted(rec.counts())
    from vsis_hil.protocol import load_protocol
    from vsis_hil.replay.frames import unknown_ids, unknown_ids_warning

    unknown = unknown_ids(rec.frames, load_protocol())
    if unknown:
        print(unknown_ids_warning(rec.path, unknown, "sent as recorded"), file=sys.stderr)
    with open_buses(configs, needed) as buses:
        report = replay_frames(rec.frames, buses, options)
    data = {"recording": rec.summary(), "timing": report.summary(),
            "buses": {n: configs[n].bus_kwargs() for n in needed}, "unknown_ids": unknown}
    s = data["timing"]
    rows = [("recording", f"{rec.path} ({rec.format}{', encoded from signals' if rec.encoded else ''})"),
            ("frames sent", s["frames"]),
            ("per bus", ", ".join(f"{b}: {n}" for b, n in s["frames_per_bus"].items())),
            ("log time", f"{s['log_duration_s']:.3f} s"),
            ("wall time", f"{s['wall_duration_s']:.3f} s"),
            ("speed", "as fast as possible" if s["afap"] else f"{s['speed']:g}x"),
            ("achieved", f"{s['achieved_speed']:.3g}x" if s["achieved_speed"] else "-")]
    if unknown:
        rows.append(("unknown ids (sent)", ", ".join(f"{k} ({n})" for k, n in sorted(unknown.items()))))
    if "timing_error_p99_us" in s:
        rows.append(("timing error", f"p50 {s['timing_error_p50_us']:.0f} us, p99 "
                                     f"{s['timing_error_p99_us']:.0f} us, max {s['timing_error_max_us']:.0f} us"))
    return CommandResult(data=data, text=table(("replay frames", ""), rows))


def cmd_synth(args) -> CommandResult:
    from vsis_hil.replay.synth import noisy_copy, scripted_frames, write_formats

    if args.source:
        rec = _load_plain(args.source)
        frames = noisy_copy(rec.frames, noise=args.noise, seed=args.seed)
        origin = rec.path
    else:
        frames = scripted_frames(args.duration, noise=args.noise, seed=args.seed)
        origin = f"scripted climb/descent task, {args.duration:g} s"
    formats = [f.strip() for f in args.formats.split(",")] if args.formats else None
    written = write_formats(frames, args.out, args.stem, formats)
    data = {"source": origin, "frames": len(frames), "noise": args.noise, "seed": args.seed,
            "files": written}
    rows = [(fmt, path) for fmt, path in written.items()]
    return CommandResult(data=data, text=f"{len(frames)} frames from {origin}\n" + table(("format", "file"), rows))


def _load_plain(path):
    from vsis_hil.replay.inputs import load_recording

    return load_recording(path)


def _plausible(rec, args) -> dict:
    """The recording's air data checked against the standard atmosphere and itself; a failure is
    an error naming the likely unit mistake unless ``--no-plausibility`` (then a warning)."""
    from vsis_hil.errors import InputFileError
    from vsis_hil.protocol import load_protocol
    from vsis_hil.replay.plausibility import check_air_data

    res = check_air_data(rec.frames, load_protocol())
    if res.problems:
        text = f"{rec.path}: the air data is not plausible: " + "; ".join(res.problems)
        if not args.no_plausibility:
            raise InputFileError(text + " (--no-plausibility replays it anyway)")
        print(f"warning: {text}", file=sys.stderr)
    return {"checks": res.checks, "problems": res.problems}


def cmd_sensors(args) -> CommandResult:
    from vsis_hil.replay.openloop import replay_sensors

    rec = _load(args)
    plausibility = _plausible(rec, args)
    if args.open_loop:
        bench_only = [f for f, v in (("--mode", args.mode), ("--placement", args.placement),
                                      ("--set", args.set)) if v]
        if bench_only:
            raise ConfigError(bench_only[0], "expected no bench-run option with --open-loop (the open loop "
                                             "runs the controller alone in the offline router)")
        result = replay_sensors(rec, config=args.config, start_s=args.start, end_s=args.end,
                                plot=args.plot, out=args.out)
        result["plausibility"] = plausibility
        return CommandResult(data=result, text=format_comparison(result))
    from vsis_hil.replay.benchrun import replay_sensors_run

    cfg, t0_s, source = _bench_config(rec, args)
    keys = [s.split("=", 1)[0].strip() for s in args.set]
    stick_given = any(k.startswith("scenario.stick") for k in keys)
    # the trim condition from the recording, unless a configuration or --set names one
    from_recording = source == "shipped default" and not any(k.startswith("condition") for k in keys)
    result = replay_sensors_run(rec, cfg, config_source=source, out_dir=args.out or "vsis-replay", t0_s=t0_s,
                                start_s=args.start, end_s=args.end, plot=args.plot,
                                progress=not (args.quiet or args.json), stick_given=stick_given,
                                condition_from_recording=from_recording)
    result["plausibility"] = plausibility
    return CommandResult(data=result, text=format_run_report(result))


def _bench_config(rec, args):
    """The replay run's configuration: ``--config``, else the one a bench MCAP log stored (its
    deployment and buses replaced by the shipped default's), else the shipped default; then
    ``--mode``, ``--placement``, ``--set`` and the bus flags."""
    from dataclasses import replace

    from vsis_hil.cli.common import parse_sets
    from vsis_hil.config import BenchConfig, load_config
    from vsis_hil.protocol.buses import apply_bus_arguments
    from vsis_hil.replay.openloop import _run_config
    from vsis_hil.schema import from_dict, merge, to_dict

    over = parse_sets(args.set)
    if args.mode:
        over = merge(over, {"deployment": {"mode": args.mode}})
    if args.placement:
        over = merge(over, {"deployment": {"placement": args.placement}})
    base, t0_s, source = _run_config(rec, args.config)
    if args.config is not None or source == "shipped default":
        cfg = load_config(args.config, overrides=over)
    else:
        # the recorded run's law, servos and scenario; where this replay runs (time mode,
        # placement, buses) is today's choice: the shipped default's and the command line's
        data = to_dict(base)
        shipped = to_dict(load_config(None))
        data["deployment"], data["buses"] = shipped["deployment"], shipped["buses"]
        cfg = from_dict(BenchConfig, merge(data, over), "config")
    buses = apply_bus_arguments(cfg.buses, args)
    if buses != cfg.buses:
        cfg = replace(cfg, buses=buses)
    return cfg, t0_s, source


def cmd_commands(args) -> CommandResult:
    from vsis_hil.replay.openloop import replay_commands

    rec = _load(args)
    plausibility = _plausible(rec, args)
    result = replay_commands(rec, config=args.config, start_s=args.start, end_s=args.end,
                             plot=args.plot, out=args.out)
    result["plausibility"] = plausibility
    return CommandResult(data=result, text=format_comparison(result))


def _num(v, fmt=".3g") -> str:
    return "-" if v is None else format(v, fmt)


def format_run_report(r: Mapping[str, Any]) -> str:
    eng = r["engage"]
    rows = [("run", f"{r['run_mode']} ({r['placement']}), buses "
                    + ", ".join(f"{b}: {i}" for b, i in r["buses"].items())
                    + f"; {r['ticks']} ticks of {r['dt_s'] * 1e3:g} ms (recording's ticks from {r['tick_source']})"),
            ("configuration", r["config"])]
    cond = r["taken"].get("condition")
    if cond:
        rows.append(("trim condition", f"{cond['alt_m']:g} m, {cond['tas_m_s']:g} m/s TAS ({cond['from']})"))
    rows.append(("engage sequence", r["taken"]["engage"]))
    if "stick" in r["taken"]:
        rows.append(("stick", r["taken"]["stick"]))
    if eng["engaged"]:
        segs = ", ".join(f"{a:.3f}-{b:.3f} s" for a, b in eng["segments_s"][:4])
        more = f" (+{len(eng['segments_s']) - 4} more)" if len(eng["segments_s"]) > 4 else ""
        rows.append(("engaged", f"at {eng['first_s']:.3f} s, {eng['engaged_s']:.3f} s in all ({segs}{more})"))
    else:
        rows.append(("engaged", "never: the servos never became active (see the interlock events; the "
                                "engage sequence needs both crews' triggers and the pilot's hands-off)"))
    for ev in eng["interlock_events"][:6]:
        rows.append(("interlock", f"{ev['t_s']:.3f} s {ev.get('from')} -> {ev.get('to')} ({ev.get('reason')})"))
    fs = r["fail_silent"]
    rows.append(("fail-silent ticks", f"{fs['ticks']} of {r['ticks']} ({fs['fraction']:.2%})"))
    sa = r["sensor_age"]
    for m, s in sa["messages"].items():
        rows.append((f"sensor age {m}", "never sent" if s is None else
                     f"p50 {_num(s['p50_ms'])} / p99 {_num(s['p99_ms'])} / max {_num(s['max_ms'])} ms "
                     f"({sa['window']})"))
    rows.append(("E2E errors", f"{r['e2e_errors']['total']} (all nodes)"))
    c = r["comparison"]
    if c["samples"]:
        for sig, v in c["signals"].items():
            rows.append((f"{sig} live - recorded", f"rms {v['rms_error']:.3g}, max {v['max_error']:.3g} rad "
                                                   f"({v['max_error_counts']:.3g} counts)"))
        verdict = (f"over the engaged window ({c['samples']} ticks): "
                   + ("the commands reproduce the recording within the DBC quantisation"
                      if c["within_quantisation"] else "the commands differ from the recording by more than "
                                                       "the DBC quantisation"))
    else:
        verdict = f"no comparison: {c['why_none']}"
    for axis, v in r["response"].items():
        rows.append((f"{axis} command", f"largest increment {v['max_increment_deg']:.3g} deg; correlation with the "
                                        f"recorded rate {_num(v['correlation_with_rate'], '.2f')}, attitude "
                                        f"{_num(v['correlation_with_attitude'], '.2f')}"))
    if r["unknown_ids"]:
        rows.append(("unknown ids (not sent)", ", ".join(f"{k} ({n})" for k, n in sorted(r["unknown_ids"].items()))))
    if r["moved_frames"]:
        rows.append(("frames moved a tick later", str(r["moved_frames"])))
    rows.append(("outputs", r["out_dir"]))
    if r.get("plot"):
        rows.append(("plot", r["plot"]))
    head = f"replay sensors (bench run, the plant replaced by the recording): {r['recording']['path']}"
    return head + "\n" + table(("", ""), rows) + "\n" + verdict


def format_comparison(result: Mapping[str, Any]) -> str:
    rows = []
    for key, v in result["signals"].items():
        rows.append((key, v["samples"], v["rms_error"], v["max_error"], v["quantum"],
                     v["max_error_counts"], v["unit"]))
    head = (f"replay {result['mode']}: {result['recording']['path']} "
            f"(live: {', '.join(result['live_nodes'])}; ticks {result['ticks'][0]}..{result['ticks'][1]} "
            f"from {result['tick_source']}; configuration: {result['config']})")
    if not result.get("compared_samples", 1):
        from vsis_hil.replay.openloop import nothing_compared

        verdict = nothing_compared(result)
    elif result["within_quantisation"]:
        verdict = "reproduces the recording within the DBC quantisation"
    else:
        verdict = "differs from the recording by more than the DBC quantisation"
    text = head + "\n" + table(("signal", "samples", "rms error", "max error", "quantum",
                                "max [counts]", "unit"), rows) + f"\n{verdict}"
    ctrl = result.get("nodes", {}).get("controller")
    if ctrl is not None:
        n = result["ticks"][1] - result["ticks"][0] + 1
        text += (f"\ncontroller: fail-silent (no fresh sensor frames, no command sent) on "
                 f"{ctrl.get('fail_silent_ticks', 0)} of {n} ticks; E2E errors {ctrl.get('rx', {}).get('e2e_errors', 0)}")
    if result.get("plot"):
        text += f"\nplot: {result['plot']}"
    return text
