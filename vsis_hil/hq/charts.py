"""Charts of the handling-qualities analysis: the CAP-zeta chart and the system-limit maps.

The CAP-zeta chart (MIL-STD-1797A form: zeta_sp on a log x axis, CAP in 1/(g s^2) on a log y axis)
with the Level 1 / 2 / 3 regions of each flight-phase category shaded (DESIGN 3), requested and
achieved settings joined by arrows, and the bare Citation marked. The limit maps put the saturation
bands of :mod:`vsis_hil.hq.limits` on the same chart (paper figures 4 and 15), one panel per pilot
crossover frequency, with the 0.2 s boundary; the condition map does the same over true airspeed
and altitude with the FL135 torque-reduction altitude drawn. Matplotlib is imported only here.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from vsis_hil.hq.levels import CAP_ZETA_LIMITS, LEVEL3_ZETA_MIN
from vsis_hil.hq.limits import BAND_NAMES, CH_DIFFERENCE, LIMIT_S, LimitMap

__all__ = ["cap_zeta_chart", "limits_chart", "conditions_chart"]

_LEVEL_COLOURS = {1: "#cfe8cf", 2: "#fbf0c0", 3: "#f6d3b0", 4: "#eeb8b8"}
_BAND_COLOURS = ("#2e7d32", "#9ccc65", "#fdd835", "#fb8c00", "#c62828")
CAP_RANGE = (0.01, 10.0)
ZETA_RANGE = (0.1, 5.0)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _levels(ax, category: str, legend: bool = True) -> None:
    """Shade the level regions of ``category`` and draw their boundaries."""
    from matplotlib.patches import Patch, Rectangle

    lim = CAP_ZETA_LIMITS[category]
    c0, c1 = 1e-4, 1e3     # the shading covers any axis range; the axes are set below
    z0, z1 = 1e-3, 1e2
    ax.add_patch(Rectangle((z0, c0), LEVEL3_ZETA_MIN - z0, c1 - c0, color=_LEVEL_COLOURS[4], lw=0, zorder=0))
    ax.add_patch(Rectangle((LEVEL3_ZETA_MIN, c0), z1 - LEVEL3_ZETA_MIN, c1 - c0, color=_LEVEL_COLOURS[3], lw=0, zorder=0))
    for level in (2, 1):
        (ca, cb), (za, zb) = lim[level]
        ax.add_patch(Rectangle((za, ca), zb - za, cb - ca, facecolor=_LEVEL_COLOURS[level], lw=0, zorder=1))
        # the boundaries again above any map drawn on the chart
        ax.add_patch(Rectangle((za, ca), zb - za, cb - ca, fill=False, edgecolor="0.2", lw=1.2,
                               ls="-" if level == 1 else "--", zorder=5))
    ax.axvline(LEVEL3_ZETA_MIN, color="0.2", lw=1.0, ls=":", zorder=5)
    ax.set_xscale("log")
    ax.set_yscale("log")
    _plain_log_ticks(ax)
    ax.set_xlim(*ZETA_RANGE)
    ax.set_ylim(*CAP_RANGE)
    ax.set_xlabel("short-period damping ζ_sp (–)")
    ax.set_ylabel("CAP (1/(g·s²))")
    ax.set_title(f"Category {category}")
    ax.grid(True, which="both", lw=0.3, alpha=0.5)
    if legend:
        handles = [Patch(color=_LEVEL_COLOURS[k], label=t) for k, t in
                   ((1, "Level 1"), (2, "Level 2"), (3, "Level 3"), (4, "worse than Level 3"))]
        ax._level_handles = handles


def _plain_log_ticks(ax) -> None:
    """Ticks at 1-2-5 steps written as plain numbers (log minor labels would overlap)."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter

    steps = [m * 10.0 ** e for e in range(-3, 3) for m in (1, 2, 5)]
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_locator(FixedLocator(steps))
        axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        axis.set_minor_formatter(NullFormatter())


