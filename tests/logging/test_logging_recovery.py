"""Crash safety: a killed writer leaves a file whose closed chunks are all recovered."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import can
import pytest

from vsis_hil.cli import main
from vsis_hil.errors import InputFileError
from vsis_hil.mcaplog import McapLog, McapLogger, iter_decoded, raw_frames

CHILD = textwrap.dedent("""
    import sys, time
    import can
    from vsis_hil.mcaplog import McapLogger

    def decode(msg):
        return "Counter", {"i": int.from_bytes(msg.data[:4], "little")}

    with McapLogger(sys.argv[1], decoder=decode, chunk_seconds=0.2,
                    config={"child": True}) as lg:
        bus = lg.listener_for("fbw")
        print("ready", flush=True)
        i = 0
        while True:
            bus.on_message_received(can.Message(arbitration_id=0x10, is_extended_id=False,
                                                data=i.to_bytes(4, "little"),
                                                timestamp=time.time()))
            if i % 10 == 0:
                lg.log("/diag/child", {"i": i})
            i += 1
            time.sleep(0.001)
""")


def test_killed_writer_loses_at_most_the_last_half_second(tmp_path, capsys):
    path = tmp_path / "killed.mcap"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE,
                             env=env, text=True)
    try:
        assert child.stdout.readline().strip() == "ready"
        time.sleep(1.5)
        kill_ns = time.time_ns()
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        child.stdout.close()
    assert child.returncode == -signal.SIGKILL

    log = McapLog(path)
    assert log.truncated
    assert 0 < log.recovered_bytes <= log.file_bytes
    frames = raw_frames(path, "fbw")
    counters = [int.from_bytes(m.data[:4], "little") for m in frames]
    # a contiguous prefix of what the child sent: nothing lost before the cut
    assert counters == list(range(len(counters)))
    decoded = [m.data["i"] for m in iter_decoded(path, "/can/fbw/")]
    assert decoded == counters
    times = [m.log_time_ns for m in log.messages("/can/fbw/raw")]
    assert times == sorted(times)
    # the child logs about every millisecond, so every message older than 0.5 s before the kill
    # is recovered when the newest recovered one is younger than that (chunks close every 0.2 s)
    assert kill_ns - times[-1] < 0.5e9, f"lost {(kill_ns - times[-1]) * 1e-9:.3f} s"
    assert len(counters) > 500  # about 1.5 s at about 1 kHz, allowing for a slow machine
    diag = [m.data["i"] for m in iter_decoded(path, "/diag/")]
    assert diag == list(range(0, 10 * len(diag), 10))
    assert log.metadata()["config"]["json"] == '{"child": true}'

    assert main(["log", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "status:    TRUNCATED (no footer: writer killed or still writing); recovered " \
           f"{log.recovered_bytes} of {log.file_bytes} bytes" in out


def _small_log(path) -> int:
    with McapLogger(path, chunk_bytes=2000, decoder=lambda m: ("M", {"x": m.data[0]})) as lg:
        for i in range(120):
            lg.on_message_received(can.Message(arbitration_id=1, is_extended_id=False,
                                               data=[i]))
            if i % 40 == 0:
                lg.event("n", "tick", i=i)
    return 120 * 2 + 3 * 2  # each event on /events/n and as foxglove.Log on /log


def test_every_cut_of_a_file_reads_a_clean_prefix(tmp_path):
    """Cut the file at many offsets: the reader never fails and yields a prefix of the
    messages, longer the later the cut."""
    full = tmp_path / "full.mcap"
    total = _small_log(full)
    data = full.read_bytes()
    reference = [(m.topic, m.sequence, m.payload) for m in McapLog(full).messages()]
    assert McapLog(full).complete and len(reference) == total
    cut_path = tmp_path / "cut.mcap"
    previous = 0
    for cut in [*range(0, 64), *range(64, len(data), 97), len(data) - 8, len(data) - 1]:
        cut_path.write_bytes(data[:cut])
        log = McapLog(cut_path)
        assert log.truncated
        got = [(m.topic, m.sequence, m.payload) for m in log.messages()]
        assert got == reference[: len(got)], f"cut at {cut}"
        assert len(got) >= previous
        previous = len(got)
    # a cut inside the closing magic loses no message
    assert previous == total


def test_open_file_is_readable_while_written_and_idle_chunks_close(tmp_path):
    path = tmp_path / "live.mcap"
    with McapLogger(path, chunk_seconds=0.1) as lg:
        for i in range(10):
            lg.log("/diag/n", {"i": i})
        time.sleep(0.4)  # no more records: the flush thread closes the chunk
        live = McapLog(path)
        assert live.truncated
        assert [m.data["i"] for m in live.messages()] == list(range(10))
    assert McapLog(path).complete


def test_chunks_close_by_size(tmp_path):
    path = tmp_path / "size.mcap"
    with McapLogger(path, chunk_bytes=4096, chunk_seconds=60) as lg:
        for i in range(1000):
            lg.log("/diag/n", {"i": i, "pad": "x" * 100})
        stats = lg.stats
    chunk_records = [r for r in McapLog(path).records(emit_chunks=True)
                     if type(r).__name__ == "Chunk"]
    # 1000 records of about 150 bytes: a chunk closes once it holds more than 4096 bytes, so
    # each holds at most 4096 bytes plus one record (the first one also the schema and channel)
    assert 30 <= len(chunk_records) <= 45
    assert all(c.uncompressed_size <= 4096 + 400 for c in chunk_records)
    assert stats["chunks"] == len(chunk_records) - 1  # the last one is closed by close()


@pytest.mark.parametrize("content, message", [
    (b"", None),
    (b"\x89MCA", None),
    (b"PK\x03\x04 not an mcap", r"not an MCAP file \(bad magic"),
])
def test_empty_short_and_foreign_files(tmp_path, content, message):
    path = tmp_path / "x.mcap"
    path.write_bytes(content)
    if message is None:
        log = McapLog(path)
        assert log.truncated and log.recovered_bytes == 0
        assert list(log.messages()) == []
    else:
        with pytest.raises(InputFileError, match=message):
            McapLog(path)


def test_missing_file(tmp_path):
    with pytest.raises(InputFileError, match=r"nope\.mcap: cannot read: No such file"):
        McapLog(tmp_path / "nope.mcap")
