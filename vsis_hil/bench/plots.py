"""Run figures in the style of the paper's flight-test plots (saturation periods shaded)."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

from vsis_hil.task import FT_MIN_TO_M_S, RocTaskParams


def _shade(ax, t, flag, color="tab:red", label=None):
    f = np.nan_to_num(flag) > 0.5
    if not f.any():
        return
    padded = np.concatenate(([False], f, [False]))
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    for i, (a, b) in enumerate(zip(edges[0::2], edges[1::2])):
        ax.axvspan(t[a], t[min(b, len(t) - 1)], color=color, alpha=0.18, lw=0,
                   label=label if i == 0 else None)


def run_figure(a: Mapping[str, np.ndarray], task: RocTaskParams, path: Path, *, title: str,
               trim_de_rad: float, trim_da_rad: float, roc_offset_m_s: float = 0.0) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = a["t_s"]
    fig, axes = plt.subplots(5, 2, figsize=(13, 12), sharex=True)
    fig.suptitle(title)
    sat_e, sat_a = a["de_saturated"], a["da_saturated"]
    # pitch column
    ax = axes[0, 0]
    cmd = np.array([task.command_m_s(x) + (roc_offset_m_s if task.active(x) else 0.0) for x in t]) / FT_MIN_TO_M_S
    ax.plot(t, a["roc_m_s"] / FT_MIN_TO_M_S, label="rate of climb")
    ax.plot(t, cmd, "k--", lw=1, label="command")
    band = task.band_frac * np.abs(cmd)
    ax.fill_between(t, cmd - band, cmd + band, color="tab:green", alpha=0.2, label=f"±{task.band_frac:.0%} band")
    ax.set_ylabel("ROC [ft/min]")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[1, 0]
    ax.plot(t, np.degrees(a["theta_rad"]), label="θ")
    ax.plot(t, np.degrees(a["theta_ref_rad"]), "--", label="θ reference")
    ax.set_ylabel("pitch [deg]")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[2, 0]
    ax.plot(t, np.degrees(a["de_req_rad"] - trim_de_rad), label="δe requested (INDI)", alpha=0.8)
    ax.plot(t, np.degrees(a["de_cmd_rad"] - trim_de_rad), label="δe commanded", alpha=0.8)
    ax.plot(t, np.degrees(a["de_rad"] - trim_de_rad), label="δe achieved")
    ax.set_ylabel("δe − trim [deg]")
    _shade(ax, t, sat_e, label="saturated")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[3, 0]
    ax.plot(t, a["de_current_a"], label="servo current")
    ax.plot(t, a["de_i_max_a"], "k:", lw=1, label="band edge ±I_max")
    ax.plot(t, -a["de_i_max_a"], "k:", lw=1)
    _shade(ax, t, sat_e)
    ax.set_ylabel("elevator servo [A]")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[4, 0]
    ax.plot(t, a["stick_pitch_deg"], label="pitch stick")
    ax.set_ylabel("pilot input [deg]")
    ax.set_xlabel("time [s]")
    # roll column
    ax = axes[0, 1]
    ax.plot(t, np.degrees(a["beta_rad"]), label="β")
    ax.set_ylabel("sideslip [deg]")
    ax = axes[1, 1]
    ax.plot(t, np.degrees(a["phi_rad"]), label="φ")
    ax.plot(t, np.degrees(a["phi_ref_rad"]), "--", label="φ reference")
    ax.set_ylabel("bank [deg]")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[2, 1]
    ax.plot(t, np.degrees(a["da_req_rad"] - trim_da_rad), label="δa requested (INDI)", alpha=0.8)
    ax.plot(t, np.degrees(a["da_cmd_rad"] - trim_da_rad), label="δa commanded", alpha=0.8)
    ax.plot(t, np.degrees(a["da_rad"] - trim_da_rad), label="δa achieved")
    _shade(ax, t, sat_a, label="saturated")
    ax.set_ylabel("δa − trim [deg]")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[3, 1]
    ax.plot(t, a["da_current_a"], label="servo current")
    ax.plot(t, a["da_i_max_a"], "k:", lw=1, label="band edge ±I_max")
    ax.plot(t, -a["da_i_max_a"], "k:", lw=1)
    _shade(ax, t, sat_a)
    ax.set_ylabel("aileron servo [A]")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[4, 1]
    ax.plot(t, a["stick_roll_deg"], label="roll stick")
    ax.set_ylabel("pilot input [deg]")
    ax.set_xlabel("time [s]")
    for axrow in axes:
        for ax in axrow:
            ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
