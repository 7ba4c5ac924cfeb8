"""Reports (Markdown, JUnit XML, JSON) and the command line: contents, formats, exit status."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import pytest

from vsis_hil.cli import main
from vsis_hil.protocol import load_protocol
from vsis_hil.verify import report
from vsis_hil.verify.targets import EmulatorThread

from tests.helpers.verify import REALTIME_INTERLOCK, run


def _ch(tag):
    return {"fbw": {"interface": "vsis_local", "channel": f"r_fbw_{tag}"},
            "sim": {"interface": "vsis_local", "channel": f"r_sim_{tag}"}}


@pytest.fixture(scope="module")
def results():
    return (run(_ch("ok"), ids=["IL-06", "IL-12"]),
            run(_ch("bad"), ids=["IL-06"], mutant="ignore_sp_trigger_pitch"))


def test_markdown_report(results):
    ok, bad = results
    md = report.to_markdown(ok)
    assert md.startswith("# Interlock verification report\n\n**PASSED**: 13 checks passed, 0 failed, 0 skipped.")
    assert "| IL-06 | IL-06 | 6/6 | 0 | PASS |" in md
    assert "| IL-06 | sp pitch released: elevator Active cleared | 0.0..0.0 | 0.0 | PASS |" in md
    assert "command timeout 3 ticks, heartbeat timeout 300 ticks" in md
    md = report.to_markdown(bad)
    assert "**FAILED**" in md and "failed requirements: IL-06" in md
    assert "| IL-06 | IL-06 | sp pitch released: state and reason | DECLUTCHED, SP_TRIGGER_RELEASED, latched 0 |" in md


def test_junit_report(results):
    ok, bad = results
    root = ET.fromstring(report.to_junit(bad))
    assert root.tag == "testsuites" and int(root.get("tests")) == len(bad.checks)
    assert int(root.get("failures")) == bad.counts()["fail"] > 0
    cases = root.findall("./testsuite/testcase")
    assert len(cases) == len(bad.checks)
    failed = [c for c in cases if c.find("failure") is not None]
    assert len(failed) == bad.counts()["fail"]
    assert all(c.get("classname") == "IL-06.IL-06" for c in cases)
    assert "expected DECLUTCHED, SP_TRIGGER_RELEASED, latched 0; observed" in failed[0].find("failure").text
    root = ET.fromstring(report.to_junit(ok))
    assert root.get("failures") == "0" and len(root.findall("./testsuite")) == 2


def test_json_report(results):
    ok, bad = results
    data = json.loads(json.dumps(report.to_json(bad)))
    assert data["passed"] is False and data["failed_requirements"] == ["IL-06"]
    assert data["interlock"]["cmd_timeout_ticks"] == 3
    sc = data["scenarios"][0]
    assert sc["id"] == "IL-06" and sc["status"] == "fail"
    assert {"requirement", "check", "expected", "observed", "measured_ms", "window_ms", "status"} == set(sc["checks"][0])
    assert report.to_json(ok)["counts"] == {"pass": 13, "fail": 0, "skip": 0, "measured": 0}


def test_cli_run_writes_reports_and_sets_the_exit_status(capsys, tmp_path):
    md, xml = tmp_path / "v.md", tmp_path / "v.xml"
    args = ["verify-interlocks", "--mode", "lockstep", "--only", "IL-07,FI-03", "-i", "vsis_local", "-c",
            "cli_fbw,cli_sim", "--report", str(md), "--junit", str(xml), "--json"]
    assert main(args) == 0
    data = json.loads(capsys.readouterr().out)
    # a requirement id selects every scenario resting on it (AT-06 skips its checks without authentication)
    assert data["passed"] and [s["id"] for s in data["scenarios"]] == ["IL-07", "FI-03", "AT-01", "AT-06"]
    assert "**PASSED**" in md.read_text()
    assert ET.parse(xml).getroot().get("failures") == "0"
    assert main(args[:-1] + ["--mutant", "ignore_exp_trigger_roll"]) == 1
    out = capsys.readouterr().out
    assert out.startswith("FAILED:") and "IL-07" in out and "not passed:" in out


def test_cli_list_and_bad_arguments(capsys):
    assert main(["verify-interlocks", "--list", "--json"]) == 0
    ids = [s["id"] for s in json.loads(capsys.readouterr().out)["scenarios"]]
    assert ids[:18] == [f"IL-{i:02d}" for i in range(1, 19)] and "FI-08" in ids
    assert main(["verify-interlocks", "--only", "IL-99", "--list"]) == 1
    assert "--only: expected scenario or requirement ids" in capsys.readouterr().err
    assert main(["verify-interlocks", "--target", "external", "--mutant", "ignore_e2e"]) == 1
    assert "--mutant: expected only with --target emulator" in capsys.readouterr().err


def test_cli_external_target_nothing_answers(capsys):
    assert main(["verify-interlocks", "--target", "external", "-i", "vsis_local", "-c", "ext0_fbw,ext0_sim",
                 "--startup-timeout", "0.3", "--only", "IL-06"]) == 1
    assert "nothing answers on the bus" in capsys.readouterr().err


@pytest.mark.realtime
def test_cli_external_target_black_box(capsys):
    """--target external tests whatever answers: here an emulator the test started itself; the
    checks that need the emulator's own ports (power cycle, servo fault) are skipped with the reason."""
    ch = _ch("ext")
    box = EmulatorThread(load_protocol(), ch, mode="realtime", interlock=REALTIME_INTERLOCK)
    box.start()
    try:
        code = main(["verify-interlocks", "--target", "external", "-i", "vsis_local", "-c",
                     f"{ch['fbw']['channel']},{ch['sim']['channel']}", "--only", "IL-12,IL-06", "--json",
                     "--set", "interlock.cmd_timeout_ticks=25", "--latency-ms", "20", "--retries", "4"])
    finally:
        box.stop()
    data = json.loads(capsys.readouterr().out)
    assert code == 0, [c for s in data["scenarios"] for c in s["checks"] if c["status"] == "fail"]
    il12 = next(s for s in data["scenarios"] if s["id"] == "IL-12")
    assert il12["status"] == "skip" and "no servo-fault injection" in il12["checks"][0]["observed"]
    assert data["target"] == "external"
