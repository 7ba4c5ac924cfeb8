"""The servo emulator as a child process of the verification (``python -m vsis_hil.verify.emulator``).

The same node as ``vsis-hil node servo`` (:class:`vsis_hil.nodes.servo.ServoNode` under
:class:`~vsis_hil.runtime.busrunner.BusRunner`), with three additions the verification needs: the bus
keyword arguments and the servo/interlock parameters (and the authentication settings: the key
file's path) come as JSON (so every python-can option,
e.g. a multicast port, passes through exactly; the buses are read through
:class:`~vsis_hil.verify.buswrap.ReadFilteredBus`), ``--mutant`` runs a deliberately broken interlock
or receive path (:mod:`servo_emulator.mutants`), and stdin is a fault port: a line ``fault AXIS 0|1`` sets or
clears that axis's built-in-test fault and is answered ``ok`` once applied. ``ready`` on stdout
means the buses are open. SIGTERM (or stdin closing) stops the node.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m vsis_hil.verify.emulator", description=__doc__.splitlines()[0])
    p.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime")
    p.add_argument("--buses-json", required=True, help='{"fbw": {python-can kwargs}, "sim": {...}}')
    p.add_argument("--config-json", default="{}", help='{"servo": {...}, "interlock": {...}, "security": {...}}')
    p.add_argument("--mutant", help="run this mutated interlock or receive path (servo_emulator.mutants)")
    p.add_argument("--startup-timeout", type=float, default=20.0)
    args = p.parse_args(argv)

    import can

    from servo_emulator import mutants
    from servo_emulator.interlock import INTERLOCK
    from servo_emulator.params import InterlockParams, ServoParams
    from vsis_hil.runtime.busrunner import BusRunner
    from vsis_hil.runtime.realtime import RealtimeSettings
    from vsis_hil.protocol import load_protocol
    from vsis_hil.schema import from_dict
    from vsis_hil.verify.buswrap import ReadFilteredBus
    from vsis_hil.verify.receiver_mutants import RECEIVER_MUTANTS
    from vsis_hil.verify.targets import FaultableServoNode

    cfg = json.loads(args.config_json)
    receiver = args.mutant if args.mutant in RECEIVER_MUTANTS else None
    factory = FaultableServoNode(from_dict(ServoParams, cfg.get("servo"), "servo"),
                                 from_dict(InterlockParams, cfg.get("interlock"), "interlock"),
                                 interlock_logic=mutants.build(args.mutant) if args.mutant and not receiver else INTERLOCK,
                                 receiver_mutant=receiver)
    protocol = load_protocol()
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda signum, frame: stop.set())
    buses = {b: ReadFilteredBus(can.Bus(**kw)) for b, kw in json.loads(args.buses_json).items()}
    rt = cfg.get("realtime")
    realtime = RealtimeSettings(priority=int(rt["priority"]), cpus=tuple(rt["cpus"]), spin_s=float(rt["spin_s"])) \
        if rt and args.mode == "realtime" else None
    from vsis_hil.config import SecurityConfig
    from vsis_hil.protocol.secoc import SecOC

    secoc = SecOC.from_config(protocol, from_dict(SecurityConfig, cfg["security"], "security")) \
        if cfg.get("security") else None
    runner = BusRunner(factory.build(), protocol, buses, mode=args.mode, stop=stop,
                       startup_timeout_s=args.startup_timeout, realtime=realtime, secoc=secoc)

    def fault_port() -> None:
        for line in sys.stdin:
            words = line.split()
            if len(words) == 3 and words[0] == "fault" and words[2] in ("0", "1"):
                factory.faults[words[1]] = words[2] == "1"
                print("ok", flush=True)
            else:
                print(f"error: expected 'fault AXIS 0|1', got {line.strip()!r}", flush=True)
        stop.set()

    threading.Thread(target=fault_port, name="fault-port", daemon=True).start()
    print("ready", flush=True)
    try:
        runner.run()
    finally:
        for bus in buses.values():
            bus.shutdown()
    return 0


if __name__ == "__main__":  # pragma: no cover - run as a child process
    sys.exit(main())
