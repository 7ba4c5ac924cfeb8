"""``vsis-hil reproduce``: the paper's experiment matrix on the batch path, against the paper's numbers.

The matrix (Scholten et al. 2020, sections VI and VII): CAP 0.9 / 0.45 / 0.25 at zeta_q 0.5, FULL and
CAPR, several pilot seeds (the crossover pilot with a seeded remnant), trimmed; the CAP 0.9 FULL run
mistrimmed by 5 and 10 m/s IAS; the roll task (bank captures, the ``bank`` preset) at CAP 0.9. FULL
runs fly the batch path (:mod:`vsis_hil.hq.batch`, measured every tick); CAPR runs fly the
reference model alone (:func:`capr_batch`, the :class:`~vsis_hil.nodes.capr.CaprPlantNode`'s
motion with the same pilot and the same frame timing). Every row prints the paper's number beside
ours and the band ours must fall in (:data:`ROWS`); the command exits non-zero when a row leaves
its band. The report (``reproduce.md``) and its figures (``deflection.png``: requested, commanded
and achieved elevator with the servo current and its band; ``cap_zeta.png``: the elevator
saturation over CAP x zeta with the system limit, :func:`vsis_hil.hq.limits.settings_map` on a
4 x 4 grid) go to the output folder.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from vsis_hil.config import BenchConfig, load_config
from vsis_hil.errors import ConfigError
from vsis_hil.schema import from_dict, merge, to_dict

__all__ = ["PAPER", "ROWS", "ReproduceResult", "capr_batch", "matrix", "reproduce", "write_report"]

#: the matrix's CAP values (zeta_q 0.5)
CAPS = (0.9, 0.45, 0.25)
#: the paper's mistrims, m/s IAS faster than trimmed
MISTRIMS = (5.0, 10.0)
#: the pilot's remnant in the matrix, N of stick force per axis (assumption: enough to make the
#: seeds differ, small beside the task's stick forces)
REMNANT_N = {"pitch": 0.5, "roll": 0.2}

#: the paper's figures (section VII) the rows compare with
PAPER = {
    "performance_full": (0.242, 0.052), "performance_capr": (0.268, 0.070),
    "combined_s": {0.9: 1.13, 0.45: 1.96, 0.25: 2.46},
    "trimmed_deg": (2.24, 1.01), "mistrimmed_deg": (8.08, 0.917), "roll_deg": (14.9, 5.62),
}


@dataclass
class Row:
    """One line of the comparison: ours, the paper's, the band and whether ours is inside."""

    name: str
    ours: float | str
    paper: str
    band: str
    ok: bool

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class ReproduceResult:
    rows: list[Row]
    runs: list[dict]
    wall_s: float
    files: dict = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all(r.ok for r in self.rows)

    def as_dict(self) -> dict:
        return {"passed": self.passed, "rows": [r.as_dict() for r in self.rows], "runs": self.runs,
                "wall_s": self.wall_s, "files": self.files}


def _cfg(base: BenchConfig, over: dict) -> BenchConfig:
    return from_dict(BenchConfig, merge(to_dict(base), over))


