"""The bench's closed loop for N independent runs at once: the offline batch path (DESIGN 4).

One run is what :func:`vsis_hil.bench.run.run_bench` flies offline without quantisation: the
6-DOF plant with its sensors, the elevator and aileron servos (and the rudder servo when one is
fitted: the law's 3-axis allocation), the control law, the pilot model
(or a stick program) and the engage sequence, stepped at 1 kHz. Here N runs go through one
compiled closed loop (:mod:`vsis_hil.hq.kernel`: the runs in parallel, each tick calling the
kernels the nodes call, the plant's :func:`sim_plant.kernels.plant_full_step`, the servo's
:func:`servo_emulator.first_order.servo_step`, the law's :func:`vsis_hil.control.law.law_tick` and
the pilot's :func:`vsis_hil.stick.pilot_axis_step`), so a grid of settings or flight conditions
costs about one aircraft's arithmetic per run and no Python per tick.

**Timing is the bench's.** Every node sees at tick ``k`` what the others sent at ticks ``< k``
(:mod:`vsis_hil.nodes.base`), each message at its DBC cycle and held in between: the rates and
angular accelerations every tick, the attitude every 5 ticks, air data, altitude and rate of climb
every 10, the stick every 10, the servo status every tick. Values are limited to their DBC ranges
as the nodes limit them. The sensors are the plant's (noise from each run's seeded generator as
its plant node draws it, bias, delay, quantisation), and so are the wind and the Dryden turbulence
(each run's filters at its trim, fed from its turbulence seed's generator); the servos are each
run's model, non-linear or first order; the saturation flags are the servo model's, as on the
bench. The engage interlock runs once (:mod:`servo_emulator.interlock`) on the crew's schedule,
which every run shares; a run whose servo reports a fault latches out as the interlock would
latch it.

Scope (checked, :class:`~vsis_hil.errors.ConfigError` otherwise): FULL model, the same servo axes
in every run, no settings changes during the run,
the pilot model (remnant included: each run's own seeded generator, as its stick node draws it) or
an open-loop stick (script, replay, none, or a stick program), and one
time line (duration, engage schedule, task) for the whole batch. ``tests/hq`` holds a batch against
:func:`~vsis_hil.bench.run.run_bench` (offline, unquantised): docs/hq.md gives the figures.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from servo_emulator.interlock import (F_CMD_OK, F_DISCONNECT, F_EXP_PITCH, F_EXP_ROLL, F_HANDS_ON, F_HEARTBEAT_OK,
                                      F_SP_PITCH, F_SP_ROLL, Q_ACTIVE, CompiledInterlock)
from sim_plant import kernels as pk
from sim_plant.batch import batch_from_trims
from sim_plant.params import SENSOR_NAMES
from sim_plant.turbulence import DrydenTurbulence
from vsis_hil.bench.metrics import STOP_TOLERANCE_DEG
from vsis_hil.bench.world import World, seeded, stick_feels
from vsis_hil.config import BenchConfig
from vsis_hil.control.law import LawInputs, design_coefficients
from vsis_hil.errors import ConfigError
from vsis_hil.hq import kernel as K
from vsis_hil.jitcache import kernels_cached
from vsis_hil.hq.vlaw import LP1_CHANNELS, BatchLaw
from vsis_hil.hq.vservo import BatchServoAxis
from vsis_hil.nodes.plant import SENSOR_FRAMES
from vsis_hil.nodes.base import send_schedule
from vsis_hil.protocol import load_protocol
from vsis_hil.stick import STICK_LIMIT_DEG, CrossoverPilot, StickFeel, StickObservation, StickSource

__all__ = ["BatchBench", "BatchResult", "RECORDABLE", "check_batch", "run_batch", "world_key", "build_worlds"]

#: signals :class:`BatchBench` can record (``record=``), each shape (n_records, N)
RECORDABLE = K.RECORDABLE

_SI = {n: i for i, n in enumerate(SENSOR_NAMES)}
_LP1_IDX = np.array([_SI[n] for n in LP1_CHANNELS])
_NOISE_BLOCK = 1024


def _key(*parts: Any) -> str:
    import json

    from vsis_hil.schema import to_dict

    return json.dumps([to_dict(p) for p in parts], sort_keys=True)


def world_key(cfg: BenchConfig) -> str:
    """What a run's world (trim, LOES, pilot gains) depends on, as a hashable key."""
    return _key(cfg.condition, cfg.plant, cfg.control, cfg.scenario.stick)


