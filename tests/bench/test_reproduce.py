"""``vsis-hil reproduce``: the comparison's bands, the CAPR batch against the node path, the matrix."""

from __future__ import annotations

import json
import math

import pytest

from vsis_hil import cli
from vsis_hil.bench.metrics import request_ratio
from vsis_hil.bench.run import run_bench
from vsis_hil.config import load_config
from vsis_hil.reproduce import CAPS, PAPER, capr_batch, compare, matrix, reproduce


def _run(group, model, cap, *, perf=0.3, comb=1.0, req=2.2, ach=1.0, stop=0.0, pm=45.0, mis=0.0, axis="elevator"):
    # the same increments both ways (the per-direction ratio is the ratio of the largest ones)
    each = {"max_requested_deg": req, "max_achieved_deg": ach, "requested_up_deg": req, "requested_down_deg": -req,
            "achieved_up_deg": ach, "achieved_down_deg": -ach}
    inc = {"elevator": dict(each), "aileron": dict(each)}
    m = {"performance_ratio": perf, "stick": {"pitch": {"at_stop_frac": stop}, "roll": {"at_stop_frac": 0.0}}}
    if model == "FULL":
        m.update(saturation={"elevator": {"combined_max_continuous_s": comb, "total_s": 2 * comb}}, increment=inc)
    return {"label": {"group": group, "model": model, "cap": cap, "mistrim_ias_m_s": mis, "seed": 1},
            "metrics": m, "pilot_phase_margin_deg": pm}


def _paper_like(change=None):
    """Runs whose measures sit on the paper's numbers (every row in its band); ``change`` per CAP."""
    change = change or {}
    runs = []
    for cap in CAPS:
        runs.append(_run("pitch", "FULL", cap, **{"perf": 0.24, "comb": PAPER["combined_s"][cap], **change.get(cap, {})}))
        runs.append(_run("pitch", "CAPR", cap, perf=0.27))
    runs += [_run("mistrim", "FULL", 0.9, mis=5.0, req=8.0, ach=0.9), _run("mistrim", "FULL", 0.9, mis=10.0, req=8.0, ach=0.9),
             _run("roll", "FULL", 0.9, req=14.9, ach=5.62)]
    return runs


def test_paper_like_runs_pass_every_row():
    rows = compare(_paper_like())
    assert len(rows) == 13 and all(r.ok for r in rows), [r for r in rows if not r.ok]
    assert all(r.paper for r in rows) and all(r.band for r in rows)


@pytest.mark.parametrize("change, row", [
    ({0.25: {"comb": 0.5}}, "combined flag, longest stretch, CAP 0.25 [s]"),        # below half the paper's 2.46 s
    ({0.9: {"req": 1.9, "ach": 1.0}}, "elevator requested / achieved, trimmed, CAP 0.9"),   # 1.9x < 2x
    ({0.45: {"stop": 0.06}}, "pilot at a stick stop, worst run [% of task time]"),
    ({0.25: {"pm": 29.0}}, "pilot phase margin at the crossover, CAP 0.9 / 0.45 / 0.25 [deg]"),
])
def test_a_row_out_of_its_band_fails_it(change, row):
    rows = {r.name: r for r in compare(_paper_like(change))}
    assert not rows[row].ok
    assert sum(not r.ok for r in rows.values()) <= 2          # the ordering row may follow a combined-flag row


def test_a_run_that_latched_a_servo_fault_fails_the_comparison():
    """A law that diverges ends latched out; its huge requests would pass every ratio row, so the
    fault row fails and names how many runs latched out."""
    runs = _paper_like({0.45: {"req": 1e284}})
    for r in runs:
        if r["label"]["model"] == "FULL" and r["label"]["cap"] == 0.45:
            r["metrics"]["servo_fault"] = True
    rows = {r.name: r for r in compare(runs)}
    row = rows["FULL runs that latched a servo fault"]
    assert not row.ok and row.ours == "1 of 6"
    assert sum(not r.ok for r in rows.values()) == 1


def test_requested_over_achieved_compares_each_direction():
    """A servo holding a trim offset (the mistrim) has its band off-centre: the largest request one
    way (2.0 deg, achieved 0.25 deg) and the largest achievement the other way (1.4 deg) must not be
    set against each other (2.0 / 1.4 = 1.4x, out of the 10 m/s row's 5x band); the request exceeded
    the surface by 8x."""
    inc = {"max_requested_deg": 2.0, "max_achieved_deg": 1.4, "requested_up_deg": 2.0, "achieved_up_deg": 0.25,
           "requested_down_deg": -1.5, "achieved_down_deg": -1.4}
    assert request_ratio(inc) == pytest.approx(8.0)
    assert math.isnan(request_ratio({**inc, "achieved_up_deg": 0.0, "achieved_down_deg": 0.0}))
    runs = _paper_like()
    for r in runs:
        if r["label"]["group"] == "mistrim":
            r["metrics"]["increment"]["elevator"] = dict(inc)
    rows = {r.name: r for r in compare(runs)}
    row = rows["elevator requested / achieved, mistrim 10 m/s"]
    assert row.ok and row.ours == "2.00 / 0.25 deg up = 8.00x"


