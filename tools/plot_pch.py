#!/usr/bin/env python3
"""Plot pseudo-control hedging on vs off with the emulated servos: the same saturating stick doublet
at CAP 0.25, zeta_q 0.15, FL130 / 90 m/s (175 kt) IAS. Writes pch_on_off.png (pitch attitude and reference,
reference pitch rate, elevator requested vs achieved, servo current with the band).

    python tools/plot_pch.py [--out pch_on_off.png]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "bench"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="pch_on_off.png")
    args = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from test_bench_pch import run

    with tempfile.TemporaryDirectory() as d:
        (m_on, a_on), (m_off, a_off) = run(Path(d), True), run(Path(d), False)
    fig, ax = plt.subplots(4, 1, figsize=(10, 11), sharex=True)
    for a, label, style in ((a_on, "PCH on", "-"), (a_off, "PCH off", "--")):
        t = a["t_s"]
        ax[0].plot(t, np.degrees(a["theta_rad"]), style, label=f"θ, {label}")
        ax[0].plot(t, np.degrees(a["theta_ref_rad"]), style, alpha=0.6, label=f"θ reference, {label}")
        ax[1].plot(t, np.degrees(a["theta_dot_ref_rad_s"]), style, label=f"reference pitch rate, {label}")
        ax[2].plot(t, np.degrees(a["de_req_rad"]), style, alpha=0.7, label=f"δe requested, {label}")
        ax[2].plot(t, np.degrees(a["de_rad"]), style, label=f"δe achieved, {label}")
        ax[3].plot(t, a["de_current_a"], style, label=f"current, {label}")
    ax[3].plot(a_on["t_s"], a_on["de_i_max_a"], "k:", label="band edge")
    ax[3].plot(a_on["t_s"], -a_on["de_i_max_a"], "k:")
    for a_, y in zip(ax, ("pitch [deg]", "θ̇ ref [deg/s]", "elevator [deg]", "servo current [A]")):
        a_.set_ylabel(y)
        a_.grid(True, alpha=0.3)
        a_.legend(fontsize=8, loc="upper right")
    ax[-1].set_xlabel("time [s]")
    fig.suptitle("Pseudo-control hedging with torque-limited servos: CAP 0.25, ζq 0.15, FL130 90 m/s IAS")
    fig.tight_layout()
    fig.savefig(args.out, dpi=90)
    print(f"wrote {args.out}; elevator saturated {m_on['saturation']['elevator']['total_s']:.2f} s (PCH on), "
          f"{m_off['saturation']['elevator']['total_s']:.2f} s (PCH off)")


if __name__ == "__main__":
    main()
