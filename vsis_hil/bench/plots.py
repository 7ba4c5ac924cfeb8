"""The run figure, laid out like the paper's flight-test figures (Scholten et al. 2020, figs. 12-14).

One column, time on a shared axis. For the task: the rate of climb with its command and ±band (or
the bank angle with its command and band), then per axis that did something: the body rate and
the attitude against the reference model's (the Euler rate θ̇, which the tracking measure uses,
against θ̇_ref, with q beside it; θ against θ_ref), the surface deflection from trim as the INDI requested
it, as commanded after the engage fade-in, and as the servo achieved it, and the servo current
inside its band ±I_max, with the saturation flag and the combined flag (saturated while the
pilot's request opposes the aircraft's motion, :func:`~vsis_hil.bench.metrics.combined_flag`)
shaded, and the pilot's input. The interlock's engage and disengage are marked on every panel.

An axis that did nothing (its surface within :data:`IDLE_DEG` of trim and never saturated, and
not the task's axis) gets no panels: one line of text under the figure says how little it did,
so a longitudinal task is not drowned in the lateral axes' quantisation noise.

The PNG is written with a palette of at most 64 colours (lines and flat shades need no more), a
third of the bytes of the full-colour file.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from vsis_hil.task import FT_MIN_TO_M_S, RocTaskParams

#: an axis whose surface stayed within this of trim (deg) and never saturated did nothing
IDLE_DEG = 0.1

_SAT = dict(color="tab:red", alpha=0.18)
_COMBINED = dict(color="tab:purple", alpha=0.45)


def _spans(t: np.ndarray, flag: np.ndarray) -> list[tuple[float, float]]:
    f = np.nan_to_num(flag) > 0.5
    if not f.any():
        return []
    edges = np.flatnonzero(np.diff(np.concatenate(([False], f, [False])).astype(np.int8)))
    return [(float(t[a]), float(t[min(b, len(t) - 1)])) for a, b in zip(edges[0::2], edges[1::2])]


def _shade(ax, t, flag, style, label=None) -> None:
    for i, (a, b) in enumerate(_spans(t, flag)):
        ax.axvspan(a, b, lw=0, label=label if i == 0 else None, **style)


def engage_marks(events: Sequence[Mapping]) -> list[tuple[float, str]]:
    """``(t_s, "engaged" | "disengaged")`` of the interlock's transitions into and out of ACTIVE."""
    out = []
    for e in events:
        if (e.get("name") or e.get("event")) != "interlock" or "t_s" not in e:
            continue
        if e.get("to") == "ACTIVE":
            out.append((float(e["t_s"]), "engaged"))
        elif e.get("from") == "ACTIVE":
            out.append((float(e["t_s"]), "disengaged"))
    return out


def _peak(x) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.nanmax(np.abs(x))) if x.size and not np.all(np.isnan(x)) else 0.0


def _has(a: Mapping[str, np.ndarray], key: str) -> bool:
    return key in a and not np.all(np.isnan(a[key]))


def _axis_did_something(a, short: str, trim: float) -> bool:
    moved = np.degrees(_peak(a[f"{short}_rad"] - trim)) >= IDLE_DEG
    saturated = _has(a, f"{short}_saturated") and bool((np.nan_to_num(a[f"{short}_saturated"]) > 0.5).any())
    return moved or saturated


def _idle_text(a, name: str, short: str, trim: float, extra: str = "") -> str:
    current = f", current within ±{_peak(a[f'{short}_current_a']):.2f} A" if _has(a, f"{short}_current_a") else ""
    return (f"{name}: δ{short[1]} within ±{np.degrees(_peak(a[f'{short}_rad'] - trim)):.3f} deg of trim"
            f"{current}, never saturated{extra}")


def _deflection(ax, t, a, short: str, symbol: str, trim: float, combined) -> None:
    for key, label, style in (("req", "requested (INDI)", dict(color="tab:orange", lw=1)),
                              ("cmd", "commanded", dict(color="0.45", lw=1, ls="--")),
                              ("", "achieved", dict(color="tab:blue", lw=1.3))):
        name = f"{short}_{key}_rad" if key else f"{short}_rad"
        if _has(a, name):
            ax.plot(t, np.degrees(a[name] - trim), label=f"{label}", **style)
    _shade(ax, t, a[f"{short}_saturated"], _SAT, "saturated" if _spans(t, a[f"{short}_saturated"]) else None)
    if not _spans(t, a[f"{short}_saturated"]):
        ax.axvspan(np.nan, np.nan, label="saturated: never", **_SAT)
    if combined is not None:
        spans = _spans(t, combined)
        _shade(ax, t, combined, _COMBINED, "combined flag")
        if not spans:
            ax.axvspan(np.nan, np.nan, label="combined flag: never", **_COMBINED)
    ax.set_ylabel(f"{symbol} − trim [deg]")


