"""``vsis-hil busload``: the worst-case bus load of the deployment, per bus and frame."""

from __future__ import annotations

import argparse

from vsis_hil.cli.common import CommandResult, add_json_flag, table

def register_cli(sub) -> None:
    p = sub.add_parser(
        "busload", help="worst-case bus load of the deployment, per bus and frame",
        description="Worst-case bus load from the DBC cycle times with bit stuffing "
                    "(135 bits for an 8-byte standard frame). Exits 1 when a bus is over its budget.",
        epilog="examples:\n  vsis-hil busload\n  vsis-hil busload --fd --data-bitrate 5000000 --json\n"
               "  vsis-hil busload --config bench.yaml -b 500000",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", help="bench configuration YAML (default: the shipped default)")
    p.add_argument("-b", "--bitrate", type=int, help="nominal bitrate of every bus, bit/s")
    p.add_argument("--fd", action="store_true", default=None, help="CAN FD frames")
    p.add_argument("--data-bitrate", type=int, help="CAN FD data-phase bitrate, bit/s")
    p.add_argument("--per-frame", action="store_true", help="list every frame, not just the totals")
    add_json_flag(p)
    p.set_defaults(func=cmd_busload)


def _deployment(args):
    from vsis_hil.config import load_config
    from vsis_hil.protocol.buses import apply_bus_arguments

    cfg = load_config(args.config)
    buses = apply_bus_arguments(cfg.buses, argparse.Namespace(
        interface=None, channel=None, bitrate=args.bitrate, fd=args.fd, data_bitrate=args.data_bitrate, bus=[]))
    return cfg, buses


def cmd_busload(args) -> CommandResult:
    cfg, buses = _deployment(args)
    from vsis_hil.protocol.busload import busload_reports

    reports = busload_reports(cfg, buses)
    lines = [table(["bus", "bitrate", "fd", "frames/s", "load %", "budget %", "status"],
                   [[r.bus, r.bitrate, "yes" if r.fd else "no", round(r.frames_per_s), round(r.total_pct, 2),
                     r.budget_pct, "OVER" if r.over_budget else "ok"] for r in reports])]
    if args.per_frame:
        for r in reports:
            lines.append("")
            lines.append(f"bus {r.bus}:")
            lines.append(table(["message", "id", "dlc", "period ms", "sender", "bits", "frames/s", "load %"],
                               [[x.message, f"0x{x.frame_id:03X}", x.dlc, x.period_ms, x.sender, x.bits,
                                 x.frames_per_s, round(x.load_pct, 3)] for x in r.rows]))
    over = any(r.over_budget for r in reports)
    return CommandResult(data={"buses": [r.as_dict() for r in reports], "over_budget": over},
                         text="\n".join(lines), exit_code=1 if over else 0)