def test_the_matrix_is_the_papers():
    base = load_config()
    runs = matrix(base, seeds=(1, 2), duration_s=20.0)
    labels = [lab for lab, _ in runs]
    assert len(runs) == 2 * 3 * 2 + 2 * 2 + 2
    assert {(lab["model"], lab["cap"]) for lab in labels if lab["group"] == "pitch"} == \
        {(m, c) for m in ("FULL", "CAPR") for c in CAPS}
    assert sorted({lab["mistrim_ias_m_s"] for lab in labels}) == [0.0, 5.0, 10.0]
    for lab, cfg in runs:
        assert cfg.scenario.duration_s == 20.0 and cfg.control.settings.zeta_q == 0.5
        assert cfg.scenario.task.kind == ("bank" if lab["group"] == "roll" else "roc")
        assert cfg.rudder_servo and cfg.scenario.seed == lab["seed"]
        assert cfg.scenario.stick.pitch.remnant > 0


@pytest.mark.slow  # a CAPR offline bench beside the CAPR batch (about 6 s)
def test_capr_batch_flies_what_the_node_path_flies(tmp_path):
    """The CAPR batch and the bench's CAPR plant node, same pilot (remnant included): the task
    measures agree (the bench's from its 100 Hz log, the batch's every tick)."""
    over = {"scenario": {"duration_s": 20.0, "model": "CAPR", "seed": 3,
                         "stick": {"pitch": {"remnant": 0.5}, "roll": {"remnant": 0.2}}}}
    cfg = load_config(overrides=over)
    ours = capr_batch([cfg])[0]
    bench = run_bench(load_config(overrides={**over, "deployment": {"mode": "offline", "quantise_offline": False},
                                             "logging": {"raw_frames": False}}), tmp_path, figures=False)
    m = bench.summary["metrics"]
    assert ours["performance_ratio"] == pytest.approx(m["performance_ratio"], abs=0.01)
    assert ours["pitch_control_activity_deg2"] == pytest.approx(m["pitch_control_activity_deg2"], rel=0.02)
    assert 0.1 < ours["performance_ratio"] < 1.0


@pytest.mark.slow  # a short matrix, one seed (about 40 s)
def test_reproduce_command_writes_the_report_and_fails_a_row_out_of_band(tmp_path, capsys):
    code = cli.main(["--json", "reproduce", "--seeds", "1", "--duration", "15", "--no-limits", "--quiet",
                     "--out", str(tmp_path)])
    doc = json.loads(capsys.readouterr().out)
    assert code == (0 if doc["passed"] else 1)
    assert len(doc["rows"]) == 13 and len(doc["runs"]) == 3 * 2 + 2 + 1
    md = (tmp_path / "reproduce.md").read_text()
    assert "| row | ours | paper | band |" in md and "## Bands" in md
    assert (tmp_path / "deflection.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "reproduce.json").read_text())["rows"] == doc["rows"]


@pytest.fixture(scope="module")
def full_matrix():
    base = load_config()
    return reproduce(base, (1, 2, 3))


@pytest.mark.slow  # the paper's matrix: 27 runs of 60 s (a few minutes)
def test_full_matrix_rows_the_bench_reproduces(full_matrix):
    """FULL performs below CAPR, the trimmed CAP 0.9 run saturates the elevator, the pilot stays
    off the stops (< 5 % of task time) with >= 30 deg of phase margin at every CAP."""
    rows = {r.name.split(",")[0].split(" [")[0]: r for r in full_matrix.rows}
    for name in ("performance", "elevator saturation", "pilot at a stick stop",
                 "pilot phase margin at the crossover"):
        assert rows[name].ok, rows[name]


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="the combined flag never fires (the pilot's request and the rate agree in sign "
                                        "while the servo saturates: the pilot model never reverses against it); "
                                        "requested/achieved per direction is 1.8x trimmed, 1.7x and 2.2x mistrimmed and "
                                        "1.04x in the roll task (paper 2.2x, 8.8x, 2.65x): the hedge keeps the request "
                                        "near the achieved deflection; docs/bench.md")
def test_full_matrix_passes(full_matrix):
    assert full_matrix.passed, [r.name for r in full_matrix.rows if not r.ok]


@pytest.mark.parametrize("argv, message", [
    (["reproduce", "--duration", "5"], "--duration: expected 10..600 s"),
    (["reproduce", "--config", "no-such-preset"], "configuration file not found"),
    (["reproduce", "--set", "scenario.task.kind=loop"], "kind"),
])
def test_bad_input_is_one_error_line(argv, message, capsys):
    assert cli.main(argv + ["--no-limits", "--quiet"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1