def _current(ax, t, a, short: str, servo: str, combined) -> None:
    i_max = a[f"{short}_i_max_a"]
    ax.fill_between(t, -i_max, i_max, color="tab:green", alpha=0.12, lw=0, label="current band ±I_max")
    ax.plot(t, a[f"{short}_current_a"], color="tab:blue", lw=1, label="servo current")
    _shade(ax, t, a[f"{short}_saturated"], _SAT)
    if combined is not None:
        _shade(ax, t, combined, _COMBINED)
    ax.set_ylabel(f"{servo} [A]")


def axes_shown(a: Mapping[str, np.ndarray], task: RocTaskParams, trim_de_rad: float,
               trim_da_rad: float) -> tuple[list[str], list[str]]:
    """Which of ``pitch``, ``roll``, ``yaw`` get panels, and the line of text of each that does not
    (module docstring): an axis is shown when it is the task's or did something."""
    trim_dr = float(a["dr_rad"][0]) if _has(a, "dr_rad") else 0.0
    shown = {"pitch": task.kind == "roc" or _axis_did_something(a, "de", trim_de_rad),
             "roll": task.kind == "bank" or _axis_did_something(a, "da", trim_da_rad),
             "yaw": _has(a, "dr_saturated") and _has(a, "dr_rad") and _axis_did_something(a, "dr", trim_dr)}
    idle = []
    if not shown["pitch"]:
        idle.append(_idle_text(a, "pitch", "de", trim_de_rad,
                               f"; θ within {np.degrees(np.nanmin(a['theta_rad'])):.2f}.."
                               f"{np.degrees(np.nanmax(a['theta_rad'])):.2f} deg"))
    if not shown["roll"]:
        idle.append(_idle_text(a, "roll", "da", trim_da_rad, f"; φ within ±{np.degrees(_peak(a['phi_rad'])):.3f} deg"))
    if not shown["yaw"] and _has(a, "dr_rad"):
        idle.append(_idle_text(a, "yaw", "dr", trim_dr, f"; β within ±{np.degrees(_peak(a['beta_rad'])):.3f} deg"))
    return [k for k, v in shown.items() if v], idle


