"""``commands`` mode and ``sensors --open-loop``: recorded frames into live node logics, open loop.

(``replay sensors`` without ``--open-loop`` is a bench run with the plant replaced by the
recording: :mod:`vsis_hil.replay.benchrun`.)

``sensors`` (``--open-loop``)
    The recorded sensor frames, stick, servo status, interlock status and settings go into the
    live controller logic (:class:`~vsis_hil.nodes.controller.ControllerNode`); its surface
    commands are compared with the recorded ``SurfaceCmd`` frames.
``commands``
    The recorded surface commands, panel, triggers, stick, controller heartbeat and settings go
    into the live servo emulator and plant logics, which also feed each other (the servos move
    the plant's surfaces, the plant loads the servos); the achieved deflections, servo currents and
    the aircraft's rates and attitude are compared with the recorded ones.

The live logics run in an :class:`~vsis_hil.nodes.offline.OfflineRouter` at the recorded run's
step; each tick the router also delivers the recorded frames of the messages the live logics
consume and do not send themselves, as recorded (bytes, alive counters and CRCs included, so a
recorded E2E fault reaches the live logic as it reached the original). A frame sent at tick ``k``
of the recorded run is delivered at tick ``k + 1``, as on the bench (``vsis_hil.nodes.base``).

The tick a recorded frame was sent at is read from the log:

* lock-step runs log the clock frames: a frame after ``Clock(k)`` on its bus was sent at tick
  ``k``, exactly;
* offline runs log every frame at ``t0 + k dt`` (``t0`` in the ``run`` metadata record): exact;
* real-time runs and foreign logs: ``floor((t - t_first) / dt + 0.01)``, which only
  approximates what a real-time node saw; the hundredth of a tick (10 us at 1 kHz) keeps a
  tick-exact log written with microsecond times (candump, ASC) on its ticks, where rounding each
  time to the microsecond moves a difference by up to 1 us either way.

The control law, the servo models and the plant are deterministic given their inputs, so the
replay of a whole lock-step or offline bench run reproduces the recorded commands (and, in
``commands`` mode, deflections and currents) to within the DBC quantisation: that is the check
:func:`compare` reports (``within_quantisation``). The live logics start from the recorded run's
configuration (the ``config`` metadata of a bench MCAP log, else ``--config`` or the shipped
default) and its trim; a window that starts late starts them from the trim, not from the state
they had then, so its first seconds differ.
"""

from __future__ import annotations

import json
import math
import os
import sys
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from vsis_hil.errors import ConfigError, InputFileError
from vsis_hil.nodes.offline import OfflineRouter
from vsis_hil.protocol.dbc import Protocol
from vsis_hil.replay.frames import FrameCodecs, Recording, unknown_ids_warning

__all__ = ["replay_sensors", "replay_commands", "run_open_loop", "emit_ticks", "compare",
           "SENSORS_COMPARED", "COMMANDS_COMPARED", "ReplayRouter"]

#: sensors mode: message -> signals compared (live controller against the recording)
SENSORS_COMPARED: dict[str, tuple[str, ...]] = {
    "SurfaceCmd": ("de_cmd_rad", "da_cmd_rad", "dr_cmd_rad"),
}
#: commands mode: message -> signals compared (live servos and plant against the recording)
COMMANDS_COMPARED: dict[str, tuple[str, ...]] = {
    "ElevatorServoStatus": ("surface_rad", "current_a"),
    "AileronServoStatus": ("surface_rad", "current_a"),
    "SensorRates": ("p_rad_s", "q_rad_s"),
    "SensorAttitude": ("phi_rad", "theta_rad"),
}
_STOP_TICK = 0xFFFFFFFF


class ReplayRouter(OfflineRouter):
    """An :class:`OfflineRouter` that also delivers recorded frames, as recorded, at the next
    tick (like the frames its own logics send): :meth:`OfflineRouter.inject`."""


#: a frame whose log time lies this little (in ticks) before a tick's start counts as sent at that
#: tick (the ``time`` method): microsecond times of a tick-exact log are off by up to 1e-3 tick
_TIME_MARGIN_TICKS = 0.01


