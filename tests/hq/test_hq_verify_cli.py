"""``vsis-hil hq verify`` end to end (a subset, a shorter sweep) and the CLI's documents and errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vsis_hil.cli import main
from vsis_hil.hq.verify import sweep_response

SUBSET = ["0.45,0.25", "0.9,0.25"]


@pytest.fixture(scope="module")
def verified(tmp_path_factory):
    out = tmp_path_factory.mktemp("verify")
    capture = pytest.MonkeyPatch()
    import io
    import sys

    buf = io.StringIO()
    capture.setattr(sys, "stdout", buf)
    try:
        code = main(["hq", "verify", "--grid", *SUBSET, "--sweep-duration", "12", "--quiet", "--json",
                     "--out", str(out)])
    finally:
        capture.undo()
    return code, json.loads(buf.getvalue()), out


@pytest.mark.slow  # hq verify of two settings end to end (about 15 s)
def test_verify_json_document_and_files(verified):
    code, doc, out = verified
    assert code == 0
    assert [(r["requested"]["cap"], r["requested"]["zeta"]) for r in doc["pitch"]] == [(0.45, 0.25), (0.9, 0.25)]
    for key in ("cap", "zeta", "omega_sp_rad_s", "tau_e_s", "mismatch", "levels", "tau_level", "saturated_s"):
        assert key in doc["pitch"][0]["full"], key
    assert set(doc["pitch"][0]["full"]["levels"]) == {"A", "B", "C"}
    assert json.loads((out / "verify.json").read_text())["pitch"] == doc["pitch"]
    assert (out / "cap_zeta.png").stat().st_size > 20_000
    assert "CAPR" in (out / "verify.txt").read_text()


@pytest.mark.slow  # hq verify of two settings end to end (about 15 s)
def test_capr_gives_back_the_requested_setting(verified):
    """The reference model alone, identified from the same time records: within 1 %."""
    _, doc, _ = verified
    for r in doc["pitch"]:
        assert abs(r["capr"]["cap_error_pct"]) < 1.0 and abs(r["capr"]["zeta_error_pct"]) < 1.0, r["capr"]
    assert abs(doc["roll"]["capr"]["t_r_error_pct"]) < 1.0


@pytest.mark.slow  # hq verify of two settings end to end (about 15 s)
def test_full_system_without_saturation(verified):
    """FULL, no saturation in the sweep: short-period frequency and damping within 10 % of the
    request (measured here: omega -3/-6 %, zeta -9/-8 %); CAP with T_theta2 from the fit comes out
    low by the closed loop's lag (measured 32 % with this 12 s sweep, 24-26 % with the default 25 s
    one, docs/hq.md), 15-17 % low with T_theta2 held at the airframe's. The 10 % goal on CAP is not met
    with the paper's Table 1 gains: docs/hq.md says why."""
    _, doc, _ = verified
    for r in doc["pitch"]:
        f, q = r["full"], r["requested"]
        assert f["saturated_s"] == 0.0 and f["min_coherence"] > 0.95
        assert f["omega_sp_rad_s"] == pytest.approx(q["omega_sp_rad_s"], rel=0.10)
        assert f["zeta"] == pytest.approx(q["zeta"], rel=0.10)
        assert 0.6 < f["cap"] / q["cap"] < 0.8
        assert 0.75 < f["cap_t2_airframe"] / q["cap"] < 0.9
        assert 0.05 < f["tau_e_s"] < 0.12
    assert doc["roll"]["full"]["saturated_s"] == 0.0


def test_sweep_response_is_exact_for_records_from_rest_to_rest():
    """A known second-order system swept from rest to rest: the transform ratio is its response."""
    from scipy import signal

    dt = 1e-3
    t = np.arange(0, 30, dt)
    u = np.where((t > 1) & (t < 24), np.sin(0.3 * (np.exp(0.16 * (t - 1)) - 1) / 0.16), 0.0)
    sys_ = signal.cont2discrete(([4.0, 8.0], [1.0, 1.2, 6.0]), dt, method="zoh")
    y = signal.lfilter(sys_[0][0], sys_[1], u)
    w = np.geomspace(0.5, 10, 20)
    fr = sweep_response(u, y, dt, w, band_fraction=0.02, decimate=1)
    z = np.exp(1j * w * dt)
    exact = np.polyval(sys_[0][0], z) / np.polyval(sys_[1], z)
    np.testing.assert_allclose(fr.response, exact, rtol=2e-3)


def test_cli_errors_name_the_option(capsys):
    assert main(["hq", "verify", "--grid", "0.45"]) == 1
    assert capsys.readouterr().err == "error: --grid: expected CAP,ZETA pairs such as 0.45,0.25, got '0.45'\n"
    assert main(["hq", "limits", "--grid", "10by10"]) == 1
    assert capsys.readouterr().err == "error: --grid: expected NxM (e.g. 10x10), got '10by10'\n"


def test_limits_cli_json_from_the_cache(tmp_path, capsys):
    """A cached map re-plots without flying: the JSON says so and the chart is rewritten."""
    from vsis_hil.config import load_config
    from vsis_hil.hq.limits import grid_values, settings_map
    import vsis_hil.hq.limits as lim

    flown = []
    real = lim._run_grid

    def fake(cfgs, **kw):
        flown.append(len(cfgs))
        return [{"longest_s": 0.3 * i, "total_s": 0.5 * i, "combined_longest_s": 0.1, "performance_ratio": 0.3,
                 "max_requested_deg": 1.0, "task_s": 30.0, "error": None} for i in range(len(cfgs))]

    lim._run_grid = fake
    try:
        args = ["hq", "limits", "--grid", "2x2", "--crossover", "2", "--out", str(tmp_path), "--quiet", "--json"]
        assert main(args) == 0
        first = json.loads(capsys.readouterr().out)
        assert main(args) == 0
        second = json.loads(capsys.readouterr().out)
    finally:
        lim._run_grid = real
    assert flown == [4]
    assert not first["from_cache"] and second["from_cache"] and first["key"] == second["key"]
    assert second["bands"] == [[[0, 2], [3, 3]]]
    assert (tmp_path / "limits.png").stat().st_size > 20_000
    assert settings_map(load_config(), grid_values(0.1, 2.0, 2), grid_values(0.1, 2.0, 2), [2.0],
                        cache_dir=tmp_path / "cache").from_cache
