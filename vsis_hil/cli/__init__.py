"""The ``vsis-hil`` command line: one console script, a module of this package per command.

Each module listed in :data:`SUBCOMMAND_MODULES` registers its command through a
``register_cli(subparsers)`` function; the conventions they share (results, tables, ``--json``,
``--set`` overrides) are in :mod:`vsis_hil.cli.common`. ``main`` imports only the module of the
command it runs (:data:`COMMAND_MODULES`), every module for ``--help``; a module that does not
import is an error, never a command left out.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import traceback
from typing import Sequence

from vsis_hil.cli.common import CommandResult
from vsis_hil.errors import VsisError

#: modules providing ``register_cli(subparsers)``, in the order of ``vsis-hil --help``
SUBCOMMAND_MODULES: tuple[str, ...] = (
    "vsis_hil.cli.busload",
    "vsis_hil.cli.dbc",
    "vsis_hil.cli.keygen",
    "vsis_hil.cli.plant",
    "vsis_hil.cli.servo",
    "vsis_hil.cli.log",
    "vsis_hil.cli.replay",
    "vsis_hil.cli.control",
    "vsis_hil.cli.vcan",
    "vsis_hil.cli.verify_interlocks",
    "vsis_hil.cli.hq",
    "vsis_hil.cli.bench",
    "vsis_hil.cli.node",
    "vsis_hil.cli.config",
    "vsis_hil.cli.console",
    "vsis_hil.cli.reproduce",
)

#: the top-level command each module of :data:`SUBCOMMAND_MODULES` registers, so that ``main``
#: imports only the module of the command it runs (the whole tree imports the control law, numba
#: and scipy: most of a second before ``vsis-hil log info`` could start);
#: ``tests/test_cli_contract.py`` checks it against what the modules register
COMMAND_MODULES: dict[str, str] = {
    "busload": "vsis_hil.cli.busload", "dbc": "vsis_hil.cli.dbc", "keygen": "vsis_hil.cli.keygen",
    "plant": "vsis_hil.cli.plant", "servo": "vsis_hil.cli.servo", "log": "vsis_hil.cli.log",
    "replay": "vsis_hil.cli.replay", "control": "vsis_hil.cli.control", "vcan": "vsis_hil.cli.vcan",
    "verify-interlocks": "vsis_hil.cli.verify_interlocks", "hq": "vsis_hil.cli.hq",
    "bench": "vsis_hil.cli.bench", "node": "vsis_hil.cli.node", "config": "vsis_hil.cli.config",
    "console": "vsis_hil.cli.console", "reproduce": "vsis_hil.cli.reproduce",
}

EPILOG = """examples:
  vsis-hil bench                          run the default scenario, outputs in ./vsis-run
  vsis-hil busload                        bus-load table of the default deployment
  vsis-hil dbc check                      validate the DBC contract
  vsis-hil plant trim --alt-m 4000 --tas 110
  vsis-hil servo authority --alt-m 4000 --tas 110
  vsis-hil log info run.mcap
  vsis-hil verify-interlocks --report interlocks.md
  vsis-hil hq verify
  sudo vsis-hil vcan up                  create vcan0/vcan1 for a bench on SocketCAN

--debug and --json may be given before or after the command: vsis-hil bench --debug
"""

#: examples of the command groups whose modules do not write their own epilog
#: (every top-level command's help shows examples; tests/test_cli_contract.py checks it)
GROUP_EXAMPLES: dict[str, str] = {
    "plant": """examples:
  vsis-hil plant trim --alt-m 4000 --tas 110                trim of the default bench condition
  vsis-hil plant trim --alt-m 4000 --tas 110 --json
  vsis-hil plant modes --alt-m 2000 --tas 90 --mass-kg 6000 short period, phugoid, Dutch roll, ...
""",
    "servo": """examples:
  vsis-hil servo authority --alt-m 4000 --tas 110           hold current and reachable deflection
  vsis-hil servo authority --alt-m 4000 --tas 110 --mistrim-ias 10
  vsis-hil servo calibrate                                  band edges calibrated to the flight test