def cap_zeta_chart(path: str | Path, requested: Sequence[tuple[float, float]],
                   achieved: Sequence[tuple[float, float]], *, capr: Sequence[tuple[float, float]] = (),
                   bare: tuple[float, float] | None = None, categories: Sequence[str] = ("A", "B", "C"),
                   title: str = "") -> Path:
    """Requested -> achieved (zeta, CAP) pairs on the CAP-zeta chart, one panel per category.

    ``requested``, ``achieved``, ``capr`` are sequences of ``(cap, zeta)``; ``bare`` the bare
    aircraft's ``(cap, zeta)``. Returns the PNG path.
    """
    plt = _plt()
    fig, axes = plt.subplots(1, len(categories), figsize=(5.2 * len(categories), 5.0), squeeze=False)
    for ax, cat in zip(axes[0], categories):
        _levels(ax, cat)
        for (cr, zr), (ca, za) in zip(requested, achieved):
            if ca > 0 and za > 0:
                ax.annotate("", xy=(za, ca), xytext=(zr, cr),
                            arrowprops={"arrowstyle": "->", "color": "0.15", "lw": 1.0}, zorder=3)
        ax.scatter([z for _, z in requested], [c for c, _ in requested], marker="o", facecolor="white",
                   edgecolor="k", s=36, zorder=4, label="requested")
        ok = [(c, z) for c, z in achieved if c > 0 and z > 0]
        ax.scatter([z for _, z in ok], [c for c, _ in ok], marker="s", color="#1565c0", s=30, zorder=5,
                   label="achieved (FULL)")
        if capr:
            ax.scatter([z for _, z in capr], [c for c, _ in capr], marker="+", color="#6a1b9a", s=50, zorder=6,
                       label="CAPR")
        if bare is not None:
            ax.scatter([bare[1]], [bare[0]], marker="*", color="#c62828", s=140, zorder=6, label="bare Citation")
        h, lab = ax.get_legend_handles_labels()
        ax.legend(h + ax._level_handles, lab + [p.get_label() for p in ax._level_handles], loc="lower right",
                  fontsize=7, framealpha=0.9)
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def _band_legend(clear_none: bool = False):
    from matplotlib.patches import Patch

    out = [Patch(color=c, label=f"{n} (ΔCH {d})") for c, n, d in zip(_BAND_COLOURS, BAND_NAMES, CH_DIFFERENCE)]
    if clear_none:
        out[0] = Patch(facecolor="none", edgecolor="0.3", label=f"{BAND_NAMES[0]} (ΔCH {CH_DIFFERENCE[0]}): levels show")
    return out


def _band_image(ax, m: LimitMap, i: int, xs, ys, alpha: float = 0.6):
    from matplotlib.colors import BoundaryNorm, ListedColormap

    from matplotlib.colors import to_rgba

    bands = m.bands[i].astype(float)
    bands[bands < 0] = np.nan
    no_trim = (0.6, 0.6, 0.6, 1.0)
    if m.kind == "settings":
        # no saturation is left clear, so the level regions show through where the servos keep up
        bands[bands == 0] = np.nan
        no_trim = (1.0, 1.0, 1.0, 0.0)
    cmap = ListedColormap([to_rgba(c, alpha) for c in _BAND_COLOURS]).with_extremes(bad=no_trim)
    xe, ye = _edges(xs, log=m.kind == "settings"), _edges(ys, log=m.kind == "settings")
    ax.pcolormesh(xe, ye, np.ma.masked_invalid(bands), cmap=cmap, norm=BoundaryNorm(np.arange(-0.5, 5.5), 5),
                  shading="flat", zorder=2)
    longest = m.longest_s[i]
    if np.nanmax(longest) >= LIMIT_S > np.nanmin(longest):
        cs = ax.contour(xs, ys, longest, levels=[LIMIT_S], colors="k", linewidths=2.0, zorder=4)
        return cs
    return None