def matrix(base: BenchConfig, seeds: Sequence[int], duration_s: float | None = None) -> list[tuple[dict, BenchConfig]]:
    """The runs of the matrix as (label, configuration): ``label`` has ``group`` (pitch, mistrim,
    roll), ``model``, ``cap``, ``mistrim_ias_m_s`` and ``seed``."""
    if not seeds:
        raise ConfigError("seeds", "expected at least one pilot seed, got none")
    dur = base.scenario.duration_s if duration_s is None else duration_s
    rem = {"pitch": {"remnant": REMNANT_N["pitch"]}, "roll": {"remnant": REMNANT_N["roll"]}}
    pitch_task = {"kind": "roc"}
    out = []
    for model in ("FULL", "CAPR"):
        for cap in CAPS:
            for s in seeds:
                over = {"scenario": {"duration_s": dur, "model": model, "seed": int(s), "task": pitch_task,
                                     "stick": rem},
                        "control": {"settings": {"cap": cap, "zeta_q": 0.5}}, "condition": {"mistrim_ias_m_s": 0.0}}
                out.append(({"group": "pitch", "model": model, "cap": cap, "mistrim_ias_m_s": 0.0, "seed": int(s)},
                            _cfg(base, over)))
    for mis in MISTRIMS:
        for s in seeds:
            over = {"scenario": {"duration_s": dur, "model": "FULL", "seed": int(s), "task": pitch_task, "stick": rem},
                    "control": {"settings": {"cap": 0.9, "zeta_q": 0.5}}, "condition": {"mistrim_ias_m_s": mis}}
            out.append(({"group": "mistrim", "model": "FULL", "cap": 0.9, "mistrim_ias_m_s": mis, "seed": int(s)},
                        _cfg(base, over)))
    bank = load_config("bank")
    for s in seeds:
        over = {"scenario": {"duration_s": dur, "model": "FULL", "seed": int(s), "task": to_dict(bank.scenario.task),
                             "stick": merge(to_dict(bank.scenario.stick), rem)},
                "control": {"settings": {"cap": 0.9, "zeta_q": 0.5}}, "condition": {"mistrim_ias_m_s": 0.0}}
        out.append(({"group": "roll", "model": "FULL", "cap": 0.9, "mistrim_ias_m_s": 0.0, "seed": int(s)},
                    _cfg(base, over)))
    return out


def capr_batch(cfgs: Sequence[BenchConfig]) -> list[dict]:
    """CAPR runs: the reference model alone flown by the crossover pilot, with the frame timing of
    the node path (:class:`~vsis_hil.nodes.capr.CaprPlantNode`): the pilot sees the rate of climb and
    the bank at their sensor frames' rates, the model the stick at its frame's. Returns per run the
    task measures (``performance_ratio``, ``pitch_control_activity_deg2``, ``stick``)."""
    from vsis_hil.bench.metrics import STOP_TOLERANCE_DEG
    from vsis_hil.control.capr import CaprModel
    from vsis_hil.hq.batch import build_worlds
    from vsis_hil.nodes.base import send_schedule
    from vsis_hil.protocol import load_protocol
    from vsis_hil.bench.world import seeded, stick_feels
    from vsis_hil.stick import CrossoverPilot, StickFeel

    cfgs = [seeded(c) for c in cfgs]
    if not cfgs:
        return []
    c0 = cfgs[0]
    for c in cfgs:
        if (c.scenario.duration_s, c.scenario.task, c.scenario.engage, c.control.dt_s) != \
                (c0.scenario.duration_s, c0.scenario.task, c0.scenario.engage, c0.control.dt_s):
            raise ConfigError("scenario", "expected one time line (duration, task, engage) for every CAPR run")
        if c.scenario.stick.source != "pilot":
            raise ConfigError("scenario.stick.source", f"expected the pilot in a CAPR batch, got {c.scenario.stick.source}")
    worlds = build_worlds(cfgs)
    n, dt = len(cfgs), c0.control.dt_s
    nt = int(round(c0.scenario.duration_s / dt))
    proto = load_protocol()
    st_cyc, st_ph = send_schedule(proto, "Stick", dt)
    air_cyc, air_ph = send_schedule(proto, "SensorAirData2", dt)
    att_cyc, att_ph = send_schedule(proto, "SensorAttitude", dt)
    task, eng = c0.scenario.task, c0.scenario.engage
    designs = [w.pilot_designs() for w in worlds]
    pilot = CrossoverPilot([d[0] for d in designs], [d[1] for d in designs], [c.scenario.stick.seed for c in cfgs], dt)
    feels = [stick_feels(c) for c in cfgs]
    feel = tuple(StickFeel(travel=np.array([f[i].travel for f in feels]), breakout=np.array([f[i].breakout for f in feels]),
                           gradient=np.array([f[i].gradient for f in feels])) for i in (0, 1))
    models = []
    for c, w in zip(cfgs, worlds):
        m = CaprModel(c.control, w.trim_info)
        m.reset(theta_rad=w.trim.theta_rad)
        models.append(m)
    gamma = np.array([w.trim.gamma_rad for w in worlds])
    alpha = np.array([w.trim.alpha_rad for w in worlds])
    v = np.array([w.trim.tas_m_s for w in worlds])
    t2 = np.array([w.trim_info.t_theta2_s for w in worlds])
    roc0 = np.array([c.condition.roc_m_s for c in cfgs])
    roc_seen = np.zeros(n)
    phi_seen = np.zeros(n)
    stick_seen = np.zeros((2, n))
    hands_seen = False   # no Stick frame yet: the CAPR plant reads the hands as off
    stop = (feel[0].travel - STOP_TOLERANCE_DEG, feel[1].travel - STOP_TOLERANCE_DEG)
    inside = np.zeros(n)
    s1 = np.zeros(n)
    s2 = np.zeros(n)
    at_stop = np.zeros((2, n))
    n_task = 0
    theta = np.zeros(n)
    phi = np.zeros(n)
    for k in range(nt):
        t = k * dt
        hands = not (eng.hands_off_s <= t < eng.hands_on_s) and t >= c0.scenario.stick.hands_on_from_s
        active = task.active(t)
        cmd_roc = task.command_m_s(t) + roc0
        cmd_phi = task.bank_command_rad(t)
        if active and hands:
            force = pilot.step(cmd_roc - roc_seen, cmd_phi - phi_seen, cmd_roc, cmd_phi)
            stick_now = np.stack((feel[0].deflection(force[0]), feel[1].deflection(force[1])))
        else:
            pilot.reset()
            stick_now = np.zeros((2, n))
        for i, m in enumerate(models):
            o = m.step(float(stick_seen[0, i]), float(stick_seen[1, i]), hands_seen)
            theta[i] = o.theta_rad
            phi[i] = o.phi_rad
        gamma += dt * ((theta - alpha) - gamma) / t2
        roc = v * np.sin(gamma)
        if active:
            n_task += 1
            if task.kind == "bank":
                inside += np.abs(phi - cmd_phi) <= math.radians(task.bank_band_deg)
            else:
                c = task.command_m_s(t)
                inside += np.abs(roc - c) <= task.band_frac * abs(c)
            s1 += stick_seen[0]
            s2 += stick_seen[0] ** 2
            at_stop[0] += np.abs(stick_seen[0]) >= stop[0]
            at_stop[1] += np.abs(stick_seen[1]) >= stop[1]
        if k % air_cyc == air_ph:
            roc_seen = roc.copy()
        if k % att_cyc == att_ph:
            phi_seen = phi.copy()
        if k % st_cyc == st_ph:
            stick_seen = stick_now.copy()
            hands_seen = hands
    out = []
    for i in range(n):
        mean = s1[i] / n_task if n_task else math.nan
        out.append({"performance_ratio": float(inside[i] / n_task) if n_task else None,
                    "pitch_control_activity_deg2": float(s2[i] / n_task - mean * mean) if n_task else None,
                    "stick": {"pitch": {"at_stop_frac": float(at_stop[0, i] / n_task) if n_task else None},
                              "roll": {"at_stop_frac": float(at_stop[1, i] / n_task) if n_task else None}},
                    "task_s": n_task * dt})
    return out


