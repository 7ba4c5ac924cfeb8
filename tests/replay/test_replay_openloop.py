"""sensors and commands modes against recorded bench runs.

A bench run recorded with this code base, replayed open loop into the live node logics, must
reproduce the recorded outputs to within the DBC quantisation (one count): the control law, the
servo models and the plant are deterministic given their inputs.
"""

from __future__ import annotations

import json

import can
import pytest

from vsis_hil.bench.run import run_bench
from vsis_hil.cli import main
from vsis_hil.config import load_config
from vsis_hil.replay.export import write_frames
from vsis_hil.replay.frames import Recording
from vsis_hil.replay.inputs import load_recording
from vsis_hil.replay.openloop import emit_ticks, replay_commands, replay_sensors

DURATION_S = 3.0  # the default engage sequence engages at 2 s: the last second is closed loop


def _run(tmp_path_factory, mode, placement="executive"):
    cfg = load_config(None, overrides={"scenario": {"duration_s": DURATION_S},
                                       "deployment": {"mode": mode, "placement": placement}})
    out = tmp_path_factory.mktemp(f"bench_{mode}")
    return run_bench(cfg, out, figures=False).mcap_path


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory):
    # the default lock-step (routed in-process): no Clock frames, each frame at its send tick's
    # log time, which gives the replay its ticks
    return _run(tmp_path_factory, "lockstep")


@pytest.fixture(scope="module")
def offline_run(tmp_path_factory):
    return _run(tmp_path_factory, "offline")


@pytest.fixture(scope="module")
def lockstep_first_second(lockstep_run):
    frames = load_recording(lockstep_run).frames
    return [m for m in frames if m.timestamp - frames[0].timestamp <= 1.0]


def _assert_reproduced(result, n_expected):
    assert result["within_quantisation"], result["signals"]
    for key, v in result["signals"].items():
        assert v["samples"] >= n_expected, key
        assert v["max_error_counts"] <= 1.0 + 1e-9, key  # one DBC count, as compare() allows


@pytest.mark.slow  # replays of a lock-step bench run (about 6 s each)
def test_sensors_replay_of_a_lockstep_run_reproduces_the_commands(lockstep_run, tmp_path):
    rec = load_recording(lockstep_run)
    result = replay_sensors(rec, plot=tmp_path / "cmp.png")
    assert result["tick_source"] == "time"
    assert result["live_nodes"] == ["controller"]
    _assert_reproduced(result, int(DURATION_S * 1000))
    assert "sim.SensorRates" in result["fed_messages"] and "fbw.Stick" in result["fed_messages"]
    assert "fbw.SurfaceCmd" not in result["fed_messages"]
    assert (tmp_path / "cmp.png").stat().st_size > 10_000


@pytest.mark.slow  # replays of a lock-step bench run (about 6 s each)
def test_sensors_replay_from_an_exported_candump_log(lockstep_run, tmp_path):
    """The same run as a candump log (no configuration inside: the shipped default, which the
    run used): its microsecond times still give every frame its tick."""
    rec = load_recording(lockstep_run)
    log = tmp_path / "run.log"
    write_frames(rec.frames, log, "candump")
    result = replay_sensors(load_recording(log))
    assert result["config"] == "shipped default"
    _assert_reproduced(result, int(DURATION_S * 1000))


