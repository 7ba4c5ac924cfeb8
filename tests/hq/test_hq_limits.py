"""The system-limit map: where along CAP the elevator saturates; the cache; the condition map; Dask."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from vsis_hil.config import load_config
from vsis_hil.hq.distribute import map_batches, split
from vsis_hil.hq.limits import LIMIT_S, conditions_map, settings_map

#: the compressed engage sequence and an early task, so a 12.5 s run has the climb and one switch
QUICK = {"scenario": {"task": {"start_s": 1.0},
                      "engage": {"sp_triggers_s": 0.2, "exp_triggers_s": 0.3, "hands_off_s": 0.5, "hands_on_s": 0.7}}}
CAPS = [0.1, 0.3, 1.0]


@pytest.fixture(scope="module")
def coarse(tmp_path_factory):
    cache = tmp_path_factory.mktemp("cache")
    base = load_config(overrides=QUICK)
    t0 = time.perf_counter()
    m = settings_map(base, CAPS, [0.5], [2.0], duration_s=12.5, cache_dir=cache)
    return base, cache, m, time.perf_counter() - t0


@pytest.mark.slow  # a coarse limits map (about 11 s)
def test_both_ends_of_the_cap_range_saturate(coarse):
    """Crossover 2 rad/s, zeta 0.5, the climb and one switch: with the servos calibrated at the
    experiment's condition (about 1 deg of elevator) and the adapting pilot, CAP 1.0 (the stiff
    reference asks for the most elevator at the switch) and CAP 0.1 (the sluggish one needs it
    longest: the most saturated time) both pass the 0.2 s criterion; CAP 0.3 between them does not."""
    _, _, m, _ = coarse
    longest, total = m.longest_s[0, :, 0], m.total_s[0, :, 0]
    assert longest[0] >= LIMIT_S and longest[2] >= LIMIT_S > longest[1]
    assert total[0] > total[2] > total[1]
    assert m.max_requested_deg[0, 2, 0] > m.max_requested_deg[0, 0, 0] > m.max_requested_deg[0, 1, 0]
    assert m.bands[0, 0, 0] >= 2 and m.bands[0, 2, 0] >= 2 and m.bands[0, 1, 0] <= 1


@pytest.mark.slow  # a coarse limits map (about 11 s)
def test_the_cache_makes_a_replot_instant(coarse, monkeypatch):
    """A second map of the same inputs comes from the cache file: nothing is flown."""
    import vsis_hil.hq.limits as lim

    base, cache, m, _ = coarse
    files = list(cache.glob("limits-*.json"))
    assert len(files) == 1 and m.key in files[0].name and not m.from_cache
    flown = []
    monkeypatch.setattr(lim, "_run_grid", lambda cfgs, **kw: flown.append(len(cfgs)) or [
        dict(lim._NAN_RESULT, error="not flown") for _ in cfgs])
    again = settings_map(base, CAPS, [0.5], [2.0], duration_s=12.5, cache_dir=cache)
    assert flown == []
    assert again.from_cache and again.key == m.key
    np.testing.assert_array_equal(again.longest_s, m.longest_s)
    doc = json.loads(files[0].read_text())
    assert doc["x"] == [0.5] and doc["y"] == CAPS and doc["crossovers"] == [2.0]


@pytest.mark.slow  # a coarse limits map (about 11 s)
def test_a_changed_input_misses_the_cache(coarse, monkeypatch):
    base, cache, m, _ = coarse
    import vsis_hil.hq.limits as lim

    flown = []
    monkeypatch.setattr(lim, "_run_grid", lambda cfgs, **kw: flown.append(len(cfgs)) or [
        dict(lim._NAN_RESULT, error="not flown") for _ in cfgs])
    other = settings_map(base, CAPS, [0.5], [2.0], duration_s=12.0, cache_dir=cache)
    assert flown == [3] and other.key != m.key and not other.from_cache


def test_split_and_local_map():
    assert split(list(range(5)), 2) == [[0, 1], [2, 3], [4]]
    assert map_batches(sum, split(list(range(5)), 2), workers=1) == [1, 5, 4]
    assert map_batches(sum, split(list(range(5)), 2), workers=2) == [1, 5, 4]


@pytest.mark.dask
def test_dask_runs_the_same_batches():
    pytest.importorskip("distributed", reason="the optional 'dask' extra is not installed (pip install 'vsis-hil[dask]')")
    base = load_config(overrides=QUICK)
    serial = settings_map(base, [0.1], [0.5], [2.0], duration_s=3.0)
    on_dask = settings_map(base, [0.1], [0.5], [2.0], duration_s=3.0, scheduler="local", workers=1)
    np.testing.assert_array_equal(on_dask.longest_s, serial.longest_s)


@pytest.mark.slow
def test_condition_map_shows_the_fl135_torque_reduction(tmp_path):
    """Same settings just below and above FL135: the reduced band saturates longer above it."""
    base = load_config(overrides=QUICK)
    m = conditions_map(base, [4000.0, 4250.0], [110.0], [2.0], cap=0.25, zeta_q=0.5, duration_s=12.5)
    below, above = m.longest_s[0, 0, 0], m.longest_s[0, 1, 0]
    assert above > below
    assert m.reduction_alt_m == pytest.approx(4114.8)
