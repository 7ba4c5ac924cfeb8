"""A bench log replays in the order its frames were sent: the log holds each block's frames bus by
bus, so file order runs back in time at every switch (an offline 2 s log: three steps back of up
to 0.77 s, and the replay's timing error p99 was 730 ms)."""

from __future__ import annotations

from vsis_hil.bench.run import run_bench
from vsis_hil.config import load_config
from vsis_hil.mcaplog.reader import McapLog
from vsis_hil.mcaplog.schemas import RAW_FRAME_SCHEMA_NAME
from vsis_hil.replay.inputs import load_recording


def test_an_mcap_recording_is_in_log_time_order(tmp_path):
    res = run_bench(load_config(overrides={"scenario": {"duration_s": 2.0}, "deployment": {"mode": "offline"}}),
                    tmp_path, figures=False)
    in_file = [(m.log_time_ns, m.topic.split("/")[2], m.data["id"], m.data["data"])
               for m in McapLog(res.mcap_path).messages("/can/") if m.schema_name == RAW_FRAME_SCHEMA_NAME]
    assert any(b[0] < a[0] for a, b in zip(in_file, in_file[1:])), "the log no longer runs back: test moot"
    rec = load_recording(res.mcap_path)
    times = [m.timestamp for m in rec.frames]
    assert len(rec.frames) == len(in_file)
    assert all(a <= b for a, b in zip(times, times[1:]))
    # each bus's frames keep the order they were logged (sent) in
    for bus in ("fbw", "sim"):
        want = [(i, d) for _, b, i, d in in_file if b == bus]
        got = [(m.arbitration_id, m.data.hex()) for m in rec.frames if m.channel == bus]
        assert got == want, bus


def test_sensors_replay_with_nothing_to_compare_says_so_and_plots(tmp_path, capsys):
    """A recording without the frames the replay compares (here: no SurfaceCmd): the report says
    nothing was compared instead of 'differs from the recording', and --plot writes its figure
    (it raised 'Number of rows must be a positive integer, not 0')."""
    from vsis_hil import cli
    from vsis_hil.protocol import load_protocol

    assert cli.main(["replay", "synth", "--out", str(tmp_path), "--duration", "1", "--formats", "candump"]) == 0
    cmd_id = f"{load_protocol().message('SurfaceCmd').frame_id:03X}#"
    lines = (tmp_path / "flight.log").read_text().splitlines()
    kept = [ln for ln in lines if cmd_id not in ln]
    assert len(kept) < len(lines)
    (tmp_path / "nocmd.log").write_text("\n".join(kept) + "\n")
    capsys.readouterr()
    png = tmp_path / "cmp.png"
    assert cli.main(["replay", "sensors", str(tmp_path / "nocmd.log"), "--open-loop", "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "nothing compared: no tick has both a live and a recorded SurfaceCmd frame" in out, out
    assert "differs from the recording" not in out
    assert png.stat().st_size > 1000
