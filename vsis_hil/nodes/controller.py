"""The VSS controller node: the INDI control law at 1 kHz over the bus.

Consumes the plant's sensor frames (simulation bus), the stick, the servos' status and the
interlock status, and the experimenter's settings; sends ``SurfaceCmd`` every tick and a
``VssSettingAck`` for every setting frame. While the servos are not active the law tracks the
aircraft (reference states from the measured state, increments zero), so engagement is bumpless.
Commands are limited to the DBC range (the mechanical stops); the number of limited commands is in
the node's summary.

The tick runs on the law's array path: the inbox's values are written into one preallocated input
array (:data:`vsis_hil.control.law.INPUT_NAMES` order) and the compiled law steps in place; the only
objects made per tick are the outgoing message values, and the diagnostics dictionary when it is
logged.
"""

from __future__ import annotations

import math
from operator import itemgetter
from typing import Mapping

import numpy as np

from vsis_hil.control import law as law_mod
from vsis_hil.control.law import DIAG_NAMES, INPUT_NAMES, ControlLaw, LawInputs
from vsis_hil.control.params import ControlParams, TrimInfo
from vsis_hil.control.settings import FOREIGN_SETTINGS, SETTING_FIELDS, SettingStatus
from vsis_hil.errors import ProtocolError
from vsis_hil.nodes.base import Inbox, NodeLogic, diag_due
from vsis_hil.protocol.contract import Contract, default_contract
from vsis_hil.protocol.e2e import E2EState

_NODATA = E2EState.NODATA


def _or(v, default):
    """A record's value, or ``default`` where values delivered as a partial mapping left it out."""
    return default if v is None else v

#: the law's diagnostics the node logs on ``/diag/controller`` (beside its commands and inputs)
DIAG_KEYS = ("nu_p", "nu_q", "nu_r", "nu_h_p", "nu_h_q", "nu_h_r", "theta_ref_rad", "theta_dot_ref_rad_s",
              "phi_ref_rad", "phi_dot_ref_rad_s", "q_ref_rad_s", "p_ref_rad_s", "r_mod_rad_s", "u_req_q_rad",
              "u_req_p_rad_s", "qbar_pa", "mc_m_de", "mc_l_da", "de_req_rad", "da_req_rad", "de_ach_rad",
              "da_ach_rad", "du_e_rad", "du_a_rad", "engaged")
#: readings replaced by the trim until the air data has arrived
_TRIM_SLOTS = ((law_mod.X_TAS, "tas_m_s"), (law_mod.X_IAS, "tas_m_s"), (law_mod.X_ALT, "alt_m"),
               (law_mod.X_THETA, "theta_rad"), (law_mod.X_ALPHA, "alpha_rad"))
#: field, row of the law's diagnostics (the keys the law has)
DIAG_SLOTS = tuple((k, DIAG_NAMES.index(k)) for k in DIAG_KEYS if k in DIAG_NAMES)
#: the inputs the node logs beside them: field, the law's input row
DIAG_INPUTS = (("stick_pitch_deg", law_mod.X_STICK_PITCH), ("stick_roll_deg", law_mod.X_STICK_ROLL),
               ("servo_active", law_mod.X_SERVO_ACTIVE), ("sat_de", law_mod.X_SAT_DE), ("sat_da", law_mod.X_SAT_DA))


def sensor_messages(contract: Contract) -> tuple[str, ...]:
    """The plant's messages on the simulation bus that carry readings the law consumes
    (:data:`vsis_hil.control.law.SENSOR_NAMES`), in DBC order. Raises
    :class:`~vsis_hil.errors.ProtocolError` when a reading the law consumes is on none of them."""
    out, found = [], set()
    for m in contract.sends("PLANT", "sim"):
        fields = set(contract.message(m, "sim").fields) & set(law_mod.SENSOR_NAMES)
        if fields:
            out.append(m)
            found |= fields
    missing = [n for n in law_mod.SENSOR_NAMES if n not in found]
    if missing:
        raise ProtocolError(f"the control law reads {', '.join(missing)}, which no PLANT message of the DBC carries")
    return tuple(out)


