"""``vsis-hil config show``: the effective configuration (defaults, file, overrides)."""

from __future__ import annotations

import argparse

import yaml

from vsis_hil.cli.common import CommandResult, add_json_flag, load_with_overrides


def register_cli(sub) -> None:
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


def cmd_config_show(args) -> CommandResult:
    from vsis_hil.config import effective_config

    cfg = load_with_overrides(args)
    data = effective_config(cfg)
    return CommandResult(data=data, text=yaml.safe_dump(data, sort_keys=False).rstrip())
