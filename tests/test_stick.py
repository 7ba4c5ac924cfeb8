"""The stick sources (``vsis_hil.stick``): scripted manoeuvres, a replayed stick file, the stick's
force feel, hands-on gating, and the crossover pilot (its loop design and its discrete response)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from vsis_hil.control.params import StickParams as LawStickParams
from vsis_hil.errors import ConfigError, InputFileError
from vsis_hil.stick import (STICK_LIMIT_DEG, CrossoverPilot, PilotAxisDesign, PilotAxisParams, RecordedStick,
                            ScriptedInput, StickFeel, StickObservation, StickParams, StickSource, design_axis,
                            mcruer_phase_margin_deg, scripted_value)

DT = 1e-3


# -- scripted manoeuvres ----------------------------------------------------------------------------

@pytest.mark.parametrize("kind, expected", [
    # (time after start in unit widths, value in amplitudes)
    ("step", [(-0.1, 0), (0, 1), (0.5, 1), (50, 1)]),
    ("pulse", [(-0.1, 0), (0, 1), (0.99, 1), (1.0, 0)]),
    ("doublet", [(-0.1, 0), (0, 1), (0.99, 1), (1.0, -1), (1.99, -1), (2.0, 0)]),
    ("3211", [(0, 1), (2.99, 1), (3.0, -1), (4.99, -1), (5.0, 1), (5.99, 1), (6.0, -1), (6.99, -1), (7.0, 0)]),
])
def test_scripted_manoeuvres(kind, expected):
    inp = ScriptedInput(kind=kind, start_s=2.0, amplitude_deg=3.0, width_s=0.5)
    for units, value in expected:
        t = 2.0 + units * 0.5
        assert scripted_value(inp, t) == pytest.approx(3.0 * value, abs=1e-12), (kind, t)


def test_the_sweep_fades_in_stays_in_amplitude_and_ends():
    inp = ScriptedInput(kind="sweep", start_s=1.0, amplitude_deg=2.0, f0_rad_s=0.5, f1_rad_s=10.0, duration_s=20.0)
    t = np.arange(0.0, 22.0, DT)
    v = np.array([scripted_value(inp, x) for x in t])
    assert np.all(np.abs(v) <= 2.0 + 1e-12)
    assert scripted_value(inp, 1.0) == 0.0 and scripted_value(inp, 21.0) == 0.0
    assert np.abs(v[(t > 3.0) & (t < 19.0)]).max() == pytest.approx(2.0, abs=0.01)
    # logarithmic: the frequency f0 exp(k tau), k = ln(f1/f0)/T, read from the half periods between
    # zero crossings (to 5 %)
    cross = t[1:][np.diff(np.signbit(v)) & (t[1:] > 2.0) & (t[1:] < 20.0)]
    gaps, mid_tau = np.diff(cross), 0.5 * (cross[1:] + cross[:-1]) - 1.0
    k = math.log(10.0 / 0.5) / 20.0
    np.testing.assert_allclose(math.pi / gaps[-8:], 0.5 * np.exp(k * mid_tau[-8:]), rtol=0.05)


# -- the stick's force feel ---------------------------------------------------------------------------

def test_force_feel():
    feel = StickFeel(travel=10.0, breakout=5.0, gradient=2.0)  # N, N per deg
    assert feel.stop_output == 20.0
    assert float(feel.deflection(6.0)) == pytest.approx(3.0) and float(feel.force(6.0)) == pytest.approx(11.0)
    assert float(feel.deflection(-6.0)) == pytest.approx(-3.0) and float(feel.force(-6.0)) == pytest.approx(-11.0)
    # past the stop the stick stays there and the force is the stop's
    assert float(feel.deflection(100.0)) == 10.0 and float(feel.force(100.0)) == pytest.approx(25.0)
    assert float(feel.force(0.0)) == 0.0
    np.testing.assert_allclose(feel.deflection(np.array([-40.0, 2.0, 40.0])), [-10.0, 1.0, 10.0])


def test_the_feel_of_the_law_stick_parameters():
    law = LawStickParams()
    pitch = StickFeel.of(law, "pitch")
    assert pitch.travel == min(law.pitch_full_travel, STICK_LIMIT_DEG)
    if law.feel == "force":
        assert (pitch.breakout, pitch.gradient) == (law.pitch_breakout_n, law.pitch_gradient_n)
    travel = StickFeel.of(dataclasses.replace(law, feel="travel"), "roll")
    assert (travel.breakout, travel.gradient) == (0.0, 1.0)


# -- stick sources -------------------------------------------------------------------------------------

def test_stick_parameters_refuse_a_replay_without_a_file_and_a_reversed_window():
    with pytest.raises(ConfigError, match="replay_file: expected a file for source 'replay', got none"):
        StickParams(source="replay")
    with pytest.raises(ConfigError, match=r"hands_off_window: expected start <= end, got \[5.0, 3.0\]"):
        StickParams(hands_off_window=(5.0, 3.0))


def test_hands_on_from_a_time_and_off_in_the_engage_window():
    src = StickSource(StickParams(source="none", hands_on_from_s=2.0, hands_off_window=(5.0, 7.0)), DT)
    assert [src.hands_on(t) for t in (1.0, 2.0, 4.9, 5.0, 6.9, 7.0)] == [False, True, True, False, False, True]
    assert src.step(6.0, StickObservation()) == (0.0, 0.0, False)


def test_scripted_inputs_add_per_axis_and_stop_at_the_travel():
    script = (ScriptedInput(axis="pitch", kind="step", start_s=1.0, amplitude_deg=20.0),
              ScriptedInput(axis="pitch", kind="step", start_s=2.0, amplitude_deg=20.0),
              ScriptedInput(axis="roll", kind="pulse", start_s=1.0, amplitude_deg=-4.0, width_s=1.0))
    src = StickSource(StickParams(source="script", script=script), DT)
    assert src.step(1.5, StickObservation()) == (20.0, -4.0, True)
    assert src.step(2.5, StickObservation()) == (STICK_LIMIT_DEG, 0.0, True)


def test_a_replayed_stick_is_interpolated_and_zero_outside_the_file(tmp_path):
    f = tmp_path / "stick.csv"
    f.write_text("t_s,pitch_deg,roll_deg,hands_on\n0,0,0,1\n1,10,-2,1\n2,0,0,0\n")
    src = StickSource(StickParams(source="replay", replay_file=str(f)), DT)
    pq, pr, hands = src.step(0.5, StickObservation())
    assert (pq, pr, hands) == (pytest.approx(5.0), pytest.approx(-1.0), True)
    assert src.step(2.0, StickObservation())[2] is False
    assert src.step(3.0, StickObservation()) == (0.0, 0.0, False)


@pytest.mark.parametrize("text, said", [
    ("t_s,pitch_deg\n0,1\n", "expected columns t_s, pitch_deg, roll_deg, missing roll_deg"),
    ("t_s,pitch_deg,roll_deg\n", "no data rows"),
    ("t_s,pitch_deg,roll_deg\n0,1,x\n", "line 2: expected numbers"),
    ("t_s,pitch_deg,roll_deg\n0,1,nan\n", "line 2: expected finite numbers"),
    ("t_s,pitch_deg,roll_deg\n0,1,0\n0,1,0\n", "line 3: time must increase, got 0.0 after 0.0"),
])
def test_a_bad_stick_file_is_refused_by_line(tmp_path, text, said):
    f = tmp_path / "stick.csv"
    f.write_text(text)
    with pytest.raises(InputFileError, match=said):
        RecordedStick.from_csv(f)


def test_a_missing_stick_file_is_named(tmp_path):
    with pytest.raises(InputFileError, match="nope.csv: stick recording not found"):
        RecordedStick.from_csv(tmp_path / "nope.csv")


# -- the crossover pilot -------------------------------------------------------------------------------

PILOT = PilotAxisDesign(gain=2.0, lead_s=0.5, lag_s=0.0, delay_s=0.2, neuromuscular_s=0.1, perception_s=0.05,
                        remnant=0.0)


def test_the_pilot_answers_an_error_after_its_delay_and_settles_at_its_gain():
    pilot = CrossoverPilot([PILOT], [dataclasses.replace(PILOT, gain=4.0)], [1], DT)
    out = np.array([pilot.step(1.0, -0.5)[:, 0] for _ in range(4000)])
    first = np.flatnonzero(np.abs(out[:, 0]) > 0)[0]
    assert first == round(PILOT.delay_s / DT)  # nothing before the delay, to the tick
    # the lead over the neuromuscular lag answers first with more than the gain, then settles
    assert out[:, 0].max() > 2.0 * 2.0
    np.testing.assert_allclose(out[-1], [2.0 * 1.0, 4.0 * -0.5], rtol=1e-6)


def test_the_remnant_is_seeded_per_run_and_has_its_standard_deviation():
    noisy = dataclasses.replace(PILOT, remnant=1.0)
    batch = CrossoverPilot([noisy] * 4, [noisy] * 4, [3, 4, 5, 6], DT)
    alone = CrossoverPilot([noisy], [noisy], [3], DT)
    b = np.array([batch.step(np.zeros(4), np.zeros(4)) for _ in range(30000)])
    a = np.array([alone.step(0.0, 0.0)[:, 0] for _ in range(30000)])
    np.testing.assert_array_equal(a, b[:, :, 0])  # a run's noise does not depend on its batch
    assert np.abs(b[:, :, 0] - b[:, :, 1]).max() > 0.5  # another seed, another remnant
    assert b.std() == pytest.approx(1.0, rel=0.1)


def test_the_adapting_pilot_crosses_over_where_asked_with_mcruers_margin():
    p = PilotAxisParams(crossover_rad_s=2.0)
    loop = design_axis(p, lambda w: 1.0 / (1j * np.asarray(w)))  # an integrator: K/s, the crossover model's
    assert loop.crossovers_rad_s == (2.0,)
    assert loop.target_phase_margin_deg == pytest.approx(90.0 - math.degrees(2.0 * (0.2 + 0.1 + 0.05)))
    assert loop.target_phase_margin_deg == pytest.approx(mcruer_phase_margin_deg(p))
    assert loop.phase_margin_deg == pytest.approx(loop.target_phase_margin_deg, abs=0.01)
    assert not loop.limited
    # the loop's gain at the crossover is one: the designed pilot times the element
    w = 2.0
    s = 1j * w
    d = loop.design
    y = (d.gain * (1 + d.lead_s * s) * np.exp(-d.delay_s * s)
         / ((1 + d.neuromuscular_s * s) * (1 + d.lag_s * s) * (1 + d.perception_s * s)))
    assert abs(y / s) == pytest.approx(1.0, rel=1e-6)


def test_a_pilot_stick_rests_while_the_task_is_off_or_the_hands_are_off():
    src = StickSource(StickParams(hands_off_window=(1.0, 2.0)), DT, design=(PILOT, PILOT))
    assert src.step(0.5, StickObservation(roc_error_m_s=3.0, task_active=False)) == (0.0, 0.0, True)
    assert src.step(1.5, StickObservation(roc_error_m_s=3.0, task_active=True)) == (0.0, 0.0, False)
    # task on, hands on: after the delay the stick moves with the error, within the travel
    pq = [src.step(3.0 + k * DT, StickObservation(roc_error_m_s=3.0, task_active=True))[0] for k in range(3000)]
    assert pq[round(PILOT.delay_s / DT) - 1] == 0.0 and pq[-1] == pytest.approx(2.0 * 3.0, rel=1e-6)
    assert max(abs(v) for v in pq) <= STICK_LIMIT_DEG
