"""Run a bench scenario end to end: nodes, buses, clock, log, metrics, figures.

Three time modes (DESIGN 4) over one code path for the node logic:

- ``offline``: every node in this process, messages routed directly at a fixed 1 ms step;
- ``lockstep``: every node on the buses, advanced tick by tick by the clock frame (on the
  executive with only the run's private buses, routed in this process tick by tick instead: the
  same frames without the clock's);
- ``realtime``: every node on the buses, each on its own 1 ms loop of the wall clock.

Node placement: ``executive`` (the embedded default: every node on one thread of this process, on
python-can buses, ``vsis_local`` by default), ``threads`` (one thread per node) or ``processes`` (``vsis-hil node NAME`` per node over a
cross-process interface: socketcan, udp_multicast, a CAN adapter). Everything goes to ``run.mcap``:
every bus frame raw and decoded, node diagnostics, events, the effective configuration.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from vsis_hil.bench.metrics import SeriesTee, aligned, compute_metrics, frame_series, series_from_mcap
from vsis_hil.bench.world import NODE_NAMES, World, build_world, make_logics, stick_feels
from vsis_hil.config import BENCH_NODES, BenchConfig, effective_config
from vsis_hil.errors import ConfigError, NodeError
from vsis_hil.nodes.base import send_schedule
from vsis_hil.nodes.offline import OfflineRouter
from vsis_hil.runtime.busrunner import BusRunner
from vsis_hil.runtime.lockstep import ClockNode
from vsis_hil.protocol.buses import BusConfig, open_bus
from vsis_hil.protocol.busload import check_budget

#: offline loops other than the nodes' own, by ``deployment.engine``: (run, check, kernels); the compiled
#: engine is :mod:`vsis_hil.hq.offline`'s (a floor above: it registers itself when imported)
OFFLINE_ENGINES: dict[str, tuple] = {}


def register_offline_engine(name: str, run, check, kernels) -> None:
    """``run(world, log, sim, n_ticks, bar, t0_ns) -> node summaries`` flies ``deployment.engine:
    name`` in place of the nodes' offline loop; ``check(cfg)`` refuses what it does not fly;
    ``kernels()`` lists the compiled kernels it calls (for the first run's compile notice)."""
    OFFLINE_ENGINES[name] = (run, check, kernels)


def offline_engine(cfg: BenchConfig):
    """``(run, kernels)`` of ``cfg``'s engine (None: the nodes' own loop), its configuration checked."""
    name = cfg.deployment.engine
    if name == "nodes":
        return None
    if name not in OFFLINE_ENGINES:
        raise ConfigError("deployment.engine", f"expected 'nodes' or a loaded engine ({', '.join(OFFLINE_ENGINES) or 'none'}; "
                                               f"'compiled' comes with vsis_hil.hq.offline), got {name!r}")
    run, check, kernels = OFFLINE_ENGINES[name]
    check(cfg)
    return run, kernels


#: the DBC node each bench node acknowledges clock ticks as
NODE_DBC = {n: dbc[0] for n, dbc in BENCH_NODES.items()}


def node_buses(protocol, name: str) -> tuple[str, ...]:
    """The buses bench node ``name`` is attached to: those on which the DBC has one of its DBC
    nodes send or receive a message, in the DBC's bus order."""
    contract = protocol.contract
    return tuple(b for b in protocol.buses
                 if any(contract.sends(d, b) or contract.receives(d, b) for d in BENCH_NODES[name]))


def clock_expected(cfg: BenchConfig, running, protocol) -> dict[str, set[str]]:
    """DBC nodes the lock-step clock waits for on each bus: the bench's own and the external ones."""
    nodes = [n for n in running] + [n for n in cfg.deployment.external if n not in running]
    on = {n: node_buses(protocol, n) for n in nodes}
    return {b: {NODE_DBC[n] for n in nodes if b in on[n]} for b in cfg.buses}


class Pacer:
    """Lock-step at a multiple of wall-clock speed: called with each tick done, it returns once
    tick ``k`` may end, ``k dt / pace`` after the first tick's start (the clock waits, and the nodes
    wait for the clock). A tick that came in late is not made up by hurrying the next ones: more
    than ``slack_s`` behind, the schedule moves on from the late tick."""

    def __init__(self, dt_s: float, pace: float, *, slack_s: float = 0.1, clock=time.perf_counter,
                 sleep=time.sleep) -> None:
        self.period_s = dt_s / pace
        self.slack_s = slack_s
        self.clock = clock
        self.sleep = sleep
        self.start: float | None = None

    def __call__(self, k: int) -> None:
        now = self.clock()
        if self.start is None:
            self.start = now - k * self.period_s
        ahead = self.start + k * self.period_s - now
        if ahead > 0:
            self.sleep(ahead)
        elif ahead < -self.slack_s:
            self.start -= ahead


def make_clock(world: World, buses: dict, running, stop: threading.Event, sim: dict, bar, *, recorder=None,
               t0_ns: int = 0) -> ClockNode:
    """The lock-step clock on ``buses``, waiting for ``running`` and the external nodes; it reports
    each tick to the log clock (``sim``) and the progress display, and with ``deployment.pace``
    holds each tick back to that multiple of wall-clock speed."""
    cfg = world.cfg
    dt = cfg.control.dt_s
    pacer = Pacer(dt, cfg.deployment.pace) if cfg.deployment.pace > 0 else None

    def progress(k: int) -> None:
        sim["tick"] = k
        if k % 500 == 0:
            bar(k * dt)
        if pacer is not None:
            pacer(k)

    return ClockNode(world.protocol, buses, clock_expected(cfg, running, world.protocol), stop=stop, progress=progress,
                     startup_timeout_s=cfg.deployment.startup_timeout_s,
                     tick_timeout_s=cfg.deployment.tick_timeout_s, recorder=recorder, t0_ns=t0_ns, dt_s=dt)


@dataclass
class BenchResult:
    out_dir: Path
    mcap_path: Path
    summary: dict
    figures: list[Path] = field(default_factory=list)


def log_record(log, topic: str, data: dict, log_time_ns: int) -> None:
    """Node diagnostics to their topic; events (``/events/<node>``) through the logger's event schema."""
    if topic.startswith("/events/"):
        fields = dict(data)
        name = fields.pop("event", "event")
        log.event(topic[len("/events/"):], name, log_time_ns=log_time_ns, **fields)
    else:
        log.log(topic, data, log_time_ns)


def _drain_taps(taps, *, lockstep: bool, limit_s: float, settle_s: float = 0.1) -> None:
    """Let the taps' receive threads take the last frames before they stop.

    Lock-step: until the clock's stop frame has reached every tap (every frame of the run was sent
    before it). Otherwise: until no tap has recorded a frame for ``settle_s``. At most ``limit_s``
    either way; what a tap still missed then shows as a difference to the senders' counts.
    """
    deadline = time.monotonic() + limit_s
    if lockstep:
        for tap in taps:
            tap.stopped.wait(max(0.0, deadline - time.monotonic()))
        return
    last = None
    while time.monotonic() < deadline:
        count = sum(sum(t.recorder.recorded) for t in taps)
        if count == last:
            return
        last = count
        time.sleep(settle_s)


def check_bus_budget(cfg: BenchConfig, protocol) -> list:
    from vsis_hil.protocol.busload import busload_reports

    reports = busload_reports(cfg, cfg.buses, protocol)
    check_budget(reports)
    return reports


class _Progress:
    def __init__(self, total_s: float, enabled: bool, label: str) -> None:
        self.total = total_s
        self.enabled = enabled and total_s >= 3.0
        self.bar = None
        self.last = 0.0
        if self.enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=round(total_s, 1), unit="sim s", desc=label, file=sys.stderr,
                            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]")

    def __call__(self, sim_s: float) -> None:
        if self.bar is not None and sim_s - self.last >= 0.5:
            self.bar.update(round(sim_s - self.last, 1))
            self.last = round(sim_s, 1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.update(max(0.0, round(self.total - self.last, 1)))
            self.bar.close()


def _private_buses(buses: dict[str, BusConfig], tag: str) -> dict[str, BusConfig]:
    """Virtual buses get channel names private to this run (several runs can share a process)."""
    out = {}
    for name, b in buses.items():
        if b.interface in ("virtual", "vsis_local"):
            out[name] = replace(b, channel=f"{b.channel or name}-{tag}")
        else:
            out[name] = b
    return out


def run_bench(cfg: BenchConfig, out_dir: str | os.PathLike, *, progress: bool = False,
              figures: bool = True, world: World | None = None, live=None, writer=None) -> BenchResult:
    """Run ``cfg`` and write ``run.mcap``, ``summary.json`` and figures into ``out_dir``.

    ``live``: a listening socket (:func:`vsis_hil.mcaplog.live.bind_live`) from which the log
    writer's process serves the run's topics over the Foxglove WebSocket protocol while it runs.
    ``writer``: the log writer's process (:class:`~vsis_hil.mcaplog.child.WriterChild`, with the
    ``live`` socket if any) when the caller started it ahead; the run takes it over, and stops it
    when the run fails to start. None: the run starts one.
    """
    from vsis_hil.mcaplog.child import WriterChild

    if writer is not None and live is not None:
        writer.kill()
        raise ValueError("the live socket goes to the writer's process when one is given")
    # the log writer's process loads while the run is built
    child = writer if writer is not None else WriterChild(live)
    try:
        from vsis_hil.mcaplog.recorder import LogWriterProcess, decode_tables
        from vsis_hil.jitcache import kernels_cached

        engine = offline_engine(cfg)
        if kernels_cached(None if engine is None else engine[1]()) is False:
            print("compiling the bench's numeric kernels (numba, first run on this machine; cached for "
                  "later runs) ...", file=sys.stderr, flush=True)
        world = world or build_world(cfg)
        cfg = world.cfg  # the effective configuration, seeds applied
        protocol = world.protocol
        loads = check_bus_budget(cfg, protocol)
        if cfg.security.authentication:
            from vsis_hil.protocol.secoc import SecOC

            SecOC.from_config(protocol, cfg.security)  # a missing or unreadable key stops the run here
        mode = cfg.deployment.mode
        out = Path(out_dir)  # (made once the run is accepted)
        out.mkdir(parents=True, exist_ok=True)
        t0_ns = time.time_ns()
        mcap_path = out / "run.mcap"
        n_ticks = world.n_ticks
        # a run whose every node steps in this process keeps its diagnostics in memory for the
        # measures as well (reading them back from a 60 s log took ~5 s)
        tee = SeriesTee() if mode == "offline" or (mode == "lockstep" and _in_process_only(cfg)) else None
        sim = {"tick": 0, "tee": tee}
        bar = _Progress(cfg.scenario.duration_s, progress, f"{mode} {cfg.scenario.model}")
        wall0 = time.perf_counter()
        node_summaries: dict[str, Any] = {}
        extra_logs: list[Path] = []
        # real time may not wait for the log writer: a bounded buffer, and frames it cannot take are
        # counted as dropped; lock-step and offline runs wait instead and lose nothing
        log = LogWriterProcess(mcap_path, list(cfg.buses), decode_tables(protocol, cfg.buses),
                               logger_kwargs={"config": effective_config(cfg), "chunk_seconds": cfg.logging.chunk_seconds,
                                              "metadata": {"run": {"mode": mode, "placement": cfg.deployment.placement,
                                                                   "t0_ns": str(t0_ns), "world": json.dumps(world.summary())}}},
                               max_blocks=cfg.logging.realtime_buffer_blocks if mode == "realtime" else None,
                               child=child)
    except BaseException:
        child.kill()
        raise
    status = "ok"
    try:
        if engine is not None:
            node_summaries = engine[0](world, log, sim, n_ticks, bar, t0_ns)
        elif mode == "offline":
            node_summaries = _run_offline(world, log, sim, n_ticks, bar, t0_ns)
        elif cfg.deployment.placement in ("threads", "executive"):
            node_summaries = _run_threads(world, log, sim, n_ticks, bar, t0_ns)
        else:
            node_summaries, extra_logs = _run_processes(world, log, sim, n_ticks, bar, t0_ns, out)
    except BaseException as err:
        status = f"exception: {type(err).__name__}: {err}"
        raise
    finally:
        try:
            log_stats = log.close(status)
        except Exception:
            if status == "ok":
                raise
            log_stats = {}  # the run's own exception is the one to report
        finally:
            bar.close()
    wall = time.perf_counter() - wall0
    extras = {k: node_summaries.pop(k) for k in ("bus", "executive") if k in node_summaries}
    log_summary = _log_summary(log_stats, node_summaries, extras.get("bus"),
                               frames_logged=mode != "offline" or cfg.logging.raw_frames)
    if log_summary["status"] != "ok":
        print(f"warning: the log is incomplete: {log_summary['status']}", file=sys.stderr)
    # real time: t = 0 is the nodes' loop start (their records carry tick times), not the bench's start
    # what the run kept in memory stands for its log when it has the servos' diagnostics
    from_memory = tee is not None and tee.has("/diag/servo")
    if from_memory:
        series, events, series_t0 = tee.series(t0_ns)
    else:
        series, events, series_t0 = series_from_mcap([mcap_path, *extra_logs],
                                                     t0_ns=None if mode == "realtime" else t0_ns)
    u = world.trim.inputs
    roc0 = cfg.condition.roc_m_s
    frames_logged = mode != "offline" or cfg.logging.raw_frames
    # the servo measures at the frames' rate when the log holds the frames (the 100 Hz diagnostics
    # otherwise); t = 0 as the diagnostics' series
    if not frames_logged:
        frames = None
    elif from_memory:
        frames = tee.frames(series_t0)
    else:
        frames = frame_series([mcap_path, *extra_logs], t0_ns=series_t0)
    metrics = run_measures(world, series, events, frames)
    summary = {
        "scenario": {"model": cfg.scenario.model, "mode": mode, "placement": cfg.deployment.placement,
                     "engine": cfg.deployment.engine,
                     "duration_s": cfg.scenario.duration_s, "alt_m": cfg.condition.alt_m,
                     "tas_m_s": world.trim.tas_m_s, "ias_m_s": world.trim.ias_m_s,
                     "cap": cfg.control.settings.cap, "zeta_q": cfg.control.settings.zeta_q,
                     "pch": cfg.control.settings.pch, "actuator_model": cfg.servo.model,
                     "crossover_rad_s": cfg.scenario.stick.pitch.crossover_rad_s, "seed": cfg.scenario.seed,
                     "task": cfg.scenario.task.kind, "mistrim_ias_m_s": cfg.condition.mistrim_ias_m_s,
                     "servo_axes": list(cfg.servo.axes())},
        "trim": world.summary(),
        "pilot": world.pilot_summary(),
        "metrics": metrics,
        "nodes": node_summaries,
        "bus_load_pct": {r.bus: round(r.total_pct, 2) for r in loads},
        "log": log_summary,
        "wall_s": wall,
        "speed_x_realtime": cfg.scenario.duration_s / wall if wall > 0 else None,
        "files": {"mcap": str(mcap_path)},
    }
    if "live" in log_stats:  # (the writer's process served the run live)
        summary["live"] = log_stats["live"]
    if "executive" in extras:
        summary["executive"] = extras["executive"]
    if extras.get("bus", {}).get("lockstep"):
        # lock-step's barrier: buses whose frames the clock counted each tick; frames it received
        # beyond what the acknowledgements announced (senders it does not tick)
        summary["lockstep"] = extras["bus"]["lockstep"]
    if mode == "realtime":
        summary["realtime"] = {n: s.get("timing", {}) for n, s in node_summaries.items()}
        summary["realtime_latency"] = {n: s.get("latency", {}) for n, s in node_summaries.items() if s.get("latency")}
    figs: list[Path] = []
    if figures:
        from vsis_hil.bench.plots import run_figure

        a = aligned(series)
        if a:
            title = (f"{cfg.scenario.model}  CAP {cfg.control.settings.cap}  ζq {cfg.control.settings.zeta_q}  "
                     f"{cfg.condition.alt_m:.0f} m  {world.trim.tas_m_s:.0f} m/s TAS  ({mode})")
            figs.append(run_figure(a, cfg.scenario.task, out / "run.png", title=title,
                                   trim_de_rad=u.de_rad, trim_da_rad=u.da_rad, roc_offset_m_s=roc0, events=events))
    summary["files"]["figures"] = [str(f) for f in figs]
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=_json_default) + "\n")
    return BenchResult(out_dir=out, mcap_path=mcap_path, summary=summary, figures=figs)