def _mean(xs) -> float:
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    return float(np.mean(xs)) if xs else math.nan


def compare(runs: list[dict]) -> list[Row]:
    """The rows of the comparison (:data:`ROWS` gives the bands) from the measured runs."""
    def sel(**kw) -> list[dict]:
        return [r for r in runs if all(r["label"][k] == v for k, v in kw.items())]

    rows: list[Row] = []
    full = _mean(r["metrics"]["performance_ratio"] for r in sel(group="pitch", model="FULL"))
    capr = _mean(r["metrics"]["performance_ratio"] for r in sel(group="pitch", model="CAPR"))
    pf, pc = PAPER["performance_full"], PAPER["performance_capr"]
    rows.append(Row("performance, FULL / CAPR (mean over CAP and seeds)", f"{full:.3f} / {capr:.3f}",
                    f"{pf[0]} +/- {pf[1]} / {pc[0]} +/- {pc[1]}", "FULL < CAPR", full < capr))
    comb = {}
    for cap in CAPS:
        comb[cap] = _mean(r["metrics"]["saturation"]["elevator"]["combined_max_continuous_s"]
                          for r in sel(group="pitch", model="FULL", cap=cap))
        p = PAPER["combined_s"][cap]
        rows.append(Row(f"combined flag, longest stretch, CAP {cap} [s]", round(comb[cap], 3), f"{p}",
                        f"{p / 2:.3g} .. {2 * p:.3g} (factor 2)", p / 2 <= comb[cap] <= 2 * p))
    order = comb[0.9] < comb[0.45] < comb[0.25]
    rows.append(Row("combined flag ordered CAP 0.9 < 0.45 < 0.25", " < ".join(f"{comb[c]:.2f}" for c in CAPS),
                    " < ".join(str(PAPER["combined_s"][c]) for c in CAPS), "ordered", order))

    def ratio_row(name, runs_, axis, paper, lo):
        # per direction (vsis_hil.bench.metrics.request_ratio): the mean over the seeds of each
        # direction's largest request and achievement, the direction the request exceeded most
        incs = [r["metrics"]["increment"][axis] for r in runs_]
        best = None
        for d in ("up", "down"):
            req = _mean(abs(i[f"requested_{d}_deg"]) for i in incs)
            ach = _mean(abs(i[f"achieved_{d}_deg"]) for i in incs)
            if ach > 0 and (best is None or req / ach > best[2]):
                best = (req, ach, req / ach, d)
        req, ach, ratio, d = best if best else (math.nan, math.nan, math.nan, "-")
        rows.append(Row(name, f"{req:.2f} / {ach:.2f} deg {d} = {ratio:.2f}x",
                        f"{paper[0]} / {paper[1]} deg = {paper[0] / paper[1]:.2f}x", f">= {lo:g}x", ratio >= lo))

    ratio_row("elevator requested / achieved, trimmed, CAP 0.9", sel(group="pitch", model="FULL", cap=0.9),
              "elevator", PAPER["trimmed_deg"], 2.0)
    ratio_row("elevator requested / achieved, mistrim 5 m/s", sel(group="mistrim", mistrim_ias_m_s=5.0),
              "elevator", PAPER["mistrimmed_deg"], 2.0)
    ratio_row("elevator requested / achieved, mistrim 10 m/s", sel(group="mistrim", mistrim_ias_m_s=10.0),
              "elevator", PAPER["mistrimmed_deg"], 5.0)
    ratio_row("aileron requested / achieved, roll task", sel(group="roll"), "aileron", PAPER["roll_deg"], 2.0)
    sat = _mean(r["metrics"]["saturation"]["elevator"]["total_s"] for r in sel(group="pitch", model="FULL", cap=0.9))
    rows.append(Row("elevator saturation, trimmed CAP 0.9 [s]", round(sat, 3), "> 0 (figure 9)", "> 0 s", sat > 0))
    stops = [max(r["metrics"]["stick"][a]["at_stop_frac"] or 0.0 for a in ("pitch", "roll")) for r in runs]
    worst = max(stops) if stops else math.nan
    rows.append(Row("pilot at a stick stop, worst run [% of task time]", round(100 * worst, 2), "-", "< 5 %",
                    worst < 0.05))
    pms = {cap: min(r["pilot_phase_margin_deg"] for r in sel(group="pitch", cap=cap)) for cap in CAPS}
    rows.append(Row("pilot phase margin at the crossover, CAP 0.9 / 0.45 / 0.25 [deg]",
                    " / ".join(f"{pms[c]:.1f}" for c in CAPS), "-", ">= 30 deg", min(pms.values()) >= 30.0))
    # a run whose law diverged ends latched out with a servo fault; its measures (requests of
    # 1e300 deg) would otherwise pass every ratio row
    full_runs = [r for r in runs if r["label"]["model"] == "FULL"]
    faults = [r for r in full_runs if r["metrics"].get("servo_fault")]
    rows.append(Row("FULL runs that latched a servo fault", f"{len(faults)} of {len(full_runs)}", "-", "none",
                    not faults))
    return rows


