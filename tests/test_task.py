"""The evaluation tasks and their measures (``vsis_hil.task``): the commanded rate of climb and bank
the pilot flies, and the numbers a run reports from them (performance ratio, longest flag, NRMS)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vsis_hil.task import FT_MIN_TO_M_S, RocTaskParams, longest_run_s, normalised_rms, performance_ratio

#: 1000 ft/min in m/s, exactly (1000 * 0.3048 / 60)
ROC_1000_FT_MIN = 5.08


def test_one_thousand_feet_per_minute():
    assert 1000.0 * FT_MIN_TO_M_S == pytest.approx(ROC_1000_FT_MIN, rel=1e-12)


def test_the_rate_of_climb_task_switches_every_period_climb_first():
    task = RocTaskParams(start_s=5.0, switch_s=10.0)
    assert task.command_m_s(4.999) == 0.0 and not task.active(4.999)
    assert task.active(5.0)
    for t, sign in ((5.0, 1), (14.999, 1), (15.0, -1), (24.999, -1), (25.0, 1), (35.0, -1)):
        assert task.command_m_s(t) == pytest.approx(sign * ROC_1000_FT_MIN, rel=1e-12), t
    assert task.bank_command_rad(20.0) == 0.0  # the pitch task commands no bank


def test_descent_first_and_another_rate():
    task = RocTaskParams(start_s=0.0, switch_s=4.0, first="descent", roc_ft_min=500.0)
    assert task.command_m_s(1.0) == pytest.approx(-ROC_1000_FT_MIN / 2, rel=1e-12)
    assert task.command_m_s(5.0) == pytest.approx(ROC_1000_FT_MIN / 2, rel=1e-12)


def test_the_bank_task_captures_right_then_left_and_commands_no_climb():
    task = RocTaskParams(kind="bank", start_s=2.0, switch_s=8.0, bank_deg=30.0)
    assert task.bank_command_rad(1.0) == 0.0
    assert task.bank_command_rad(2.0) == pytest.approx(math.radians(30.0), rel=1e-12)
    assert task.bank_command_rad(10.0) == pytest.approx(-math.radians(30.0), rel=1e-12)
    assert task.command_m_s(5.0) == 0.0
    assert task.active(2.0)


def test_no_task_is_never_active():
    task = RocTaskParams(kind="none")
    assert not task.active(100.0)
    assert task.command_m_s(100.0) == 0.0 and task.bank_command_rad(100.0) == 0.0


@pytest.mark.parametrize("flag, expected_ticks", [
    ([0, 1, 1, 0, 1, 1, 1, 0], 3),
    ([1, 1, 0, 0, 0, 1], 2),   # a run at the start
    ([0, 0, 1, 1, 1, 1], 4),   # a run to the end
    ([1, 1, 1], 3),
    ([0, 0, 0], 0),
    ([], 0),
])
def test_longest_run(flag, expected_ticks):
    assert longest_run_s(np.array(flag, dtype=bool), 1e-3) == pytest.approx(expected_ticks * 1e-3, abs=1e-15)


def test_performance_ratio_counts_task_time_inside_the_band():
    cmd = np.full(8, 4.0)
    # band 0.25 of 4 m/s = 1 m/s; the edge counts as inside
    roc = np.array([4.0, 4.9, 5.0, 3.0, 5.5, 2.0, 9.0, 4.0])
    active = np.array([1, 1, 1, 1, 1, 1, 0, 0], dtype=bool)
    # active samples: 4.0, 4.9, 5.0 (edge), 3.0 (edge) inside; 5.5, 2.0 outside -> 4 of 6
    assert performance_ratio(roc, cmd, 0.25, active) == pytest.approx(4 / 6, rel=1e-12)
    assert math.isnan(performance_ratio(roc, cmd, 0.25, np.zeros(8, dtype=bool)))


def test_normalised_rms():
    t = np.linspace(0.0, 10.0, 1001)
    ref = np.sin(t)
    assert normalised_rms(0.1 * ref, ref) == pytest.approx(0.1, rel=1e-12)
    assert normalised_rms(np.zeros_like(ref), ref) == 0.0
    assert math.isnan(normalised_rms(ref, np.zeros_like(ref)))


@pytest.mark.parametrize("params", [RocTaskParams(), RocTaskParams(first="descent", start_s=2.5, switch_s=7.0),
                                    RocTaskParams(kind="bank", bank_deg=20.0), RocTaskParams(kind="none")])
def test_the_time_line_is_the_per_tick_commands(params):
    """The batch and the compiled engine take the task's commands for a whole run at once: the same
    values as asking tick by tick, to the bit, over a minute at 1 kHz."""
    t = np.arange(60_000) * 1e-3
    active, roc, bank = params.time_line(t)
    assert active.tolist() == [params.active(x) for x in t]
    assert roc.tolist() == [params.command_m_s(x) for x in t]
    assert bank.tolist() == [params.bank_command_rad(x) for x in t]
