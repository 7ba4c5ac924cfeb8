"""The run's dependent measures (DESIGN 3; keys documented in docs/bench.md), from its time series.

Time series come from the log (:func:`series_from_mcap`) or straight from memory. The servo
measures (saturation and combined-flag stretches, achieved and requested increments) are taken at
the frames' rate when the log holds the bus frames (:func:`frame_series`: every servo status frame,
1 kHz for the elevator and aileron, every ``SurfaceCmd`` and ``SensorRates`` frame); the others, and
the servo measures of a log without frames, on the 100 Hz diagnostic grid the nodes log on
(``logging.diag_every_ticks``). ``sample_rate_hz`` in the summary says which.

``summary.json`` keys (units in the names):

- ``performance_ratio``: fraction of task time with the rate of climb (``task.kind: roc``) or the
  bank angle (``bank``) inside the task's band;
- ``pitch_control_activity_deg2``, ``roll_control_activity_deg2``: variance of the stick during the task;
- ``saturation``: per axis ``max_continuous_s`` and ``total_s`` of the servo saturation flag, and the
  same for the ``combined`` flag (saturated while the pilot's requested input opposes the present
  motion: ``u_req * rate < 0``);
- ``increment``: per axis the largest achieved and requested surface increment from trim, deg, both
  ways and each way (``achieved_up_deg``, ``achieved_down_deg``, ``requested_up_deg``,
  ``requested_down_deg``; :func:`request_ratio` compares them direction by direction);
- ``stick``: per axis ``at_stop_frac``, the fraction of task time with the stick at a stop, and
  ``max_abs_deg``, its largest deflection;
- ``tracking``: per axis while engaged during the task: RMS of (Euler rate - reference rate), its
  normalised RMS (null while the axis's reference is idle: its RMS rate below
  :data:`IDLE_REFERENCE_RAD_S`), and the RMS of (attitude - reference attitude) in deg, which keeps
  its meaning when the reference is idle (a wings-level roll axis);
- ``time_base``: which time each measure is taken over (task, engaged task, engaged, or the run);
- ``interlock_events``, ``e2e``: counts and the events themselves;
- ``realtime``: per node loop jitter, compute time and deadline misses (real-time mode only).
"""

from __future__ import annotations

