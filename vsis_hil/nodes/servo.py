"""The servo-emulator node: elevator, aileron (and rudder) servos with the engage interlock.

Consumes the controller's ``SurfaceCmd`` (E2E checked: a valid frame this tick is ``cmd_ok``, a
failing one ``cmd_e2e_error``), the safety-pilot panel, the experimenter triggers, the stick's
hands-on sensor, the controller's heartbeat, and from the simulation bus the surface loads (hinge
moments), the mechanical controls' position and the pressure altitude. Publishes each servo's
status every tick (rudder at its DBC rate), the headroom frames at 50 Hz, and the interlock status
at 50 Hz and at once on every transition. Interlock transitions are logged as events with their
reason.
"""

from __future__ import annotations

from typing import Mapping

from servo_emulator.first_order import ServoBank
from servo_emulator.interlock import INTERLOCK, Interlock, InterlockInputs, Reason, State, initial_state
from servo_emulator.model import (I_ALT, I_CMD, I_ENGAGED, I_FAULT, I_FORCE, I_H, I_MECH, O_CMD_DELAYED, O_CURRENT,
                                   O_DOWN_A, O_DOWN_RAD, O_ENGAGED, O_FAULT, O_I_MAX, O_LOAD, O_OVERPOWERED, O_RED,
                                   O_SAT, O_SERVO, O_SURFACE, O_TL, O_UP_A, O_UP_RAD, AxisOutputs, outputs_from_array)
from servo_emulator.params import InterlockParams, ServoParams
from vsis_hil.nodes.base import Inbox, NodeLogic, diag_due, send_schedule
from vsis_hil.protocol.names import NODE_STATES, SETTING_IDS