def build_worlds(cfgs: Sequence[BenchConfig], cache: dict | None = None) -> list[World]:
    """:func:`vsis_hil.bench.world.build_world` per run, computed once per distinct condition and law.

    The trim and the bare aircraft's LOES depend on the condition, the plant and the LOES band
    only; the pilot gains also on the law's settings and the pilot model.
    """
    from vsis_hil.bench.world import pilot_loops, trim_for
    from vsis_hil.control.design import trim_info_from_plant

    cache = {} if cache is None else cache
    protocol = load_protocol()
    out = []
    for cfg in cfgs:
        key = world_key(cfg)
        w = cache.get(key)
        if w is None:
            tkey = "trim:" + _key(cfg.condition, cfg.plant, cfg.control.reference)
            base = cache.get(tkey)
            if base is None:
                tr = trim_for(cfg)
                info, fit = trim_info_from_plant(cfg.plant, tr, cfg.control.reference)
                base = cache[tkey] = (tr, info, fit)
            tr, info, fit = base
            loops = pilot_loops(cfg, info)
            w = cache[key] = World(cfg=cfg, protocol=protocol, trim=tr, trim_info=info, loes=fit,
                                   pitch_gain=loops[0].design.gain, roll_gain=loops[1].design.gain,
                                   pilot_loops=loops)
        out.append(w if w.cfg is cfg else dataclasses.replace(w, cfg=cfg))
    return out


@dataclass
class BatchResult:
    """Per-run measures of a batch, and the recorded signals.

    ``metrics`` has one dict per run with the keys of the bench's ``summary.json`` metrics that a
    batch computes (``performance_ratio``, ``pitch_control_activity_deg2``, ``saturation`` per axis
    with ``max_continuous_s``, ``total_s``, ``combined_max_continuous_s``, ``combined_total_s`` (the
    measured rate against the logged ``u_req``, as the bench), and for a fitted rudder servo
    ``max_continuous_s``, ``total_s``; ``increment`` per axis with ``max_achieved_deg`` and
    ``max_requested_deg``, each way ``achieved_up_deg``, ``achieved_down_deg``,
    ``requested_up_deg``, ``requested_down_deg`` (the rudder: ``max_achieved_deg``,
    ``max_requested_deg`` and the achieved each way, as the bench's frame measures give it; the yaw
    channel has no pilot request to split by direction); ``max_beta_deg``;
    the performance ratio of the bank task is the bank's time in its band), measured at every
    tick (the bench's summary takes its servo measures from the logged frames, the others from its
    100 Hz diagnostics). ``records`` maps each recorded signal to an array
    of shape (n_records, N), sampled every ``record_every`` ticks on the ticks the bench logs its
    diagnostics on (:func:`~vsis_hil.nodes.base.diag_due`: from tick ``record_every // 2``).
    """

    metrics: list[dict]
    records: dict[str, np.ndarray] = field(default_factory=dict)
    record_every: int = 10
    n_ticks: int = 0
    wall_s: float = 0.0
    worlds: list = field(default_factory=list, repr=False)


class _NoiseStreams:
    """White-noise rows of the runs' seeded generators as their nodes draw them: one generator per
    seed (``numpy.random.default_rng``), ``_NOISE_BLOCK`` rows of ``cols`` at a time, each row
    ``normal * sd + bias`` (``sd`` None: the normal alone). Runs of one seed share a sequence;
    :attr:`index` gives each run's. ``draw``: per run, whether its node draws at all (a seed no run
    draws for gets no generator; without ``sd`` noise the rows are ``bias``)."""

    def __init__(self, seeds: Sequence[int], cols: int, sd: np.ndarray | None = None, bias: np.ndarray | None = None,
                 draw: Sequence[bool] | None = None) -> None:
        draw = [True] * len(seeds) if draw is None else list(draw)
        used = list(dict.fromkeys(s for s, d in zip(seeds, draw) if d)) or [None]
        self.index = np.array([used.index(s) if d else 0 for s, d in zip(seeds, draw)], dtype=np.int64)
        self.sd, self.bias = sd, bias
        self.noise = sd is None or bool(np.any(sd > 0))
        self.rngs = [np.random.default_rng(s) if s is not None and self.noise else None for s in used]
        self.cols = cols
        self.block = np.zeros((len(used), _NOISE_BLOCK, cols))
        if not self.noise and bias is not None:
            self.block[:] = bias
        self.row = _NOISE_BLOCK

    def take(self, m: int) -> np.ndarray:
        """The next ``m`` rows of every sequence, shape (m, sequences, cols)."""
        rows = np.empty((m, self.block.shape[0], self.cols))
        got = 0
        while got < m:
            if self.row >= _NOISE_BLOCK:
                for j, rng in enumerate(self.rngs):
                    if rng is not None:
                        w = rng.standard_normal((_NOISE_BLOCK, self.cols))
                        self.block[j] = w if self.sd is None else w * self.sd + self.bias
                self.row = 0
            take = min(m - got, _NOISE_BLOCK - self.row)
            rows[got:got + take] = self.block[:, self.row:self.row + take].transpose(1, 0, 2)
            self.row += take
            got += take
        return rows


