"""A live view of a log being written: the Foxglove WebSocket protocol on localhost.

:class:`LiveServer` serves every channel a :class:`~vsis_hil.mcaplog.writer.McapLogger` writes,
while it writes it, over the ``foxglove.websocket.v1`` subprotocol, so Foxglove or Lichtblick
(*Open connection* -> *Foxglove WebSocket*, ``ws://127.0.0.1:PORT``) plot the run as it goes.
The logger hands each channel to :meth:`LiveServer.add_channel` when it registers it, and each
batch of records to :meth:`LiveServer.publish` with the log times and the JSON payloads it writes
into the file: a client sees exactly the file's records, under the file's topics and JSON schemas.

What is spoken (the subset of the protocol a JSON-only data source needs):

* on connect the server sends ``serverInfo`` (no optional capabilities) and one ``advertise``
  of the channels so far (``encoding`` ``json``, ``schemaEncoding`` ``jsonschema``); a channel
  registered later is advertised to every client then;
* the client sends ``subscribe`` (``{"id": sub, "channelId": ch}``) and ``unsubscribe``
  (``subscriptionIds``); the server sends binary *message data* frames, opcode 1, subscription id
  (uint32 LE), log time (uint64 LE, ns since the Unix epoch), then the JSON payload;
* anything else from a client (malformed JSON, an unknown op, an unknown channel, a second
  subscription id for the same id, binary frames) is counted and answered with a ``status``
  message of level error naming what was wrong; it never ends the server or the log.

Off the writer's path
    :meth:`publish` only appends to the queue of each client subscribed to the channel (one append
    per batch, not per record) and returns; a sender thread per client writes the frames to its
    socket. A client that reads slower than the log grows is not waited for: beyond
    ``max_pending`` queued records a batch is dropped for that client and counted
    (:meth:`stats`). The server listens on 127.0.0.1 only.

The listening socket is made by :func:`bind_live` (in the bench process, so a port in use is an
error before the run starts) and handed to the log writer's child process, which serves from it.
"""

from __future__ import annotations

import errno
import json
import socket
import struct
import threading
from collections import deque
from typing import Any, Sequence

from vsis_hil.errors import ConfigError, VsisError

__all__ = ["LiveServer", "bind_live", "SUBPROTOCOL", "DEFAULT_PORT", "HOST", "require_websockets"]

#: the WebSocket subprotocol of the Foxglove WebSocket protocol
SUBPROTOCOL = "foxglove.websocket.v1"
#: Foxglove's usual port for a WebSocket data source
DEFAULT_PORT = 8765
#: the live view never listens beyond this machine
HOST = "127.0.0.1"

_OP_MESSAGE_DATA = 1
_MESSAGE_HEAD = struct.Struct("<BIQ")  # opcode, subscription id, log time ns
_STATUS_ERROR = 2
_STATUS_WARNING = 1


def require_websockets():
    """The ``websockets`` package, or an error naming the extra that installs it."""
    try:
        import websockets.sync.server  # noqa: F401
    except ImportError as err:
        raise VsisError("the live view needs the 'websockets' package: pip install 'vsis-hil[live]'") from err
    import websockets

    return websockets


def bind_live(port: Any, what: str = "--live") -> socket.socket:
    """A listening TCP socket on 127.0.0.1 ``port`` (0: any free port) for :class:`LiveServer`.

    Raises
    ------
    ConfigError
        ``port`` is not an integer 0..65535, or the port is in use (naming ``what``).
    """
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise ConfigError(what, f"expected a TCP port 0..65535 (0: any free port), got {port!r}")
    require_websockets()
    try:
        sock = socket.create_server((HOST, port), backlog=16)
    except OSError as err:
        if err.errno == errno.EADDRINUSE:
            raise ConfigError(what, f"expected a free TCP port on {HOST}, got {port}, which is in use "
                                    f"(choose another, or 0 for any free port)") from err
        raise ConfigError(what, f"cannot listen on {HOST}:{port}: {err.strerror or err}") from err
    sock.set_inheritable(True)
    return sock


