"""``replay sensors`` as a bench run with the plant replaced by the recording.

The controller, the servo emulators, the crew stations (stick, safety-pilot panel, experimenter)
and the logger run as in ``vsis-hil bench``, in the same time modes, placements and buses; where
the 6-DOF plant would be, a :class:`~vsis_hil.nodes.recorded.RecordedPlantNode` sends the
recording's frames tick by tick. The engage sequence is the scenario's (``scenario.engage``), or
the recording's own when it has the crew's trigger frames; the servo status comes from the live
servos unless the recording has it. Whatever else the recording supplies (stick, settings,
interlock status) goes out in place of the live node's message.

The controller tracks the recorded aircraft until the servos become active (its reference
models follow the measured attitude and rates, increments zero), so it engages bumplessly from
the recording's state. The run is trimmed at the recording's flight condition (its first air
data) unless a configuration is given, so the law's trim information (``K_theta``, ``T_theta2``,
the trim deflections) belongs to that condition and not to the bench's default.

The report (:func:`replay_sensors_run`) says what happened: when the controller engaged and for
how long, its fail-silent ticks, the age of its sensor data, the E2E errors, the comparison of
its commands with the recorded ones over the engaged window (or why there is none) and how its
commands answered the recorded motion.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from vsis_hil.errors import ConfigError, InputFileError
from vsis_hil.nodes.plant import SENSOR_FRAMES
from vsis_hil.nodes.recorded import RecordedPlantNode, WithoutMessages
from vsis_hil.protocol.dbc import Protocol
from vsis_hil.replay.frames import FrameCodecs, Recording

__all__ = ["prepare_schedule", "replay_sensors_run", "plot_run_report",
           "RecordedSchedule"]

#: messages the live controller sends: their recorded frames are compared, never sent
CONTROLLER_MESSAGES = ("SurfaceCmd", "VssSettingAck")
#: lock-step clock frames: the replay's run has its own time line
CLOCK_MESSAGES = ("Clock", "ClockAck")
#: the crew's trigger messages: recorded, they replace the scenario's engage sequence
TRIGGER_MESSAGES = ("SafetyPilotPanel", "ExperimenterTriggers")
#: per controlled axis: the command signal, the recorded rate and attitude it answers
AXES = (("elevator", "de_cmd_rad", "q_rad_s", "theta_rad"),
        ("aileron", "da_cmd_rad", "p_rad_s", "phi_rad"),
        ("rudder", "dr_cmd_rad", "r_rad_s", "beta_rad"))
_SENSOR_OF = {n: m for m, names in SENSOR_FRAMES.items() for n in names}


@dataclass
class RecordedSchedule:
    """A recording cut to the run's ticks (tick 0 = the window's first tick)."""

    #: run tick -> ((message, record), ...) to send then
    frames: dict[int, list[tuple[str, tuple]]]
    n_ticks: int
    #: the recording's tick of run tick 0, and how the recording's ticks were found
    k0: int
    tick_source: str
    #: messages the recording supplies to the run
    supplied: set[str]
    #: recorded SurfaceCmd by run tick (de, da, dr), for the comparison
    recorded_cmd: dict[int, tuple[float, float, float]]
    #: recorded readings on every tick (the last recorded value held; NaN before the first)
    readings: dict[str, np.ndarray]
    #: frames not sent, by reason; frames moved to a later tick (two of a message in one tick)
    left_out: dict[str, int] = field(default_factory=dict)
    moved: int = 0
    unknown_ids: dict[str, int] = field(default_factory=dict)


def prepare_schedule(frames, protocol: Protocol, dt_s: float, *, t0_s: float | None = None,
                     start_s: float | None = None, end_s: float | None = None) -> RecordedSchedule:
    """The recording's frames by the run tick they go out at.

    The tick a recorded frame was sent at is read as in the open-loop replay
    (:func:`~vsis_hil.replay.openloop.emit_ticks`); the window starts at the recording's first
    tick (or ``start_s`` after it). Heartbeats and clock frames are left out (the run's nodes send
    their own), and so are the controller's messages (its commands are what the run produces);
    frames of an id no DBC message of their bus has are counted, not sent. Two frames of one
    cyclic message in one tick (a recording faster than the bus cycle, a real-time log's jitter):
    the newer goes out, as a receiver would read it; two of an event message (settings,
    triggers): the second goes out at the next tick that message has free.
    """
    from vsis_hil.replay.openloop import _starts_early, emit_ticks

    ticks, source = emit_ticks(frames, protocol, dt_s, t0_s)
    if not ticks.size:
        raise InputFileError("the recording has no frames")
    k_first = int(ticks.min()) + (1 if source == "clock" and _starts_early(frames, ticks) else 0)
    k0 = k_first + (int(math.floor(start_s / dt_s + 1e-9)) if start_s is not None else 0)
    k_last = int(ticks.max())
    if end_s is not None:
        k_last = min(k_last, k_first + int(math.floor(end_s / dt_s + 1e-9)))
    if k_last < k0:
        raise ConfigError("--start", f"expected a window inside the recording "
                                     f"({(int(ticks.max()) - k_first) * dt_s:g} s), got start {start_s} s")
    n = k_last - k0 + 1
    codecs = FrameCodecs(protocol)
    out: dict[int, list[tuple[str, tuple]]] = {}
    busy: dict[str, set[int]] = {}
    recorded_cmd: dict[int, tuple[float, float, float]] = {}
    left_out: dict[str, int] = {}
    unknown = codecs.unknown
    moved = 0
    names_of = {m: protocol.message(m).fields for m in SENSOR_FRAMES}
    raw: dict[str, tuple[list[int], list[tuple]]] = {m: ([], []) for m in SENSOR_FRAMES}
    cmd_codec = protocol.message("SurfaceCmd")
    ci = cmd_codec.index
    for m, k in zip(frames, ticks.tolist()):
        codec = codecs.of(m)
        if codec is None:
            continue
        if not k0 <= k <= k_last:
            continue
        name = codec.name
        if name.startswith("Heartbeat_") or name in CLOCK_MESSAGES:
            left_out["heartbeats and clock"] = left_out.get("heartbeats and clock", 0) + 1
            continue
        if len(m.data) != codec.dlc:
            left_out["malformed"] = left_out.get("malformed", 0) + 1
            continue
        rec = codec.decode_record(bytes(m.data))
        if name in CONTROLLER_MESSAGES:
            if name == "SurfaceCmd":
                recorded_cmd[k - k0] = (rec[ci["de_cmd_rad"]], rec[ci["da_cmd_rad"]], rec[ci["dr_cmd_rad"]])
            left_out["the controller's (compared, not sent)"] = \
                left_out.get("the controller's (compared, not sent)", 0) + 1
            continue
        if protocol.message(name).bus != m.channel:
            left_out["on another bus than the DBC's"] = left_out.get("on another bus than the DBC's", 0) + 1
            continue
        t = k - k0
        taken = busy.setdefault(name, set())
        if t in taken and codec.send_type == "Cyclic":
            # a faster recording than the bus cycle, or a real-time log's jitter: the receiver
            # would read the newer one of the tick
            row = out[t]
            j = next(i for i, (nm, _r) in enumerate(row) if nm == name)
            row[j] = (name, rec)
            if name in raw:
                raw[name][1][-1] = rec
            left_out["superseded in their tick (the newer kept)"] = \
                left_out.get("superseded in their tick (the newer kept)", 0) + 1
            continue
        while t in taken:  # event messages (settings, triggers): every one is delivered
            t += 1
        if t != k - k0:
            moved += 1
        if t >= n:
            left_out["moved past the window's end"] = left_out.get("moved past the window's end", 0) + 1
            continue
        taken.add(t)
        out.setdefault(t, []).append((name, rec))
        if name in raw:
            raw[name][0].append(t)
            raw[name][1].append(rec)
    readings: dict[str, np.ndarray] = {}
    for msg, (ts, recs) in raw.items():
        if not ts:
            continue
        idx = np.full(n, -1, dtype=np.int64)
        idx[np.asarray(ts)] = np.arange(len(ts))
        idx = np.maximum.accumulate(idx)  # the last frame up to each tick
        values = np.asarray(recs, dtype=float)
        for j, sig in enumerate(names_of[msg]):
            col = np.where(idx >= 0, values[np.clip(idx, 0, None), j], np.nan)
            readings[sig] = col
    supplied = {name for frames_ in out.values() for name, _ in frames_}
    return RecordedSchedule(frames=out, n_ticks=n, k0=k0, tick_source=source, supplied=supplied,
                            recorded_cmd=recorded_cmd, readings=readings, left_out=left_out, moved=moved,
                            unknown_ids=unknown)


def _first_finite(a: np.ndarray | None) -> float | None:
    if a is None:
        return None
    f = a[np.isfinite(a)]
    return float(f[0]) if f.size else None


def run_config(cfg, sched: RecordedSchedule, *, condition_from_recording: bool, stick_given: bool):
    """The bench configuration of the replay's run: its length is the window's; without a
    recorded stick the stick is neutral (``scenario.stick.source: none``) unless the caller chose
    a source; the trim condition is the recording's first air data when asked. Returns the
    configuration and what was taken from the recording."""
    from vsis_hil.config import ConditionConfig

    r = dataclasses.replace
    dep = cfg.deployment
    if dep.placement == "processes":
        raise ConfigError("deployment.placement", "expected executive or threads for a sensors replay (the "
                                                  "recording is read in this process), got 'processes'")
    if "plant" in dep.external:
        raise ConfigError("deployment.external", "expected no external plant for a sensors replay (the "
                                                 "recording is the plant), got 'plant'")
    dt = cfg.control.dt_s
    taken: dict[str, Any] = {"duration_s": sched.n_ticks * dt}
    scenario = r(cfg.scenario, duration_s=max(sched.n_ticks * dt, 0.05))
    if "Stick" not in sched.supplied and not stick_given:
        scenario = r(scenario, stick=r(scenario.stick, source="none"))
        taken["stick"] = "neutral (the recording has no Stick; scenario.stick.source: none)"
    elif "Stick" in sched.supplied:
        taken["stick"] = "recorded"
    triggers = [m for m in TRIGGER_MESSAGES if m in sched.supplied]
    taken["engage"] = ("the recording's trigger frames (" + ", ".join(triggers) + ")" if triggers
                       else "the scenario's engage sequence (scenario.engage)")
    condition = cfg.condition
    if condition_from_recording:
        alt = _first_finite(sched.readings.get("alt_m"))
        tas = _first_finite(sched.readings.get("tas_m_s"))
        if alt is not None and tas is not None and -500 <= alt <= 12000 and 30 <= tas <= 300:
            condition = ConditionConfig(alt_m=round(alt, 1), tas_m_s=round(tas, 2), ias_m_s=None,
                                        roc_m_s=0.0, mistrim_ias_m_s=0.0)
            taken["condition"] = {"alt_m": condition.alt_m, "tas_m_s": condition.tas_m_s,
                                  "from": "the recording's first air data"}
        else:
            taken["condition"] = {"alt_m": condition.alt_m, "tas_m_s": condition.tas_m_s,
                                  "from": "the configuration (the recording's air data is missing or out of "
                                          "the trim's range)"}
    return r(cfg, scenario=scenario, condition=condition), taken


def replay_sensors_run(rec: Recording, cfg, *, config_source: str = "shipped default",
                       out_dir: str | os.PathLike = "vsis-replay", t0_s: float | None = None,
                       start_s: float | None = None, end_s: float | None = None,
                       plot: str | os.PathLike | None = None, progress: bool = False,
                       condition_from_recording: bool | None = None, stick_given: bool = False,
                       figures: bool = True) -> dict[str, Any]:
    """Replay ``rec`` in sensors mode as a bench run of ``cfg``; returns the report.

    The run's outputs (``run.mcap``, ``summary.json``, the bench's ``run.png``) go to
    ``out_dir``; ``plot`` writes the replay's own figure (recorded motion, live and recorded
    commands, the engaged time). ``condition_from_recording`` (default: when the configuration is
    the shipped default) trims the run at the recording's first air data.
    """
    from vsis_hil.bench.run import run_bench
    from vsis_hil.bench.world import build_world

    if not rec.frames:
        raise InputFileError(f"{rec.path}: no frames to replay")
    from vsis_hil.protocol import load_protocol

    protocol = load_protocol()
    dt = cfg.control.dt_s
    sched = prepare_schedule(rec.frames, protocol, dt, t0_s=t0_s, start_s=start_s, end_s=end_s)
    if condition_from_recording is None:
        condition_from_recording = config_source == "shipped default"
    cfg, taken = run_config(cfg, sched, condition_from_recording=condition_from_recording,
                            stick_given=stick_given)
    world = build_world(cfg, protocol)
    holder: dict[str, RecordedPlantNode] = {}

    def plant(w, _live):
        node = RecordedPlantNode(sched.frames, sched.n_ticks, rudder_servo=w.cfg.rudder_servo,
                                 truth_every_ticks=w.cfg.logging.diag_every_ticks)
        holder["plant"] = node
        return node

    def without_supplied(w, live):
        return WithoutMessages(live, sched.supplied) if sched.supplied & _sends(protocol, live) else live

    world.node_overrides = {"plant": plant, **{n: without_supplied for n in ("servo", "stick", "panel",
                                                                             "experimenter")}}
    missing = [m for m in SENSOR_FRAMES if m not in sched.supplied]
    if missing:
        print(f"warning: {rec.path}: no {', '.join(missing)} frames in the replayed window: the controller "
              f"runs without them (no SensorAngAccel: its measured angular acceleration is zero; no air "
              f"data: it flies at the trim's)", file=sys.stderr)
    if sched.unknown_ids:
        from vsis_hil.replay.frames import unknown_ids_warning

        print(unknown_ids_warning(rec.path, sched.unknown_ids, "not replayed"), file=sys.stderr)
    with warnings.catch_warnings():
        # the bench's task measures are means over the engaged task time, empty when nothing
        # engaged: NaN (null in summary.json), which numpy warns about
        warnings.simplefilter("ignore", RuntimeWarning)
        res = run_bench(world.cfg, out_dir, progress=progress, figures=figures, world=world)
    node = holder["plant"]
    report = run_report(sched, node, res.summary, world, protocol)
    report.update(mode="sensors", recording=rec.summary(), config=config_source, taken=taken,
                  missing_sensor_messages=missing,
                  out_dir=os.fspath(res.out_dir), log=os.fspath(res.mcap_path),
                  run_mode=world.cfg.deployment.mode, placement=world.cfg.deployment.placement,
                  buses={b: c.interface for b, c in world.cfg.buses.items()})
    if plot is not None:
        report["plot"] = plot_run_report(report, _series(sched, node, report), plot,
                                         f"replay sensors: {os.path.basename(rec.path)}")
    (Path(res.out_dir) / "replay.json").write_text(_json(report))
    return report


def _sends(protocol: Protocol, logic) -> set[str]:
    nodes = set(logic.dbc_nodes)
    return {c.name for c in protocol.all_messages() if set(c.senders) & nodes}


def _json(obj) -> str:
    import json

    from vsis_hil.bench.metrics import _finite

    return json.dumps(_finite(obj), indent=2) + "\n"


def _segments(active: np.ndarray, dt: float) -> list[list[float]]:
    """Runs of True as [start_s, end_s] (end exclusive)."""
    if not active.size:
        return []
    d = np.diff(np.concatenate(([0], active.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return [[round(s * dt, 6), round(e * dt, 6)] for s, e in zip(starts, ends)]


def _stats_ms(age: np.ndarray, dt: float) -> dict[str, float | None]:
    a = age[np.isfinite(age)]
    if not a.size:
        return {"p50_ms": None, "p99_ms": None, "max_ms": None}
    return {"p50_ms": float(np.percentile(a, 50) * dt * 1e3), "p99_ms": float(np.percentile(a, 99) * dt * 1e3),
            "max_ms": float(a.max() * dt * 1e3)}


def run_report(sched: RecordedSchedule, node: RecordedPlantNode, summary: Mapping, world,
               protocol: Protocol) -> dict[str, Any]:
    """What the run did: engage, fail-silent ticks, sensor age, E2E, comparison, response."""
    dt = world.cfg.control.dt_s
    n = sched.n_ticks
    active = node.active[:n]
    nodes = summary.get("nodes", {})
    ctrl = nodes.get("controller", {})
    e_ticks = np.flatnonzero(active)
    engage: dict[str, Any] = {"engaged": bool(e_ticks.size), "segments_s": _segments(active, dt),
                              "engaged_s": round(float(e_ticks.size * dt), 6),
                              "first_s": round(float(e_ticks[0] * dt), 6) if e_ticks.size else None,
                              "interlock_events": summary.get("metrics", {}).get("interlock_events", [])}
    silent = int(ctrl.get("fail_silent_ticks", 0))
    window = (int(e_ticks[0]), n - 1) if e_ticks.size else (0, n - 1)
    age = {}
    for m in SENSOR_FRAMES:
        if node.sent_ticks.get(m):
            age[m] = _stats_ms(node.sensor_age_ticks(m, *window), dt)
        else:
            age[m] = None
    e2e = {name: int(s.get("rx", {}).get("e2e_errors", 0)) for name, s in nodes.items()
           if isinstance(s, dict) and "rx" in s}
    report: dict[str, Any] = {
        "ticks": n, "tick_source": sched.tick_source, "dt_s": dt,
        "engage": engage,
        "fail_silent": {"ticks": silent, "fraction": silent / n if n else 0.0},
        "commands_limited": ctrl.get("commands_limited"),
        "sensor_age": {"window": "engaged" if e_ticks.size else "whole run", "messages": age},
        "e2e_errors": {"total": sum(e2e.values()), "by_node": e2e},
        "supplied_messages": sorted(sched.supplied),
        "left_out_frames": dict(sched.left_out), "moved_frames": sched.moved,
        "unknown_ids": dict(sched.unknown_ids),
        "bench": {"log": summary.get("log", {}).get("status"), "wall_s": summary.get("wall_s"),
                  "speed_x_realtime": summary.get("speed_x_realtime")},
    }
    if "executive" in summary and summary["executive"].get("timing"):
        t = summary["executive"]["timing"]
        report["bench"]["deadline_miss_rate"] = t.get("deadline_miss_rate")
        report["bench"]["ticks_skipped"] = t.get("ticks_skipped")
    report["comparison"] = _compare(sched, node, active, protocol, n)
    report["response"] = _response(sched, node, active, n, world)
    return report


def _compare(sched, node, active, protocol, n) -> dict[str, Any]:
    codec = protocol.message("SurfaceCmd")
    quanta = {s.py_name: s.scale for s in codec.signals}
    if not sched.recorded_cmd:
        return {"samples": 0, "why_none": "the recording has no SurfaceCmd frames: there are no recorded "
                                          "commands to compare the live ones with"}
    if not active.any():
        return {"samples": 0, "why_none": "the controller never engaged: its commands before engage follow "
                                          "the measured surfaces and are not compared"}
    ticks = np.array(sorted(k for k in sched.recorded_cmd if k < n and active[k] and np.isfinite(node.cmd[k, 0])),
                     dtype=np.int64)
    if not ticks.size:
        return {"samples": 0, "why_none": "no engaged tick has both a live and a recorded SurfaceCmd frame"}
    rec = np.array([sched.recorded_cmd[k] for k in ticks.tolist()])
    live = node.cmd[ticks]
    out: dict[str, Any] = {"samples": int(ticks.size), "window": "engaged", "signals": {}}
    ok = True
    for j, sig in enumerate(("de_cmd_rad", "da_cmd_rad", "dr_cmd_rad")):
        err = live[:, j] - rec[:, j]
        q = quanta[sig]
        mx = float(np.max(np.abs(err)))
        out["signals"][sig] = {"rms_error": float(np.sqrt(np.mean(err ** 2))), "max_error": mx, "quantum": q,
                               "max_error_counts": mx / q}
        ok &= mx / q <= 1.0 + 1e-9
    out["within_quantisation"] = bool(ok)
    return out


def _response(sched, node, active, n, world) -> dict[str, Any]:
    """Per axis over the engaged window: the command's largest increment from its value at
    engage, and its correlation with the recorded rate and attitude of that axis."""
    if not active.any():
        return {}
    e = np.flatnonzero(active)
    sel = np.zeros(n, dtype=bool)
    sel[e[0]:] = True
    sel &= active
    out = {}
    axes = AXES if world.cfg.rudder_servo else AXES[:2]
    for j, (axis, sig, rate, att) in enumerate(axes):
        cmd = node.cmd[:n, j]
        ok = sel & np.isfinite(cmd)
        if ok.sum() < 3:
            continue
        inc = cmd[ok] - cmd[ok][0]
        entry = {"max_increment_deg": float(np.degrees(np.max(np.abs(inc)))),
                 "increment_rms_deg": float(np.degrees(np.sqrt(np.mean(inc ** 2))))}
        for key, name in (("rate", rate), ("attitude", att)):
            r = sched.readings.get(name)
            if r is None:
                entry[f"correlation_with_{key}"] = None
                continue
            x = r[ok]
            good = np.isfinite(x)
            if good.sum() < 3 or np.std(x[good]) == 0 or np.std(inc[good]) == 0:
                entry[f"correlation_with_{key}"] = None
            else:
                entry[f"correlation_with_{key}"] = float(np.corrcoef(inc[good], x[good] - x[good][0])[0, 1])
        out[axis] = entry
    return out


def _series(sched: RecordedSchedule, node: RecordedPlantNode, report) -> dict[str, np.ndarray]:
    n = sched.n_ticks
    dt = report["dt_s"]
    rec_cmd = np.full((n, 3), np.nan)
    for k, v in sched.recorded_cmd.items():
        if k < n:
            rec_cmd[k] = v
    s = {"t_s": np.arange(n) * dt, "active": node.active[:n], "live_cmd": node.cmd[:n], "recorded_cmd": rec_cmd}
    for name in ("theta_rad", "phi_rad", "q_rad_s", "p_rad_s"):
        s[name] = sched.readings.get(name, np.full(n, np.nan))
    return s


def plot_run_report(report: Mapping[str, Any], series: Mapping[str, np.ndarray], path, title: str) -> str:
    """The recorded motion and the live (and recorded) commands over the run, the engaged time
    shaded (PNG). A run with nothing to show gives a figure saying so, never an error."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = series["t_s"]
    n = t.size
    if n < 2:
        fig, ax = plt.subplots(figsize=(8, 2.5))
        ax.axis("off")
        ax.text(0.5, 0.5, f"{title}\n\nnothing to plot: the run has {n} tick(s)", ha="center", va="center",
                fontsize=9)
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return os.fspath(path)
    # at most ~5000 points a line: a 60 s run at 1 kHz plots in a fraction of the time
    step = max(1, n // 5000)
    sl = slice(None, None, step)
    fig, axes = plt.subplots(4, 1, figsize=(11, 9), sharex=True)
    deg = np.degrees
    rows = [(("theta_rad", "recorded theta"), ("phi_rad", "recorded phi"), "attitude [deg]"),
            (("q_rad_s", "recorded q"), ("p_rad_s", "recorded p"), "rate [deg/s]")]
    for ax, (a, b, label) in zip(axes[:2], rows):
        ax.plot(t[sl], deg(series[a[0]][sl]), lw=1.0, label=a[1])
        ax.plot(t[sl], deg(series[b[0]][sl]), lw=1.0, label=b[1])
        ax.set_ylabel(label, fontsize=8)
    for ax, j, label in ((axes[2], 0, "elevator cmd [deg]"), (axes[3], 1, "aileron cmd [deg]")):
        live = series["live_cmd"][:, j]
        recd = series["recorded_cmd"][:, j]
        ax.plot(t[sl], deg(live[sl]), lw=1.0, label="live")
        if np.isfinite(recd).any():
            ax.plot(t[sl], deg(recd[sl]), lw=0.8, ls="--", label="recorded")
        ax.set_ylabel(label, fontsize=8)
    for seg in report["engage"]["segments_s"]:
        for ax in axes:
            ax.axvspan(seg[0], seg[1], color="C2", alpha=0.08, lw=0)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    eng = report["engage"]
    sub = (f"engaged {eng['engaged_s']:.2f} s from t = {eng['first_s']:.3f} s (shaded)" if eng["engaged"]
           else "never engaged")
    axes[0].set_title(f"{title}\n{sub}; fail-silent ticks {report['fail_silent']['ticks']}", fontsize=9)
    axes[-1].set_xlabel("t [s] (run time; tick 0 = the window's first tick)")
    fig.subplots_adjust(left=0.08, right=0.98, top=0.93, bottom=0.06, hspace=0.12)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return os.fspath(path)