def emit_ticks(frames: Sequence, protocol: Protocol, dt_s: float, t0_s: float | None = None
               ) -> tuple[np.ndarray, str]:
    """The tick each recorded frame was sent at, and how it was found (``clock``, ``t0``,
    ``time``); see the module docstring."""
    clock_id = protocol.contract.clock_id
    clock_buses = {m.channel for m in frames if m.arbitration_id == clock_id
                   and m.channel in protocol.buses and not m.is_extended_id}
    out = np.empty(len(frames), dtype=np.int64)
    if clock_buses:
        last: dict[str, int | None] = {b: None for b in protocol.buses}
        codecs = {b: protocol.message("Clock", b) for b in clock_buses}
        pending: dict[str, list[int]] = {b: [] for b in protocol.buses}
        for i, m in enumerate(frames):
            b = m.channel
            if b in codecs and m.arbitration_id == clock_id:
                tick = int(codecs[b].decode(m.data)["tick"])
                if tick == _STOP_TICK:  # the clock node's end-of-run frame
                    tick = last[b] if last[b] is not None else 0
                for j in pending.get(b, ()):  # frames before the bus's first clock frame
                    out[j] = tick - 1
                pending[b] = []
                last[b] = tick
                out[i] = tick
            elif last.get(b) is None:
                pending.setdefault(b, []).append(i)
            else:
                out[i] = last[b]
        first_tick = min(v for v in last.values() if v is not None)
        for b, js in pending.items():
            for j in js:
                out[j] = first_tick
        return out, "clock"
    t = np.array([m.timestamp for m in frames], dtype=float)
    if t0_s is not None:
        # offline logs stamp tick k at exactly t0 + k dt; seconds since 1970 as float64 keep that
        # to about 0.2 us, so rounding recovers k
        out[:] = np.round((t - t0_s) / dt_s).astype(np.int64)
        return out, "t0"
    ref = t[0] if t.size else 0.0
    out[:] = np.floor((t - ref) / dt_s + _TIME_MARGIN_TICKS).astype(np.int64)
    return out, "time"


def _starts_early(frames, ticks, clock_id: int) -> bool:
    """Some frame precedes the first clock frame of the log (its tick is one below)."""
    first_clock = next((k for m, k in zip(frames, ticks.tolist()) if m.arbitration_id == clock_id), None)
    return first_clock is not None and int(ticks.min()) < first_clock


def _produced_by(protocol: Protocol, logics) -> set[str]:
    nodes = {n for lg in logics for n in lg.dbc_nodes}
    return {c.name for c in protocol.all_messages() if set(c.senders) & nodes}


