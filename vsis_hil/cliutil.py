"""Shared CLI conventions: every subcommand returns a :class:`CommandResult`.

A subcommand handler takes the parsed ``argparse.Namespace`` and returns a ``CommandResult``:
``data`` is the JSON document printed with ``--json``, ``text`` the readable form (a table) printed
otherwise, ``exit_code`` the process status. Errors are raised as :class:`vsis_hil.errors.VsisError`;
``vsis_hil.cli.main`` turns them into one ``error: ...`` line and a non-zero exit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence


@dataclass
class CommandResult:
    data: Any
    text: str = ""
    exit_code: int = 0
    extra: dict = field(default_factory=dict)


def table(headers: Sequence[str], rows: Iterable[Sequence[Any]], floatfmt: str = ".4g") -> str:
    """Render rows as a plain aligned text table."""
    def cell(v: Any) -> str:
        if isinstance(v, float):
            return format(v, floatfmt)
        return "" if v is None else str(v)

    body = [[cell(v) for v in row] for row in rows]
    widths = [len(h) for h in headers]
    for row in body:
        for i, c in enumerate(row):
            widths[i] = max(widths[i], len(c))
    def line(cells: Sequence[str]) -> str:
        return "  ".join(c.rjust(w) if _numeric(c) else c.ljust(w) for c, w in zip(cells, widths)).rstrip()
    out = [line(list(headers)), "  ".join("-" * w for w in widths)]
    out.extend(line(r) for r in body)
    return "\n".join(out)


def _numeric(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def add_json_flag(parser) -> None:
    parser.add_argument("--json", action="store_true", help="print the result as one JSON document")
