"""Reports of a verification run: JSON document, Markdown, JUnit XML.

Every format lists every check with its requirement id, scenario, expected, observed, measured time
and result, so a report can be filed with a flight-test readiness review as it is; the Markdown adds
a per-requirement summary and a table of the measured reaction times.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from typing import Any

from vsis_hil.schema import to_dict
from vsis_hil.verify.suite import Check, SuiteResult

__all__ = ["to_json", "to_markdown", "to_junit", "summary_rows", "timing_rows"]

_MARK = {"pass": "PASS", "fail": "FAIL", "skip": "skip", "measured": "measured"}


def _num(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), 3)


def to_json(res: SuiteResult) -> dict[str, Any]:
    """The run as one JSON-able document."""
    return {
        "passed": res.passed,
        "counts": res.counts(),
        "failed_requirements": res.failed_requirements(),
        "target": res.target, "mode": res.mode, "interface": res.interface,
        "latency_ms": res.latency_ms, "duration_s": round(res.duration_s, 3), "stopped_early": res.stopped_early,
        "interlock": to_dict(res.interlock), "verify": to_dict(res.verify),
        "target_e2e_errors": dict(res.target_e2e_errors),
        "scenarios": [{
            "id": s.id, "title": s.title, "requirements": list(s.requirements), "status": s.status,
            "attempts": s.attempts, "notes": list(s.notes), "duration_s": round(s.duration_s, 3),
            "checks": [{"requirement": c.requirement, "check": c.name, "expected": c.expected,
                        "observed": c.observed, "measured_ms": _num(c.measured_ms),
                        "window_ms": None if c.window_ms is None else [_num(c.window_ms[0]), _num(c.window_ms[1])],
                        "status": c.status} for c in s.checks],
        } for s in res.scenarios],
    }


def summary_rows(res: SuiteResult) -> list[list[Any]]:
    """Per requirement: scenarios, checks passed / run / skipped, result."""
    by_req: dict[str, list[Check]] = {}
    scen: dict[str, set] = {}
    for s in res.scenarios:
        for c in s.checks:
            by_req.setdefault(c.requirement, []).append(c)
            scen.setdefault(c.requirement, set()).add(s.id)
    rows = []
    for req in sorted(by_req):
        cs = by_req[req]
        n_pass = sum(c.status == "pass" for c in cs)
        n_fail = sum(c.status == "fail" for c in cs)
        n_skip = sum(c.status == "skip" for c in cs)
        status = "FAIL" if n_fail else ("skip" if n_skip == len(cs) else "PASS")
        rows.append([req, ", ".join(sorted(scen[req])), f"{n_pass}/{n_pass + n_fail}", n_skip, status])
    return rows


def timing_rows(res: SuiteResult) -> list[list[Any]]:
    """The timed checks: requirement, what, window, measured."""
    rows = []
    for s in res.scenarios:
        for c in s.checks:
            if c.window_ms is not None and c.measured_ms is not None and c.status != "skip":
                lo, hi = c.window_ms
                rows.append([c.requirement, c.name, f"{lo:.1f}..{hi:.1f}", f"{c.measured_ms:.1f}", _MARK[c.status]])
    return rows


def _md_cell(x: Any) -> str:
    return "" if x is None else str(x).replace("|", "\\|").replace("\n", " ")


def _md_table(headers: list[str], rows: list[list[Any]]) -> str:
    out = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    out += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def to_markdown(res: SuiteResult) -> str:
    """A Markdown report: verdict, parameters, per-requirement summary, timings, every check."""
    n = res.counts()
    p = res.interlock
    lines = [
        "# Interlock verification report",
        "",
        f"**{'PASSED' if res.passed else 'FAILED'}**: {n['pass']} checks passed, {n['fail']} failed, "
        f"{n['skip']} skipped" + (f", {n['measured']} outcomes of attacks measured (not claimed)"
                                  if n["measured"] else "") + (f"; failed requirements: {', '.join(res.failed_requirements())}"
                                  if res.failed_requirements() else "") + ".",
        "",
        f"* target: {res.target}",
        f"* time mode: {res.mode}, interface: {res.interface or 'as configured'}, latency allowance "
        f"{res.latency_ms:g} ms, run time {res.duration_s:.1f} s" + (" (stopped at the first failure)"
                                                                     if res.stopped_early else ""),
        f"* thresholds expected of the target: command timeout {p.cmd_timeout_ticks} ticks, heartbeat timeout "
        f"{p.heartbeat_timeout_ticks} ticks, E2E limit {p.e2e_error_limit} in {p.e2e_window_ticks} ticks, "
        f"overpower {p.overpower_ticks} ticks, stick deadband {p.stick_deadband_deg:g} deg",
    ]
    if res.target_e2e_errors:
        lines.append("* the target's own frames failed their E2E check: "
                     + ", ".join(f"{k} {v}" for k, v in res.target_e2e_errors.items()))
    lines += ["", "## Requirements", "",
              _md_table(["requirement", "scenarios", "checks passed", "skipped", "result"], summary_rows(res)),
              "", "## Measured times", "",
              _md_table(["requirement", "check", "window ms", "measured ms", "result"], timing_rows(res)),
              "", "## Checks", ""]
    rows = []
    for s in res.scenarios:
        for c in s.checks:
            rows.append([c.requirement, s.id, c.name, c.expected, c.observed,
                         "" if c.measured_ms is None else f"{c.measured_ms:.1f}", _MARK[c.status]])
    lines.append(_md_table(["requirement", "scenario", "check", "expected", "observed", "measured ms", "result"], rows))
    notes = [(s.id, n) for s in res.scenarios for n in s.notes]
    if notes:
        lines += ["", "## Notes", ""] + [f"* {sid}: {note}" for sid, note in notes]
    return "\n".join(lines) + "\n"


def to_junit(res: SuiteResult) -> str:
    """JUnit XML: one test suite per scenario, one test case per check."""
    root = ET.Element("testsuites", name="vsis-hil verify-interlocks", tests=str(len(res.checks)),
                      failures=str(res.counts()["fail"]), skipped=str(res.counts()["skip"]),
                      time=f"{res.duration_s:.3f}")
    for s in res.scenarios:
        n_fail = sum(c.status == "fail" for c in s.checks)
        n_skip = sum(c.status == "skip" for c in s.checks)
        suite = ET.SubElement(root, "testsuite", name=f"{s.id} {s.title}", tests=str(len(s.checks)),
                              failures=str(n_fail), skipped=str(n_skip), time=f"{s.duration_s:.3f}")
        props = ET.SubElement(suite, "properties")
        ET.SubElement(props, "property", name="requirements", value=", ".join(s.requirements))
        ET.SubElement(props, "property", name="attempts", value=str(s.attempts))
        ET.SubElement(props, "property", name="mode", value=res.mode)
        for c in s.checks:
            case = ET.SubElement(suite, "testcase", classname=f"{c.requirement}.{s.id}", name=c.name, time="0")
            text = f"expected {c.expected}; observed {c.observed}"
            if c.measured_ms is not None:
                text += f"; measured {c.measured_ms:.1f} ms"
            if c.status == "fail":
                ET.SubElement(case, "failure", message=text[:500], type="RequirementViolated").text = text
            elif c.status == "skip":
                ET.SubElement(case, "skipped", message=c.observed[:500])
            elif c.status == "measured":
                # an outcome recorded, not a requirement: JUnit has no such verdict, so a property
                # marks it and the text says what was measured
                cprops = ET.SubElement(case, "properties")
                ET.SubElement(cprops, "property", name="outcome", value="measured")
                ET.SubElement(case, "system-out").text = "measured (not claimed): " + text
            else:
                ET.SubElement(case, "system-out").text = text
        if s.notes:
            ET.SubElement(suite, "system-out").text = "\n".join(s.notes)
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
