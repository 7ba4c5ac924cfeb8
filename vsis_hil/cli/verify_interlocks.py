"""``vsis-hil verify-interlocks``: the interlock requirements, black-box over the bus."""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from vsis_hil.cli.common import CommandResult, add_json_flag, table
from vsis_hil.protocol.buses import add_bus_arguments

EPILOG = """examples:
  vsis-hil verify-interlocks                                 emulator, real time, default buses
  vsis-hil verify-interlocks --mode lockstep --report verify.md --junit verify.xml
  vsis-hil verify-interlocks --mode lockstep --mutant ignore_e2e      must FAIL (exit 1)
  vsis-hil verify-interlocks --only IL-06,IL-09 --json
  vsis-hil verify-interlocks --target external -i socketcan -c can0,can1 --config box.yaml
  vsis-hil verify-interlocks --mcdc                          MC/DC of the decision logic, no bus
  vsis-hil verify-interlocks --list
"""


def register_cli(sub) -> None:
    p = sub.add_parser("verify-interlocks", help="verify the servo interlock requirements over the bus",
                       description="Run every requirement of the interlock table (docs/servo.md, IL-01..IL-18) "
                                   "and the fault-injection cases against the servos, speaking only the bus "
                                   "protocol; exit status 1 on any failed check.",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--target", choices=("emulator", "external"), default="emulator",
                   help="emulator: start the servo emulator on the buses; external: test whatever answers")
    p.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime",
                   help="real time on the wall clock (default), or lock-step with the tester as the bench clock")
    p.add_argument("--placement", choices=("thread", "process"),
                   help="emulator in this process or a child process (default: by interface)")
    p.add_argument("--mutant", help="run the emulator with this broken interlock or receive path "
                                    "(servo_emulator.mutants); the run must fail")
    p.add_argument("--only", help="comma-separated scenario or requirement ids (e.g. IL-06,FI-03)")
    p.add_argument("--fail-fast", action="store_true", help="stop at the first failing scenario")
    p.add_argument("--config", help="bench configuration YAML: buses, and the target's interlock thresholds")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one configuration value, e.g. interlock.cmd_timeout_ticks=20")
    p.add_argument("--latency-ms", type=float, help="allowance for bus and loop latency (default 10 real time, 0 lock-step)")
    p.add_argument("--retries", type=int, help="real time: repeats of an attempt the run's own stalls disturbed (default 2)")
    p.add_argument("--startup-timeout", type=float, default=20.0, metavar="S",
                   help="longest wait for the target to answer on the bus (default 20 s)")
    p.add_argument("--controller", choices=("standin", "node"), default="standin",
                   help="FI-08's controller process: a stand-in, or vsis-hil node controller (cross-process buses)")
    p.add_argument("--report", metavar="FILE", help="write a Markdown report")
    p.add_argument("--junit", metavar="FILE", help="write a JUnit XML report")
    p.add_argument("--mcdc", action="store_true", help="MC/DC coverage of the interlock's decisions (no bus)")
    p.add_argument("--list", action="store_true", help="list the scenarios and exit")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_bus_arguments(p)
    add_json_flag(p)
    p.set_defaults(func=cmd_verify)


def _params(args):
    from vsis_hil.cli.common import load_with_overrides

    return load_with_overrides(args)


def cmd_list(args) -> CommandResult:
    from vsis_hil.verify.registry import select

    scs = select(args.only.split(",") if args.only else None)
    rows = [[s.id, ", ".join(s.requirements), s.title, ", ".join(s.needs)] for s in scs]
    data = [{"id": s.id, "requirements": list(s.requirements), "title": s.title, "needs": list(s.needs),
             "doc": s.doc} for s in scs]
    return CommandResult(data={"scenarios": data}, text=table(["id", "requirements", "scenario", "needs"], rows))


def _check_mutant(name: str | None) -> None:
    from vsis_hil.errors import ConfigError
    from vsis_hil.verify.receiver_mutants import NAMES

    if name and name not in NAMES:
        raise ConfigError("--mutant", f"expected one of {', '.join(NAMES)}, got {name!r}")


