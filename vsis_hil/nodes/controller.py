"""The VSS controller node: the INDI control law at 1 kHz over the bus.

Consumes the plant's sensor frames (simulation bus), the stick, the servos' status and the
interlock status, and the experimenter's settings; sends ``SurfaceCmd`` every tick and a
``VssSettingAck`` for every setting frame. While the servos are not active the law tracks the
aircraft (reference states from the measured state, increments zero), so engagement is bumpless.
Commands are limited to the DBC range (the mechanical stops); the number of limited commands is in
the node's summary.
"""

from __future__ import annotations

import math
from typing import Mapping

from vsis_hil.control.law import ControlLaw, LawInputs
from vsis_hil.control.params import ControlParams, TrimInfo
from vsis_hil.control.settings import SettingStatus
from vsis_hil.nodes.base import Inbox, NodeLogic
from vsis_hil.protocol.names import SETTING_IDS

_SENSOR_MESSAGES = ("SensorRates", "SensorAngAccel", "SensorAttitude", "SensorAirData", "SensorAirData2",
                    "SensorLoadFactor")
_DIAG_KEYS = ("nu_p", "nu_q", "nu_r", "nu_h_p", "nu_h_q", "nu_h_r", "theta_ref_rad", "theta_dot_ref_rad_s",
              "phi_ref_rad", "phi_dot_ref_rad_s", "q_ref_rad_s", "p_ref_rad_s", "r_mod_rad_s", "u_req_q_rad",
              "u_req_p_rad_s", "qbar_pa", "mc_m_de", "mc_l_da", "de_req_rad", "da_req_rad", "de_ach_rad",
              "da_ach_rad", "du_e_rad", "du_a_rad", "engaged")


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
        consumes = {m: "sim" for m in _SENSOR_MESSAGES}
        consumes.update({"Stick": "fbw", "ElevatorServoStatus": "fbw", "AileronServoStatus": "fbw",
                         "InterlockStatus": "fbw", "VssSetting": "fbw"})
        if rudder_servo:
            consumes["RudderServoStatus"] = "fbw"
        self.consumes = consumes

    def init(self, ctx) -> None:
        super().init(ctx)
        self.law = ControlLaw(self.params, self.trim_info)
        self.cmd_codec = ctx.protocol.message("SurfaceCmd")
        self.trim_defl = {"de_rad": self.trim_info.de_rad, "da_rad": self.trim_info.da_rad,
                          "dr_rad": self.trim_info.dr_rad}
        self.foreign_staged = False
        self.setting_answers: list[dict] = []
        self.limited = 0
        self.silent = False
        self.silent_ticks = 0
        self.diag: dict = {}

    def _inputs(self, inbox: Inbox) -> LawInputs:
        values: dict = {}
        for m in _SENSOR_MESSAGES:
            v = inbox.get(m)
            if v is not None:
                values.update(v)
        if "tas_m_s" not in values:
            values["tas_m_s"] = self.trim_info.tas_m_s
            values["ias_m_s"] = self.trim_info.tas_m_s
            values["alt_m"] = self.trim_info.alt_m
            values["theta_rad"] = self.trim_info.theta_rad
            values["alpha_rad"] = self.trim_info.alpha_rad
        st = inbox.get("Stick") or {}
        el = inbox.get("ElevatorServoStatus")
        ai = inbox.get("AileronServoStatus")
        ru = inbox.get("RudderServoStatus")
        de = el["surface_rad"] if el else self.trim_defl["de_rad"]
        da = ai["surface_rad"] if ai else self.trim_defl["da_rad"]
        dr = ru["surface_rad"] if ru else self.trim_defl["dr_rad"]
        active = bool(el and ai and el["active"] and ai["active"])
        return LawInputs.from_readings(
            values, stick_pitch=float(st.get("pitch_deg", 0.0)), stick_roll=float(st.get("roll_deg", 0.0)),
            hands_on=bool(st.get("hands_on", 0)), de_rad=de, da_rad=da, dr_rad=dr, servo_active=active,
            sat_de=bool(el and el["saturated"]), sat_da=bool(ai and ai["saturated"]),
            sat_dr=bool(ru and ru["saturated"]))

    def _settings(self, inbox: Inbox, out: dict) -> None:
        if inbox.errors.get("VssSetting"):
            out["VssSettingAck"] = {"setting_id": 0, "status": int(SettingStatus.REJECTED_E2E), "sequence": 0}
        for s in inbox.events.get("VssSetting", ()):
            self._setting(s, out)

    def _setting(self, s: dict, out: dict) -> None:
        sid, seq = int(s["setting_id"]), int(s["sequence"])
        if sid == SETTING_IDS["ACTUATOR_MODEL"]:
            self.foreign_staged = True  # the servos' setting: acknowledged, applied by the servos
            status, reason = SettingStatus.STAGED, "actuator model (servo emulator)"
        elif sid == SETTING_IDS["COMMIT"]:
            ans = self.law.commit()
            status, reason = ans.status, ans.reason
            if status == SettingStatus.REJECTED_STATE and self.foreign_staged:
                status, reason = SettingStatus.APPLIED, "actuator model"
            self.foreign_staged = False
        else:
            ans = self.law.stage(sid, s["value"])
            status, reason = ans.status, ans.reason
        ev = {"setting_id": sid, "value": float(s["value"]), "status": SettingStatus(status).name,
              "reason": reason, "sequence": seq}
        self.setting_answers.append(ev)
        self.ctx.event("setting", ev)
        # one acknowledgement frame per tick: the last answer of the tick (each is in the log)
        out["VssSettingAck"] = {"setting_id": sid, "status": int(status), "sequence": seq}

    def _sensors_lost(self, inbox: Inbox) -> bool:
        """The 1 kHz sensor frames timed out (after having arrived): the law flies blind."""
        for m in ("SensorRates", "SensorAngAccel"):
            chk = inbox.checker(m)
            if chk is not None and chk.state.name != "NODATA" and not chk.fresh:
                return True
        return False

    def step(self, tick: int, inbox: Inbox) -> Mapping[str, Mapping[str, float]]:
        out: dict[str, dict] = {}
        self._settings(inbox, out)
        x = self._inputs(inbox)
        cmd, diag = self.law.step(x, self.ctx.dt_s)
        values = {"de_cmd_rad": cmd.de_cmd_rad, "da_cmd_rad": cmd.da_cmd_rad, "dr_cmd_rad": cmd.dr_cmd_rad}
        # fail silent: without fresh sensors, or with a non-finite command, send no command at all;
        # the servos' stale-command watchdog then declutches them (IL-09)
        lost = self._sensors_lost(inbox)
        if lost or not all(math.isfinite(v) for v in values.values()):
            if not self.silent:
                self.silent = True
                self.ctx.event("fail_silent", {"tick": tick, "reason": "sensors lost" if lost else "non-finite command"})
            self.silent_ticks += 1
            return out
        if self.silent:
            self.silent = False
            self.ctx.event("commands_resumed", {"tick": tick})
        clipped = self.cmd_codec.clip(values)
        if clipped != values:
            self.limited += 1
        out["SurfaceCmd"] = clipped
        self.diag = diag
        if tick % self.diag_every == 0:
            d = {k: float(diag[k]) for k in _DIAG_KEYS if k in diag}
            d.update({"de_cmd_rad": clipped["de_cmd_rad"], "da_cmd_rad": clipped["da_cmd_rad"],
                      "dr_cmd_rad": clipped["dr_cmd_rad"], "stick_pitch_deg": x.stick_pitch,
                      "stick_roll_deg": x.stick_roll, "servo_active": float(x.servo_active),
                      "sat_de": float(x.sat_de), "sat_da": float(x.sat_da)})
            self.ctx.log("/diag/controller", d)
        return out

    def finish(self) -> dict:
        return {"commands_limited": self.limited, "fail_silent_ticks": self.silent_ticks,
                "settings": list(self.setting_answers),
                "final_settings": {k: getattr(self.law.settings, k) for k in
                                   ("cap", "zeta_q", "omega_p_rad_s", "zeta_p", "pch")}}
