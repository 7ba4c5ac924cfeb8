"""``vsis-hil log info``: topics, counts, rates, duration, E2E faults, truncation."""

from __future__ import annotations

import json

import can
import pytest

from vsis_hil.cli import main
from vsis_hil.mcaplog import E2E_FAULT_EVENT, McapLogger

T0 = 1_750_000_000_000_000_000  # 2025-06-15T15:06:40Z


def decode(msg):
    # e2e_status as the codec reports it: 0 = OK, non-zero = the failed check
    return "SurfaceCmd", {"delta_e_rad": msg.data[0] * 1e-4, "e2e_status": msg.data[1]}


@pytest.fixture
def log_path(tmp_path):
    """10 s of a 100 Hz command stream with 3 WRONG_CRC statuses, 2 E2E fault events and one
    other event, on a fake clock."""
    path = tmp_path / "info.mcap"
    now = [T0]
    with McapLogger(path, decoder=decode, clock=lambda: now[0]) as lg:
        fbw = lg.listener_for("fbw")
        for i in range(1001):
            now[0] = T0 + i * 10_000_000
            status = 2 if i in (10, 500, 900) else 0
            fbw.on_message_received(can.Message(arbitration_id=0xA0, is_extended_id=False,
                                                data=[i % 200, status]))
            if i % 100 == 0:
                lg.log("/diag/controller", {"nu": 0.0})
        lg.event("servo_elevator", E2E_FAULT_EVENT, message="SurfaceCmd", outcome="WRONG_CRC")
        lg.event("servo_elevator", E2E_FAULT_EVENT, message="SurfaceCmd", outcome="WRONG_CRC")
        lg.event("controller", "engaged")
    return path


