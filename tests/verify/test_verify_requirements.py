"""Every requirement of the interlock table passes against the servo emulator, over every bus tier.

Lock-step runs use the emulator's default thresholds and are exact to the tick; real-time runs
measure wall-clock reaction times (with the relaxed command timeout of tests.helpers.verify, see there).
"""

from __future__ import annotations

import os

import pytest

from servo_emulator.params import InterlockParams
from vsis_hil.verify.registry import SCENARIOS, select

from tests.helpers.verify import (REALTIME_INTERLOCK, REALTIME_OK, REALTIME_VERIFY, REALTIME_WHY, failures, measured,
                                  requirement_ids, run)


def test_every_requirement_of_the_table_has_a_scenario():
    ids = requirement_ids()
    assert ids == [f"IL-{i:02d}" for i in range(1, 19)]
    covered = {r for s in select() for r in s.requirements}
    assert set(ids) <= covered
    assert all(sid in SCENARIOS for sid in ids)


def test_every_requirement_passes_in_lockstep(bus_interface, bus_channels):
    res = run(bus_channels, mode="lockstep")
    assert not failures(res), "\n".join(failures(res))
    assert not res.target_e2e_errors
    reqs_passed = {c.requirement for c in res.checks if c.status == "pass"}
    assert set(requirement_ids()) <= reqs_passed
    p = InterlockParams()
    # lock-step is exact: the reactions come in the tick the stimulus reaches the servo
    assert set(measured(res, "IL-06", "elevator Active cleared")) == {0.0}
    assert set(measured(res, "IL-07", "elevator Active cleared")) == {0.0}
    assert measured(res, "IL-09", "elevator Active cleared") == [p.cmd_timeout_ticks + 1]
    assert measured(res, "IL-09", "declutched") == [p.cmd_timeout_ticks + 2]  # the clutch opens the tick after
    assert measured(res, "IL-11", "elevator Active cleared") == [p.heartbeat_timeout_ticks + 1]
    assert measured(res, "IL-13", "elevator Active cleared") == [p.overpower_ticks - 1]
    assert measured(res, "IL-10", "elevator Active cleared") == [0.0]
    for sid in ("FI-04", "FI-05", "FI-07", "FI-09"):
        assert measured(res, sid, "elevator Active cleared") == [p.cmd_timeout_ticks + 1], sid
    skipped = [c for c in res.checks if c.status == "skip"]
    # real time only; bus-off; below
    assert {c.scenario for c in skipped} <= {"FI-08", "FI-09", "AT-05", "AT-06", "AT-07", "AT-08"}
    # AT-05 skips only a frame format the interface cannot send (CAN FD on a classic vcan), saying so;
    # the attacks on authenticated frames need authentication on (tests/verify/test_verify_secoc.py)
    for c in skipped:
        if c.scenario == "AT-05":
            assert bus_interface == "socketcan" and "cannot send" in c.observed, c
        if c.scenario in ("AT-06", "AT-07", "AT-08"):
            assert "not authenticated (security.authentication" in c.observed, c


def test_power_up_with_triggers_held_does_not_arm(bus_channels):
    res = run(bus_channels, mode="lockstep", only=["IL-03"])
    power_up = [c for c in res.checks if (c.requirement, c.name) == ("IL-03", "power-up with the triggers held: nothing armed")]
    assert power_up and all(c.status == "pass" for c in power_up), [c.observed for c in power_up]