def run_measures(world: World, series: dict, events: list, frames: dict | None) -> dict:
    """The run's measures (:func:`~vsis_hil.bench.metrics.compute_metrics`) from its diagnostic
    series and events and, when the log holds them, its frames (:func:`~vsis_hil.bench.metrics.frame_series`)."""
    cfg = world.cfg
    u = world.trim.inputs
    feel = stick_feels(cfg)
    periods = {axis: send_schedule(world.protocol, msg, cfg.control.dt_s)[0] * cfg.control.dt_s
               for axis, msg in (("elevator", "ElevatorServoStatus"), ("aileron", "AileronServoStatus"),
                                 ("rudder", "RudderServoStatus"))}
    return compute_metrics(series, events, task=cfg.scenario.task, trim_de_rad=u.de_rad, trim_da_rad=u.da_rad,
                           roc_offset_m_s=cfg.condition.roc_m_s, stick_travel=(feel[0].travel, feel[1].travel),
                           frames=frames, trim_dr_rad=u.dr_rad, frame_period_s=periods)


def _json_default(o):
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o).__name__)


# -- offline -------------------------------------------------------------------------------------------

def _run_offline(world, log, sim, n_ticks, bar, t0_ns, mode: str = "offline") -> dict:
    """Every node stepped and routed in this process (:class:`OfflineRouter`). Also lock-step when
    no bus is reachable from outside the process (``mode="lockstep"``): the nodes see the same
    frames tick by tick as over the clock protocol, without the Clock and ClockAck frames that
    exist to keep other processes in step, optionally held to ``deployment.pace``."""
    cfg = world.cfg
    dt = cfg.control.dt_s
    dt_ns = round(dt * 1e9)
    logics = list(make_logics(world).values())
    rec = log.recorder()
    pacer = Pacer(dt, cfg.deployment.pace) if mode == "lockstep" and cfg.deployment.pace > 0 else None

    def log_ns(tick: int) -> int:
        return t0_ns + tick * dt_ns

    tee = sim.get("tee")
    if tee is not None:
        rec.tee = tee.frame_sink(world.protocol, rec.buses)

    def diag(topic: str, data: dict, tick: int) -> None:
        rec.record(topic, data, t0_ns + tick * dt_ns)
        if tee is not None:
            tee(topic, data, t0_ns + tick * dt_ns)

    quantise = cfg.deployment.quantise_offline or mode == "lockstep"
    if cfg.logging.raw_frames and not quantise:  # unquantised values, each frame also encoded for the log
        bus_i = rec.bus_index

        def frame_sink(bus: str, frame_id: int, data: bytes, tick: int) -> None:
            rec.frame(bus_i[bus], frame_id, data, tick, t0_ns + tick * dt_ns)

        router = OfflineRouter(world.protocol, logics, quantise=False, frame_sink=frame_sink, log=diag, dt_s=dt,
                               mode=mode)
    elif cfg.logging.raw_frames:
        router = OfflineRouter(world.protocol, logics, recorder=rec, log_ns=log_ns, log=diag, dt_s=dt, mode=mode)
    else:
        router = OfflineRouter(world.protocol, logics, quantise=quantise, log=diag, dt_s=dt, mode=mode)

    def step_progress(tick: int) -> None:
        sim["tick"] = tick
        rec.poll()
        if tick % 500 == 0:
            bar(tick * dt)
        if pacer is not None:
            pacer(tick)

    router.run(n_ticks, progress=step_progress)
    # offline the router is the bus: each node's "tx" is what it handed on
    out = router.finish()
    if mode == "lockstep":
        out["executive"] = {"routing": "in-process"}
    return out


