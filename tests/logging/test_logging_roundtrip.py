"""MCAP round trip: frames, decoded signals, diagnostics, events and metadata, read back with the
plain ``mcap`` reader and with ours, over direct calls and over real python-can Notifiers."""

from __future__ import annotations

import json
import time

import can
import jsonschema
import pytest
import yaml
from mcap.reader import make_reader

from vsis_hil.mcaplog import (
    EPOCH,
    McapLog,
    McapLogger,
    iter_decoded,
    raw_frames,
    read_metadata,
    read_topics,
)
from vsis_hil.mcaplog.schemas import RAW_FRAME_SCHEMA, raw_frame_json

SENSOR_ID = 0x101
COMMAND_ID = 0x0A0


def decode(msg: can.Message):
    """Two made-up messages: enough to exercise the decoded path without the DBC."""
    if msg.arbitration_id == SENSOR_ID:
        return "SensorRates", {"q_rad_s": int.from_bytes(msg.data[0:2], "little", signed=True) * 1e-4,
                               "p_rad_s": int.from_bytes(msg.data[2:4], "little", signed=True) * 1e-4,
                               "alive": msg.data[4] & 0x0F}
    if msg.arbitration_id == COMMAND_ID:
        return "SurfaceCmd", {"delta_e_rad": int.from_bytes(msg.data[0:4], "little", signed=True) * 1e-6}
    return None


def sensor_frame(i: int, ts: float) -> can.Message:
    data = (i * 3).to_bytes(2, "little", signed=True) + (-i).to_bytes(2, "little", signed=True) \
        + bytes([i & 0x0F, 0, 0, 0])
    return can.Message(arbitration_id=SENSOR_ID, is_extended_id=False, data=data, timestamp=ts)


def command_frame(i: int, ts: float) -> can.Message:
    return can.Message(arbitration_id=COMMAND_ID, is_extended_id=False,
                       data=(i * 100 - 5000).to_bytes(4, "little", signed=True), timestamp=ts)


CONFIG = {"buses": {"fbw": {"interface": "virtual", "bitrate": 1000000}},
          "vss": {"cap": 0.9, "zeta_q": 0.5, "pch": True}, "rates_hz": [1000, 100]}


@pytest.fixture
def written(tmp_path):
    """A log of 200 sensor frames (bus fbw), 100 command frames plus 20 odd frames (bus sim),
    diagnostics, events, an FD frame and a remote frame; log times from a fake clock."""
    path = tmp_path / "run.mcap"
    t0 = 1_700_000_000_000_000_000
    ticks = iter(range(10**9))
    clock = lambda: t0 + next(ticks) * 1_000_000  # noqa: E731  one ms per record
    sent = {"fbw": [], "sim": []}
    with McapLogger(path, decoder=decode, config=CONFIG, clock=clock,
                    metadata={"scenario": {"name": "cap_step", "seed": 7}}) as lg:
        fbw, sim = lg.listener_for("fbw"), lg.listener_for("sim")
        for i in range(200):
            m = sensor_frame(i, 1000.0 + i * 1e-3)
            fbw.on_message_received(m)
            sent["fbw"].append(m)
            if i % 2 == 0:
                m = command_frame(i, 2000.0 + i * 1e-3)
                sim.on_message_received(m)
                sent["sim"].append(m)
            if i % 10 == 0:
                odd = can.Message(arbitration_id=0x1ABCDEF0 + i, is_extended_id=True,
                                  data=[1, 2, 3], timestamp=3000.0 + i)
                sim.on_message_received(odd)
                sent["sim"].append(odd)
            if i % 20 == 0:
                lg.log("/diag/controller", {"nu_rad_s2": [0.1 * i, -0.2, 0.0], "mode": "FULL",
                                            "pch_active": True, "step": i})
        lg.event("servo_elevator", "engaged", axis="pitch")
        lg.event("servo_elevator", "e2e_fault", message="SurfaceCmd", outcome="WRONG_CRC")
        fd = can.Message(arbitration_id=0x300, is_extended_id=False, is_fd=True,
                         bitrate_switch=True, data=bytes(range(64)), timestamp=4000.0)
        rtr = can.Message(arbitration_id=0x301, is_extended_id=False, is_remote_frame=True,
                          dlc=8, timestamp=4001.0, is_rx=False)
        fbw.on_message_received(fd)
        fbw.on_message_received(rtr)
        sent["fbw"] += [fd, rtr]
        stats = lg.stats
    return path, sent, stats, t0


