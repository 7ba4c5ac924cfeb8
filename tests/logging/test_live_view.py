"""The live view: a bench run's topics over the Foxglove WebSocket protocol while it runs.

A paced lock-step bench with ``--live 0`` (any free port, printed on stderr) is watched by a plain
WebSocket client speaking ``foxglove.websocket.v1``, as Foxglove or Lichtblick would: it gets the
server's info and the file's channels with their JSON schemas, subscribes to a decoded topic and
receives its records with increasing log times, each one the very record the run's MCAP file holds.
Localhost only, no SocketCAN; a few seconds.
"""

from __future__ import annotations

import json
import os
import socket
import struct
import subprocess
import sys
import time

import pytest

websockets = pytest.importorskip("websockets", reason="the live view needs the 'live' extra (websockets)")
jsonschema = pytest.importorskip("jsonschema")

from websockets.exceptions import InvalidStatus  # noqa: E402
from websockets.sync.client import connect  # noqa: E402

from vsis_hil import cli  # noqa: E402
from vsis_hil.mcaplog import iter_messages  # noqa: E402
from vsis_hil.mcaplog.live import SUBPROTOCOL, LiveServer, bind_live  # noqa: E402

TOPIC = "/can/sim/SensorRates"  # 1 kHz: log times step by exactly 1 ms in lock-step
HEAD = struct.Struct("<BIQ")


def _connect(url: str, deadline_s: float = 60.0):
    """Connect as Foxglove does; the run starts serving once its log writer is up."""
    end = time.monotonic() + deadline_s
    while True:
        try:
            # a client that stops reading must still see the close frame behind the records: no bound
            return connect(url, subprotocols=[SUBPROTOCOL], compression=None, open_timeout=5, max_queue=None)
        except (OSError, TimeoutError):
            if time.monotonic() > end:
                raise
            time.sleep(0.05)


def _text(ws, timeout_s: float = 30.0) -> dict:
    while True:
        msg = ws.recv(timeout=timeout_s)
        if isinstance(msg, str):
            return json.loads(msg)


def test_a_running_bench_is_watched_live_over_the_foxglove_protocol(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "vsis_hil", "bench", "--live", "0", "--duration", "2",
                             "--pace", "1", "--out", str(out), "--no-figures", "--quiet", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(os.environ))
    try:
        line = proc.stderr.readline()
        assert line.startswith("live view: ws://127.0.0.1:"), line
        url = line.split()[2]

        # a client without the subprotocol is refused at the handshake
        with pytest.raises(InvalidStatus):
            connect(url, open_timeout=30).close()

        received = []
        with _connect(url) as ws:
            assert ws.subprotocol == SUBPROTOCOL
            info = _text(ws)
            assert info["op"] == "serverInfo" and info["name"] == "vsis-hil"
            channels = {}
            while TOPIC not in channels:  # the channels so far, then each new one as the writer registers it
                msg = _text(ws)
                if msg["op"] == "advertise":
                    channels.update({c["topic"]: c for c in msg["channels"]})
            ch = channels[TOPIC]
            assert (ch["encoding"], ch["schemaEncoding"], ch["schemaName"]) == ("json", "jsonschema", "SensorRates")
            schema = json.loads(ch["schema"])
            assert {"Q", "P", "R", "Crc", "Counter"} <= set(schema["properties"])  # the DBC's names

            ws.send("not json")  # a malformed request is answered, never ends the server
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 9, "channelId": 99999}]}))
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 3, "channelId": ch["id"]}]}))
            statuses = []
            t_end = time.monotonic() + 30
            while len(received) < 300 and time.monotonic() < t_end:
                msg = ws.recv(timeout=30)
                if isinstance(msg, str):
                    doc = json.loads(msg)
                    if doc["op"] == "status":
                        statuses.append(doc)
                    continue
                op, sub, log_ns = HEAD.unpack_from(msg)
                assert (op, sub) == (1, 3)
                received.append((log_ns, msg[HEAD.size:]))
            assert [s["level"] for s in statuses[:2]] == [2, 2], statuses
            assert "expected a JSON object" in statuses[0]["message"]
            assert "expected an advertised channel id, got 99999" in statuses[1]["message"]
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, stderr
    assert len(received) >= 300

    times = [t for t, _ in received]
    assert all(b - a == 1_000_000 for a, b in zip(times, times[1:])), "1 kHz records, 1 ms apart, in order"
    validator = jsonschema.Draft202012Validator(schema)
    for _, payload in received:
        validator.validate(json.loads(payload))

    # exactly the file's records
    in_file = {m.log_time_ns: m.payload for m in iter_messages(out / "run.mcap", TOPIC) if m.topic == TOPIC}
    assert [in_file.get(t) for t, _ in received] == [p for _, p in received]

    summary = json.loads(stdout)
    live = summary["live"]
    assert live["url"] == url and live["clients"] == 1 and live["messages_sent"] >= len(received)
    assert live["messages_dropped"] == 0 and live["client_errors"] == 2
    assert summary["log"]["status"] == "ok"


