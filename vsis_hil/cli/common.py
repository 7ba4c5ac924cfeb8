"""The conventions every subcommand shares.

A subcommand handler takes the parsed ``argparse.Namespace`` and returns a :class:`CommandResult`:
``data`` is the JSON document printed with ``--json``, ``text`` the readable form (a :func:`table`)
printed otherwise, ``exit_code`` the process status. Errors are raised as
:class:`vsis_hil.errors.VsisError`; :func:`vsis_hil.cli.main` turns them into one ``error: ...``
line and a non-zero exit. ``--set KEY=VALUE`` overrides are parsed here once
(:func:`parse_sets`, :func:`load_with_overrides`), and the processes the bench starts (a node, the
console) stop on the same signals (:func:`stop_on_signals`).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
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


#: Foxglove's usual port for a WebSocket data source, the port of a bare ``--live``: the live view's
#: ``DEFAULT_PORT``, written out so that building the parser imports no log code
#: (``tests/test_cli_package.py`` holds the two equal)
DEFAULT_LIVE_PORT = 8765


def parse_sets(items) -> dict:
    """``--set KEY=VALUE`` items as one nested override dictionary (VALUE read as YAML, else the
    plain string); ``a.b=1`` becomes ``{"a": {"b": 1}}``."""
    import yaml

    from vsis_hil.config import load_yaml
    from vsis_hil.errors import ConfigError
    from vsis_hil.schema import merge

    out: dict = {}
    for item in items:
        if "=" not in item:
            raise ConfigError("--set", f"expected KEY=VALUE, got {item!r}")
        key, raw = item.split("=", 1)
        try:
            value = load_yaml(raw)
        except yaml.YAMLError:
            value = raw
        node: dict = {}
        cur = node
        parts = key.strip().split(".")
        for p in parts[:-1]:
            cur[p] = {}
            cur = cur[p]
        cur[parts[-1]] = value
        out = merge(out, node)
    return out


def load_with_overrides(args, extra: dict | None = None):
    """The effective configuration of a command: ``--config``, then its ``--set`` items, then
    ``extra`` (the command's own options), then the bus options (``-i``, ``-c``, ...)."""
    from dataclasses import replace

    from vsis_hil.config import load_config
    from vsis_hil.protocol.buses import apply_bus_arguments
    from vsis_hil.schema import merge

    over = parse_sets(getattr(args, "set", []) or [])
    if extra:
        over = merge(over, extra)
    cfg = load_config(args.config, overrides=over)
    buses = apply_bus_arguments(cfg.buses, args)
    if buses != cfg.buses:
        cfg = replace(cfg, buses=buses)
    return cfg


def bind_live(port):
    """The live view's listening socket for ``--live PORT``, or None without ``--live``."""
    if port is None:
        return None
    from vsis_hil.mcaplog.live import bind_live as bind

    return bind(port, "--live")


def _watch_parent(pid: int, stop: threading.Event, period_s: float = 0.05) -> threading.Thread:
    """Stop this node once ``pid`` is no longer its parent (the bench died, even by SIGKILL, and
    the node was handed to another process).

    Two mechanisms, so that neither depends on the other. The kernel's parent-death signal
    (``PR_SET_PDEATHSIG``, SIGTERM, set here by the node itself: no ``preexec_fn`` in the bench,
    which forks from a process with threads) tells the node at once. It is one signal, handled by a
    Python handler that only runs when the main thread returns to the interpreter, and it is sent
    when the thread that started the node ends. So a thread also watches ``getppid()`` every
    ``period_s``; once the bench is gone it sets ``stop`` itself (the node's loop ends at its next
    tick and finishes its log, whatever the main thread is blocked in), signals SIGTERM to the
    process, and arms, from this thread, the 5 s alarm that ends the process if finishing hangs
    (SIGALRM has no handler: the kernel ends the process without Python code)."""
    _set_parent_death_signal(pid)

    def watch() -> None:
        while not stop.is_set():
            if os.getppid() != pid:
                signal.alarm(5)
                stop.set()
                os.kill(os.getpid(), signal.SIGTERM)
                return
            time.sleep(period_s)

    t = threading.Thread(target=watch, name="parent-watch", daemon=True)
    t.start()
    return t


def _set_parent_death_signal(pid: int) -> bool:
    """SIGTERM from the kernel when the parent ends (Linux); checked against ``pid`` after the
    call, which closes the race with a parent that died before it (the watch then sees it)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(1, int(signal.SIGTERM), 0, 0, 0) != 0:  # PR_SET_PDEATHSIG
            return False
    except (OSError, AttributeError):
        return False
    return os.getppid() == pid


def stop_on_signals(parent_pid: int | None) -> threading.Event:
    """The stop event of a process the bench may start (a node, the console): set on SIGINT and
    SIGTERM, and once ``parent_pid`` (if given) is no longer this process's parent."""
    stop = threading.Event()

    def on_signal(signum, frame):
        stop.set()
        if signum == signal.SIGTERM:
            # told to stop (by the bench, or by the kernel when the bench died): finish the log,
            # but end within seconds whatever blocks
            signal.alarm(5)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    if parent_pid is not None:
        _watch_parent(parent_pid, stop)
    return stop
