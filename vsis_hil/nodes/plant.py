"""The plant node: the Citation II 6-DOF on the simulation bus.

Consumes the servos' achieved surface positions (FBW bus) and publishes the sensor frames at their
DBC rates, the surface loads (hinge moments) every tick and the mechanical controls' position (the
safety pilot holds the controls at trim). Sensor values outside a signal's DBC range are held at
the range end, as a real sensor saturates; the count is in the summary. The true state goes to the
log on ``/plant/truth``.
"""

from __future__ import annotations

import math
from typing import Mapping

from sim_plant.eom import ControlInputs
from sim_plant.params import PlantParams
from sim_plant.simulator import PlantSimulator
from sim_plant.trim import TrimResult
from vsis_hil.nodes.base import Inbox, NodeLogic

#: sensor frames and their Python signal names (the plant's reading names)
SENSOR_FRAMES: dict[str, tuple[str, ...]] = {
    "SensorRates": ("p_rad_s", "q_rad_s", "r_rad_s"),
    "SensorAngAccel": ("p_dot_rad_s2", "q_dot_rad_s2", "r_dot_rad_s2"),
    "SensorAttitude": ("phi_rad", "theta_rad", "psi_rad"),
    "SensorAirData": ("tas_m_s", "alpha_rad", "beta_rad"),
    "SensorAirData2": ("ias_m_s", "alt_m", "roc_m_s"),
    "SensorLoadFactor": ("nx_g", "ny_g", "nz_g"),
}
_TWO_PI = 2.0 * math.pi


def cycle_ticks(protocol, name: str, dt_s: float) -> int:
    return max(1, round((protocol.message(name).cycle_time_ms or 1) / (dt_s * 1000)))


class PlantNode(NodeLogic):
    """Node logic of the 6-DOF plant."""

    name = "plant"
    dbc_nodes = ("PLANT",)
    peers = ("CONTROLLER", "SERVO_ELEV")

    def __init__(self, params: PlantParams, trim: TrimResult, *, rudder_servo: bool = False,
                 truth_every_ticks: int = 10) -> None:
        self.params = params
        self.trim = trim
        self.rudder_servo = rudder_servo
        self.truth_every = truth_every_ticks
        self.consumes = {"ElevatorServoStatus": "fbw", "AileronServoStatus": "fbw"}
        if rudder_servo:
            self.consumes["RudderServoStatus"] = "fbw"

    def init(self, ctx) -> None:
        super().init(ctx)
        self.sim = PlantSimulator(self.params, self.trim, ctx.dt_s)
        self.cycles = {m: cycle_ticks(ctx.protocol, m, ctx.dt_s) for m in
                       (*SENSOR_FRAMES, "SurfaceLoads", "MechControls")}
        self.codecs = {m: ctx.protocol.message(m) for m in self.cycles}
        u = self.trim.inputs
        self.trim_u = u
        self.last = None
        self.clipped = 0

    def surfaces(self, inbox: Inbox) -> ControlInputs:
        u = self.trim_u
        el = inbox.get("ElevatorServoStatus")
        ai = inbox.get("AileronServoStatus")
        ru = inbox.get("RudderServoStatus")
        return ControlInputs(de_rad=el["surface_rad"] if el else u.de_rad,
                             da_rad=ai["surface_rad"] if ai else u.da_rad,
                             dr_rad=ru["surface_rad"] if ru else u.dr_rad,
                             tab_rad=u.tab_rad, throttle=u.throttle)

    def step(self, tick: int, inbox: Inbox) -> Mapping[str, Mapping[str, float]]:
        u = self.surfaces(inbox)
        o = self.sim.step(u)
        self.last = o
        sens = o.sensors
        out: dict[str, dict] = {}
        for m, names in SENSOR_FRAMES.items():
            if tick % self.cycles[m] == 0:
                vals = {n: sens[n] for n in names}
                if m == "SensorAttitude":
                    vals["psi_rad"] = vals["psi_rad"] % _TWO_PI
                out[m] = self._clip(m, vals)
        out["SurfaceLoads"] = self._clip("SurfaceLoads", {"he_nm": o.he_nm, "ha_nm": o.ha_nm, "hr_nm": o.hr_nm})
        if tick % self.cycles["MechControls"] == 0:
            t = self.trim_u
            out["MechControls"] = {"de_mech_rad": t.de_rad, "da_mech_rad": t.da_rad, "dr_mech_rad": t.dr_rad}
        if tick % self.truth_every == 0:
            truth = {k: float(v) for k, v in o.truth.items()}
            truth.update({"qbar_pa": o.qbar_pa, "mach": o.mach, "he_nm": o.he_nm, "ha_nm": o.ha_nm,
                          "hr_nm": o.hr_nm, "de_rad": u.de_rad, "da_rad": u.da_rad, "dr_rad": u.dr_rad})
            self.ctx.log("/plant/truth", truth)
        return out

    def _clip(self, name: str, values: dict) -> dict:
        out = self.codecs[name].clip(values)
        if out != values:
            self.clipped += sum(out[k] != values[k] for k in values)
        return out

    def finish(self) -> dict:
        return {"sensor_values_clipped": self.clipped}
