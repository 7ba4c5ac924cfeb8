"""The pilot model and the force stick: McRuer's adapting crossover pilot, its discrete form shared
by the stick node and the batch path, the seeded remnant, and the stick's force feel read back by
the law."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from vsis_hil.bench.world import build_world, stick_feels
from vsis_hil.cli import main
from vsis_hil.config import load_config
from vsis_hil.control.law import ControlLaw, LawInputs
from vsis_hil.control.params import ControlParams, StickParams, TrimInfo
from vsis_hil.stick import (CrossoverPilot, PilotAxisDesign, PilotAxisParams, StickFeel, design_axis,
                            mcruer_phase_margin_deg, pilot_shape)

DT = 1e-3
#: the experiment's matrix (paper section IV): CAP at zeta_q 0.5
MATRIX_CAPS = (0.9, 0.45, 0.25)


@pytest.fixture(scope="module")
def worlds():
    return {cap: build_world(load_config(overrides={"control": {"settings": {"cap": cap, "zeta_q": 0.5}}}))
            for cap in MATRIX_CAPS}


@pytest.mark.parametrize("cap", MATRIX_CAPS)
def test_adapting_pilot_keeps_30_deg_phase_margin_at_every_cap_of_the_matrix(worlds, cap):
    """The issue's acceptance: phase margin >= 30 deg at the configured 2 rad/s crossover, with the
    open loop crossing exactly there (one crossing only)."""
    loop = worlds[cap].pilot_loops[0]
    assert loop.crossover_rad_s == 2.0 and loop.equalisation == "lead"
    assert loop.phase_margin_deg >= 30.0 and loop.min_phase_margin_deg >= 30.0
    assert loop.crossovers_rad_s == pytest.approx((2.0,), abs=2e-3)
    assert loop.gain_margin_db > 2.0


def test_the_pilot_adapts_its_lead_to_the_controlled_element(worlds):
    """Lower CAP puts the short period near the crossover: the pilot generates more lead, up to its
    limit, and reaches McRuer's margin (90 deg - w_c tau_e) wherever its lead suffices."""
    loops = [worlds[cap].pilot_loops[0] for cap in MATRIX_CAPS]
    leads = [lp.design.lead_s for lp in loops]
    assert leads[0] < leads[1] < leads[2] == pytest.approx(5.0)
    p = PilotAxisParams()
    target = mcruer_phase_margin_deg(p)
    assert target == pytest.approx(90.0 - math.degrees(2.0 * (0.2 + 0.1 + 0.05)))
    for lp in loops[:2]:
        assert not lp.limited and lp.phase_margin_deg == pytest.approx(target, abs=0.1)
    assert loops[2].limited and 30.0 <= loops[2].phase_margin_deg < target


def test_pilot_equalises_with_a_lag_where_the_element_has_phase_to_spare():
    """A gain-like element (Y_c = K/(1 + 0.5 s)) wants an integrating pilot: the adapting pilot
    picks a lag; the open loop crosses over at w_c with McRuer's margin."""
    p = PilotAxisParams(crossover_rad_s=1.0)
    element = lambda w: 3.0 / (1 + 0.5j * w)  # noqa: E731
    loop = design_axis(p, element)
    assert loop.equalisation == "lag" and loop.design.lead_s == 0.0 and loop.design.lag_s > 0.5
    assert not loop.limited
    assert loop.phase_margin_deg == pytest.approx(loop.target_phase_margin_deg, abs=0.1)
    w = np.array([1.0])
    assert abs(loop.design.gain * pilot_shape(w, loop.design)[0] * element(w)[0]) == pytest.approx(1.0, rel=1e-9)
    # beyond max_lag_s the margin falls short of the target, and the design says so
    short = design_axis(dataclasses.replace(p, max_lag_s=0.5), element)
    assert short.limited and short.design.lag_s == pytest.approx(0.5)
    assert short.phase_margin_deg > loop.phase_margin_deg


def test_fixed_equalisation_flies_the_configured_lead():
    p = PilotAxisParams(equalisation="fixed", lead_s=0.5, lag_s=0.2)
    loop = design_axis(p, lambda w: 2.0 / (1j * w))
    assert (loop.equalisation, loop.design.lead_s, loop.design.lag_s) == ("fixed", 0.5, 0.2)
    assert loop.target_phase_margin_deg is None


def test_discrete_pilot_has_the_designed_frequency_response(worlds):
    """The 1 kHz pilot (perception lag, delay line, Tustin lead and lag) driven by a sine at the
    crossover gives the designed gain and phase within 1 % and 1 deg."""
    design = worlds[0.45].pilot_loops[0].design
    design = dataclasses.replace(design, lag_s=0.3)   # the lag section too
    pilot = CrossoverPilot([design], [design], [1], DT)
    w = 2.0
    t = np.arange(int(40.0 / DT)) * DT
    out = np.array([pilot.step(np.array([math.sin(w * tk)]), np.array([0.0]))[0, 0] for tk in t])
    tail = t > 20.0
    basis = np.stack([np.sin(w * t[tail]), np.cos(w * t[tail])], axis=1)
    a, b = np.linalg.lstsq(basis, out[tail], rcond=None)[0]
    got = complex(a, b)
    want = design.gain * pilot_shape(np.array([w]), design)[0]
    assert abs(got) == pytest.approx(abs(want), rel=0.01)
    assert math.degrees(np.angle(got / want)) == pytest.approx(0.0, abs=1.0)