def cmd_mcdc(args) -> CommandResult:
    from servo_emulator import mutants
    from servo_emulator.interlock import INTERLOCK
    from vsis_hil.verify import mcdc
    from vsis_hil.verify.receiver_mutants import RECEIVER_MUTANTS

    cfg = _params(args)
    _check_mutant(args.mutant)
    if args.mutant in RECEIVER_MUTANTS:
        from vsis_hil.errors import ConfigError

        raise ConfigError("--mutant", f"expected an interlock mutant with --mcdc ({', '.join(sorted(mutants.MUTANTS))}), "
                                      f"got {args.mutant!r}, which breaks the servo node's receive path: the bus "
                                      f"suite's attack scenarios catch it")
    lock = mutants.build(args.mutant) if args.mutant else INTERLOCK
    res = mcdc.analyse(lock, cfg.interlock)
    lines = [f"MC/DC of interlock {res.interlock!r}: {'PASSED' if res.passed else 'FAILED'}"]
    for d in res.decisions:
        lines.append(f"  {d.name} ({', '.join(d.requirements)}): {d.covered}/{len(d.conditions)} conditions shown "
                     f"independent, {d.rows} combinations, {len(d.mismatches)} against the requirement"
                     + (f", {len(d.reason_errors)} wrong reason or latch" if d.reasons_checked else ""))
    lines.append(table(["decision", "#", "condition", "independence pair (vector -> outcome)", "shown"],
                       mcdc.rows(res)))
    for d in res.decisions:
        for v, got, want in d.mismatches[:5]:
            lines.append(f"  {d.name}: {v} -> {int(got)}, requirement says {int(want)}")
        for v, got, want in d.reason_errors[:5]:
            lines.append(f"  {d.name}: {v} -> {got}, requirement says {want}")
    data = mcdc.to_json(res)
    if args.report:
        Path(args.report).write_text(mcdc_markdown(res))
    return CommandResult(data=data, text="\n".join(lines), exit_code=0 if res.passed else 1)


def mcdc_markdown(res) -> str:
    from vsis_hil.verify import mcdc

    out = [f"# MC/DC of the interlock decisions ({res.interlock})", "",
           f"**{'PASSED' if res.passed else 'FAILED'}**", ""]
    for d in res.decisions:
        out += [f"## {d.name} ({', '.join(d.requirements)})", "",
                f"Formula: {d.formula}; {d.rows} combinations evaluated, {len(d.mismatches)} against the requirement"
                + (f", {len(d.reason_errors)} wrong reason or latch." if d.reasons_checked else "."), "",
                "Vectors list the conditions in order (1 true, 0 false).", "",
                "| # | condition | independence pair | shown |", "|---|---|---|---|"]
        for row in mcdc.rows(res):
            if row[0] == d.name:
                out.append(f"| {row[1]} | {row[2]} | {row[3]} | {row[4]} |")
        out.append("")
    return "\n".join(out)


