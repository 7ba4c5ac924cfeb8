"""Everything a run derives from its configuration before the first tick.

The trim at the condition (with the elevator tab trimmed for zero hinge moment, or at another speed
for a mistrim), the controller's trim information with ``K_theta``/``T_theta2`` from the bare
aircraft's LOES, the pilot model's gains for the requested crossover frequencies, and the node
logics. Every node process of a distributed run builds the same world from the same configuration,
so the nodes agree without exchanging anything but frames.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from sim_plant.trim import TrimResult, mistrim, trim
from vsis_hil.config import NODE_NAMES, BenchConfig
from vsis_hil.control.design import trim_info_from_plant
from vsis_hil.control.law import design_coefficients
from vsis_hil.control.params import TrimInfo
from vsis_hil.nodes.base import NodeLogic
from vsis_hil.protocol import load_protocol
from vsis_hil.protocol.dbc import Protocol
from vsis_hil.stick import (PilotAxisDesign, PilotLoop, StickFeel, StickSource, bank_controlled_element,
                             design_axis, roc_controlled_element)



@dataclass
class World:
    cfg: BenchConfig
    protocol: Protocol
    trim: TrimResult
    trim_info: TrimInfo
    loes: Any
    pitch_gain: float
    roll_gain: float
    #: the pilot model designed for this world's controlled elements (pitch, roll)
    pilot_loops: tuple[PilotLoop, PilotLoop] | None = None
    #: node name -> ``factory(world, live_logic) -> NodeLogic``: what :func:`make_logics` runs in
    #: that node's place (a replay puts a recording where the plant is)
    node_overrides: dict[str, Any] = dataclasses.field(default_factory=dict)

    def pilot_designs(self) -> tuple[PilotAxisDesign, PilotAxisDesign]:
        """The pilot model as it flies this world (pitch, roll)."""
        if self.pilot_loops is not None:
            return self.pilot_loops[0].design, self.pilot_loops[1].design
        sp = self.cfg.scenario.stick
        return (PilotAxisDesign.fixed(sp.pitch, sp.pitch.gain if sp.pitch.gain is not None else self.pitch_gain),
                PilotAxisDesign.fixed(sp.roll, sp.roll.gain if sp.roll.gain is not None else self.roll_gain))

    def pilot_summary(self) -> dict | None:
        """The pilot's parameters and the margins it achieves, per axis (``bench --json``)."""
        if self.pilot_loops is None or self.cfg.scenario.stick.source != "pilot":
            return None
        st = self.cfg.control.stick
        out = {"output_unit": "N" if st.feel == "force" else st.unit}
        for axis, loop in zip(("pitch", "roll"), self.pilot_loops):
            out[axis] = loop.to_dict()
        return out

    @property
    def n_ticks(self) -> int:
        return int(round(self.cfg.scenario.duration_s / self.cfg.control.dt_s))

    def summary(self) -> dict:
        t = self.trim
        f = self.loes
        return {"alt_m": t.alt_m, "tas_m_s": t.tas_m_s, "ias_m_s": t.ias_m_s, "alpha_rad": t.alpha_rad,
                "theta_rad": t.theta_rad, "de_rad": t.de_rad, "tab_rad": t.tab_rad, "throttle": t.throttle,
                "he_nm": t.he_nm, "k_theta": self.trim_info.k_theta, "t_theta2_s": self.trim_info.t_theta2_s,
                "loes_omega_sp_rad_s": getattr(f, "omega_sp_rad_s", None), "loes_zeta_sp": getattr(f, "zeta_sp", None),
                "loes_tau_s": getattr(f, "tau_s", None), "loes_mismatch": getattr(f, "mismatch", None),
                "pilot_gain_pitch": self.pitch_gain, "pilot_gain_roll": self.roll_gain}


def trim_for(cfg: BenchConfig) -> TrimResult:
    c = cfg.condition
    if c.mistrim_ias_m_s:
        base = trim(cfg.plant, c.alt_m, tas_m_s=c.tas_m_s, ias_m_s=c.ias_m_s, roc_m_s=c.roc_m_s)
        return mistrim(cfg.plant, c.alt_m, tab_ias_m_s=base.ias_m_s, ias_m_s=base.ias_m_s + c.mistrim_ias_m_s,
                       roc_m_s=c.roc_m_s)
    return trim(cfg.plant, c.alt_m, tas_m_s=c.tas_m_s, ias_m_s=c.ias_m_s, roc_m_s=c.roc_m_s)


