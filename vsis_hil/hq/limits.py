"""The system-limit map: where the servos' authority runs out (paper figures 4 and 15, DESIGN 3).

Over a grid of requested CAP x zeta_q (or of flight conditions, altitude x true airspeed) the
pilot model flies the rate-of-climb task at each crossover frequency, all runs of a grid in batches
of the vectorised closed loop (:mod:`vsis_hil.hq.batch`); each run records the longest continuous
elevator saturation (the servo model's flag, as on the bench) and its total. The map shows where
saturation of at least 0.2 s occurs (the paper's criterion) and the banded version:

=========  ====================================================================  ===========
band       definition (longest continuous L, total T of the elevator flag)        expected
                                                                                  CH change
=========  ====================================================================  ===========
none       never saturated                                                        0
marginal   0 < L < 0.2 s                                                          0-1
noticeable 0.2 s <= L < 0.5 s                                                     0-2
frequent   0.5 s <= L < 2 s, or T >= 10 % of the task time                        2-5
prolonged  L >= 2 s                                                               5-9
=========  ====================================================================  ===========

The thresholds are our reading of the paper's bands (it names them and their Cooper-Harper
differences, not the durations): 0.2 s is its limit criterion, 2 s the order of its longest
combined-flag durations at CAP 0.25. Results are cached in a JSON file named by a hash of every
input (configuration, grid, crossovers, duration), so re-plotting is instant.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from vsis_hil.config import BenchConfig
from vsis_hil.errors import ConfigError, TrimError
from vsis_hil.schema import from_dict, merge, to_dict, updated

__all__ = ["BAND_NAMES", "CH_DIFFERENCE", "LIMIT_S", "band_index", "LimitMap", "settings_map",
           "conditions_map", "fly_batch", "CACHE_VERSION", "grid_values"]

BAND_NAMES = ("none", "marginal", "noticeable", "frequent", "prolonged")
CH_DIFFERENCE = ("0", "0-1", "0-2", "2-5", "5-9")
#: the paper's limit criterion: saturation of at least this long
LIMIT_S = 0.2
_MARGINAL_S, _FREQUENT_S, _PROLONGED_S, _FREQUENT_FRACTION = 0.0, 0.5, 2.0, 0.10
#: bump when the batch path's results change meaning (invalidates every cache file)
CACHE_VERSION = 1


def band_index(longest_s: float, total_s: float, task_s: float) -> int:
    """Saturation band (index into :data:`BAND_NAMES`) of one run; NaN (no trim) gives -1."""
    if not (math.isfinite(longest_s) and math.isfinite(total_s)):
        return -1
    if longest_s >= _PROLONGED_S:
        return 4
    if longest_s >= _FREQUENT_S or (task_s > 0 and total_s >= _FREQUENT_FRACTION * task_s):
        return 3
    if longest_s >= LIMIT_S:
        return 2
    if longest_s > _MARGINAL_S:
        return 1
    return 0


def grid_values(lo: float, hi: float, n: int, log: bool = True) -> list[float]:
    """``n`` values from ``lo`` to ``hi`` (log-spaced by default), rounded to 4 significant digits."""
    if n < 1 or not (lo > 0 and hi >= lo):
        raise ConfigError("grid", f"expected n >= 1 and 0 < lo <= hi, got n={n}, lo={lo}, hi={hi}")
    v = np.geomspace(lo, hi, n) if log else np.linspace(lo, hi, n)
    return [float(f"{x:.4g}") for x in v]


@dataclass
class LimitMap:
    """The measured map. Arrays have shape ``(n_crossovers, len(y), len(x))``.

    ``kind`` "settings": x = zeta_q, y = CAP; "conditions": x = true airspeed (m/s), y = altitude (m).
    ``longest_s``, ``total_s``: elevator saturation flag; NaN where the condition has no trim.
    """

    kind: str
    x_name: str
    y_name: str
    x: list[float]
    y: list[float]
    crossovers: list[float]
    longest_s: np.ndarray
    total_s: np.ndarray
    combined_longest_s: np.ndarray
    performance_ratio: np.ndarray
    max_requested_deg: np.ndarray
    task_s: float
    fixed: dict = field(default_factory=dict)
    key: str = ""
    wall_s: float = 0.0
    from_cache: bool = False
    reduction_alt_m: float | None = None

    @property
    def bands(self) -> np.ndarray:
        f = np.vectorize(lambda a, b: band_index(a, b, self.task_s), otypes=[int])
        return f(self.longest_s, self.total_s)

    def as_dict(self) -> dict:
        def arr(a):
            return [[[None if not math.isfinite(v) else float(v) for v in row] for row in m] for m in a]

        return {"kind": self.kind, "x_name": self.x_name, "y_name": self.y_name, "x": self.x, "y": self.y,
                "crossovers": self.crossovers, "task_s": self.task_s, "fixed": self.fixed, "key": self.key,
                "limit_s": LIMIT_S, "band_names": list(BAND_NAMES), "ch_difference": list(CH_DIFFERENCE),
                "longest_s": arr(self.longest_s), "total_s": arr(self.total_s),
                "combined_longest_s": arr(self.combined_longest_s),
                "performance_ratio": arr(self.performance_ratio),
                "max_requested_deg": arr(self.max_requested_deg), "bands": self.bands.tolist(),
                "reduction_alt_m": self.reduction_alt_m, "wall_s": self.wall_s, "version": CACHE_VERSION}

    @classmethod
    def from_dict(cls, d: dict) -> "LimitMap":
        def arr(a):
            return np.array([[[math.nan if v is None else v for v in row] for row in m] for m in a], dtype=float)

        return cls(kind=d["kind"], x_name=d["x_name"], y_name=d["y_name"], x=list(d["x"]), y=list(d["y"]),
                   crossovers=list(d["crossovers"]), longest_s=arr(d["longest_s"]), total_s=arr(d["total_s"]),
                   combined_longest_s=arr(d["combined_longest_s"]), performance_ratio=arr(d["performance_ratio"]),
                   max_requested_deg=arr(d["max_requested_deg"]), task_s=float(d["task_s"]),
                   fixed=dict(d.get("fixed", {})), key=d.get("key", ""), wall_s=float(d.get("wall_s", 0.0)),
                   reduction_alt_m=d.get("reduction_alt_m"))


# -- the work of one batch (runs anywhere: plain data in, plain data out) ------------------------------

_NAN_RESULT = {"longest_s": math.nan, "total_s": math.nan, "combined_longest_s": math.nan,
               "performance_ratio": math.nan, "max_requested_deg": math.nan, "task_s": math.nan}


def _configs(dicts: Sequence[dict]) -> list[BenchConfig]:
    """The batch's configurations: the first from its dict, each other from the first with the
    sections its dict changes (a grid changes one or two; converting all of them is most of a
    batch's set-up)."""
    if not dicts:
        return []
    first_d = dicts[0]
    first = from_dict(BenchConfig, first_d)
    out = [first]
    for d in dicts[1:]:
        if d.keys() != first_d.keys():
            out.append(from_dict(BenchConfig, d))
        else:
            out.append(updated(first, {k: v for k, v in d.items() if not _same(first_d[k], v)}))
    return out


def _same(a: Any, b: Any) -> bool:
    """Plain data equal and of the same types throughout (``1 == 1.0 == True`` for ``==``, but a
    configuration checks the type: a section that differs only so is converted, and refused, as
    from_dict would)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(v, b[k]) for k, v in a.items())
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


def fly_batch(payload: dict) -> list[dict]:
    """Fly one batch: ``payload["configs"]`` (BenchConfig dicts) -> one result dict per run.

    A run whose condition has no trim gets NaN results and its ``error`` text.
    """
    from vsis_hil.hq.batch import build_worlds, run_batch

    cfgs = _configs(payload["configs"])
    cache: dict = {}
    worlds: list = []
    errors: list[str | None] = []
    for c in cfgs:
        try:
            worlds.append(build_worlds([c], cache)[0])
            errors.append(None)
        except TrimError as err:
            worlds.append(None)
            errors.append(str(err))
    ok = [i for i, w in enumerate(worlds) if w is not None]
    out: list[dict] = [dict(_NAN_RESULT, error=e) for e in errors]
    if ok:
        res = run_batch([cfgs[i] for i in ok], worlds=[worlds[i] for i in ok],
                        progress=bool(payload.get("progress")), desc=payload.get("desc", "batch"))
        for i, m in zip(ok, res.metrics):
            el = m["saturation"]["elevator"]
            out[i] = {"longest_s": el["max_continuous_s"], "total_s": el["total_s"],
                      "combined_longest_s": el["combined_max_continuous_s"],
                      "performance_ratio": m["performance_ratio"] if m["performance_ratio"] is not None else math.nan,
                      "max_requested_deg": m["increment"]["elevator"]["max_requested_deg"],
                      "task_s": m["task_s"], "error": None}
    return out


# -- maps ---------------------------------------------------------------------------------------------

def _cache_key(kind: str, base: BenchConfig, **inputs: Any) -> str:
    doc = json.dumps({"version": CACHE_VERSION, "kind": kind, "base": to_dict(base), **inputs}, sort_keys=True,
                     default=str)
    return hashlib.sha256(doc.encode()).hexdigest()[:20]


def _load_cached(cache_dir: Path | None, key: str) -> LimitMap | None:
    if cache_dir is None:
        return None
    path = Path(cache_dir) / f"limits-{key}.json"
    if not path.exists():
        return None
    try:
        m = LimitMap.from_dict(json.loads(path.read_text()))
    except (ValueError, KeyError, TypeError):
        return None  # a damaged cache file is recomputed and overwritten
    m.from_cache = True
    return m


def _store(cache_dir: Path | None, m: LimitMap) -> None:
    if cache_dir is None:
        return
    d = Path(cache_dir)
    d.mkdir(parents=True, exist_ok=True)
    tmp = d / f".limits-{m.key}.json.tmp"
    tmp.write_text(json.dumps(m.as_dict()) + "\n")
    tmp.replace(d / f"limits-{m.key}.json")


def _run_grid(cfg_dicts: list[dict], *, batch_size: int, scheduler: str | None, workers: int,
              progress: bool) -> list[dict]:
    from vsis_hil.hq.distribute import map_batches, split

    batches = split(cfg_dicts, batch_size)
    serial = scheduler is None and workers <= 1
    payloads = [{"configs": b, "progress": progress and serial, "desc": f"batch {i + 1}/{len(batches)}"}
                for i, b in enumerate(batches)]
    results = map_batches(fly_batch, payloads, scheduler=scheduler, workers=workers,
                          progress=progress and not serial, desc="hq batches")
    return [r for batch in results for r in batch]


def _scenario(base: BenchConfig, duration_s: float) -> dict:
    d = to_dict(base)
    return merge(d, {"scenario": {"duration_s": float(duration_s), "model": "FULL", "settings_changes": [],
                                  "task": {"kind": "roc"}, "stick": {"source": "pilot"}}})


def _assemble(kind, x_name, y_name, xs, ys, crossovers, results, fixed, key, wall, reduction=None) -> LimitMap:
    shape = (len(crossovers), len(ys), len(xs))

    def field_(name):
        return np.array([r[name] for r in results], dtype=float).reshape(shape)

    tasks = [r["task_s"] for r in results if math.isfinite(r["task_s"])]
    return LimitMap(kind=kind, x_name=x_name, y_name=y_name, x=list(xs), y=list(ys), crossovers=list(crossovers),
                    longest_s=field_("longest_s"), total_s=field_("total_s"),
                    combined_longest_s=field_("combined_longest_s"), performance_ratio=field_("performance_ratio"),
                    max_requested_deg=field_("max_requested_deg"), task_s=float(tasks[0]) if tasks else 0.0,
                    fixed=fixed, key=key, wall_s=wall, reduction_alt_m=reduction)


def settings_map(base: BenchConfig, caps: Sequence[float], zetas: Sequence[float],
                 crossovers: Sequence[float] = (1.0, 2.0), *, duration_s: float = 35.0, batch_size: int = 200,
                 scheduler: str | None = None, workers: int = 1, cache_dir: str | Path | None = None,
                 use_cache: bool = True, progress: bool = False) -> LimitMap:
    """Saturation over requested CAP x zeta_q at each pilot crossover frequency (paper figure 4).

    Parameters
    ----------
    base : BenchConfig
        Condition, plant, servos, law and task; the grid replaces CAP, zeta_q and the pitch
        crossover, ``duration_s`` the scenario duration.
    caps, zetas : grid axes
    crossovers : pilot crossover frequencies, rad/s
    batch_size : runs per batch (one vectorised closed loop each)
    scheduler, workers : see :func:`vsis_hil.hq.distribute.map_batches`
    cache_dir : where the cache file lives (None: no cache)
    use_cache : False recomputes and overwrites the cache file
    """
    caps, zetas, crossovers = [float(c) for c in caps], [float(z) for z in zetas], [float(w) for w in crossovers]
    if not caps or not zetas or not crossovers:
        raise ConfigError("grid", "expected at least one CAP, zeta and crossover value, got an empty axis")
    key = _cache_key("settings", base, caps=caps, zetas=zetas, crossovers=crossovers, duration_s=duration_s)
    if use_cache:
        hit = _load_cached(cache_dir, key)
        if hit is not None:
            return hit
    t0 = time.perf_counter()
    sc = _scenario(base, duration_s)
    cfg_dicts = [merge(sc, {"control": {"settings": {"cap": c, "zeta_q": z}},
                            "scenario": {"stick": {"pitch": {"crossover_rad_s": w}}}})
                 for w in crossovers for c in caps for z in zetas]
    results = _run_grid(cfg_dicts, batch_size=batch_size, scheduler=scheduler, workers=workers, progress=progress)
    cond = base.condition
    m = _assemble("settings", "zeta_q", "CAP", zetas, caps, crossovers, results,
                  {"alt_m": cond.alt_m, "tas_m_s": cond.tas_m_s, "ias_m_s": cond.ias_m_s}, key,
                  time.perf_counter() - t0)
    _store(cache_dir, m)
    return m


def conditions_map(base: BenchConfig, alts_m: Sequence[float], tass_m_s: Sequence[float],
                   crossovers: Sequence[float] = (2.0,), *, cap: float | None = None, zeta_q: float | None = None,
                   duration_s: float = 35.0, batch_size: int = 200, scheduler: str | None = None, workers: int = 1,
                   cache_dir: str | Path | None = None, use_cache: bool = True, progress: bool = False) -> LimitMap:
    """Saturation over altitude x true airspeed at fixed settings (the paper's choice of 4000 m /
    110 m/s came from such a map); the servo's torque reduction above FL135 shows as a step."""
    alts, tass, crossovers = [float(a) for a in alts_m], [float(v) for v in tass_m_s], [float(w) for w in crossovers]
    if not alts or not tass or not crossovers:
        raise ConfigError("grid", "expected at least one altitude, speed and crossover value, got an empty axis")
    st = base.control.settings
    cap = st.cap if cap is None else float(cap)
    zeta_q = st.zeta_q if zeta_q is None else float(zeta_q)
    key = _cache_key("conditions", base, alts=alts, tass=tass, crossovers=crossovers, cap=cap, zeta_q=zeta_q,
                     duration_s=duration_s)
    if use_cache:
        hit = _load_cached(cache_dir, key)
        if hit is not None:
            return hit
    t0 = time.perf_counter()
    sc = merge(_scenario(base, duration_s), {"control": {"settings": {"cap": cap, "zeta_q": zeta_q}}})
    cfg_dicts = [merge(sc, {"condition": {"alt_m": a, "tas_m_s": v, "ias_m_s": None},
                            "scenario": {"stick": {"pitch": {"crossover_rad_s": w}}}})
                 for w in crossovers for a in alts for v in tass]
    results = _run_grid(cfg_dicts, batch_size=batch_size, scheduler=scheduler, workers=workers, progress=progress)
    m = _assemble("conditions", "tas_m_s", "alt_m", tass, alts, crossovers, results,
                  {"cap": cap, "zeta_q": zeta_q}, key, time.perf_counter() - t0,
                  reduction=float(base.servo.elevator.reduction_alt_m))
    _store(cache_dir, m)
    return m