class _Client:
    """One connected client: its subscriptions and the queue its sender thread drains."""

    def __init__(self, server: "LiveServer", ws) -> None:
        self.server = server
        self.ws = ws
        #: subscription id -> channel id, and channel id -> subscription id
        self.subs: dict[int, int] = {}
        self.by_channel: dict[int, int] = {}
        self.cond = threading.Condition()
        self.items: deque = deque()
        self.pending = 0
        self.closed = False
        self.sent = 0
        self.dropped = 0
        self.errors = 0
        self.thread: threading.Thread | None = None

    # -- from the writer's thread ------------------------------------------------------------------
    def push_data(self, sub: int, times: Sequence[int], payloads: Sequence[bytes]) -> None:
        n = len(payloads)
        with self.cond:
            if self.pending + n > self.server.max_pending:
                self.dropped += n
                return
            self.items.append((sub, times, payloads))
            self.pending += n
            self.cond.notify()

    def push_text(self, text: str) -> None:
        with self.cond:
            self.items.append(text)
            self.cond.notify()

    # -- the client's sender thread ---------------------------------------------------------------
    def send_loop(self) -> None:
        pack = _MESSAGE_HEAD.pack
        send = self.ws.send
        try:
            while True:
                with self.cond:
                    while not self.items and not self.closed:
                        self.cond.wait()
                    if not self.items:
                        return
                    item = self.items.popleft()
                    if not isinstance(item, str):
                        self.pending -= len(item[2])
                if isinstance(item, str):
                    send(item)
                    continue
                sub, times, payloads = item
                if self.subs.get(sub) is None:  # unsubscribed while queued
                    continue
                for t, payload in zip(times, payloads):
                    send(pack(_OP_MESSAGE_DATA, sub, t) + payload)
                    self.sent += 1
        except Exception:  # the connection closed under us: the handler thread ends the client
            with self.cond:
                self.closed = True

    def stop(self) -> None:
        with self.cond:
            self.closed = True
            self.cond.notify()

    # -- the connection's handler thread ----------------------------------------------------------
    def status(self, level: int, message: str) -> None:
        self.errors += level == _STATUS_ERROR
        self.push_text(json.dumps({"op": "status", "level": level, "message": message}))

    def on_text(self, text: str) -> None:
        try:
            msg = json.loads(text)
        except ValueError as err:
            self.status(_STATUS_ERROR, f"expected a JSON object, got {text[:60]!r} ({err})")
            return
        if not isinstance(msg, dict):
            self.status(_STATUS_ERROR, f"expected a JSON object with an 'op', got {type(msg).__name__}")
            return
        op = msg.get("op")
        if op == "subscribe":
            self._subscribe(msg.get("subscriptions"))
        elif op == "unsubscribe":
            self._unsubscribe(msg.get("subscriptionIds"))
        else:
            self.status(_STATUS_ERROR, f"expected op 'subscribe' or 'unsubscribe' (this server publishes a log, "
                                       f"it takes no client channels, parameters or services), got {op!r}")

    def _subscribe(self, subs) -> None:
        if not isinstance(subs, list):
            self.status(_STATUS_ERROR, f"subscribe: expected 'subscriptions' as a list, got {subs!r}")
            return
        for s in subs:
            sid = s.get("id") if isinstance(s, dict) else None
            ch = s.get("channelId") if isinstance(s, dict) else None
            if not (_is_uint(sid, 32) and _is_uint(ch, 32)):
                self.status(_STATUS_ERROR, f"subscribe: expected {{'id': uint32, 'channelId': uint32}}, got {s!r}")
            elif ch not in self.server.channels:
                self.status(_STATUS_ERROR, f"subscribe: expected an advertised channel id, got {ch}")
            elif sid in self.subs:
                self.status(_STATUS_ERROR, f"subscribe: subscription id {sid} is in use (channel {self.subs[sid]})")
            elif ch in self.by_channel:
                self.status(_STATUS_WARNING, f"subscribe: channel {ch} is already subscribed as {self.by_channel[ch]}")
            else:
                with self.server.lock:
                    self.subs[sid] = ch
                    self.by_channel[ch] = sid

    def _unsubscribe(self, ids) -> None:
        if not isinstance(ids, list):
            self.status(_STATUS_ERROR, f"unsubscribe: expected 'subscriptionIds' as a list, got {ids!r}")
            return
        for sid in ids:
            with self.server.lock:
                ch = self.subs.pop(sid, None) if _is_uint(sid, 32) else None
                if ch is not None:
                    self.by_channel.pop(ch, None)
            if ch is None:
                self.status(_STATUS_WARNING, f"unsubscribe: no subscription {sid!r}")


def _is_uint(v: Any, bits: int) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and 0 <= v < (1 << bits)


