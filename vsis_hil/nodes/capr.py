"""The CAPR plant node: the reference model alone drives the motion the pilot sees.

In place of the 6-DOF (:class:`~vsis_hil.nodes.plant.PlantNode`) when the scenario's model is
``CAPR`` (paper section IV, DESIGN 1.3): the same sensor frames, computed from the CAP and roll
reference models instead of the aircraft's response to the servos.
"""

from __future__ import annotations

import math

from sim_plant.trim import TrimResult
from vsis_hil.control.capr import CaprModel
from vsis_hil.control.params import TrimInfo
from vsis_hil.nodes.base import Inbox, NodeLogic, diag_due, send_schedule
from vsis_hil.nodes.plant import sensor_frames

__all__ = ["CaprPlantNode"]


class CaprPlantNode(NodeLogic):
    """CAPR: the reference model alone drives the motion the pilot sees (paper section IV).

    Replaces the 6-DOF: the stick goes through the same stick shaping and reference models as the
    law (:class:`~vsis_hil.control.capr.CaprModel`); the pitch attitude is the reference's, the flight
    path follows it with the lag ``T_theta2`` (``gamma_dot = (theta - alpha_trim - gamma)/T_theta2``),
    and rate of climb is ``V sin(gamma)``. Settings frames reach it as they reach the controller.
    """

    name = "plant"
    dbc_nodes = ("PLANT",)
    peers = ("CONTROLLER", "SERVO_ELEV")

    def __init__(self, control, trim_info: TrimInfo, trim: TrimResult, *, diag_every_ticks: int = 10) -> None:
        self.control = control
        self.trim_info = trim_info
        self.trim = trim
        self.diag_every = diag_every_ticks
        self.consumes = {"Stick": "fbw", "VssSetting": "fbw"}

    def init(self, ctx) -> None:
        super().init(ctx)
        tr = self.trim
        self.model = CaprModel(self.control, self.trim_info)
        self.model.reset(theta_rad=tr.theta_rad)
        self.frames = sensor_frames(ctx.protocol.contract)
        self.cycles = {m: send_schedule(ctx.protocol, m, ctx.dt_s) for m in (*self.frames, "SurfaceLoads", "MechControls")}
        setting_id = ctx.protocol.contract.SettingId
        self._setting_names = {int(s): s.name for s in setting_id}
        self._commit_id, self._actuator_model_id = int(setting_id["COMMIT"]), int(setting_id["ACTUATOR_MODEL"])
        self.gamma = tr.gamma_rad
        self.alpha = tr.alpha_rad
        self.alt = tr.alt_m
        self.t2 = self.trim_info.t_theta2_s

    def step(self, tick: int, inbox: Inbox):
        tr = self.trim
        for s in inbox.events.get("VssSetting", ()):
            sid = int(s["setting_id"])
            if sid == self._commit_id:
                self.model.commit()
            elif sid != self._actuator_model_id:  # the servos' setting
                self.model.stage(self._setting_names.get(sid, sid), s["value"])
        st = inbox.get("Stick") or {}
        o = self.model.step(float(st.get("pitch_deg", 0.0)), float(st.get("roll_deg", 0.0)),
                            bool(st.get("hands_on", 0)))
        dt = self.ctx.dt_s
        v = tr.tas_m_s
        theta = o.theta_rad
        self.gamma += dt * ((theta - self.alpha) - self.gamma) / self.t2
        roc = v * math.sin(self.gamma)
        self.alt += roc * dt
        vals = {"p_rad_s": o.phi_dot_rad_s, "q_rad_s": o.theta_dot_rad_s, "r_rad_s": 0.0,
                "p_dot_rad_s2": o.phi_ddot_rad_s2, "q_dot_rad_s2": o.theta_ddot_rad_s2, "r_dot_rad_s2": 0.0,
                "phi_rad": o.phi_rad, "theta_rad": theta, "psi_rad": 0.0,
                "tas_m_s": v, "alpha_rad": self.alpha, "beta_rad": 0.0,
                "ias_m_s": tr.ias_m_s, "alt_m": self.alt, "roc_m_s": roc,
                "nx_g": 0.0, "ny_g": 0.0, "nz_g": 1.0 + v * (o.theta_dot_rad_s) / 9.80665}
        out = {}
        for m, names in self.frames.items():
            cycle, phase = self.cycles[m]
            if tick % cycle == phase:
                out[m] = self.ctx.protocol.message(m).clip({n: vals[n] for n in names})
        out["SurfaceLoads"] = {"he_nm": 0.0, "ha_nm": 0.0, "hr_nm": 0.0}
        cycle, phase = self.cycles["MechControls"]
        if tick % cycle == phase:
            u = tr.inputs
            out["MechControls"] = {"de_mech_rad": u.de_rad, "da_mech_rad": u.da_rad, "dr_mech_rad": u.dr_rad}
        if diag_due(tick, self.diag_every):
            self.ctx.log("/plant/truth", {**vals, "qbar_pa": tr.qbar_pa, "he_nm": 0.0, "ha_nm": 0.0,
                                          "hr_nm": 0.0, "de_rad": tr.de_rad, "da_rad": 0.0, "dr_rad": 0.0})
        return out
