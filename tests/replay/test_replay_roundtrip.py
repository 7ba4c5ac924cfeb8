"""Round trips: frames written in every format and read back are the same frame sequence.

Ids, data bytes, bus and order must be identical; times agree to the microsecond the text formats
keep (candump, .asc and .trc print microseconds; .blf keeps nanoseconds, MCAP integer ns).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from tests.helpers.replay import frame_keys, relative_times
from vsis_hil.cli import main
from vsis_hil.replay.export import write_frames
from vsis_hil.replay.frames import decode_frames
from vsis_hil.replay.inputs import load_recording
from vsis_hil.replay.synth import FLIGHT_COLUMNS

EXACT_FORMATS = ["candump", "asc", "blf", "trc", "mcap", "mat", "csv"]


@pytest.mark.parametrize("fmt", EXACT_FORMATS)
def test_every_format_reads_back_the_frame_sequence(fmt, synth_files, synth_frames, protocol):
    rec = load_recording(synth_files[fmt], protocol=protocol)
    assert frame_keys(rec.frames) == frame_keys(synth_frames)
    np.testing.assert_allclose(relative_times(rec.frames), relative_times(synth_frames), atol=1.5e-6)


def test_frame_logs_keep_absolute_log_time(synth_files, synth_frames, protocol):
    for fmt in ("candump", "blf", "mcap", "csv", "mat"):
        rec = load_recording(synth_files[fmt], protocol=protocol)
        assert abs(rec.frames[0].timestamp - synth_frames[0].timestamp) < 1e-6, fmt


def test_flight_csv_in_engineering_units_gives_the_recorded_signal_values(synth_files, synth_frames,
                                                                           protocol):
    """deg, ft, ft/min and kt columns converted by the mapping reproduce the DBC values exactly
    (within quantisation, i.e. the same raw integers)."""
    path = synth_files["flight_csv"]
    rec = load_recording(path, mapping=path.replace(".csv", ".yaml"), protocol=protocol)
    assert rec.encoded
    got = decode_frames(rec.frames, protocol)
    want = decode_frames(synth_frames, protocol)
    messages = {target.split(".")[0] for target, _ in FLIGHT_COLUMNS.values()}
    assert {name for _, name in got} == messages
    for key, series in got.items():
        t, values = series.as_arrays()
        t0, values0 = want[key].as_arrays()
        np.testing.assert_allclose(t - t[0], t0 - t0[0], atol=1e-6)
        for name, v in values.items():
            np.testing.assert_array_equal(v, values0[name], err_msg=f"{key} {name}")


def test_log_export_cli_writes_each_format_from_mcap(synth_files, synth_frames, tmp_path, capsys):
    mcap = synth_files["mcap"]
    for fmt, name in (("candump", "x.log"), ("asc", "x.asc"), ("blf", "x.blf"), ("trc", "x.trc"),
                      ("csv", "x_csv"), ("mat", "x.mat")):
        out = tmp_path / name
        assert main(["log", "export", mcap, "--to", fmt, "--out", str(out), "--json"]) == 0
        assert f'"frames": {len(synth_frames)}' in capsys.readouterr().out
        back = out / "index.yaml" if fmt == "csv" else out
        assert frame_keys(load_recording(back).frames) == frame_keys(synth_frames), fmt


def test_log_export_one_bus(synth_files, synth_frames, tmp_path):
    out = tmp_path / "sim.log"
    assert main(["log", "export", synth_files["mcap"], "--to", "candump", "--bus", "sim",
                 "--out", str(out)]) == 0
    want = [k for k in frame_keys(synth_frames) if k[0] == "sim"]
    assert frame_keys(load_recording(out).frames) == want


def test_log_info_still_works(synth_files, capsys):
    assert main(["log", "info", synth_files["mcap"], "--json"]) == 0
    assert "/can/fbw/raw" in capsys.readouterr().out


def test_exported_candump_decodes_with_cantools(synth_files, tmp_path, protocol):
    """``python -m cantools decode can_dbc/vsis_fbw.dbc < run.log`` names every fbw frame's
    message and its signals with the values our codec decodes."""
    out = tmp_path / "fbw.log"
    assert main(["log", "export", synth_files["mcap"], "--to", "candump", "--bus", "fbw",
                 "--out", str(out)]) == 0
    dbc = protocol.bus("fbw").path
    with open(out) as f:
        res = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line", str(dbc)],
                             stdin=f, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    frames = load_recording(out).frames
    assert len(lines) == len(frames)
    for line, m in zip(lines, frames):
        codec = protocol.bus("fbw").by_id[m.arbitration_id]
        assert f":: {codec.name}(" in line, line
    # one decoded value checked against our codec: the first surface command
    first = next(i for i, m in enumerate(frames) if m.arbitration_id == 0x40)
    values = protocol.message("SurfaceCmd").decode(frames[first].data)
    assert f"ElevatorCmd: {values['de_cmd_rad']:g} rad" in lines[first]


def test_csv_export_is_one_file_per_message_with_an_index(synth_files, protocol):
    import os

    import yaml

    index = synth_files["csv"]
    spec = yaml.safe_load(open(index))
    folder = os.path.dirname(index)
    assert spec["time"] == "time_s" and spec["index"] == "index"
    assert "sim.SensorRates.csv" in spec["files"] and "fbw.SurfaceCmd.csv" in spec["files"]
    header = open(os.path.join(folder, "fbw.SurfaceCmd.csv")).readline().strip().split(",")
    assert header == ["time_s", "index", "fbw.SurfaceCmd.ElevatorCmd", "fbw.SurfaceCmd.AileronCmd",
                      "fbw.SurfaceCmd.RudderCmd", "fbw.SurfaceCmd.Counter", "fbw.SurfaceCmd.Crc"]
    # a single exported CSV reads on its own (no mapping: the header names the signals)
    rec = load_recording(os.path.join(folder, "sim.SensorRates.csv"), protocol=protocol)
    assert {m.arbitration_id for m in rec.frames} == {0x100}


def test_write_frames_reports_undecodable_frames_in_csv(tmp_path, synth_frames, protocol):
    import can

    extra = list(synth_frames[:10]) + [can.Message(timestamp=synth_frames[9].timestamp,
                                                   arbitration_id=0x7FF, data=b"\x01", channel="fbw")]
    rep = write_frames(extra, tmp_path / "c", "csv", protocol)
    assert rep["skipped_frames"] == 1 and rep["frames"] == 10


def test_mcap_decoded_topics_are_encoded_back_to_the_same_frames(synth_files, synth_frames, protocol):
    """An MCAP file read through its decoded topics (``--mcap-source decoded``, or a log without
    raw frames): values encoded through the DBC, alive counters from 0 as the recording's were."""
    rec = load_recording(synth_files["mcap"], protocol=protocol, mcap_source="decoded")
    assert rec.encoded
    assert frame_keys(rec.frames) == frame_keys(synth_frames)


def test_log_export_unknown_bus(synth_files, capsys):
    assert main(["log", "export", synth_files["mcap"], "--to", "candump", "--bus", "can9"]) == 1
    assert capsys.readouterr().err.strip() == "error: --bus: expected a bus name (fbw, sim), got 'can9'"


def test_truncated_mcap_replays_what_it_holds(synth_frames, tmp_path, protocol):
    """A log whose writer was killed (no footer) gives the frames of its complete chunks and
    says so."""
    from vsis_hil.mcaplog import McapLogger

    full = tmp_path / "full.mcap"
    with McapLogger(full, chunk_bytes=20_000) as log:  # many small chunks
        for m in synth_frames:
            log.log_frame(m.channel, m)
    data = full.read_bytes()
    cut = tmp_path / "killed.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    rec = load_recording(cut, protocol=protocol)
    assert rec.truncated and rec.summary()["truncated"]
    assert 0 < len(rec.frames) < len(synth_frames)
    assert frame_keys(rec.frames) == frame_keys(synth_frames)[: len(rec.frames)]
    assert not load_recording(full, protocol=protocol).truncated