def test_plain_mcap_reader_reads_every_topic_with_json_schemas(written):
    path, sent, _, _ = written
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        by_topic: dict[str, list] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert channel.message_encoding == "json"
            assert schema.encoding == "jsonschema"
            record = json.loads(message.data)
            # Foxglove and PlotJuggler rely on the records matching their schemas
            jsonschema.validate(record, json.loads(schema.data))
            by_topic.setdefault(channel.topic, []).append(record)
    assert summary.statistics.message_count == sum(len(v) for v in by_topic.values())
    assert len(by_topic["/can/fbw/raw"]) == 202
    assert len(by_topic["/can/fbw/SensorRates"]) == 200
    assert len(by_topic["/can/sim/raw"]) == 120
    assert len(by_topic["/can/sim/SurfaceCmd"]) == 100
    assert len(by_topic["/diag/controller"]) == 10
    assert [e["name"] for e in by_topic["/events/servo_elevator"]] == ["engaged", "e2e_fault"]
    # 20 extended frames, the FD and the remote frame are unknown to the decoder: one event per
    # frame id says so
    assert len(by_topic["/events/logger"]) == 22
    assert {e["name"] for e in by_topic["/events/logger"]} == {"undecodable_frame"}
    # every event once more as Foxglove's foxglove.Log (its Log panel reads nothing else), with
    # the event's log time, its node, a level and the fields in the text
    logs = by_topic["/log"]
    assert len(logs) == 22 + 2 and {r["file"] for r in logs} == {""}
    ours = [r for r in logs if r["name"] == "servo_elevator"]
    assert [(r["level"], r["message"]) for r in ours] == [
        (2, "engaged axis=pitch"), (3, "e2e_fault message=SurfaceCmd outcome=WRONG_CRC")]
    assert {r["level"] for r in logs if r["name"] == "logger"} == {3}
    first = by_topic["/can/fbw/SensorRates"][5]
    assert first == pytest.approx({"q_rad_s": 15e-4, "p_rad_s": -5e-4, "alive": 5}, abs=1e-12)


def test_our_reader_gives_the_same_records_as_the_plain_reader(written):
    path, _, _, _ = written
    with open(path, "rb") as f:
        plain = [(c.topic, m.log_time, m.sequence, json.loads(m.data))
                 for _, c, m in make_reader(f).iter_messages(log_time_order=False)]
    ours = [(m.topic, m.log_time_ns, m.sequence, m.data) for m in McapLog(path).messages()]
    assert McapLog(path).complete
    assert ours == plain


def test_raw_frames_come_back_as_the_messages_sent(written):
    path, sent, _, _ = written
    for bus in ("fbw", "sim"):
        back = raw_frames(path, bus)
        assert len(back) == len(sent[bus])
        for a, b in zip(sent[bus], back):
            assert b.equals(a, timestamp_delta=0.0, check_channel=False)
            assert b.channel == bus
            assert b.timestamp == a.timestamp  # exact: repr() of a float round-trips
    assert len(raw_frames(path)) == len(sent["fbw"]) + len(sent["sim"])


def test_decoded_records_and_log_times(written):
    path, _, _, t0 = written
    sensors = list(iter_decoded(path, "/can/fbw/"))
    assert [m.topic for m in sensors] == ["/can/fbw/SensorRates"] * 200
    assert [m.data["alive"] for m in sensors] == [i & 0x0F for i in range(200)]
    assert sensors[199].data["q_rad_s"] == pytest.approx(597e-4, abs=1e-12)
    # one clock reading per frame: raw and decoded share it, ticks are 1 ms apart
    times = [m.log_time_ns for m in McapLog(path).messages("/can/")]
    assert times == sorted(times)
    assert all((t - t0) % 1_000_000 == 0 for t in times)
    assert sensors[0].log_time_ns == sensors[0].publish_time_ns
    diag = list(iter_decoded(path, "/diag/"))
    assert diag[1].data == {"nu_rad_s2": [2.0, -0.2, 0.0], "mode": "FULL", "pch_active": True,
                            "step": 20}


def test_topics_summary(written):
    path, _, _, _ = written
    topics = read_topics(path)
    assert list(topics)[:2] == ["/can/fbw/raw", "/can/fbw/SensorRates"]
    assert topics["/can/fbw/raw"].schema_name == RAW_FRAME_SCHEMA["title"]
    assert topics["/can/fbw/SensorRates"].count == 200
    assert topics["/can/fbw/SensorRates"].schema["required"] == ["q_rad_s", "p_rad_s", "alive"]


