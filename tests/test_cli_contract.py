"""The command line's shared contract, and README's command list checked against the parser.

README lists every command (``vsis-hil a|b`` alternatives included); each listed command, option
and choice list must be the parser's, and every subcommand of the parser must be listed, so the
README cannot fall behind the code in either direction.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

from vsis_hil import cli
from vsis_hil.config import load_config

README = Path(__file__).resolve().parents[1] / "README.md"


def _readme_commands() -> list[list[str]]:
    text = README.read_text()
    start = text.index("Commands (`vsis-hil COMMAND --help`")
    block = text[text.index("```sh\n", start) + 6:text.index("```", text.index("```sh\n", start) + 6)]
    commands = []
    for line in block.splitlines():
        # two commands share a line when separated by two or more spaces
        for part in re.split(r"\s{2,}(?=vsis-hil )", line.strip()):
            tokens = part.replace("[", " ").replace("]", " ").split()
            assert tokens[0] == "vsis-hil", part
            commands.append(tokens[1:])
    return commands


def _subparsers(p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in p._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _leaves(tokens: list[str], parser: argparse.ArgumentParser, path=()):
    """(path, parser, rest of the tokens) of each command a README entry names."""
    subs = _subparsers(parser)
    if not subs:
        yield path, parser, tokens
        return
    assert tokens, f"vsis-hil {' '.join(path)} needs a subcommand"
    for name in tokens[0].split("|"):
        assert name in subs, f"README lists 'vsis-hil {' '.join(path + (name,))}', the parser has {sorted(subs)}"
        yield from _leaves(tokens[1:], subs[name], path + (name,))


def _all_leaf_paths(parser, path=()):
    subs = _subparsers(parser)
    if not subs:
        yield path
    for name, child in subs.items():
        yield from _all_leaf_paths(child, path + (name,))


def test_readme_commands_are_the_parsers():
    parser = cli.build_parser()
    listed = set()
    for tokens in _readme_commands():
        for path, leaf, rest in _leaves(tokens, parser):
            listed.add(path)
            options = {o: a for a in leaf._actions for o in a.option_strings}
            positional_choices = [set(a.choices) for a in leaf._actions
                                  if not a.option_strings and a.choices]
            for i, tok in enumerate(rest):
                if tok.startswith("-"):
                    assert tok in options, f"vsis-hil {' '.join(path)} has no option {tok}"
                    value = rest[i + 1] if i + 1 < len(rest) else ""
                    if "|" in value:
                        # a listed choice list is the whole list, in the parser's order
                        assert value.split("|") == list(options[tok].choices), (path, tok)
                elif "|" in tok and not (i > 0 and rest[i - 1].startswith("-")):
                    assert set(tok.split("|")) in positional_choices, (path, tok)
    assert listed == set(_all_leaf_paths(parser)), \
        f"in the parser, not in README: {sorted(set(_all_leaf_paths(parser)) - listed)}"


@pytest.mark.parametrize("name", sorted(_subparsers(cli.build_parser())))
def test_every_command_shows_examples(name):
    assert "examples:" in _subparsers(cli.build_parser())[name].format_help()


def test_every_option_has_help():
    for path, p in cli._subcommand_parsers(cli.build_parser()):
        for action in p._actions:
            if action.option_strings and not isinstance(action, argparse._HelpAction):
                assert action.help, f"vsis-hil {' '.join(path)} {action.option_strings[0]} has no help"


def test_bench_help_shows_the_defaults_of_the_shipped_scenario():
    cfg = load_config()
    text = " ".join(_subparsers(cli.build_parser())["bench"].format_help().split())
    assert f"{cfg.deployment.mode} in the shipped scenario" in text
    assert f"{cfg.deployment.placement} in the shipped scenario" in text
    assert f"{cfg.scenario.duration_s:g} in the shipped scenario" in text
    assert f"{cfg.scenario.model} in the shipped scenario" in text


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert re.fullmatch(r"vsis-hil \S+.*\n", capsys.readouterr().out)


@pytest.mark.parametrize("argv", [
    ["--json", "plant", "trim", "--alt-m", "4000", "--tas", "110"],
    ["plant", "trim", "--alt-m", "4000", "--tas", "110", "--json"],
])
def test_json_before_or_after_the_command(argv, capsys):
    import json

    assert cli.main(argv) == 0
    assert json.loads(capsys.readouterr().out)["alt_m"] == pytest.approx(4000.0)


@pytest.mark.parametrize("argv", [
    ["--debug", "log", "info", "/nonexistent/run.mcap"],
    ["log", "info", "/nonexistent/run.mcap", "--debug"],
])
def test_debug_before_or_after_the_command(argv, capsys):
    assert cli.main(argv) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and err.rstrip().splitlines()[-1].startswith("error: ")


def test_without_debug_an_error_is_one_line(capsys):
    assert cli.main(["log", "info", "/nonexistent/run.mcap"]) == 1
    assert capsys.readouterr().err.count("\n") == 1


def test_each_command_is_run_with_its_own_module_only():
    """``main`` loads only the module of the command it runs (COMMAND_MODULES): the table must name
    every command each module registers, and nothing else."""
    import importlib

    registered = {}
    for name in cli.SUBCOMMAND_MODULES:
        p = argparse.ArgumentParser()
        importlib.import_module(name).register_cli(p.add_subparsers())
        registered.update({command: name for command in _subparsers(p)})
    assert cli.COMMAND_MODULES == registered
    assert cli._command_module(["--json", "log", "info", "x.mcap"]) == "vsis_hil.cli.log"
    assert cli._command_module(["--help"]) is None and cli._command_module(["nonsense"]) is None