def test_remnant_is_seeded_per_run_and_independent_of_the_batch():
    d = PilotAxisDesign(gain=2.0, lead_s=1.0, lag_s=0.0, delay_s=0.2, neuromuscular_s=0.1, perception_s=0.05,
                        remnant=0.5)
    quiet = dataclasses.replace(d, remnant=0.0)

    def fly(designs, seeds, n=3000):
        pilot = CrossoverPilot(designs, designs, seeds, DT)
        return np.array([pilot.step(np.zeros(len(seeds)), np.zeros(len(seeds))) for _ in range(n)])

    one = fly([d], [11])
    assert np.std(one[:, 0, 0]) == pytest.approx(0.5, rel=0.25)        # the requested standard deviation
    np.testing.assert_array_equal(one, fly([d], [11]))                 # seeded
    assert not np.array_equal(one, fly([d], [12]))
    pair = fly([quiet, d], [5, 11])                                    # its own generator per run
    np.testing.assert_array_equal(pair[:, :, 1], one[:, :, 0])
    assert not pair[:, :, 0].any()


def test_force_stick_round_trip_through_the_law():
    """The pilot's force beyond the breakout moves the stick along its gradient; the law reads that
    deflection back as the same force, per force unit, up to the stop."""
    sp = StickParams()
    feel = StickFeel.of(sp, "pitch")
    assert (feel.travel, feel.breakout, feel.gradient, feel.stop_output) == (20.0, 1.0, 1.0, 20.0)
    law = ControlLaw(ControlParams(stick=sp),
                     TrimInfo(tas_m_s=110.0, alt_m=4000.0, k_theta=10.0, t_theta2_s=0.8))
    x = LawInputs(tas_m_s=110.0, ias_m_s=90.0, alt_m=4000.0, hands_on=True)
    law.reset(x)
    for u, want in ((0.5, 0.5), (-0.99, -0.99), (3.0, 3.0), (-7.5, -7.5), (20.0, 20.0), (40.0, 20.0)):
        defl = float(feel.deflection(u))
        _, d = law.step(dataclasses.replace(x, stick_pitch=round(defl, 3)), DT)   # the frame's 0.001 deg
        assert d["u_req_q_rad"] == pytest.approx(0.0125 * want / sp.pitch_force_unit_n, abs=0.0125 * 1e-3)
    # the force on the stick: the breakout in the direction pushed, the stop force at most
    np.testing.assert_allclose(feel.force(np.array([0.5, -3.0, 40.0])), [1.5, -4.0, 21.0])


def test_bench_json_reports_the_pilot_and_its_margins(tmp_path, capsys):
    rc = main(["bench", "--mode", "offline", "--duration", "7", "--no-figures", "--quiet", "--json",
               "--out", str(tmp_path), "--set", "logging.raw_frames=false"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    pilot = doc["pilot"]
    assert pilot["output_unit"] == "N"
    pitch = pilot["pitch"]
    assert pitch["phase_margin_deg"] >= 30.0 and pitch["crossover_rad_s"] == 2.0
    assert set(pitch["design"]) == {"gain", "lead_s", "lag_s", "delay_s", "neuromuscular_s", "perception_s",
                                    "remnant", "command_lag_s"}
    assert pitch["design"]["gain"] == pytest.approx(doc["trim"]["pilot_gain_pitch"])
    assert set(doc["metrics"]["stick"]) == {"pitch", "roll"}
    assert 0.0 <= doc["metrics"]["stick"]["pitch"]["at_stop_frac"] <= 1.0


def test_stick_feels_follow_the_configuration():
    cfg = load_config(overrides={"control": {"stick": {"feel": "travel"}}})
    q, r = stick_feels(cfg)
    assert (q.breakout, q.gradient, q.travel) == (0.0, 1.0, 20.0)
    cfg = load_config(overrides={"control": {"stick": {"pitch_full_travel": 40.0}}})
    assert stick_feels(cfg)[0].travel == 30.0   # the stick frame's range


@pytest.fixture(scope="module")
def matrix_runs():
    """The default 60 s scenario at the matrix's three CAPs, on the batch path (the node path's
    pilot, stick and law: tests/hq/test_hq_batch.py holds the two equal)."""
    from vsis_hil.hq.batch import run_batch

    cfgs = [load_config(overrides={"control": {"settings": {"cap": cap, "zeta_q": 0.5}}}) for cap in MATRIX_CAPS]
    return dict(zip(MATRIX_CAPS, run_batch(cfgs).metrics))


@pytest.mark.slow  # three 60 s runs of the default scenario (about a minute on the batch path)
def test_default_runs_keep_the_pilot_off_the_stops_and_saturate_the_elevator(matrix_runs):
    """The issue's acceptance on the default runs: the pilot at a stick stop < 5 % of task time at
    every CAP of the matrix; the trimmed CAP 0.9 run (the default) requests about the flight test's
    2.2 deg of elevator increment (+-0.3 deg) against about the 1 deg authority, so the elevator
    saturates."""
    for cap, m in matrix_runs.items():
        for axis in ("pitch", "roll"):
            assert m["stick"][axis]["at_stop_frac"] < 0.05, (cap, axis, m["stick"])
    default = matrix_runs[0.9]
    inc = default["increment"]["elevator"]
    assert inc["max_requested_deg"] == pytest.approx(2.2, abs=0.3)
    assert inc["max_requested_deg"] > 1.3 * inc["max_achieved_deg"]
    assert default["saturation"]["elevator"]["total_s"] > 0.5
    assert default["saturation"]["elevator"]["max_continuous_s"] > 0.2
