"""The servo-emulator node: elevator, aileron (and rudder) servos with the engage interlock.

Consumes the controller's ``SurfaceCmd`` (E2E checked: a valid frame this tick is ``cmd_ok``, a
failing one ``cmd_e2e_error``; with its authentication on, a frame failing its authenticator is
dropped, so the command watchdog acts), the safety-pilot panel, the experimenter triggers, the stick's
hands-on sensor, the controller's heartbeat, and from the simulation bus the surface loads (hinge
moments), the mechanical controls' position and the pressure altitude. Publishes each servo's
status every tick (rudder at its DBC rate), the headroom frames at 50 Hz, and the interlock status
at 50 Hz and at once on every transition. Interlock transitions are logged as events with their
reason.
"""

from __future__ import annotations

from operator import itemgetter
from typing import Mapping, NamedTuple

from servo_emulator.bank import ServoBank
from servo_emulator.interlock import (F_CMD_E2E_ERROR, F_CMD_OK, F_DISCONNECT, F_EXP_LOST, F_EXP_PITCH, F_EXP_ROLL,
                                      F_HANDS_ON, F_HEARTBEAT_OK, F_OVERPOWERED, F_RESET, F_SERVO_FAULT, F_SP_LOST,
                                      F_SP_PITCH, F_SP_ROLL,
                                      INTERLOCK, Q_ACTIVE, Q_STATE, CompiledInterlock, Interlock,
                                      InterlockOutputs, InterlockState, Reason, State, initial_state,
                                      inputs_from_flags, outputs_from_row, outputs_to_row)
from servo_emulator.model import (I_ALT, I_CMD, I_ENGAGED, I_FAULT, I_FORCE, I_H, I_MECH, O_CMD_DELAYED, O_CURRENT,
                                   O_DOWN_A, O_DOWN_RAD, O_ENGAGED, O_FAULT, O_I_MAX, O_LOAD, O_OVERPOWERED, O_RED,
                                   O_SAT, O_SERVO, O_SURFACE, O_TL, O_UP_A, O_UP_RAD, AxisOutputs, outputs_from_array)
from servo_emulator.params import InterlockParams, ServoParams
from vsis_hil.nodes.base import Inbox, NodeLogic, diag_due, send_schedule
from vsis_hil.protocol.e2e import STREAM_INIT, STREAM_LOST, STREAM_NODATA, STREAM_OK, E2EOutcome

_NODATA, _INIT, _OK, _LOST = STREAM_NODATA, STREAM_INIT, STREAM_OK, STREAM_LOST
_STARTING_OR_LOST = (_INIT, _LOST)
_TIMEOUT = E2EOutcome.TIMEOUT
#: the order in which the tick builds each frame's values (the codec's order comes from the DBC)
_STATUS_FIELDS = ("surface_rad", "servo_rad", "current_a", "engaged", "active", "saturated", "torque_limited",
                  "fault", "reduction_active")
_AUX_FIELDS = ("headroom_up_a", "headroom_down_a", "headroom_up_rad", "headroom_down_rad", "i_max_a",
               "actuator_model")
_IL_FIELDS = ("state", "reason", "armed_pitch", "armed_roll", "fault_latched", "event_count")


def _value(v, default):
    """A record's value, or ``default`` where values delivered as a partial mapping left it out."""
    return default if v is None else v

class _AxisNames(NamedTuple):
    """Where one servo axis is on the bus: its messages and signals (the DBC's names)."""

    status: str  #: its status message
    aux: str  #: its headroom message
    short: str  #: the surface's short name (diagnostics' prefix)
    mech: str  #: its mechanical position in MechControls
    cmd: str  #: its command in SurfaceCmd
    hinge: str  #: its hinge moment in SurfaceLoads


_AXES = {
    "elevator": _AxisNames("ElevatorServoStatus", "ElevatorServoAux", "de", "de_mech_rad", "de_cmd_rad", "he_nm"),
    "aileron": _AxisNames("AileronServoStatus", "AileronServoAux", "da", "da_mech_rad", "da_cmd_rad", "ha_nm"),
    "rudder": _AxisNames("RudderServoStatus", "RudderServoAux", "dr", "dr_mech_rad", "dr_cmd_rad", "hr_nm"),
}
_DBC_NODE = {"elevator": "SERVO_ELEV", "aileron": "SERVO_AIL", "rudder": "SERVO_RUD"}