class LiveServer:
    """Serve a log's channels and records to Foxglove WebSocket clients while it is written.

    Parameters
    ----------
    sock : socket.socket
        A listening socket (:func:`bind_live`); the server owns it from now on.
    name : str
        The ``serverInfo`` name clients show.
    max_pending : int
        Records queued per client before batches for it are dropped (counted).
    """

    def __init__(self, sock: socket.socket, *, name: str = "vsis-hil", max_pending: int = 200_000) -> None:
        websockets = require_websockets()
        from websockets.exceptions import NegotiationError
        from websockets.sync.server import serve

        self.name = name
        self.max_pending = int(max_pending)
        self.port = sock.getsockname()[1]
        self.url = f"ws://{HOST}:{self.port}"
        self.lock = threading.Lock()
        #: channel id -> its advertisement
        self.channels: dict[int, dict] = {}
        self._clients: tuple[_Client, ...] = ()
        self._served = 0
        self._gone = {"sent": 0, "dropped": 0, "errors": 0}

        def select(connection, offered):
            if SUBPROTOCOL in offered:
                return SUBPROTOCOL
            raise NegotiationError(f"expected the WebSocket subprotocol {SUBPROTOCOL}, got {list(offered)}")

        self._server = serve(self._handle, sock=sock, subprotocols=[SUBPROTOCOL], select_subprotocol=select,
                             compression=None, server_header=f"vsis-hil websockets/{websockets.__version__}",
                             max_size=1 << 20)
        self._thread = threading.Thread(target=self._server.serve_forever, name="live-view", daemon=True)
        self._thread.start()

    # -- from the logger ---------------------------------------------------------------------------
    def add_channel(self, channel_id: int, topic: str, schema_name: str, schema: bytes) -> None:
        """A channel the logger registered; advertised to the clients connected now and later."""
        ad = {"id": int(channel_id), "topic": topic, "encoding": "json", "schemaName": schema_name,
              "schema": schema.decode(), "schemaEncoding": "jsonschema"}
        with self.lock:
            self.channels[int(channel_id)] = ad
            clients = self._clients
        text = json.dumps({"op": "advertise", "channels": [ad]})
        for c in clients:
            c.push_text(text)

    def publish(self, channel_id: int, times_ns: Sequence[int], payloads: Sequence[bytes]) -> None:
        """Records of one channel (log times, JSON payloads): queued for its subscribers, no wait."""
        for c in self._clients:
            sub = c.by_channel.get(channel_id)
            if sub is not None:
                c.push_data(sub, times_ns, payloads)

    # -- connections -------------------------------------------------------------------------------
    def _handle(self, ws) -> None:
        client = _Client(self, ws)
        with self.lock:
            self._clients = self._clients + (client,)
            self._served += 1
            channels = list(self.channels.values())
        client.push_text(json.dumps({"op": "serverInfo", "name": self.name, "capabilities": [],
                                     "supportedEncodings": [], "metadata": {}}))
        if channels:
            client.push_text(json.dumps({"op": "advertise", "channels": channels}))
        sender = client.thread = threading.Thread(target=client.send_loop, name="live-view-send", daemon=True)
        sender.start()
        try:
            for msg in ws:
                if isinstance(msg, str):
                    client.on_text(msg)
                else:
                    client.status(_STATUS_ERROR, "expected JSON text messages from a client, got a binary one")
        except Exception:  # the client went away mid-frame: only this client ends
            pass
        finally:
            client.stop()
            sender.join(2.0)
            with self.lock:
                self._clients = tuple(c for c in self._clients if c is not client)
                self._gone["sent"] += client.sent
                self._gone["dropped"] += client.dropped
                self._gone["errors"] += client.errors

    def stats(self) -> dict[str, Any]:
        """``url``, ``clients`` (served so far), ``connected``, ``messages_sent``, ``messages_dropped``
        (for clients that read too slowly), ``client_errors`` (malformed requests answered)."""
        with self.lock:
            clients = self._clients
            gone = dict(self._gone)
            served = self._served
        return {"url": self.url, "clients": served, "connected": len(clients),
                "messages_sent": gone["sent"] + sum(c.sent for c in clients),
                "messages_dropped": gone["dropped"] + sum(c.dropped for c in clients),
                "client_errors": gone["errors"] + sum(c.errors for c in clients)}

    def close(self, timeout_s: float = 2.0) -> dict[str, Any]:
        """Send what is queued (up to ``timeout_s``), close every connection and the socket; :meth:`stats`."""
        clients = self._clients
        for c in clients:
            c.stop()
        for c in clients:
            if c.thread is not None:
                c.thread.join(timeout_s)
            try:
                c.ws.close(1001, "the log is finished")
            except Exception:
                pass
        self._server.shutdown()
        self._thread.join(timeout_s)
        return self.stats()
