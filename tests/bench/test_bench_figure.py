"""The run figure: the task's and the active axes' panels, idle axes as one line of text each,
engage events marked, a small palette PNG."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from PIL import Image

from vsis_hil.bench.plots import IDLE_DEG, axes_shown, engage_marks, run_figure
from vsis_hil.task import RocTaskParams

TRIM_DE, TRIM_DA = -0.02, 0.001


def series(n=2000, dt=0.01, roll_deg=0.0, seed=1):
    """A longitudinal run on the 100 Hz grid: the elevator working and saturating, the aileron and
    rudder at trim with quantisation-sized noise, unless ``roll_deg`` swings the aileron."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    w = 2 * math.pi * 0.2
    de = TRIM_DE + math.radians(1.5) * np.sin(w * t)
    da = TRIM_DA + math.radians(roll_deg) * np.sin(w * t) + rng.normal(0, 1e-5, n)
    sat = (np.abs(de - TRIM_DE) > math.radians(1.4)).astype(float)
    z = np.zeros(n)
    return {
        "t_s": t, "roc_m_s": 5 * np.sin(w * t), "theta_rad": 0.06 + 0.02 * np.sin(w * t), "phi_rad": z + 1e-4,
        "q_rad_s": 0.02 * w * np.cos(w * t), "p_rad_s": rng.normal(0, 1e-5, n), "r_rad_s": z, "beta_rad": z + 2e-4,
        "de_rad": de, "da_rad": da, "dr_rad": z + 0.003 + rng.normal(0, 1e-6, n),
        "de_cmd_rad": de * 1.1, "de_req_rad": de * 1.2, "da_cmd_rad": da, "da_req_rad": da, "dr_cmd_rad": z + 0.003,
        "theta_ref_rad": 0.06 + 0.021 * np.sin(w * t), "phi_ref_rad": z, "theta_dot_ref_rad_s": 0.021 * w * np.cos(w * t),
        "u_req_q_rad": -np.sin(w * t), "u_req_p_rad_s": z, "stick_pitch_deg": 5 * np.sin(w * t), "stick_roll_deg": z,
        "de_current_a": 1.8 * np.sin(w * t), "da_current_a": rng.normal(0, 0.01, n), "dr_current_a": z + 0.02,
        "de_i_max_a": z + 1.8, "da_i_max_a": z + 2.0, "dr_i_max_a": z + 2.0,
        "de_saturated": sat, "da_saturated": z, "dr_saturated": z,
    }


ROC = RocTaskParams()
BANK = RocTaskParams(kind="bank")


def test_idle_axes_collapse_into_one_line_each():
    a = series()
    shown, idle = axes_shown(a, ROC, TRIM_DE, TRIM_DA)
    assert shown == ["pitch"]
    assert len(idle) == 2
    m = re.fullmatch(r"roll: δa within ±([0-9.]+) deg of trim, current within ±([0-9.]+) A, never saturated; "
                     r"φ within ±([0-9.]+) deg", idle[0])
    assert m, idle[0]
    da, i, phi = map(float, m.groups())
    assert da == pytest.approx(np.degrees(np.max(np.abs(a["da_rad"] - TRIM_DA))), abs=1e-3)
    assert i == pytest.approx(np.max(np.abs(a["da_current_a"])), abs=0.01)
    assert phi == pytest.approx(np.degrees(1e-4), abs=1e-3)
    m = re.fullmatch(r"yaw: δr within ±([0-9.]+) deg of trim, current within ±0.02 A, never saturated; "
                     r"β within ±0.011 deg", idle[1])
    assert m and float(m.group(1)) == pytest.approx(0.0, abs=1e-3), idle[1]


def test_an_axis_that_moves_or_saturates_or_flies_the_task_is_shown():
    assert axes_shown(series(roll_deg=2 * IDLE_DEG), ROC, TRIM_DE, TRIM_DA)[0] == ["pitch", "roll"]
    assert axes_shown(series(roll_deg=0.5 * IDLE_DEG), ROC, TRIM_DE, TRIM_DA)[0] == ["pitch"]
    a = series()
    a["da_saturated"] = a["da_saturated"].copy()
    a["da_saturated"][100] = 1.0  # a servo that saturated once did something, however little it moved
    assert "roll" in axes_shown(a, ROC, TRIM_DE, TRIM_DA)[0]
    assert axes_shown(series(), BANK, TRIM_DE, TRIM_DA)[0] == ["pitch", "roll"]


def test_engage_and_disengage_are_the_interlocks_transitions_through_active():
    events = [{"name": "interlock", "from": "DECLUTCHED", "to": "ARMED", "t_s": 1.5},
              {"name": "interlock", "from": "ARMED", "to": "ACTIVE", "t_s": 2.0},
              {"event": "e2e_fault", "t_s": 3.0},
              {"name": "interlock", "from": "ACTIVE", "to": "DECLUTCHED", "t_s": 9.25}]
    assert engage_marks(events) == [(2.0, "engaged"), (9.25, "disengaged")]


def test_the_figure_is_a_small_palette_png_sized_by_its_panels(tmp_path):
    events = [{"name": "interlock", "from": "ARMED", "to": "ACTIVE", "t_s": 2.0}]
    longitudinal = run_figure(series(), ROC, tmp_path / "lon.png", title="lon", trim_de_rad=TRIM_DE,
                              trim_da_rad=TRIM_DA, events=events)
    both = run_figure(series(roll_deg=3.0), ROC, tmp_path / "both.png", title="both", trim_de_rad=TRIM_DE,
                      trim_da_rad=TRIM_DA, events=events)
    with Image.open(longitudinal) as lon, Image.open(both) as bo:
        assert lon.mode == "P" and len(lon.getcolors()) <= 64
        # the roll axis's four panels make the figure taller; the idle axes' text does not
        assert bo.height > 1.4 * lon.height and bo.width == lon.width
    assert longitudinal.stat().st_size < 80_000


@pytest.mark.parametrize("missing", ["dr_rad", "dr_saturated"])
def test_a_run_without_a_rudder_servo_has_no_yaw_line(tmp_path, missing):
    a = series()
    a[missing] = np.full_like(a["t_s"], np.nan)
    shown, idle = axes_shown(a, ROC, TRIM_DE, TRIM_DA)
    assert shown == ["pitch"] and [line.split(":")[0] for line in idle] == ["roll"] + (["yaw"] if missing == "dr_saturated" else [])