#: the rows and their bands, as the report documents them
ROWS = (
    ("performance, FULL / CAPR", "FULL's mean below CAPR's (the paper: 0.242 vs 0.268)"),
    ("combined flag per CAP", "within a factor 2 of the paper's mean longest stretch (1.13 / 1.96 / 2.46 s)"),
    ("combined flag ordered", "longest at the lowest CAP, as the paper's"),
    ("requested / achieved (every ratio row)", "the largest request over the largest achievement in the same "
                                               "direction, the direction where the request exceeded it most "
                                               "(a mistrimmed servo's band is off-centre; docs/bench.md)"),
    ("requested / achieved, trimmed", ">= 2x (the paper: 2.24 vs 1.01 deg, 2.2x)"),
    ("requested / achieved, mistrim 5 m/s", ">= 2x (at least the trimmed band)"),
    ("requested / achieved, mistrim 10 m/s", ">= 5x (the paper: 8.08 vs 0.917 deg, 8.8x)"),
    ("requested / achieved, roll task", ">= 2x (the paper: 14.9 vs 5.62 deg, 2.65x)"),
    ("elevator saturation, trimmed", "> 0 s at the default condition"),
    ("pilot at a stick stop", "< 5 % of task time in every run (the stick must not cap the demand)"),
    ("pilot phase margin", ">= 30 deg at every CAP (a pilot that would not fly a limit cycle)"),
    ("servo faults", "no FULL run latched out (a run that did, a diverged law or a tripped watchdog, measures "
                     "nothing the other rows may use)"),
)


