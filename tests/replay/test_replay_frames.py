"""frames mode: the recording's frames onto python-can buses, in order, on an absolute schedule."""

from __future__ import annotations

import json

import can
import numpy as np
import pytest

from tests.helpers.replay import frame_keys
from vsis_hil.cli import main
from vsis_hil.errors import BusError, ConfigError
from vsis_hil.replay.inputs import load_recording
from vsis_hil.replay.player import replay_frames
from vsis_hil.replay.timing import TimingOptions, run_schedule, schedule


def drain(rx):
    """Everything the receivers got, with channel set to the bus name."""
    out = []
    for name, bus in rx.items():
        while (m := bus.recv(0)) is not None:
            m.channel = name
            out.append(m)
    return out


def per_bus(keys):
    return {b: [k for k in keys if k[0] == b] for b in ("fbw", "sim")}


@pytest.mark.parametrize("fmt", ["candump", "blf", "mcap", "csv"])
def test_afap_replay_reproduces_the_frame_sequence(fmt, synth_files, synth_frames, virtual_buses):
    tx, rx = virtual_buses
    rec = load_recording(synth_files[fmt])
    report = replay_frames(rec.frames, tx, afap=True)
    assert report.frames == len(synth_frames)
    assert report.frames_per_bus == {"fbw": sum(m.channel == "fbw" for m in synth_frames),
                                     "sim": sum(m.channel == "sim" for m in synth_frames)}
    # each bus delivers in order; the two buses are separate queues
    assert per_bus(frame_keys(drain(rx))) == per_bus(frame_keys(synth_frames))


def test_real_time_replay_keeps_order_and_timing_loosely(synth_files, synth_frames, virtual_buses):
    """Real time on a shared test host: order exact, duration within 20 % (the strict timing
    figures are tools/bench_replay.py's)."""
    tx, rx = virtual_buses
    rec = load_recording(synth_files["candump"])
    report = replay_frames(rec.frames, tx, TimingOptions(end_s=0.1))
    sent = [m for m in synth_frames if m.timestamp - synth_frames[0].timestamp <= 0.1]
    assert per_bus(frame_keys(drain(rx))) == per_bus(frame_keys(sent))
    assert report.error_s.shape == (len(sent),)
    assert report.wall_duration_s == pytest.approx(0.1, rel=0.2)
    assert np.all(report.error_s >= 0)


def test_window_speed_and_loop(synth_frames):
    t = [m.timestamp for m in synth_frames]
    rel = np.asarray(t) - t[0]
    idx, off = schedule(t, TimingOptions(start_s=0.1, end_s=0.2, speed=2.0, loop=3))
    window = np.flatnonzero((rel >= 0.1) & (rel <= 0.2))
    assert np.array_equal(idx, np.tile(window, 3))
    n = window.size
    base = (rel[window] - rel[window[0]]) / 2.0
    np.testing.assert_allclose(off[:n], base)
    period = off[n] - off[0]
    gaps = np.diff(rel[window])
    assert period == pytest.approx((rel[window[-1]] - rel[window[0]] + np.median(gaps[gaps > 0])) / 2)
    np.testing.assert_allclose(off[2 * n:], base + 2 * period)


def test_empty_window_sends_nothing(synth_frames, virtual_buses):
    tx, rx = virtual_buses
    report = replay_frames(synth_frames, tx, start_s=50.0)
    assert report.frames == 0 and drain(rx) == []


def test_schedule_is_absolute_a_late_frame_does_not_delay_the_next():
    """A send that overruns by 5 ms makes later frames late only until the schedule is caught
    up; frames after that are on time again (no accumulated drift)."""
    now = [0.0]

    def clock():
        now[0] += 1e-6  # every look at the clock costs a microsecond
        return now[0]

    def sleep(s):
        now[0] += s

    def send(j):
        if j == 10:
            now[0] += 5e-3

    offsets = np.arange(100) * 1e-3
    rep = run_schedule(offsets, send, TimingOptions(spin_s=0.0, lead_s=0.0), clock=clock, sleep=sleep)
    err = rep.error_s
    assert err[10] > 4.9e-3
    assert np.all(err[11:15] > 0) and err[16:].max() < 1e-5
    assert rep.wall_duration_s == pytest.approx(0.099, abs=1e-4)


