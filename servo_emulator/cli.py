"""``vsis-hil servo authority``: the servos' static authority at a flight condition."""

from __future__ import annotations

import argparse
import math

from vsis_hil.cliutil import CommandResult, add_json_flag, table

EPILOG = """examples:
  vsis-hil servo authority --alt-m 3962 --ias 115
  vsis-hil servo authority --alt-m 3962 --ias 115 --mistrim-ias 10
  vsis-hil servo authority --alt-m 4300 --ias 115 --rudder --json
  vsis-hil servo authority --config bench.yaml --alt-m 3962 --ias 110

The tab is trimmed for zero elevator hinge moment at --ias; with --mistrim-ias the aircraft flies
that much faster (negative: slower) with the tab held, so the elevator hold current moves off zero
and its headroom becomes asymmetric. Increments are from the trim deflection at the trim angle of
attack, up = towards positive deflection (elevator trailing edge down)."""


def register_cli(sub) -> None:
    p = sub.add_parser("servo", help="autopilot-servo emulator tools",
                       description="Tools of the torque-limited autopilot-servo emulator.")
    ssub = p.add_subparsers(dest="servo_command", metavar="ACTION", required=True)
    a = ssub.add_parser(
        "authority", help="hold current, current band and reachable deflection per axis",
        description="Static authority of each servo at a trimmed flight condition: the trim hold "
                    "current, the torque-limited current band, and the deflection increment "
                    "reachable up and down before the current reaches the band edge.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    a.add_argument("--alt-m", type=float, required=True, metavar="M", help="pressure altitude, m")
    a.add_argument("--ias", type=float, required=True, metavar="M_S",
                   help="indicated airspeed the elevator tab is trimmed at, m/s")
    a.add_argument("--mistrim-ias", type=float, default=0.0, metavar="DELTA_M_S",
                   help="fly this much faster than the tab's trim speed, m/s (default 0)")
    a.add_argument("--rudder", action="store_true",
                   help="include the rudder servo with its defaults when the configuration has none")
    a.add_argument("--config", metavar="FILE",
                   help="bench configuration YAML for the servo and plant parameters")
    add_json_flag(a)
    a.set_defaults(func=cmd_authority)


def _r(x: float, digits: int) -> float:
    return round(x, digits) + 0.0  # no "-0" in the table


def cmd_authority(args) -> CommandResult:
    from servo_emulator.authority import authority
    from servo_emulator.params import RudderServoParams, ServoParams

    plant = None
    servo = ServoParams()
    if args.config:
        from vsis_hil.config import load_config
        cfg = load_config(args.config)
        servo, plant = cfg.servo, cfg.plant
    if args.rudder and servo.rudder is None:
        import dataclasses
        servo = dataclasses.replace(servo, rudder=RudderServoParams())
    res = authority(args.alt_m, args.ias, args.mistrim_ias, servo=servo, plant=plant)
    rows = []
    for name, ax in res.axes.items():
        rows.append([name, _r(math.degrees(ax.deflection_rad), 3), _r(ax.hinge_moment_nm, 1),
                     _r(ax.hold_current_a, 3), f"+-{ax.i_max_a:.2f}",
                     "yes" if ax.reduction_active else "no",
                     _r(ax.increment_up_deg, 3), _r(ax.increment_down_deg, 3),
                     round(ax.overpower_force_up_n), round(ax.overpower_force_down_n)])
    head = (f"{res.alt_m:.0f} m, IAS {res.ias_m_s:.1f} m/s (tab trimmed at {res.tab_trim_ias_m_s:.1f}), "
            f"TAS {res.tas_m_s:.1f} m/s, qbar {res.qbar_pa:.0f} Pa, alpha "
            f"{math.degrees(res.alpha_rad):.2f} deg, tab {math.degrees(res.tab_rad):.2f} deg")
    text = head + "\n\n" + table(
        ["axis", "trim deg", "hinge Nm", "hold A", "band A", "reduced", "up deg", "down deg",
         "SP force up N", "SP force down N"], rows)
    return CommandResult(data=res.to_dict(), text=text)
