"""The offline run on the batch's compiled closed loop: ``deployment.engine: compiled``.

An offline run without quantisation and without the frame log exchanges no bytes between its
nodes: what each node sees is the value the other sent, held at the message's DBC cycle. The batch
path (:mod:`vsis_hil.hq.batch`) flies exactly that closed loop as one compiled kernel per chunk of
ticks, with the kernels the nodes call (``tests/hq`` holds it against the node path to 1e-9 rad).
This engine flies one run of it and writes what the node path's run writes:

- ``run.mcap`` with the effective configuration and the run's metadata, the diagnostic topics
  ``/plant/truth``, ``/diag/controller`` and ``/diag/servo`` with the node path's fields on its
  ticks (every ``logging.diag_every_ticks``, from tick ``diag_every_ticks // 2``), and the
  interlock's transitions on ``/events/servo``;
- ``summary.json`` and the figure from the same measures (:func:`vsis_hil.bench.run.run_measures`).

No bus topic is in the log (there are no frames), and ``summary["nodes"]`` has no per-node frame
counts. The engine's scope is the batch's (FULL, either servo model, wind, turbulence and sensor
delays; no settings changes): a configuration outside it is refused naming the key, and ``--engine
nodes`` (the default) flies it. The crew's engage schedule runs through the interlock once before
the loop, as in the batch. A servo fault latches the servos out at its tick, and the interlock's
rows from that tick on are those of the schedule with the fault: the same ``SERVO_FAULT`` transition
to ``FAULT_LATCHED`` as the servo node logs.
"""

from __future__ import annotations

import numpy as np

from servo_emulator import model as nl
from servo_emulator.interlock import (F_SERVO_FAULT, Q_CMD_AGE, Q_E2E_ERRORS, Q_EVENT, Q_HANDS_OFF, Q_STATE,
                                      CompiledInterlock, Reason, State)
from sim_plant import kernels as pk
from sim_plant.params import SENSOR_NAMES
from vsis_hil.bench.run import register_offline_engine
from vsis_hil.config import BenchConfig
from vsis_hil.errors import ConfigError
from vsis_hil.hq import kernel as K
from vsis_hil.hq.batch import BatchBench, check_batch
from vsis_hil.nodes.controller import DIAG_INPUTS, DIAG_SLOTS

__all__ = ["check_compiled", "run_compiled", "topic_fields"]

_AXES = (("de", 0), ("da", 1), ("dr", 2))
#: the servo node's per-axis fields: name, source, row
_SERVO_AXIS = (("surface_rad", "servo_out", nl.O_SURFACE), ("servo_rad", "servo_out", nl.O_SERVO),
               ("cmd_rad", "servo_in", nl.I_CMD), ("cmd_delayed_rad", "servo_out", nl.O_CMD_DELAYED),
               ("current_a", "servo_out", nl.O_CURRENT), ("i_max_a", "servo_out", nl.O_I_MAX),
               ("load_current_a", "servo_out", nl.O_LOAD), ("saturated", "servo_out", nl.O_SAT),
               ("headroom_up_rad", "servo_out", nl.O_UP_RAD), ("headroom_down_rad", "servo_out", nl.O_DOWN_RAD),
               ("hinge_nm", "servo_in", nl.I_H))
_INT_FIELDS = frozenset(("interlock_state", "cmd_age_ticks", "e2e_errors", "hands_off", "de_saturated",
                         "da_saturated", "dr_saturated"))


def topic_fields(rudder: bool) -> dict[str, list[tuple[str, int | str]]]:
    """Per diagnostic topic, its fields with what the batch records for them (a name of
    :data:`~vsis_hil.hq.kernel.RECORDABLE` or a :func:`~vsis_hil.hq.kernel.signal_code`),
    in the node path's order (the interlock's fields of ``/diag/servo`` come from its time line)."""
    code = K.signal_code
    truth = [(n, code("plant", pk.O_TRUTH + j)) for j, n in enumerate(SENSOR_NAMES)]
    truth += [("qbar_pa", code("plant", pk.O_AIR)), ("mach", code("plant", pk.O_AIR + 1)),
              ("he_nm", code("plant", pk.O_LOAD)), ("ha_nm", code("plant", pk.O_LOAD + 1)),
              ("hr_nm", code("plant", pk.O_LOAD + 2)),
              ("de_rad", code("hold", K.H_SDE)), ("da_rad", code("hold", K.H_SDA)), ("dr_rad", code("hold", K.H_SDR))]
    ctrl = [(n, code("law_diag", i)) for n, i in DIAG_SLOTS]
    ctrl += [(n, n) for n in ("de_cmd_rad", "da_cmd_rad", "dr_cmd_rad")]  # (the law's output, limited)
    ctrl += [(n, code("law_in", i)) for n, i in DIAG_INPUTS]
    servo = []
    for short, axis in _AXES[:3 if rudder else 2]:
        servo += [(f"{short}_{n}", code(src, row, axis)) for n, src, row in _SERVO_AXIS]
    return {"/plant/truth": truth, "/diag/controller": ctrl, "/diag/servo": servo}


