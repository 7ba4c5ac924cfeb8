"""Offline closed loop for the control-law tests: plant + ideal actuators + ControlLaw at 1 kHz.

The plant is :class:`sim_plant.simulator.PlantSimulator` (non-linear 6-DOF, sensors with their
default noise). The actuators are ideal: unlimited and instantaneous, so the surface the servo
reports at a tick is the command of the previous tick. Per tick::

    out = plant.step(u)                 # readings at t_k with u applied, state to t_k+1
    cmd = law.step(readings, u, ...)    # next command from the readings at t_k
    u = cmd                             # applied from the next tick on

so the law sees its own command one tick later, as on the bench (one sample of compute delay).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from sim_plant.params import PlantParams
from sim_plant.simulator import PlantSimulator
from sim_plant.trim import TrimResult, trim
from vsis_hil.control.design import trim_info_from_plant
from vsis_hil.control.law import ControlLaw, LawInputs
from vsis_hil.control.params import ControlParams, TrimInfo
from vsis_hil.loes import PitchLoes

DT = 1e-3
#: the paper's 12 experiment conditions (CAP, zeta_q)
CONDITIONS = [(cap, z) for cap in (0.9, 0.45, 0.25) for z in (0.15, 0.25, 0.5, 1.0)]

StickFn = Callable[[float], tuple[float, float]]


def doublet(t: float, start_s: float = 1.0, width_s: float = 1.0, amp: float = 10.0) -> float:
    if start_s <= t < start_s + width_s:
        return amp
    if start_s + width_s <= t < start_s + 2 * width_s:
        return -amp
    return 0.0


def pulse(t: float, start_s: float, width_s: float, amp: float) -> float:
    return amp if start_s <= t < start_s + width_s else 0.0


def nrmse(actual: np.ndarray, ref: np.ndarray) -> float:
    """RMS error normalised by the reference's peak-to-peak range (the usual NRMSE)."""
    return float(np.sqrt(np.mean((actual - ref) ** 2)) / (ref.max() - ref.min()))


def rms_ratio(actual: np.ndarray, ref: np.ndarray) -> float:
    """RMS error over the reference's RMS (the stricter relative error, reported alongside)."""
    return float(np.sqrt(np.mean((actual - ref) ** 2)) / np.sqrt(np.mean(ref ** 2)))


@dataclass
class Condition:
    plant_params: PlantParams
    trim: TrimResult
    trim_info: TrimInfo
    loes: PitchLoes


def make_condition(alt_m: float = 4000.0, tas_m_s: float = 110.0, plant_params: PlantParams | None = None) -> Condition:
    pp = plant_params or PlantParams()
    tr = trim(pp, alt_m, tas_m_s=tas_m_s)
    info, fit = trim_info_from_plant(pp, tr)
    return Condition(pp, tr, info, fit)


def measured(out, u: tuple[float, float, float, float, float], **others) -> LawInputs:
    return LawInputs.from_readings(out.sensors, de_rad=u[0], da_rad=u[1], dr_rad=u[2], **others)


RECORD = ("t", "q", "theta", "phi", "phi_dot", "theta_dot", "p", "r", "beta", "de", "da", "dr",
          "de_applied",
          "theta_dot_ref", "theta_ref", "phi_dot_ref", "phi_ref", "nu_h_q", "nu_h_p", "engaged")


