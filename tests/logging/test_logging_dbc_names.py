"""A bench log as a user holding the DBC reads it with the plain ``mcap`` reader: Foxglove's
``foxglove.Log`` for the events, every decoded field under its DBC signal name (``Crc`` and
``Counter`` included) with the DBC's unit in the schema, the values cantools decodes from the raw
frame, and no sentinel values.

The DBC is read here with cantools itself, not through the bench's protocol layer, so the names
and values are checked against the file, not against the code that wrote the log.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import can
import cantools
import jsonschema
import pytest
from mcap.reader import make_reader

from vsis_hil.bench.run import run_bench
from vsis_hil.config import load_config
from vsis_hil.mcaplog import McapLogger
from vsis_hil.mcaplog.decoded import dbc_field, log_decoder, log_schemas, python_field
from vsis_hil.protocol import load_protocol
from vsis_hil.protocol.names import python_name

DBC_DIR = Path(__file__).resolve().parents[2] / "can_dbc"
DBCS = {"fbw": cantools.database.load_file(DBC_DIR / "vsis_fbw.dbc"),
        "sim": cantools.database.load_file(DBC_DIR / "vsis_sim.dbc")}
SHORT = {"scenario": {"duration_s": 1.5, "task": {"start_s": 1.0},
                      "engage": {"sp_triggers_s": 0.2, "exp_triggers_s": 0.3, "hands_off_s": 0.5, "hands_on_s": 0.7}}}
# integers a program uses to mean "no value": powers of two and all-ones words of 16 bits and more
SENTINELS = {s * v for k in range(16, 65) for v in (2 ** k, 2 ** k - 1) for s in (1, -1)}


def _read(path):
    """``{topic: (schema name, schema, [records])}`` and ``{topic: [raw frame records]}`` of a log,
    with the plain mcap reader."""
    topics: dict[str, tuple] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            entry = topics.get(channel.topic)
            if entry is None:
                entry = topics[channel.topic] = (schema.name, json.loads(schema.data), [])
            entry[2].append(json.loads(message.data))
    return topics


def _numbers(value):
    if isinstance(value, dict):
        for v in value.values():
            yield from _numbers(v)
    elif isinstance(value, list):
        for v in value:
            yield from _numbers(v)
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        yield value


@pytest.fixture(scope="module")
def bench_log(tmp_path_factory):
    res = run_bench(load_config(overrides=SHORT), tmp_path_factory.mktemp("dbc") / "run", figures=False)
    return _read(res.mcap_path)


def test_events_are_foxglove_log_records(bench_log):
    name, schema, logs = bench_log["/log"]
    assert name == "foxglove.Log"
    for r in logs:
        jsonschema.validate(r, schema)
    engaged = [r for r in logs if r["message"].startswith("interlock ") and "to=ACTIVE" in r["message"]]
    assert engaged and {r["level"] for r in engaged} == {2}  # INFO
    events = sum(len(recs) for t, (_, _, recs) in bench_log.items() if t.startswith("/events/"))
    assert len(logs) == events


def test_decoded_topics_carry_every_dbc_signal_by_its_dbc_name(bench_log):
    decoded = {t: v for t, v in bench_log.items() if t.startswith("/can/") and not t.endswith("/raw")}
    assert len(decoded) >= 20
    for topic, (name, schema, records) in decoded.items():
        _, _, bus, message = topic.split("/")
        msg = DBCS[bus].get_message_by_name(message)
        signals = [s.name for s in msg.signals]
        assert name == message and set(schema["properties"]) == set(signals) and schema["required"] == signals
        for s in msg.signals:
            if s.unit:
                assert schema["properties"][s.name]["description"].startswith(f"unit: {s.unit}")
        for r in records:
            assert list(r) == signals, topic
        jsonschema.validate(records[0], schema)
    # the protected messages keep their E2E fields
    assert {"Crc", "Counter"} <= set(decoded["/can/fbw/SurfaceCmd"][2][0])


def test_decoded_values_are_what_cantools_reads_from_the_raw_frames(bench_log):
    """Per message, the decoded records in order are the raw frames of its id decoded by cantools."""
    for bus in ("fbw", "sim"):
        raws = defaultdict(list)
        for r in bench_log[f"/can/{bus}/raw"][2]:
            raws[r["id"]].append(bytes.fromhex(r["data"]))
        for msg in DBCS[bus].messages:
            entry = bench_log.get(f"/can/{bus}/{msg.name}")
            if entry is None:
                continue
            records = entry[2]
            assert len(records) == len(raws[msg.frame_id])
            for rec, data in list(zip(records, raws[msg.frame_id]))[:50]:
                expected = msg.decode(data, decode_choices=False, scaling=True)
                assert rec == pytest.approx(expected, abs=1e-12), msg.name


def test_no_sentinel_values(bench_log):
    """No record of the decoded, diagnostic or plant topics holds a "no value" marker; JSON null
    only where the value is absent (never in a decoded frame)."""
    checked = 0
    for topic, (_, _, records) in bench_log.items():
        if topic.endswith("/raw") or topic == "/log" or topic.startswith("/events/"):
            continue
        for r in records:
            for v in _numbers(r):
                assert v not in SENTINELS, (topic, v)
                checked += 1
            if topic.startswith("/can/"):
                assert None not in r.values(), topic
    assert checked > 50_000


def test_every_message_of_both_dbcs_logged_frame_by_frame(tmp_path):
    """The listener path (``vsis-hil node logger``, python-can's ``can.logger``) writes the same
    DBC-named records: one frame of every message of both DBCs, read back with the plain reader."""
    protocol = load_protocol()
    path = tmp_path / "all.mcap"
    sent = {}
    with McapLogger(path, schemas=log_schemas(protocol)) as log:
        for bus, db in DBCS.items():
            listener = log.listener_for(bus, decoder=log_decoder(protocol, bus))
            for msg in db.messages:
                # every signal at a value inside its range, away from zero
                values = {s.name: (s.minimum or 0) * 0.5 + (s.maximum or 1) * 0.25 for s in msg.signals}
                values = {k: (round(v) if msg.get_signal_by_name(k).scale == 1 else v) for k, v in values.items()}
                data = msg.encode(values, strict=False)
                sent[(bus, msg.name)] = msg.decode(data, decode_choices=False)
                listener.on_message_received(can.Message(arbitration_id=msg.frame_id, data=data,
                                                         is_extended_id=msg.is_extended_frame))
    topics = _read(path)
    for (bus, name), expected in sent.items():
        schema_name, schema, records = topics[f"/can/{bus}/{name}"]
        assert records == [pytest.approx(expected, abs=1e-12)], name
        assert list(records[0]) == [s.name for s in DBCS[bus].get_message_by_name(name).signals]
        jsonschema.validate(records[0], schema)
    assert sum(len(db.messages) for db in DBCS.values()) == len(sent) == len(
        [t for t in topics if t.startswith("/can/") and not t.endswith("/raw")])


def test_the_python_names_come_from_the_one_table():
    """Readers translate with the one lookup (vsis_hil.protocol.names.python_name), both ways, for
    every signal of the DBC files as cantools reads them."""
    assert dbc_field("SurfaceCmd", "de_cmd_rad") == "ElevatorCmd"
    assert python_field("SurfaceCmd", "ElevatorCmd") == "de_cmd_rad"
    assert python_field("SurfaceCmd", "Counter") == "counter"
    assert python_field("Heartbeat_PLANT", "NodeState") == "node_state"
    n = 0
    for db in DBCS.values():
        for m in db.messages:
            protected = any(a == "E2EDataID" and v.value for a, v in m.dbc.attributes.items())
            for s in m.signals:
                if protected and s.name in ("Crc", "Counter"):
                    continue
                py = python_name(m.name, s.name, s.unit or "")
                assert dbc_field(m.name, py) == s.name and python_field(m.name, s.name) == py
                n += 1
    assert n > 100
    with pytest.raises(KeyError, match="SurfaceCmd: no signal with the Python name 'elevator'"):
        dbc_field("SurfaceCmd", "elevator")
