"""``vsis-hil plant ...``: trim and modes of the simulated Citation from the command line."""

from __future__ import annotations

import argparse
import math
from dataclasses import replace

from vsis_hil.cli.common import CommandResult, add_json_flag, table
from vsis_hil.errors import ConfigError

_DEG = 180.0 / math.pi

EPILOG_TRIM = """examples:
  vsis-hil plant trim --alt-m 4000 --tas 110
  vsis-hil plant trim --alt-m 4000 --ias 90 --mass-kg 5500 --json
  vsis-hil plant trim --alt-m 3962 --ias 100 --tab-ias 90      tab trimmed at 90 m/s IAS (mistrim)
"""
EPILOG_MODES = """examples:
  vsis-hil plant modes --alt-m 2000 --tas 90 --mass-kg 6000
  vsis-hil plant modes --alt-m 4000 --tas 110 --with-altitude --json
"""


def register_cli(subparsers) -> None:
    plant = subparsers.add_parser("plant", help="the Citation 6-DOF plant: trim, modes",
                                  description="Trim and linear modes of the simulated Citation II.")
    sub = plant.add_subparsers(dest="plant_command", metavar="PLANT_COMMAND")

    p = sub.add_parser("trim", help="trim in steady straight flight", epilog=EPILOG_TRIM,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    _condition_args(p)
    p.add_argument("--roc", type=float, default=0.0, metavar="M_S", help="rate of climb [m/s] (default 0)")
    p.add_argument("--tab-ias", type=float, default=None, metavar="M_S",
                   help="trim the tab at this IAS [m/s] and hold it (mistrim: a steady hinge moment remains)")
    add_json_flag(p)
    p.set_defaults(func=cmd_trim)

    m = sub.add_parser("modes", help="eigenmotions of the linearised plant at a trim", epilog=EPILOG_MODES,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    _condition_args(m)
    m.add_argument("--with-altitude", action="store_true",
                   help="include the altitude and thrust rows (height mode, engine lag)")
    add_json_flag(m)
    m.set_defaults(func=cmd_modes)


def _condition_args(p) -> None:
    p.add_argument("--alt-m", type=float, required=True, help="altitude [m]")
    speed = p.add_mutually_exclusive_group(required=True)
    speed.add_argument("--tas", type=float, metavar="M_S", help="true airspeed [m/s]")
    speed.add_argument("--ias", type=float, metavar="M_S", help="indicated airspeed [m/s]")
    p.add_argument("--mass-kg", type=float, default=None, help="aircraft mass [kg] (default 6000)")
    p.add_argument("--coefficients", default=None, metavar="SET",
                   help="coefficient set name or YAML path (default citation2)")


def _params(args):
    import dataclasses

    from sim_plant.params import AircraftParams, PlantParams, aircraft_for_set
    from vsis_hil.schema import check_constraints

    params = PlantParams()
    aircraft = params.aircraft
    if args.coefficients:
        aircraft = aircraft_for_set(args.coefficients)
    if args.mass_kg is not None:
        meta = {f.name: f.metadata for f in dataclasses.fields(AircraftParams)}["mass_kg"]
        check_constraints("--mass-kg", args.mass_kg, meta)
        aircraft = replace(aircraft, mass_kg=args.mass_kg)
    return replace(params, aircraft=aircraft)


def _trim(args, params):
    from sim_plant.trim import mistrim, trim

    if getattr(args, "tab_ias", None) is not None:
        if args.ias is None:
            raise ConfigError("--tab-ias", "expected together with --ias, got --tas")
        return mistrim(params, args.alt_m, args.tab_ias, args.ias, roc_m_s=args.roc)
    return trim(params, args.alt_m, tas_m_s=args.tas, ias_m_s=args.ias, roc_m_s=getattr(args, "roc", 0.0))


def cmd_trim(args) -> CommandResult:
    params = _params(args)
    t = _trim(args, params)
    data = {k: v for k, v in t.to_dict().items() if k not in ("state", "inputs", "reference")}
    data["mass_kg"] = params.aircraft.mass_kg
    data["coefficient_set"] = params.aircraft.coefficient_set
    rows = [
        ("altitude", t.alt_m, "m"), ("TAS", t.tas_m_s, "m/s"), ("IAS", t.ias_m_s, "m/s"),
        ("Mach", t.mach, ""), ("dynamic pressure", t.qbar_pa, "Pa"), ("rate of climb", t.roc_m_s, "m/s"),
        ("mass", params.aircraft.mass_kg, "kg"), ("alpha", t.alpha_rad * _DEG, "deg"),
        ("theta", t.theta_rad * _DEG, "deg"), ("elevator", t.de_rad * _DEG, "deg"),
        ("trim tab", t.tab_rad * _DEG, "deg" + (" (held)" if t.tab_held else "")),
        ("throttle", t.throttle, ""), ("thrust", t.thrust_n, "N"),
        ("elevator hinge moment", t.he_nm, "N m"), ("CL", t.cl, ""), ("CD", t.cd, ""),
    ]
    return CommandResult(data=data, text=table(["quantity", "value", "unit"], rows))


def cmd_modes(args) -> CommandResult:
    from sim_plant.linearise import bare_airframe_cap, linearise, modes

    params = _params(args)
    t = _trim(args, params)
    lin = linearise(params, t)
    ms = modes(lin, with_altitude=args.with_altitude)
    cap = bare_airframe_cap(lin, params.aircraft.g_m_s2)
    data = {"alt_m": t.alt_m, "tas_m_s": t.tas_m_s, "ias_m_s": t.ias_m_s, "mass_kg": params.aircraft.mass_kg,
            "coefficient_set": params.aircraft.coefficient_set,
            "modes": [m.to_dict() for m in ms], "cap": cap}
    rows = []
    for m in ms:
        lam = m.eigenvalue
        eig = f"{lam.real:.5f}{'+' if lam.imag >= 0 else '-'}{abs(lam.imag):.5f}j" if lam.imag else f"{lam.real:.5f}"
        rows.append((m.name, eig, m.omega_n_rad_s, m.zeta, m.time_constant_s if math.isfinite(m.time_constant_s) else None,
                     m.period_s if math.isfinite(m.period_s) else None))
    text = table(["mode", "eigenvalue [1/s]", "omega_n [rad/s]", "zeta", "time constant [s]", "period [s]"], rows)
    text += (f"\n\nbare-airframe CAP {cap['cap_rad_s2_per_g']:.3f} rad/s^2/g  (omega_sp {cap['omega_sp_rad_s']:.3f} rad/s, "
             f"zeta_sp {cap['zeta_sp']:.3f}, T_theta2 {cap['t_theta2_s']:.3f} s, n/alpha {cap['n_alpha_g_rad']:.2f} g/rad)")
    return CommandResult(data=data, text=text)
