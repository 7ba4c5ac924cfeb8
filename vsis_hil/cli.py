"""The ``vsis-hil`` command line: one console script, a subcommand module each.

Each part of the bench contributes its subcommands through a ``register_cli(subparsers)`` function
listed in :data:`SUBCOMMAND_MODULES`; modules are imported lazily so ``vsis-hil --help`` stays fast
and an optional part that fails to import names itself instead of breaking every command.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import traceback
from typing import Sequence

from vsis_hil.cliutil import CommandResult
from vsis_hil.errors import VsisError

#: modules providing ``register_cli(subparsers)``
SUBCOMMAND_MODULES: tuple[str, ...] = (
    "vsis_hil.protocol.cli",
    "sim_plant.cli",
    "servo_emulator.cli",
    "vsis_hil.mcaplog.cli",
    "vsis_hil.replay.cli",
    "vsis_hil.control.cli",
    "vsis_hil.vcan_cli",
    "vsis_hil.verify.cli",
    "vsis_hil.hq.cli",
    "vsis_hil.bench.cli",
)

EPILOG = """examples:
  vsis-hil bench                          run the default scenario, outputs in ./vsis-run
  vsis-hil busload                        bus-load table of the default deployment
  vsis-hil dbc check                      validate the DBC contract
  vsis-hil plant trim --alt-m 4000 --tas 110
  vsis-hil servo authority --alt-m 3962 --ias 115
  vsis-hil log info run.mcap
  vsis-hil verify-interlocks --report interlocks.md
  vsis-hil hq verify
  sudo vsis-hil vcan up                  create vcan0/vcan1 for a bench on SocketCAN
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vsis-hil",
        description="Hardware-in-the-loop bench for an INDI variable-stability in-flight simulator.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as err:
            if err.name and name.startswith(err.name):
                continue  # part not installed in this build
            raise
        module.register_cli(sub)
    return parser


def _emit(result: CommandResult, as_json: bool) -> None:
    if as_json:
        json.dump(result.data, sys.stdout, indent=2, default=_json_default)
        sys.stdout.write("\n")
    elif result.text:
        print(result.text)


def _json_default(obj):
    try:
        import numpy as np
        if isinstance(obj, np.generic):
            return obj.item()
        if isinstance(obj, np.ndarray):
            return obj.tolist()
    except ImportError:  # pragma: no cover
        pass
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0 if args.command is None else 2
    try:
        result = args.func(args)
    except VsisError as err:
        if args.debug:
            traceback.print_exc()
        print(f"error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    if result is None:
        return 0
    _emit(result, bool(getattr(args, "json", False)))
    return result.exit_code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
