"""``vsis-hil reproduce``: the paper's experiment matrix against the paper's numbers
(:mod:`vsis_hil.reproduce`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from vsis_hil.cli.common import CommandResult, add_json_flag, parse_sets, table
from vsis_hil.config import load_config
from vsis_hil.errors import ConfigError

EPILOG = """examples:
  vsis-hil reproduce                                  the matrix, three pilot seeds, report in ./vsis-reproduce
  vsis-hil reproduce --seeds 1 --duration 35 --no-limits   a quick look (one seed, shorter runs)
  vsis-hil reproduce --config two_axis --json         without the rudder servo; one JSON document
"""


def register_cli(sub) -> None:
    p = sub.add_parser("reproduce", help="the paper's experiment matrix against the paper's numbers",
                       description="Fly the paper's matrix (CAP 0.9/0.45/0.25 x zeta 0.5 x FULL/CAPR x pilot seeds, "
                                   "trimmed and mistrimmed by 5 and 10 m/s, the roll task) on the batch path, print "
                                   "the paper's number beside ours per row, write reproduce.md with figures; exit "
                                   "status 1 when a row leaves its band.",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", help="bench configuration YAML or preset (default: the shipped default scenario)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one configuration value, e.g. servo.elevator.i_max_a=1.5")
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3], metavar="SEED",
                   help="pilot seeds (the remnant's), one run per seed and condition (default 1 2 3)")
    p.add_argument("--duration", type=float, metavar="S", help="run duration, s (default the scenario's, 60)")
    p.add_argument("--out", default="vsis-reproduce", metavar="DIR", help="output folder (default ./vsis-reproduce)")
    p.add_argument("--no-limits", action="store_true", help="skip the CAP x zeta system-limit map and its figure")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_json_flag(p)
    p.set_defaults(func=cmd_reproduce)


def cmd_reproduce(args) -> CommandResult:
    from vsis_hil.reproduce import reproduce, write_report

    base = load_config(args.config, parse_sets(args.set))
    if args.duration is not None and not 10.0 <= args.duration <= 600.0:
        raise ConfigError("--duration", f"expected 10..600 s (the task starts at 5 s), got {args.duration}")
    res = reproduce(base, args.seeds, duration_s=args.duration, progress=not (args.quiet or args.json))
    limit_map = None
    if not args.no_limits:
        from vsis_hil.hq.limits import settings_map

        limit_map = settings_map(base, [0.2, 0.35, 0.6, 1.0], [0.15, 0.3, 0.5, 0.8], crossovers=(2.0,),
                                 duration_s=35.0, progress=not (args.quiet or args.json))
    report = write_report(res, Path(args.out), base=base, seeds=args.seeds, limit_map=limit_map)
    text = table(["row", "ours", "paper", "band", ""], [[r.name, r.ours, r.paper, r.band, "ok" if r.ok else "OUT"]
                                                         for r in res.rows], floatfmt=".3g")
    n_out = sum(not r.ok for r in res.rows)
    text += (f"\n{'passed' if res.passed else f'{n_out} of {len(res.rows)} rows out of their band'}; "
             f"{len(res.runs)} runs in {res.wall_s:.0f} s; report: {report}")
    return CommandResult(data=res.as_dict(), text=text, exit_code=0 if res.passed else 1)