@pytest.mark.realtime
@pytest.mark.skipif(not REALTIME_OK, reason=REALTIME_WHY)
def test_reaction_times_in_real_time(bus_interface, bus_channels):
    """Wall-clock reaction times: trigger release, stale command (stopped, dropped, delayed, dead
    controller, among error frames), overpower."""
    if bus_interface in ("virtual", "vsis_local") and os.environ.get("VSIS_REALTIME_INPROCESS") != "1":
        pytest.skip("tester and emulator threads share one interpreter lock: in-process wall-clock timing on a "
                    "shared host is not a measurement (the multicast tier measures it between processes; "
                    "VSIS_REALTIME_INPROCESS=1 runs it here)")
    res = run(bus_channels, mode="realtime", ids=["IL-06", "IL-09", "IL-13", "FI-04", "FI-05", "FI-07", "FI-09"],
              params=REALTIME_INTERLOCK, verify=REALTIME_VERIFY)
    assert not failures(res), "\n".join(failures(res) + [n for s in res.scenarios for n in s.notes])
    p = REALTIME_INTERLOCK
    release = measured(res, "IL-06", "elevator Active cleared")
    assert len(release) == 2 and all(0.0 <= m <= 21.0 for m in release)
    stale = [m for sid in ("IL-09", "FI-04", "FI-05", "FI-07") for m in measured(res, sid, "elevator Active cleared")]
    assert len(stale) == 4 and all(p.cmd_timeout_ticks - 2 <= m <= p.cmd_timeout_ticks + 22 for m in stale)
    overpower = measured(res, "IL-13", "elevator Active cleared")
    assert len(overpower) == 1 and p.overpower_ticks - 4 <= overpower[0] <= p.overpower_ticks + 21


@pytest.mark.realtime
def test_a_target_that_stops_answering_fails_the_run_and_ends_it():
    import can

    from vsis_hil.verify.suite import run_suite
    from vsis_hil.verify.targets import emulator_target
    from vsis_hil.verify.tester import BusTester

    from tests.helpers.verify import PROTOCOL

    ch = {"fbw": {"interface": "vsis_local", "channel": "dead_fbw"},
          "sim": {"interface": "vsis_local", "channel": "dead_sim"}}
    tester = BusTester(PROTOCOL, {b: can.Bus(**kw) for b, kw in ch.items()}, mode="realtime")
    target = emulator_target(PROTOCOL, ch, mode="realtime")
    try:
        tester.start()
        target.start()
        tester.wait_target_ready(10.0)
        target.stop()
        res = run_suite(tester, target, InterlockParams(), scenarios=select(["IL-06", "IL-07", "IL-08"]))
    finally:
        tester.stop()
        tester.close()
    assert not res.passed and res.stopped_early
    assert [s.id for s in res.scenarios] == ["IL-06"]
    assert res.checks[-1].observed == "none from the target"


@pytest.mark.realtime
@pytest.mark.skipif(not REALTIME_OK, reason=REALTIME_WHY)
def test_the_shipped_servo_node_process_as_an_external_target(bus_interface, bus_channels, tmp_path, request):
    """`vsis-hil node servo`, started as the bench starts it, verified black-box (--target external).

    On UDP multicast its real-time loop falls behind (a node reads back its own frames there, and
    BusRunner's drain stops at the first frame its filter rejects: docs/verify.md, Findings), so it
    answers late and the checks fail; the emulator targets of the suite read through
    ReadFilteredBus and pass."""
    import subprocess
    import sys

    import can

    from servo_emulator.params import InterlockParams as IP
    from vsis_hil.schema import to_dict
    from vsis_hil.verify.controller import write_bench_config
    from vsis_hil.verify.suite import run_suite
    from vsis_hil.verify.targets import IN_PROCESS_INTERFACES, ExternalTarget
    from vsis_hil.verify.tester import BusTester

    from tests.helpers.verify import PROTOCOL

    if bus_interface in IN_PROCESS_INTERFACES:
        pytest.skip(f"vsis-hil node servo cannot join an in-process {bus_interface} bus")
    cfg = write_bench_config(tmp_path / "servo.yaml", bus_channels, interlock=to_dict(REALTIME_INTERLOCK))
    node = subprocess.Popen([sys.executable, "-m", "vsis_hil", "node", "servo", "--config", str(cfg)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    tester = BusTester(PROTOCOL, {b: can.Bus(**kw) for b, kw in bus_channels.items()}, mode="realtime")
    try:
        tester.start()
        tester.wait_target_ready(60.0)
        res = run_suite(tester, ExternalTarget(), IP(**to_dict(REALTIME_INTERLOCK)), verify=REALTIME_VERIFY,
                        scenarios=select(["IL-02", "IL-06", "IL-09", "IL-13", "IL-16", "FI-03"]))
    finally:
        tester.stop()
        tester.close()
        node.terminate()
        node.wait(timeout=10)
        node.stderr.close()
    assert not failures(res), "\n".join(failures(res))
    assert {s.id for s in res.scenarios if s.status == "pass"} >= {"IL-02", "IL-06", "IL-09", "IL-13", "IL-16"}
