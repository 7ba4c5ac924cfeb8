"""Synthetic flight recordings: the scripted task, noise, and ``vsis-hil replay synth``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.helpers.replay import frame_keys
from vsis_hil.cli import main
from vsis_hil.errors import ConfigError
from vsis_hil.replay.frames import decode_frames
from vsis_hil.replay.inputs import load_recording
from vsis_hil.replay.synth import SYNTH_FORMATS, noisy_copy, scripted_frames


def test_scripted_frames_follow_the_dbc_cycle_times(protocol):
    frames = scripted_frames(1.0, protocol=protocol, noise=0.0)
    series = decode_frames(frames, protocol)
    for (bus, name), s in series.items():
        codec = protocol.message(name, bus)
        assert len(s.time_s) == 1000 // codec.cycle_time_ms, name
    assert not any(name in ("Clock", "ClockAck", "VssSetting") for _, name in series)
    t = np.array([m.timestamp for m in frames])
    assert np.all(np.diff(t) >= 0)


def test_the_task_climbs_and_descends_at_1000_ft_min(protocol):
    """The scripted rate of climb switches between +-1000 ft/min (5.08 m/s) every 10 s."""
    frames = scripted_frames(20.0, protocol=protocol, noise=0.0)
    t, v = decode_frames(frames, protocol)[("sim", "SensorAirData2")].as_arrays()
    t = t - t[0]
    roc = v["roc_m_s"]
    assert roc[(t > 8) & (t < 10)] == pytest.approx(5.08, abs=0.01)
    assert roc[(t > 19) & (t < 20)] == pytest.approx(-5.08, abs=0.02)  # 1.2 s lag from +1000
    alt = v["alt_m"]
    assert alt[np.argmin(abs(t - 10))] - alt[0] == pytest.approx(5.08 * 10 - 5.08 * 1.2, abs=0.5)


def test_noise_is_seeded_and_only_on_sensors(protocol, synth_frames):
    clean = scripted_frames(0.3, protocol=protocol, noise=0.0)
    a = noisy_copy(clean, protocol=protocol, noise=1.0, seed=3)
    b = noisy_copy(clean, protocol=protocol, noise=1.0, seed=3)
    assert frame_keys(a) == frame_keys(b)
    changed = {protocol.bus(m.channel).by_id[m.arbitration_id].name
               for m, n in zip(clean, a) if bytes(m.data) != bytes(n.data)}
    assert changed == {"SensorRates", "SensorAngAccel", "SensorAttitude", "SensorAirData",
                       "SensorAirData2", "SensorLoadFactor"}
    q0 = decode_frames(clean, protocol)[("sim", "SensorRates")].as_arrays()[1]["q_rad_s"]
    q1 = decode_frames(a, protocol)[("sim", "SensorRates")].as_arrays()[1]["q_rad_s"]
    assert np.std(q1 - q0) == pytest.approx(1e-3, rel=0.15)


def test_noisy_copy_keeps_valid_e2e(protocol):
    from vsis_hil.protocol.e2e import E2EChecker, E2EOutcome

    frames = noisy_copy(scripted_frames(0.1, protocol=protocol, noise=0.0), protocol=protocol)
    codec = protocol.message("SensorRates")
    checker = E2EChecker(codec.data_id, timeout_s=1.0, clock=lambda: 0.0)
    outcomes = {checker.check(m.data) for m in frames if m.arbitration_id == codec.frame_id
                and m.channel == "sim"}
    assert outcomes == {E2EOutcome.OK}


def test_bad_synth_arguments():
    with pytest.raises(ConfigError, match=r"^duration_s: expected > 0, got 0$"):
        scripted_frames(0)
    with pytest.raises(ConfigError, match=r"^noise: expected >= 0, got -1$"):
        scripted_frames(1.0, noise=-1)


def test_cli_synth_writes_every_format(tmp_path, capsys):
    assert main(["replay", "synth", "--out", str(tmp_path), "--duration", "0.2", "--seed", "4",
                 "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data["files"]) == set(SYNTH_FORMATS)
    base = frame_keys(load_recording(data["files"]["candump"]).frames)
    assert len(base) == data["frames"]
    for fmt in ("asc", "blf", "trc", "mcap", "mat", "csv"):
        assert frame_keys(load_recording(data["files"][fmt]).frames) == base, fmt
    flight = data["files"]["flight_csv"]
    assert load_recording(flight, mapping=flight.replace(".csv", ".yaml")).frames


def test_cli_synth_from_a_recording(tmp_path, synth_files, synth_frames, capsys):
    assert main(["replay", "synth", "--from", synth_files["mcap"], "--out", str(tmp_path),
                 "--formats", "candump,blf", "--noise", "2", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data["files"]) == {"candump", "blf"}
    got = load_recording(data["files"]["blf"]).frames
    assert [(k[0], k[1]) for k in frame_keys(got)] == [(k[0], k[1]) for k in frame_keys(synth_frames)]
    assert frame_keys(got) != frame_keys(synth_frames)  # sensor values moved by the noise
