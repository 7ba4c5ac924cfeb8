"""Schema refusal, undecodable frames, and the logger's argument checks."""

from __future__ import annotations

import time

import can
import pytest

from vsis_hil.errors import ConfigError
from vsis_hil.mcaplog import (
    LoggerClosedError,
    McapLog,
    McapLogger,
    SchemaConflictError,
    decoded_schema,
    iter_decoded,
    raw_frames,
)


def frame(i: int, arbitration_id: int = 0x100) -> can.Message:
    return can.Message(arbitration_id=arbitration_id, is_extended_id=False, data=[i & 0xFF, 1])


def test_diag_record_with_other_fields_is_refused(tmp_path):
    with McapLogger(tmp_path / "a.mcap") as lg:
        lg.log("/diag/ctrl", {"nu": 1.0, "nu_h": 0.0})
        with pytest.raises(SchemaConflictError,
                           match=r"^topic /diag/ctrl: schema change refused; expected the fields "
                                 r"of schema 'diag\.ctrl', got fields not in the schema: mode; "
                                 r"required fields missing: nu_h$"):
            lg.log("/diag/ctrl", {"nu": 1.0, "mode": 2})
        lg.log("/diag/ctrl", {"nu": 2.0, "nu_h": 0.5})  # the topic keeps working
    assert [m.data["nu"] for m in iter_decoded(tmp_path / "a.mcap", "/diag/")] == [1.0, 2.0]


def test_explicit_schema_change_is_refused(tmp_path):
    one = {"title": "Loop", "type": "object", "properties": {"jitter_s": {"type": "number"}}}
    two = {"title": "Loop", "type": "object", "properties": {"jitter_us": {"type": "number"}}}
    with McapLogger(tmp_path / "b.mcap") as lg:
        lg.log("/diag/loop", {"jitter_s": 1e-4}, schema=one)
        lg.log("/diag/loop", {"jitter_s": 2e-4}, schema=one)  # same schema: fine
        with pytest.raises(SchemaConflictError, match=r"^topic /diag/loop: schema change refused; "
                                                      r"registered .*jitter_s.*got .*jitter_us"):
            lg.log("/diag/loop", {"jitter_us": 100.0}, schema=two)
        with pytest.raises(SchemaConflictError, match="not the event schema"):
            lg.log("/events/loop", {"name": "x"})
            lg.event("loop", "overrun")


def test_decoded_message_changing_its_signals_is_refused_after_the_raw_frame(tmp_path):
    def decoder(msg):
        return ("Status", {"a": 1.0} if msg.data[0] == 0 else {"a": 1.0, "b": 2.0})

    path = tmp_path / "c.mcap"
    with McapLogger(path, decoder=decoder) as lg:
        lg.on_message_received(frame(0))
        with pytest.raises(SchemaConflictError, match=r"^topic /can/can/Status: schema change "
                                                      r"refused.*fields not in the schema: b$"):
            lg.on_message_received(frame(1))
    assert len(raw_frames(path)) == 2
    assert [m.data for m in iter_decoded(path, "/can/")] == [{"a": 1.0}]


def test_schemas_callable_admits_multiplexed_messages(tmp_path):
    """A multiplexed message carries different signals per mux value: its schema comes from the
    message definition, with only the common signals required."""
    def decoder(msg):
        mux = msg.data[0]
        return ("Settings", {"mux": mux, "cap": 0.9} if mux == 0 else {"mux": mux, "zeta_q": 0.5})

    def schemas(name):
        assert name == "Settings"
        return decoded_schema(name, ["mux", "cap", "zeta_q"], required=["mux"],
                              units={"cap": "1/(g s^2)"})

    path = tmp_path / "d.mcap"
    with McapLogger(path, decoder=decoder, schemas=schemas) as lg:
        for i in range(4):
            lg.on_message_received(frame(i % 2))
        with pytest.raises(SchemaConflictError, match="required fields missing: mux"):
            lg.log_frame("can", frame(0), lambda m: ("Settings", {"cap": 1.0}))
    records = [m.data for m in iter_decoded(path, "/can/")]
    assert records == [{"mux": 0, "cap": 0.9}, {"mux": 1, "zeta_q": 0.5}] * 2
    schema = McapLog(path).topics()["/can/can/Settings"].schema
    assert schema["properties"]["cap"]["description"] == "unit: 1/(g s^2)"


