"""Levels, saturation bands and the charts (files produced and not blank)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vsis_hil.errors import ConfigError
from vsis_hil.hq.charts import cap_zeta_chart, conditions_chart, limits_chart
from vsis_hil.hq.levels import cap_zeta_level, delay_level, roll_level
from vsis_hil.hq.limits import LIMIT_S, LimitMap, band_index


@pytest.mark.parametrize("cap, zeta, cat, level", [
    (0.45, 0.5, "A", 1), (0.25, 0.5, "A", 2), (0.25, 0.5, "B", 1), (0.9, 0.25, "A", 2), (0.9, 0.15, "A", 3),
    (0.9, 0.1, "A", 4), (0.1, 0.5, "B", 1), (0.1, 0.5, "C", 2), (0.04, 0.5, "C", 3), (0.9, 1.5, "C", 2),
    (0.9, 1.5, "B", 1), (12.0, 0.5, "A", 3),
])
def test_cap_zeta_levels_follow_design_3(cap, zeta, cat, level):
    assert cap_zeta_level(cap, zeta, cat) == level


def test_delay_and_roll_levels():
    assert [delay_level(t) for t in (0.05, 0.10, 0.15, 0.22, 0.3)] == [1, 1, 2, 3, 4]
    assert [roll_level(t, "A") for t in (1.0, 1.4, 2.0, 5.0, 12.0)] == [1, 1, 2, 3, 4]
    with pytest.raises(ConfigError, match="category: expected one of A, B, C, got 'D'"):
        cap_zeta_level(0.5, 0.5, "D")


@pytest.mark.parametrize("longest, total, band", [
    (0.0, 0.0, 0), (0.05, 0.1, 1), (LIMIT_S, 0.3, 2), (0.45, 0.9, 2), (0.5, 0.9, 3), (0.1, 3.0, 3),
    (2.0, 2.5, 4), (math.nan, math.nan, -1),
])
def test_saturation_bands(longest, total, band):
    assert band_index(longest, total, task_s=30.0) == band


def _map(kind="settings"):
    rng = np.random.default_rng(0)
    x = [0.1, 0.2, 0.4, 0.8, 1.6] if kind == "settings" else [80.0, 100.0, 120.0, 140.0]
    y = [0.1, 0.25, 0.6, 1.5] if kind == "settings" else [2000.0, 3500.0, 4500.0]
    shape = (2 if kind == "settings" else 1, len(y), len(x))
    longest = rng.uniform(0, 3, shape)
    longest[..., 0, 0] = math.nan if kind == "conditions" else longest[..., 0, 0]
    return LimitMap(kind=kind, x_name="x", y_name="y", x=x, y=y, crossovers=[1.0, 2.0][:shape[0]],
                    longest_s=longest, total_s=longest * 1.5, combined_longest_s=longest / 2,
                    performance_ratio=np.full(shape, 0.3), max_requested_deg=np.full(shape, 1.0), task_s=30.0,
                    fixed={"alt_m": 4000.0, "tas_m_s": 110.0, "cap": 0.45, "zeta_q": 0.5},
                    reduction_alt_m=4114.8 if kind == "conditions" else None)


def _non_trivial(path):
    import matplotlib.image as mpimg

    assert path.stat().st_size > 20_000
    img = mpimg.imread(path)
    colours = np.unique((img[..., :3] * 255).astype(np.uint8).reshape(-1, 3), axis=0)
    assert len(colours) > 100 and img[..., :3].std() > 0.05


@pytest.mark.slow  # 15 s of the default tier's 4 min budget; CI's slow tier runs it
def test_charts_are_written_and_not_blank(tmp_path):
    p = cap_zeta_chart(tmp_path / "cz.png", [(0.9, 0.15), (0.45, 0.5)], [(0.7, 0.16), (0.33, 0.44)],
                       capr=[(0.9, 0.15), (0.45, 0.5)], bare=(0.48, 0.53))
    _non_trivial(p)
    _non_trivial(limits_chart(tmp_path / "lim.png", _map()))
    _non_trivial(conditions_chart(tmp_path / "cond.png", _map("conditions")))
