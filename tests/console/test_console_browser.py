"""The experimenter's console in a real browser (browser tier: headless Chromium, udp_multicast).

A paced lock-step bench runs with ``--console``: its experimenter station is ``vsis-hil console`` in
its own process on udp_multicast buses (inside the loopback-only namespace .ci/run starts). The
test flies the experiment from the page as a person would: it holds both experimenter triggers
until the interlock is ACTIVE, tries an out-of-range CAP (refused, with the reason, nothing
staged), changes CAP from 0.9 to 0.45 and commits, reads the acknowledgement and the value in force
on the page, sees that a second page is read-only, lets go of the triggers (the axis disarms), and
finds the controller's new setting in the run's MCAP log.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from tests.helpers.tiers import BROWSER_OK, BROWSER_WHY, MULTICAST_OK, MULTICAST_WHY

pytestmark = [pytest.mark.browser,
              pytest.mark.skipif(not BROWSER_OK, reason=BROWSER_WHY),
              pytest.mark.skipif(not MULTICAST_OK, reason=MULTICAST_WHY)]

ROOT = Path(__file__).resolve().parents[2]
#: where README's screenshot is written when VSIS_CONSOLE_SCREENSHOT names a file
SCREENSHOT = os.environ.get("VSIS_CONSOLE_SCREENSHOT")


def _config(tmp_path: Path, duration_s: float) -> Path:
    cfg = {"buses": {"fbw": {"interface": "udp_multicast", "channel": "239.74.163.51", "kwargs": {"port": 44150}},
                     "sim": {"interface": "udp_multicast", "channel": "239.74.163.52", "kwargs": {"port": 44151}}},
           "control": {"settings": {"cap": 0.9, "zeta_q": 0.5}},
           "scenario": {"duration_s": duration_s}}
    path = tmp_path / "console-bench.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    import shutil

    opts = webdriver.ChromeOptions()
    opts.binary_location = shutil.which("chromium")
    for a in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--disable-gpu", "--window-size=1600,1250"):
        opts.add_argument(a)
    return webdriver.Chrome(service=Service(shutil.which("chromedriver")), options=opts)


class _Bench:
    """``vsis-hil bench --console`` in a subprocess; its stderr collected, the console's URL found."""

    def __init__(self, cfg: Path, out: Path, duration_s: float) -> None:
        cmd = [sys.executable, "-m", "vsis_hil", "bench", "--config", str(cfg), "--console", "--console-port", "0",
               "--pace", "1", "--out", str(out), "--quiet", "--no-figures", "--json"]
        env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        self.lines: list[str] = []
        self.url: str | None = None
        self.found = threading.Event()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            self.lines.append(line.rstrip())
            m = re.search(r"experimenter's console: (http://\S+)", line)
            if m:
                self.url = m.group(1)
                self.found.set()

    def stderr(self) -> str:
        return "\n".join(self.lines[-30:])


def _wait(what: str, cond, timeout_s: float, bench: _Bench):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        v = cond()
        if v:
            return v
        assert bench.proc.poll() is None, f"the bench ended while waiting for {what}:\n{bench.stderr()}"
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}\n{bench.stderr()}")