def _external_ids(cfg: BenchConfig, protocol) -> dict[str, set[int]]:
    """Frame ids sent by the configured external nodes, per bus."""
    dbc_nodes = set()
    for n in cfg.deployment.external:
        dbc_nodes |= set(BENCH_NODES[n])
    out: dict[str, set[int]] = {}
    for b in cfg.buses:
        ids = set()
        for codec in protocol.bus(b).messages.values():
            if codec.senders and set(codec.senders) <= dbc_nodes:  # ClockAck: every node sends it
                ids.add(codec.frame_id)
        out[b] = ids
    return out


def sent_frames(node_summaries: dict, bus_summary: dict | None = None) -> dict[str, dict[str, int]]:
    """Frames the bench's own senders sent, per bus and message (their transmit counters)."""
    tx: dict[str, dict[str, int]] = {}
    sources = [s.get("tx", {}) for s in node_summaries.values() if isinstance(s, dict)]
    if bus_summary:
        sources.append(bus_summary.get("tx", {}))
    for src in sources:
        for b, counts in src.items():
            into = tx.setdefault(b, {})
            for name, n in counts.items():
                into[name] = into.get(name, 0) + n
    return tx


def _log_summary(stats: dict, node_summaries: dict, bus_summary: dict | None, frames_logged: bool = True) -> dict:
    """The log's own figures, and whether it holds every frame the bench's nodes sent.

    ``missing_frames`` lists, per bus and message, frames the senders counted that the log lacks;
    any makes the status other than ``ok``. ``frames_logged=False``: the run was told not to log
    frames (offline with ``logging.raw_frames: false``), so none are missing.
    """
    dropped = stats.get("dropped_frames") or {}
    logged = stats.get("frames_by_message") or {}
    sent = sent_frames(node_summaries, bus_summary)
    missing: dict[str, dict[str, int]] = {}
    for b, counts in (sent.items() if frames_logged else ()):
        for name, n in counts.items():
            have = logged.get(b, {}).get(name, 0)
            if have < n:
                missing.setdefault(b, {})[name] = n - have
    status = stats.get("status", "unknown")
    if missing and status == "ok":
        n = sum(sum(c.values()) for c in missing.values())
        status = f"frames missing: {n} sent frames are not in the log"
    return {"status": status, "frames": stats.get("frames", {}), "frames_by_message": logged,
            "sent_frames": sent, "missing_frames": missing, "dropped_frames": dropped,
            "messages": stats.get("messages")}