def run_open_loop(frames: Sequence, protocol: Protocol, logics: Sequence, dt_s: float, *,
                  t0_s: float | None = None, start_s: float | None = None,
                  end_s: float | None = None, watch: Iterable[str] = (),
                  frame_sink=None, log=None) -> dict[str, Any]:
    """Step ``logics`` tick by tick with the recorded ``frames`` delivered to them.

    Parameters
    ----------
    frames : sequence of can.Message
        The recording (``channel`` = bus name).
    logics : sequence of NodeLogic
        The live logics (they are initialised here).
    dt_s : float
        Tick of the recorded run, s.
    t0_s : float, optional
        Log time of tick 0 (offline bench runs); see :func:`emit_ticks`.
    start_s, end_s : float, optional
        Window in s after the recording's first tick.
    watch : iterable of str
        Messages whose live and recorded frames are returned for comparison.
    frame_sink, log
        Passed to the router: every live frame ``(bus, id, data, tick)`` and every diagnostic
        record ``(topic, data, tick)``.

    Returns
    -------
    dict
        ``live`` and ``recorded``: ``{message: (ticks, [frame bytes])}`` of the watched messages;
        ``ticks``: first and last tick run; ``tick_source``; ``delivered`` and ``nodes``
        (the logics' summaries).
    """
    ticks, source = emit_ticks(frames, protocol, dt_s, t0_s)
    produced = _produced_by(protocol, logics)
    consumed = {name: bus for lg in logics for name, bus in lg.consumes.items()}
    feed = {(bus, name) for name, bus in consumed.items() if name not in produced}
    watch = set(watch)
    # clock-stamped logs: frames before a bus's first clock frame are start-up traffic (tick
    # first - 1), which the lock-step runner discards; the run starts at the first clock tick
    k_first = (int(ticks.min()) + (1 if source == "clock" and _starts_early(frames, ticks, protocol.contract.clock_id) else 0)
               if ticks.size else 0)
    k0 = k_first + (int(math.floor(start_s / dt_s + 1e-9)) if start_s is not None else 0)
    k_last = int(ticks.max()) + 1 if ticks.size else 0
    if end_s is not None:
        k_last = min(k_last, k_first + int(math.floor(end_s / dt_s + 1e-9)))
    if k_last < k0:
        raise ConfigError("end_s", f"expected a window inside the recording "
                                   f"({(k_last - k_first) * dt_s:g} s), got start {start_s} s")
    # deliveries[k]: recorded frames to deliver at tick k (sent at k - 1)
    deliveries: dict[int, list[tuple[str, bytes]]] = {}
    recorded: dict[str, tuple[list, list]] = {n: ([], []) for n in watch}
    # frames of an id no DBC message of their bus has are counted, not delivered
    codecs = FrameCodecs(protocol)
    unknown = codecs.unknown
    for m, k in zip(frames, ticks.tolist()):
        codec = codecs.of(m)
        if codec is None:
            continue
        if codec.name in watch and codec.bus == protocol.message(codec.name).bus:
            recorded[codec.name][0].append(k)
            recorded[codec.name][1].append(bytes(m.data))
        if (m.channel, codec.name) in feed and k0 <= k and k + 1 <= k_last:
            deliveries.setdefault(k + 1, []).append((codec.name, bytes(m.data)))
    live: dict[str, tuple[list, list]] = {n: ([], []) for n in watch}
    watch_ids = {(protocol.message(n).bus, protocol.message(n).frame_id): n for n in watch}

    def sink(bus: str, frame_id: int, data: bytes, tick: int) -> None:
        name = watch_ids.get((bus, frame_id))
        if name is not None:
            live[name][0].append(tick)
            live[name][1].append(bytes(data))
        if frame_sink is not None:
            frame_sink(bus, frame_id, data, tick)

    router = ReplayRouter(protocol, list(logics), quantise=True, frame_sink=sink, log=log, dt_s=dt_s)
    router.tick = k0
    delivered = 0
    for k in range(k0, k_last + 1):
        for name, data in deliveries.get(k, ()):
            router.inject(name, data)
            delivered += 1
        router.step()
    return {"live": live, "recorded": recorded, "ticks": [k0, k_last], "tick_source": source,
            "delivered": delivered, "nodes": router.finish(),
            "fed_messages": sorted(f"{b}.{n}" for b, n in feed), "unknown_ids": unknown}


@dataclass
class _Quantum:
    scale: float
    unit: str