import math
from collections import defaultdict
from typing import Any, Iterable, Mapping, Sequence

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
        #: rows that came as tables (:meth:`add_rows`): per topic, (times, names, table) blocks
        self.tables: dict[str, list[tuple[np.ndarray, list, np.ndarray]]] = {}
        self.events: list[dict] = []
        #: the recorded frames' rows :meth:`frame_sink` kept, and per measured key (bus index, codec)
        self._frame_rows: list = []
        self._frame_keys: dict = {}

    def __call__(self, topic: str, data: dict, log_time_ns: int) -> None:
        if topic in DIAG_TOPICS:
            self.rows[topic].append((log_time_ns, data))
        elif topic.startswith("/events/"):
            rec = dict(data)
            rec.setdefault("event", rec.get("name"))
            self.events.append({"topic": topic, "log_time_ns": log_time_ns, **rec})

    def add_rows(self, topic: str, names: Sequence[str], times_ns: Sequence[int], table) -> None:
        """Many rows of one diagnostic topic at once (as :meth:`__call__` takes them one by one):
        ``table`` shape (rows, fields) in ``names``' order, row ``i`` at ``times_ns[i]``."""
        if topic in DIAG_TOPICS:
            self.tables.setdefault(topic, []).append((np.asarray(times_ns, dtype=np.int64), list(names),
                                                       np.asarray(table, dtype=float)))

    def has(self, topic: str) -> bool:
        """Whether rows of ``topic`` came in."""
        return bool(self.rows.get(topic)) or bool(self.tables.get(topic))

    def frame_sink(self, protocol, buses: Sequence[str]):
        """A :attr:`~vsis_hil.mcaplog.recorder.FrameRecorder.tee` keeping the recorded frames of
        :data:`FRAME_TOPICS`' messages, for :meth:`frames`."""
        from vsis_hil.mcaplog.recorder import _DTYPE

        index = {b: i for i, b in enumerate(buses)}
        for key, (topic, _sigs) in FRAME_TOPICS.items():
            _, _, bus, name = topic.split("/")
            if bus in index and name in protocol.bus(bus).messages:
                self._frame_keys[key] = (index[bus], protocol.message(name, bus))
        wanted = np.array(sorted(b << 32 | c.frame_id for b, c in self._frame_keys.values()), dtype=np.int64)
        rows_kept = self._frame_rows

        def tee(block, n: int) -> None:
            rows = np.frombuffer(block, dtype=_DTYPE, count=n)
            keys = rows["bus"].astype(np.int64) << 32 | rows["id"].astype(np.int64)
            rows_kept.append(rows[np.isin(keys, wanted)].copy())
        return tee

    def frames(self, t0_ns: int) -> dict[str, dict[str, np.ndarray]]:
        """What :func:`frame_series` reads from the log, from the frames :meth:`frame_sink` kept:
        each message decoded by its codec, in log order."""
        out: dict[str, dict[str, np.ndarray]] = {}
        if not self._frame_rows:
            return out
        rows = np.concatenate(self._frame_rows)
        for key, (bi, codec) in self._frame_keys.items():
            mine = rows[(rows["bus"] == bi) & (rows["id"] == codec.frame_id)]
            if not len(mine):
                continue
            mine = mine[np.argsort(mine["log_ns"], kind="stable")]
            decode = codec.decode_record
            recs = [decode(bytes(d[:n])) for d, n in zip(mine["data"], mine["dlc"])]
            s = {"t_s": (mine["log_ns"].astype(np.int64) - t0_ns) / 1e9}
            for sig in FRAME_TOPICS[key][1]:
                j = codec.index[sig]
                s[sig] = np.array([math.nan if r[j] is None else float(r[j]) for r in recs])
            out[key] = s
        return out

    def series(self, t0_ns: int | None = None) -> tuple[dict, list, int]:
        """``(series, events, t0_ns)``: per topic its fields as float arrays (a missing or None
        value NaN) and ``t_s`` from ``t0_ns`` (default: the first row's time); the events in log
        time order, each with its ``t_s``."""
        rows = self.rows
        if t0_ns is None:
            firsts = [min(t for t, _ in r) for r in rows.values() if r]
            firsts += [int(b[0].min()) for blocks in self.tables.values() for b in blocks if len(b[0])]
            t0_ns = min(firsts) if firsts else 0
        series = {}
        for topic, blocks in self.tables.items():
            if rows.get(topic):
                raise ValueError(f"{topic}: rows came both one by one and as tables")
            names = blocks[0][1]
            if any(b[1] != names for b in blocks):
                raise ValueError(f"{topic}: tables with different fields")
            t = np.concatenate([b[0] for b in blocks])
            table = np.concatenate([b[2] for b in blocks])
            order = np.argsort(t, kind="stable")
            s = {"t_s": (t[order] - t0_ns) / 1e9}
            for j, k in enumerate(names):
                s[k] = table[order, j].copy()
            series[topic] = s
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


def _logged_column(topic: str, records: Iterable[Mapping[str, Any]], py_name: str) -> np.ndarray:
    """Signal ``py_name`` (the cores' name) of decoded records of ``topic``: logs hold it under its
    DBC name (:mod:`vsis_hil.mcaplog.decoded`), logs written before that under ``py_name``; NaN
    where absent or null."""
    from vsis_hil.mcaplog.decoded import dbc_field

    dbc = dbc_field(topic.rsplit("/", 1)[-1], py_name)
    out = []
    for d in records:
        v = d.get(dbc)
        if v is None:
            v = d.get(py_name)
        out.append(math.nan if v is None else float(v))
    return np.array(out, dtype=float)


