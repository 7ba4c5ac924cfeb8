"""The paper's qualitative results on the bench (short offline runs of the ROC task, pilot model at
2 rad/s): FULL performs worse than CAPR, and at the flight-test condition (FL130, 175 kt IAS, the
trimmed CAP 0.9 run) the achieved elevator increment is near 1 deg with a larger request. The
paper's "low CAP saturates longer than high CAP" is not reproduced by the adapting pilot (strict
xfail below).
"""

from __future__ import annotations

import pytest

from vsis_hil.bench.run import run_bench
from vsis_hil.config import load_config
from vsis_hil.schema import merge

#: five offline runs of 25 s: minutes on the 2-core machine, so the slow tier (CI runs it)
pytestmark = pytest.mark.slow

BASE = {
    "scenario": {"duration_s": 25.0, "task": {"start_s": 3.0},
                 "engage": {"sp_triggers_s": 0.2, "exp_triggers_s": 0.3, "hands_off_s": 0.5, "hands_on_s": 0.7}},
    "logging": {"raw_frames": False},
    "deployment": {"mode": "offline", "quantise_offline": False},
}
CASES = {
    "full": {},
    "capr": {"scenario": {"model": "CAPR"}},
    "cap090": {"control": {"settings": {"cap": 0.9, "zeta_q": 0.15}}},
    "cap025": {"control": {"settings": {"cap": 0.25, "zeta_q": 0.15}}},
    # the flight tests' condition: FL130 at 175 kt IAS, the trimmed CAP 0.9 run
    "fl130": {"condition": {"alt_m": 3962.0, "tas_m_s": None, "ias_m_s": 90.0},
              "control": {"settings": {"cap": 0.9, "zeta_q": 0.5}}},
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = {}
    for name, extra in CASES.items():
        cfg = load_config(overrides=merge(BASE, extra))
        out[name] = run_bench(cfg, tmp_path_factory.mktemp(name), figures=False).summary["metrics"]
    return out


def test_full_performs_worse_than_capr_with_more_control_activity(runs):
    full, capr = runs["full"], runs["capr"]
    assert full["performance_ratio"] < capr["performance_ratio"]
    assert full["pitch_control_activity_deg2"] > capr["pitch_control_activity_deg2"]
    assert capr["saturation"]["elevator"]["total_s"] == 0.0  # no actuators in CAPR


@pytest.mark.xfail(strict=True, reason=(
    "the adapting crossover pilot lowers its gain with CAP (2.5 N/(m/s) at CAP 0.9, 0.11 at 0.25) "
    "and flies low CAP gently: the elevator saturates longest at high CAP; the paper's pilots did not "
    "adapt so fully (their combined flag grew as CAP fell)"))
def test_low_cap_saturates_longer_than_high_cap(runs):
    low, high = runs["cap025"]["saturation"]["elevator"], runs["cap090"]["saturation"]["elevator"]
    assert low["max_continuous_s"] >= 0.2  # the paper's system-limit criterion
    assert low["max_continuous_s"] > high["max_continuous_s"]
    assert low["total_s"] > high["total_s"]


def test_flight_test_condition_elevator_increment_near_one_degree(runs):
    inc = runs["fl130"]["increment"]["elevator"]
    sat = runs["fl130"]["saturation"]["elevator"]
    assert sat["total_s"] > 0
    assert 0.8 <= inc["max_achieved_deg"] <= 1.5
    # the flight test asked for 2.24 deg against 1.01 achieved
    assert inc["max_requested_deg"] > 1.3 * inc["max_achieved_deg"]
    assert inc["max_requested_deg"] > 1.05 * inc["max_achieved_deg"]