def _edges(v, log: bool) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.size == 1:
        return np.array([v[0] * 0.9, v[0] * 1.1]) if log else np.array([v[0] - 1, v[0] + 1])
    if log:
        lv = np.log(v)
        mid = (lv[1:] + lv[:-1]) / 2
        return np.exp(np.concatenate([[2 * lv[0] - mid[0]], mid, [2 * lv[-1] - mid[-1]]]))
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def limits_chart(path: str | Path, m: LimitMap, *, category: str = "A", title: str = "") -> Path:
    """Saturation bands over CAP x zeta, one panel per crossover, level boundaries of ``category``."""
    from matplotlib.lines import Line2D

    plt = _plt()
    n = len(m.crossovers)
    fig, axes = plt.subplots(1, n, figsize=(6.0 * n, 5.4), squeeze=False)
    for i, (ax, wc) in enumerate(zip(axes[0], m.crossovers)):
        _levels(ax, category)
        _band_image(ax, m, i, m.x, m.y)
        xe, ye = _edges(m.x, True), _edges(m.y, True)
        ax.set_xlim(xe[0], xe[-1])
        ax.set_ylim(ye[0], ye[-1])
        _plain_log_ticks(ax)
        ax.set_title(f"Category {category}, pilot crossover {wc:g} rad/s", fontsize=10)
        handles = _band_legend(clear_none=True) + [Line2D([], [], color="k", lw=2, label=f"longest saturation = {LIMIT_S} s")]
        ax.legend(handles=handles, loc="lower right", fontsize=7, framealpha=0.9)
    fig.suptitle(title or f"Elevator saturation, ROC task, {m.fixed.get('alt_m', 0):.0f} m, "
                          f"{m.fixed.get('tas_m_s') or 0:.0f} m/s TAS ({m.task_s:.0f} s of task)", fontsize=10)
    return _save(fig, path)


def conditions_chart(path: str | Path, m: LimitMap, *, title: str = "",
                     mark: tuple[float, float] | None = (110.0, 4000.0)) -> Path:
    """Saturation bands over true airspeed x altitude, one panel per crossover; FL135 drawn."""
    from matplotlib.lines import Line2D

    plt = _plt()
    n = len(m.crossovers)
    fig, axes = plt.subplots(1, n, figsize=(8.6 * n, 5.0), squeeze=False)
    for i, (ax, wc) in enumerate(zip(axes[0], m.crossovers)):
        _band_image(ax, m, i, m.x, m.y, alpha=0.9)
        extra = [Line2D([], [], color="k", lw=2, label=f"longest saturation = {LIMIT_S} s")]
        if m.reduction_alt_m is not None:
            ax.axhline(m.reduction_alt_m, color="#4a148c", ls="--", lw=1.5, zorder=5)
            extra.append(Line2D([], [], color="#4a148c", ls="--", lw=1.5,
                                label=f"FL135 ({m.reduction_alt_m:.0f} m): servo torque reduced above"))
        if mark is not None:
            ax.plot([mark[0]], [mark[1]], marker="*", color="white", mec="k", ms=14, zorder=6, ls="none")
            extra.append(Line2D([], [], marker="*", color="white", mec="k", ms=12, ls="none",
                                label=f"paper's condition ({mark[1]:.0f} m, {mark[0]:.0f} m/s)"))
        ax.set_xlabel("true airspeed (m/s)")
        ax.set_ylabel("pressure altitude (m)")
        ax.set_title(f"CAP {m.fixed.get('cap')}, ζ_q {m.fixed.get('zeta_q')}, crossover {wc:g} rad/s")
        ax.grid(True, lw=0.3, alpha=0.5)
        ax.legend(handles=_band_legend() + extra + [Line2D([], [], marker="s", color="0.6", ls="none", label="no trim")],
                  loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7, framealpha=0.9)
    fig.suptitle(title or f"Elevator saturation, ROC task, over the flight envelope ({m.task_s:.0f} s of task)",
                 fontsize=10)
    return _save(fig, path)


def _save(fig, path) -> Path:
    """Lay ``fig`` out, write it to ``path`` (its folder made) and close it."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
