"""The plant node: the Citation II 6-DOF on the simulation bus.

Consumes the servos' achieved surface positions (FBW bus) and publishes the sensor frames at their
DBC rates, the surface loads (hinge moments) every tick and the mechanical controls' position (the
safety pilot holds the controls at trim). Sensor values outside a signal's DBC range are held at
the range end, as a real sensor saturates; the count is in the summary. The true state goes to the
log on ``/plant/truth``. Each tick writes the surfaces into the simulator's input array and reads
its output array (:meth:`~sim_plant.simulator.PlantSimulator.step_into`): the only objects built
are the outgoing message values.
"""

from __future__ import annotations

import math
from typing import Mapping

from sim_plant.kernels import O_AIR, O_LOAD, O_SENS, O_TRUTH
from sim_plant.params import SENSOR_NAMES, PlantParams
from sim_plant.simulator import PlantSimulator
from sim_plant.trim import TrimResult
from vsis_hil.nodes.base import Inbox, NodeLogic, diag_due, send_schedule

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
        # a throwaway simulator takes the kernels' load (or first compile) now, not the first tick
        # of a real-time loop, which would otherwise stall for seconds
        PlantSimulator(self.params, self.trim, ctx.dt_s).step_into()
        self.sim = PlantSimulator(self.params, self.trim, ctx.dt_s)
        self.cycles = {m: send_schedule(ctx.protocol, m, ctx.dt_s) for m in
                       (*SENSOR_FRAMES, "SurfaceLoads", "MechControls")}
        self.codecs = {m: ctx.protocol.message(m) for m in self.cycles}
        u = self.trim.inputs
        self.trim_u = u
        self.clipped = 0
        # the simulator's input and output arrays, read and written in place every tick
        self.u = self.sim.u
        self.u[:] = u.as_tuple()
        self.out = self.sim.out
        self.frames = tuple((m, self.cycles[m], tuple((n, O_SENS + SENSOR_NAMES.index(n)) for n in names))
                            for m, names in SENSOR_FRAMES.items())
        self.mech = {"de_mech_rad": u.de_rad, "da_mech_rad": u.da_rad, "dr_mech_rad": u.dr_rad}

    def step(self, tick: int, inbox: Inbox) -> Mapping[str, Mapping[str, float]]:
        t = self.trim_u
        el = inbox.get("ElevatorServoStatus")
        ai = inbox.get("AileronServoStatus")
        ru = inbox.get("RudderServoStatus")
        de = el["surface_rad"] if el else t.de_rad
        da = ai["surface_rad"] if ai else t.da_rad
        dr = ru["surface_rad"] if ru else t.dr_rad
        u = self.u
        u[0] = de
        u[1] = da
        u[2] = dr
        self.sim.step_into()
        o = self.out.tolist()
        out: dict[str, dict] = {}
        for m, (cycle, phase), names in self.frames:
            if tick % cycle == phase:
                vals = {n: o[i] for n, i in names}
                if m == "SensorAttitude":
                    vals["psi_rad"] = vals["psi_rad"] % _TWO_PI
                out[m] = self._clip(m, vals)
        he, ha, hr = o[O_LOAD], o[O_LOAD + 1], o[O_LOAD + 2]
        out["SurfaceLoads"] = self._clip("SurfaceLoads", {"he_nm": he, "ha_nm": ha, "hr_nm": hr})
        cycle, phase = self.cycles["MechControls"]
        if tick % cycle == phase:
            out["MechControls"] = dict(self.mech)
        if diag_due(tick, self.truth_every):
            truth = dict(zip(SENSOR_NAMES, o[O_TRUTH:O_TRUTH + len(SENSOR_NAMES)]))
            truth.update({"qbar_pa": o[O_AIR], "mach": o[O_AIR + 1], "he_nm": he, "ha_nm": ha,
                          "hr_nm": hr, "de_rad": de, "da_rad": da, "dr_rad": dr})
            self.ctx.log("/plant/truth", truth)
        return out

    def _clip(self, name: str, values: dict) -> dict:
        out = self.codecs[name].clip(values)
        if out != values:
            self.clipped += sum(out[k] != values[k] for k in values)
        return out

    def finish(self) -> dict:
        return {"sensor_values_clipped": self.clipped}
