"""The attack scenarios (AT-01..AT-05, vsis_hil/verify/attacks.py) against the servo emulator.

Lock-step runs are exact; every attack ends released or disengaged with the reason its requirement
names, and what E2E does not claim to stop is reported as ``measured`` (never as a pass). The two
receive-path mutants (vsis_hil.verify.receiver_mutants.RECEIVER_MUTANTS) must fail the attack scenarios, in
lock-step and in real time.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import pytest

from vsis_hil.verify import receiver_mutants
from servo_emulator.params import InterlockParams
from vsis_hil.verify import report

from tests.helpers.verify import REALTIME_INTERLOCK, REALTIME_OK, REALTIME_VERIFY, REALTIME_WHY, failures, measured, run

ATTACKS = ["AT-01", "AT-02", "AT-03", "AT-04", "AT-05"]
#: the attacks each receive-path mutant must fail (the scenario that rests on what it breaks)
CAUGHT_BY = {"accept_invalid_trigger_stream": "AT-01", "adopt_rejected_counter": "AT-02"}


def _inprocess_realtime(bus_interface: str) -> None:
    if bus_interface in ("virtual", "vsis_local") and os.environ.get("VSIS_REALTIME_INPROCESS") != "1":
        pytest.skip("tester and emulator threads share one interpreter lock: in-process wall-clock timing on a "
                    "shared host is not a measurement (VSIS_REALTIME_INPROCESS=1 runs it here)")


def test_attacks_end_released_or_disengaged_in_lockstep(bus_interface, bus_channels):
    res = run(bus_channels, mode="lockstep", ids=ATTACKS, power_cycle=False)
    assert not failures(res), "\n".join(failures(res))
    assert not res.target_e2e_errors
    p = InterlockParams()
    # a pre-empted panel frame is an E2E failure of the panel: the servos drop in its tick
    assert measured(res, "AT-01", "elevator Active cleared") == [0.0, 0.0, 0.0]
    # a second RUNNING heartbeat out of sequence leaves no valid heartbeat: lost at the timeout
    assert measured(res, "AT-04", "counter +7 (from the last valid one): elevator Active cleared") == \
        [p.heartbeat_timeout_ticks + 1]
    assert measured(res, "AT-04", "controller dead, its heartbeat continued")[:1] == [p.cmd_timeout_ticks + 1]
    # a format the interface cannot send (CAN FD on a classic SocketCAN bus) is skipped, with the reason
    skipped = [c for c in res.checks if c.scenario == "AT-05" and c.status == "skip"]
    assert all("cannot send" in c.observed for c in skipped) and len(skipped) <= (bus_interface == "socketcan")
    n = 2 - len(skipped)
    look = measured(res, "AT-05", "look-alike commands every 1 ms: elevator Active cleared")
    assert look == [p.cmd_timeout_ticks + 1] * n, look
    assert measured(res, "AT-05", "look-alike 'held' panel frames every 5 ms: elevator Active cleared") == [0.0] * n
    reasons = {c.observed.split(",")[1].strip() for c in res.checks
               if c.scenario == "AT-01" and c.name.endswith("state and reason")}
    assert reasons == {"SP_PANEL_LOST", "EXP_STATION_LOST"}
    # what E2E does not claim is measured, in every report format, and does not pass or fail the run
    rows = [c for c in res.checks if c.status == "measured"]
    assert {c.scenario for c in rows} == {"AT-02", "AT-03", "AT-04"}
    assert all("needs authentication" in c.expected for c in rows)
    assert res.passed and res.counts()["measured"] == len(rows) == 5
    md = report.to_markdown(res)
    assert "5 outcomes of attacks measured" in md and md.count("| measured |") == 5
    root = ET.fromstring(report.to_junit(res).split("\n", 1)[1])
    outcome = root.findall(".//testcase/properties/property[@name='outcome']")
    assert len(outcome) == 5 and int(root.get("failures")) == 0
    assert report.to_json(res)["counts"]["measured"] == 5


def test_free_running_rogue_in_sequence_with_the_station_arms(bus_channels):
    """The honest limit, measured: a rogue whose first 'held' frame is the one the station sends
    next takes the stream over at once (E2E sees one sender in sequence)."""
    res = run(bus_channels, mode="lockstep", ids=["AT-02"], power_cycle=False)
    row = next(c for c in res.checks if c.status == "measured")
    assert row.observed.split(";")[0] == "armed after 0 ms", row.observed


@pytest.mark.parametrize("name", sorted(receiver_mutants.RECEIVER_MUTANTS))
def test_receiver_mutant_fails_its_attack_in_lockstep(name):
    tag = name[:12]
    ch = {"fbw": {"interface": "vsis_local", "channel": f"atm_fbw_{tag}"},
          "sim": {"interface": "vsis_local", "channel": f"atm_sim_{tag}"}}
    res = run(ch, mode="lockstep", ids=ATTACKS, power_cycle=False)
    assert res.passed  # the shipped node, same channels
    res = run(ch, mode="lockstep", ids=ATTACKS, mutant=name, power_cycle=False)
    failed = {c.scenario for c in res.checks if c.status == "fail"}
    assert CAUGHT_BY[name] in failed, failures(res)
    assert set(receiver_mutants.RECEIVER_MUTANTS[name].breaks) <= set(res.failed_requirements())
    assert "receive path " + name in res.target


@pytest.mark.realtime
@pytest.mark.skipif(not REALTIME_OK, reason=REALTIME_WHY)
def test_attacks_in_real_time(bus_interface, bus_channels):
    _inprocess_realtime(bus_interface)
    res = run(bus_channels, mode="realtime", ids=ATTACKS, params=REALTIME_INTERLOCK, verify=REALTIME_VERIFY,
              power_cycle=False)
    assert not failures(res), "\n".join(failures(res) + [n for s in res.scenarios for n in s.notes])
    p = REALTIME_INTERLOCK
    hb = measured(res, "AT-04", "counter +7 (from the last valid one): elevator Active cleared")
    assert len(hb) == 1 and p.heartbeat_timeout_ticks - 2 <= hb[0] <= p.heartbeat_timeout_ticks + 22
    assert all(0.0 <= m <= 21.0 for m in measured(res, "AT-01", "elevator Active cleared"))


@pytest.mark.realtime
@pytest.mark.skipif(not REALTIME_OK, reason=REALTIME_WHY)
@pytest.mark.parametrize("name", sorted(receiver_mutants.RECEIVER_MUTANTS))
def test_receiver_mutant_fails_its_attack_in_real_time(bus_interface, bus_channels, name):
    _inprocess_realtime(bus_interface)
    res = run(bus_channels, mode="realtime", ids=[CAUGHT_BY[name]], params=REALTIME_INTERLOCK,
              verify=REALTIME_VERIFY, mutant=name, power_cycle=False)
    assert not res.passed
    assert any(c.status == "fail" and c.scenario == CAUGHT_BY[name] for c in res.checks), failures(res)


def test_cli_runs_a_receiver_mutant_and_refuses_it_for_mcdc(capsys):
    from vsis_hil.cli import main

    args = ["verify-interlocks", "--mode", "lockstep", "--only", "AT-02", "-i", "vsis_local", "-c", "atc_fbw,atc_sim"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert out.startswith("PASSED:") and "1 attack outcomes measured" in out
    assert main(args + ["--mutant", "adopt_rejected_counter"]) == 1
    out = capsys.readouterr().out
    assert out.startswith("FAILED:") and "receive path adopt_rejected_counter" in out
    assert main(["verify-interlocks", "--mcdc", "--mutant", "adopt_rejected_counter"]) == 1
    err = capsys.readouterr().err
    assert "error: --mutant: expected an interlock mutant with --mcdc" in err and "attack scenarios" in err