def pilot_loops(cfg: BenchConfig, trim_info: TrimInfo) -> tuple[PilotLoop, PilotLoop]:
    """The pilot model of each axis designed for what it controls (pitch: rate of climb through the
    pitch reference model, roll: bank angle through the roll model): equalisation and gain for the
    scenario's crossover frequencies (:func:`vsis_hil.stick.design_axis`)."""
    coeffs = design_coefficients(cfg.control, trim_info)
    st = coeffs.settings
    sp = cfg.scenario.stick
    pm, rm = coeffs.pitch, coeffs.roll
    # the pilot's output moves the stick along its feel (gradient per stick unit), the law reads
    # it back as the paper's stick input (pitch_scale, roll_scale per stick unit) before the
    # settings' stick gains: beyond the breakout the pilot sees this gain per unit of output
    feel_q, feel_p = stick_feels(cfg)
    kq = st.stick_gain_pitch * coeffs.pitch_scale / feel_q.gradient
    kp = st.stick_gain_roll * coeffs.roll_scale / feel_p.gradient

    def roc(w):
        return roc_controlled_element(w, stick_gain=kq, n1=pm.n1, n0=pm.n0, d1=pm.d1, d0=pm.d0,
                                      t_theta2_s=coeffs.t_theta2_s, tas_m_s=trim_info.tas_m_s,
                                      delay_s=st.stick_delay_s)

    def bank(w):
        return bank_controlled_element(w, stick_gain=kp, c1=rm.n0, d1=rm.d1, d2=rm.d0, delay_s=st.stick_delay_s)

    return design_axis(sp.pitch, roc), design_axis(sp.roll, bank)


def stick_feels(cfg: BenchConfig) -> tuple[StickFeel, StickFeel]:
    """The stick's force feel (pitch, roll) the pilot model pushes: the law's stick parameters."""
    return StickFeel.of(cfg.control.stick, "pitch"), StickFeel.of(cfg.control.stick, "roll")


def seeded(cfg: BenchConfig) -> BenchConfig:
    """``scenario.seed``, when given, seeds sensor noise, turbulence and the pilot's remnant."""
    seed = cfg.scenario.seed
    if seed is None:
        return cfg
    r = dataclasses.replace
    plant = r(cfg.plant, sensors=r(cfg.plant.sensors, seed=seed), turbulence=r(cfg.plant.turbulence, seed=seed + 1))
    scenario = r(cfg.scenario, stick=r(cfg.scenario.stick, seed=seed + 2))
    return r(cfg, plant=plant, scenario=scenario)


def build_world(cfg: BenchConfig, protocol: Protocol | None = None) -> World:
    protocol = protocol or load_protocol()
    cfg = seeded(cfg)
    tr = trim_for(cfg)
    info, fit = trim_info_from_plant(cfg.plant, tr, cfg.control.reference)
    loops = pilot_loops(cfg, info)
    return World(cfg=cfg, protocol=protocol, trim=tr, trim_info=info, loes=fit, pitch_gain=loops[0].design.gain,
                 roll_gain=loops[1].design.gain, pilot_loops=loops)


def make_logics(world: World, names=NODE_NAMES) -> dict[str, NodeLogic]:
    """The bench's node logics for ``world`` (only those in ``names``)."""
    from vsis_hil.nodes.capr import CaprPlantNode
    from vsis_hil.nodes.cockpit import ExperimenterNode, PanelNode, StickNode
    from vsis_hil.nodes.controller import ControllerNode
    from vsis_hil.nodes.plant import PlantNode
    from vsis_hil.nodes.servo import ServoNode

    cfg = world.cfg
    sc = cfg.scenario
    eng = sc.engage
    rudder = cfg.rudder_servo
    out: dict[str, NodeLogic] = {}
    for name in names:
        if name == "panel":
            out[name] = PanelNode(eng.sp_triggers_s, eng.release_s, eng.disconnect_s)
        elif name == "experimenter":
            out[name] = ExperimenterNode(eng.exp_triggers_s, [(c.t_s, c.setting, c.value) for c in sc.settings_changes])
        elif name == "stick":
            sp = dataclasses.replace(sc.stick, hands_off_window=(eng.hands_off_s, eng.hands_on_s))
            feel = stick_feels(cfg)
            src = StickSource(sp, cfg.control.dt_s, feel=feel, design=world.pilot_designs())
            out[name] = StickNode(src, sc.task, roc_offset_m_s=cfg.condition.roc_m_s)
        elif name == "controller":
            # the law allocates to a rudder only when a rudder servo is fitted (2-axis otherwise)
            control = dataclasses.replace(cfg.control, indi=dataclasses.replace(cfg.control.indi, rudder_servo=rudder))
            out[name] = ControllerNode(control, world.trim_info, rudder_servo=rudder,
                                       diag_every_ticks=cfg.logging.diag_every_ticks)
        elif name == "servo":
            u = world.trim.inputs
            out[name] = ServoNode(cfg.servo, cfg.interlock,
                                  trim_rad={"elevator": u.de_rad, "aileron": u.da_rad, "rudder": u.dr_rad},
                                  diag_every_ticks=cfg.logging.diag_every_ticks)
        elif name == "plant":
            out[name] = (CaprPlantNode(cfg.control, world.trim_info, world.trim,
                                       diag_every_ticks=cfg.logging.diag_every_ticks) if sc.model == "CAPR"
                         else PlantNode(cfg.plant, world.trim, rudder_servo=rudder,
                                        truth_every_ticks=cfg.logging.diag_every_ticks))
        else:
            raise ValueError(f"unknown node {name!r} (expected one of {', '.join(NODE_NAMES)})")
        factory = world.node_overrides.get(name)
        if factory is not None:
            out[name] = factory(world, out[name])
    return out