# -- threads on python-can buses ---------------------------------------------------------------------

def _in_process_only(cfg: BenchConfig) -> bool:
    """Every node in this process on buses nothing outside it can reach (the run's private
    ``vsis_local`` / ``virtual`` channels)."""
    return (cfg.deployment.placement == "executive" and not cfg.deployment.external
            and all(b.interface in ("vsis_local", "virtual") for b in cfg.buses.values()))


def _run_routed_realtime(world, log, sim, n_ticks, bar, t0_ns) -> dict:
    """Real time on the executive: the executive routes the frames of the nodes in this process
    (:class:`~vsis_hil.runtime.realtime.RoutedExecutive`). Buses that others can reach (any interface
    but the run's private ``vsis_local`` / ``virtual`` channels), and with an external node every
    bus, are joined to the routing by a :class:`~vsis_hil.nodes.bridge.BusBridge`: the nodes'
    frames go on them, and what the external nodes send comes in."""
    from vsis_hil.nodes.bridge import BusBridge
    from vsis_hil.runtime.realtime import RealtimeSettings, RoutedExecutive

    cfg = world.cfg
    dt = cfg.control.dt_s
    dt_ns = round(dt * 1e9)
    rec = log.recorder()
    record = rec.record
    base = [t0_ns]  # tick 0's log time: the loop's start, once it starts

    def log_ns(tick: int) -> int:
        return base[0] + tick * dt_ns

    def diag(topic: str, data: dict, tick: int) -> None:
        record(topic, data, base[0] + tick * dt_ns)

    def started(ns: int) -> None:
        base[0] = ns

    external = set(cfg.deployment.external)
    bridged = [n for n, b in cfg.buses.items() if external or b.interface not in ("vsis_local", "virtual")]
    logics = [lg for n, lg in make_logics(world).items() if n not in external]
    router = OfflineRouter(world.protocol, logics, recorder=rec, log_ns=log_ns, log=diag, dt_s=dt, mode="realtime",
                           wire=bool(bridged))
    with contextlib.ExitStack() as stack:
        bridge = None
        if bridged:
            buses_cfg = _private_buses(cfg.buses, uuid.uuid4().hex[:8])
            buses = {}
            for name in bridged:
                bus = open_bus(name, buses_cfg[name])
                stack.callback(bus.shutdown)
                buses[name] = bus
            def event(name: str, data: dict) -> None:
                diag("/events/executive", {"event": name, **data}, router.tick)

            from vsis_hil.protocol.secoc import SecOC

            bridge = BusBridge(router, buses, recorder=rec, log_ns=log_ns, event=event,
                               publish=cfg.deployment.bus_publish,
                               secoc=SecOC.from_config(world.protocol, cfg.security))
            stack.callback(bridge.close)
        ex = RoutedExecutive(router, duration_s=cfg.scenario.duration_s, dt_s=dt,
                             settings=RealtimeSettings.from_config(cfg.deployment), poll=rec.poll,
                             on_start=started, diag=diag, bridge=bridge,
                             external=tuple(NODE_DBC[n] for n in cfg.deployment.external),
                             startup_timeout_s=cfg.deployment.startup_timeout_s)
        return ex.run()