def test_info_json(log_path, capsys):
    assert main(["log", "info", str(log_path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["truncated"] is False
    assert info["file_bytes"] == info["recovered_bytes"] == log_path.stat().st_size
    assert info["start_time_ns"] == T0 and info["end_time_ns"] == T0 + 10 * 10**9
    assert info["start_time"] == "2025-06-15T15:06:40.000000Z"
    assert info["duration_s"] == pytest.approx(10.0, abs=1e-9)
    topics = {t["topic"]: t for t in info["topics"]}
    assert list(topics) == ["/can/fbw/raw", "/can/fbw/SurfaceCmd", "/diag/controller",
                            "/events/servo_elevator", "/log", "/events/controller"]
    assert topics["/log"]["count"] == 3 and topics["/log"]["schema"] == "foxglove.Log"
    assert topics["/can/fbw/raw"]["count"] == 1001
    assert topics["/can/fbw/raw"]["rate_hz"] == pytest.approx(100.0, rel=1e-12)
    assert topics["/diag/controller"]["count"] == 11
    assert topics["/diag/controller"]["rate_hz"] == pytest.approx(1.0, rel=1e-12)
    assert topics["/events/controller"]["rate_hz"] is None  # one record has no rate
    assert info["messages"] == 1001 * 2 + 11 + 3 + 3
    assert info["e2e_faults"] == {"total": 5, "faults": [
        {"topic": "/events/servo_elevator", "kind": "event", "name": "e2e_fault",
         "message": "SurfaceCmd", "outcome": "WRONG_CRC", "count": 2},
        {"topic": "/can/fbw/SurfaceCmd", "kind": "e2e_status", "name": "e2e_status",
         "message": "SurfaceCmd", "outcome": "2", "count": 3},
    ]}
    assert info["logger_stats"]["frames"] == {"fbw": 1001}
    assert {"epoch", "versions", "logger_stats"} <= set(info["metadata"])


def test_info_text(log_path, capsys):
    assert main(["log", "info", str(log_path)]) == 0
    out = capsys.readouterr().out
    assert "status:    complete" in out
    assert "duration:  10.000 s" in out
    assert "messages:  2019" in out
    assert "undecodable frames: 0" in out
    lines = out.splitlines()
    raw = next(line for line in lines if line.startswith("/can/fbw/raw "))
    assert raw.split() == ["/can/fbw/raw", "vsis_hil.CanFrame", "1001", "100.00", "0.000", "10.000"]
    assert "E2E faults: 5" in out
    fault = next(line for line in lines if line.startswith("/events/servo_elevator ")
                 and "WRONG_CRC" in line)
    assert fault.split() == ["/events/servo_elevator", "e2e_fault", "SurfaceCmd", "WRONG_CRC",
                             "2"]


def test_info_on_a_log_without_faults(tmp_path, capsys):
    path = tmp_path / "clean.mcap"
    with McapLogger(path) as lg:
        lg.event("controller", "engaged")
    assert main(["log", "info", str(path)]) == 0
    assert "E2E faults: none" in capsys.readouterr().out


def test_info_errors_are_one_line(tmp_path, capsys):
    bad = tmp_path / "notes.txt"
    bad.write_text("hello")
    assert main(["log", "info", str(bad)]) == 1
    assert capsys.readouterr().err == f"error: {bad}: not an MCAP file (bad magic b'hello')\n"
    assert main(["log", "info", str(tmp_path / "missing.mcap")]) == 1
    assert capsys.readouterr().err.startswith("error: ")


def _no_record_walk(monkeypatch):
    """Make reading every record fail: what is left must come from the summary section."""
    from vsis_hil.mcaplog import info as info_mod

    def walk(self, *a, **k):
        raise AssertionError("log info read every record of a complete file")
    monkeypatch.setattr(info_mod.McapLog, "records", walk)


def _no_message_read(monkeypatch):
    """Make reading any message record fail, also through the mcap package's reader."""
    from mcap.reader import SeekingReader

    _no_record_walk(monkeypatch)

    def read(self, *a, **k):
        raise AssertionError("log info read message records of a complete file")
    monkeypatch.setattr(SeekingReader, "iter_messages", read)


def test_a_complete_log_is_answered_from_its_summary(log_path, monkeypatch):
    """The summary (counts, rates, first/last times per topic, E2E faults, metadata) comes from the
    summary section, the indexes and the logger's own counts at close, without reading one message
    record, and equals what reading every record gives."""
    from vsis_hil.mcaplog.info import summarize

    full = summarize(log_path, full=True)
    assert full["logger_stats"]["e2e_faults"] == full["e2e_faults"]["faults"]
    _no_message_read(monkeypatch)
    assert summarize(log_path) == full
    assert full["e2e_faults"]["total"] == 5


def test_an_e2e_event_logged_as_a_plain_record_is_counted_at_write_time(tmp_path, monkeypatch):
    from vsis_hil.mcaplog.info import summarize

    path = tmp_path / "plain_event.mcap"
    with McapLogger(path) as lg:
        lg.log("/events/servo_aileron", {"name": E2E_FAULT_EVENT, "message": "SurfaceCmd", "outcome": "LOST"})
        lg.log("/events/servo_aileron", {"name": "e2e_recovered", "message": "SurfaceCmd", "outcome": "OK"})
    full = summarize(path, full=True)
    _no_message_read(monkeypatch)
    assert summarize(path) == full
    assert [(f["name"], f["outcome"], f["count"]) for f in full["e2e_faults"]["faults"]] == [
        ("e2e_fault", "LOST", 1), ("e2e_recovered", "OK", 1)]  # every event named e2e* counts


def test_a_log_without_the_loggers_fault_counts_reads_its_events(tmp_path, monkeypatch):
    """A complete file whose ``logger_stats`` has no E2E counts (another writer, an older logger)
    has its event records read for them."""
    from mcap.writer import Writer

    from vsis_hil.mcaplog.info import summarize
    from vsis_hil.mcaplog.schemas import EVENT_SCHEMA, canonical_schema

    path = tmp_path / "plain.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("vsis_hil.Event", "jsonschema", canonical_schema(EVENT_SCHEMA))
        cid = w.register_channel("/events/servo", "json", sid)
        for i, outcome in enumerate(("LOST", "LOST", "REPEATED")):
            w.add_message(cid, T0 + i, json.dumps({"name": E2E_FAULT_EVENT, "message": "SurfaceCmd",
                                                   "outcome": outcome}).encode(), T0 + i)
        w.add_metadata("logger_stats", {"status": "ok"})
        w.finish()
    full = summarize(path, full=True)
    _no_record_walk(monkeypatch)
    fast = summarize(path)
    assert fast == full
    assert [(f["outcome"], f["count"]) for f in fast["e2e_faults"]["faults"]] == [("LOST", 2), ("REPEATED", 1)]


def test_a_bench_log_is_answered_from_its_summary(tmp_path, monkeypatch):
    """A bench log with many chunks (0.25 s each), frames of both buses, events and diagnostics."""
    from vsis_hil.bench.run import run_bench
    from vsis_hil.config import load_config
    from vsis_hil.mcaplog.info import summarize

    res = run_bench(load_config(overrides={"scenario": {"duration_s": 2.0}, "deployment": {"mode": "offline"},
                                           "logging": {"chunk_seconds": 0.25}}), tmp_path / "run", figures=False)
    full = summarize(res.mcap_path, full=True)
    assert full["messages"] > 10_000 and len(full["topics"]) > 20
    # times in s are the nanosecond counts' decimals, not float noise (59.982, not 59.982000000000006)
    for t in full["topics"]:
        assert t["first_s"] == round(t["first_s"], 9) and t["last_s"] == round(t["last_s"], 9), t
    _no_message_read(monkeypatch)
    assert summarize(res.mcap_path) == full
