"""``vsis-hil dbc check|catalogue``: check the DBC contract, or list its messages and signals."""

from __future__ import annotations

import argparse

from vsis_hil.cli.common import CommandResult, add_json_flag, table

def register_cli(sub) -> None:
    d = sub.add_parser("dbc", help="check or list the DBC contract",
                       description="Check the DBC files against the bench's contract, or print the message catalogue.",
                       epilog="examples:\n  vsis-hil dbc check\n  vsis-hil dbc catalogue --markdown",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    dsub = d.add_subparsers(dest="dbc_command", metavar="ACTION", required=True)
    c = dsub.add_parser("check", help="load the DBC strictly and check the contract")
    c.add_argument("--dbc", action="append", default=[], metavar="BUS=FILE", help="DBC file of a bus (repeatable)")
    add_json_flag(c)
    c.set_defaults(func=cmd_dbc_check)
    k = dsub.add_parser("catalogue", help="list every message and signal")
    k.add_argument("--markdown", action="store_true", help="Markdown tables (as in the README)")
    add_json_flag(k)
    k.set_defaults(func=cmd_dbc_catalogue)


def cmd_dbc_check(args) -> CommandResult:
    from vsis_hil.errors import ConfigError
    from vsis_hil.protocol.dbc import check_protocol, default_dbc_paths

    paths = default_dbc_paths()
    for item in args.dbc:
        if "=" not in item:
            raise ConfigError("--dbc", f"expected BUS=FILE, got {item!r}")
        bus, path = item.split("=", 1)
        paths[bus] = path
    protocol, findings = check_protocol(paths)
    n_msgs = sum(len(b.messages) for b in protocol.buses.values())
    n_sigs = sum(len(m.signals) for m in protocol.all_messages())
    data = {"ok": not findings, "findings": findings,
            "buses": {b.name: {"file": str(b.path), "messages": len(b.messages)} for b in protocol.buses.values()},
            "messages": n_msgs, "signals": n_sigs}
    if findings:
        text = "DBC contract broken:\n" + "\n".join(f"  {f}" for f in findings)
    else:
        text = "\n".join([f"{b.name}: {b.path} ({len(b.messages)} messages)" for b in protocol.buses.values()]
                         + [f"ok: {n_msgs} messages, {n_sigs} signals, contract satisfied"])
    return CommandResult(data=data, text=text, exit_code=1 if findings else 0)


def catalogue_rows(protocol):
    for bus in protocol.buses.values():
        for m in sorted(bus.messages.values(), key=lambda m: m.frame_id):
            period = m.cycle_time_ms if m.send_type == "Cyclic" else f"event (>= {m.min_interval_ms})"
            yield bus.name, m, period


def _period_text(d: dict):
    """A catalogue row's period, with its start delay: ``20 (+2)`` goes out when t_ms % 20 == 2."""
    return f"{d['period_ms']} (+{d['start_delay_ms']})" if d.get("start_delay_ms") else d["period_ms"]


def cmd_dbc_catalogue(args) -> CommandResult:
    from vsis_hil.protocol import load_protocol

    protocol = load_protocol()
    data = []
    for bus, m, period in catalogue_rows(protocol):
        data.append({"bus": bus, "message": m.name, "id": f"0x{m.frame_id:03X}", "dlc": m.dlc,
                     "period_ms": period, "start_delay_ms": m.start_delay_ms if m.send_type == "Cyclic" else None,
                     "sender": list(m.senders), "e2e_data_id": m.data_id, "comment": m.comment,
                     "signals": [{"name": s.dbc_name, "python": s.py_name, "bits": f"{s.start}|{s.length}",
                                  "scale": s.scale, "offset": s.offset, "min": s.minimum, "max": s.maximum,
                                  "unit": s.unit} for s in m.signals if s.py_name not in ("crc", "counter")]})
    if args.markdown:
        lines = ["| bus | id | message | dlc | period ms | sender | E2E | signals (unit, resolution) |",
                 "|---|---|---|---|---|---|---|---|"]
        for d in data:
            sigs = "; ".join(f"{s['name']} ({s['unit'] or '-'}, {s['scale']:g})" for s in d["signals"])
            lines.append(f"| {d['bus']} | {d['id']} | {d['message']} | {d['dlc']} | {_period_text(d)} | "
                         f"{', '.join(d['sender'])} | {'yes' if d['e2e_data_id'] is not None else 'no'} | {sigs} |")
        text = "\n".join(lines)
    else:
        text = table(["bus", "id", "message", "dlc", "period ms", "sender", "signals"],
                     [[d["bus"], d["id"], d["message"], d["dlc"], _period_text(d), ",".join(d["sender"]),
                       ", ".join(s["name"] for s in d["signals"])] for d in data])
    return CommandResult(data=data, text=text)