def run_figure(a: Mapping[str, np.ndarray], task: RocTaskParams, path: Path, *, title: str,
               trim_de_rad: float, trim_da_rad: float, roc_offset_m_s: float = 0.0,
               events: Sequence[Mapping] = ()) -> Path:
    """Write the run figure (module docstring) of the aligned series ``a``
    (:func:`~vsis_hil.bench.metrics.aligned`) to ``path``; ``events`` as the run's measures get
    them (``t_s`` on the series' time)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vsis_hil.bench.metrics import combined_flag

    t = a["t_s"]
    trim_dr = float(a["dr_rad"][0]) if _has(a, "dr_rad") else 0.0
    shown, idle = axes_shown(a, task, trim_de_rad, trim_da_rad)
    pitch, roll, yaw = ("pitch" in shown), ("roll" in shown), ("yaw" in shown)
    comb_e = combined_flag(a["de_saturated"], a["u_req_q_rad"], a["q_rad_s"])
    comb_a = combined_flag(a["da_saturated"], a["u_req_p_rad_s"], a["p_rad_s"])

    panels = []  # (height, draw(ax))
    if task.kind == "roc":
        def roc(ax):
            cmd = np.array([task.command_m_s(x) + (roc_offset_m_s if task.active(x) else 0.0) for x in t])
            cmd /= FT_MIN_TO_M_S
            band = task.band_frac * np.abs(cmd)
            ax.fill_between(t, cmd - band, cmd + band, color="tab:green", alpha=0.2, lw=0,
                            label=f"±{task.band_frac:.0%} band")
            ax.plot(t, cmd, "k--", lw=1, label="command")
            ax.plot(t, a["roc_m_s"] / FT_MIN_TO_M_S, color="tab:blue", lw=1.3, label="rate of climb")
            ax.set_ylabel("ROC [ft/min]")
        panels.append((1.2, roc))
    if pitch:
        def q(ax):
            # the reference model gives the Euler rate; q is that rate only wings level
            phi = np.nan_to_num(a["phi_rad"])
            theta_dot = a["q_rad_s"] * np.cos(phi) - np.nan_to_num(a["r_rad_s"]) * np.sin(phi)
            ax.plot(t, np.degrees(a["q_rad_s"]), color="0.6", lw=0.8, label="q")
            ax.plot(t, np.degrees(a["theta_dot_ref_rad_s"]), color="tab:orange", ls="--", lw=1,
                    label=r"reference $\dot\theta_{ref}$")
            ax.plot(t, np.degrees(theta_dot), color="tab:blue", lw=1.1, label=r"$\dot\theta$ = q cos φ − r sin φ")
            ax.set_ylabel("pitch rate [deg/s]")

        def theta(ax):
            ax.plot(t, np.degrees(a["theta_ref_rad"]), color="tab:orange", ls="--", lw=1, label=r"$\theta_{ref}$")
            ax.plot(t, np.degrees(a["theta_rad"]), color="tab:blue", lw=1.1, label="θ")
            ax.set_ylabel("pitch [deg]")
        panels += [(1.0, q), (1.0, theta),
                   (1.2, lambda ax: _deflection(ax, t, a, "de", "δe", trim_de_rad, comb_e)),
                   (1.0, lambda ax: _current(ax, t, a, "de", "elevator servo", comb_e)),
                   (0.8, lambda ax: (ax.plot(t, a["stick_pitch_deg"], color="tab:blue", lw=1, label="pitch stick"),
                                     ax.set_ylabel("pilot pitch [deg]")))]
    if roll:
        def phi(ax):
            if task.kind == "bank":
                bank = np.degrees([task.bank_command_rad(x) for x in t])
                ax.fill_between(t, bank - task.bank_band_deg, bank + task.bank_band_deg, color="tab:green",
                                alpha=0.2, lw=0, where=np.array([task.active(x) for x in t]),
                                label=f"±{task.bank_band_deg:g} deg band")
                ax.plot(t, bank, "k--", lw=1, label="bank command")
            ax.plot(t, np.degrees(a["phi_ref_rad"]), color="tab:orange", ls="--", lw=1, label=r"$\phi_{ref}$")
            ax.plot(t, np.degrees(a["phi_rad"]), color="tab:blue", lw=1.1, label="φ")
            ax.set_ylabel("bank [deg]")
        panels += [(1.2, phi),
                   (1.2, lambda ax: _deflection(ax, t, a, "da", "δa", trim_da_rad, comb_a)),
                   (1.0, lambda ax: _current(ax, t, a, "da", "aileron servo", comb_a)),
                   (0.8, lambda ax: (ax.plot(t, a["stick_roll_deg"], color="tab:blue", lw=1, label="roll stick"),
                                     ax.set_ylabel("pilot roll [deg]")))]
    if yaw:
        panels += [(1.0, lambda ax: (ax.plot(t, np.degrees(a["beta_rad"]), color="tab:blue", lw=1, label="β"),
                                     ax.set_ylabel("sideslip [deg]"))),
                   (1.2, lambda ax: _deflection(ax, t, a, "dr", "δr", trim_dr, None)),
                   (1.0, lambda ax: _current(ax, t, a, "dr", "rudder servo", None))]
    marks = engage_marks(events)
    heights = [h for h, _ in panels]
    text_in = 0.18 * (len(idle) + 1) + 0.1 if idle else 0.0
    top_in, xlabel_in = 0.5, 0.45
    fig_h = 1.45 * sum(heights) + top_in + xlabel_in + text_in
    fig, axes = plt.subplots(len(panels), 1, figsize=(11, fig_h), sharex=True,
                             gridspec_kw={"height_ratios": heights}, squeeze=False)
    axes = axes[:, 0]
    fig.suptitle(title, fontsize=11, y=1 - 0.12 / fig_h, va="top")
    for ax, (_, draw) in zip(axes, panels):
        draw(ax)
        for tm, kind in marks:
            ax.axvline(tm, color="tab:green" if kind == "engaged" else "tab:red", lw=1,
                       ls="-" if kind == "engaged" else "--")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=7, frameon=False, borderaxespad=0)
        ax.tick_params(labelsize=8)
        ax.yaxis.label.set_size(8)
    for tm, kind in marks:
        axes[0].annotate(kind, (tm, 1.0), xycoords=("data", "axes fraction"), xytext=(2, 2),
                         textcoords="offset points", fontsize=7, va="bottom",
                         color="tab:green" if kind == "engaged" else "tab:red")
    axes[-1].set_xlabel("time [s]", fontsize=8)
    if len(t):
        axes[-1].set_xlim(min(0.0, float(t[0])), float(t[-1]))
    if idle:
        fig.text(0.065, 0.08 / fig_h, "\n".join(["axes that did nothing (no panels):"] + idle), fontsize=8,
                 va="bottom", ha="left")
    # fixed margins: tight_layout measures every tick label (a third of the figure's time)
    fig.subplots_adjust(left=0.065, right=0.84, bottom=(xlabel_in + text_in) / fig_h, top=1 - top_in / fig_h,
                        hspace=0.15)
    buf = io.BytesIO()
    fig.savefig(buf, dpi=80, format="png")
    plt.close(fig)
    _write_palette_png(buf.getvalue(), Path(path))
    return Path(path)


def _write_palette_png(png: bytes, path: Path) -> None:
    """The figure as an adaptive-palette PNG of at most 64 colours (Pillow comes with matplotlib)."""
    from PIL import Image

    with Image.open(io.BytesIO(png)) as im:
        im.convert("RGB").quantize(colors=64, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE) \
            .save(path, format="PNG", optimize=True)