class ControllerNode(NodeLogic):
    """Node logic of the VSS controller."""

    name = "controller"
    dbc_nodes = ("CONTROLLER",)
    peers = ("SERVO_ELEV", "PLANT")

    def __init__(self, params: ControlParams, trim_info: TrimInfo, *, rudder_servo: bool = False,
                 diag_every_ticks: int = 10) -> None:
        self.params = params
        self.trim_info = trim_info
        self.rudder_servo = rudder_servo
        self.diag_every = diag_every_ticks
        consumes = {m: "sim" for m in sensor_messages(default_contract())}
        consumes.update({"Stick": "fbw", "ElevatorServoStatus": "fbw", "AileronServoStatus": "fbw",
                         "InterlockStatus": "fbw", "VssSetting": "fbw"})
        if rudder_servo:
            consumes["RudderServoStatus"] = "fbw"
        self.consumes = consumes

    def init(self, ctx) -> None:
        super().init(ctx)
        self.law = ControlLaw(self.params, self.trim_info)
        # load (or compile) the law's kernel now, not at the first tick of a real-time loop: a
        # throwaway law at the trim takes the one step
        ti = self.trim_info
        ControlLaw(self.params, ti).step(LawInputs(tas_m_s=ti.tas_m_s, ias_m_s=ti.tas_m_s, alt_m=ti.alt_m,
                                                   theta_rad=ti.theta_rad, alpha_rad=ti.alpha_rad), ctx.dt_s)
        self.cmd_codec = ctx.protocol.message("SurfaceCmd")
        self.trim_defl = {"de_rad": self.trim_info.de_rad, "da_rad": self.trim_info.da_rad,
                          "dr_rad": self.trim_info.dr_rad}
        self.foreign_staged = False
        #: an ACTUATOR_MODEL of the open transaction was out of range: its COMMIT applies nothing
        self.foreign_rejected = False
        self.setting_answers: list[dict] = []
        self.limited = 0
        self.silent = False
        self.silent_ticks = 0
        # the law's inputs: a preallocated array, reset to the defaults of LawInputs every tick
        self._x_default = law_mod.inputs_array(LawInputs())
        self._x = self._x_default.copy()
        self._trim_x = tuple((i, float(getattr(self.trim_info, n))) for i, n in _TRIM_SLOTS)
        self._diag_sent = np.zeros(law_mod.N_DIAG)
        self._diag_valid = False
        # record positions of what the law reads: the tick indexes the inbox's records, no dicts
        proto = ctx.protocol
        contract = proto.contract
        slots = []
        sensors = sensor_messages(contract)
        unread = [m for m in sensors if m not in self.consumes]
        if unread:  # consumes (read before init, from the shipped DBC) must cover this protocol's
            raise ProtocolError(f"controller: sensor messages {', '.join(unread)} of this DBC are not in the "
                                f"shipped DBC the node subscribed from")
        for m in sensors:
            fields = proto.message(m).fields
            slots.append((m, tuple((j, INPUT_NAMES.index(n)) for j, n in enumerate(fields)
                                   if n in law_mod.SENSOR_NAMES)))
        self._sensor_slots = tuple(slots)
        # settings and answers: the law's names, the DBC's numbers
        setting_id, ack = contract.SettingId, contract.AckStatus
        contract.check_names("control law settings", (*SETTING_FIELDS, *FOREIGN_SETTINGS, "COMMIT"), setting_id)
        contract.check_names("control law answers", SettingStatus.__members__, ack)
        self._setting_names = {int(s): s.name for s in setting_id}
        self._ack = {s: int(ack[s.name]) for s in SettingStatus}
        self._actuator_model_id = int(setting_id["ACTUATOR_MODEL"])
        self._commit_id = int(setting_id["COMMIT"])
        st = proto.message("Stick").index
        self._ix_stick = (st["pitch_deg"], st["roll_deg"], st["hands_on"])
        status = proto.message("ElevatorServoStatus").index
        self._ix_status = (status["surface_rad"], status["active"], status["saturated"])
        for m in ("AileronServoStatus", "RudderServoStatus"):
            idx = proto.message(m).index
            if (idx["surface_rad"], idx["active"], idx["saturated"]) != self._ix_status:
                raise ValueError(f"{m}: the servo status layouts differ (the controller reads them alike)")
        self._has_rudder = "RudderServoStatus" in self.consumes
        # SurfaceCmd as a record: (de, da, dr) in the codec's field order, and back
        cmd_fields = ("de_cmd_rad", "da_cmd_rad", "dr_cmd_rad")
        if set(self.cmd_codec.fields) != set(cmd_fields):
            raise ValueError(f"SurfaceCmd: the controller sends {cmd_fields}, the DBC has {self.cmd_codec.fields}")
        self._cmd_order = itemgetter(*(cmd_fields.index(f) for f in self.cmd_codec.fields))
        self._ix_cmd = tuple(self.cmd_codec.index[f] for f in cmd_fields)

    @property
    def diag(self) -> dict:
        """The law's diagnostics of the last tick that sent a command (empty before the first)."""
        if not self._diag_valid:
            return {}
        d = law_mod.diagnostics_dict(self._diag_sent)
        d["settings_applied"] = self._applied_sent
        return d

    def _inputs_array(self, inbox: Inbox) -> np.ndarray:
        """The law's inputs from the inbox's records, written into the preallocated input array."""
        x = self._x
        x[:] = self._x_default
        record = inbox.record
        for m, slots in self._sensor_slots:
            v = record(m)
            if v is not None:
                for j, i in slots:
                    r = v[j]
                    if r is not None:  # (values delivered as a partial mapping)
                        x[i] = r
        if record("SensorAirData") is None:
            for i, value in self._trim_x:
                x[i] = value
        st = record("Stick")
        if st:
            i_p, i_r, i_h = self._ix_stick
            x[law_mod.X_STICK_PITCH] = _or(st[i_p], 0.0)
            x[law_mod.X_STICK_ROLL] = _or(st[i_r], 0.0)
            x[law_mod.X_HANDS_ON] = 1.0 if _or(st[i_h], 0) else 0.0
        el = record("ElevatorServoStatus")
        ai = record("AileronServoStatus")
        ru = record("RudderServoStatus") if self._has_rudder else None
        i_surf, i_act, i_sat = self._ix_status
        x[law_mod.X_DE] = el[i_surf] if el else self.trim_defl["de_rad"]
        x[law_mod.X_DA] = ai[i_surf] if ai else self.trim_defl["da_rad"]
        x[law_mod.X_DR] = ru[i_surf] if ru else self.trim_defl["dr_rad"]
        x[law_mod.X_SERVO_ACTIVE] = 1.0 if (el and ai and el[i_act] and ai[i_act]) else 0.0
        x[law_mod.X_SAT_DE] = 1.0 if (el and el[i_sat]) else 0.0
        x[law_mod.X_SAT_DA] = 1.0 if (ai and ai[i_sat]) else 0.0
        x[law_mod.X_SAT_DR] = 1.0 if (ru and ru[i_sat]) else 0.0
        return x

    def _settings(self, inbox: Inbox, out: dict) -> None:
        if inbox.errors.get("VssSetting"):
            out["VssSettingAck"] = {"setting_id": 0, "status": self._ack[SettingStatus.REJECTED_E2E], "sequence": 0}
        for s in inbox.events.get("VssSetting", ()):
            self._setting(s, out)

    def _setting(self, s: dict, out: dict) -> None:
        sid, seq = int(s["setting_id"]), int(s["sequence"])
        if sid == self._actuator_model_id:
            # the servos' setting: its value checked here, as the law checks its own, so that the
            # COMMIT answer (which the servos follow) decides the whole transaction
            v = float(s["value"])
            if v in (0.0, 1.0):
                self.foreign_staged = True
                status, reason = SettingStatus.STAGED, "actuator model (servo emulator)"
            else:
                self.foreign_rejected = True
                status, reason = SettingStatus.REJECTED_RANGE, f"actuator_model: expected 0 or 1, got {v:g}"
        elif sid == self._commit_id:
            if self.foreign_rejected:
                self.law.discard_staged()
                status, reason = SettingStatus.REJECTED_RANGE, "transaction not applied: actuator_model rejected"
            else:
                ans = self.law.commit()
                status, reason = ans.status, ans.reason
                if status == SettingStatus.REJECTED_STATE and self.foreign_staged:
                    status, reason = SettingStatus.APPLIED, "actuator model"
            self.foreign_staged = self.foreign_rejected = False
        else:
            ans = self.law.stage(self._setting_names.get(sid, sid), s["value"])
            status, reason = ans.status, ans.reason
        ev = {"setting_id": sid, "value": float(s["value"]), "status": status.name,
              "reason": reason, "sequence": seq}
        self.setting_answers.append(ev)
        self.ctx.event("setting", ev)
        # one acknowledgement frame per tick: the last answer of the tick (each is in the log), but
        # a COMMIT's answer is never displaced by a later setting's: the servos apply their part
        # of the transaction on it
        prev = out.get("VssSettingAck")
        commit = self._commit_id
        if prev is None or prev["setting_id"] != commit or sid == commit:
            out["VssSettingAck"] = {"setting_id": sid, "status": self._ack[status], "sequence": seq}

    def _sensors_lost(self, inbox: Inbox) -> bool:
        """The 1 kHz sensor frames timed out (after having arrived): the law flies blind."""
        for m in ("SensorRates", "SensorAngAccel"):
            chk = inbox.checker(m)
            if chk is not None and chk.state is not _NODATA and not chk.fresh:
                return True
        return False

    def step(self, tick: int, inbox: Inbox) -> Mapping[str, Mapping[str, float]]:
        out: dict[str, dict] = {}
        self._settings(inbox, out)
        x = self._inputs_array(inbox)
        de, da, dr = self.law.step_array(x, self.ctx.dt_s).tolist()[:3]
        # fail silent: without fresh sensors, or with a non-finite command, send no command at all;
        # the servos' stale-command watchdog then declutches them (IL-09)
        lost = self._sensors_lost(inbox)
        if lost or not (math.isfinite(de) and math.isfinite(da) and math.isfinite(dr)):
            if not self.silent:
                self.silent = True
                self.ctx.event("fail_silent", {"tick": tick, "reason": "sensors lost" if lost else "non-finite command"})
            self.silent_ticks += 1
            return out
        if self.silent:
            self.silent = False
            self.ctx.event("commands_resumed", {"tick": tick})
        values = self._cmd_order((de, da, dr))
        clipped = self.cmd_codec.clip_record(values)
        if clipped != values:
            self.limited += 1
        out["SurfaceCmd"] = clipped
        diag = self.law.diagnostics
        self._diag_sent[:] = diag
        self._applied_sent = self.law.settings_applied
        self._diag_valid = True
        if diag_due(tick, self.diag_every):
            d = {k: float(diag[i]) for k, i in DIAG_SLOTS}
            d.update({"de_cmd_rad": clipped[self._ix_cmd[0]], "da_cmd_rad": clipped[self._ix_cmd[1]],
                      "dr_cmd_rad": clipped[self._ix_cmd[2]]})
            for k, i in DIAG_INPUTS:
                d[k] = float(x[i])
            self.ctx.log("/diag/controller", d)
        return out

    def finish(self) -> dict:
        return {"commands_limited": self.limited, "fail_silent_ticks": self.silent_ticks,
                "settings": list(self.setting_answers),
                "final_settings": {k: getattr(self.law.settings, k) for k in
                                   ("cap", "zeta_q", "omega_p_rad_s", "zeta_p", "pch")}}
