"""The run's dependent measures (DESIGN 3; keys documented in docs/bench.md), from its time series.

Time series come from the log (:func:`series_from_mcap`) or straight from memory; every measure is
computed on the 100 Hz diagnostic grid the nodes log on (``logging.diag_every_ticks``).

``summary.json`` keys (units in the names):

- ``performance_ratio``: fraction of task time with the rate of climb inside the band;
- ``pitch_control_activity_deg2``: variance of the pitch stick during the task;
- ``saturation``: per axis ``max_continuous_s`` and ``total_s`` of the servo saturation flag, and the
  same for the ``combined`` flag (saturated while the pilot's requested input opposes the present
  motion: ``u_req * rate < 0``);
- ``increment``: per axis the largest achieved and requested surface increment from trim, deg;
- ``stick``: per axis ``at_stop_frac``, the fraction of task time with the stick at a stop, and
  ``max_abs_deg``, its largest deflection;
- ``tracking``: normalised RMS of (Euler rate - reference rate) per axis while engaged;
- ``interlock_events``, ``e2e``: counts and the events themselves;
- ``realtime``: per node loop jitter, compute time and deadline misses (real-time mode only).
"""

from __future__ import annotations

import math
from collections import defaultdict
from typing import Any, Iterable, Mapping

import numpy as np

from vsis_hil.task import RocTaskParams, longest_run_s, normalised_rms, performance_ratio

DIAG_TOPICS = ("/plant/truth", "/diag/controller", "/diag/servo")


def series_from_mcap(paths: Iterable[str], t0_ns: int | None = None) -> tuple[dict, list, int]:
    """Time series of the diagnostic topics and every event, from one or more log files."""
    from vsis_hil.mcaplog.reader import McapLog

    paths = list(paths)
    tee = SeriesTee()
    for p in paths:
        log = McapLog(p)
        # only the diagnostics and events are read: the chunks' indexes skip every frame record
        for m in log.messages(where=lambda t: t in DIAG_TOPICS or t.startswith("/events/")):
            tee(m.topic, m.data, m.log_time_ns)
    if not tee.rows.get("/diag/servo"):
        # the servos ran outside the bench (a servo box, deployment.external): what they report on
        # the bus stands in for their diagnostics
        bus_rows = _servo_rows_from_bus(paths)
        if bus_rows:
            tee.rows["/diag/servo"] = bus_rows
    return tee.series(t0_ns)


class SeriesTee:
    """The diagnostic rows and events of a run as they are logged (``tee(topic, data, log_time_ns)``,
    beside the log's own record), so a run in this process can compute its measures without
    reading them back from its log; :func:`series_from_mcap` fills one from the log."""

    def __init__(self) -> None:
        self.rows: dict[str, list[tuple[int, dict]]] = defaultdict(list)
        self.events: list[dict] = []

    def __call__(self, topic: str, data: dict, log_time_ns: int) -> None:
        if topic in DIAG_TOPICS:
            self.rows[topic].append((log_time_ns, data))
        elif topic.startswith("/events/"):
            rec = dict(data)
            rec.setdefault("event", rec.get("name"))
            self.events.append({"topic": topic, "log_time_ns": log_time_ns, **rec})

    def series(self, t0_ns: int | None = None) -> tuple[dict, list, int]:
        """``(series, events, t0_ns)``: per topic its fields as float arrays (a missing or None
        value NaN) and ``t_s`` from ``t0_ns`` (default: the first row's time); the events in log
        time order, each with its ``t_s``."""
        rows = self.rows
        if t0_ns is None:
            firsts = [min(t for t, _ in r) for r in rows.values() if r]
            t0_ns = min(firsts) if firsts else 0
        series = {}
        for topic, recs in rows.items():
            if not recs:
                continue
            recs.sort(key=lambda r: r[0])
            keys = list(recs[0][1].keys())
            t = np.array([r[0] for r in recs], dtype=np.int64)
            s = {"t_s": (t - t0_ns) / 1e9}
            # one table per topic: None (and a field a row lacks) reads as NaN
            table = np.array([[d.get(k) for k in keys] for _, d in recs], dtype=float).reshape(len(recs), len(keys))
            for j, k in enumerate(keys):
                s[k] = table[:, j].copy()
            series[topic] = s
        events = sorted((dict(e) for e in self.events), key=lambda e: e["log_time_ns"])
        for e in events:
            e["t_s"] = (e["log_time_ns"] - t0_ns) / 1e9
        return series, events, t0_ns


