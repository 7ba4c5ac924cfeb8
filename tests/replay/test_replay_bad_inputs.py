"""Broken recordings and mappings: each is refused whole with an error naming file and record.

The table gives each broken file, named after its fault, and the exact error text (``{p}`` is the
file's path, ``{m}`` the mapping's).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io

from vsis_hil.errors import InputFileError
from vsis_hil.replay.inputs import load_recording

RATES_MAPPING = ("time: t\nsignals:\n  q: {signal: SensorRates.Q, unit: deg/s}\n"
                 "  p: SensorRates.P\n  r: SensorRates.R\n")
RATES_MAPPING_ALL = "time: t\nsignals:\n  q: SensorRates.Q\n  p: SensorRates.P\n  r: SensorRates.R\n"
GOOD_LOG = "(1.000000) fbw 040#8ED00A1F153F0000\n"
ASC_HEAD = "date Thu Jan 01 00:00:00.000 2026\nbase hex  timestamps absolute\nno internal events logged\n"

TEXT_CASES = [
    ("bad_line.log", GOOD_LOG + "garbage\n", None,
     "{p} line 2: not a candump frame: 'garbage'"),
    ("odd_hex_digits.log", GOOD_LOG + "(1.1) fbw 040#00112\n", None,
     "{p} line 2: not a candump frame: '(1.1) fbw 040#00112'"),
    ("short_id.log", GOOD_LOG + "(1.1) fbw 04#0011\n", None,
     "{p} line 2: not a candump frame: '(1.1) fbw 04#0011'"),
    ("unmapped_channel.log", "(1.0) vcan0 040#00112233\n(1.1) vcan0 100#0011\n", None,
     "{p}: channel 'vcan0' maps to no bus (its frame ids fit no single bus); map it, e.g. "
     "--map vcan0=fbw"),
    ("bad_hex.asc", ASC_HEAD + " 0.000000 1  40  Rx   d 2 zz 00\n", None,
     "{p} line 4: cannot read frame: ValueError: invalid literal for int() with base 16: 'zz'"),
    ("cut_line.asc", ASC_HEAD + " 0.000000 1  40  R\n", None,
     "{p} line 4: not a frame python-can's asc reader understands: '0.000000 1  40  R'"),
    ("missing_bytes.asc", ASC_HEAD + " 0.000000 1  40  Rx   d 8 00 11 22\n", None,
     "{p} line 4: DLC 8 but 3 data bytes"),
    ("bad_cell.csv", "t,p,q,r\n0.0,0,1,0\n0.001,0,abc,0\n", RATES_MAPPING,
     "{p} line 3: column 'q': expected a number, got 'abc'"),
    ("out_of_range.csv", "t,p,q,r\n0.0,0,1,0\n0.001,0,500,0\n", RATES_MAPPING,
     "{p} line 3: SensorRates.Q (q_rad_s): expected -3.2768..3.2767 rad/s, got 8.726646259971648"
     " (--clip clamps them to the range and counts them)"),
    ("time_backwards.csv", "t,p,q,r\n0.0,0,1,0\n-0.001,0,5,0\n", RATES_MAPPING,
     "{p} line 3: time -0.001 s is before the previous row's 0 s"),
    ("missing_column.csv", "t,p,r\n0.0,0,1\n", RATES_MAPPING,
     "{p} line 1: no column 'q' (the mapping {m} names it)"),
    ("short_row.csv", "t,p,q,r\n0.0,0,1,0\n0.001,0,1\n", RATES_MAPPING,
     "{p} line 3: expected 4 fields as in the header (line 1), got 3"),
    ("partly_filled.csv", "t,p,q,r\n0.0,0,,0\n", RATES_MAPPING,
     "{p} line 2: message SensorRates is partly filled: column 'q' empty"),
    ("incomplete_header.csv", "time_s,SensorRates.P,SensorRates.Q\n0,0,0\n", None,
     "{p}: message SensorRates: signal(s) R neither mapped to a column nor given under constants"),
    ("ambiguous_message.csv", "time_s,Clock.Tick\n0,0\n", None,
     "{p}: column 'Clock.Tick' (no mapping given, so columns must be named Message.Signal): "
     "message 'Clock' is on several buses (fbw, sim); name the bus"),
    ("ok.csv", "t,p,q,r\n0,0,1,0\n", "time: t\nsignals:\n  q: {signal: SensorRates.Q, unit: furlong}\n",
     "{m}: signals.q.unit: expected a known unit (rad, deg, rad/s, deg/s, rad/s^2, deg/s^2, m, "
     "ft, km, m/s, ft/min, ft/s, kt, km/h, g, m/s^2, N, lbf, N.m, A, s, ms, us, min), got 'furlong'"),
    ("ok.csv", "t,p,q,r\n0,0,1,0\n", "time: t\nsignals:\n  q: {signal: SensorRates.Q, unit: ft}\n",
     "{m}: signals.q.unit: cannot convert 'ft' (length) to the DBC unit 'rad/s' (angular rate)"),
    ("ok.csv", "t,p,q,r\n0,0,1,0\n", "time: t\nsignals:\n  q: SensorRates.Q\n",
     "{m}: message SensorRates: signal(s) P, R neither mapped to a column nor given under constants"),
    ("ok.csv", "t,p,q,r\n0,0,1,0\n", "time: t\nsignals: [a, b\n",
     "{m} line 3: not valid YAML: expected ',' or ']', but got '<stream end>'"),
    ("ok.csv", "t,p,q,r\n0,0,1,0\n", "time: t\nsignal:\n  q: SensorRates.Q\n",
     "{m}: unknown key 'signal' (expected constants, files, index, signals, time)"),
    ("ok.csv", "t,p,q,r\n0,0,1,0\n", "time: t\nsignals:\n  q: {signal: SensorRates.Q, gain: 2}\n",
     "{m}: signals.q: unknown key 'gain' (expected signal, unit, scale, offset)"),
    ("ok.csv", "t,p,q,r\n0,0,1,0\n", "time: t\nsignals:\n  q: SensorRates.Qq\n",
     "{m}: signals.q: message SensorRates has no signal 'Qq' (has Crc, Counter, P, Q, R)"),
    ("no_header_end.asc", "date Thu Jan 01 00:00:00.000 2026\n 0.000000 1  40  Rx   d 1 00\n", None,
     "{p} line 2: not a frame python-can's asc reader understands: '0.000000 1  40  Rx   d 1 00'"),
    ("unknown.foo", "abc", None,
     "{p}: unknown recording format '.foo'; expected one of .log, .asc, .blf, .trc, .mcap, .csv, "
     ".mat, .yaml, .yml"),
]


@pytest.mark.parametrize("name, text, mapping, expected", TEXT_CASES,
                         ids=[f"{c[0]}-{i}" for i, c in enumerate(TEXT_CASES)])
def test_broken_text_inputs(tmp_path, name, text, mapping, expected):
    p = tmp_path / name
    p.write_text(text)
    m = None
    if mapping is not None:
        m = tmp_path / "mapping.yaml"
        m.write_text(mapping)
    with pytest.raises(InputFileError) as err:
        load_recording(p, mapping=m)
    assert str(err.value) == expected.format(p=p, m=m)


RATES = {"time": "t", "signals": {"q": "SensorRates.Q"},
         "constants": {"SensorRates.P": 0, "SensorRates.R": 0}}
V73_HEADER = (b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Thu Jan  1 00:00:00 2026 "
              b"HDF5 schema 1.00 .").ljust(116) + b"\0" * 8 + b"\x00\x02IM"


def _mat(path, **variables):
    scipy.io.savemat(path, variables)


@pytest.mark.parametrize("name, make, expected", [
    ("length_mismatch.mat", lambda p: _mat(p, t=np.arange(3.0), q=np.zeros(2)),
     "{p}: variable 'q' has 2 samples, the time vector 3"),
    ("infinite.mat", lambda p: _mat(p, t=np.arange(3.0), q=np.array([0, 0, np.inf])),
     "{p} sample 3 (t=2 s): variable 'q': expected a finite number, got inf"),
    ("out_of_range.mat", lambda p: _mat(p, t=np.arange(3.0), q=np.array([0, 0, 9.0])),
     "{p} sample 3 (t=2 s): SensorRates.Q (q_rad_s): expected -3.2768..3.2767 rad/s, got 9.0"
     " (--clip clamps them to the range and counts them)"),
    ("missing_variable.mat", lambda p: _mat(p, t=np.arange(3.0)),
     "{p}: no variable 'q' (the mapping <mapping> names it)"),
    ("not_a_mat.mat", lambda p: p.write_bytes(b"garbage" * 30),
     "{p}: not a MATLAB .mat file scipy can read: Unknown mat file type, version 103, 101"),
])
def test_broken_mat_inputs(tmp_path, name, make, expected):
    p = tmp_path / name
    make(p)
    with pytest.raises(InputFileError) as err:
        load_recording(p, mapping=RATES)
    assert str(err.value) == expected.format(p=p)


def test_mat_v73_names_the_missing_package(tmp_path):
    pytest.importorskip("scipy")
    try:
        import h5py  # noqa: F401
        pytest.skip("h5py is installed: v7.3 files are read")
    except ImportError:
        pass
    p = tmp_path / "v73.mat"
    p.write_bytes(V73_HEADER + b"\0" * 400)
    with pytest.raises(InputFileError) as err:
        load_recording(p, mapping=RATES)
    assert str(err.value) == (f"{p}: MATLAB v7.3 (HDF5) file; reading it needs the h5py package "
                              f"(pip install h5py), or save it with -v7")


def test_mat_v73_read_with_h5py(tmp_path, protocol):
    h5py = pytest.importorskip("h5py")
    p = tmp_path / "v73.mat"
    with h5py.File(p, "w", userblock_size=512) as f:
        f["t"] = np.arange(3.0).reshape(1, 3)
        f["q"] = np.array([[0.0, 0.1, 0.2]])
    with open(p, "r+b") as f:
        f.write(V73_HEADER)
    rec = load_recording(p, mapping=RATES, protocol=protocol)
    assert [protocol.message("SensorRates").decode(m.data)["q_rad_s"] for m in rec.frames] == \
        pytest.approx([0.0, 0.1, 0.2])


def test_truncated_blf(tmp_path, synth_files):
    data = open(synth_files["blf"], "rb").read()
    p = tmp_path / "truncated.blf"
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputFileError, match=rf"^{p}: truncated: the header says {len(data)} bytes, "
                                             rf"the file has {len(data) // 2} \(read \d+ frames\)$"):
        load_recording(p)


def test_not_a_blf(tmp_path):
    p = tmp_path / "bad_magic.blf"
    p.write_bytes(b"XXXX" + bytes(200))
    with pytest.raises(InputFileError) as err:
        load_recording(p)
    assert str(err.value) == f"{p}: not a BLF file: BLFParseError: Unexpected file format"


def test_bad_trc_line(tmp_path, synth_files):
    lines = open(synth_files["trc"]).read().splitlines()
    first = next(i for i, line in enumerate(lines) if not line.startswith(";"))
    lines[first + 1] = lines[first + 1].replace(" DT ", " XX ")
    p = tmp_path / "bad_type.trc"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputFileError, match=rf"^{p} line {first + 2}: not a frame python-can's trc "
                                             r"reader understands: '"):
        load_recording(p)


def test_not_an_mcap(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(b"hello world")
    with pytest.raises(InputFileError) as err:
        load_recording(p)
    assert str(err.value) == f"{p}: not an MCAP file (bad magic b'hello wo')"


def test_mcap_without_frames_or_dbc_topics(tmp_path):
    from vsis_hil.mcaplog import McapLogger

    p = tmp_path / "diag_only.mcap"
    with McapLogger(p) as log:
        log.log("/diag/x", {"a": 1.0})
    with pytest.raises(InputFileError) as err:
        load_recording(p)
    assert str(err.value) == (f"{p}: neither raw frames nor decoded topics of the DBC's messages "
                              f"(/can/<bus>/<Message>)")


def test_no_such_file(tmp_path):
    with pytest.raises(InputFileError) as err:
        load_recording(tmp_path / "nope.log")
    assert str(err.value) == f"{tmp_path / 'nope.log'}: no such file"


def test_every_signal_out_of_range_is_reported_and_clip_counts_them(tmp_path):
    """Every signal outside its DBC range at once, earliest first, with its first row, the rows and
    the values' extremes (it used to stop at the first violation); --clip clamps and counts them."""
    p = tmp_path / "two.csv"
    rows = ["t,p,q,r"] + [f"{0.001 * i:.3f},{9.0 if i >= 4 else 0},{-9.0 if i in (2, 3, 7) else 1},0"
                          for i in range(10)]
    p.write_text("\n".join(rows) + "\n")
    m = tmp_path / "mapping.yaml"
    m.write_text(RATES_MAPPING_ALL)
    with pytest.raises(InputFileError) as err:
        load_recording(p, mapping=m)
    text = str(err.value)
    q_at, p_at = text.index("SensorRates.Q"), text.index("SensorRates.P")
    assert q_at < p_at, text  # Q leaves its range at line 4, P at line 6
    assert f"{p} line 4: SensorRates.Q (q_rad_s): expected -3.2768..3.2767 rad/s" in text
    assert "(3 rows out of range, " in text and f"{p} line 6: SensorRates.P" in text and "(6 rows out of range" in text
    assert text.endswith("(--clip clamps them to the range and counts them)")
    rec = load_recording(p, mapping=m, clip=True)
    assert rec.clipped == {"SensorRates.Q": 3, "SensorRates.P": 6}
    assert rec.summary()["clipped"] == rec.clipped


