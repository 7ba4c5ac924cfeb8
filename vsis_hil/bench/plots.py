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


def _surface_panels(ax_defl, ax_current, t, a, short: str, symbol: str, servo: str, trim_rad: float) -> None:
    """One axis: surface requested / commanded / achieved from trim, and its servo current in the band."""
    sat = a[f"{short}_saturated"]
    for key, label, alpha in (("req", "requested (INDI)", 0.8), ("cmd", "commanded", 0.8), ("", "achieved", 1.0)):
        name = f"{short}_{key}_rad" if key else f"{short}_rad"
        ax_defl.plot(t, np.degrees(a[name] - trim_rad), label=f"{symbol} {label}", alpha=alpha)
    _shade(ax_defl, t, sat, label="saturated")
    ax_defl.set_ylabel(f"{symbol} − trim [deg]")
    ax_defl.legend(loc="upper right", fontsize=8)
    ax_current.plot(t, a[f"{short}_current_a"], label="servo current")
    ax_current.plot(t, a[f"{short}_i_max_a"], "k:", lw=1, label="band edge ±I_max")
    ax_current.plot(t, -a[f"{short}_i_max_a"], "k:", lw=1)
    _shade(ax_current, t, sat)
    ax_current.set_ylabel(f"{servo} servo [A]")
    ax_current.legend(loc="upper right", fontsize=8)


def run_figure(a: Mapping[str, np.ndarray], task: RocTaskParams, path: Path, *, title: str,
               trim_de_rad: float, trim_da_rad: float, roc_offset_m_s: float = 0.0) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = a["t_s"]
    fig, axes = plt.subplots(5, 2, figsize=(13, 12), sharex=True)
    fig.suptitle(title)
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
    _surface_panels(axes[2, 0], axes[3, 0], t, a, "de", "δe", "elevator", trim_de_rad)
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
    if task.kind == "bank":
        bank = np.degrees([task.bank_command_rad(x) for x in t])
        ax.plot(t, bank, "k--", lw=1, label="bank command")
        ax.fill_between(t, bank - task.bank_band_deg, bank + task.bank_band_deg, color="tab:green", alpha=0.2,
                        where=np.array([task.active(x) for x in t]), label=f"±{task.bank_band_deg:g} deg band")
    ax.set_ylabel("bank [deg]")
    ax.legend(loc="upper right", fontsize=8)
    _surface_panels(axes[2, 1], axes[3, 1], t, a, "da", "δa", "aileron", trim_da_rad)
    ax = axes[4, 1]
    ax.plot(t, a["stick_roll_deg"], label="roll stick")
    ax.set_ylabel("pilot input [deg]")
    ax.set_xlabel("time [s]")
    for axrow in axes:
        for ax in axrow:
            ax.grid(True, alpha=0.3)
    # fixed margins: tight_layout measured every tick label of the ten axes (~1.5 s of a 60 s run's 3.6 s figure)
    fig.subplots_adjust(left=0.07, right=0.985, bottom=0.045, top=0.95, hspace=0.22, wspace=0.2)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
