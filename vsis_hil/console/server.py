"""The console's page and its API on localhost (standard library only).

:class:`ConsoleApp` is the API without HTTP: every request is a method returning ``(status, body)``,
so the rules are tested without a socket (tests/console). :class:`ConsoleServer` serves it with
:class:`http.server.ThreadingHTTPServer`:

==========================  =====================================================================
``GET /``                   the page (``console.html``, ``console.js``, ``console.css``: shipped
                            with the package, no network needed)
``GET /api/meta``           settings with their ranges, the task, the CAP-zeta level boundaries
``GET /api/state``          status, stage, transaction, role, and strip rows after ``since``
``GET /api/stream``         the same as Server-Sent Events, ``update_hz`` per second
``POST /api/claim``         ask for control; the first page gets it, every other is read-only
``POST /api/trigger``       ``{axis, held}``: hold (renew) or release a trigger
``POST /api/fault_reset``   pulse the interlock's fault reset
``POST /api/stage``         ``{name, value}``: check and stage one value, or refuse with the reason
``POST /api/unstage``       ``{name}``; ``POST /api/clear``: drop the stage
``POST /api/commit``        send the stage as one transaction (COMMIT last)
==========================  =====================================================================

Every POST names its page (``client``). Only the page holding control may change anything; the
others get 403 with the reason. A page holds control while its event stream is open (or it polls):
when it goes away for ``lease_s`` another page may take control, and its triggers are released.
A console that found another experimenter station on the bus is read-only for every page.
"""

from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any, Callable
from urllib.parse import parse_qs, urlparse

from vsis_hil.console.monitor import ConsoleModel
from vsis_hil.console.settings import Stage
from vsis_hil.console.station import AXES, Transactions, Triggers
from vsis_hil.errors import ConfigError

__all__ = ["ConsoleApp", "ConsoleServer", "build_meta"]

_STATIC = {"/": ("console.html", "text/html; charset=utf-8"),
           "/console.html": ("console.html", "text/html; charset=utf-8"),
           "/console.js": ("console.js", "text/javascript; charset=utf-8"),
           "/console.css": ("console.css", "text/css; charset=utf-8")}