def test_one_column_feeds_several_signals_and_constant_messages_are_sent(tmp_path, protocol):
    """A column mapped to a list of signals feeds each; a message given only as constants goes out
    at its DBC cycle over the recording's time span (it was never sent)."""
    p = tmp_path / "rates.csv"
    p.write_text("t,q\n" + "".join(f"{0.001 * i:.3f},{0.005 * i:.3f}\n" for i in range(200)))
    m = tmp_path / "mapping.yaml"
    m.write_text("time: t\nsignals:\n  q: [SensorRates.Q, {signal: SensorRates.P, scale: 2}]\n"
                 "constants:\n  SensorRates.R: 0\n  SensorAirData2.Ias: 90.5\n  SensorAirData2.Altitude: 4000\n"
                 "  SensorAirData2.Roc: 0\n")
    rec = load_recording(p, mapping=m)
    rates = protocol.message("SensorRates")
    air = protocol.message("SensorAirData2")
    got = [rates.decode(bytes(f.data)) for f in rec.frames if f.arbitration_id == rates.frame_id]
    assert len(got) == 200
    assert got[150]["q_rad_s"] == pytest.approx(0.75, abs=1e-4) and got[150]["p_rad_s"] == pytest.approx(1.5, abs=1e-4)
    airs = [f for f in rec.frames if f.arbitration_id == air.frame_id and f.channel == air.bus]
    cycle = air.cycle_time_ms / 1000.0
    assert len(airs) == int(0.199 / cycle + 1e-9) + 1 and airs[0].timestamp == 0.0
    assert air.decode(bytes(airs[-1].data))["alt_m"] == pytest.approx(4000.0, abs=0.05)
    counters = [air.counter_of(bytes(f.data)) for f in airs]
    assert counters == [k % 15 for k in range(len(airs))]  # a sequence, as a sender's
    with pytest.raises(InputFileError, match=r"signals\.q: expected one or more signals, got an empty list"):
        m.write_text("time: t\nsignals:\n  q: []\n")
        load_recording(p, mapping=m)