def compare(protocol: Protocol, run: Mapping[str, Any], compared: Mapping[str, Sequence[str]],
            dt_s: float) -> dict[str, Any]:
    """RMS and maximum error of the live against the recorded signals, on the ticks both have.

    Returns ``{"signals": {"Message.signal": {...}}, "within_quantisation": bool}``; per signal
    ``samples``, ``rms_error``, ``max_error``, ``quantum`` (the DBC scale: one count),
    ``max_error_counts`` and ``unit``, and the aligned series ``t_s``, ``recorded``, ``live``
    (for the plot; dropped from the CLI's JSON).
    """
    out: dict[str, Any] = {}
    ok = True
    for name, signals in compared.items():
        codec = protocol.message(name)
        lt, ld = run["live"].get(name, ([], []))
        rt, rd = run["recorded"].get(name, ([], []))
        rec = {k: d for k, d in zip(rt, rd)}
        common = [(k, d) for k, d in zip(lt, ld) if k in rec]
        quanta = {s.py_name: _Quantum(s.scale, s.unit) for s in codec.signals}
        for sig in signals:
            key = f"{name}.{sig}"
            if not common:
                out[key] = {"samples": 0, "rms_error": None, "max_error": None,
                            "quantum": quanta[sig].scale, "max_error_counts": None,
                            "unit": quanta[sig].unit}
                ok = False
                continue
            ticks = np.array([k for k, _ in common])
            live = np.array([codec.decode(d)[sig] for _, d in common], dtype=float)
            recd = np.array([codec.decode(rec[k])[sig] for k, _ in common], dtype=float)
            err = live - recd
            q = quanta[sig].scale
            max_err = float(np.max(np.abs(err)))
            counts = max_err / q
            out[key] = {"samples": int(ticks.size), "rms_error": float(np.sqrt(np.mean(err ** 2))),
                        "max_error": max_err, "quantum": q, "max_error_counts": counts,
                        "unit": quanta[sig].unit,
                        "t_s": (ticks - ticks[0]) * dt_s, "recorded": recd, "live": live}
            # one count: the recorded value was itself quantised once on its way to the log
            ok &= counts <= 1.0 + 1e-9
    compared = sum(v["samples"] for v in out.values())
    return {"signals": out, "within_quantisation": bool(ok) and compared > 0, "compared_samples": compared}


def nothing_compared(result: Mapping[str, Any]) -> str:
    """Why a comparison has no samples, in one sentence."""
    names = sorted({k.split(".", 1)[0] for k in result["signals"]})
    return (f"nothing compared: no tick has both a live and a recorded {' / '.join(names)} frame "
            f"(the recording has none in the window, or the live nodes sent none)")


def plot_comparison(result: Mapping[str, Any], path: str | os.PathLike, title: str) -> str:
    """Recorded and live signals and their difference, one row per signal (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sigs = [(k, v) for k, v in result["signals"].items() if v["samples"]]
    if not sigs:  # nothing to compare: the figure says so rather than the command failing
        fig, ax = plt.subplots(figsize=(8, 2.5))
        ax.axis("off")
        ax.text(0.5, 0.5, f"{title}\n\n{nothing_compared(result)}", ha="center", va="center", fontsize=9,
                wrap=True)
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return os.fspath(path)
    fig, axes = plt.subplots(len(sigs), 2, figsize=(11, 2.2 * max(len(sigs), 1)), squeeze=False,
                             gridspec_kw={"width_ratios": [3, 1.4]})
    for row, (key, v) in zip(axes, sigs):
        a, b = row
        a.plot(v["t_s"], v["recorded"], label="recorded", lw=1.2)
        a.plot(v["t_s"], v["live"], label="live", lw=0.8, ls="--")
        a.set_ylabel(f"{key.split('.', 1)[1]}\n[{v['unit']}]", fontsize=8)
        a.grid(alpha=0.3)
        b.plot(v["t_s"], (v["live"] - v["recorded"]) / v["quantum"], lw=0.8, color="C3")
        b.set_ylabel("live - recorded\n[DBC counts]", fontsize=8)
        b.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8, loc="upper right")
    axes[0][0].set_title(title, fontsize=9)
    axes[-1][0].set_xlabel("t [s]")
    axes[-1][1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return os.fspath(path)


def _run_config(rec: Recording, config: str | os.PathLike | None):
    """The recorded run's configuration: ``config`` if given, else the MCAP log's ``config``
    metadata, else the shipped default; and the log's tick-0 time (``run.t0_ns``) if any."""
    from vsis_hil.config import BenchConfig, load_config
    from vsis_hil.schema import from_dict

    t0_s = None
    stored = None
    if rec.format == "mcap":
        from vsis_hil.mcaplog import read_metadata

        meta = read_metadata(rec.path)
        if "config" in meta and "json" in meta["config"]:
            stored = json.loads(meta["config"]["json"])
        run = meta.get("run", {})
        if "t0_ns" in run and run.get("mode") == "offline":
            t0_s = int(run["t0_ns"]) * 1e-9
    if config is not None:
        return load_config(config), t0_s, os.fspath(config)
    if stored is not None:
        try:
            return from_dict(BenchConfig, stored, "config"), t0_s, f"{rec.path} (stored)"
        except ConfigError as err:
            raise InputFileError(f"{rec.path}: stored configuration does not load: {err}") from err
    return load_config(None), t0_s, "shipped default"


