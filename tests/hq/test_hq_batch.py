"""The vectorised closed loop against the scalar cores and against the node-based offline bench."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from servo_emulator import model as nl
from servo_emulator.params import AileronServoParams, ElevatorServoParams
from vsis_hil.bench.metrics import series_from_mcap
from vsis_hil.bench.run import run_bench
from vsis_hil.config import load_config
from vsis_hil.control.law import LawInputs, design_coefficients, initial_state, law_step
from vsis_hil.control.params import ControlParams, TrimInfo, VssSettings
from vsis_hil.errors import ConfigError
from vsis_hil.hq.batch import BatchBench, run_batch
from vsis_hil.hq.vlaw import LP1_CHANNELS, BatchLaw
from vsis_hil.hq.vservo import BatchServoAxis

SHORT = {"scenario": {"duration_s": 3.0, "task": {"start_s": 1.0},
                      "engage": {"sp_triggers_s": 0.2, "exp_triggers_s": 0.3, "hands_off_s": 0.5, "hands_on_s": 0.7}}}
#: four runs: two settings at the paper's authority (one with the pilot's seeded remnant), one
#: with a weak elevator servo that saturates under a purely compensatory pilot (no command shaping),
#: and the same weak servo hedged by the paper's eq. 13 form
RUNS = [{"control": {"settings": {"cap": 0.9, "zeta_q": 0.5}}},
        {"control": {"settings": {"cap": 0.45, "zeta_q": 0.25, "stick_delay_s": 0.05}},
         "scenario": {"stick": {"seed": 7, "pitch": {"remnant": 0.5}, "roll": {"remnant": 0.2}}}},
        {"control": {"settings": {"cap": 0.25, "zeta_q": 0.15}}, "servo": {"elevator": {"i_max_a": 0.5}},
         "scenario": {"stick": {"pitch": {"command_lag_s": 0.0}}}},
        {"control": {"settings": {"cap": 0.45, "zeta_q": 0.5}, "indi": {"pch_form": "eq13"}},
         "servo": {"elevator": {"i_max_a": 0.5}}, "scenario": {"stick": {"pitch": {"command_lag_s": 0.0}}}},
        # its own seed (sensor noise, turbulence, remnant), light turbulence, the first-order servos
        {"scenario": {"seed": 5}, "plant": {"turbulence": {"intensity": "light"}}, "servo": {"model": "first_order"}}]


def _cfg(extra, **more):
    from vsis_hil.schema import merge

    return load_config(overrides=merge(merge(SHORT, extra), more))


def test_batch_servo_equals_the_scalar_model():
    """Engage, command steps beyond the current band, hinge load and the FL135 crossing: 1e-12 rad."""
    rng = np.random.default_rng(3)
    params = [ElevatorServoParams(), ElevatorServoParams(i_max_a=1.2, cmd_delay_s=0.002), AileronServoParams()]
    params[2] = dataclasses.replace(params[2], cmd_delay_s=0.002)
    n, dt, steps = len(params), 1e-3, 2500
    batch = BatchServoAxis(params, n, dt, surface_rad=[-0.01, 0.0, 0.02], hinge_moment_nm=[5.0, 0.0, -3.0])
    states = [nl.initial_state(p, s, h) for p, s, h in zip(params, (-0.01, 0.0, 0.02), (5.0, 0.0, -3.0))]
    coeffs = [nl.prepare(p, dt) for p in params]
    cmd = np.repeat(rng.uniform(-0.06, 0.06, (steps // 250, n)), 250, axis=0)
    worst = {"surface": 0.0, "current": 0.0}
    flags = 0
    for k in range(steps):
        engaged = np.array([200 <= k < 2200, k >= 300, 100 <= k])
        hinge = -2000.0 * cmd[k] + 30.0 * np.sin(k * dt * 3)
        alt = np.full(n, 4000.0 + 0.2 * k)       # crosses FL135 (4114.8 m) at about k = 574
        bo = batch.step(cmd[k], hinge, alt, engaged, np.array([-0.01, 0.0, 0.02]))
        for i in range(n):
            so, states[i] = nl.step(coeffs[i], states[i], nl.AxisInputs(
                cmd_rad=float(cmd[k, i]), hinge_moment_nm=float(hinge[i]), pressure_alt_m=float(alt[i]),
                engaged=bool(engaged[i]), mech_rad=(-0.01, 0.0, 0.02)[i]), dt)
            worst["surface"] = max(worst["surface"], abs(so.surface_rad - bo.surface_rad[i]))
            worst["current"] = max(worst["current"], abs(so.current_a - bo.current_a[i]))
            assert so.saturated == bo.saturated[i] and so.reduction_active == bo.reduction_active[i], (k, i)
            assert so.rate_limited == bo.rate_limited[i] and so.torque_limited == bo.torque_limited[i]
            flags += so.saturated
    assert worst["surface"] < 1e-12 and worst["current"] < 1e-9, worst
    assert flags > 100  # the commands drive the servos into their current band


def test_batch_law_equals_the_scalar_law():
    """Three settings (one with a stick delay) through engage: the commands agree to 1e-12 rad."""
    trim = TrimInfo(tas_m_s=110.0, alt_m=4000.0, de_rad=-0.0116, theta_rad=0.059, alpha_rad=0.059,
                    k_theta=10.08, t_theta2_s=0.807)
    base = ControlParams()
    params = [dataclasses.replace(base, settings=VssSettings(cap=c, zeta_q=z, stick_delay_s=d))
              for c, z, d in ((0.9, 0.5, 0.0), (0.45, 0.25, 0.03), (0.25, 1.0, 0.0))]
    params = [dataclasses.replace(p, indi=dataclasses.replace(p.indi, rudder_servo=False)) for p in params]
    coeffs = [design_coefficients(p, trim) for p in params]
    x0 = LawInputs(tas_m_s=110.0, alt_m=4000.0, theta_rad=0.059, alpha_rad=0.059, de_rad=-0.0116)
    batch = BatchLaw(coeffs, [x0] * 3)
    states = [initial_state(c, x0) for c in coeffs]
    worst = 0.0
    for k in range(1500):
        t = k * 1e-3
        x = dataclasses.replace(
            x0, q_rad_s=0.01 * math.sin(2 * t), p_rad_s=0.02 * math.sin(3 * t), q_dot_rad_s2=0.02 * math.cos(2 * t),
            p_dot_rad_s2=0.06 * math.cos(3 * t), phi_rad=0.05 * math.sin(t), theta_rad=0.059 + 0.01 * math.sin(t),
            tas_m_s=110.0 + math.sin(t), stick_pitch=5.0 * math.sin(4 * t), stick_roll=2.0, hands_on=k > 100,
            servo_active=k >= 300, de_rad=-0.0116 + 0.002 * math.sin(5 * t), da_rad=0.001 * math.sin(6 * t),
            sat_de=700 < k < 800)
        s1 = np.array([[getattr(x, nm)] * 3 for nm in LP1_CHANNELS])
        s2 = np.array([[x.p_dot_rad_s2] * 3, [x.q_dot_rad_s2] * 3, [x.r_dot_rad_s2] * 3])
        defl = np.array([[x.da_rad] * 3, [x.de_rad] * 3, [x.dr_rad] * 3])
        out = batch.step(s1, s2, np.full(3, x.stick_pitch), np.full(3, x.stick_roll), np.full(3, x.hands_on),
                         defl, np.full(3, x.servo_active), np.full(3, x.sat_de), np.zeros(3, bool))
        for i in range(3):
            cmd, states[i], _ = law_step(coeffs[i], states[i], x, 1e-3)
            worst = max(worst, abs(cmd.de_cmd_rad - out["de_cmd_rad"][i]), abs(cmd.da_cmd_rad - out["da_cmd_rad"][i]))
    assert worst < 1e-12


@pytest.fixture(scope="module")
def bench_vs_batch(tmp_path_factory):
    cfgs = [_cfg(r) for r in RUNS]
    batch = run_batch(cfgs, record=("de_cmd_rad", "da_cmd_rad", "dr_cmd_rad", "roc_m_s", "de_saturated"),
                      record_every=10)
    bench = []
    for i, r in enumerate(RUNS):
        cfg = _cfg(r, deployment={"mode": "offline", "quantise_offline": False}, logging={"raw_frames": False})
        res = run_bench(cfg, tmp_path_factory.mktemp(f"bench{i}"), figures=False)
        series, _, _ = series_from_mcap([res.mcap_path], t0_ns=None)
        bench.append((res.summary["metrics"], series))
    return batch, bench


@pytest.mark.slow  # four offline benches beside the batch (about 8 s)
def test_batch_agrees_with_the_offline_bench(bench_vs_batch):
    """Same scenario (the default preset: three servo axes), N = 5 (one with PCH per eq. 13, one
    with its own seed, turbulence and the first-order servos):
    surface commands within 1e-9 rad,
    rate of climb within 1e-6 of its range, the servo model's saturation flag sample for sample; the
    weak servo does saturate; the rudder is commanded (the sideslip controller acts)."""
    batch, bench = bench_vs_batch
    assert all(w.cfg.rudder_servo for w in batch.worlds)
    for i, (metrics, series) in enumerate(bench):
        ct, pt, sv = series["/diag/controller"], series["/plant/truth"], series["/diag/servo"]
        n = len(ct["de_cmd_rad"])
        assert n == batch.records["de_cmd_rad"].shape[0] == 300
        np.testing.assert_allclose(batch.records["de_cmd_rad"][:, i], ct["de_cmd_rad"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(batch.records["da_cmd_rad"][:, i], ct["da_cmd_rad"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(batch.records["dr_cmd_rad"][:, i], ct["dr_cmd_rad"], rtol=0, atol=1e-9)
        assert np.ptp(ct["dr_cmd_rad"]) > 1e-6
        roc_range = np.ptp(pt["roc_m_s"])
        np.testing.assert_allclose(batch.records["roc_m_s"][:, i], pt["roc_m_s"], rtol=0, atol=1e-6 * roc_range)
        np.testing.assert_array_equal(batch.records["de_saturated"][:, i], sv["de_saturated"])
        bm = batch.metrics[i]
        # the bench's measures come from its 100 Hz log, the batch's from every tick
        assert bm["saturation"]["elevator"]["total_s"] == pytest.approx(
            metrics["saturation"]["elevator"]["total_s"], abs=0.02)
        assert bm["increment"]["elevator"]["max_requested_deg"] == pytest.approx(
            metrics["increment"]["elevator"]["max_requested_deg"], rel=0.01)
        # each way: the smaller peaks of these short runs (0.15-0.25 deg) fall between the 100 Hz
        # samples by up to 0.004 deg (the frame-rate test below agrees to 1e-5 rad)
        for key in ("requested_up_deg", "requested_down_deg", "achieved_up_deg", "achieved_down_deg"):
            assert bm["increment"]["elevator"][key] == pytest.approx(
                metrics["increment"]["elevator"][key], rel=0.01, abs=0.01), key
        # the same pilot (remnant included) and force stick: the stick frames' values agree
        for axis in ("pitch", "roll"):
            assert bm["stick"][axis]["max_abs_deg"] == pytest.approx(metrics["stick"][axis]["max_abs_deg"],
                                                                     rel=1e-6, abs=1e-9)
        # the rudder's largest achieved increment (the bench's 100 Hz log has no direction for it)
        assert bm["increment"]["rudder"]["max_achieved_deg"] == pytest.approx(
            metrics["increment"]["rudder"]["max_achieved_deg"], rel=0.02, abs=1e-4)
    for j in (2, 3):
        assert bench[j][0]["saturation"]["elevator"]["total_s"] > 0.1
        assert batch.metrics[j]["saturation"]["elevator"]["max_continuous_s"] > 0.1
    assert batch.metrics[0]["saturation"]["elevator"]["total_s"] == 0.0


@pytest.mark.parametrize("extra, key", [
    ({"scenario": {"model": "CAPR"}}, "scenario.model"),
])
def test_batch_refuses_what_it_does_not_model(extra, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        BatchBench([_cfg(extra)])


@pytest.mark.slow  # one offline bench beside the batch (about 3 s)
def test_two_axis_batch_agrees_with_the_offline_bench(tmp_path):
    """The elevator + aileron preset (no rudder servo): the batch and the bench agree as with three
    axes, and the rudder stays at its trim."""
    from vsis_hil.schema import merge

    over = merge(SHORT, RUNS[1])
    cfg = load_config("two_axis", overrides=over)
    assert not cfg.rudder_servo
    batch = run_batch([cfg], record=("de_cmd_rad", "da_cmd_rad", "dr_rad"), record_every=10)
    bcfg = load_config("two_axis", overrides=merge(over, {"deployment": {"mode": "offline", "quantise_offline": False},
                                                           "logging": {"raw_frames": False}}))
    res = run_bench(bcfg, tmp_path, figures=False)
    series, _, _ = series_from_mcap([res.mcap_path], t0_ns=None)
    ct = series["/diag/controller"]
    np.testing.assert_allclose(batch.records["de_cmd_rad"][:, 0], ct["de_cmd_rad"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(batch.records["da_cmd_rad"][:, 0], ct["da_cmd_rad"], rtol=0, atol=1e-9)
    assert np.ptp(batch.records["dr_rad"][:, 0]) == 0.0
    assert "rudder" not in batch.metrics[0]["saturation"] and "/diag/servo" in series
    assert "dr_surface_rad" not in series["/diag/servo"]


def test_combined_flag_counts_a_reversal_against_the_saturated_servo():
    """The paper's combined flag: saturated while the pilot's request opposes the aircraft's motion.
    A weak elevator servo saturates under a 1 s pull; reversing the stick to a push while the nose
    still rises (the servo saturated the other way) raises the flag until the pitch rate reverses
    (about 0.2 s here); letting the stick go instead leaves no request to oppose anything."""
    cfg = _cfg({"servo": {"elevator": {"i_max_a": 0.5}}})
    t = np.arange(3000) * 1e-3
    prog = np.zeros((len(t), 2, 2))
    prog[(t >= 1.0) & (t < 2.0), :, 0] = 8.0
    prog[t >= 2.0, 0, 0] = -8.0                 # run 0 reverses at 2 s, run 1 lets go
    reverse, let_go = (m["saturation"]["elevator"] for m in run_batch([cfg, cfg], stick_program=prog).metrics)
    assert reverse["max_continuous_s"] > 1.5 and let_go["max_continuous_s"] > 0.9
    assert reverse["combined_max_continuous_s"] > 0.15
    assert let_go["combined_max_continuous_s"] < 0.02
    for s in (reverse, let_go):
        assert s["combined_total_s"] <= s["total_s"]


def test_the_paper_hedge_form_flies_the_default_scenario():
    """``control.indi.pch_form: eq13`` over the whole default scenario (60 s, CAP 0.9, the adapting
    pilot, the torque-limited servos): engaged to the end, no servo fault, requests within the
    servos' reach. Its hedge once fed back into the acceleration fed forward, and every run
    diverged (requests of 1e284 deg, a latched fault)."""
    cfg = load_config(overrides={"control": {"indi": {"pch_form": "eq13"}}})
    res = run_batch([cfg], record=("engaged", "da_cmd_rad", "de_cmd_rad"), record_every=100)
    m = res.metrics[0]
    assert not m["servo_fault"]
    assert res.records["engaged"][-1, 0] == 1.0
    assert np.all(np.isfinite(res.records["de_cmd_rad"])) and np.all(np.isfinite(res.records["da_cmd_rad"]))
    for axis in ("elevator", "aileron"):
        assert abs(m["increment"][axis]["max_requested_deg"]) < 5.0, axis
    # it still flies the task: saturating at the task's switches like the default form
    assert m["saturation"]["elevator"]["total_s"] > 0.5
    assert m["performance_ratio"] > 0.1


def test_batch_refuses_mixed_servo_axes():
    with pytest.raises(ConfigError, match=r"servo\.rudder: run 1: expected the same servo axes"):
        BatchBench([_cfg({}), _cfg({"servo": {"rudder": None}})])


@pytest.mark.parametrize("code", [1099, 1045, 2099, 7005, 1100, 6000 + 100, "no_such_signal", True, 2.5])
def test_batch_refuses_a_record_code_it_cannot_read(code):
    """A number is a signal code only as signal_code gives it: a row inside its source, an axis on
    the servos only (the compiled loop reads without bounds checks)."""
    with pytest.raises(ConfigError, match=r"record: expected signals among .* got " + re.escape(str(code))):
        BatchBench([_cfg({})], record=[code])


def test_batch_records_a_signal_code_it_can_read():
    from vsis_hil.hq import kernel as K

    codes = [K.signal_code("plant", 44), K.signal_code("servo_out", nl.O_I_MAX, 1), K.signal_code("hold", K.H_LATCH_K)]
    res = BatchBench([_cfg({"scenario": {"duration_s": 0.05}})], record=codes, record_every=10).run()
    assert sorted(res.records) == sorted(codes)
    assert all(np.isfinite(v).all() and v.shape == (5, 1) for v in res.records.values())
    assert (res.records[codes[2]] == 0.0).all()  # no servo fault: no latch tick


def test_batch_refuses_mixed_time_lines():
    with pytest.raises(ConfigError, match=r"scenario\.duration_s: run 1: expected the same value"):
        BatchBench([_cfg({}), _cfg({"scenario": {"duration_s": 2.0}})])


@pytest.mark.slow  # one offline bench beside the batch (about 3 s)
def test_frame_rate_measures_match_the_batch_tick_for_tick(tmp_path):
    """The weak elevator servo that saturates: with the frames in the log the bench measures its
    servos at the status frames' 1 kHz, as the batch does every tick, so the saturation stretches
    agree to the tick (not to the 10 ms of the diagnostics) and the requested increment to the
    command frame's resolution (1e-5 rad)."""
    batch = run_batch([_cfg(RUNS[2])])
    cfg = _cfg(RUNS[2], deployment={"mode": "offline", "quantise_offline": False}, logging={"raw_frames": True})
    m = run_bench(cfg, tmp_path, figures=False).summary["metrics"]
    assert m["sample_rate_hz"]["servo"] == {"elevator": 1000.0, "aileron": 1000.0, "rudder": 100.0}
    bm = batch.metrics[0]
    sat, bsat = m["saturation"]["elevator"], bm["saturation"]["elevator"]
    assert sat["total_s"] > 0.1
    assert sat["combined_total_s"] > 0.01          # the combined flag rises too (noise at q = 0)
    assert sat["total_s"] == pytest.approx(bsat["total_s"], abs=1e-9)
    assert sat["max_continuous_s"] == pytest.approx(bsat["max_continuous_s"], abs=1e-9)
    for axis in ("elevator", "aileron"):
        assert m["increment"][axis]["max_requested_deg"] == pytest.approx(
            bm["increment"][axis]["max_requested_deg"], abs=math.degrees(1e-5))
        assert m["increment"][axis]["max_achieved_deg"] == pytest.approx(
            bm["increment"][axis]["max_achieved_deg"], abs=math.degrees(1e-5))
        # the combined flag from the same measured rate and logged request, stretch for stretch
        for key in ("combined_max_continuous_s", "combined_total_s"):
            assert m["saturation"][axis][key] == pytest.approx(bm["saturation"][axis][key], abs=1e-9), key
        # each way too (the requested/achieved ratio is taken per direction)
        for key in ("requested_up_deg", "requested_down_deg", "achieved_up_deg", "achieved_down_deg"):
            assert m["increment"][axis][key] == pytest.approx(bm["increment"][axis][key], abs=math.degrees(1e-5)), key
    # the rudder: the same keys in both paths; its status frame comes every 10 ticks, the batch
    # measures every tick, so a peak may fall between two frames (the rudder moves slowly: the
    # sideslip controller flies it)
    rud, brud = m["increment"]["rudder"], bm["increment"]["rudder"]
    assert set(brud) == set(rud)
    for key in ("max_achieved_deg", "achieved_up_deg", "achieved_down_deg", "max_requested_deg"):
        assert brud[key] == pytest.approx(rud[key], rel=0.02, abs=1e-4), key
    assert brud["achieved_up_deg"] >= 0.0 >= brud["achieved_down_deg"]
    assert max(brud["achieved_up_deg"], -brud["achieved_down_deg"]) == pytest.approx(brud["max_achieved_deg"], abs=1e-12)