def test_missing_bus_is_refused_before_anything_is_sent(synth_frames, virtual_buses):
    tx, rx = virtual_buses
    with pytest.raises(ConfigError, match=r"expected an open bus for sim \(the recording has "
                                          r"frames on it\), have fbw"):
        replay_frames(synth_frames, {"fbw": tx["fbw"]}, afap=True)
    assert drain(rx) == []


def test_a_refused_frame_names_bus_and_frame(synth_frames, virtual_buses):
    tx, _ = virtual_buses
    tx["sim"].shutdown()
    with pytest.raises(BusError, match=r"bus 'sim' refused frame \d+ of the recording \(id 0x"):
        replay_frames(synth_frames, tx, afap=True)


@pytest.mark.parametrize("bad, text", [
    (dict(speed=0.0), "speed: expected > 0, got 0.0"),
    (dict(loop=0), "loop: expected >= 1, got 0"),
    (dict(start_s=2.0, end_s=1.0), "end_s: expected >= start_s (2 s), got 1"),
])
def test_bad_timing_options(bad, text):
    with pytest.raises(ConfigError) as err:
        TimingOptions(**bad)
    assert str(err.value) == text


def test_cli_frames_onto_virtual_buses(synth_files, synth_frames, virtual_buses, capsys):
    tx, rx = virtual_buses
    code = main(["replay", "frames", synth_files["asc"], "--afap", "-i", "virtual", "-c",
                 f"{tx['fbw'].channel_id},{tx['sim'].channel_id}", "--json"])
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    assert data["timing"]["frames"] == len(synth_frames)
    assert data["recording"]["channels"] == {"0": "fbw", "1": "sim"}
    assert per_bus(frame_keys(drain(rx))) == per_bus(frame_keys(synth_frames))


def test_cli_bad_file_sends_nothing(tmp_path, synth_files, virtual_buses, capsys):
    """A recording with a bad last line is refused whole: not one frame goes out."""
    tx, rx = virtual_buses
    lines = open(synth_files["candump"]).read().splitlines()
    bad = tmp_path / "bad.log"
    bad.write_text("\n".join(lines + ["(1.5) fbw 040#0011223"]) + "\n")
    code = main(["replay", "frames", str(bad), "--afap", "-i", "virtual", "-c",
                 f"{tx['fbw'].channel_id},{tx['sim'].channel_id}"])
    assert code == 1
    assert capsys.readouterr().err.strip() == (
        f"error: {bad} line {len(lines) + 1}: not a candump frame: '(1.5) fbw 040#0011223'")
    assert drain(rx) == []


def test_cli_skip_messages(virtual_buses, tmp_path, protocol, capsys):
    """--skip leaves a message out, e.g. the clock frames of a lock-step log."""
    from vsis_hil.replay.export import write_frames
    from vsis_hil.replay.synth import scripted_frames

    tx, rx = virtual_buses
    clock = protocol.message("Clock", "fbw")
    frames = scripted_frames(0.01, protocol=protocol)
    frames.insert(0, can.Message(timestamp=frames[0].timestamp, arbitration_id=0x10,
                                 data=clock.encode({"tick": 0}), channel="fbw", is_extended_id=False))
    log = tmp_path / "ls.log"
    write_frames(frames, log, "candump", protocol)
    code = main(["replay", "frames", str(log), "--afap", "--skip", "Clock", "-i", "virtual", "-c",
                 f"{tx['fbw'].channel_id},{tx['sim'].channel_id}"])
    assert code == 0
    got = drain(rx)
    assert len(got) == len(frames) - 1 and all(m.arbitration_id != 0x10 for m in got)
    assert main(["replay", "frames", str(log), "--skip", "Clok"]) == 1
    assert capsys.readouterr().err.strip().endswith("--skip: expected DBC message names, got 'Clok'")
