"""python-can's own tools with our MCAP, through the ``can.io`` entry-point plugin."""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
import uuid

import can
import pytest

from tests.helpers.replay import frame_keys
from vsis_hil.mcaplog import read_topics
from vsis_hil.replay.inputs import load_recording

FRAME_LINE = re.compile(r"ID:\s+([0-9a-f]+)\s.*DL:\s+(\d+)\s+((?:[0-9a-f]{2} )*)\s*Channel: (\S+)")


def test_plugin_is_registered_by_suffix():
    from can.io.logger import MESSAGE_WRITERS, _update_writer_plugins
    from can.io.player import MESSAGE_READERS, _update_reader_plugins

    _update_writer_plugins()
    _update_reader_plugins()
    assert MESSAGE_WRITERS[".mcap"].__name__ == "McapWriter"
    assert MESSAGE_READERS[".mcap"].__name__ == "McapReader"


def test_can_logger_and_log_reader_in_process(tmp_path, synth_frames):
    path = tmp_path / "x.mcap"
    with can.Logger(path, bus_name="fbw") as writer:
        for m in synth_frames:
            if m.channel == "fbw":
                writer(m)
    topics = read_topics(path)
    assert "/can/fbw/raw" in topics and "/can/fbw/SurfaceCmd" in topics  # decoded with the DBC
    back = list(can.LogReader(path))
    want = [k for k in frame_keys(synth_frames) if k[0] == "fbw"]
    assert frame_keys(back) == want


def test_writer_refuses_append_and_unknown_options(tmp_path):
    with pytest.raises(ValueError, match="appending to an MCAP file is not supported"):
        can.Logger(tmp_path / "a.mcap", append=True)
    with pytest.raises(ValueError, match=r"MCAP writer: unknown option 'bogus' \(expected append, "
                                         r"bus_name, decode\)"):
        can.Logger(tmp_path / "b.mcap", bogus=1)


def test_can_player_replays_our_mcap(synth_files, synth_frames):
    """``python -m can.player -v --ignore-timestamps -i virtual x.mcap`` sends every frame of the
    file in order (``-v`` prints each one, which is what is checked)."""
    res = subprocess.run([sys.executable, "-m", "can.player", "-i", "virtual", "-c",
                          f"player_{uuid.uuid4().hex[:8]}", "-v", "--ignore-timestamps",
                          synth_files["mcap"]], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    got = []
    for line in res.stdout.splitlines():
        m = FRAME_LINE.search(line)
        if m:
            got.append((m.group(4), int(m.group(1), 16), bytes.fromhex(m.group(3))))
    assert got == frame_keys(synth_frames)


def test_can_player_bus_name_option(synth_files, synth_frames):
    res = subprocess.run([sys.executable, "-m", "can.player", "-i", "virtual", "-c",
                          f"player_{uuid.uuid4().hex[:8]}", "-v", "--ignore-timestamps",
                          synth_files["mcap"], "--bus-name=sim"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    n = sum(1 for line in res.stdout.splitlines() if FRAME_LINE.search(line))
    assert n == sum(m.channel == "sim" for m in synth_frames)


def test_can_logger_writes_our_mcap(tmp_path, synth_frames):
    """python-can's ``can.logger`` module run as ``__main__`` (what ``python -m can.logger``
    does) with ``-f x.mcap``: a feeder thread in the same process sends frames on the virtual
    channel, then interrupts the logger as Ctrl-C would; the file holds the frames in order."""
    out = tmp_path / "logged.mcap"
    frames_file = tmp_path / "in.log"
    fbw = [m for m in synth_frames if m.channel == "fbw"][:500]
    from vsis_hil.replay.export import write_frames

    write_frames(fbw, frames_file, "candump")
    channel = f"logger_{uuid.uuid4().hex[:8]}"
    script = textwrap.dedent(f"""
        import _thread, runpy, signal, sys, threading, time
        import can
        from can.interfaces import virtual

        # the interrupt below is Ctrl-C's: it needs Python's SIGINT handler, which a process
        # started with SIGINT ignored (a background job of a non-interactive shell) lacks
        signal.signal(signal.SIGINT, signal.default_int_handler)

        def feed():
            bus = can.Bus(interface="virtual", channel={channel!r})
            while len(virtual.channels.get({channel!r}, ())) < 2:   # the logger's bus is open
                time.sleep(0.01)
            for m in can.LogReader({str(frames_file)!r}):
                bus.send(m)
            while any(q.qsize() for q in virtual.channels[{channel!r}]):
                time.sleep(0.01)
            time.sleep(0.3)                                          # last frame written
            bus.shutdown()
            _thread.interrupt_main()

        threading.Thread(target=feed, daemon=True).start()
        sys.argv = ["can_logger", "-i", "virtual", "-c", {channel!r}, "-f", {str(out)!r},
                    "--bus-name=fbw"]
        runpy.run_module("can.logger", run_name="__main__")
    """)
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    rec = load_recording(out)
    assert frame_keys(rec.frames) == frame_keys(fbw)
    assert "/can/fbw/SurfaceCmd" in read_topics(out)
