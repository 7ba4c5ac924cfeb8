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
from operator import itemgetter
from typing import Mapping

from sim_plant.kernels import O_AIR, O_LOAD, O_SENS, O_TRUTH
from sim_plant.params import SENSOR_NAMES, PlantParams
from sim_plant.simulator import PlantSimulator
from sim_plant.trim import TrimResult
from vsis_hil.errors import ProtocolError
from vsis_hil.nodes.base import Inbox, NodeLogic, diag_due, send_schedule
from vsis_hil.protocol.contract import Contract

_TWO_PI = 2.0 * math.pi


def sensor_frames(contract: Contract) -> dict[str, tuple[str, ...]]:
    """The plant's sensor frames, read from the DBC: every message ``PLANT`` sends on the simulation
    bus whose signals are readings of the plant (:data:`sim_plant.params.SENSOR_NAMES`), with their
    Python signal names in the codec's order.

    Raises :class:`~vsis_hil.errors.ProtocolError` when a sensor frame has a signal the plant does not
    compute, or a reading of the plant is on no frame."""
    readings = set(SENSOR_NAMES)
    out: dict[str, tuple[str, ...]] = {}
    for m in contract.sends("PLANT", "sim"):
        fields = contract.message(m, "sim").fields
        if readings & set(fields):
            unknown = [f for f in fields if f not in readings]
            if unknown:
                raise ProtocolError(f"{m}: the plant computes no reading {', '.join(unknown)} "
                                    f"(its readings: {', '.join(SENSOR_NAMES)})")
            out[m] = fields
    sent = {f for fields in out.values() for f in fields}
    missing = [n for n in SENSOR_NAMES if n not in sent]
    if missing:
        raise ProtocolError(f"the plant's readings {', '.join(missing)} are on no PLANT message of the DBC")
    return out


def __getattr__(name: str):
    # SENSOR_FRAMES: the sensor frames of the shipped DBC, read when first asked for (importing
    # this module does not load the DBC)
    if name == "SENSOR_FRAMES":
        from vsis_hil.protocol.contract import default_contract

        frames = globals()["SENSOR_FRAMES"] = sensor_frames(default_contract())
        return frames
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
        self.sensor_frames = sensor_frames(ctx.protocol.contract)
        self.cycles = {m: send_schedule(ctx.protocol, m, ctx.dt_s) for m in
                       (*self.sensor_frames, "SurfaceLoads", "MechControls")}
        self.codecs = {m: ctx.protocol.message(m) for m in self.cycles}
        u = self.trim.inputs
        self.trim_u = u
        self.clipped = 0
        # the simulator's input and output arrays, read and written in place every tick
        self.u = self.sim.u
        self.u[:] = u.as_tuple()
        self.out = self.sim.out
        # per sensor frame: its schedule, a getter that takes its record (the codec's field order)
        # straight from the simulator's output list, its clip, and the heading's place in it
        frames = []
        for m in self.sensor_frames:
            codec = self.codecs[m]
            getter = itemgetter(*(O_SENS + SENSOR_NAMES.index(n) for n in codec.fields))
            if len(codec.fields) == 1:
                getter = (lambda g: lambda o: (g(o),))(getter)
            frames.append((m, self.cycles[m], getter, codec.clip_record, codec.index.get("psi_rad", -1)))
        self.frames = tuple(frames)
        loads = self.codecs["SurfaceLoads"]
        self._loads = (loads.clip_record, itemgetter(*(O_LOAD + ("he_nm", "ha_nm", "hr_nm").index(f)
                                                      for f in loads.fields)))
        mech = self.codecs["MechControls"]
        self.mech = {"de_mech_rad": u.de_rad, "da_mech_rad": u.da_rad, "dr_mech_rad": u.dr_rad}
        self._mech_rec = tuple(self.mech[f] for f in mech.fields)
        status = ctx.protocol.message("ElevatorServoStatus").index
        self._i_surface = status["surface_rad"]

    def step(self, tick: int, inbox: Inbox) -> Mapping[str, Mapping[str, float] | tuple]:
        t = self.trim_u
        record = inbox.record
        el = record("ElevatorServoStatus")
        ai = record("AileronServoStatus")
        ru = record("RudderServoStatus")
        i = self._i_surface
        de = el[i] if el else t.de_rad
        da = ai[i] if ai else t.da_rad
        dr = ru[i] if ru else t.dr_rad
        u = self.u
        u[0] = de
        u[1] = da
        u[2] = dr
        self.sim.step_into()
        o = self.out.tolist()
        out: dict[str, tuple] = {}
        for m, (cycle, phase), getter, clip, i_psi in self.frames:
            if tick % cycle == phase:
                rec = getter(o)
                if i_psi >= 0:
                    rec = rec[:i_psi] + (rec[i_psi] % _TWO_PI,) + rec[i_psi + 1:]
                out[m] = self._clip(clip, rec)
        clip, getter = self._loads
        out["SurfaceLoads"] = self._clip(clip, getter(o))
        cycle, phase = self.cycles["MechControls"]
        if tick % cycle == phase:
            out["MechControls"] = self._mech_rec
        if diag_due(tick, self.truth_every):
            he, ha, hr = o[O_LOAD], o[O_LOAD + 1], o[O_LOAD + 2]
            truth = dict(zip(SENSOR_NAMES, o[O_TRUTH:O_TRUTH + len(SENSOR_NAMES)]))
            truth.update({"qbar_pa": o[O_AIR], "mach": o[O_AIR + 1], "he_nm": he, "ha_nm": ha,
                          "hr_nm": hr, "de_rad": de, "da_rad": da, "dr_rad": dr})
            self.ctx.log("/plant/truth", truth)
        return out

    def _clip(self, clip, rec: tuple) -> tuple:
        out = clip(rec)
        if out != rec:
            self.clipped += sum(a != b for a, b in zip(out, rec))
        return out

    def finish(self) -> dict:
        return {"sensor_values_clipped": self.clipped}