#: servo diagnostics and the bus signals that carry them: (topic, signal) per diagnostics field
_SERVO_FROM_BUS = {
    "de_saturated": ("/can/fbw/ElevatorServoStatus", "saturated"),
    "da_saturated": ("/can/fbw/AileronServoStatus", "saturated"),
    "de_current_a": ("/can/fbw/ElevatorServoStatus", "current_a"),
    "da_current_a": ("/can/fbw/AileronServoStatus", "current_a"),
    "de_i_max_a": ("/can/fbw/ElevatorServoAux", "i_max_a"),
    "da_i_max_a": ("/can/fbw/AileronServoAux", "i_max_a"),
    "de_headroom_up_rad": ("/can/fbw/ElevatorServoAux", "headroom_up_rad"),
    "de_headroom_down_rad": ("/can/fbw/ElevatorServoAux", "headroom_down_rad"),
    "da_headroom_up_rad": ("/can/fbw/AileronServoAux", "headroom_up_rad"),
    "da_headroom_down_rad": ("/can/fbw/AileronServoAux", "headroom_down_rad"),
    "interlock_state": ("/can/fbw/InterlockStatus", "state"),
}


def _servo_rows_from_bus(paths: Iterable[str]) -> list[tuple[int, dict]]:
    """``/diag/servo``-like records at the elevator status rate, from the decoded bus topics."""
    from vsis_hil.mcaplog.reader import McapLog

    topics = sorted({t for t, _ in _SERVO_FROM_BUS.values()})
    by_topic: dict[str, list[tuple[int, dict]]] = defaultdict(list)
    for p in paths:
        for m in McapLog(p).messages(topics=topics):
            by_topic[m.topic].append((m.log_time_ns, m.data))
    base = sorted(by_topic.get("/can/fbw/ElevatorServoStatus", []), key=lambda r: r[0])
    if not base:
        return []
    times = np.array([t for t, _ in base], dtype=np.int64)
    cols: dict[str, np.ndarray] = {}
    for field_name, (topic, sig) in _SERVO_FROM_BUS.items():
        recs = sorted(by_topic.get(topic, []), key=lambda r: r[0])
        if not recs:
            continue
        rt = np.array([t for t, _ in recs], dtype=np.int64)
        rv = np.array([float(d.get(sig, math.nan)) for _, d in recs])
        # each sample holds until the next one (the bus's sample and hold)
        idx = np.searchsorted(rt, times, side="right") - 1
        cols[field_name] = np.where(idx >= 0, rv[np.clip(idx, 0, None)], math.nan)
    return [(int(t), {k: float(v[i]) for k, v in cols.items()}) for i, t in enumerate(times.tolist())]


def _on_grid(s: Mapping[str, np.ndarray], key: str, t: np.ndarray) -> np.ndarray:
    if key not in s or len(s["t_s"]) == 0:
        return np.full_like(t, np.nan)
    return np.interp(t, s["t_s"], s[key])