def check_batch(cfgs: Sequence[BenchConfig]) -> None:
    """Refuse, naming the key, runs the batch path does not fly (the module's scope) or does not fly
    together (one time line, one set of servo axes)."""
    c0 = cfgs[0]
    for i, c in enumerate(cfgs):
        where = f"run {i}: "
        if c.scenario.model != "FULL":
            raise ConfigError("scenario.model", f"{where}expected FULL in the batch path (CAPR is the reference "
                                                f"model alone), got {c.scenario.model}")
        if c.rudder_servo != c0.rudder_servo:
            raise ConfigError("servo.rudder", f"{where}expected the same servo axes in every run of a batch, got "
                                              f"{'a' if c.rudder_servo else 'no'} rudder servo and "
                                              f"{'a' if c0.rudder_servo else 'no'} in run 0")
        if c.scenario.settings_changes:
            raise ConfigError("scenario.settings_changes", f"{where}expected none in the batch path (settings are "
                                                           f"fixed per run), got {len(c.scenario.settings_changes)}")
        for key, a, b in (("control.dt_s", c.control.dt_s, c0.control.dt_s),
                          ("scenario.duration_s", c.scenario.duration_s, c0.scenario.duration_s),
                          ("scenario.engage", c.scenario.engage, c0.scenario.engage),
                          ("scenario.task", c.scenario.task, c0.scenario.task),
                          ("scenario.stick.source", c.scenario.stick.source, c0.scenario.stick.source),
                          ("scenario.stick.hands_on_from_s", c.scenario.stick.hands_on_from_s,
                           c0.scenario.stick.hands_on_from_s),
                          # (the error models; each run's noise has its own seed)
                          ("plant.sensors", dataclasses.replace(c.plant.sensors, seed=0),
                           dataclasses.replace(c0.plant.sensors, seed=0)),
                          ("logging.diag_every_ticks", c.logging.diag_every_ticks, c0.logging.diag_every_ticks),
                          ("interlock", c.interlock, c0.interlock)):
            if a != b:
                raise ConfigError(key, f"{where}expected the same value in every run of a batch, got {a!r} and {b!r}")


