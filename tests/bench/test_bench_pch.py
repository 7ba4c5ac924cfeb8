"""Pseudo-control hedging with the emulated servos (paper section III/VI): under saturation PCH slows
the reference model, so the reference does not run away from the aircraft; the same stick input
without PCH asks for more than the servos deliver and tracks worse."""

from __future__ import annotations

import numpy as np
import pytest

from vsis_hil.bench.metrics import aligned, series_from_mcap
from vsis_hil.bench.run import run_bench
from vsis_hil.config import load_config
from vsis_hil.schema import merge

BASE = {
    "condition": {"alt_m": 3962.0, "tas_m_s": None, "ias_m_s": 90.0},
    "control": {"settings": {"cap": 0.25, "zeta_q": 0.15}},
    "scenario": {"duration_s": 9.0, "task": {"kind": "none"},
                 "engage": {"sp_triggers_s": 0.2, "exp_triggers_s": 0.3, "hands_off_s": 0.5, "hands_on_s": 0.7},
                 "stick": {"source": "script",
                           "script": [{"axis": "pitch", "kind": "doublet", "start_s": 2.0, "amplitude_deg": 12.0,
                                       "width_s": 1.5}]}},
    "logging": {"raw_frames": False},
    "deployment": {"mode": "offline", "quantise_offline": False},
}


def run(tmp_path, pch: bool):
    cfg = load_config(overrides=merge(BASE, {"control": {"settings": {"pch": pch}}}))
    res = run_bench(cfg, tmp_path / f"pch_{pch}", figures=False)
    series, _, _ = series_from_mcap([res.mcap_path])
    return res.summary["metrics"], aligned(series)


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pch")
    return run(tmp, True), run(tmp, False)


@pytest.mark.slow  # a pair of saturating benches (about 5 s)
def test_pch_slows_the_reference_under_saturation(pair):
    (m_on, a_on), (m_off, a_off) = pair
    assert m_on["saturation"]["elevator"]["total_s"] > 0.2 and m_off["saturation"]["elevator"]["total_s"] > 0.2
    window = (a_on["t_s"] > 2.0) & (a_on["t_s"] < 6.0)
    peak_on = np.nanmax(np.abs(a_on["theta_dot_ref_rad_s"][window]))
    peak_off = np.nanmax(np.abs(a_off["theta_dot_ref_rad_s"][window]))
    assert peak_on < 0.85 * peak_off


@pytest.mark.slow  # a pair of saturating benches (about 5 s)
def test_pch_keeps_the_reference_with_the_aircraft(pair):
    (m_on, a_on), (m_off, a_off) = pair

    def gap(a):
        w = (a["t_s"] > 2.0) & (a["t_s"] < 6.0)
        return float(np.sqrt(np.nanmean((a["theta_ref_rad"][w] - a["theta_rad"][w]) ** 2)))

    assert gap(a_on) < 0.6 * gap(a_off)
    # without PCH the INDI asks for more than the servo band delivers
    assert m_off["increment"]["elevator"]["max_requested_deg"] > m_on["increment"]["elevator"]["max_requested_deg"]
