"""Bad input gets one ``error:`` line naming the file, key or option, and exit status 1, never a
traceback (a table: each row gave a traceback or a wrong answer before)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from vsis_hil import cli
from vsis_hil.config import load_config, read_yaml
from vsis_hil.errors import ConfigError


@pytest.fixture
def files(tmp_path):
    (tmp_path / "adir").mkdir()
    (tmp_path / "latin1.yaml").write_bytes(b"scenario:\n  duration_s: 2\n# \xe9t\xe9\n")
    (tmp_path / "csv.csv").write_text("t_s,q\n0,0\n")
    (tmp_path / "empty.log").write_text("")
    return tmp_path


CASES = [
    # (argv with {d} for the folder, what the error line must say)
    (["bench", "--config", "{d}/adir"], "{d}/adir: expected a configuration file, got a directory"),
    (["bench", "--config", "{d}/latin1.yaml"], "{d}/latin1.yaml: expected UTF-8 text, got byte 0xE9 at offset 28"),
    (["verify-interlocks", "--mutant", "bogus"], "--mutant: expected one of accept_invalid_trigger_stream, adopt_rejected_counter, ignore_e2e, "),
    (["verify-interlocks", "--mcdc", "--mutant", "bogus"], "--mutant: expected one of accept_invalid_trigger_stream, adopt_rejected_counter, ignore_e2e, "),
    (["bench", "--duration", "0.5", "--set", "scenario.settings_changes=[{t_s: 0.1, setting: CAP, value: -3}]"],
     "scenario.settings_changes[0].value: CAP: expected >= 0.05, got -3.0"),
    (["bench", "--duration", "0.5", "--set", "scenario.settings_changes=[{t_s: 0.1, setting: ZETA_Q, value: 1e6}]"],
     "scenario.settings_changes[0].value: ZETA_Q: expected <= 2.0, got 1000000.0"),
    (["replay", "sensors", "{d}/csv.csv", "--mapping", "{d}/latin1.yaml"],
     "{d}/latin1.yaml: expected UTF-8 text, got byte 0xE9 at offset 28"),
    (["replay", "sensors", "{d}/csv.csv", "--mapping", "{d}/adir"], "{d}/adir: expected a mapping file, got a directory"),
    # an empty recording: replay frames sent nothing and exited 0, the other modes refused it
    (["replay", "frames", "{d}/empty.log", "--interface", "virtual", "--afap"], "{d}/empty.log: no frames to replay"),
    (["replay", "commands", "{d}/empty.log"], "{d}/empty.log: no frames to replay"),
]


@pytest.mark.parametrize("argv, said", CASES, ids=[" ".join(c[0][:2]) + f" #{i}" for i, c in enumerate(CASES)])
def test_a_bad_input_is_one_error_line(files, capsys, argv, said):
    argv = [a.replace("{d}", str(files)) for a in argv]
    rc = cli.main(argv)
    err = capsys.readouterr().err
    assert rc == 1, err
    lines = [ln for ln in err.splitlines() if ln.startswith("error: ")]
    assert lines and said.replace("{d}", str(files)) in lines[-1], err
    assert "Traceback" not in err


def test_an_output_file_that_cannot_be_written_is_named(tmp_path, capsys):
    from vsis_hil.bench.run import run_bench

    run_bench(load_config(overrides={"scenario": {"duration_s": 0.2}, "deployment": {"mode": "offline"}}),
              tmp_path / "run", figures=False)
    rc = cli.main(["log", "export", str(tmp_path / "run" / "run.mcap"), "--to", "asc",
                   "--out", str(tmp_path / "missing" / "dir" / "x.asc")])
    err = capsys.readouterr().err
    assert rc == 1 and f"error: {tmp_path}/missing/dir/x.asc: No such file or directory" in err, err
    assert "Traceback" not in err


def test_a_reader_that_goes_away_ends_the_command_quietly():
    """``vsis-hil ... | head -1``: the pipe closes under the command; status 141 (SIGPIPE), no
    BrokenPipeError on stderr. The pipe is made 4 KiB small so the 35 KB catalogue cannot fit."""
    import fcntl

    p = subprocess.Popen([sys.executable, "-m", "vsis_hil", "dbc", "catalogue", "--json"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    fcntl.fcntl(p.stdout.fileno(), 1031, 4096)  # F_SETPIPE_SZ, before the command has imported
    p.stdout.read(20)
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait() == 141 and "Traceback" not in err and "BrokenPipe" not in err, err


def test_numbers_in_exponent_form_are_numbers(tmp_path):
    (tmp_path / "c.yaml").write_text("scenario:\n  duration_s: 3e1\n  settings_changes:\n"
                                     "    - {t_s: 1E1, setting: ZETA_Q, value: 15e-2}\n")
    assert read_yaml(tmp_path / "c.yaml")["scenario"]["duration_s"] == 30.0
    cfg = load_config(tmp_path / "c.yaml")
    assert cfg.scenario.duration_s == 30.0
    assert cfg.scenario.settings_changes[0].t_s == 10.0 and cfg.scenario.settings_changes[0].value == 0.15
    with pytest.raises(ConfigError, match=r"settings_changes\[0\]\.value: ZETA_Q: expected <= 2"):
        load_config(overrides={"scenario": {"settings_changes": [{"t_s": 1, "setting": "ZETA_Q", "value": 3.0}]}})


def _damaged_copies(tmp_path):
    """A 2 s offline log and two damaged copies: one whose third chunk has a flipped length (the
    file still ends with its footer) and one cut in the middle (a killed writer)."""
    from mcap.reader import make_reader

    from vsis_hil.bench.run import run_bench

    res = run_bench(load_config(overrides={"scenario": {"duration_s": 2.0}, "deployment": {"mode": "offline"},
                                           "logging": {"chunk_seconds": 0.25}}), tmp_path / "run", figures=False)
    good = res.mcap_path.read_bytes()
    with open(res.mcap_path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) >= 3
    bad = bytearray(good)
    at = chunks[2].chunk_start_offset
    bad[at + 1 + 2] ^= 0x10  # the chunk record's length, third byte
    (tmp_path / "damaged.mcap").write_bytes(bytes(bad))
    (tmp_path / "cut.mcap").write_bytes(good[: chunks[2].chunk_start_offset + 100])
    return tmp_path / "damaged.mcap", tmp_path / "cut.mcap", at


def test_a_damaged_log_is_corrupt_not_truncated(tmp_path, capsys):
    """A complete file with a damaged record inside was reported TRUNCATED (writer killed) and
    replayed in part with exit status 0. Now log info and replay refuse it, naming the byte;
    --salvage reads what comes before the damage and says so; a cut file is still TRUNCATED."""
    damaged, cut, at = _damaged_copies(tmp_path)
    for argv in (["log", "info", str(damaged)], ["replay", "frames", str(damaged), "--interface", "virtual", "--afap"]):
        rc = cli.main(argv)
        err = capsys.readouterr().err
        assert rc == 1 and f"error: {damaged}: corrupt: the record at byte {at} is damaged" in err, (argv, err)
        assert "Traceback" not in err
    assert cli.main(["log", "info", str(damaged), "--salvage"]) == 0
    assert f"status:    CORRUPT at byte {at}" in capsys.readouterr().out
    assert cli.main(["replay", "frames", str(damaged), "--interface", "virtual", "--afap", "--salvage"]) == 0
    assert f"warning: {damaged}: corrupt at byte {at}; replaying the" in capsys.readouterr().err
    assert cli.main(["log", "info", str(cut)]) == 0
    assert "status:    TRUNCATED (no footer" in capsys.readouterr().out