def test_decoder_failures_are_counted_and_raw_frames_kept(tmp_path):
    def decoder(msg):
        if msg.arbitration_id == 0x100:
            return "Good", {"x": float(msg.data[0])}
        if msg.arbitration_id == 0x200:
            raise ValueError("signal out of range")
        return None

    path = tmp_path / "e.mcap"
    with McapLogger(path, decoder=decoder) as lg:
        bus = lg.listener_for("fbw")
        for i in range(30):
            bus.on_message_received(frame(i, (0x100, 0x200, 0x300)[i % 3]))
        stats = lg.stats
    assert stats["undecodable_frames"] == {"fbw": 20}
    assert stats["decoder_errors"] == 10
    assert stats["frames"] == {"fbw": 30}
    assert len(raw_frames(path, "fbw")) == 30
    assert [m.data["x"] for m in iter_decoded(path, "/can/fbw/")] == [float(i) for i in
                                                                      range(0, 30, 3)]
    reasons = {m.data["id"]: m.data["reason"] for m in iter_decoded(path, "/events/logger")}
    assert reasons == {0x200: "ValueError: signal out of range", 0x300: "decoder returned None"}


def test_decoded_values_become_plain_numbers(tmp_path):
    np = pytest.importorskip("numpy")

    class Choice:  # like cantools' NamedSignalValue
        def __init__(self, value, name):
            self.value, self.name = value, name

    path = tmp_path / "f.mcap"
    signals = {"flag": True, "n": np.int16(-3), "x": np.float32(0.5), "mode": Choice(2, "FULL"),
               "bad": float("nan")}
    with McapLogger(path, decoder=lambda m: ("M", signals)) as lg:
        lg.on_message_received(frame(0))
        with pytest.raises(SchemaConflictError, match="decoded signals must be numbers"):
            lg.log_frame("can", frame(1), lambda m: ("M", {**signals, "flag": "yes"}))
    assert [m.data for m in iter_decoded(path, "/can/")] == [
        {"flag": 1, "n": -3, "x": 0.5, "mode": 2, "bad": None}]
    assert len(raw_frames(path)) == 2


def test_closed_logger_refuses_records(tmp_path):
    lg = McapLogger(tmp_path / "g.mcap")
    lg.close()
    lg.close()  # idempotent
    with pytest.raises(LoggerClosedError, match="is closed"):
        lg.log("/diag/x", {"a": 1})
    with pytest.raises(LoggerClosedError, match="after the logger of .* was closed"):
        lg.on_message_received(frame(0))


@pytest.mark.parametrize("kwargs, message", [
    ({"chunk_seconds": 0}, "chunk_seconds: expected > 0, got 0"),
    ({"chunk_bytes": -1}, "chunk_bytes: expected an integer > 0, got -1"),
    ({"compression": "gzip"}, "compression: expected one of 'zstd', 'lz4', 'none', got 'gzip'"),
    ({"clock": lambda: 1.5}, "clock: expected a callable returning integer nanoseconds, "
                             "got float 1.5"),
    ({"bus": "fbw/1"}, "bus: expected a non-empty name without '/' or surrounding blanks, "
                       "got 'fbw/1'"),
])
def test_bad_arguments(tmp_path, kwargs, message):
    with pytest.raises(ConfigError) as err:
        McapLogger(tmp_path / "h.mcap", **kwargs)
    assert str(err.value) == message


def test_bad_topic_and_log_time(tmp_path):
    with McapLogger(tmp_path / "i.mcap") as lg:
        with pytest.raises(ConfigError, match=r"^topic: expected a topic like '/diag/<node>', "
                                              r"got 'diag'$"):
            lg.log("diag", {"a": 1})
        with pytest.raises(ConfigError, match=r"^log_time_ns: expected integer nanoseconds >= 0, "
                                              r"got 1\.5$"):
            lg.log("/diag/a", {"a": 1}, log_time_ns=1.5)
        with pytest.raises(ConfigError, match="^bus: expected a non-empty name"):
            lg.listener_for("")


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_schema_conflict_in_a_notifier_thread_is_not_swallowed(tmp_path):
    def decoder(msg):
        return ("Status", {"a": 1.0} if msg.data[0] == 0 else {"b": 2.0})

    rx = can.Bus(interface="virtual", channel="t_conflict", receive_own_messages=False)
    tx = can.Bus(interface="virtual", channel="t_conflict")
    try:
        with McapLogger(tmp_path / "j.mcap", decoder=decoder) as lg:
            notifier = can.Notifier(rx, [lg.listener_for("fbw")], timeout=0.05)
            try:
                tx.send(frame(0))
                tx.send(frame(1))
                deadline = time.monotonic() + 5.0
                while notifier.exception is None and time.monotonic() < deadline:
                    time.sleep(0.01)
            finally:
                notifier.stop()
        assert isinstance(notifier.exception, SchemaConflictError)
        assert "topic /can/fbw/Status: schema change refused" in str(notifier.exception)
    finally:
        rx.shutdown()
        tx.shutdown()
    assert len(raw_frames(tmp_path / "j.mcap", "fbw")) == 2