def _replay(rec: Recording, mode: str, *, config=None, start_s=None, end_s=None, plot=None,
            out=None) -> dict[str, Any]:
    from vsis_hil.bench.world import build_world, make_logics

    if not rec.frames:
        raise InputFileError(f"{rec.path}: no frames to replay")
    cfg, t0_s, cfg_source = _run_config(rec, config)
    world = build_world(cfg)
    protocol = world.protocol
    names = ["controller"] if mode == "sensors" else ["servo", "plant"]
    logics = list(make_logics(world, names).values())
    compared = SENSORS_COMPARED if mode == "sensors" else COMMANDS_COMPARED
    logger = None
    frame_sink = diag = None
    dt = cfg.control.dt_s
    if out is not None:
        import can

        from vsis_hil.mcaplog import McapLogger
        from vsis_hil.mcaplog.decoded import log_schemas
        from vsis_hil.replay.frames import protocol_decoder

        base_ns = int(round(rec.frames[0].timestamp * 1e9))
        now = [base_ns]
        logger = McapLogger(out, clock=lambda: now[0], config=cfg, schemas=log_schemas(protocol),
                            metadata={"replay": {"mode": mode, "source": rec.path}})
        decoders = {b: protocol_decoder(protocol, b) for b in protocol.buses}

        def log_frame(bus, frame_id, data, tick):
            now[0] = base_ns + round(tick * dt * 1e9)
            logger.log_frame(bus, can.Message(arbitration_id=frame_id, data=data, channel=bus,
                                              is_extended_id=False, timestamp=now[0] * 1e-9),
                             decoders[bus])

        def log_diag(topic, data, tick):
            logger.log(topic, data, base_ns + round(tick * dt * 1e9))

        frame_sink, diag = log_frame, log_diag
    try:
        run = run_open_loop(rec.frames, protocol, logics, dt, t0_s=t0_s, start_s=start_s,
                            end_s=end_s, watch=compared, frame_sink=frame_sink, log=diag)
    finally:
        if logger is not None:
            logger.close()
    result = compare(protocol, run, compared, dt)
    result.update(mode=mode, recording=rec.summary(), config=cfg_source, ticks=run["ticks"],
                  tick_source=run["tick_source"], delivered_frames=run["delivered"],
                  fed_messages=run["fed_messages"], live_nodes=names, nodes=run["nodes"],
                  unknown_ids=run["unknown_ids"])
    if run["unknown_ids"]:
        print(unknown_ids_warning(rec.path, run["unknown_ids"], "not replayed"), file=sys.stderr)
    if plot is not None:
        result["plot"] = plot_comparison(result, plot, f"replay {mode}: {os.path.basename(rec.path)}")
    if out is not None:
        result["log"] = os.fspath(out)
    for v in result["signals"].values():
        for k in ("t_s", "recorded", "live"):
            v.pop(k, None)
    return result


def replay_sensors(rec: Recording, *, config=None, start_s=None, end_s=None, plot=None,
                   out=None) -> dict[str, Any]:
    """``sensors`` mode on a loaded recording; returns the comparison (see :func:`compare`)."""
    return _replay(rec, "sensors", config=config, start_s=start_s, end_s=end_s, plot=plot, out=out)


def replay_commands(rec: Recording, *, config=None, start_s=None, end_s=None, plot=None,
                    out=None) -> dict[str, Any]:
    """``commands`` mode on a loaded recording; returns the comparison (see :func:`compare`)."""
    return _replay(rec, "commands", config=config, start_s=start_s, end_s=end_s, plot=plot, out=out)
