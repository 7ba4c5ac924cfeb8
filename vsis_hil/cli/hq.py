"""``vsis-hil hq verify | limits | conditions``: the handling-qualities analysis on the command line."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from vsis_hil.cli.common import CommandResult, add_json_flag, table
from vsis_hil.errors import ConfigError

EPILOG = """examples:
  vsis-hil hq verify                               the paper's 12 settings: requested vs achieved, ./vsis-hq
  vsis-hil hq verify --grid 0.45,0.25 0.9,0.5 --json
  vsis-hil hq verify --set control.settings.pch=false --out /tmp/hq
  vsis-hil hq limits                               10 x 10 CAP x zeta grid at crossovers 1 and 2 rad/s
  vsis-hil hq limits --grid 5x4 --crossover 2 --duration 25
  vsis-hil hq limits --grid 20x20 --scheduler local --workers 2     (Dask, optional extra)
  vsis-hil hq conditions --alt-range 1000 6000 --tas-range 80 150 --grid 6x8 --cap 0.45
"""


def register_cli(sub) -> None:
    p = sub.add_parser("hq", help="handling qualities: achieved CAP/damping, level charts, system-limit maps",
                       description="Handling-qualities analysis of the full system (reference model, INDI, "
                                   "servos, aircraft) run as vectorised batches.",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    hs = p.add_subparsers(dest="hq_command", metavar="ACTION", required=True)

    def common(q, out_default: str) -> None:
        q.add_argument("--config", help="bench configuration YAML (default: the shipped default scenario)")
        q.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override one configuration value, e.g. control.settings.pch=false")
        q.add_argument("--out", default=out_default, metavar="DIR", help=f"output folder (default ./{out_default})")
        q.add_argument("--category", choices=("A", "B", "C"), default="A", help="flight-phase category of the chart")
        q.add_argument("--quiet", action="store_true", help="no progress bar")
        add_json_flag(q)

    v = hs.add_parser("verify", help="requested vs achieved CAP, damping, delay, roll time constant",
                      description="Sweep the stick of the FULL system at each requested setting, estimate the "
                                  "frequency response, fit the LOES; the same for CAPR and the roll axis.",
                      epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    common(v, "vsis-hq")
    v.add_argument("--grid", nargs="+", metavar="CAP,ZETA", help="settings to verify (default the paper's 12)")
    v.add_argument("--sweep-duration", type=float, metavar="S", help="sweep duration, s (default 25)")
    v.set_defaults(func=cmd_verify)

    def grid_runs(q) -> None:
        q.add_argument("--duration", type=float, default=35.0, metavar="S",
                       help="scenario duration, s (default 35: the task from 5 s, three 10 s segments)")
        q.add_argument("--batch-size", type=int, default=200, metavar="N", help="runs per vectorised batch")
        q.add_argument("--workers", type=int, default=1, metavar="N", help="local processes (or Dask workers)")
        q.add_argument("--scheduler", metavar="ADDRESS",
                       help="run the batches on Dask: 'local' (a local distributed cluster) or a scheduler "
                            "address such as tcp://host:8786 (needs the 'dask' extra)")
        q.add_argument("--cache-dir", metavar="DIR", help="cache folder (default OUT/cache)")
        q.add_argument("--no-cache", action="store_true", help="recompute even if a cached result exists")

    li = hs.add_parser("limits", help="system-limit map: elevator saturation over CAP x zeta (paper fig. 4/15)",
                       description="Fly the ROC task with the pilot model over a CAP x zeta grid at each crossover "
                                   "frequency; map the longest elevator saturation and its bands.",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    common(li, "vsis-hq")
    grid_runs(li)
    li.add_argument("--crossover", type=float, nargs="+", default=[1.0, 2.0], metavar="RAD_S",
                    help="pilot crossover frequencies, rad/s (default 1 2)")
    li.add_argument("--grid", default="10x10", metavar="NCAPxNZETA", help="grid size (default 10x10)")
    li.add_argument("--cap-range", type=float, nargs=2, default=[0.1, 2.0], metavar=("LO", "HI"),
                    help="CAP range, log-spaced (default 0.1 2.0)")
    li.add_argument("--zeta-range", type=float, nargs=2, default=[0.1, 2.0], metavar=("LO", "HI"),
                    help="zeta_q range, log-spaced (default 0.1 2.0)")
    li.set_defaults(func=cmd_limits)

    co = hs.add_parser("conditions", help="system-limit map over altitude x true airspeed (FL135 reduction)",
                       description="Fly the ROC task over an altitude x speed grid at fixed settings; map the "
                                   "longest elevator saturation; FL135 marks the servo torque reduction.",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    common(co, "vsis-hq")
    grid_runs(co)
    co.add_argument("--crossover", type=float, nargs="+", default=[2.0], metavar="RAD_S",
                    help="pilot crossover frequencies, rad/s (default 2)")
    co.add_argument("--grid", default="7x6", metavar="NALTxNTAS", help="grid size (default 7x6)")
    co.add_argument("--alt-range", type=float, nargs=2, default=[2500.0, 5500.0], metavar=("LO", "HI"),
                    help="pressure altitude range, m (default 2500 5500: FL135 lies inside)")
    co.add_argument("--tas-range", type=float, nargs=2, default=[80.0, 150.0], metavar=("LO", "HI"),
                    help="true airspeed range, m/s (default 80 150)")
    co.add_argument("--cap", type=float, default=0.25,
                    help="CAP (default 0.25, the paper's lowest, where the authority matters)")
    co.add_argument("--zeta", type=float, default=0.5, help="zeta_q (default 0.5)")
    co.set_defaults(func=cmd_conditions)


def _config(args):
    from vsis_hil.cli.common import parse_sets
    from vsis_hil.config import load_config

    return load_config(args.config, parse_sets(args.set))


def _grid_size(text: str) -> tuple[int, int]:
    try:
        a, b = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise ConfigError("--grid", f"expected NxM (e.g. 10x10), got {text!r}") from None
    if a < 1 or b < 1:
        raise ConfigError("--grid", f"expected both sizes >= 1, got {text!r}")
    return a, b


def _pairs(items) -> list[tuple[float, float]]:
    out = []
    for it in items:
        try:
            c, z = (float(x) for x in it.split(","))
        except ValueError:
            raise ConfigError("--grid", f"expected CAP,ZETA pairs such as 0.45,0.25, got {it!r}") from None
        out.append((c, z))
    return out


def _lv(levels: dict, cat: str) -> str:
    from vsis_hil.hq.levels import level_text

    return level_text(levels[cat])


def cmd_verify(args) -> CommandResult:
    import dataclasses

    from vsis_hil.hq.charts import cap_zeta_chart
    from vsis_hil.hq.verify import PAPER_GRID, SweepParams, verify

    cfg = _config(args)
    grid = _pairs(args.grid) if args.grid else list(PAPER_GRID)
    sweep = SweepParams()
    if args.sweep_duration is not None:
        sweep = dataclasses.replace(sweep, duration_s=args.sweep_duration)
    res = verify(cfg, grid, sweep=sweep, progress=not args.quiet)
    d = res.data
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cat = args.category
    rows = []
    for r in d["pitch"]:
        q, f, c = r["requested"], r["full"], r["capr"]
        rows.append([q["cap"], q["zeta"], _lv(q["levels"], cat), f["cap"], f["zeta"], f["omega_sp_rad_s"],
                     1000.0 * f["tau_e_s"], f["mismatch"], _lv(f["levels"], cat), str(f["tau_level"]),
                     f["saturated_s"], c["cap"], c["zeta"], f"{c['cap_error_pct']:+.2f}/{c['zeta_error_pct']:+.2f}"])
    text = table(["CAP req", "ζ req", "L", "CAP", "ζ_sp", "ω_sp", "τ_e ms", "M", f"L({cat})", "L(τ)", "sat s",
                  "CAPR CAP", "CAPR ζ", "CAPR err %"], rows, floatfmt=".3g")
    ro = d["roll"]
    text += ("\n\nroll (ω_p {:.3g} rad/s, ζ_p {:.3g}): T_R requested {:.3f} s (L{}), CAPR {:.3f} s ({:+.2f} %), "
             "FULL {:.3f} s ({:+.1f} %, L{}, τ_e {:.0f} ms)").format(
        ro["omega_p_rad_s"], ro["zeta_p"], ro["requested"]["t_r_s"], _lv(ro["requested"]["levels"], cat),
        ro["capr"]["t_r_s"], ro["capr"]["t_r_error_pct"], ro["full"]["t_r_s"], ro["full"]["t_r_error_pct"],
        _lv(ro["full"]["levels"], cat), 1000 * ro["full"]["tau_e_s"])
    b = d["bare"]
    cond = d["condition"]
    text += (f"\nbare Citation: CAP {b['cap']:.3f}, ζ_sp {b['zeta']:.3f}, ω_sp {b['omega_sp_rad_s']:.3f} rad/s "
             f"at {cond['alt_m']:.0f} m, {cond['tas_m_s']:.1f} m/s TAS ({d['wall_s']:.1f} s)")
    chart = cap_zeta_chart(out / "cap_zeta.png", [(r["requested"]["cap"], r["requested"]["zeta"]) for r in d["pitch"]],
                           [(r["full"]["cap"], r["full"]["zeta"]) for r in d["pitch"]],
                           capr=[(r["capr"]["cap"], r["capr"]["zeta"]) for r in d["pitch"]],
                           bare=(b["cap"], b["zeta"]),
                           title=f"Requested → achieved (FULL), {cond['alt_m']:.0f} m, {cond['tas_m_s']:.0f} m/s TAS")
    d["files"] = {"json": str(out / "verify.json"), "table": str(out / "verify.txt"), "chart": str(chart)}
    (out / "verify.json").write_text(json.dumps(d, indent=2) + "\n")
    (out / "verify.txt").write_text(text + "\n")
    text += f"\nwritten: {out / 'verify.json'}, {out / 'verify.txt'}, {chart}"
    return CommandResult(data=d, text=text)


def _map_text(m, label_x: str, label_y: str) -> str:
    from vsis_hil.hq.limits import BAND_NAMES

    bands = m.bands
    parts = []
    for i, wc in enumerate(m.crossovers):
        rows = []
        for j, yv in enumerate(m.y):
            cells = []
            for k in range(len(m.x)):
                L = m.longest_s[i, j, k]
                cells.append("  n/a  " if bands[i, j, k] < 0 else f"{L:5.2f}:{bands[i, j, k]}")
            rows.append([yv, " ".join(cells)])
        parts.append(f"crossover {wc:g} rad/s: longest elevator saturation, s : band, rows {label_y}, "
                     f"columns {label_x} = {' '.join(f'{x:g}' for x in m.x)}\n"
                     + table([label_y, "longest s / band"], rows))
    src = "cache" if m.from_cache else f"{m.wall_s:.1f} s"
    legend = "bands: " + ", ".join(f"{i} {n}" for i, n in enumerate(BAND_NAMES))
    return "\n\n".join(parts) + "\n" + legend + f"\n({len(m.x) * len(m.y) * len(m.crossovers)} runs, {src}; key {m.key})"


def _grid_options(args) -> dict:
    out = Path(args.out)
    return {"duration_s": args.duration, "batch_size": args.batch_size, "scheduler": args.scheduler,
            "workers": args.workers, "cache_dir": Path(args.cache_dir) if args.cache_dir else out / "cache",
            "use_cache": not args.no_cache, "progress": not args.quiet}


def cmd_limits(args) -> CommandResult:
    from vsis_hil.hq.charts import limits_chart
    from vsis_hil.hq.limits import grid_values, settings_map

    cfg = _config(args)
    n_cap, n_zeta = _grid_size(args.grid)
    caps = grid_values(*args.cap_range, n_cap)
    zetas = grid_values(*args.zeta_range, n_zeta)
    m = settings_map(cfg, caps, zetas, args.crossover, **_grid_options(args))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    chart = limits_chart(out / "limits.png", m, category=args.category)
    d = m.as_dict()
    d["from_cache"] = m.from_cache
    d["files"] = {"json": str(out / "limits.json"), "chart": str(chart)}
    (out / "limits.json").write_text(json.dumps(d) + "\n")
    return CommandResult(data=d, text=_map_text(m, "zeta_q", "CAP") + f"\nwritten: {out / 'limits.json'}, {chart}")


def cmd_conditions(args) -> CommandResult:
    from vsis_hil.hq.charts import conditions_chart
    from vsis_hil.hq.limits import conditions_map, grid_values

    cfg = _config(args)
    n_alt, n_tas = _grid_size(args.grid)
    alts = grid_values(*args.alt_range, n_alt, log=False)
    tass = grid_values(*args.tas_range, n_tas, log=False)
    m = conditions_map(cfg, alts, tass, args.crossover, cap=args.cap, zeta_q=args.zeta, **_grid_options(args))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    chart = conditions_chart(out / "conditions.png", m)
    d = m.as_dict()
    d["from_cache"] = m.from_cache
    d["files"] = {"json": str(out / "conditions.json"), "chart": str(chart)}
    (out / "conditions.json").write_text(json.dumps(d) + "\n")
    return CommandResult(data=d, text=_map_text(m, "TAS m/s", "alt m") + f"\nwritten: {out / 'conditions.json'}, {chart}")
