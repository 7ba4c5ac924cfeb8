"""``vsis-hil log info|export``: inspect bench MCAP logs, and write their frames in other formats."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from vsis_hil.cli.common import CommandResult, add_json_flag, table

EXAMPLES = """examples:
  vsis-hil log info run.mcap            topics, counts, rates, duration, E2E faults
  vsis-hil log info run.mcap --json     the same as one JSON document
  vsis-hil log info run.mcap --full     read every record (and check every chunk's CRC) instead of
                                        the summary section
  vsis-hil log export run.mcap --to candump   the raw frames as a candump log (asc, blf, trc, csv, mat)
A complete file is answered from its summary section (counts, times, indexes; only the chunks
holding events are opened). A file whose writer was killed is read up to its last complete chunk
and reported TRUNCATED; a
file written to its end but damaged inside is refused as corrupt, naming the byte (--salvage reads
what comes before the damage and reports it CORRUPT).
"""


EXPORT_EXAMPLES = """examples:
  vsis-hil log export run.mcap --to candump             run.log (decodes with cantools decode)
  vsis-hil log export run.mcap --to asc --bus fbw --out fbw.asc
  vsis-hil log export run.mcap --to csv                 run_csv/<bus>.<Message>.csv + index.yaml
"""


def register_cli(subparsers) -> None:
    log = subparsers.add_parser("log", help="inspect MCAP logs", epilog=EXAMPLES,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    log_sub = log.add_subparsers(dest="log_command", metavar="LOG_COMMAND")
    info = log_sub.add_parser("info", help="summarise a log", epilog=EXAMPLES,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    info.add_argument("file", metavar="FILE", help="MCAP file (complete or truncated)")
    info.add_argument("--salvage", action="store_true",
                      help="a file damaged inside: summarise what comes before the damage")
    info.add_argument("--full", action="store_true",
                      help="read every record and check every chunk's CRC (the same summary, slower)")
    add_json_flag(info)
    info.set_defaults(func=_info)
    _register_export(log_sub)


def _info(args) -> CommandResult:
    from vsis_hil.mcaplog.info import summarize

    data = summarize(args.file, salvage=args.salvage, full=args.full)
    return CommandResult(data=data, text=format_summary(data))


def _register_export(log_sub) -> None:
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


def cmd_export(args) -> CommandResult:
    from vsis_hil.cli.replay import warn_recording
    from vsis_hil.replay.export import export_log

    rep = export_log(args.file, args.to, args.out, args.bus, mapping=args.mapping, clip=args.clip,
                     resample=not args.no_resample)
    warn_recording(args.file, rep["recording"]["resampled"], rep["recording"]["clipped"])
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


def format_summary(info: dict[str, Any]) -> str:
    """The readable form of :func:`summarize`'s result."""
    if info.get("corrupt_at") is not None:
        state = (f"CORRUPT at byte {info['corrupt_at']} (the file has its footer: damaged, not cut); "
                 f"shown: the {info['recovered_bytes']} of {info['file_bytes']} bytes before the damage")
    elif info["truncated"]:
        state = (f"TRUNCATED (no footer: writer killed or still writing); recovered "
                 f"{info['recovered_bytes']} of {info['file_bytes']} bytes")
    else:
        state = "complete"
    lines = [
        f"file:      {info['file']}",
        f"status:    {state}",
        f"start:     {info['start_time'] or '-'}",
        f"end:       {info['end_time'] or '-'}",
        f"duration:  {info['duration_s']:.3f} s",
        f"messages:  {info['messages']}",
    ]
    stats = info.get("logger_stats")
    if stats:
        undecodable = stats.get("undecodable_frames") or {}
        if isinstance(undecodable, dict):
            lines.append(f"undecodable frames: {sum(undecodable.values())}"
                         + (f" ({', '.join(f'{k}: {v}' for k, v in undecodable.items())})"
                            if undecodable else ""))
        dropped = stats.get("dropped_frames")
        if isinstance(dropped, dict):
            lines.append(f"dropped frames: {sum(dropped.values())}"
                         + (f" ({', '.join(f'{k}: {v}' for k, v in dropped.items())})" if dropped else ""))
        lines.append(f"logger status: {stats.get('status', '-')}")
    lines.append("")
    def fixed(v, digits):  # one format per column: rates to 0.01 Hz, times to the millisecond
        return "-" if v is None else f"{v:.{digits}f}"

    lines.append(table(["topic", "schema", "count", "rate_hz", "first_s", "last_s"],
                       [[t["topic"], t["schema"], t["count"], fixed(t["rate_hz"], 2), fixed(t["first_s"], 3),
                         fixed(t["last_s"], 3)] for t in info["topics"]]))
    lines.append("")
    faults = info["e2e_faults"]
    if faults["total"] == 0:
        lines.append("E2E faults: none")
    else:
        lines.append(f"E2E faults: {faults['total']}")
        lines.append(table(["topic", "name", "message", "outcome", "count"],
                           [[f["topic"], f["name"], f["message"], f["outcome"], f["count"]]
                            for f in faults["faults"]]))
    return "\n".join(lines)