#: servo diagnostics and the bus signals that carry them: (topic, Python signal name) per diagnostics field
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
        rv = _logged_column(topic, (d for _, d in recs), sig)
        # each sample holds until the next one (the bus's sample and hold)
        idx = np.searchsorted(rt, times, side="right") - 1
        cols[field_name] = np.where(idx >= 0, rv[np.clip(idx, 0, None)], math.nan)
    return [(int(t), {k: float(v[i]) for k, v in cols.items()}) for i, t in enumerate(times.tolist())]


#: the bus topics the frame-rate measures read: (topic, signals by their Python names)
FRAME_TOPICS = {
    "elevator": ("/can/fbw/ElevatorServoStatus", ("surface_rad", "saturated", "active")),
    "aileron": ("/can/fbw/AileronServoStatus", ("surface_rad", "saturated", "active")),
    "rudder": ("/can/fbw/RudderServoStatus", ("surface_rad", "saturated", "active")),
    "command": ("/can/fbw/SurfaceCmd", ("de_cmd_rad", "da_cmd_rad", "dr_cmd_rad")),
    "rates": ("/can/sim/SensorRates", ("p_rad_s", "q_rad_s")),
}


def frame_series(paths: Iterable[str], t0_ns: int) -> dict[str, dict[str, np.ndarray]]:
    """The decoded frames of :data:`FRAME_TOPICS` in the logs, per key: ``t_s`` (from ``t0_ns``) and
    each signal, in log order; keys without a frame are left out."""
    from vsis_hil.mcaplog.reader import McapLog

    by_topic = {topic: key for key, (topic, _) in FRAME_TOPICS.items()}
    rows: dict[str, list] = defaultdict(list)
    for p in paths:
        for m in McapLog(p).messages(topics=list(by_topic)):
            rows[by_topic[m.topic]].append((m.log_time_ns, m.data))
    out = {}
    for key, recs in rows.items():
        recs.sort(key=lambda r: r[0])
        s = {"t_s": (np.array([t for t, _ in recs], dtype=np.int64) - t0_ns) / 1e9}
        topic = FRAME_TOPICS[key][0]
        for sig in FRAME_TOPICS[key][1]:
            s[sig] = _logged_column(topic, (d for _, d in recs), sig)
        out[key] = s
    return out


