"""``vsis-hil servo authority`` and ``servo calibrate``: the servos' static authority at a flight
condition, and the calibration of their band edges to the flight test."""

from __future__ import annotations

import argparse
import math

from vsis_hil.cli.common import CommandResult, add_json_flag, table

EPILOG = """examples:
  vsis-hil servo authority --alt-m 4000 --tas 110                the paper's simulator condition
  vsis-hil servo authority --alt-m 3962 --ias 90                 FL130, 175 kt IAS (flight test)
  vsis-hil servo authority --alt-m 4000 --tas 110 --mistrim-ias 10
  vsis-hil servo authority --alt-m 4300 --ias 90 --rudder --json
  vsis-hil servo authority --config bench.yaml --alt-m 3962 --ias 97.7

The tab is trimmed for zero elevator hinge moment at the given speed (--ias indicated or --tas
true airspeed); with --mistrim-ias the aircraft flies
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
    speed = a.add_mutually_exclusive_group(required=True)
    speed.add_argument("--ias", type=float, metavar="M_S",
                       help="indicated airspeed the elevator tab is trimmed at, m/s")
    speed.add_argument("--tas", type=float, metavar="M_S",
                       help="the same speed as true airspeed, m/s (the paper's condition: 110 at 4000 m)")
    a.add_argument("--mistrim-ias", type=float, default=0.0, metavar="DELTA_M_S",
                   help="fly this much faster than the tab's trim speed, m/s (default 0)")
    a.add_argument("--rudder", action="store_true",
                   help="include the rudder servo with its defaults when the configuration has none")
    a.add_argument("--config", metavar="FILE",
                   help="bench configuration YAML for the servo and plant parameters")
    add_json_flag(a)
    a.set_defaults(func=cmd_authority)
    c = ssub.add_parser(
        "calibrate", help="band edges and hinge gradients calibrated to the flight test",
        description="Calibrate each servo's band edge i_max_a so that the deflection increment "
                    "reachable from trim is the flight test's (elevator 1.0 deg, aileron 5.6 deg; "
                    "rudder 3 deg, an assumption) at the calibration point (default: the paper's "
                    "simulator condition, 4000 m / 110 m/s TAS = 90.4 m/s IAS, where FL130 at "
                    "175 kt IAS puts the same dynamic pressure on the surfaces), and print them "
                    "beside the configured values. Exits 1 when a configured value is more than "
                    "--tolerance off the calibrated one.",
        epilog=CAL_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    c.add_argument("--alt-m", type=float, default=None, metavar="M",
                   help="calibration altitude, m (default 4000)")
    cspeed = c.add_mutually_exclusive_group()
    cspeed.add_argument("--ias", type=float, default=None, metavar="M_S", help="calibration IAS, m/s")
    cspeed.add_argument("--tas", type=float, default=None, metavar="M_S",
                        help="calibration TAS, m/s (default 110)")
    c.add_argument("--tolerance", type=float, default=0.01, metavar="FRACTION",
                   help="largest relative difference of a configured value accepted (default 0.01)")
    c.add_argument("--config", metavar="FILE",
                   help="bench configuration YAML for the servo and plant parameters")
    add_json_flag(c)
    c.set_defaults(func=cmd_calibrate)


CAL_EPILOG = """examples:
  vsis-hil servo calibrate                      the defaults against the calibration point
  vsis-hil servo calibrate --alt-m 3962 --ias 97.7 --json

Copy i_max_a and hinge_gradient_nm_rad into servo_emulator/params.py (or a configuration's
servo.<axis>) after a change of the plant's hinge-moment model or of the servo's torque per ampere."""


def _r(x: float, digits: int) -> float:
    return round(x, digits) + 0.0  # no "-0" in the table


def _servo_and_plant(args):
    """The servo and plant parameters of ``--config`` (defaults without one; plant None: the
    default aircraft)."""
    from servo_emulator.params import ServoParams

    if not args.config:
        return ServoParams(), None
    from vsis_hil.config import load_config
    cfg = load_config(args.config)
    return cfg.servo, cfg.plant


def cmd_authority(args) -> CommandResult:
    from vsis_hil.authority import authority
    from servo_emulator.params import RudderServoParams

    servo, plant = _servo_and_plant(args)
    if args.rudder and servo.rudder is None:
        import dataclasses
        servo = dataclasses.replace(servo, rudder=RudderServoParams())
    res = authority(args.alt_m, args.ias, args.mistrim_ias, servo=servo, plant=plant, tas_m_s=args.tas)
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


def cmd_calibrate(args) -> CommandResult:
    from vsis_hil.authority import calibrate

    servo, plant = _servo_and_plant(args)
    cal = calibrate(servo, plant, alt_m=args.alt_m, tas_m_s=args.tas, ias_m_s=args.ias)
    rows = []
    for name, a in cal.axes.items():
        rows.append([name, _r(a["target_increment_deg"], 2), f"{a['i_max_a']:.3f}", f"{a['configured_i_max_a']:.3f}",
                     f"{a['hinge_gradient_nm_rad']:.0f}", f"{a['configured_hinge_gradient_nm_rad']:.0f}"])
    worst = cal.worst_ratio_error()
    ok = worst <= args.tolerance
    head = (f"calibration point {cal.alt_m:.0f} m, TAS {cal.tas_m_s:.1f} m/s, IAS {cal.ias_m_s:.1f} m/s, "
            f"qbar {cal.qbar_pa:.0f} Pa")
    tail = (f"configured values within {100 * worst:.2f} % of the calibrated ones"
            + ("" if ok else f": more than the {100 * args.tolerance:g} % accepted"))
    text = head + "\n\n" + table(["axis", "increment deg", "i_max_a", "configured", "dH/dδ N m/rad",
                                   "configured"], rows) + "\n\n" + tail
    data = {**cal.to_dict(), "worst_ratio_error": worst, "tolerance": args.tolerance, "ok": ok}
    return CommandResult(data=data, text=text, exit_code=0 if ok else 1)