def _clip_ranges(protocol, message: str, names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    sigs = {s.py_name: s for s in protocol.message(message).signals}
    lo = np.array([sigs[n].minimum for n in names])[:, None]
    hi = np.array([sigs[n].maximum for n in names])[:, None]
    return lo, hi


class BatchBench:
    """N bench runs stepped together.

    Parameters
    ----------
    cfgs : sequence of N BenchConfig
        One per run (settings, condition, pilot crossover may differ; see the module's scope).
    worlds : sequence of N World, optional
        Their worlds (default :func:`build_worlds`).
    stick_program : ndarray, shape (n_ticks, N, 2), optional
        Pitch and roll stick in deg per tick, replacing each run's stick source (hands on as the
        scenario's stick schedule says). It must be centred while the hands are off.
    record : sequence of str or int
        Signals to record: names of :data:`RECORDABLE`, or codes of
        :func:`vsis_hil.hq.kernel.signal_code` (a row of a node's state).
    record_every : int
        Record every this many ticks.
    """

    def __init__(self, cfgs: Sequence[BenchConfig], worlds: Sequence[World] | None = None, *,
                 stick_program: np.ndarray | None = None, record: Sequence[str] = (),
                 record_every: int = 10) -> None:
        cfgs = list(cfgs)
        if not cfgs:
            raise ConfigError("runs", "expected at least one run, got none")
        check_batch(cfgs)
        unknown = [r for r in record if not (r in RECORDABLE or K.is_signal_code(r))]
        if unknown:
            raise ConfigError("record", f"expected signals among {', '.join(RECORDABLE)} or codes of "
                                        f"vsis_hil.hq.kernel.signal_code, got {', '.join(map(str, unknown))}")
        self.cfgs = cfgs
        self.n = n = len(cfgs)
        self.worlds = list(worlds) if worlds is not None else build_worlds(cfgs)
        c0 = cfgs[0]
        self.dt = c0.control.dt_s
        self.n_ticks = int(round(c0.scenario.duration_s / self.dt))
        if stick_program is not None:
            stick_program = np.asarray(stick_program, dtype=float)
            if stick_program.shape != (self.n_ticks, n, 2):
                raise ConfigError("stick_program", f"expected shape ({self.n_ticks}, {n}, 2), got {stick_program.shape}")
        self.program = stick_program
        self.record = tuple(record)
        self.record_every = int(record_every)
        self.protocol = load_protocol()
        self._build()

    # -- set-up ----------------------------------------------------------------------------------
    def _build(self) -> None:
        n, dt, cfgs, worlds = self.n, self.dt, self.cfgs, self.worlds
        proto = self.protocol
        trims = [w.trim for w in worlds]
        model, X, U = batch_from_trims([c.plant for c in cfgs], trims)
        # the plant kernels' arrays, one row per run (sim_plant.kernels): state, inputs, gust, packed
        # parameters with each run's hinge moments and accelerometer location, outputs, scratch
        self.X = np.ascontiguousarray(X)
        self.U = np.ascontiguousarray(U)
        self.G = np.zeros((n, 3))
        self.K = np.ascontiguousarray(np.array([
            pk.pack_plant(m.constants, t.reference.alpha_rad, c.plant.sensors.accel_location_m, c.plant.hinge)
            for m, t, c in zip(model.models, trims, cfgs)]))
        self.plant_out = np.zeros((n, pk.N_OUT))
        self.plant_work = np.zeros((n, pk.N_WORK))
        self.trim_de = np.array([t.de_rad for t in trims])
        self.trim_da = np.array([t.inputs.da_rad for t in trims])
        self.trim_dr = np.array([t.inputs.dr_rad for t in trims])
        self.tas_trim = np.array([t.tas_m_s for t in trims])
        # sensors: one parameter set for the batch; the noise is each run's plant node's sequence
        # (its seed's generator, 1024 rows at a time), one sequence for the runs of one seed
        sp = cfgs[0].plant.sensors
        ch = [sp.channel(nm) for nm in SENSOR_NAMES]
        noise_sd = (np.array([c.noise_sd for c in ch]) if sp.noise else np.zeros(len(ch)))
        self.sensor_noise = _NoiseStreams([seeded(c).plant.sensors.seed for c in cfgs], len(SENSOR_NAMES),
                                          noise_sd, np.array([c.bias for c in ch]))
        self.sp, n_len = pk.pack_sensors(sp, SENSOR_NAMES)
        self.sbuf = np.zeros((n, n_len, len(SENSOR_NAMES)))
        self.sstate = np.zeros((n, 2))
        # turbulence: each run's Dryden filters at its trim, fed with its plant node's white noise
        self.turb = np.array([c.plant.turbulence.intensity != "off" for c in cfgs], dtype=np.bool_)
        self.turb_t = np.zeros((n, pk.N_T))
        for i in np.flatnonzero(self.turb):
            self.turb_t[i] = DrydenTurbulence(cfgs[i].plant.turbulence, trims[i].tas_m_s, trims[i].alt_m, dt).t
        self.turb_x = np.zeros((n, 5))
        self.turb_noise = _NoiseStreams([seeded(c).plant.turbulence.seed for c in cfgs], 3, draw=self.turb)
        # frames: schedules (cycle, phase) and DBC ranges
        self.frames = []
        for m, names in SENSOR_FRAMES.items():  # the plant node's frames
            lo, hi = _clip_ranges(proto, m, names)
            self.frames.append((*send_schedule(proto, m, dt), np.array([_SI[x] for x in names]), lo, hi))
        self.loads_lo, self.loads_hi = _clip_ranges(proto, "SurfaceLoads", ("he_nm", "ha_nm", "hr_nm"))
        self.cmd_lo, self.cmd_hi = _clip_ranges(proto, "SurfaceCmd", ("de_cmd_rad", "da_cmd_rad", "dr_cmd_rad"))
        self.el_lo, self.el_hi = _clip_ranges(proto, "ElevatorServoStatus", ("surface_rad",))
        self.ai_lo, self.ai_hi = _clip_ranges(proto, "AileronServoStatus", ("surface_rad",))
        self.ru_lo, self.ru_hi = _clip_ranges(proto, "RudderServoStatus", ("surface_rad",))
        # the rudder servo's status goes out at its own (slower) DBC rate; the controller and the
        # plant hold the last one they received
        self.ru_cycle, self.ru_phase = send_schedule(proto, "RudderServoStatus", dt)
        self.stick_cycle, self.stick_phase = send_schedule(proto, "Stick", dt)
        # servos, declutched at the trim (the servo node starts its bank there, no hinge moment), each
        # run's model (non-linear or first order) as its configuration says
        models = [c.servo.model for c in cfgs]
        self.el = BatchServoAxis([c.servo.elevator for c in cfgs], n, dt, surface_rad=self.trim_de, model=models)
        self.ai = BatchServoAxis([c.servo.aileron for c in cfgs], n, dt, surface_rad=self.trim_da, model=models)
        self.rudder = cfgs[0].rudder_servo
        self.ru = (BatchServoAxis([c.servo.rudder for c in cfgs], n, dt, surface_rad=self.trim_dr, model=models)
                   if self.rudder else None)
        # the law, reset from the controller's first inputs (no frame received yet: the trim)
        coeffs = []
        first = []
        for c, w in zip(cfgs, worlds):
            # the law allocates to a rudder only when a rudder servo is fitted (the bench's world does the same)
            control = dataclasses.replace(c.control, indi=dataclasses.replace(c.control.indi,
                                                                                rudder_servo=self.rudder))
            coeffs.append(design_coefficients(control, w.trim_info))
            ti = w.trim_info
            first.append(LawInputs(tas_m_s=ti.tas_m_s, ias_m_s=ti.tas_m_s, alt_m=ti.alt_m, theta_rad=ti.theta_rad,
                                   alpha_rad=ti.alpha_rad, de_rad=ti.de_rad, da_rad=ti.da_rad, dr_rad=ti.dr_rad))
        self.law = BatchLaw(coeffs, first)
        x0 = first
        self.first_s1 = np.array([[getattr(x, nm) for x in x0] for nm in LP1_CHANNELS])
        # the crew: one engage time line for the whole batch
        self.active_nominal = self._interlock_timeline()
        # the pilot
        self._build_stick()

    def _interlock_timeline(self) -> np.ndarray:
        """Interlock ``active`` per tick on the crew's schedule (panel, experimenter, hands)."""
        c = self.cfgs[0]
        eng = c.scenario.engage
        dt = self.dt
        proto = self.protocol
        sp_cyc, sp_ph = send_schedule(proto, "SafetyPilotPanel", dt)
        ex_cyc, ex_ph = send_schedule(proto, "ExperimenterTriggers", dt)
        hb_cyc, hb_ph = send_schedule(proto, "Heartbeat_CONTROLLER", dt)
        hands = self._hands_schedule()

        k = np.arange(self.n_ticks)
        j = k - 1  # what the interlock sees at tick k was sent at tick k - 1

        def last_sent(cycle: int, phase: int) -> np.ndarray:
            """Per tick, the tick the message it sees was last sent at (-1: none yet)."""
            last = j - np.mod(j - phase, cycle)
            return np.where((j >= 0) & (last >= 0), last, -1)

        def held(last: np.ndarray, on, off) -> np.ndarray:
            t = last * dt
            if on is None:
                return np.zeros(len(last), dtype=bool)
            return (last >= 0) & (t >= on) & ((t < off) if off is not None else True)

        sp_last = last_sent(sp_cyc, sp_ph)
        ex_last = last_sent(ex_cyc, ex_ph)
        st_last = last_sent(self.stick_cycle, self.stick_phase)
        sp = held(sp_last, eng.sp_triggers_s, eng.release_s)
        ex = held(ex_last, eng.exp_triggers_s, None)
        disc = np.zeros(len(k), dtype=bool)
        if eng.disconnect_s is not None:
            t_sp = sp_last * dt
            disc = (sp_last >= 0) & (eng.disconnect_s <= t_sp) & (t_sp < eng.disconnect_s + 0.5)
        hands_on = (st_last < 0) | hands[np.maximum(st_last, 0)]
        hb = (k >= 1) & (np.mod(j, hb_cyc) == hb_ph)
        flags = (np.where(sp, F_SP_PITCH | F_SP_ROLL, 0) | np.where(ex, F_EXP_PITCH | F_EXP_ROLL, 0)
                 | np.where(disc, F_DISCONNECT, 0) | np.where(hands_on, F_HANDS_ON, 0)
                 | np.where(k >= 1, F_CMD_OK, 0) | np.where(hb, F_HEARTBEAT_OK, 0))
        il = CompiledInterlock(c.interlock)
        #: the interlock's input flags and output row per tick (servo_emulator.interlock's F_* and
        #: Q_* columns) on the crew's schedule, before any servo fault
        self.interlock_flags = flags
        self.interlock_rows = rows = il.run(flags)
        return rows[:, Q_ACTIVE] != 0

    def _hands_schedule(self) -> np.ndarray:
        c = self.cfgs[0]
        eng = c.scenario.engage
        lo, hi = eng.hands_off_s, eng.hands_on_s
        t = np.arange(self.n_ticks) * self.dt
        return ~((t >= lo) & (t < hi)) & (t >= c.scenario.stick.hands_on_from_s)

    def _build_stick(self) -> None:
        n, cfgs = self.n, self.cfgs
        c0 = cfgs[0]
        self.hands = self._hands_schedule()
        task = c0.scenario.task
        t = np.arange(self.n_ticks) * self.dt
        self.task_active, self.task_cmd, self.bank_cmd = task.time_line(t)
        self.roc_offset = np.array([c.condition.roc_m_s for c in cfgs])
        self.pilot = None
        feels = [stick_feels(c) for c in cfgs]
        self.travel = tuple(np.array([f[i].travel for f in feels]) for i in (0, 1))
        if self.program is not None:
            prog = self.program.copy()
            prog[~self.hands] = 0.0
            self.program = np.clip(prog, -STICK_LIMIT_DEG, STICK_LIMIT_DEG)
            return
        src = c0.scenario.stick.source
        if src == "pilot":
            # the stick node's pilot and force feel, one run per column (vsis_hil.stick)
            designs = [w.pilot_designs() for w in self.worlds]
            self.pilot = CrossoverPilot([d[0] for d in designs], [d[1] for d in designs],
                                        [seeded(c).scenario.stick.seed for c in cfgs], self.dt)
            self.feel = tuple(StickFeel(travel=np.array([f[i].travel for f in feels]),
                                        breakout=np.array([f[i].breakout for f in feels]),
                                        gradient=np.array([f[i].gradient for f in feels])) for i in (0, 1))
            return
        # open-loop sources do not look at the aircraft: their stick is known before the run
        prog = np.zeros((self.n_ticks, n, 2))
        for i, c in enumerate(cfgs):
            s = StickSource(c.scenario.stick, self.dt)
            obs = StickObservation()
            for k in range(self.n_ticks):
                pq, pr, _ = s.step(k * self.dt, obs)
                prog[k, i] = (pq, pr)
        prog[~self.hands] = 0.0
        self.program = prog

    # -- the loop --------------------------------------------------------------------------------
    def _pack(self) -> dict:
        """The arrays of :func:`vsis_hil.hq.kernel.fly_chunk` (run axis first), from the set-up."""
        n, dt = self.n, self.dt
        law = self.law
        axes = [self.el, self.ai] + ([self.ru] if self.rudder else [])
        task = self.cfgs[0].scenario.task
        consts = np.zeros(len(K.C_NAMES))
        consts[K.C_DT] = dt
        consts[K.C_LAW_DT] = law.dt_s
        consts[K.C_BAND] = task.band_frac
        consts[K.C_BANK_TASK] = task.kind == "bank"
        consts[K.C_BANK_BAND] = math.radians(task.bank_band_deg)
        consts[K.C_RUDDER] = self.rudder
        consts[K.C_USE_PILOT] = self.pilot is not None
        consts[K.C_STICK_CYC], consts[K.C_STICK_PH] = self.stick_cycle, self.stick_phase
        consts[K.C_RU_CYC], consts[K.C_RU_PH] = self.ru_cycle, self.ru_phase
        consts[K.C_REC_EVERY] = self.record_every
        consts[K.C_DIAG_EVERY] = self.cfgs[0].logging.diag_every_ticks
        (consts[K.C_P_LO], consts[K.C_Q_LO]), (consts[K.C_P_HI], consts[K.C_Q_HI]) = (
            r[:2, 0] for r in _clip_ranges(self.protocol, "SensorRates", ("p_rad_s", "q_rad_s")))
        if self.pilot is not None:
            pl = self.pilot
            consts[K.C_USE_REM] = pl.any_remnant
            consts[K.C_REM_A], consts[K.C_REM_B] = pl.rem_a, pl.rem_b
            pilot = dict(prm=pl.prm, nd=pl.nd, lens=pl.lens, pbuf=pl.buf, pst=pl.state, prem=pl.remnant_state,
                         feel=np.ascontiguousarray(np.stack([np.stack((f.gradient * np.ones(n), f.travel * np.ones(n)))
                                                             for f in self.feel])))
            program = np.zeros((1, n, 2))
        else:
            pilot = dict(prm=np.zeros((2, 10, n)), nd=np.zeros((2, n), dtype=np.int64), lens=np.ones(2, dtype=np.int64),
                         pbuf=np.zeros((2, 1, n)), pst=np.zeros((2, 5, n)), prem=np.zeros((2, n)),
                         feel=np.ones((2, 2, n)))
            program = np.ascontiguousarray(self.program)
        sens = np.zeros((n, len(SENSOR_NAMES)))
        sens[:, _LP1_IDX] = self.first_s1.T
        H = np.zeros((n, len(K.HOLD_NAMES)))
        trims = np.ascontiguousarray(np.stack((self.trim_de, self.trim_da, self.trim_dr), axis=1))
        H[:, K.H_CDE:K.H_CDE + 3] = trims
        H[:, K.H_SDE:K.H_SDE + 3] = trims
        lims = np.array([[self.cmd_lo[j, 0], self.cmd_hi[j, 0]] for j in range(3)]
                        + [[self.loads_lo[j, 0], self.loads_hi[j, 0]] for j in range(3)]
                        + [[lo[0, 0], hi[0, 0]] for lo, hi in ((self.el_lo, self.el_hi), (self.ai_lo, self.ai_hi),
                                                              (self.ru_lo, self.ru_hi))])
        stop_q, stop_p = self.travel[0] - STOP_TOLERANCE_DEG, self.travel[1] - STOP_TOLERANCE_DEG
        n_rec = len(range(self.record_every // 2, self.n_ticks, self.record_every)) if self.record else 0
        return dict(
            consts=consts, task_active=np.ascontiguousarray(self.task_active, dtype=np.bool_),
            hands=np.ascontiguousarray(self.hands, dtype=np.bool_), task_cmd=np.ascontiguousarray(self.task_cmd, dtype=float),
            bank_cmd=np.ascontiguousarray(self.bank_cmd, dtype=float),
            active_nominal=np.ascontiguousarray(self.active_nominal, dtype=np.bool_), program=program,
            roc_offset=np.ascontiguousarray(self.roc_offset, dtype=float), **pilot,
            lc=law.c, ls=law.s, lbuf=law.buf, lhist=law.hist, lx=law.x, lout=law.out, ldiag=law.diag,
            sc=np.ascontiguousarray(np.stack([ax.coeffs for ax in axes])),
            ss=np.ascontiguousarray(np.stack([ax.state_rows for ax in axes])),
            su=np.ascontiguousarray(np.stack([ax.inputs for ax in axes])),
            so=np.ascontiguousarray(np.stack([ax.outputs for ax in axes])),
            snl=np.ascontiguousarray(np.stack([ax.nl_outputs for ax in axes])),
            X=self.X, U=self.U, G=self.G, K=self.K, SP=self.sp, SBUF=self.sbuf, SSTATE=self.sstate, POUT=self.plant_out,
            PWORK=self.plant_work,
            fr_sched=np.array([[cyc, ph] for cyc, ph, *_ in self.frames], dtype=np.int64),
            fr_idx=np.array([idx for _, _, idx, _, _ in self.frames], dtype=np.int64),
            fr_lo=np.array([lo[:, 0] for *_, lo, _ in self.frames]), fr_hi=np.array([hi[:, 0] for *_, hi in self.frames]),
            lims=lims, trims=trims, stops=np.ascontiguousarray(np.stack((stop_q * np.ones(n), stop_p * np.ones(n)), axis=1)),
            sens=sens, H=H, ST=np.zeros((n, len(K.STAT_NAMES))),
            rec=np.zeros((n_rec, len(self.record), n)),
            rec_sig=np.array([r if isinstance(r, int) else K.RECORDABLE.index(r) for r in self.record], dtype=np.int64),
            TURB=self.turb, TT=self.turb_t, TX=self.turb_x, W=np.zeros((1, 1, 3)), NBI=self.sensor_noise.index,
            WI=self.turb_noise.index)

    def run(self, progress: bool = False, desc: str = "batch", chunk: int = 1000,
            on_chunk=None, notice: bool = True) -> BatchResult:
        """Fly every run to the end of the scenario; returns the measures and the records.

        The ticks go through the compiled closed loop (:func:`vsis_hil.hq.kernel.fly_chunk`) ``chunk``
        at a time; between chunks the random rows of the next chunk are drawn, the progress bar
        moves and ``on_chunk(ticks_done, records, hold)`` is called (``records``: the record array,
        shape (n_records, signals, N), filled for the ticks done; ``hold``: what each run's nodes
        hold, shape (N, len(HOLD_NAMES))). ``notice``: say in one line when
        the loop compiles (first run on the machine)."""
        import time

        n, dt, nt = self.n, self.dt, self.n_ticks
        wall0 = time.perf_counter()
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=nt, desc=desc, unit="tick", unit_scale=True, leave=False)
        a = self._pack()
        # one run flies on this thread (fly_chunk's parallel launch would start worker threads that
        # spin beside it, on the core the log writer's process needs)
        fly, first = (K.fly_run, (0,)) if n == 1 else (K.fly_chunk, ())
        if notice and kernels_cached([fly]) is False:
            print("compiling the batch's closed loop (numba, first run on this machine; cached for later runs) ...",
                  file=sys.stderr, flush=True)
        pilot_steps = self.task_active & self.hands if self.pilot is not None else None
        for k0 in range(0, nt, chunk):
            k1 = min(nt, k0 + chunk)
            a["NB"] = self.sensor_noise.take(k1 - k0)
            a["W"] = self.turb_noise.take(k1 - k0)
            m = int(pilot_steps[k0:k1].sum()) if pilot_steps is not None else 0
            a["pnoise"] = self.pilot.noise_rows(m) if m else np.zeros((1, 2, n))
            a["H"][:, K.H_PNROW] = 0.0
            fly(*first, k0, k1, a["consts"], a["task_active"], a["hands"], a["task_cmd"], a["bank_cmd"], a["active_nominal"],
                a["program"], a["roc_offset"], a["prm"], a["nd"], a["lens"], a["pbuf"], a["pst"], a["pnoise"],
                a["prem"], a["feel"], a["lc"], a["ls"], a["lbuf"], a["lhist"], a["lx"], a["lout"], a["ldiag"],
                a["sc"], a["ss"], a["su"], a["so"], a["snl"], a["X"], a["U"], a["G"], a["NB"], a["K"], a["SP"],
                a["SBUF"], a["SSTATE"], a["POUT"], a["PWORK"], a["fr_sched"], a["fr_idx"], a["fr_lo"], a["fr_hi"],
                a["lims"], a["trims"], a["stops"], a["sens"], a["H"], a["ST"], a["rec"], a["rec_sig"], a["TURB"],
                a["TT"], a["TX"], a["W"], a["NBI"], a["WI"])
            if bar is not None:
                bar.update(k1 - k0)
            if on_chunk is not None:
                on_chunk(k1, a["rec"], a["H"])
        if bar is not None:
            bar.close()
        n_task = int(self.task_active.sum())
        latched = a["H"][:, K.H_LATCHED] != 0.0
        stat = {name: a["ST"][:, j] for j, name in enumerate(K.STAT_NAMES)}
        metrics = []
        for i in range(n):
            mean = stat["stick_s1"][i] / n_task if n_task else math.nan
            var = stat["stick_s2"][i] / n_task - mean * mean if n_task else math.nan
            metrics.append({
                "performance_ratio": float(stat["inside"][i] / n_task) if n_task else None,
                "pitch_control_activity_deg2": float(var) if n_task else None,
                "saturation": {
                    "elevator": {"max_continuous_s": float(stat["max_e"][i] * dt), "total_s": float(stat["tot_e"][i] * dt),
                                 "combined_max_continuous_s": float(stat["max_ce"][i] * dt),
                                 "combined_total_s": float(stat["tot_ce"][i] * dt)},
                    "aileron": {"max_continuous_s": float(stat["max_a"][i] * dt), "total_s": float(stat["tot_a"][i] * dt),
                                "combined_max_continuous_s": float(stat["max_ca"][i] * dt),
                                "combined_total_s": float(stat["tot_ca"][i] * dt)},
                    **({"rudder": {"max_continuous_s": float(stat["max_r"][i] * dt),
                                   "total_s": float(stat["tot_r"][i] * dt)}} if self.rudder else {})},
                "increment": {**{axis: {"max_achieved_deg": math.degrees(stat[f"inc_{x}"][i]),
                                        "max_requested_deg": math.degrees(stat[f"req_{x}"][i]),
                                        "achieved_up_deg": math.degrees(stat[f"inc_{x}_up"][i]),
                                        "achieved_down_deg": math.degrees(stat[f"inc_{x}_down"][i]),
                                        "requested_up_deg": math.degrees(stat[f"req_{x}_up"][i]),
                                        "requested_down_deg": math.degrees(stat[f"req_{x}_down"][i])}
                                 for axis, x in (("elevator", "e"), ("aileron", "a"))},
                              **({"rudder": {"max_achieved_deg": math.degrees(stat["inc_r"][i]),
                                             "max_requested_deg": math.degrees(stat["req_r"][i]),
                                             "achieved_up_deg": math.degrees(stat["inc_r_up"][i]),
                                             "achieved_down_deg": math.degrees(stat["inc_r_down"][i])}}
                                 if self.rudder else {})},
                "max_beta_deg": math.degrees(stat["beta"][i]),
                "stick": {"pitch": {"at_stop_frac": float(stat["stop_q"][i] / n_task) if n_task else None,
                                    "max_abs_deg": float(stat["stick_max_q"][i])},
                          "roll": {"at_stop_frac": float(stat["stop_p"][i] / n_task) if n_task else None,
                                   "max_abs_deg": float(stat["stick_max_p"][i])}},
                "servo_fault": bool(latched[i]),
                "task_s": n_task * dt,
            })
        records = {r: a["rec"][:, j, :].copy() for j, r in enumerate(self.record)}
        return BatchResult(metrics=metrics, records=records, record_every=self.record_every, n_ticks=nt,
                           wall_s=time.perf_counter() - wall0, worlds=self.worlds)

def run_batch(cfgs: Sequence[BenchConfig], *, worlds: Sequence[World] | None = None,
              stick_program: np.ndarray | None = None, record: Sequence[str] = (), record_every: int = 10,
              progress: bool = False, desc: str = "batch") -> BatchResult:
    """Fly ``cfgs`` as one batch (:class:`BatchBench`) and return its :class:`BatchResult`."""
    bench = BatchBench(cfgs, worlds, stick_program=stick_program, record=record, record_every=record_every)
    return bench.run(progress=progress, desc=desc)