def _run_threads(world, log, sim, n_ticks, bar, t0_ns) -> dict:
    import can

    from vsis_hil.mcaplog.recorder import BusTap
    from vsis_hil.runtime.lockstep import LockstepExecutive, NodeThreads, run_threads

    cfg = world.cfg
    dt = cfg.control.dt_s
    mode = cfg.deployment.mode
    if mode == "realtime" and cfg.deployment.placement == "executive":
        return _run_routed_realtime(world, log, sim, n_ticks, bar, t0_ns)
    if mode == "lockstep" and _in_process_only(cfg):
        return _run_offline(world, log, sim, n_ticks, bar, t0_ns, mode="lockstep")
    buses_cfg = _private_buses(cfg.buses, uuid.uuid4().hex[:8])
    external = set(cfg.deployment.external)
    logics = {n: lg for n, lg in make_logics(world).items() if n not in external}
    stop = threading.Event()
    one_thread = cfg.deployment.placement == "executive"
    shared = log.recorder() if one_thread else None
    join_s = cfg.deployment.tick_timeout_s + 5
    taps: list = []
    # on the way out, last in first out: the taps drained, their notifiers stopped, then the buses closed
    with contextlib.ExitStack() as buses_open, contextlib.ExitStack() as stack:
        def bus(name: str):
            b = open_bus(name, buses_cfg[name])
            buses_open.callback(b.shutdown)
            return b

        # frames of nodes outside this process (a real device) are recorded as they arrive
        if external:
            for name, ids in _external_ids(cfg, world.protocol).items():
                if not ids:
                    continue
                tap = BusTap(log.recorder(), name, ids=ids, lockstep=mode == "lockstep", t0_ns=t0_ns,
                             dt_ns=round(dt * 1e9), clock_id=world.protocol.contract.clock_id)
                notifier = can.Notifier(bus(name), [tap.listener], timeout=0.05)
                stack.callback(notifier.stop, timeout=1.0)
                taps.append(tap)
        stack.callback(_drain_taps, taps, lockstep=mode == "lockstep", limit_s=cfg.deployment.tick_timeout_s)
        from vsis_hil.protocol.secoc import SecOC

        secoc = SecOC.from_config(world.protocol, cfg.security)
        runners = {}
        for name, logic in logics.items():
            nb = {b: bus(b) for b in node_buses(world.protocol, name)}
            rec = shared or log.recorder()
            runners[name] = BusRunner(logic, world.protocol, nb, mode=mode, log=rec.record, t0_ns=t0_ns, stop=stop,
                                      startup_timeout_s=cfg.deployment.startup_timeout_s + cfg.deployment.tick_timeout_s,
                                      tick_timeout_s=cfg.deployment.tick_timeout_s,
                                      duration_s=cfg.scenario.duration_s if mode == "realtime" else None, dt_s=dt,
                                      recorder=rec, secoc=secoc)

        def clock_for():
            return make_clock(world, {b: bus(b) for b in cfg.buses}, runners, stop, sim, bar,
                              recorder=shared or log.recorder(), t0_ns=t0_ns)

        try:
            if mode == "lockstep":
                clock = clock_for()
                if one_thread:
                    return _with_tx(LockstepExecutive(clock, list(runners.values())).run(n_ticks), clock)
                run_threads(clock, list(runners.values()), n_ticks, join_timeout_s=join_s)
                return _with_tx({n: r.summary for n, r in runners.items()}, clock)
            switch = sys.getswitchinterval()
            sys.setswitchinterval(0.0005)
            try:
                threads = NodeThreads(list(runners.values()), join_timeout_s=join_s)
                with threads:
                    t_start = time.monotonic()
                    while threads.alive():
                        for t in threads.threads:
                            t.join(timeout=0.2)
                        bar(time.monotonic() - t_start)
                threads.raise_first()
            finally:
                sys.setswitchinterval(switch)
            return {n: r.summary for n, r in runners.items()}
        except KeyboardInterrupt:
            stop.set()
            raise


