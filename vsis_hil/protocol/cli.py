"""``vsis-hil busload``, ``vsis-hil dbc check|catalogue`` and ``vsis-hil keygen``."""

from __future__ import annotations

import argparse

from vsis_hil.cliutil import CommandResult, add_json_flag, table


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

    g = sub.add_parser(
        "keygen", help="write a new key for authenticated frames (SecOC)",
        description="Write a new random 128-bit AES key for the authenticated frames (security.key_file): 32 hex "
                    "digits, readable by its owner only. Keep it outside the repository; every node of a bench "
                    "(and verify-interlocks as the crew and controller) needs the same file.",
        epilog="examples:\n  vsis-hil keygen ~/.config/vsis-hil/secoc.key\n"
               "  vsis-hil keygen bench.key --force          replace the key in bench.key\n"
               "  then in the configuration: security: {authentication: true, key_file: bench.key}",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    g.add_argument("path", help="the key file to write")
    g.add_argument("--force", action="store_true", help="replace an existing key file")
    add_json_flag(g)
    g.set_defaults(func=cmd_keygen)


def _deployment(args):
    from vsis_hil.config import load_config
    from vsis_hil.protocol.buses import apply_bus_arguments

    cfg = load_config(args.config)
    buses = apply_bus_arguments(cfg.buses, argparse.Namespace(
        interface=None, channel=None, bitrate=args.bitrate, fd=args.fd, data_bitrate=args.data_bitrate, bus=[]))
    return cfg, buses


def busload_reports(cfg, buses, protocol=None):
    """Worst-case load of each configured bus with the deployment's nodes sending."""
    from vsis_hil.protocol import load_protocol
    from vsis_hil.protocol.busload import bus_load

    protocol = protocol or load_protocol()
    present = cfg.present_nodes()
    return [bus_load(protocol.bus(name), bitrate=b.bitrate, fd=b.fd, data_bitrate=b.data_bitrate,
                     budget_pct=b.budget_pct, present_nodes=present,
                     authenticated=cfg.security.messages if cfg.security.authentication else ())
            for name, b in buses.items() if name in protocol.buses]


def cmd_busload(args) -> CommandResult:
    cfg, buses = _deployment(args)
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


def cmd_keygen(args) -> CommandResult:
    from pathlib import Path

    from vsis_hil.protocol.secoc import generate_key_file

    path = Path(args.path).expanduser()
    if not path.parent.exists():
        path.parent.mkdir(parents=True, mode=0o700)
    p = generate_key_file(path, force=args.force)
    return CommandResult(data={"key_file": str(p), "bits": 128},
                         text=f"wrote a new 128-bit key to {p} (mode 0600); name it in security.key_file")
