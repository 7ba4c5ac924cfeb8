"""``vsis-hil keygen``: a new key for the authenticated frames (SecOC)."""

from __future__ import annotations

import argparse

from vsis_hil.cli.common import CommandResult, add_json_flag

def register_cli(sub) -> None:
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


def cmd_keygen(args) -> CommandResult:
    from pathlib import Path

    from vsis_hil.protocol.secoc import generate_key_file

    path = Path(args.path).expanduser()
    if not path.parent.exists():
        path.parent.mkdir(parents=True, mode=0o700)
    p = generate_key_file(path, force=args.force)
    return CommandResult(data={"key_file": str(p), "bits": 128},
                         text=f"wrote a new 128-bit key to {p} (mode 0600); name it in security.key_file")
