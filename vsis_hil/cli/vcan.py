"""``vsis-hil vcan up|down``: virtual SocketCAN interfaces for the bench (see :mod:`vsis_hil.vcan`)."""

from __future__ import annotations

import argparse

from vsis_hil.cli.common import CommandResult, add_json_flag, table

EPILOG = """examples:
  sudo vsis-hil vcan up                    vcan0 and vcan1, classic CAN (MTU 16)
  sudo vsis-hil vcan up --fd               the same for CAN FD frames (MTU 72)
  sudo vsis-hil vcan up --ifaces vcan2     another interface
  vsis-hil vcan up --dry-run               show the commands without running them
  sudo vsis-hil vcan down                  delete vcan0 and vcan1

then:  vsis-hil bench -i socketcan -c vcan0,vcan1     (docs/vcan.md)
"""


def register_cli(sub) -> None:
    p = sub.add_parser("vcan", help="create or delete the virtual SocketCAN buses (vcan0, vcan1; needs root)",
                       description="Create (up) or delete (down) virtual SocketCAN interfaces for the bench: "
                                   "loads the vcan kernel module, adds the links, sets the MTU and brings "
                                   "them up, and says what it did.",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub2 = p.add_subparsers(dest="vcan_command", metavar="ACTION", required=True)
    for action, text in (("up", "create the interfaces and bring them up"), ("down", "delete the interfaces")):
        a = sub2.add_parser(action, help=text, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
        a.add_argument("--ifaces", metavar="NAMES", default="vcan0,vcan1",
                       help="comma separated interface names (default vcan0,vcan1)")
        if action == "up":
            a.add_argument("--fd", action="store_true", help="CAN FD frames (MTU 72) instead of classic (MTU 16)")
        a.add_argument("--dry-run", action="store_true", help="show the plan, change nothing (no root needed)")
        add_json_flag(a)
        a.set_defaults(func=cmd_vcan)


def cmd_vcan(args) -> CommandResult:
    from vsis_hil.vcan import parse_ifaces, vcan_down, vcan_up

    ifaces = parse_ifaces(args.ifaces)
    if args.vcan_command == "up":
        rep = vcan_up(ifaces, fd=args.fd, dry_run=args.dry_run)
    else:
        rep = vcan_down(ifaces, dry_run=args.dry_run)
    lines = []
    verb = "would run" if rep.dry_run else "ran"
    for note in rep.notes:
        lines.append(f"  {note}")
    for step in rep.steps:
        lines.append(f"  {verb}: {step.command:<44}  # {step.why}")
    if not rep.steps:
        lines.append("  nothing to do")
    rows = []
    for name, link in rep.links.items():
        if link is None:
            rows.append([name, "absent", "", ""])
        else:
            frames = {16: "classic CAN", 72: "CAN FD"}.get(link.mtu, "?")
            rows.append([name, link.kind or "-", f"{link.mtu} ({frames})", "up" if link.up else "down"])
    head = f"vcan {rep.action}" + (" (dry run: nothing changed)" if rep.dry_run else "")
    text = head + ":\n" + "\n".join(lines) + "\n" + table(["interface", "kind", "mtu", "state"], rows)
    if rep.action == "up" and not rep.dry_run:
        chans = ",".join(rep.ifaces[:2])
        text += f"\nrun the bench on them:  vsis-hil bench -i socketcan -c {chans}"
    return CommandResult(data=rep.as_dict(), text=text)
