"""The attack scenarios on authenticated frames (AT-06..AT-08) and the whole suite with authentication on.

With ``security.authentication`` the tester authenticates its genuine frames with the target's key
(its faults act below that layer, as a faulty node's would) and the forgeries of the attacks go
out without the key. Every attack must end released or disengaged with the reason its requirement
names; a target that does not verify the authenticators must fail them.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import pytest

from servo_emulator.params import InterlockParams
from vsis_hil.config import SecurityConfig
from vsis_hil.protocol.secoc import generate_key_file
from vsis_hil.verify import report

from tests.helpers.verify import REALTIME_INTERLOCK, REALTIME_OK, REALTIME_VERIFY, REALTIME_WHY, failures, measured, run

SECURED = ["AT-06", "AT-07", "AT-08"]
EVERY = ("SafetyPilotPanel", "ExperimenterTriggers", "VssSetting", "SurfaceCmd")


@pytest.fixture
def security(tmp_path):
    key = generate_key_file(tmp_path / "bench.key")
    return SecurityConfig(authentication=True, key_file=str(key), messages=EVERY)


def test_authenticated_attacks_end_released_or_disengaged_in_lockstep(bus_channels, security):
    res = run(bus_channels, mode="lockstep", ids=SECURED, power_cycle=False, security=security)
    assert not failures(res), "\n".join(failures(res))
    assert not [c for c in res.checks if c.status == "skip"]
    p = InterlockParams()
    # a forged frame (wrong MAC, or a stream continued without the key) reads as the stream lost at once
    assert measured(res, "AT-06", "elevator Active cleared") == [0.0, 0.0]
    assert measured(res, "AT-08", "without the key (from its first frame): elevator Active cleared") == [0.0]
    # an unauthenticated command is not applied: the command watchdog acts
    assert measured(res, "AT-08", "commands continued every 1 ms by a sender without the key: elevator") == \
        [p.cmd_timeout_ticks + 1]
    reasons = [c.observed.split(",")[1].strip() for c in res.checks
               if c.scenario in ("AT-06", "AT-08") and c.name.endswith("state and reason")]
    assert reasons == ["SP_PANEL_LOST", "EXP_STATION_LOST", "SP_PANEL_LOST", "COMMAND_STALE"]
    # the station forgery that armed at once without authentication, and the replays: nothing armed
    holds = [c for c in res.checks if "wrong MAC every" in c.name or "replay with authenticators" in c.name]
    assert len(holds) == 4 and all(c.status == "pass" for c in holds)
    md, junit = report.to_markdown(res), report.to_junit(res)
    suite = ET.fromstring(junit)
    assert suite.get("failures", suite.find(".//testsuite").get("failures")) == "0"
    names = " ".join(c.get("classname", "") + " " + c.get("name", "") for c in suite.iter("testcase"))
    for sid in SECURED:
        assert sid in md and sid in names


def test_a_target_that_does_not_verify_authenticators_fails_the_authenticated_attacks(bus_channels, security):
    """The tester authenticates, the emulator ignores the authenticators (plain E2E): the station
    forgery arms, the 1 ms replay arms, the continued panel stream keeps the servos ACTIVE, and the
    forged commands are applied. Each of AT-06..AT-08 fails."""
    res = run(bus_channels, mode="lockstep", ids=SECURED, power_cycle=False, security=security,
              target_security=None)
    failed = {c.scenario for c in res.checks if c.status == "fail"}
    assert failed == set(SECURED), "\n".join(f"{c.scenario} {c.name}: {c.observed}" for c in res.checks
                                             if c.status == "fail")
    assert not res.passed


@pytest.mark.slow
def test_the_whole_suite_passes_with_authentication_on(bus_channels, security):
    """Every requirement, fault case and attack with the crew's, the settings' and the command frames
    authenticated: the faults (below authentication) keep their reasons and timings, the attacks
    without the key fail at the target."""
    res = run(bus_channels, mode="lockstep", power_cycle=False, security=security)
    assert not failures(res), "\n".join(failures(res))
    assert not res.target_e2e_errors
    # without the key, what E2E alone let through (AT-02's free-running sender, AT-03's replay) arms nothing
    measured_rows = [c for c in res.checks if c.status == "measured" and c.scenario in ("AT-02", "AT-03")]
    rows = {c.name: c.observed for c in measured_rows}
    assert rows and all(("not armed" in v or v == "nothing armed") and "armed after" not in v for v in rows.values()), rows
    assert all(c.expected.startswith("authentication on") for c in measured_rows)


def test_without_authentication_the_authenticated_attacks_are_skipped_with_the_reason(bus_channels):
    res = run(bus_channels, mode="lockstep", ids=SECURED, power_cycle=False)
    skips = [c for c in res.checks if c.scenario in SECURED]
    assert skips and all(c.status == "skip" and "not authenticated" in c.observed for c in skips)
    assert res.passed
    assert "not authenticated (security.authentication" in report.to_markdown(res)


def test_cli_runs_the_authenticated_attacks_with_the_configured_key(tmp_path, capsys):
    from vsis_hil.cli import main

    key = generate_key_file(tmp_path / "k.key")
    junit = tmp_path / "v.xml"
    rc = main(["verify-interlocks", "--mode", "lockstep", "--only", "AT-06,AT-08", "--quiet",
               "--set", "security.authentication=true", "--set", f"security.key_file={key}",
               "--junit", str(junit)])
    out = capsys.readouterr()
    assert rc == 0, out.out + out.err
    text = junit.read_text()
    assert "AT-06" in text and "AT-08" in text and "failures=\"0\"" in text
    # a key file others may read is refused with an error line naming the key
    key.chmod(0o644)
    rc = main(["verify-interlocks", "--mode", "lockstep", "--only", "AT-06", "--quiet",
               "--set", "security.authentication=true", "--set", f"security.key_file={key}"])
    assert rc != 0 and "security.key_file" in capsys.readouterr().err


@pytest.mark.realtime
@pytest.mark.skipif(not REALTIME_OK, reason=REALTIME_WHY)
def test_authenticated_attacks_in_real_time(bus_interface, bus_channels, security):
    if bus_interface in ("virtual", "vsis_local") and os.environ.get("VSIS_REALTIME_INPROCESS") != "1":
        pytest.skip("tester and emulator threads share one interpreter lock: in-process wall-clock timing on a "
                    "shared host is not a measurement (VSIS_REALTIME_INPROCESS=1 runs it here)")
    res = run(bus_channels, mode="realtime", ids=SECURED, params=REALTIME_INTERLOCK, verify=REALTIME_VERIFY,
              power_cycle=False, security=security)
    assert not failures(res), "\n".join(failures(res) + [n for s in res.scenarios for n in s.notes])
    assert all(0.0 <= m <= 21.0 for m in measured(res, "AT-06", "elevator Active cleared"))
    p = REALTIME_INTERLOCK
    stale = measured(res, "AT-08", "commands continued every 1 ms by a sender without the key: elevator")
    assert len(stale) == 1 and p.cmd_timeout_ticks - 2 <= stale[0] <= p.cmd_timeout_ticks + 22