def _with_tx(summaries: dict, clock) -> dict:
    """Node summaries plus the lock-step clock's transmit counts (``bus``)."""
    if clock is not None:
        summaries = dict(summaries)
        summaries["bus"] = {"tx": {b: dict(c) for b, c in clock.tx_frames.items() if c},
                            "lockstep": {"counted_buses": sorted(b for b, on in clock.count_frames.items() if on),
                                         "unannounced_frames": dict(clock.unannounced_frames),
                                         "rejected_frames": dict(clock.rejected_frames)}}
    return summaries


# -- one process per node ----------------------------------------------------------------------------

def _run_processes(world, log, sim, n_ticks, bar, t0_ns, out: Path):
    import can

    from vsis_hil.mcaplog.recorder import BusTap

    cfg = world.cfg
    mode = cfg.deployment.mode
    nodes_dir = out / "nodes"
    nodes_dir.mkdir(exist_ok=True)
    cfg_path = out / "effective-config.yaml"
    cfg_path.write_text(yaml.safe_dump(effective_config(cfg), sort_keys=False))
    external = set(cfg.deployment.external)
    names = [n for n in NODE_NAMES if n not in external]
    procs: dict[str, subprocess.Popen] = {}
    clock = None
    err_files: list = []
    opened = []
    notifiers = []
    taps: list = []
    try:
        # the nodes run elsewhere: a tap per bus records every frame, the clock's included
        for name in cfg.buses:
            lb = open_bus(name, cfg.buses[name])
            opened.append(lb)
            tap = BusTap(log.recorder(), name, lockstep=mode == "lockstep", t0_ns=t0_ns,
                         dt_ns=round(cfg.control.dt_s * 1e9), clock_id=world.protocol.contract.clock_id)
            taps.append(tap)
            notifiers.append(can.Notifier(lb, [tap.listener], timeout=0.05))
        # more real-time loops than CPUs cannot all keep time, and SCHED_FIFO loops that cannot
        # would starve everything else, the bench watching them included: then the nodes run
        # under the normal scheduler (their summaries' `scheduler` says so)
        normal = mode == "realtime" and len(names) > (os.cpu_count() or 1)
        for name in names:
            cmd = [sys.executable, "-m", "vsis_hil", "node", name, "--config", str(cfg_path),
                   "--mode", mode, "--t0-ns", str(t0_ns), "--log", str(nodes_dir / f"{name}.mcap"),
                   "--summary", str(nodes_dir / f"{name}.json"), "--parent-pid", str(os.getpid())]
            if normal:
                cmd += ["--set", "deployment.rt_priority=0"]
            err_files.append(open(nodes_dir / f"{name}.err", "wb"))
            procs[name] = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err_files[-1])
        stop = threading.Event()

        def watchdog():
            while not stop.is_set():
                for n, p in procs.items():
                    rc = p.poll()
                    if rc not in (None, 0):
                        stop.set()
                        return
                time.sleep(0.05)

        wd = threading.Thread(target=watchdog, daemon=True, name="node-watchdog")
        wd.start()
        try:
            if mode == "lockstep":
                cb = {b: open_bus(b, cfg.buses[b]) for b in cfg.buses}
                opened.extend(cb.values())
                clock = make_clock(world, cb, names, stop, sim, bar)
                clock.run(n_ticks)
            deadline = time.monotonic() + cfg.scenario.duration_s + cfg.deployment.startup_timeout_s + 30
            t_start = time.monotonic()
            for n, p in procs.items():
                while p.poll() is None:
                    if stop.is_set() and _dead_nodes(procs, nodes_dir):
                        raise NodeError("a node process died")  # named below; the others are stopped
                    if time.monotonic() > deadline:
                        raise NodeError(f"node {n} did not finish")
                    if mode == "realtime":
                        bar(time.monotonic() - t_start)
                    time.sleep(0.05)
        except NodeError:
            stop.set()
            dead = _dead_nodes(procs, nodes_dir)
            if dead:
                raise NodeError(f"node process died: {dead}") from None
            raise
        except KeyboardInterrupt:
            for p in procs.values():
                if p.poll() is None:
                    p.send_signal(signal.SIGINT)
            raise
        finally:
            stop.set()
        dead = _dead_nodes(procs, nodes_dir)
        if dead:
            raise NodeError(f"node process died: {dead}")
        summaries = {}
        for n in names:
            f = nodes_dir / f"{n}.json"
            summaries[n] = json.loads(f.read_text()) if f.exists() else {}
        summaries = _with_tx(summaries, clock)
        return summaries, [nodes_dir / f"{n}.mcap" for n in names if (nodes_dir / f"{n}.mcap").exists()]
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    p.kill()
        _drain_taps(taps, lockstep=mode == "lockstep", limit_s=cfg.deployment.tick_timeout_s)
        for n in notifiers:
            n.stop(timeout=1.0)
        for b in opened:
            b.shutdown()
        for f in err_files:
            f.close()


def _dead_nodes(procs, nodes_dir: Path) -> str:
    dead = []
    for n, p in procs.items():
        rc = p.poll()
        if rc not in (None, 0):
            err = (nodes_dir / f"{n}.err").read_text(errors="replace").strip().splitlines()
            dead.append(f"{n} (exit {rc}: {err[-1] if err else 'no output'})")
    return "; ".join(dead)