def test_a_lower_rate_recording_is_resampled_to_the_dbc_cycle(tmp_path, protocol):
    """SensorRates and ElevatorServoStatus (1 ms cycles) recorded at 100 Hz: resampled to their
    cycle, the rate and the surface position by linear interpolation, the Active flag held;
    Stick recorded at its own cycle (10 ms) as recorded; --no-resample keeps one frame per row
    (at 100 Hz the controller went fail-silent on two ticks of three)."""
    p = tmp_path / "slow.csv"
    p.write_text("t,q,pos,active,hands\n" + "".join(
        f"{0.01 * i:.2f},{0.01 * i:.3f},{0.001 * i:.4f},{1 if i >= 5 else 0},1\n" for i in range(11)))
    m = tmp_path / "mapping.yaml"
    m.write_text("time: t\nsignals:\n  q: SensorRates.Q\n  pos: ElevatorServoStatus.SurfacePos\n"
                 "  active: ElevatorServoStatus.Active\n  hands: Stick.HandsOn\n"
                 "constants:\n  SensorRates.P: 0\n  SensorRates.R: 0\n  Stick.PitchStick: 0\n  Stick.RollStick: 0\n"
                 "  ElevatorServoStatus.ServoPos: 0\n  ElevatorServoStatus.Current: 0\n  ElevatorServoStatus.Engaged: 1\n"
                 "  ElevatorServoStatus.Saturated: 0\n  ElevatorServoStatus.TorqueLimited: 0\n"
                 "  ElevatorServoStatus.Fault: 0\n  ElevatorServoStatus.ReductionActive: 0\n")
    rec = load_recording(p, mapping=m)
    rates, status, stick = (protocol.message(n) for n in ("SensorRates", "ElevatorServoStatus", "Stick"))
    r = [f for f in rec.frames if f.arbitration_id == rates.frame_id and f.channel == rates.bus]
    assert rec.resampled["SensorRates"] == {"recorded_ms": 10.0, "cycle_ms": rates.cycle_time_ms, "rows": 11,
                                             "frames": len(r)}
    assert len(r) == round(0.1 / (rates.cycle_time_ms / 1000.0)) + 1 and "Stick" not in rec.resampled
    q = [rates.decode(bytes(f.data))["q_rad_s"] for f in r]
    assert q[15] == pytest.approx(0.015, abs=1e-4)  # halfway between two rows
    st = [status.decode(bytes(f.data)) for f in rec.frames if f.arbitration_id == status.frame_id
          and f.channel == status.bus]
    assert st[15]["surface_rad"] == pytest.approx(0.0015, abs=2e-5)
    active = [v["active"] for v in st]
    assert set(active) == {0, 1} and active == sorted(active) and active.index(1) == 50  # held, not blended
    assert sum(1 for f in rec.frames if f.arbitration_id == stick.frame_id) == 11
    assert rec.summary()["resampled"] == rec.resampled
    as_recorded = load_recording(p, mapping=m, resample=False)
    assert as_recorded.resampled == {}
    assert sum(1 for f in as_recorded.frames if f.arbitration_id == rates.frame_id) == 11


def test_the_documented_mapping_example_is_a_valid_mapping(protocol):
    """docs/replay.md's mapping example, as written, is accepted (every signal of each mapped
    message a column or a constant)."""
    from pathlib import Path

    import yaml

    from vsis_hil.replay.inputs import load_mapping

    text = (Path(__file__).resolve().parents[2] / "docs" / "replay.md").read_text()
    start = text.index("```yaml\ntime: {column: time_s") + len("```yaml\n")
    spec = load_mapping(yaml.safe_load(text[start:text.index("```", start)]), protocol)
    assert {c.column for c in spec.columns} >= {"q_deg_s", "alt_ft", "da_deg"}
    assert sum(1 for c in spec.columns if c.column == "da_deg") == 2
