"""``vsis-hil replay frames|sensors|commands|synth`` and the ``log export`` handler."""

from __future__ import annotations

import argparse
import sys

from vsis_hil.cliutil import CommandResult, add_json_flag, table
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

EXPORT_EXAMPLES = """examples:
  vsis-hil log export run.mcap --to candump             run.log (decodes with cantools decode)
  vsis-hil log export run.mcap --to asc --bus fbw --out fbw.asc
  vsis-hil log export run.mcap --to csv                 run_csv/<bus>.<Message>.csv + index.yaml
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


def register_export(log_sub) -> None:
    """``vsis-hil log export`` (called by :mod:`vsis_hil.mcaplog.cli`)."""
    from vsis_hil.replay.export import EXPORT_FORMATS

    ex = log_sub.add_parser("export", help="write a log's frames as candump, asc, blf, trc, csv, mat",
                            epilog=EXPORT_EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    ex.add_argument("file", metavar="FILE", help="bench MCAP log (or any recording replay reads)")
    ex.add_argument("--to", required=True, choices=list(EXPORT_FORMATS), help="output format")
    ex.add_argument("--out", metavar="FILE", help="output file (csv: directory); default next to FILE")
    ex.add_argument("--bus", metavar="NAME", help="export this bus only")
    ex.add_argument("--mapping", metavar="YAML", help="column mapping of a CSV or .mat FILE (as replay takes it)")
    ex.add_argument("--clip", action="store_true",
                    help="CSV/.mat: clamp values outside a signal's DBC range to it (counted) instead of refusing")
    ex.add_argument("--no-resample", action="store_true",
                    help="CSV/.mat: one frame per recorded row (default: a message recorded less often than its "
                         "DBC cycle is resampled to the cycle)")
    add_json_flag(ex)
    ex.set_defaults(func=cmd_export)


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
    _warn_recording(rec.path, rec.resampled, rec.clipped)
    return rec


def _warn_recording(path, resampled, clipped) -> None:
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


def cmd_export(args) -> CommandResult:
    from vsis_hil.replay.export import export_log

    rep = export_log(args.file, args.to, args.out, args.bus, mapping=args.mapping, clip=args.clip,
                     resample=not args.no_resample)
    _warn_recording(args.file, rep["recording"]["resampled"], rep["recording"]["clipped"])
    if rep["unknown_ids"]:
        from vsis_hil.replay.frames import unknown_ids_warning

        what = ("not in the CSV/.mat tables (they cannot be decoded)" if args.to in ("csv", "mat")
                else "exported as they are")
        print(unknown_ids_warning(args.file, rep["unknown_ids"], what), file=sys.stderr)
    rows = [("source", rep["source"]), ("format", rep["format"]), ("written", rep["path"]),
            ("frames", rep["frames"])]
    if rep["unknown_ids"]:
        rows.append(("unknown ids", ", ".join(f"{k} ({n})" for k, n in sorted(rep["unknown_ids"].items()))))
    if rep["skipped_frames"]:
        rows.append(("skipped (not in the DBC)", rep["skipped_frames"]))
    if rep["files"]:
        rows.append(("files", len(rep["files"])))
    return CommandResult(data=rep, text=table(("log export", ""), rows))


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
    from vsis_hil.replay.openloop import format_comparison, replay_sensors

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
    from vsis_hil.replay.benchrun import format_run_report, replay_sensors_run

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

    from vsis_hil.bench.cli import parse_sets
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
    from vsis_hil.replay.openloop import format_comparison, replay_commands

    rec = _load(args)
    plausibility = _plausible(rec, args)
    result = replay_commands(rec, config=args.config, start_s=args.start, end_s=args.end,
                             plot=args.plot, out=args.out)
    result["plausibility"] = plausibility
    return CommandResult(data=result, text=format_comparison(result))
