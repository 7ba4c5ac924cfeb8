"""The command line is one package: a module per command in ``vsis_hil/cli/``, none elsewhere, and
a command module that does not import is an error, never a command quietly left out."""

from __future__ import annotations

import ast
import importlib
import re
import sys
from pathlib import Path

import pytest

from vsis_hil import cli

ROOT = Path(__file__).resolve().parents[1]

#: modules outside vsis_hil/cli/ that register a command, with the reason (none: every command is there)
OUTSIDE_CLI: dict[str, str] = {}


def _defines_register_cli(path: Path) -> bool:
    tree = ast.parse(path.read_text(), str(path))
    return any(isinstance(n, ast.FunctionDef) and n.name == "register_cli" for n in tree.body)


def test_every_command_module_is_listed_and_every_listed_module_is_a_command_module():
    in_package = {f"vsis_hil.cli.{f.stem}" for f in (ROOT / "vsis_hil" / "cli").glob("*.py")
                  if _defines_register_cli(f)}
    assert in_package | set(OUTSIDE_CLI) == set(cli.SUBCOMMAND_MODULES)
    assert set(cli.COMMAND_MODULES.values()) == set(cli.SUBCOMMAND_MODULES)


def test_lower_packages_keep_no_command_line():
    found = set()
    for pkg in ("vsis_hil", "servo_emulator", "sim_plant"):
        for f in (ROOT / pkg).rglob("*.py"):
            module = ".".join(f.relative_to(ROOT).with_suffix("").parts)
            if not module.startswith("vsis_hil.cli.") and _defines_register_cli(f):
                found.add(module)
    assert found == set(OUTSIDE_CLI)


def test_a_command_module_that_does_not_import_is_an_error(monkeypatch):
    with pytest.raises(ModuleNotFoundError, match="vsis_hil.cli.no_such_command"):
        cli.build_parser(("vsis_hil.cli.busload", "vsis_hil.cli.no_such_command"))
    # as the dispatcher sees it: --help loads every module, and one that is missing stops it
    monkeypatch.setattr(cli, "SUBCOMMAND_MODULES", (*cli.SUBCOMMAND_MODULES, "vsis_hil.cli.no_such_command"))
    with pytest.raises(ModuleNotFoundError, match="no_such_command"):
        cli.main(["--help"])


def test_a_command_module_broken_inside_is_an_error(tmp_path, monkeypatch):
    """A module that exists but fails to import (a dependency of it missing) is not skipped either."""
    (tmp_path / "vsis_broken_command.py").write_text("import vsis_no_such_dependency\n\n"
                                                     "def register_cli(sub):\n    pass\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ModuleNotFoundError, match="vsis_no_such_dependency"):
        cli.build_parser(("vsis_broken_command",))
    sys.modules.pop("vsis_broken_command", None)


def test_the_console_script_is_the_dispatcher():
    text = (ROOT / "pyproject.toml").read_text()
    target = re.search(r'^vsis-hil = "([\w.]+):(\w+)"$', text, re.M)
    assert target is not None
    module, attr = target.groups()
    assert getattr(importlib.import_module(module), attr) is cli.main


def test_main_loads_only_the_module_of_the_command(monkeypatch):
    """``vsis-hil dbc check`` builds a parser from its own module alone."""
    loaded = []
    real = cli.build_parser

    def spy(modules=None):
        loaded.append(modules)
        return real(modules)

    monkeypatch.setattr(cli, "build_parser", spy)
    assert cli.main(["dbc", "check"]) == 0
    assert loaded == [("vsis_hil.cli.dbc",)]


def test_the_live_port_of_the_options_is_the_live_view_s():
    from vsis_hil.cli.common import DEFAULT_LIVE_PORT
    from vsis_hil.mcaplog.live import DEFAULT_PORT

    assert DEFAULT_LIVE_PORT == DEFAULT_PORT
