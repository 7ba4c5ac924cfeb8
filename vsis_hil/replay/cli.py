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
  vsis-hil replay sensors run.mcap --plot cmp.png        recorded sensors + stick into the live controller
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

    for mode, text in (("sensors", "recorded sensors and stick into the live controller, compare its "
                                   "commands with the recorded ones"),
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
        p.add_argument("--out", metavar="MCAP", help="log the live node's frames to this MCAP file")
        p.add_argument("--no-plausibility", action="store_true",
                       help="replay a recording whose air data fails the plausibility check (units)")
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
    for name, r in rec.resampled.items():
        print(f"warning: {rec.path}: {name} recorded every {r['recorded_ms']:g} ms, its DBC cycle is "
              f"{r['cycle_ms']:g} ms: resampled by linear interpolation ({r['rows']} rows -> {r['frames']} "
              f"frames; --no-resample sends one frame per row)", file=sys.stderr)
    if rec.clipped:
        print(f"warning: {rec.path}: clamped to the DBC range (--clip): "
              + ", ".join(f"{k} {n} rows" for k, n in rec.clipped.items()), file=sys.stderr)
    return rec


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
    with open_buses(configs, needed) as buses:
        report = replay_frames(rec.frames, buses, options)
    data = {"recording": rec.summary(), "timing": report.summary(),
            "buses": {n: configs[n].bus_kwargs() for n in needed}}
    s = data["timing"]
    rows = [("recording", f"{rec.path} ({rec.format}{', encoded from signals' if rec.encoded else ''})"),
            ("frames sent", s["frames"]),
            ("per bus", ", ".join(f"{b}: {n}" for b, n in s["frames_per_bus"].items())),
            ("log time", f"{s['log_duration_s']:.3f} s"),
            ("wall time", f"{s['wall_duration_s']:.3f} s"),
            ("speed", "as fast as possible" if s["afap"] else f"{s['speed']:g}x"),
            ("achieved", f"{s['achieved_speed']:.3g}x" if s["achieved_speed"] else "-")]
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

    rep = export_log(args.file, args.to, args.out, args.bus)
    rows = [("source", rep["source"]), ("format", rep["format"]), ("written", rep["path"]),
            ("frames", rep["frames"])]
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
    result = replay_sensors(rec, config=args.config, start_s=args.start, end_s=args.end,
                            plot=args.plot, out=args.out)
    result["plausibility"] = plausibility
    return CommandResult(data=result, text=format_comparison(result))


def cmd_commands(args) -> CommandResult:
    from vsis_hil.replay.openloop import format_comparison, replay_commands

    rec = _load(args)
    plausibility = _plausible(rec, args)
    result = replay_commands(rec, config=args.config, start_s=args.start, end_s=args.end,
                             plot=args.plot, out=args.out)
    result["plausibility"] = plausibility
    return CommandResult(data=result, text=format_comparison(result))