def test_fly_the_experiment_from_the_console(tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    # a screenshot for the docs wants the task under way (it starts at 5 s)
    duration_s = 13.0 if SCREENSHOT else 4.0
    out = tmp_path / "run"
    bench = _Bench(_config(tmp_path, duration_s), out, duration_s)
    driver = None
    try:
        assert bench.found.wait(120), f"the bench announced no console:\n{bench.stderr()}"
        driver = _browser()
        driver.get(bench.url)
        text = lambda id_: driver.find_element(By.ID, id_).text  # noqa: E731
        _wait("control of the console", lambda: text("role") == "in control", 20, bench)
        # the settings in force at the start: the configuration's
        _wait("the settings in force", lambda: text("inforce-CAP").startswith("0.9"), 30, bench)

        # press and hold both experimenter triggers; the safety pilot's panel (scripted) holds its own
        trig = driver.find_element(By.ID, "trigger-both")
        ActionChains(driver).click_and_hold(trig).perform()
        _wait("the interlock ACTIVE", lambda: text("interlock-state") == "ACTIVE", 120, bench)
        assert text("armed-pitch") == "yes" and text("armed-roll") == "yes"

        # an out-of-range CAP: refused with the reason, nothing staged (keyboard only: the hand on
        # the trigger stays where it is)
        cap = driver.find_element(By.ID, "set-CAP")
        cap.send_keys("20", Keys.ENTER)
        _wait("the refusal", lambda: "expected <= 10" in text("err-CAP"), 10, bench)
        assert "refused" in text("stage-error") and "CAP" in text("stage-error")
        assert text("staged") == "nothing"
        # CAP 0.9 -> 0.45, staged and committed as one transaction
        cap.clear()
        cap.send_keys("0.45", Keys.ENTER)
        _wait("CAP staged", lambda: text("staged") == "CAP = 0.45", 10, bench)
        assert text("err-CAP") == ""
        driver.find_element(By.ID, "commit").send_keys(Keys.ENTER)

        def acks():  # (setting, status, text) of each acknowledgement on the page, newest first
            return driver.execute_script(
                "return [...document.querySelectorAll('#ack-list li.ack')]"
                ".map((li) => [li.dataset.setting, li.dataset.status, li.textContent]);")

        ack = _wait("the COMMIT's acknowledgement",
                    lambda: [a for a in acks() if a[0] == "COMMIT" and a[1] == "APPLIED"], 60, bench)
        assert "CAP = 0.45" in ack[0][2]
        assert [a[1] for a in acks() if a[0] == "CAP"] == ["STAGED"]
        _wait("CAP 0.45 in force", lambda: text("inforce-CAP").startswith("0.45"), 10, bench)
        assert "applied at t =" in text("inforce-CAP")
        assert "APPLIED" in text("transaction")
        assert int(text("updates-hz")) >= 10, "the page's updates fell below 10 per second"

        assert text("interlock-state") == "ACTIVE"
        if SCREENSHOT:
            def run_time():
                m = re.match(r"t = ([0-9.]+) s", text("run-time"))
                return m and float(m.group(1)) >= duration_s - 1.0
            _wait("the end of the run for the screenshot", run_time, 600, bench)
            driver.save_screenshot(SCREENSHOT)

        # letting go of the triggers disarms
        ActionChains(driver).release(trig).perform()
        _wait("the release's disengage", lambda: "EXP_TRIGGER_RELEASED" in text("disengages"), 60, bench)
        assert text("armed-pitch") == "no" and text("armed-roll") == "no"

        # a second page on the same console watches but may not act
        driver.switch_to.new_window("tab")
        driver.get(bench.url)
        _wait("the second page read-only", lambda: text("role") == "READ-ONLY", 20, bench)
        assert "another page has control" in text("readonly-banner")
        assert not driver.find_element(By.ID, "commit").is_enabled()
        assert not driver.find_element(By.ID, "trigger-pitch").is_enabled()
    finally:
        if driver is not None:
            driver.quit()
        try:
            stdout, _ = bench.proc.communicate(timeout=180)
        except subprocess.TimeoutExpired:
            bench.proc.kill()
            stdout, _ = bench.proc.communicate()
    assert bench.proc.returncode == 0, bench.stderr()
    summary = json.loads(stdout)
    assert summary["nodes"]["controller"]["final_settings"]["cap"] == pytest.approx(0.45)

    from vsis_hil.mcaplog.reader import McapLog

    log = McapLog(out / "run.mcap")
    answers = [m.data for m in log.messages(topics=["/events/controller"]) if m.data.get("name") == "setting"]
    assert [(a["setting_id"], a["status"]) for a in answers] == [(1, "STAGED"), (255, "APPLIED")], answers
    assert answers[0]["value"] == pytest.approx(0.45)
    frames = [m.data for m in log.messages(topics=["/can/fbw/VssSetting"])]
    assert [(f["SettingId"], round(f["Value"], 6)) for f in frames] == [(1, 0.45), (255, 0.0)]
