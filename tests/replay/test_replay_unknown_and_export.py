"""Unknown frame ids are counted in every mode, and ``log export`` takes a CSV with its mapping."""

from __future__ import annotations

import json

import can

from vsis_hil.cli import main
from vsis_hil.replay.export import write_frames


def _with_unknown(synth_frames, tmp_path, protocol):
    frames = list(synth_frames)
    t = frames[0].timestamp
    for i in range(3):
        frames.insert(10 * i + 1, can.Message(timestamp=t + 1e-6 * i, arbitration_id=0x5A5, channel="fbw",
                                              is_extended_id=False, data=b"\1\2"))
    path = tmp_path / "odd.log"
    write_frames(frames, str(path), "candump", protocol)
    return path, frames


def test_replay_frames_counts_and_names_unknown_ids(synth_frames, virtual_buses, tmp_path, protocol, capsys):
    tx, _rx = virtual_buses
    path, frames = _with_unknown(synth_frames, tmp_path, protocol)
    assert main(["replay", "frames", str(path), "--afap", "-i", "virtual", "-c",
                 f"{tx['fbw'].channel_id},{tx['sim'].channel_id}", "--json"]) == 0
    out = capsys.readouterr()
    data = json.loads(out.out)
    assert data["unknown_ids"] == {"fbw 0x5A5": 3}
    assert data["timing"]["frames"] == len(frames)  # frames mode sends them, as recorded
    assert "3 frames of ids no DBC message has, sent as recorded: fbw 0x5A5 (3)" in out.err


def test_log_export_counts_unknown_ids_in_every_format(synth_frames, tmp_path, protocol, capsys):
    path, _ = _with_unknown(synth_frames, tmp_path, protocol)
    assert main(["log", "export", str(path), "--to", "asc", "--out", str(tmp_path / "o.asc"), "--json"]) == 0
    out = capsys.readouterr()
    assert json.loads(out.out)["unknown_ids"] == {"fbw 0x5A5": 3}
    assert "fbw 0x5A5 (3)" in out.err and "exported as they are" in out.err


def test_log_export_of_a_csv_with_its_mapping(tmp_path, capsys):
    """A flight-test CSV and its mapping (the synthetic one in ft, kt, deg) export as a candump
    log that replays as the same frames."""
    assert main(["replay", "synth", "--out", str(tmp_path), "--duration", "0.5", "--formats", "flight_csv"]) == 0
    capsys.readouterr()
    csv, yml = tmp_path / "flight.flight.csv", tmp_path / "flight.flight.yaml"
    out = tmp_path / "f.log"
    assert main(["log", "export", str(csv), "--mapping", str(yml), "--to", "candump", "--out", str(out),
                 "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    from vsis_hil.replay.inputs import load_recording

    direct = load_recording(csv, mapping=yml)
    back = load_recording(out)
    assert rep["frames"] == len(direct.frames) > 0
    assert [(m.channel, m.arbitration_id, bytes(m.data)) for m in back.frames] == \
        [(m.channel, m.arbitration_id, bytes(m.data)) for m in direct.frames]
    assert main(["log", "export", str(csv), "--to", "candump", "--out", str(out)]) == 1  # no mapping
    assert "flight.flight.csv" in capsys.readouterr().err