def run(cond: Condition, law: ControlLaw, stick: StickFn, duration_s: float,
        active: Callable[[float], bool] = lambda t: True,
        on_tick: Callable[[int, float, ControlLaw], None] | None = None,
        manual: Callable[[float], tuple[float, float, float]] | None = None,
        authority_rad: tuple[float, float, float] | None = None) -> dict[str, np.ndarray]:
    """Fly ``duration_s`` from trim; returns true motion, commands and reference signals per tick.

    ``stick(t) -> (pitch_deg, roll_deg)``; ``active(t)`` is the servos' active flag; ``on_tick``
    is called before each law step (e.g. to commit a setting at a given tick). While the servos are
    not active the surfaces stay where they are, or follow ``manual(t) -> (de, da, dr)`` increments
    from trim (the safety pilot flying). ``authority_rad`` limits each surface to trim +- that much
    (a position-saturating actuator that raises its saturation flag while clamped).
    """
    sim = PlantSimulator(cond.plant_params, cond.trim, DT)
    u = list(cond.trim.inputs.as_tuple())
    n = int(round(duration_s / DT))
    log = {k: np.zeros(n) for k in RECORD}
    out = sim.step(u)
    law.reset(measured(out, u))
    trim_u = cond.trim.inputs.as_tuple()
    sat = [False, False, False]
    for k in range(n):
        t = k * DT
        tr = out.truth
        sp, sr = stick(t)
        if on_tick is not None:
            on_tick(k, t, law)
        cmd, d = law.step(measured(out, u, stick_pitch=sp, stick_roll=sr, hands_on=True,
                                   servo_active=active(t), sat_de=sat[0], sat_da=sat[1], sat_dr=sat[2]), DT)
        sphi, cphi = math.sin(tr["phi_rad"]), math.cos(tr["phi_rad"])
        ttheta = math.tan(tr["theta_rad"])
        log["t"][k] = t
        log["q"][k] = tr["q_rad_s"]
        log["p"][k] = tr["p_rad_s"]
        log["r"][k] = tr["r_rad_s"]
        log["theta"][k] = tr["theta_rad"]
        log["phi"][k] = tr["phi_rad"]
        log["phi_dot"][k] = tr["p_rad_s"] + (tr["q_rad_s"] * sphi + tr["r_rad_s"] * cphi) * ttheta
        log["theta_dot"][k] = tr["q_rad_s"] * cphi - tr["r_rad_s"] * sphi
        log["beta"][k] = tr["beta_rad"]
        log["de"][k], log["da"][k], log["dr"][k] = cmd.de_cmd_rad, cmd.da_cmd_rad, cmd.dr_cmd_rad
        log["theta_dot_ref"][k] = d["theta_dot_ref_rad_s"]
        log["theta_ref"][k] = d["theta_ref_rad"]
        log["phi_dot_ref"][k] = d["phi_dot_ref_rad_s"]
        log["phi_ref"][k] = d["phi_ref_rad"]
        log["nu_h_q"][k] = d["nu_h_q"]
        log["nu_h_p"][k] = d["nu_h_p"]
        log["engaged"][k] = d["engaged"]
        if d["engaged"]:
            u[0], u[1], u[2] = cmd.de_cmd_rad, cmd.da_cmd_rad, cmd.dr_cmd_rad
            if authority_rad is not None:
                for i in range(3):
                    lo, hi = trim_u[i] - authority_rad[i], trim_u[i] + authority_rad[i]
                    sat[i] = not lo <= u[i] <= hi
                    u[i] = min(max(u[i], lo), hi)
        elif manual is not None:
            m = manual(t)
            u[0], u[1], u[2] = (cond.trim.inputs.de_rad + m[0], cond.trim.inputs.da_rad + m[1],
                                cond.trim.inputs.dr_rad + m[2])
        log["de_applied"][k] = u[0]
        out = sim.step(u)
    return log


#: the actuators here are instantaneous: PCH's actuator model is then the previous command itself
IDEAL_ACTUATOR_MODEL = {"pch_actuator_tau_s": 0.0, "pch_delay_s": 0.0}


def law_for(cond: Condition, params: ControlParams | None = None, **settings) -> ControlLaw:
    params = params or ControlParams()
    # the scenarios give the stick as fractions of full travel (feel: travel); the force stick's
    # reading of a deflection has its own tests (test_control_law)
    params = replace(params, indi=replace(params.indi, **IDEAL_ACTUATOR_MODEL),
                     stick=replace(params.stick, feel="travel"))
    if settings:
        params = replace(params, settings=replace(params.settings, **settings))
    return ControlLaw(params, cond.trim_info)


__all__ = ["CONDITIONS", "DT", "Condition", "doublet", "pulse", "nrmse", "rms_ratio", "make_condition",
           "run", "law_for", "measured"]
