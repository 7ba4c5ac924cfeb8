"""``vsis-hil log ...``: inspect bench MCAP logs."""

from __future__ import annotations

import argparse

from vsis_hil.cliutil import CommandResult, add_json_flag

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
    from vsis_hil.replay.cli import register_export

    register_export(log_sub)


def _info(args) -> CommandResult:
    from vsis_hil.mcaplog.info import format_summary, summarize

    data = summarize(args.file, salvage=args.salvage, full=args.full)
    return CommandResult(data=data, text=format_summary(data))
