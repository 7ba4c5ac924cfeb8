"""``vsis-hil control design``: what the control law is built from at a flight condition.

Trims the plant, fits the bare aircraft's pitch-rate LOES (the CAP model's K_theta and T_theta2),
and prints it with the controller model's effectiveness and inverse at the trim dynamic pressure
and the reference-model coefficients of the requested conditions (default: the paper's 12).
"""

from __future__ import annotations

import argparse
import math

from vsis_hil.cli.common import CommandResult, add_json_flag, table

_DEG = 180.0 / math.pi

EPILOG = """examples:
  vsis-hil control design --alt-m 4000 --tas 110
  vsis-hil control design --alt-m 3962 --ias 90 --cap 0.45 --zeta-q 0.25 --json
"""


def register_cli(subparsers) -> None:
    control = subparsers.add_parser("control", help="the INDI control law: design figures",
                                    description="The VSS control law's design at a flight condition.")
    sub = control.add_subparsers(dest="control_command", metavar="CONTROL_COMMAND")
    p = sub.add_parser("design", help="bare-aircraft LOES, INDI effectiveness and reference models at a trim",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--alt-m", type=float, default=4000.0, help="altitude [m] (default 4000)")
    speed = p.add_mutually_exclusive_group()
    speed.add_argument("--tas", type=float, metavar="M_S", help="true airspeed [m/s] (default 110)")
    speed.add_argument("--ias", type=float, metavar="M_S", help="indicated airspeed [m/s]")
    p.add_argument("--mass-kg", type=float, default=None, help="plant and controller-model mass [kg] (default 6000)")
    p.add_argument("--cap", type=float, nargs="+", default=None, help="CAP values (default 0.9 0.45 0.25)")
    p.add_argument("--zeta-q", type=float, nargs="+", default=None,
                   help="pitch damping values (default 0.15 0.25 0.5 1.0)")
    add_json_flag(p)
    p.set_defaults(func=cmd_design)


def cmd_design(args) -> CommandResult:
    from dataclasses import replace

    from sim_plant.params import PlantParams
    from sim_plant.trim import trim

    from vsis_hil.control.design import trim_info_from_plant
    from vsis_hil.control.model import AircraftModel
    from vsis_hil.control.params import AircraftModelParams, VssSettings
    from vsis_hil.control.reference import cap_coefficients
    from vsis_hil.control.settings import SettingsBuffer
    from vsis_hil.errors import ConfigError

    import numpy as np

    pp = PlantParams()
    model_params = AircraftModelParams()
    if args.mass_kg is not None:
        if not args.mass_kg > 0:
            raise ConfigError("--mass-kg", f"expected > 0, got {args.mass_kg!r}")
        pp = replace(pp, aircraft=replace(pp.aircraft, mass_kg=args.mass_kg))
        model_params = replace(model_params, mass_kg=args.mass_kg)
    tas = args.tas if (args.tas is not None or args.ias is not None) else 110.0
    tr = trim(pp, args.alt_m, tas_m_s=tas if args.ias is None else None, ias_m_s=args.ias)
    info, fit = trim_info_from_plant(pp, tr)
    model = AircraftModel.from_params(model_params)
    b = model.effectiveness(tr.qbar_pa)
    g = np.linalg.inv(b)

    caps = args.cap or [0.9, 0.45, 0.25]
    zetas = args.zeta_q or [0.15, 0.25, 0.5, 1.0]
    check = SettingsBuffer(VssSettings())
    for name, values in (("CAP", caps), ("ZETA_Q", zetas)):
        for v in values:
            answer = check.stage(name, v)
            if not answer.ok:
                raise ConfigError(f"--{name.lower().replace('_', '-')}", answer.reason.split(": ", 1)[-1])
    conditions = []
    for cap in caps:
        for z in zetas:
            a1, a2, b1, b2 = cap_coefficients(cap, z, info.k_theta, info.t_theta2_s, tr.tas_m_s)
            conditions.append({"cap": cap, "zeta_q": z, "a1": a1, "a2": a2, "b1": b1, "b2": b2,
                               "omega_sp_rad_s": math.sqrt(b2), "steady_rate_per_input": a2 / b2})
    data = {
        "condition": {"alt_m": tr.alt_m, "tas_m_s": tr.tas_m_s, "ias_m_s": tr.ias_m_s, "qbar_pa": tr.qbar_pa,
                      "mass_kg": pp.aircraft.mass_kg},
        "bare_pitch_loes": fit.as_dict() | {"cap": fit.cap(tr.tas_m_s)},
        "effectiveness_B": b.tolist(),
        "inverse_Mc_inv_J": g.tolist(),
        "reference_models": conditions,
    }
    lines = [
        f"condition: {tr.alt_m:.0f} m, TAS {tr.tas_m_s:.1f} m/s, IAS {tr.ias_m_s:.1f} m/s, "
        f"qbar {tr.qbar_pa:.0f} Pa, mass {pp.aircraft.mass_kg:.0f} kg",
        "",
        table(["bare q/delta_e LOES", "value", "unit"], [
            ("K_theta", fit.k, "rad/s per rad"), ("T_theta2", fit.t_theta2_s, "s"),
            ("omega_sp", fit.omega_sp_rad_s, "rad/s"), ("zeta_sp", fit.zeta_sp, ""),
            ("tau", fit.tau_s * 1e3, "ms"), ("mismatch M", fit.cost, ""), ("CAP", fit.cap(tr.tas_m_s), "1/(g s^2)"),
        ]),
        "",
        "B = J^-1 Mc [rad/s^2 per rad], columns da de dr:",
        table(["axis", "da", "de", "dr"], [(ax, *row) for ax, row in zip(("p_dot", "q_dot", "r_dot"), b.tolist())]),
        "",
        table(["CAP", "zeta_q", "a1", "a2", "b1", "b2", "omega_sp [rad/s]", "q_ss per rad"],
              [(c["cap"], c["zeta_q"], c["a1"], c["a2"], c["b1"], c["b2"], c["omega_sp_rad_s"],
                c["steady_rate_per_input"]) for c in conditions]),
    ]
    return CommandResult(data=data, text="\n".join(lines))