def reproduce(base: BenchConfig, seeds: Sequence[int] = (1, 2, 3), *, duration_s: float | None = None,
              progress: bool = False) -> ReproduceResult:
    """Fly the matrix (:func:`matrix`) and compare (:func:`compare`)."""
    from vsis_hil.hq.batch import BatchBench

    t0 = time.perf_counter()
    runs = matrix(base, seeds, duration_s)
    results: list[dict | None] = [None] * len(runs)
    records = None
    full = [i for i, (lab, _) in enumerate(runs) if lab["model"] == "FULL"]
    # one batch per time line and servo fit (the roll task has its own)
    groups: dict[str, list[int]] = {}
    for i in full:
        groups.setdefault(runs[i][0]["group"] == "roll" and "roll" or "pitch", []).append(i)
    worlds = {}
    rec = ("t_s", "de_rad", "de_cmd_rad", "de_req_rad", "de_current_a", "de_i_max_a", "de_saturated", "engaged")
    for name, idx in groups.items():
        bench = BatchBench([runs[i][1] for i in idx], record=rec if name == "pitch" else (), record_every=10)
        res = bench.run(progress=progress, desc=f"reproduce {name}")
        for j, i in enumerate(idx):
            results[i] = res.metrics[j]
            worlds[i] = res.worlds[j]
        if name == "pitch":
            # the trimmed CAP 0.9 run of the first seed: the deflection figure
            first = next(j for j, i in enumerate(idx) if runs[i][0]["group"] == "pitch" and runs[i][0]["cap"] == 0.9)
            records = {k: v[:, first] for k, v in res.records.items()}
            records["trim_de_rad"] = res.worlds[first].trim.de_rad
    capr = [i for i, (lab, _) in enumerate(runs) if lab["model"] == "CAPR"]
    if capr:
        from vsis_hil.hq.batch import build_worlds

        for i, m, w in zip(capr, capr_batch([runs[i][1] for i in capr]), build_worlds([runs[i][1] for i in capr])):
            results[i] = m
            worlds[i] = w
    out = []
    for i, (lab, _cfg_) in enumerate(runs):
        loop = worlds[i].pilot_loops[0].to_dict()
        out.append({"label": lab, "metrics": results[i], "pilot_phase_margin_deg": loop["phase_margin_deg"]})
    rr = ReproduceResult(rows=compare(out), runs=out, wall_s=time.perf_counter() - t0)
    rr.files["_records"] = records
    return rr