def test_metadata_records(written):
    path, _, stats, _ = written
    meta = read_metadata(path)
    assert json.loads(meta["config"]["json"]) == CONFIG
    assert yaml.safe_load(meta["config"]["yaml"]) == CONFIG
    assert set(meta["versions"]) == {"python", "python-can", "cantools", "numpy", "mcap",
                                     "vsis-hil"}
    assert meta["versions"]["python-can"] == can.__version__
    for key, text in EPOCH.items():
        assert meta["epoch"][key] == text
    assert meta["scenario"] == {"name": "cap_step", "seed": "7"}
    assert meta["logger_stats"]["status"] == "ok"
    assert json.loads(meta["logger_stats"]["frames"]) == {"fbw": 202, "sim": 120}
    assert stats["undecodable_frames"] == {"fbw": 2, "sim": 20}


def test_raw_record_encoder_matches_json_dumps():
    m = can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b"\x00\xff\x10",
                    timestamp=1712345678.123456, is_rx=False)
    expected = {"id": 0x7FF, "is_extended": False, "dlc": 3, "data": "00ff10", "is_fd": False,
                "is_error_frame": False, "is_remote": False, "bitrate_switch": False,
                "is_rx": False, "timestamp_s": 1712345678.123456}
    assert json.loads(raw_frame_json(m)) == expected
    jsonschema.validate(expected, RAW_FRAME_SCHEMA)
    m.timestamp = float("nan")  # not JSON: written as null
    assert json.loads(raw_frame_json(m))["timestamp_s"] is None


def test_exception_in_with_block_still_finishes_the_file(tmp_path):
    path = tmp_path / "crash.mcap"
    with pytest.raises(ZeroDivisionError):
        with McapLogger(path) as lg:
            lg.log("/diag/x", {"a": 1.0})
            1 / 0
    log = McapLog(path)
    assert log.complete
    assert [m.data for m in log.messages()] == [{"a": 1.0}]
    assert log.metadata()["logger_stats"]["status"] == "exception: ZeroDivisionError: " \
                                                       "division by zero"


def test_notifier_threads_of_two_buses_log_concurrently(tmp_path, bus_interface, bus_channels):
    """The production path: one Notifier thread per bus, frames sent by other bus instances."""
    path = tmp_path / "buses.mcap"
    n = 300
    # bus_channels gives python-can keyword arguments per bus (or, in its older form, a channel)
    kwargs = {name: dict(ch) if isinstance(ch, dict) else {"interface": bus_interface,
                                                          "channel": ch}
              for name, ch in bus_channels.items()}
    buses = {name: can.Bus(**kw, receive_own_messages=False) for name, kw in kwargs.items()}
    senders = {name: can.Bus(**kw) for name, kw in kwargs.items()}
    notifiers = []
    try:
        with McapLogger(path, decoder=decode) as lg:
            notifiers = [can.Notifier(buses[name], [lg.listener_for(name)], timeout=0.05)
                         for name in buses]
            for i in range(n):
                senders["fbw"].send(sensor_frame(i, time.time()))
                senders["sim"].send(command_frame(i, time.time()))
                # at the bench's own pace (2 frames per ms): a burst overruns udp_multicast's socket
                # buffers on a loaded machine, which is the transport's loss, not the logger's
                time.sleep(0.001)
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline and sum(lg.stats["frames"].values()) < 2 * n:
                time.sleep(0.01)
            for nt in notifiers:
                nt.stop()
            notifiers = []
    finally:
        for nt in notifiers:
            nt.stop()
        for b in [*buses.values(), *senders.values()]:
            b.shutdown()
    rates = [m.data["q_rad_s"] for m in iter_decoded(path, "/can/fbw/")]
    cmds = [m.data["delta_e_rad"] for m in iter_decoded(path, "/can/sim/")]
    assert rates == pytest.approx([i * 3e-4 for i in range(n)], abs=1e-12)
    assert cmds == pytest.approx([(i * 100 - 5000) * 1e-6 for i in range(n)], abs=1e-12)
    assert len(raw_frames(path, "fbw")) == n and len(raw_frames(path, "sim")) == n