""",
    "control": """examples:
  vsis-hil control design                                   design at the default bench condition
  vsis-hil control design --json
""",
}


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Descriptions and epilogs as written; every option with a meaningful default shows it.

    Unlike ``argparse.ArgumentDefaultsHelpFormatter`` it leaves out the defaults that say nothing
    (``None``, ``False`` of a flag, an empty list of a repeatable option) and help texts that
    already name their default.
    """

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if ("default" in text or default in (None, False, [], argparse.SUPPRESS)
                or not action.option_strings or isinstance(action, argparse._VersionAction)):
            return text
        return f"{text} (default: %(default)s)" if text else "default: %(default)s"


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("vsis-hil")
    except PackageNotFoundError:
        return "unknown (not installed)"


def _subcommand_parsers(parser: argparse.ArgumentParser):
    """(path, parser) of every subcommand below ``parser``, depth first, each parser once."""
    seen: set[int] = set()

    def walk(p, path):
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, child in action.choices.items():
                    if id(child) in seen:
                        continue  # an alias of a parser already visited
                    seen.add(id(child))
                    yield path + (name,), child
                    yield from walk(child, path + (name,))

    yield from walk(parser, ())


def _finish_subcommands(parser: argparse.ArgumentParser) -> None:
    """The conventions every subcommand shares, applied once over the whole tree.

    ``--debug`` and ``--json`` are accepted after the subcommand as well as before it: each
    subcommand gets a ``--debug`` whose default is SUPPRESS (argparse copies a subparser's
    defaults over the values parsed before the subcommand, so a default of False would undo
    ``vsis-hil --debug bench``), and the subcommands' own ``--json`` gets the same default.
    """
    for path, p in _subcommand_parsers(parser):
        p.formatter_class = HelpFormatter
        if len(path) == 1 and path[0] in GROUP_EXAMPLES and not p.epilog:
            p.epilog = GROUP_EXAMPLES[path[0]]
        options = {o for a in p._actions for o in a.option_strings}
        if "--debug" not in options:
            p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                           help="show the traceback of an error")
        for action in p._actions:
            if "--json" in action.option_strings:
                action.default = argparse.SUPPRESS


def build_parser(modules: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The command line; ``modules``: only these of :data:`SUBCOMMAND_MODULES` (default all)."""
    parser = argparse.ArgumentParser(
        prog="vsis-hil",
        description="Hardware-in-the-loop bench for an INDI variable-stability in-flight simulator.",
        epilog=EPILOG,
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    parser.add_argument("--json", action="store_true",
                        help="print the result as one JSON document (commands that have a result)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMAND_MODULES if modules is None else modules:
        importlib.import_module(name).register_cli(sub)
    _finish_subcommands(parser)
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


def _command_module(argv: Sequence[str]) -> str | None:
    """The module registering the command ``argv`` names (its first word after the global flags),
    or None: then every module is loaded (``--help``, no command, an unknown one)."""
    for tok in argv:
        if tok in ("--debug", "--json"):
            continue
        module = COMMAND_MODULES.get(tok)
        return module if module in SUBCOMMAND_MODULES else None
    return None


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    module = _command_module(argv)
    parser = build_parser(None if module is None else (module,))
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
    except BrokenPipeError:
        return _closed_pipe()
    except OSError as err:  # a file the command was told to write or read: named, no traceback
        if args.debug:
            traceback.print_exc()
        where = f"{err.filename}: " if err.filename else ""
        print(f"error: {where}{err.strerror or err}", file=sys.stderr)
        return 1
    if result is None:
        return 0
    try:
        _emit(result, bool(getattr(args, "json", False)))
    except BrokenPipeError:
        return _closed_pipe()
    return result.exit_code


def _closed_pipe() -> int:
    """The reader of our output went away (``| head``): stop quietly, as command-line tools do,
    with the shell's status for SIGPIPE."""
    import os

    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except OSError:
        pass
    return 141


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