def deflection_figure(records: dict, path: Path) -> Path:
    """Requested, commanded and achieved elevator increment with the servo current and its band
    (the paper's figure 9 layout), the run's saturation shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = records["t_s"]
    trim = records["trim_de_rad"]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    a1.plot(t, np.degrees(records["de_req_rad"] - trim), lw=0.8, label="requested")
    a1.plot(t, np.degrees(records["de_cmd_rad"] - trim), lw=0.8, ls="--", label="commanded")
    a1.plot(t, np.degrees(records["de_rad"] - trim), lw=1.0, label="achieved")
    a1.set_ylabel("elevator increment [deg]")
    a1.legend(fontsize=8, loc="upper right")
    a2.plot(t, records["de_current_a"], lw=0.8, label="servo current")
    a2.plot(t, records["de_i_max_a"], color="k", lw=0.8, ls=":", label="current band")
    a2.plot(t, -records["de_i_max_a"], color="k", lw=0.8, ls=":")
    a2.set_ylabel("current [A]")
    a2.set_xlabel("t [s]")
    a2.legend(fontsize=8, loc="upper right")
    sat = records["de_saturated"] > 0.5
    for ax in (a1, a2):
        ax.fill_between(t, 0, 1, where=sat, transform=ax.get_xaxis_transform(), color="tab:red", alpha=0.15, lw=0)
        ax.grid(alpha=0.3)
    fig.suptitle("FULL, trimmed, CAP 0.9, zeta 0.5: elevator requested / commanded / achieved (saturation shaded)",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_report(res: ReproduceResult, out: Path, *, base: BenchConfig, seeds: Sequence[int],
                 limit_map: Any = None) -> Path:
    """``reproduce.md`` (the rows, the bands, the matrix) and ``reproduce.json`` in ``out``."""
    from vsis_hil.bench.metrics import request_ratio

    out.mkdir(parents=True, exist_ok=True)
    records = res.files.pop("_records", None)
    figs = []
    if records is not None:
        figs.append(deflection_figure(records, out / "deflection.png"))
    if limit_map is not None:
        from vsis_hil.hq.charts import limits_chart
        from vsis_hil.hq.limits import LIMIT_S

        figs.append(limits_chart(out / "cap_zeta.png", limit_map,
                                 title=f"Elevator saturation over CAP x zeta, ROC task, pilot at 2 rad/s (the system "
                                       f"limit: longest saturation {LIMIT_S:g} s)"))
    c = base.condition
    lines = [f"# Reproduction of Scholten et al. (2020): {'PASSED' if res.passed else 'FAILED'}", "",
             f"{c.alt_m:.0f} m, {c.tas_m_s} m/s TAS, servo axes {', '.join(base.servo.axes())}; pilot seeds "
             f"{', '.join(str(s) for s in seeds)} (remnant {REMNANT_N['pitch']} N pitch, {REMNANT_N['roll']} N roll); "
             f"{len(res.runs)} runs, {res.wall_s:.0f} s.", "",
             "| row | ours | paper | band | |", "|---|---|---|---|---|"]
    for r in res.rows:
        lines.append(f"| {r.name} | {r.ours} | {r.paper} | {r.band} | {'ok' if r.ok else 'OUT'} |")
    lines += ["", "## Bands", ""] + [f"- **{n}**: {b}" for n, b in ROWS]
    lines += ["", "## Runs", "", "| group | model | CAP | mistrim [m/s] | seed | performance | combined longest [s] | "
              "elevator req / ach [deg] | elevator req / ach, per direction | stick at stop [%] |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for r in res.runs:
        lab, m = r["label"], r["metrics"]
        sat = m.get("saturation", {}).get("elevator", {})
        inc = m.get("increment", {}).get("elevator")
        stop = max(m["stick"][a]["at_stop_frac"] or 0.0 for a in ("pitch", "roll"))
        comb = sat.get("combined_max_continuous_s")
        lines.append(f"| {lab['group']} | {lab['model']} | {lab['cap']} | {lab['mistrim_ias_m_s']:g} | {lab['seed']} | "
                     f"{m['performance_ratio']:.3f} | " + ("-" if comb is None else f"{comb:.2f}") + " | "
                     + (f"{inc['max_requested_deg']:.2f} / {inc['max_achieved_deg']:.2f}" if inc else "-") + " | "
                     + (f"{request_ratio(inc):.2f}x" if inc else "-") + f" | {100 * stop:.1f} |")
    if figs:
        lines += ["", "## Figures", ""] + [f"![{f.stem}]({f.name})" for f in figs]
    path = out / "reproduce.md"
    path.write_text("\n".join(lines) + "\n")
    res.files.update({"report": str(path), "json": str(out / "reproduce.json"), "figures": [str(f) for f in figs]})
    (out / "reproduce.json").write_text(json.dumps(res.as_dict(), indent=2, default=float) + "\n")
    return path