_AXES = {"elevator": ("Elevator", "de"), "aileron": ("Aileron", "da"), "rudder": ("Rudder", "dr")}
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
            "Heartbeat_CONTROLLER": "fbw", "VssSetting": "fbw",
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
        self.il_state = initial_state()
        self.il_out = None
        self.staged_model: str | None = None
        # (cycle, phase) of each axis's status and auxiliary frames, and of the interlock status
        self._status_sched: dict[str, tuple[int, int]] = {}
        self._aux_sched: dict[str, tuple[int, int]] = {}
        for a in self.axes:
            cycle, phase = send_schedule(proto, f"{_AXES[a][0]}ServoStatus", ctx.dt_s)
            cycle = self._status_cycle.setdefault(a, cycle)
            self._status_sched[a] = (cycle, phase % cycle)
            self._aux_sched[a] = send_schedule(proto, f"{_AXES[a][0]}ServoAux", ctx.dt_s)
        self._il_cycle, self._il_phase = send_schedule(proto, "InterlockStatus", ctx.dt_s)
        self.events: list[dict] = []
        # per-axis names and rows of the bank's arrays, resolved once (the tick allocates no inputs)
        self._rows = tuple(self.bank.names.index(a) for a in self.axes)
        self._keys = tuple((f"{_AXES[a][1]}_mech_rad", f"{_AXES[a][1]}_cmd_rad", f"h{_AXES[a][1][1]}_nm",
                            self.trim_rad.get(a, 0.0)) for a in self.axes)
        self._force_key = tuple({"elevator": "column_force_n", "aileron": "wheel_force_n"}.get(a) for a in self.axes)
        self.sat_ticks = {a: 0 for a in self.axes}
        self.active_ticks = 0

    # -- inputs ------------------------------------------------------------------------------------
    @staticmethod
    def _triggers(inbox: Inbox, name: str) -> tuple[dict, bool, bool]:
        """A trigger frame's values and its pitch/roll triggers as the interlock must see them.

        Before the first frame the triggers' state is unknown: they read as held, which keeps the
        power-up inhibit (IL-03) until a real frame shows them released. A frame stream that stops
        (its E2E timeout) reads as released: losing a crew station disengages.
        """
        values = inbox.get(name)
        if values is None:
            return {}, True, True
        chk = inbox.checker(name)
        # (a checker that never saw a frame: values delivered unchecked, offline without the codec)
        if chk is not None and chk.state.name != "NODATA" and not chk.fresh:
            return values, False, False
        return values, bool(values["trigger_pitch"]), bool(values["trigger_roll"])

    def _interlock_inputs(self, inbox: Inbox, faults: bool, overpowered: bool) -> InterlockInputs:
        sp, sp_p, sp_r = self._triggers(inbox, "SafetyPilotPanel")
        ex, ex_p, ex_r = self._triggers(inbox, "ExperimenterTriggers")
        st = inbox.get("Stick") or {}
        chk = inbox.checker("Stick")
        if chk is not None and chk.state.name != "NODATA" and not chk.fresh:
            st = {}  # a stick stream that stopped cannot initiate: hands read as on (IL-05)
        hb_fresh = inbox.fresh.get("Heartbeat_CONTROLLER", 0) > 0
        hb = inbox.get("Heartbeat_CONTROLLER") or {}
        return InterlockInputs(
            sp_trig_pitch=sp_p, sp_trig_roll=sp_r, exp_trig_pitch=ex_p, exp_trig_roll=ex_r,
            sp_disconnect=bool(sp.get("disconnect", 0)),
            hands_on=bool(st.get("hands_on", 1)),
            stick_pitch_deg=float(st.get("pitch_deg", 0.0)), stick_roll_deg=float(st.get("roll_deg", 0.0)),
            cmd_ok=inbox.fresh.get("SurfaceCmd", 0) > 0,
            cmd_e2e_error=bool(inbox.errors.get("SurfaceCmd")) and any(
                o.name != "TIMEOUT" for o in inbox.errors["SurfaceCmd"]),
            heartbeat_ok=hb_fresh and hb.get("node_state") == NODE_STATES["RUNNING"],
            servo_fault=faults, overpowered=overpowered,
            reset_request=bool(ex.get("fault_reset", 0)),
        )

    def _settings(self, inbox: Inbox) -> None:
        for s in inbox.events.get("VssSetting", ()):
            sid = int(s["setting_id"])
            if sid == SETTING_IDS["ACTUATOR_MODEL"]:
                self.staged_model = "first_order" if round(s["value"]) == 1 else "nonlinear"
            elif sid == SETTING_IDS["COMMIT"] and self.staged_model is not None:
                if self.staged_model != self.bank.model:
                    self.bank.set_model(self.staged_model)
                    self.ctx.event("actuator_model", {"model": self.staged_model})
                self.staged_model = None

    # -- the tick ----------------------------------------------------------------------------------
    def step(self, tick: int, inbox: Inbox) -> Mapping[str, Mapping[str, float]]:
        self._settings(inbox)
        cmd = inbox.get("SurfaceCmd")
        loads = inbox.get("SurfaceLoads") or {}
        mech = inbox.get("MechControls") or {}
        air = inbox.get("SensorAirData2") or {}
        sp = inbox.get("SafetyPilotPanel") or {}
        alt = float(air.get("alt_m", 0.0))
        engaged = 1.0 if self.il_out is not None and self.il_out.active else 0.0
        u = self.bank.inputs
        for k, (mech_key, cmd_key, hinge_key, trim) in zip(self._rows, self._keys):
            mech_rad = float(mech.get(mech_key, trim))
            u[k, I_CMD] = float(cmd[cmd_key]) if cmd is not None else mech_rad
            u[k, I_H] = float(loads.get(hinge_key, 0.0))
            u[k, I_ALT] = alt
            u[k, I_ENGAGED] = engaged
            u[k, I_MECH] = mech_rad
            u[k, I_FAULT] = 0.0
        for k, force_key in zip(self._rows, self._force_key):
            u[k, I_FORCE] = float(sp.get(force_key, 0.0)) if force_key is not None else 0.0
        self.bank.step_arrays()
        o = self.bank.outputs
        faults = False
        overpowered = False
        for k in self._rows:
            faults = faults or o.item(k, O_FAULT) != 0.0
            overpowered = overpowered or o.item(k, O_OVERPOWERED) != 0.0
        il_in = self._interlock_inputs(inbox, faults, overpowered)
        prev_state = self.il_out.state if self.il_out is not None else State.DECLUTCHED
        self.il_out, self.il_state = self.interlock_logic.step(self.interlock_params, self.il_state, il_in)
        il = self.il_out
        if il.event != Reason.NONE:
            ev = {"tick": tick, "reason": il.event.name, "from": State(prev_state).name, "to": il.state.name,
                  "cmd_age_ticks": il.cmd_age_ticks, "e2e_errors": il.e2e_errors}
            self.events.append(ev)
            self.ctx.event("interlock", ev)
        active = il.active
        self.active_ticks += active
        out: dict[str, dict] = {}
        proto = self.ctx.protocol
        model_code = int(self.bank.model == "first_order")
        for a, k in zip(self.axes, self._rows):
            sat = o.item(k, O_SAT) != 0.0
            self.sat_ticks[a] += sat
            cycle, phase = self._status_sched[a]
            if tick % cycle == phase:
                name = f"{_AXES[a][0]}ServoStatus"
                out[name] = proto.message(name).clip({
                    "surface_rad": o.item(k, O_SURFACE), "servo_rad": o.item(k, O_SERVO),
                    "current_a": o.item(k, O_CURRENT), "engaged": int(o.item(k, O_ENGAGED) != 0.0),
                    "active": int(active), "saturated": int(sat), "torque_limited": int(o.item(k, O_TL) != 0.0),
                    "fault": int(o.item(k, O_FAULT) != 0.0), "reduction_active": int(o.item(k, O_RED) != 0.0)})
            cycle, phase = self._aux_sched[a]
            if tick % cycle == phase:
                name = f"{_AXES[a][0]}ServoAux"
                out[name] = proto.message(name).clip({
                    "headroom_up_a": o.item(k, O_UP_A), "headroom_down_a": o.item(k, O_DOWN_A),
                    "headroom_up_rad": o.item(k, O_UP_RAD), "headroom_down_rad": o.item(k, O_DOWN_RAD),
                    "i_max_a": o.item(k, O_I_MAX), "actuator_model": model_code})
        if tick % self._il_cycle == self._il_phase or il.event != Reason.NONE:
            out["InterlockStatus"] = {
                "state": int(il.state), "reason": int(il.last_reason), "armed_pitch": int(il.armed_pitch),
                "armed_roll": int(il.armed_roll), "fault_latched": int(il.fault_latched),
                "event_count": il.event_count % 256}
        if diag_due(tick, self.diag_every):
            diag = {"interlock_state": int(il.state), "cmd_age_ticks": il.cmd_age_ticks,
                    "e2e_errors": il.e2e_errors, "hands_off": int(il.hands_off)}
            for a, k in zip(self.axes, self._rows):
                _, short = _AXES[a]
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
                "final_state": State(self.il_out.state).name if self.il_out is not None else "DECLUTCHED"}