def test_commands_replay_of_an_offline_run_reproduces_servos_and_plant(offline_run):
    result = replay_commands(load_recording(offline_run))
    assert result["tick_source"] == "t0"
    assert result["live_nodes"] == ["servo", "plant"]
    _assert_reproduced(result, int(DURATION_S * 1000) // 5)
    assert "fbw.SurfaceCmd" in result["fed_messages"]
    assert not any(m.endswith("ServoStatus") for m in result["fed_messages"])


def test_a_changed_sensor_value_shows_as_a_difference(offline_run):
    """One SensorRates frame with q off by 0.05 rad/s at 2.5 s (engaged) changes the commands."""
    rec = load_recording(offline_run)
    from vsis_hil.protocol import load_protocol

    codec = load_protocol().message("SensorRates")
    t_first = rec.frames[0].timestamp
    i = next(i for i, m in enumerate(rec.frames) if m.channel == "sim" and m.arbitration_id == 0x100
             and m.timestamp - t_first >= 2.5)
    m = rec.frames[i]
    v = codec.decode(m.data)
    v["q_rad_s"] += 0.05
    data = codec.encode(v, codec.counter_of(m.data))
    frames = list(rec.frames)
    frames[i] = can.Message(timestamp=m.timestamp, arbitration_id=m.arbitration_id, data=data,
                            channel="sim", is_extended_id=False)
    result = replay_sensors(Recording(rec.path, rec.format, frames))
    assert not result["within_quantisation"]
    assert result["signals"]["SurfaceCmd.de_cmd_rad"]["max_error_counts"] > 10


def test_emit_ticks_from_clock_frames(protocol):
    clock = protocol.message("Clock", "fbw")

    def frame(frame_id, data):
        return can.Message(arbitration_id=frame_id, data=data, channel="fbw", is_extended_id=False)

    frames = [frame(0x702, b"\x00\x10"),  # start-up heartbeat before the first clock frame
              frame(0x10, clock.encode({"tick": 0})), frame(0x40, bytes(8)),
              frame(0x10, clock.encode({"tick": 1})), frame(0x40, bytes(8)),
              frame(0x10, clock.encode({"tick": 0xFFFFFFFF}))]  # the clock's stop frame
    ticks, source = emit_ticks(frames, protocol, 0.001)
    assert source == "clock"
    assert ticks.tolist() == [-1, 0, 0, 1, 1, 1]


@pytest.mark.parametrize("t0_ns", [1798121348250954600, 1798121346679349500, 1798121342112534500])
def test_emit_ticks_from_microsecond_times_of_a_tick_exact_log(protocol, t0_ns):
    """A lock-step log's frames sit at t0 + k ms exactly (integer ns); a candump or ASC export keeps
    their times to the microsecond, which moves a difference of two times by up to about 1 us.
    Each frame still gets its own tick (with a margin of a thousandth of a tick, about one run in
    six had frames a tick early)."""
    n = 3000
    frames = [can.Message(arbitration_id=0x40, data=bytes(8), channel="fbw", is_extended_id=False,
                          timestamp=float(f"{(t0_ns + k * 1_000_000) * 1e-9:.6f}")) for k in range(n)]
    ticks, source = emit_ticks(frames, protocol, 0.001)
    assert source == "time"
    assert ticks.tolist() == list(range(n))


def test_cli_sensors_json_and_plot(offline_run, tmp_path, capsys):
    png = tmp_path / "s.png"
    assert main(["replay", "sensors", str(offline_run), "--open-loop", "--plot", str(png), "--end", "1.0",
                 "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["within_quantisation"] is True
    assert data["ticks"] == [0, 1000]
    assert data["signals"]["SurfaceCmd.de_cmd_rad"]["samples"] == 1001  # window ends inclusive
    assert png.exists()


@pytest.mark.parametrize("fmt", ["candump", "asc", "blf", "trc", "csv", "mat"])
def test_bench_run_exported_and_read_back_is_the_same_frame_sequence(lockstep_first_second,
                                                                     tmp_path, fmt):
    """The first second of a lock-step bench run (clock, acknowledgements, every node's frames)
    through each export format."""
    from tests.helpers.replay import frame_keys
    from vsis_hil.replay.export import EXPORT_FORMATS

    frames = lockstep_first_second
    out = tmp_path / f"run{EXPORT_FORMATS[fmt]}"
    write_frames(frames, out, fmt)
    back = load_recording(out / "index.yaml" if fmt == "csv" else out).frames
    assert frame_keys(back) == frame_keys(frames)


def test_frames_of_unknown_ids_are_counted_and_named(offline_run, capsys):
    """A frame whose id no DBC message of its bus has is not replayed: counted per bus and id in
    the result and named in a warning (it was dropped without a word)."""
    rec = load_recording(offline_run)
    frames = list(rec.frames)
    t = frames[10].timestamp
    frames[10:10] = [can.Message(timestamp=t, arbitration_id=0x5A5, data=b"\x01\x02", channel="fbw",
                                 is_extended_id=False) for _ in range(3)]
    result = replay_sensors(Recording(rec.path, rec.format, frames))
    assert result["unknown_ids"] == {"fbw 0x5A5": 3}
    err = capsys.readouterr().err
    assert "3 frames of ids no DBC message has, not replayed: fbw 0x5A5 (3)" in err, err
    assert result["within_quantisation"]  # the rest replays as before