def check_compiled(cfg: BenchConfig) -> None:
    """Refuse, naming the key, a configuration the compiled engine does not fly."""
    if cfg.deployment.mode != "offline":
        raise ConfigError("deployment.engine", f"expected 'nodes' in {cfg.deployment.mode} mode (the compiled "
                                               f"engine flies offline runs only), got 'compiled'")
    if cfg.deployment.quantise_offline:
        raise ConfigError("deployment.quantise_offline", "expected false with deployment.engine 'compiled' (its "
                                                         "nodes exchange values, not frames), got true")
    if cfg.logging.raw_frames:
        raise ConfigError("logging.raw_frames", "expected false with deployment.engine 'compiled' (its nodes "
                                                "exchange no frames to log), got true")
    if cfg.security.authentication:
        raise ConfigError("security.authentication", "expected false with deployment.engine 'compiled' (no frames "
                                                     "to authenticate), got true")
    if cfg.deployment.external:
        raise ConfigError("deployment.external", f"expected none with deployment.engine 'compiled', got "
                                                 f"{list(cfg.deployment.external)}")
    check_batch([cfg])


def run_compiled(world, log, sim, n_ticks, bar, t0_ns) -> dict:
    """Fly ``world``'s run on the compiled loop and log its diagnostics and events (module docstring)
    chunk by chunk, so the log writer's process encodes while the loop flies; returns the engine's
    summary for ``summary["nodes"]``."""
    cfg = world.cfg
    dt = cfg.control.dt_s
    dt_ns = round(dt * 1e9)
    every = cfg.logging.diag_every_ticks
    fields = topic_fields(cfg.rudder_servo)
    codes = list(dict.fromkeys(c for f in fields.values() for _, c in f))
    col = {c: j for j, c in enumerate(codes)}
    bench = BatchBench([cfg], [world], record=codes, record_every=every)
    rec = log.recorder()
    tee = sim.get("tee")
    ticks = np.arange(every // 2, n_ticks, every)
    times = t0_ns + ticks * dt_ns
    names = {topic: [n for n, _ in fl] for topic, fl in fields.items()}
    names["/diag/servo"] = ["interlock_state", "cmd_age_ticks", "e2e_errors", "hands_off"] + names["/diag/servo"]
    ints = {topic: [n for n in nm if n in _INT_FIELDS] for topic, nm in names.items()}
    # the interlock's rows on the crew's schedule, and its transitions (the servo node's events)
    state = {"row": 0, "event": 0, "fault": None, "il": bench.interlock_rows}
    state["events"] = _interlock_events(state["il"], 0)

    def emit_event(k: int, ev: dict) -> None:
        rec.record("/events/servo", ev, t0_ns + k * dt_ns)
        if tee is not None:
            tee("/events/servo", ev, t0_ns + k * dt_ns)

    def chunk_done(k1: int, records: np.ndarray, hold: np.ndarray) -> None:
        if state["fault"] is None and hold[0, K.H_LATCHED] != 0.0:
            # a servo reported a fault at tick kf (in this chunk: no event or row from kf on is out
            # yet): the servo node's interlock sees it that tick and latches the servos out
            kf = int(hold[0, K.H_LATCH_K])
            state["fault"] = kf
            flags = bench.interlock_flags.copy()
            flags[kf] |= F_SERVO_FAULT
            state["il"] = CompiledInterlock(cfg.interlock).run(flags)
            state["events"] = [e for e in state["events"] if e[0] < kf] + _interlock_events(state["il"], kf)
        il = state["il"]
        events = state["events"]
        j0 = state["row"]
        j1 = int(np.searchsorted(ticks, k1))
        while state["event"] < len(events) and events[state["event"]][0] < k1:
            emit_event(*events[state["event"]])
            state["event"] += 1
        if j1 > j0:
            block = records[j0:j1, :, 0]
            t_ns = times[j0:j1]
            for topic, fl in fields.items():
                cols = [block[:, col[c]] for _, c in fl]
                if topic == "/diag/servo":
                    r = il[ticks[j0:j1]]
                    cols = [r[:, Q_STATE], np.minimum(r[:, Q_CMD_AGE], ticks[j0:j1] + 1), r[:, Q_E2E_ERRORS],
                            r[:, Q_HANDS_OFF]] + cols
                table = np.column_stack(cols)
                rec.record_rows(topic, names[topic], t_ns, table, ints[topic])
                if tee is not None:
                    tee.add_rows(topic, names[topic], t_ns, table)
            rec.handoff()  # the writer's process encodes this chunk while the loop flies the next
            state["row"] = j1
        sim["tick"] = k1
        bar(k1 * dt)

    res = bench.run(on_chunk=chunk_done, notice=False)  # (the bench has said it)
    for k, ev in state["events"][state["event"]:]:
        emit_event(k, ev)
    rec.handoff()
    return {"compiled": {"ticks": n_ticks, "loop_wall_s": round(res.wall_s, 4),
                         "servo_fault": state["fault"] is not None}}


def _interlock_events(il: np.ndarray, k_from: int) -> list[tuple[int, dict]]:
    """The interlock's transitions at ticks ``k_from`` on, from its rows ``il``, as the servo node
    logs them (tick, event record)."""
    out = []
    for k in (np.flatnonzero(il[k_from:, Q_EVENT]) + k_from).tolist():
        row = il[k]
        prev = int(il[k - 1, Q_STATE]) if k else int(State.DECLUTCHED)
        out.append((k, {"event": "interlock", "tick": k, "reason": Reason(int(row[Q_EVENT])).name,
                        "from": State(prev).name, "to": State(int(row[Q_STATE])).name,
                        "cmd_age_ticks": int(min(row[Q_CMD_AGE], k + 1)), "e2e_errors": int(row[Q_E2E_ERRORS])}))
    return out


def _kernels() -> list:
    from servo_emulator.interlock import interlock_run

    return [K.fly_run, interlock_run]


register_offline_engine("compiled", run_compiled, check_compiled, _kernels)