def test_unsubscribe_stops_the_records_and_a_new_channel_is_advertised():
    server = LiveServer(bind_live(0))
    try:
        server.add_channel(1, "/diag/a", "diag.a", b'{"type":"object"}')
        with connect(server.url, subprotocols=[SUBPROTOCOL]) as ws:
            assert _text(ws, 5)["op"] == "serverInfo"
            assert [c["topic"] for c in _text(ws, 5)["channels"]] == ["/diag/a"]
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 0, "channelId": 1}]}))
            deadline = time.monotonic() + 5
            while not server._clients or not server._clients[0].by_channel:
                assert time.monotonic() < deadline
                time.sleep(0.01)
            server.publish(1, [5, 6], [b'{"x":1}', b'{"x":2}'])
            assert [ws.recv(timeout=5) for _ in range(2)] == [HEAD.pack(1, 0, 5) + b'{"x":1}',
                                                              HEAD.pack(1, 0, 6) + b'{"x":2}']
            server.add_channel(2, "/diag/b", "diag.b", b'{"type":"object"}')
            assert [c["id"] for c in _text(ws, 5)["channels"]] == [2]
            ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [0]}))
            while server._clients[0].by_channel:
                assert time.monotonic() < deadline
                time.sleep(0.01)
            server.publish(1, [7], [b'{"x":3}'])
            ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [0]}))  # answered: no such subscription
            doc = json.loads(ws.recv(timeout=5))  # the status comes, the unsubscribed record never
            assert doc == {"op": "status", "level": 1, "message": "unsubscribe: no subscription 0"}
    finally:
        stats = server.close()
    assert stats["messages_sent"] == 2 and stats["clients"] == 1 and stats["connected"] == 0


def test_a_port_in_use_is_one_error_line(capsys, tmp_path):
    with socket.create_server(("127.0.0.1", 0)) as busy:
        port = busy.getsockname()[1]
        rc = cli.main(["bench", "--live", str(port), "--duration", "0.5", "--out", str(tmp_path), "--quiet"])
        err = capsys.readouterr().err
        assert rc == 1 and err == (f"error: --live: expected a free TCP port on 127.0.0.1, got {port}, which is in "
                                   f"use (choose another, or 0 for any free port)\n"), err
    assert cli.main(["bench", "--live", "70000", "--out", str(tmp_path), "--quiet"]) == 1
    assert capsys.readouterr().err == "error: --live: expected a TCP port 0..65535 (0: any free port), got 70000\n"
    assert cli.main(["node", "logger", "--live"]) == 1
    assert capsys.readouterr().err == ("error: --live: expected --log FILE with it (the live view serves the log "
                                       "being written), got none\n")
    assert not list(tmp_path.iterdir()), "nothing ran"