class ServoNode(NodeLogic):
    """Node logic of the servo emulator."""

    name = "servo"

    def __init__(self, servo: ServoParams, interlock: InterlockParams, *, trim_rad: Mapping[str, float],
                 interlock_logic: Interlock = INTERLOCK, status_cycle_ticks: Mapping[str, int] | None = None,
                 diag_every_ticks: int = 10) -> None:
        self.servo_params = servo
        self.interlock_params = interlock
        self.interlock_logic = interlock_logic
        self.trim_rad = dict(trim_rad)
        self.axes = list(servo.axes())
        self.dbc_nodes = tuple(_DBC_NODE[a] for a in self.axes)
        self.consumes = {
            "SurfaceCmd": "fbw", "SafetyPilotPanel": "fbw", "ExperimenterTriggers": "fbw", "Stick": "fbw",
            "Heartbeat_CONTROLLER": "fbw", "VssSetting": "fbw", "VssSettingAck": "fbw",
            "SurfaceLoads": "sim", "MechControls": "sim", "SensorAirData2": "sim",
        }
        self.peers = ("CONTROLLER", "PLANT")
        self._status_cycle = dict(status_cycle_ticks or {})
        self.diag_every = diag_every_ticks

    def init(self, ctx) -> None:
        super().init(ctx)
        proto = ctx.protocol
        # a throwaway bank takes the kernels' load (or first compile) now: a servo box that stalled
        # for seconds at its first tick would find the crew's triggers already held (IL-03)
        ServoBank(self.servo_params, ctx.dt_s, surface_rad={a: self.trim_rad.get(a, 0.0) for a in self.axes}).step_arrays()
        self.bank = ServoBank(self.servo_params, ctx.dt_s,
                              surface_rad={a: self.trim_rad.get(a, 0.0) for a in self.axes})
        # the default interlock runs compiled; a mutant (it overrides condition methods) in Python
        self._compiled_il = type(self.interlock_logic) is Interlock
        CompiledInterlock(self.interlock_params).tick(0)  # the kernel's load, as the bank's above
        self._il = CompiledInterlock(self.interlock_params)
        self._il_py_state = initial_state()
        self._il_row = self._il.out
        self._il_stepped = False
        self.staged_model: str | None = None
        #: (COMMIT sequence, model) waiting for the controller's answer to that COMMIT
        self._pending_model: tuple[int, str] | None = None
        # the DBC's numbers of the node state, settings and answers this node reads
        contract = proto.contract
        self._running = int(contract.NodeState.RUNNING)
        self._actuator_model_id = int(contract.SettingId.ACTUATOR_MODEL)
        self._commit_id = int(contract.SettingId.COMMIT)
        self._applied = int(contract.AckStatus.APPLIED)
        self._ack_names = {int(s): s.name for s in contract.AckStatus}
        # (cycle, phase) of each axis's status and auxiliary frames, and of the interlock status
        self._status_sched: dict[str, tuple[int, int]] = {}
        self._aux_sched: dict[str, tuple[int, int]] = {}
        for a in self.axes:
            cycle, phase = send_schedule(proto, _AXES[a].status, ctx.dt_s)
            cycle = self._status_cycle.setdefault(a, cycle)
            self._status_sched[a] = (cycle, phase % cycle)
            self._aux_sched[a] = send_schedule(proto, _AXES[a].aux, ctx.dt_s)
        self._il_cycle, self._il_phase = send_schedule(proto, "InterlockStatus", ctx.dt_s)
        self.events: list[dict] = []
        # per-axis rows of the bank's arrays and record positions, resolved once: the tick reads the
        # inbox's records by position and builds its frames as records (no dicts)
        self._rows = tuple(self.bank.names.index(a) for a in self.axes)
        ix = {n: proto.message(n).index for n in self.consumes}
        self._ix_trig = {n: (ix[n]["trigger_pitch"], ix[n]["trigger_roll"])
                         for n in ("SafetyPilotPanel", "ExperimenterTriggers")}
        self._ix_disc = ix["SafetyPilotPanel"]["disconnect"]
        self._ix_reset = ix["ExperimenterTriggers"]["fault_reset"]
        self._ix_stick = tuple(ix["Stick"][f] for f in ("hands_on", "pitch_deg", "roll_deg"))
        self._ix_state = ix["Heartbeat_CONTROLLER"]["node_state"]
        self._ix_alt = ix["SensorAirData2"]["alt_m"]
        force = {"elevator": "column_force_n", "aileron": "wheel_force_n"}
        # per axis: bank row, positions of its mechanical position, command, hinge moment and crew
        # force in their messages (None: the axis has no crew force), its trim
        self._axis_ix = tuple(
            (k, ix["MechControls"][_AXES[a].mech], ix["SurfaceCmd"][_AXES[a].cmd], ix["SurfaceLoads"][_AXES[a].hinge],
             ix["SafetyPilotPanel"][force[a]] if a in force else None, self.trim_rad.get(a, 0.0))
            for a, k in zip(self.axes, self._rows))
        # per axis: (status name, its codec's clip_record, the order of its fields from the row this
        # node builds), the same for the auxiliary frame
        self._status_out = tuple(self._record_layout(proto, _AXES[a].status, _STATUS_FIELDS)
                                 for a in self.axes)
        self._aux_out = tuple(self._record_layout(proto, _AXES[a].aux, _AUX_FIELDS) for a in self.axes)
        self._il_out_layout = self._record_layout(proto, "InterlockStatus", _IL_FIELDS)
        # per axis, what the tick's send loop reads: the status frame's cycle, phase and layout, the
        # auxiliary frame's
        self._axis_out = tuple((*self._status_sched[a], self._status_out[j], *self._aux_sched[a], self._aux_out[j])
                               for j, a in enumerate(self.axes))
        self._rows_are_bank = self._rows == tuple(range(len(self.bank.names)))
        self._sat = [0] * len(self.axes)
        self.active_ticks = 0
        self._steps = 0

    @staticmethod
    def _record_layout(proto, name: str, fields: tuple[str, ...]) -> tuple:
        codec = proto.message(name)
        missing = set(codec.fields) ^ set(fields)
        if missing:
            raise ValueError(f"{name}: the servo node builds {sorted(fields)}, the DBC has {sorted(codec.fields)}")
        return name, codec.clip_record, itemgetter(*(fields.index(f) for f in codec.fields))

    # -- the interlock ----------------------------------------------------------------------------------
    @property
    def il_out(self) -> InterlockOutputs | None:
        """The interlock's outputs of the last tick (None before the first)."""
        return outputs_from_row(self._il_row) if self._il_stepped else None

    @property
    def il_state(self) -> InterlockState:
        return self._il.state() if self._compiled_il else self._il_py_state

    # -- inputs ------------------------------------------------------------------------------------
    def _trigger_bits(self, inbox: Inbox, name: str, rec) -> tuple[bool, bool, bool]:
        """A trigger frame's pitch and roll triggers as the interlock must see them, fail-safe, and
        whether the stream is lost (the triggers read as released because of it).

        Before the first frame, and while the stream's E2E checker is still starting up (INIT), the
        triggers' state is unknown: they read as held, which keeps the power-up inhibit (IL-03)
        until valid frames show them released. After that a stream counts only while its checker is
        VALID and fresh: a stream that stopped (E2E timeout) or went INVALID (corrupted, repeated or
        out-of-sequence frames beyond the checker's budget, as when a second sender pre-empts the
        station's frames) reads as released, and so does the safety pilot's panel in a tick with
        any E2E failure of its frames: losing or doubting a crew station disengages, and the
        interlock reports it as the station lost (SP_PANEL_LOST, EXP_STATION_LOST), not a release.
        With authentication on, a tick in which a frame of the stream failed its authenticator
        (a frame without one, a wrong MAC, a stale freshness) reads the same: lost. Before the
        first authentic frame the triggers stay held (the power-up inhibit), whatever comes.
        """
        if rec is None:
            return True, True, False
        if inbox.auth_failures and name in inbox.auth_failures:
            return False, False, True
        chk = inbox.checker(name)
        # (a checker that never saw a frame: values delivered unchecked, offline without the codec)
        code = chk.stream() if chk is not None else _NODATA
        if code == _INIT:
            return True, True, False
        if code == _LOST:
            return False, False, True
        if code == _OK and name == "SafetyPilotPanel":
            errors = inbox.errors.get(name)
            if errors and any(o is not _TIMEOUT for o in errors):
                return False, False, True
        ip, ir = self._ix_trig[name]
        return bool(rec[ip]), bool(rec[ir]), False

    def _interlock_flags(self, inbox: Inbox, sp, ex, faults: bool, overpowered: bool) -> tuple[int, float, float]:
        """The interlock's inputs of this tick: its ``F_*`` flags and the stick's two deflections."""
        sp_p, sp_r, sp_lost = self._trigger_bits(inbox, "SafetyPilotPanel", sp)
        ex_p, ex_r, ex_lost = self._trigger_bits(inbox, "ExperimenterTriggers", ex)
        st = inbox.record("Stick")
        chk = inbox.checker("Stick")
        if chk is not None and chk.stream() in _STARTING_OR_LOST:
            st = None  # a stick stream not (or no longer) valid cannot initiate: hands read as on (IL-05)
        hands_on, pitch, roll = True, 0.0, 0.0
        if st is not None:
            i_h, i_p, i_r = self._ix_stick
            hands_on = bool(_value(st[i_h], 1))
            pitch = float(_value(st[i_p], 0.0))
            roll = float(_value(st[i_r], 0.0))
        fresh = inbox.fresh
        flags = ((F_SP_PITCH if sp_p else 0) | (F_SP_ROLL if sp_r else 0) | (F_EXP_PITCH if ex_p else 0)
                 | (F_EXP_ROLL if ex_r else 0) | (F_HANDS_ON if hands_on else 0)
                 | (F_SERVO_FAULT if faults else 0) | (F_OVERPOWERED if overpowered else 0)
                 | (F_SP_LOST if sp_lost else 0) | (F_EXP_LOST if ex_lost else 0))
        if sp is not None and _value(sp[self._ix_disc], 0):
            flags |= F_DISCONNECT
        if ex is not None and _value(ex[self._ix_reset], 0):
            flags |= F_RESET
        if fresh.get("SurfaceCmd", 0) > 0:
            flags |= F_CMD_OK
        errors = inbox.errors.get("SurfaceCmd")
        if errors and any(o is not _TIMEOUT for o in errors):
            flags |= F_CMD_E2E_ERROR
        if fresh.get("Heartbeat_CONTROLLER", 0) > 0:
            hb = inbox.record("Heartbeat_CONTROLLER")
            if hb is not None and hb[self._ix_state] == self._running:
                flags |= F_HEARTBEAT_OK
        return flags, pitch, roll

    def _settings(self, inbox: Inbox) -> None:
        """The actuator model is the servos' part of a settings transaction, which the controller
        decides for every node: a model staged in it is applied when the controller answers the
        transaction's COMMIT ``APPLIED`` (``VssSettingAck`` with the COMMIT's sequence), and
        discarded on any other answer, so a COMMIT applies all or nothing across the nodes."""
        for s in inbox.events.get("VssSetting", ()):
            sid = int(s["setting_id"])
            if sid == self._actuator_model_id:
                self.staged_model = "first_order" if round(s["value"]) == 1 else "nonlinear"
            elif sid == self._commit_id:
                # a newer COMMIT supersedes one whose answer never came
                model, self.staged_model = self.staged_model, None
                self._pending_model = None if model is None else (int(s["sequence"]), model)
        pending = self._pending_model
        for a in inbox.events.get("VssSettingAck", ()):
            if pending is None or int(a["setting_id"]) != self._commit_id or int(a["sequence"]) != pending[0]:
                continue
            self._pending_model = None
            model = pending[1]
            if int(a["status"]) != self._applied:
                self.ctx.event("actuator_model", {"model": model, "applied": False,
                                                  "status": self._ack_names.get(int(a["status"]), str(a["status"]))})
            elif model != self.bank.model:
                self.bank.set_model(model)
                self.ctx.event("actuator_model", {"model": model, "applied": True})
            break

    # -- the tick ----------------------------------------------------------------------------------
    def step(self, tick: int, inbox: Inbox) -> Mapping[str, Mapping[str, float] | tuple]:
        if inbox.events:
            self._settings(inbox)
        record = inbox.record
        cmd = record("SurfaceCmd")
        loads = record("SurfaceLoads")
        mech = record("MechControls")
        air = record("SensorAirData2")
        sp = record("SafetyPilotPanel")
        ex = record("ExperimenterTriggers")
        alt = float(_value(air[self._ix_alt], 0.0)) if air is not None else 0.0
        row = self._il_row
        engaged = 1.0 if self._il_stepped and row[Q_ACTIVE] else 0.0
        u = self.bank.inputs
        for k, i_mech, i_cmd, i_h, i_force, trim in self._axis_ix:
            mech_rad = float(_value(mech[i_mech], trim)) if mech is not None else trim
            u[k, I_CMD] = float(cmd[i_cmd]) if cmd is not None else mech_rad
            u[k, I_H] = float(_value(loads[i_h], 0.0)) if loads is not None else 0.0
            u[k, I_ALT] = alt
            u[k, I_ENGAGED] = engaged
            u[k, I_MECH] = mech_rad
            u[k, I_FAULT] = 0.0
            u[k, I_FORCE] = float(_value(sp[i_force], 0.0)) if i_force is not None and sp is not None else 0.0
        self.bank.step_arrays()
        o = self.bank.outputs
        every = o.tolist()
        rows = every if self._rows_are_bank else [every[k] for k in self._rows]
        faults = overpowered = False
        for r in rows:
            if r[O_FAULT] != 0.0:
                faults = True
            if r[O_OVERPOWERED] != 0.0:
                overpowered = True
        flags, pitch, roll = self._interlock_flags(inbox, sp, ex, faults, overpowered)
        prev_state = int(row[Q_STATE]) if self._il_stepped else int(State.DECLUTCHED)
        if self._compiled_il:
            self._il.tick(flags, pitch, roll)
        else:
            il_py, self._il_py_state = self.interlock_logic.step(
                self.interlock_params, self._il_py_state, inputs_from_flags(flags, pitch, roll))
            outputs_to_row(il_py, row)
        self._il_stepped = True
        (il_state, active, armed_p, armed_r, event, latched, _fault_reason, last_reason, count, cmd_age,
         _hb_age, e2e_errors, hands_off) = row.tolist()
        # before the first command the interlock's age is its cap (2**30, "never"): reported as the
        # ticks this node has run without one, a number a plot can scale to
        self._steps += 1
        if cmd_age > self._steps:
            cmd_age = self._steps
        if event != 0:
            ev = {"tick": tick, "reason": Reason(event).name, "from": State(prev_state).name,
                  "to": State(il_state).name, "cmd_age_ticks": cmd_age, "e2e_errors": e2e_errors}
            self.events.append(ev)
            self.ctx.event("interlock", ev)
        self.active_ticks += active
        out: dict[str, tuple] = {}
        model_code = int(self.bank.model == "first_order")
        sat = self._sat
        for j, r in enumerate(rows):
            sat_k = r[O_SAT] != 0.0
            if sat_k:
                sat[j] += 1
            cycle, phase, (name, clip, order), a_cycle, a_phase, aux = self._axis_out[j]
            if tick % cycle == phase:
                out[name] = clip(order((r[O_SURFACE], r[O_SERVO], r[O_CURRENT], int(r[O_ENGAGED] != 0.0), active,
                                        int(sat_k), int(r[O_TL] != 0.0), int(r[O_FAULT] != 0.0),
                                        int(r[O_RED] != 0.0))))
            if tick % a_cycle == a_phase:
                name, clip, order = aux
                out[name] = clip(order((r[O_UP_A], r[O_DOWN_A], r[O_UP_RAD], r[O_DOWN_RAD], r[O_I_MAX], model_code)))
        if tick % self._il_cycle == self._il_phase or event != 0:
            name, _clip, order = self._il_out_layout
            out[name] = order((il_state, last_reason, armed_p, armed_r, latched, count % 256))
        if diag_due(tick, self.diag_every):
            diag = {"interlock_state": il_state, "cmd_age_ticks": cmd_age, "e2e_errors": e2e_errors,
                    "hands_off": hands_off}
            for a, k in zip(self.axes, self._rows):
                short = _AXES[a].short
                diag.update({f"{short}_surface_rad": o.item(k, O_SURFACE), f"{short}_servo_rad": o.item(k, O_SERVO),
                             f"{short}_cmd_rad": u.item(k, I_CMD), f"{short}_cmd_delayed_rad": o.item(k, O_CMD_DELAYED),
                             f"{short}_current_a": o.item(k, O_CURRENT), f"{short}_i_max_a": o.item(k, O_I_MAX),
                             f"{short}_load_current_a": o.item(k, O_LOAD), f"{short}_saturated": int(o.item(k, O_SAT) != 0.0),
                             f"{short}_headroom_up_rad": o.item(k, O_UP_RAD),
                             f"{short}_headroom_down_rad": o.item(k, O_DOWN_RAD),
                             f"{short}_hinge_nm": u.item(k, I_H)})
            self.ctx.log("/diag/servo", diag)
        return out

    @property
    def sat_ticks(self) -> dict[str, int]:
        """Ticks each axis spent saturated so far."""
        return dict(zip(self.axes, self._sat))

    @property
    def last_out(self) -> dict[str, AxisOutputs]:
        """The servo outputs of the last tick per axis (built on demand; the tick keeps arrays)."""
        if not self.bank._stepped:
            return {}
        return {a: outputs_from_array(self.bank.outputs[k]) for a, k in zip(self.axes, self._rows)}

    def finish(self) -> dict:
        dt = self.ctx.dt_s
        return {"interlock_events": list(self.events),
                "active_s": self.active_ticks * dt,
                "saturated_s": {a: n * dt for a, n in self.sat_ticks.items()},
                "final_state": State(int(self._il_row[Q_STATE])).name if self._il_stepped else "DECLUTCHED"}