def cmd_verify(args) -> CommandResult:
    if args.list:
        return cmd_list(args)
    if args.mcdc:
        return cmd_mcdc(args)
    from dataclasses import replace

    from vsis_hil.errors import ConfigError
    from vsis_hil.runtime.realtime import RealtimeSettings, RealtimeThread
    from vsis_hil.protocol import load_protocol
    from vsis_hil.protocol.buses import open_bus
    from vsis_hil.verify import report
    from vsis_hil.verify.registry import select
    from vsis_hil.verify.suite import VerifyParams, run_suite
    from vsis_hil.verify.targets import ExternalTarget, emulator_target
    from vsis_hil.verify.tester import BusTester

    if args.target == "external" and args.mutant:
        raise ConfigError("--mutant", "expected only with --target emulator, got an external target")
    _check_mutant(args.mutant)
    cfg = _params(args)
    vp = VerifyParams(controller_kind=args.controller, startup_timeout_s=args.startup_timeout)
    if args.latency_ms is not None:
        vp = replace(vp, latency_ms=args.latency_ms)
    if args.retries is not None:
        vp = replace(vp, retries=args.retries)
    scenarios = select(args.only.split(",") if args.only else None)
    protocol = load_protocol()
    from vsis_hil.protocol.secoc import SecOC

    # with security.authentication the tester authenticates the crew's (and the controller's)
    # frames with the configuration's key, as the target must then require; a bad key file stops
    # the run here, before any bus is open
    secoc = SecOC.from_config(protocol, cfg.security)
    kwargs = {b: cfg.buses[b].bus_kwargs() for b in ("fbw", "sim")}
    buses = {}
    try:
        for b in ("fbw", "sim"):
            buses[b] = open_bus(b, cfg.buses[b])
    except Exception:
        for bus in buses.values():
            bus.shutdown()
        raise
    # real time: the tester's and the emulator's 1 kHz loops run as the bench's (SCHED_FIFO at
    # deployment.rt_priority when permitted, sleep then spin), the scenarios' thread one priority
    # below them with the collector off, so that work beside the suite (other CI tiers) cannot
    # make the tester late or the emulator's command watchdog trip
    rt = RealtimeSettings.from_config(cfg.deployment) if args.mode == "realtime" else None
    tester = BusTester(protocol, buses, mode=args.mode, bus_kwargs=kwargs, realtime=rt, secoc=secoc)
    if args.target == "emulator":
        target = emulator_target(protocol, kwargs, mode=args.mode, placement=args.placement, servo=cfg.servo,
                                 interlock=cfg.interlock, mutant=args.mutant, realtime=rt, security=cfg.security)
    else:
        target = ExternalTarget()
    interface = ", ".join(sorted({str(kw.get("interface")) for kw in kwargs.values()}))

    def progress(r) -> None:
        if not (args.quiet or args.json):
            n = sum(c.status == "fail" for c in r.checks)
            print(f"{r.id} {r.status.upper():4s} {r.title}" + (f" ({n} failed)" if n else "")
                  + (f" [{r.attempts} attempts]" if r.attempts > 1 else ""), file=sys.stderr)

    main_rt = contextlib.nullcontext()
    if rt is not None and rt.priority > 0:
        main_rt = RealtimeThread(RealtimeSettings(priority=max(1, rt.priority - 1), cpus=(), spin_s=rt.spin_s))
    try:
        with main_rt:
            tester.start()
            target.start()
            tester.wait_target_ready(vp.startup_timeout_s)
            res = run_suite(tester, target, cfg.interlock, verify=vp, scenarios=scenarios, fail_fast=args.fail_fast,
                            interface=interface, progress=progress)
    finally:
        tester.stop()
        try:
            target.stop()
        finally:
            tester.close()
    if args.report:
        Path(args.report).write_text(report.to_markdown(res))
    if args.junit:
        Path(args.junit).write_text(report.to_junit(res))
    n = res.counts()
    head = (f"{'PASSED' if res.passed else 'FAILED'}: {n['pass']} checks passed, {n['fail']} failed, {n['skip']} "
            f"skipped" + (f", {n['measured']} attack outcomes measured" if n["measured"] else "") + f" ({res.target}, {res.mode}, {interface}, {res.duration_s:.1f} s)")
    rows = [[c.requirement, s.id, c.name, c.expected, c.observed, c.status.upper() if c.status in ("pass", "fail") else c.status]
            for s in res.scenarios for c in s.checks if c.status != "pass"]
    text = [head, "", table(["requirement", "scenarios", "checks passed", "skipped", "result"], report.summary_rows(res)),
            "", "measured times:", table(["requirement", "check", "window ms", "measured ms", "result"],
                                          report.timing_rows(res))]
    if rows:
        text += ["", "not passed:", table(["requirement", "scenario", "check", "expected", "observed", "result"], rows)]
    if res.target_e2e_errors:
        text += ["", "target frames failing E2E: " + ", ".join(f"{k} {v}" for k, v in res.target_e2e_errors.items())]
    return CommandResult(data=report.to_json(res), text="\n".join(text), exit_code=0 if res.passed else 1)