def combined_flag(saturated: np.ndarray, u_req: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """The paper's combined flag: the servo saturated while the pilot's requested input opposes
    the aircraft's present motion (``u_req * rate < 0``; a missing value counts as 0)."""
    flag = np.nan_to_num(np.asarray(saturated, dtype=float)) > 0.5
    return flag & (np.nan_to_num(u_req) * np.nan_to_num(rate) < 0)


def _hold(t_src: np.ndarray, v_src: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``v_src`` sampled and held at the times ``t`` (the latest sample at or before each; NaN before the first)."""
    if len(t_src) == 0:
        return np.full(len(t), np.nan)
    idx = np.searchsorted(t_src, t, side="right") - 1
    return np.where(idx >= 0, v_src[np.clip(idx, 0, None)], np.nan)


def frame_servo_measures(frames: Mapping[str, Mapping[str, np.ndarray]], diag: Mapping[str, np.ndarray],
                         trim_rad: Mapping[str, float], period_s: Mapping[str, float]) -> tuple[dict, dict] | None:
    """Saturation and increment measures of every servo axis at its status frames' rate.

    Stretches count frames times the frame's period (``period_s`` per axis: the DBC cycle); the
    combined flag takes the measured rate of the ``SensorRates`` frame at or before each status
    frame and the pilot's request from the controller's diagnostics (``diag``: ``/diag/controller``,
    held); the requested increment is the ``SurfaceCmd`` frame's, which is the INDI's
    ``delta_0 + du`` once the engage fade-in has ended. Returns ``(saturation, increment)``, or
    None without status frames."""
    if "elevator" not in frames or "aileron" not in frames:
        return None
    sat: dict[str, Any] = {}
    inc: dict[str, Any] = {}
    cmd = frames.get("command")
    rates = frames.get("rates")
    for axis, short, req, rate in (("elevator", "de", "u_req_q_rad", "q_rad_s"), ("aileron", "da", "u_req_p_rad_s", "p_rad_s"),
                                   ("rudder", "dr", None, None)):
        f = frames.get(axis)
        if f is None or not len(f["t_s"]):
            continue
        dt = period_s[axis]
        flag = np.nan_to_num(f["saturated"]) > 0.5
        sat[axis] = {"max_continuous_s": longest_run_s(flag, dt), "total_s": float(flag.sum() * dt)}
        if req is not None:
            u = _hold(diag.get("t_s", np.array([])), diag.get(req, np.array([])), f["t_s"])
            w = _hold(rates["t_s"], rates[rate], f["t_s"]) if rates is not None else np.full(len(flag), np.nan)
            combined = combined_flag(flag, u, w)
            sat[axis].update({"combined_max_continuous_s": longest_run_s(combined, dt),
                              "combined_total_s": float(combined.sum() * dt)})
        active = np.nan_to_num(f["active"]) > 0.5
        trim = trim_rad[axis]
        ach = f["surface_rad"][active] - trim if active.any() else np.array([0.0])
        d = {"max_achieved_deg": float(np.degrees(np.nanmax(np.abs(ach)))), **_directions("achieved", ach)}
        if cmd is not None and len(cmd["t_s"]):
            on = _hold(f["t_s"], active.astype(float), cmd["t_s"]) > 0.5
            rq = cmd[f"{short}_cmd_rad"][on] - trim if on.any() else np.array([0.0])
            d["max_requested_deg"] = float(np.degrees(np.nanmax(np.abs(rq))))
            if req is not None:
                d.update(_directions("requested", rq))
        inc[axis] = d
    return sat, inc


def _directions(what: str, inc_rad: np.ndarray) -> dict[str, float]:
    """The largest increment from trim each way, deg: ``<what>_up_deg`` >= 0 (positive deflection),
    ``<what>_down_deg`` <= 0 (0 where the surface never went that way)."""
    return {f"{what}_up_deg": float(np.degrees(max(0.0, np.nanmax(inc_rad)))),
            f"{what}_down_deg": float(np.degrees(min(0.0, np.nanmin(inc_rad))))}


def request_ratio(inc: Mapping[str, float]) -> float:
    """How far the request exceeded what the surface achieved, the paper's "requested deflections
    exceeded the achieved ones by factors of ..." (section VI): per direction, the largest
    requested increment over the largest achieved one the same way, and the larger of the two
    directions (NaN where the surface never moved either way). Per direction because a servo holding
    a trim offset has its band off-centre: the largest request one way and the largest achievement
    the other way measure two different limits."""
    ratios = [abs(inc[f"requested_{d}_deg"]) / abs(inc[f"achieved_{d}_deg"])
              for d in ("up", "down") if abs(inc[f"achieved_{d}_deg"]) > 0.0]
    return max(ratios) if ratios else math.nan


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
              "tas_m_s", "de_rad", "da_rad", "dr_rad", "he_nm", "ha_nm"):
        out[k] = _on_grid(pt, k, t)
    for k in ("de_cmd_rad", "da_cmd_rad", "de_req_rad", "da_req_rad", "theta_ref_rad", "phi_ref_rad",
              "theta_dot_ref_rad_s", "phi_dot_ref_rad_s", "u_req_q_rad", "u_req_p_rad_s", "stick_pitch_deg",
              "stick_roll_deg", "servo_active", "nu_q", "nu_h_q", "nu_p", "nu_h_p", "dr_cmd_rad"):
        out[k] = _on_grid(ct, k, t)
    for k in ("de_current_a", "da_current_a", "de_i_max_a", "da_i_max_a", "de_saturated", "da_saturated",
              "de_headroom_up_rad", "de_headroom_down_rad", "da_headroom_up_rad", "da_headroom_down_rad",
              "interlock_state", "dr_saturated", "dr_current_a", "dr_i_max_a"):
        out[k] = _on_grid(sv, k, t)
    return out


#: a reference whose RMS rate is below this is idle (rad/s, 0.5 deg/s): a normalised RMS against it
#: would divide by the reference's own noise
IDLE_REFERENCE_RAD_S = math.radians(0.5)

#: the time each measure of the summary is taken over: the task (from ``task.start_s`` to the end),
#: the engaged part of the task, the engaged time, or the whole run
TIME_BASE = {"performance_ratio": "task", "pitch_control_activity_deg2": "task",
             "roll_control_activity_deg2": "task", "stick": "task", "tracking": "engaged task",
             "increment": "engaged", "saturation": "run", "max_beta_deg": "run"}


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
                    stick_travel: tuple[float, float] | None = None,
                    frames: Mapping[str, Mapping[str, np.ndarray]] | None = None, trim_dr_rad: float = 0.0,
                    frame_period_s: Mapping[str, float] | None = None) -> dict[str, Any]:
    """The measures; the task's command is flown on top of the trimmed rate of climb ``roc_offset_m_s``
    (as the pilot model flies it); ``stick_travel`` (pitch, roll), in the stick frame's deg, gives
    the time at the stick's stops; ``frames`` (:func:`frame_series`) with their periods per axis
    (``frame_period_s``) give the servo measures at the frames' rate."""
    a = aligned(series)
    if not a or len(a["t_s"]) < 2:
        return {"error": "no plant data in the log"}
    t = a["t_s"]
    dt = float(np.median(np.diff(t)))
    active_task = np.array([task.active(x) for x in t])
    cmd = np.array([task.command_m_s(x) for x in t]) + np.where(active_task, roc_offset_m_s, 0.0)
    engaged = np.nan_to_num(a["servo_active"]) > 0.5
    m: dict[str, Any] = {"duration_s": float(t[-1] - t[0] + dt), "sample_s": dt}
    if task.kind == "bank":
        bank_cmd = np.array([task.bank_command_rad(x) for x in t])
        inside = np.abs(a["phi_rad"] - bank_cmd) <= math.radians(task.bank_band_deg)
        m["performance_ratio"] = float(inside[active_task].mean()) if active_task.any() else math.nan
    else:
        m["performance_ratio"] = performance_ratio(a["roc_m_s"], cmd, task.band_frac, active_task)
    m["task"] = {"kind": task.kind, "time_s": float(active_task.sum() * dt)}
    for axis in ("pitch", "roll"):
        stick = a[f"stick_{axis}_deg"][active_task]
        m[f"{axis}_control_activity_deg2"] = float(np.nanvar(stick)) if stick.size else math.nan
    if stick_travel is not None:
        m["stick"] = {axis: stick_stop_measures(a[f"stick_{axis}_deg"][active_task], travel)
                      for axis, travel in zip(("pitch", "roll"), stick_travel)}
    sat: dict[str, Any] = {}
    for axis, short, req, rate in (("elevator", "de", "u_req_q_rad", "q_rad_s"), ("aileron", "da", "u_req_p_rad_s", "p_rad_s")):
        flag = np.nan_to_num(a[f"{short}_saturated"]) > 0.5
        combined = combined_flag(flag, a[req], a[rate])
        sat[axis] = {"max_continuous_s": longest_run_s(flag, dt), "total_s": float(flag.sum() * dt),
                     "combined_max_continuous_s": longest_run_s(combined, dt),
                     "combined_total_s": float(combined.sum() * dt)}
    rudder = not np.all(np.isnan(a["dr_saturated"]))
    if rudder:
        # the yaw channel has no pilot input (the sideslip controller flies it): no combined flag
        flag = np.nan_to_num(a["dr_saturated"]) > 0.5
        sat["rudder"] = {"max_continuous_s": longest_run_s(flag, dt), "total_s": float(flag.sum() * dt)}
    m["saturation"] = sat
    inc = {}
    for axis, short, trim in (("elevator", "de", trim_de_rad), ("aileron", "da", trim_da_rad)):
        ach = a[f"{short}_rad"][engaged] - trim if engaged.any() else np.array([0.0])
        req = a[f"{short}_req_rad"][engaged] - trim if engaged.any() else np.array([0.0])
        inc[axis] = {"max_achieved_deg": float(np.degrees(np.nanmax(np.abs(ach)))),
                     "max_requested_deg": float(np.degrees(np.nanmax(np.abs(req)))),
                     **_directions("achieved", ach), **_directions("requested", req)}
    if rudder and engaged.any():
        # the rudder's trim is where the run starts (the servo is declutched at the trim)
        dr = a["dr_rad"]
        ach = dr[engaged] - dr[0]
        inc["rudder"] = {"max_achieved_deg": float(np.degrees(np.nanmax(np.abs(ach))))}
    m["increment"] = inc
    m["sample_rate_hz"] = {"servo": round(1.0 / dt, 3), "other": round(1.0 / dt, 3)}
    fm = (frame_servo_measures(frames, series.get("/diag/controller", {}),
                               {"elevator": trim_de_rad, "aileron": trim_da_rad, "rudder": trim_dr_rad},
                               frame_period_s or {"elevator": 1e-3, "aileron": 1e-3, "rudder": 1e-2})
          if frames else None)
    if fm is not None:
        m["saturation"], m["increment"] = fm
        periods = frame_period_s or {"elevator": 1e-3, "aileron": 1e-3, "rudder": 1e-2}
        m["sample_rate_hz"]["servo"] = {axis: 1.0 / periods[axis] for axis in fm[0]}
    track = {}
    sel = engaged & active_task
    for axis, ref, meas, att, att_ref in (("pitch", "theta_dot_ref_rad_s", "theta_dot", "theta_rad", "theta_ref_rad"),
                                          ("roll", "phi_dot_ref_rad_s", "phi_dot", "phi_rad", "phi_ref_rad")):
        if meas == "theta_dot":
            rate = a["q_rad_s"] * np.cos(a["phi_rad"]) - a["r_rad_s"] * np.sin(a["phi_rad"])
        else:
            rate = a["p_rad_s"] + np.tan(a["theta_rad"]) * (a["q_rad_s"] * np.sin(a["phi_rad"])
                                                          + a["r_rad_s"] * np.cos(a["phi_rad"]))
        if sel.sum() > 10:
            ref_rms = float(np.sqrt(np.nanmean(a[ref][sel] ** 2)))
            idle = not ref_rms >= IDLE_REFERENCE_RAD_S
            track[axis] = {"nrms": math.nan if idle else normalised_rms(rate[sel] - a[ref][sel], a[ref][sel]),
                           "rms_rad_s": float(np.sqrt(np.nanmean((rate[sel] - a[ref][sel]) ** 2))),
                           "reference_rms_rad_s": ref_rms, "reference_idle": idle,
                           "attitude_rms_deg": float(np.degrees(np.sqrt(np.nanmean((a[att][sel] - a[att_ref][sel]) ** 2))))}
        else:
            track[axis] = {"nrms": math.nan, "rms_rad_s": math.nan, "reference_rms_rad_s": math.nan,
                           "reference_idle": None, "attitude_rms_deg": math.nan}
    m["tracking"] = track
    m["time_base"] = dict(TIME_BASE)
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
