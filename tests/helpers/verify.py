"""Shared by the verify tests: run the suite against the emulator on a bus tier, and the known defect."""

from __future__ import annotations

import os
import re
from pathlib import Path

import can

from servo_emulator.params import InterlockParams
from vsis_hil.protocol import load_protocol
from vsis_hil.verify.registry import SCENARIOS, select
from vsis_hil.verify.suite import VerifyParams, run_suite
from vsis_hil.verify.targets import emulator_target
from vsis_hil.verify.tester import BusTester

PROTOCOL = load_protocol()
DOCS = Path(__file__).resolve().parents[2] / "docs"

#: checks the shipped emulator is known to fail (none: the IL-03 power-up case, where the node fed
#: "released" into the interlock before the first trigger frame arrived, is fixed)
KNOWN_DEFECTS: set[tuple[str, str]] = set()

#: real-time runs on a shared CI host: a Python 1 kHz loop misses 3 ms there, so the real-time tests give
#: the emulator a 25-tick command timeout (the lock-step tests use the defaults)
REALTIME_INTERLOCK = InterlockParams(cmd_timeout_ticks=25)
REALTIME_VERIFY = VerifyParams(latency_ms=20.0, retries=4)
#: a 1 kHz tester loop beside a 1 kHz emulator needs two CPUs (the vcan-vm guest has one)
REALTIME_OK = (os.cpu_count() or 1) >= 2
REALTIME_WHY = f"real-time runs need two CPUs, this host has {os.cpu_count()}"


def requirement_ids() -> list[str]:
    """The ids of the interlock requirement table in docs/servo.md."""
    text = (DOCS / "servo.md").read_text()
    return sorted(set(re.findall(r"^\| (IL-\d\d) \|", text, flags=re.M)))


def run(channels: dict, *, mode: str = "lockstep", only=None, ids=None, params: InterlockParams | None = None,
        verify: VerifyParams | None = None, mutant: str | None = None, fail_fast: bool = False,
        power_cycle: bool = True, placement: str | None = None, security=None, target_security="same"):
    """Run the suite against a fresh emulator on ``channels``; returns the SuiteResult.

    ``only`` selects scenarios as the CLI does (scenario or requirement ids), ``ids`` by exact
    scenario id. ``security`` (a :class:`~vsis_hil.config.SecurityConfig`): the tester
    authenticates with it, and so does the emulator unless ``target_security`` says otherwise
    (None: a target that verifies nothing).
    """
    from vsis_hil.protocol.secoc import SecOC

    params = params or InterlockParams()
    if target_security == "same":
        target_security = security
    secoc = SecOC.from_config(PROTOCOL, security)
    buses = {b: can.Bus(**kw) for b, kw in channels.items()}
    tester = BusTester(PROTOCOL, buses, mode=mode, bus_kwargs=channels, secoc=secoc)
    target = emulator_target(PROTOCOL, channels, mode=mode, interlock=params, mutant=mutant, placement=placement,
                             security=target_security)
    if not power_cycle:
        target.capabilities = target.capabilities - {"power_cycle"}
    try:
        tester.start()
        target.start()
        tester.wait_target_ready(20.0)
        scenarios = [SCENARIOS[i] for i in ids] if ids else select(only)
        return run_suite(tester, target, params, verify=verify, scenarios=scenarios, fail_fast=fail_fast,
                         interface=channels["fbw"]["interface"])
    finally:
        tester.stop()
        try:
            target.stop()
        finally:
            tester.close()


def failures(res, known=KNOWN_DEFECTS) -> list[str]:
    return [f"{c.requirement} {c.scenario} {c.name}: expected {c.expected}, observed {c.observed}"
            for c in res.checks if c.status == "fail" and (c.requirement, c.name) not in known]


def measured(res, scenario: str, name_part: str) -> list[float]:
    """Measured times of the checks of ``scenario`` whose name contains ``name_part``."""
    return [c.measured_ms for c in res.checks
            if c.scenario == scenario and name_part in c.name and c.measured_ms is not None]