def _messages(path):
    return [(m.topic, m.log_time_ns, m.publish_time_ns, m.sequence, m.schema_name, m.data,
             {k: type(v).__name__ for k, v in m.data.items()}) for m in McapLog(path).messages()]


def test_log_rows_writes_what_log_writes_record_by_record(tmp_path):
    """The compiled engine logs its diagnostics a table at a time: every record, its time, sequence,
    schema and value types are those :meth:`McapLogger.log` writes for the same values one by one
    (non-finite values null, the integer fields integers), and the plain reader validates them."""
    import numpy as np

    rng = np.random.default_rng(1)
    names = ["alpha_rad", "state", "q_rad_s", "count"]
    table = rng.standard_normal((250, 4))
    table[:, 1] = rng.integers(0, 5, 250)
    table[:, 3] = np.arange(250)
    table[7, 0] = np.nan
    table[8, 2] = np.inf
    table[9, 0] = 1e-5
    times = 1_000_000_000 + np.arange(250) * 10_000_000
    with McapLogger(tmp_path / "one.mcap") as lg:
        for t, row in zip(times.tolist(), table.tolist()):
            lg.log("/diag/x", {"alpha_rad": row[0], "state": int(row[1]), "q_rad_s": row[2], "count": int(row[3])},
                   log_time_ns=t)
    with McapLogger(tmp_path / "rows.mcap") as lg:
        lg.log_rows("/diag/x", names, times[:100], table[:100], int_fields=("state", "count"))
        lg.log_rows("/diag/x", names, times[100:], table[100:], int_fields=("state", "count"))
        lg.log_rows("/diag/x", names, times[:0], table[:0])  # nothing to write
    one, rows = _messages(tmp_path / "one.mcap"), _messages(tmp_path / "rows.mcap")
    assert len(rows) == 250 and rows == one
    assert rows[7][5]["alpha_rad"] is None and rows[8][5]["q_rad_s"] is None and rows[9][5]["alpha_rad"] == 1e-5
    with open(tmp_path / "rows.mcap", "rb") as f:
        for schema, _, msg in make_reader(f).iter_messages():
            jsonschema.validate(json.loads(msg.data), json.loads(schema.data))


@pytest.mark.parametrize("call, key", [
    (dict(topic="/events/x"), "topic"),
    (dict(names=["a", "a"]), "names"),
    (dict(table=[[1.0, 2.0, 3.0]]), "table"),
    (dict(table=[["x", "y"]]), "table"),
    (dict(times_ns=[1.5]), "times_ns"),
    (dict(times_ns=[1, 2]), "times_ns"),
    (dict(times_ns=[-1]), "log_time_ns"),
    (dict(int_fields=("c",)), "int_fields"),
    (dict(table=[[1.5, 2.0]], int_fields=("a",)), "table"),
    (dict(table=[[float("nan"), 2.0]], int_fields=("a",)), "table"),
])
def test_log_rows_refuses_bad_tables_naming_the_argument_and_keeps_the_log(tmp_path, call, key):
    from vsis_hil.errors import ConfigError

    args = dict(topic="/diag/x", names=["a", "b"], times_ns=[5], table=[[1.0, 2.0]], int_fields=())
    args.update(call)
    with McapLogger(tmp_path / "x.mcap") as lg:
        lg.log("/diag/x", {"a": 0.5, "b": 1.0}, log_time_ns=1)
        with pytest.raises(ConfigError, match=key):
            lg.log_rows(args["topic"], args["names"], args["times_ns"], args["table"], int_fields=args["int_fields"])
    assert [m[5] for m in _messages(tmp_path / "x.mcap")] == [{"a": 0.5, "b": 1.0}]


def test_the_package_names_load_their_modules_on_use():
    """Every name ``vsis_hil.mcaplog`` exports resolves (from its module, on first use); another
    name is an AttributeError; the log writer's process loads the writer without the reader."""
    import subprocess
    import sys

    import vsis_hil.mcaplog as pkg

    for name in pkg.__all__:
        assert getattr(pkg, name) is not None, name
    assert set(pkg.__all__) <= set(dir(pkg))
    with pytest.raises(AttributeError, match="no_such_name"):
        pkg.no_such_name  # noqa: B018
    out = subprocess.run([sys.executable, "-c", "import sys, vsis_hil.mcaplog.recorder, vsis_hil.mcaplog.writer; "
                          "print('vsis_hil.mcaplog.reader' in sys.modules)"], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