def aligned(series: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """The signals the measures need, on the plant's time grid."""
    pt = series.get("/plant/truth", {})
    ct = series.get("/diag/controller", {})
    sv = series.get("/diag/servo", {})
    if "t_s" not in pt:
        return {}
    t = pt["t_s"]
    out = {"t_s": t}
    for k in ("roc_m_s", "theta_rad", "phi_rad", "q_rad_s", "p_rad_s", "r_rad_s", "beta_rad", "alt_m",
              "tas_m_s", "de_rad", "da_rad", "he_nm", "ha_nm"):
        out[k] = _on_grid(pt, k, t)
    for k in ("de_cmd_rad", "da_cmd_rad", "de_req_rad", "da_req_rad", "theta_ref_rad", "phi_ref_rad",
              "theta_dot_ref_rad_s", "phi_dot_ref_rad_s", "u_req_q_rad", "u_req_p_rad_s", "stick_pitch_deg",
              "stick_roll_deg", "servo_active", "nu_q", "nu_h_q", "nu_p", "nu_h_p"):
        out[k] = _on_grid(ct, k, t)
    for k in ("de_current_a", "da_current_a", "de_i_max_a", "da_i_max_a", "de_saturated", "da_saturated",
              "de_headroom_up_rad", "de_headroom_down_rad", "da_headroom_up_rad", "da_headroom_down_rad",
              "interlock_state"):
        out[k] = _on_grid(sv, k, t)
    return out


#: a deflection within this of the travel is at the stop: the stick frame's resolution, deg
STOP_TOLERANCE_DEG = 1e-3


def stick_stop_measures(deflection_deg: np.ndarray, travel_deg: float) -> dict[str, float]:
    """Fraction of the samples with the stick at a stop, and the largest deflection, deg."""
    d = np.abs(np.asarray(deflection_deg, dtype=float))
    if not d.size:
        return {"at_stop_frac": math.nan, "max_abs_deg": math.nan}
    return {"at_stop_frac": float(np.mean(d >= travel_deg - STOP_TOLERANCE_DEG)), "max_abs_deg": float(np.nanmax(d))}


def compute_metrics(series: Mapping[str, Mapping[str, np.ndarray]], events: list[dict], *, task: RocTaskParams,
                    trim_de_rad: float, trim_da_rad: float, roc_offset_m_s: float = 0.0,
                    stick_travel: tuple[float, float] | None = None) -> dict[str, Any]:
    """The measures; the task's command is flown on top of the trimmed rate of climb ``roc_offset_m_s``
    (as the pilot model flies it); ``stick_travel`` (pitch, roll), in the stick frame's deg, gives
    the time at the stick's stops."""
    a = aligned(series)
    if not a or len(a["t_s"]) < 2:
        return {"error": "no plant data in the log"}
    t = a["t_s"]
    dt = float(np.median(np.diff(t)))
    active_task = np.array([task.active(x) for x in t])
    cmd = np.array([task.command_m_s(x) for x in t]) + np.where(active_task, roc_offset_m_s, 0.0)
    engaged = np.nan_to_num(a["servo_active"]) > 0.5
    m: dict[str, Any] = {"duration_s": float(t[-1] - t[0] + dt), "sample_s": dt}
    m["performance_ratio"] = performance_ratio(a["roc_m_s"], cmd, task.band_frac, active_task)
    stick = a["stick_pitch_deg"][active_task]
    m["pitch_control_activity_deg2"] = float(np.nanvar(stick)) if stick.size else math.nan
    if stick_travel is not None:
        m["stick"] = {axis: stick_stop_measures(a[f"stick_{axis}_deg"][active_task], travel)
                      for axis, travel in zip(("pitch", "roll"), stick_travel)}
    sat: dict[str, Any] = {}
    for axis, short, req, rate in (("elevator", "de", "u_req_q_rad", "q_rad_s"), ("aileron", "da", "u_req_p_rad_s", "p_rad_s")):
        flag = np.nan_to_num(a[f"{short}_saturated"]) > 0.5
        combined = flag & (np.nan_to_num(a[req]) * np.nan_to_num(a[rate]) < 0)
        sat[axis] = {"max_continuous_s": longest_run_s(flag, dt), "total_s": float(flag.sum() * dt),
                     "combined_max_continuous_s": longest_run_s(combined, dt),
                     "combined_total_s": float(combined.sum() * dt)}
    m["saturation"] = sat
    inc = {}
    for axis, short, trim in (("elevator", "de", trim_de_rad), ("aileron", "da", trim_da_rad)):
        ach = a[f"{short}_rad"][engaged] - trim if engaged.any() else np.array([0.0])
        req = a[f"{short}_req_rad"][engaged] - trim if engaged.any() else np.array([0.0])
        inc[axis] = {"max_achieved_deg": float(np.degrees(np.nanmax(np.abs(ach)))),
                     "max_requested_deg": float(np.degrees(np.nanmax(np.abs(req)))),
                     "achieved_up_deg": float(np.degrees(np.nanmax(ach))),
                     "achieved_down_deg": float(np.degrees(np.nanmin(ach)))}
    m["increment"] = inc
    track = {}
    sel = engaged & active_task
    for axis, ref, meas in (("pitch", "theta_dot_ref_rad_s", "theta_dot"), ("roll", "phi_dot_ref_rad_s", "phi_dot")):
        if meas == "theta_dot":
            rate = a["q_rad_s"] * np.cos(a["phi_rad"]) - a["r_rad_s"] * np.sin(a["phi_rad"])
        else:
            rate = a["p_rad_s"] + np.tan(a["theta_rad"]) * (a["q_rad_s"] * np.sin(a["phi_rad"])
                                                          + a["r_rad_s"] * np.cos(a["phi_rad"]))
        if sel.sum() > 10:
            track[axis] = {"nrms": normalised_rms(rate[sel] - a[ref][sel], a[ref][sel]),
                           "rms_rad_s": float(np.sqrt(np.nanmean((rate[sel] - a[ref][sel]) ** 2)))}
        else:
            track[axis] = {"nrms": math.nan, "rms_rad_s": math.nan}
    m["tracking"] = track
    m["engaged_s"] = float(engaged.sum() * dt)
    m["max_beta_deg"] = float(np.degrees(np.nanmax(np.abs(a["beta_rad"]))))
    il = [e for e in events if e.get("event") == "interlock"]
    m["interlock_events"] = [{"t_s": round(e["t_s"], 3), "reason": e.get("reason"), "from": e.get("from"),
                              "to": e.get("to")} for e in il]
    e2e = [e for e in events if str(e.get("event", "")).startswith("e2e")]
    m["e2e"] = {"faults": len(e2e)}
    settings = [e for e in events if e.get("event") == "setting"]
    m["settings_changes"] = [{"t_s": round(e["t_s"], 3), "setting_id": e.get("setting_id"),
                              "value": e.get("value"), "status": e.get("status")} for e in settings]
    return _finite(m)


def _finite(obj: Any) -> Any:
    """NaN and inf become None so summary.json stays strict JSON."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, np.generic):
        return _finite(obj.item())
    return obj