class ConsoleApp:
    """The console's rules: who may act, what is staged, what goes to the station.

    Parameters
    ----------
    model : what the console hears on the bus.
    triggers, transactions : the station's inputs (:mod:`vsis_hil.console.station`).
    meta : what the page needs to draw itself (settings specs, task, levels, mode).
    read_only : why every page is read-only (another experimenter station on the bus), or None.
    lease_s : how long control outlives its page's last request or stream update.
    """

    def __init__(self, model: ConsoleModel, triggers: Triggers, transactions: Transactions, meta: dict, *,
                 read_only: str | None = None, lease_s: float = 2.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.model = model
        self.triggers = triggers
        self.transactions = transactions
        self.stage = Stage()
        self.meta = dict(meta)
        self.read_only = read_only
        self.lease_s = lease_s
        self.clock = clock
        self.lock = threading.Lock()
        self.holder: str | None = None
        self._seen: dict[str, float] = {}
        #: set once a page holds control: the station may start (the bench waits for it)
        self.controlled = threading.Event()
        model.on_ack.append(transactions.answer)

    # -- who is in control ---------------------------------------------------------------------------
    def touch(self, client: str | None) -> None:
        if client:
            with self.lock:
                self._seen[client] = self.clock()

    def leave(self, client: str | None) -> None:
        """A page's stream closed: it no longer holds control, and its triggers let go."""
        with self.lock:
            self._seen.pop(client, None)
            if client is not None and client == self.holder:
                self.holder = None
                self.triggers.release_all()

    def _holder_alive(self) -> bool:
        if self.holder is None:
            return False
        seen = self._seen.get(self.holder)
        if seen is None or self.clock() - seen > self.lease_s:
            self.holder = None
            self.triggers.release_all()
            return False
        return True

    def role(self, client: str | None) -> dict:
        with self.lock:
            if self.read_only:
                return {"role": "read-only", "reason": self.read_only}
            if client is not None and client == self.holder and self._holder_alive():
                return {"role": "control", "reason": ""}
            return {"role": "read-only", "reason": "another page has control of this console"
                    if self._holder_alive() else "control is free: reload or claim it"}

    def claim(self, body: dict) -> tuple[int, dict]:
        client = _client(body)
        if client is None:
            return 400, {"error": "client: expected the page's id, got none"}
        self.touch(client)
        with self.lock:
            if not self.read_only and not self._holder_alive():
                self.holder = client
                self.controlled.set()
        return 200, self.role(client)

    def _guard(self, body: dict) -> tuple[int, dict] | None:
        client = _client(body)
        self.touch(client)
        r = self.role(client)
        if r["role"] != "control":
            return 403, {"error": f"read-only: {r['reason']}"}
        return None

    # -- the experimenter's inputs ---------------------------------------------------------------------
    def trigger(self, body: dict) -> tuple[int, dict]:
        refused = self._guard(body)
        if refused:
            return refused
        axis = body.get("axis")
        if axis not in AXES:
            return 400, {"error": f"axis: expected one of {', '.join(AXES)}, got {axis!r}"}
        held = body.get("held")
        if not isinstance(held, bool):
            return 400, {"error": f"held: expected true or false, got {held!r}"}
        was = self.triggers.held(axis)
        if held:
            self.triggers.press(axis)
        else:
            self.triggers.release(axis)
        if was != held:
            self.model.note("trigger", f"experimenter {axis} trigger {'pressed' if held else 'released'}")
        return 200, {"axis": axis, "held": held}

    def fault_reset(self, body: dict) -> tuple[int, dict]:
        refused = self._guard(body)
        if refused:
            return refused
        self.triggers.fault_reset()
        self.model.note("trigger", "fault reset sent")
        return 200, {"fault_reset": True}

    def stage_value(self, body: dict) -> tuple[int, dict]:
        refused = self._guard(body)
        if refused:
            return refused
        name = body.get("name")
        try:
            with self.lock:
                value = self.stage.stage(str(name), body.get("value"))
        except ConfigError as err:
            self.model.note("refused", f"refused {name} = {body.get('value')!r}: {err}")
            return 400, {"error": str(err), "key": err.path, "stage": self.stage.items}
        return 200, {"staged": {str(name).upper(): value}, "stage": self.stage.items}

    def unstage(self, body: dict) -> tuple[int, dict]:
        refused = self._guard(body)
        if refused:
            return refused
        with self.lock:
            self.stage.unstage(str(body.get("name")))
        return 200, {"stage": self.stage.items}

    def clear(self, body: dict) -> tuple[int, dict]:
        refused = self._guard(body)
        if refused:
            return refused
        with self.lock:
            self.stage.clear()
        return 200, {"stage": {}}

    def commit(self, body: dict) -> tuple[int, dict]:
        refused = self._guard(body)
        if refused:
            return refused
        with self.lock:
            try:
                pairs = self.stage.frames()
            except ConfigError as err:
                return 400, {"error": str(err)}
            names = list(self.stage.items)
            try:
                tr = self.transactions.submit(pairs, names)
            except RuntimeError as err:
                return 409, {"error": str(err)}
            self.stage.clear()
        self.model.note("setting", f"transaction {tr.number} sent: "
                                   + ", ".join(f"{n} = {v:g}" for n, (_, v) in zip(names, pairs)))
        return 200, {"transaction": tr.as_dict()}

    # -- what the page reads ---------------------------------------------------------------------------
    def state(self, client: str | None, since: int = 0) -> dict:
        self.touch(client)
        tr = self.transactions.current
        self.transactions.busy()  # lets an unanswered transaction expire
        return {"status": self.model.status(), "rows": self.model.rows_since(since), "stage": self.stage.items,
                "transaction": tr.as_dict() if tr is not None else None, "role": self.role(client),
                "triggers": {a: self.triggers.held(a) for a in AXES}, "server_time": time.time()}


def _client(body: dict) -> str | None:
    c = body.get("client") if isinstance(body, dict) else None
    return str(c) if c else None


_POSTS = {"/api/claim": "claim", "/api/trigger": "trigger", "/api/fault_reset": "fault_reset",
          "/api/stage": "stage_value", "/api/unstage": "unstage", "/api/clear": "clear", "/api/commit": "commit"}


class _Handler(BaseHTTPRequestHandler):
    server: "ConsoleServer"
    protocol_version = "HTTP/1.1"

    def log_message(self, format: str, *args: Any) -> None:  # the console's terminal is not a web log
        pass

    def _send(self, status: int, body: bytes, ctype: str, extra: dict | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        for k, v in (extra or {}).items():
            self.send_header(k, v)
        self.end_headers()
        self.wfile.write(body)

    def _json(self, status: int, data: Any) -> None:
        self._send(status, json.dumps(data).encode(), "application/json")

    def do_GET(self) -> None:
        url = urlparse(self.path)
        q = {k: v[-1] for k, v in parse_qs(url.query).items()}
        app = self.server.app
        if url.path in _STATIC:
            fname, ctype = _STATIC[url.path]
            self._send(200, self.server.static(fname), ctype)
        elif url.path == "/api/meta":
            self._json(200, app.meta)
        elif url.path == "/api/state":
            try:
                since = int(q.get("since", 0))
            except ValueError:
                self._json(400, {"error": f"since: expected a row number, got {q.get('since')!r}"})
                return
            self._json(200, app.state(q.get("client"), since))
        elif url.path == "/api/stream":
            self._stream(q.get("client"))
        else:
            self._json(404, {"error": f"no such page: {url.path}"})

    def do_POST(self) -> None:
        url = urlparse(self.path)
        method = _POSTS.get(url.path)
        if method is None:
            self._json(404, {"error": f"no such action: {url.path}"})
            return
        try:
            n = int(self.headers.get("Content-Length") or 0)
            body = json.loads(self.rfile.read(n) or b"{}") if n else {}
        except (ValueError, json.JSONDecodeError) as err:
            self._json(400, {"error": f"body: expected a JSON object, got unreadable input ({err})"})
            return
        if not isinstance(body, dict):
            self._json(400, {"error": f"body: expected a JSON object, got {type(body).__name__}"})
            return
        status, data = getattr(self.server.app, method)(body)
        self._json(status, data)

    def _stream(self, client: str | None) -> None:
        app = self.server.app
        period = 1.0 / self.server.update_hz
        self.send_response(200)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.send_header("Connection", "close")
        self.end_headers()
        self.close_connection = True
        since = 0
        next_t = time.monotonic()
        try:
            while not self.server.closing.is_set():
                data = app.state(client, since)
                if data["rows"]:
                    since = data["rows"][-1]["i"] + 1
                self.wfile.write(b"data: " + json.dumps(data, separators=(",", ":")).encode() + b"\n\n")
                self.wfile.flush()
                next_t += period
                delay = next_t - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                else:
                    next_t = time.monotonic()
        except (BrokenPipeError, ConnectionResetError, OSError):
            pass
        finally:
            app.leave(client)


class ConsoleServer(ThreadingHTTPServer):
    """The page's server on ``host:port`` (port 0: any free port; see :attr:`url`)."""

    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, app: ConsoleApp, host: str = "127.0.0.1", port: int = 8080, *,
                 update_hz: float = 20.0, sample_hz: float | None = None) -> None:
        super().__init__((host, port), _Handler)
        self.app = app
        self.update_hz = update_hz
        self.sample_hz = sample_hz or app.model.sample_hz
        self.closing = threading.Event()
        self._files: dict[str, bytes] = {}
        self._workers: list[threading.Thread] = []

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        return f"http://{host}:{port}/"

    def static(self, name: str) -> bytes:
        data = self._files.get(name)
        if data is None:
            data = self._files[name] = resources.files("vsis_hil.console").joinpath("page", name).read_bytes()
        return data

    def _sampler(self) -> None:
        period = 1.0 / self.sample_hz
        next_t = time.monotonic()
        while not self.closing.is_set():
            self.app.model.sample()
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                self.closing.wait(delay)
            else:
                next_t = time.monotonic()

    def start(self) -> "ConsoleServer":
        for target, name in ((self.serve_forever, "console-http"), (self._sampler, "console-sampler")):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._workers.append(t)
        return self

    def close(self) -> None:
        self.closing.set()
        self.shutdown()
        self.server_close()
        for t in self._workers:
            t.join(timeout=2.0)


def build_meta(cfg, mode: str, category: str, specs) -> dict:
    """What the page needs to draw itself (GET /api/meta)."""
    from dataclasses import asdict

    from vsis_hil.hq.levels import CAP_ZETA_LIMITS, LEVEL3_ZETA_MIN

    return {"settings": [s.as_dict() for s in specs], "task": asdict(cfg.scenario.task),
            "roc_offset_m_s": cfg.condition.roc_m_s, "mode": mode, "dt_s": cfg.control.dt_s,
            "category": category,
            "levels": {c: {str(k): [list(a), list(b)] for k, (a, b) in lim.items()} for c, lim in CAP_ZETA_LIMITS.items()},
            "level3_zeta_min": LEVEL3_ZETA_MIN,
            "buses": {b: f"{c.interface} {c.channel or ''}".strip() for b, c in cfg.buses.items()}}
