#!/usr/bin/env python3
"""The experimenter's console during a real-time run: its update rate, and what it costs the run.

    VSIS_LOOPBACK_NS=1 bash ../shared/tools/loopback-ns python tools/bench_console.py [--duration 20] [--repeat 2]
        [--client browser|sse] [--screenshot docs/console.png]
    bash ../shared/tools/vcan-vm python tools/bench_console.py --interface socketcan --client sse

Each repeat runs the same real-time bench (executive placement, CAP 0.9, over udp_multicast inside
a loopback-only network namespace, or socketcan vcan0/vcan1) twice, alternating:

- without the console: the scripted experimenter station in the bench, the buses bridged;
- with it: ``vsis-hil bench --console`` (the console's own process is the experimenter station)
  and a client on the page that holds both experimenter triggers for the whole run, as a person
  would: ``--client browser`` (headless Chromium, the default when it and Selenium are installed:
  the page itself renders on the same two cores) or ``--client sse`` (a Python reader of the
  page's event stream).

It reports, min / median over the repeats: the executive's deadline misses, lateness p99, tick
compute p50 / p99 and engaged time (``summary.json``); for the console run also the page's updates
per second (the page's own counter with the browser, the stream's events with ``sse``) over the
run, its lowest one-second figure, and the strips' rows per second.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent


def _config(tmp: Path, interface: str, duration: float) -> Path:
    if interface == "udp_multicast":
        buses = {"fbw": {"interface": "udp_multicast", "channel": "239.74.163.61", "kwargs": {"port": 44161}},
                 "sim": {"interface": "udp_multicast", "channel": "239.74.163.62", "kwargs": {"port": 44162}}}
    else:
        buses = {"fbw": {"interface": "socketcan", "channel": "vcan0"}, "sim": {"interface": "socketcan", "channel": "vcan1"}}
    cfg = {"buses": buses, "control": {"settings": {"cap": 0.9, "zeta_q": 0.5}},
           "scenario": {"duration_s": duration}, "deployment": {"mode": "realtime", "placement": "executive"}}
    path = tmp / "bench.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _bench(cfg: Path, out: Path, console: bool) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "vsis_hil", "bench", "--config", str(cfg), "--out", str(out), "--quiet",
           "--no-figures", "--json"]
    if console:
        cmd += ["--console", "--console-port", "0"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)


class _Stderr:
    """The bench's stderr, read in a thread; the console's URL once announced."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.lines: list[str] = []
        self.url: str | None = None
        self.found = threading.Event()
        threading.Thread(target=self._read, args=(proc,), daemon=True).start()

    def _read(self, proc) -> None:
        for line in proc.stderr:
            self.lines.append(line.rstrip())
            m = re.search(r"experimenter's console: (http://\S+)", line)
            if m:
                self.url = m.group(1)
                self.found.set()


def _post(url: str, body: dict) -> None:
    req = urllib.request.Request(url, data=json.dumps(body).encode(), headers={"Content-Type": "application/json"},
                                 method="POST")
    with urllib.request.urlopen(req, timeout=5) as r:
        r.read()


def _client_sse(url: str, proc: subprocess.Popen) -> dict:
    """Hold both triggers through the API; count the stream's events per second while the run runs."""
    client = "bench-console"
    _post(url + "api/claim", {"client": client})
    per_s: dict[int, int] = {}
    rows = []
    stop = threading.Event()

    def hold() -> None:
        while not stop.is_set():
            for axis in ("pitch", "roll"):
                try:
                    _post(url + "api/trigger", {"client": client, "axis": axis, "held": True})
                except OSError:
                    return
            stop.wait(0.2)
    threading.Thread(target=hold, daemon=True).start()
    try:
        with urllib.request.urlopen(url + f"api/stream?client={client}", timeout=10) as r:
            while proc.poll() is None:
                line = r.readline()
                if not line:
                    break
                if not line.startswith(b"data: "):
                    continue
                st = json.loads(line[6:])
                if st["status"]["t"] is not None and not st["status"]["run_ended"]:
                    sec = int(time.monotonic())
                    per_s[sec] = per_s.get(sec, 0) + 1
                    rows.append((time.monotonic(), st["status"]["rows"]))
    except OSError:
        pass
    finally:
        stop.set()
    return _rates(list(per_s.values())[1:-1], rows)


def _client_browser(url: str, proc: subprocess.Popen, duration: float = 0.0, screenshot: str | None = None) -> dict:
    """Open the page in headless Chromium, hold both triggers, read the page's own update counter.

    With ``screenshot``: change CAP to 0.45 half-way through the run (from the keyboard, the hand
    on the triggers) and save the page 2 s before the end."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    opts = webdriver.ChromeOptions()
    opts.binary_location = shutil.which("chromium")
    for a in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--disable-gpu", "--window-size=1600,1250"):
        opts.add_argument(a)
    driver = webdriver.Chrome(service=Service(shutil.which("chromedriver")), options=opts)
    hz, rows = [], []
    changed = shot = False
    try:
        driver.get(url)
        end = time.monotonic() + 30
        while driver.find_element(By.ID, "role").text != "in control" and time.monotonic() < end:
            time.sleep(0.1)
        ActionChains(driver).click_and_hold(driver.find_element(By.ID, "trigger-both")).perform()
        while proc.poll() is None:
            state = driver.execute_script(
                "return [document.getElementById('updates-hz').textContent, last && last.status.t, "
                "last && last.status.run_ended, last && last.status.rows];")
            if state[1] is not None and not state[2]:
                hz.append(int(state[0]))
                rows.append((time.monotonic(), state[3]))
                if screenshot and not changed and state[1] >= duration / 2:
                    driver.find_element(By.ID, "set-CAP").send_keys("0.45", Keys.ENTER)
                    time.sleep(0.3)
                    driver.find_element(By.ID, "commit").send_keys(Keys.ENTER)
                    changed = True
                if screenshot and not shot and state[1] >= duration - 2.0:
                    driver.save_screenshot(screenshot)
                    shot = True
            time.sleep(1.0)
    finally:
        driver.quit()
    return _rates(hz[2:-1], rows)


def _rates(per_s: list[int], rows: list[tuple[float, int]]) -> dict:
    if not per_s:
        return {"updates_hz": None, "updates_min_hz": None, "rows_hz": None}
    rows_hz = (rows[-1][1] - rows[0][1]) / (rows[-1][0] - rows[0][0]) if len(rows) > 1 and rows[-1][0] > rows[0][0] else None
    return {"updates_hz": statistics.median(per_s), "updates_min_hz": min(per_s), "rows_hz": rows_hz}


def run_once(tmp: Path, cfg: Path, console: bool, client: str, k: int, duration: float = 0.0,
             screenshot: str | None = None) -> dict:
    out = tmp / f"{'console' if console else 'plain'}-{k}"
    proc = _bench(cfg, out, console)
    err = _Stderr(proc)
    page: dict = {}
    if console:
        if not err.found.wait(120):
            proc.kill()
            raise SystemExit("the bench announced no console:\n" + "\n".join(err.lines[-20:]))
        page = (_client_browser(err.url, proc, duration, screenshot) if client == "browser"
                else _client_sse(err.url, proc))
    stdout, _ = proc.communicate(timeout=600)
    if proc.returncode != 0:
        raise SystemExit(f"bench failed ({proc.returncode}):\n" + "\n".join(err.lines[-20:]))
    s = json.loads(stdout)
    t = s["executive"]["timing"]
    row = {"misses": t["deadline_miss_rate"], "p99_late_us": t["jitter_p99_us"], "compute_p50_us": t["compute_p50_us"],
           "compute_p99_us": t["compute_p99_us"], "skipped": t["ticks_skipped"], "engaged_s": s["metrics"].get("engaged_s"),
           "log": s["log"]["status"]}
    if console:
        row.update(page)
        cs = out / "console.json"
        if cs.exists():
            ct = json.loads(cs.read_text()).get("timing", {})
            row["console_loop_misses"] = ct.get("deadline_miss_rate")
    return row


def _mm(vals, fmt):
    vals = [v for v in vals if v is not None]
    if not vals:
        return "-"
    return f"{fmt(min(vals))} / {fmt(statistics.median(vals))}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--interface", choices=("udp_multicast", "socketcan"), default="udp_multicast")
    ap.add_argument("--duration", type=float, default=20.0, help="simulated (= wall) seconds per run")
    ap.add_argument("--repeat", type=int, default=2)
    have_browser = shutil.which("chromium") and shutil.which("chromedriver")
    try:
        import selenium  # noqa: F401
    except ImportError:
        have_browser = False
    ap.add_argument("--client", choices=("browser", "sse"), default="browser" if have_browser else "sse")
    ap.add_argument("--json", action="store_true", help="print the runs as JSON")
    ap.add_argument("--screenshot", metavar="PNG", help="browser client: save the page near the end of the last "
                                                       "console run (CAP changed to 0.45 half-way), e.g. docs/console.png")
    args = ap.parse_args()
    if args.interface == "udp_multicast" and os.environ.get("VSIS_LOOPBACK_NS") != "1":
        raise SystemExit("udp_multicast only inside a loopback-only network namespace: "
                         "VSIS_LOOPBACK_NS=1 bash ../shared/tools/loopback-ns python tools/bench_console.py ...")
    runs: dict[str, list[dict]] = {"without console": [], "with console": []}
    with tempfile.TemporaryDirectory(prefix="vsis-console-bench-") as tmp:
        tmp = Path(tmp)
        cfg = _config(tmp, args.interface, args.duration)
        for k in range(args.repeat):
            for label, console in (("without console", False), ("with console", True)):
                shot = args.screenshot if console and k == args.repeat - 1 else None
                r = run_once(tmp, cfg, console, args.client, k, args.duration, shot)
                runs[label].append(r)
                print(f"{label} #{k + 1}: {json.dumps(r)}", file=sys.stderr, flush=True)
    if args.json:
        print(json.dumps(runs, indent=1))
        return
    pct = lambda v: f"{v:.2%}"  # noqa: E731
    num = lambda v: f"{v:.0f}"  # noqa: E731
    one = lambda v: f"{v:.1f}"  # noqa: E731
    print(f"real time, executive, {args.interface}, {args.duration:g} s, client {args.client}; min / median of {args.repeat}")
    print(f"{'measure':40s} {'without console':>22s} {'with console':>22s}")
    for key, label, f in (("misses", "deadline misses", pct), ("p99_late_us", "tick lateness p99 [us]", num),
                          ("compute_p50_us", "tick compute p50 [us]", num), ("compute_p99_us", "tick compute p99 [us]", num),
                          ("skipped", "ticks skipped", num), ("engaged_s", "engaged [s]", one)):
        print(f"{label:40s} {_mm([r[key] for r in runs['without console']], f):>22s} "
              f"{_mm([r[key] for r in runs['with console']], f):>22s}")
    for key, label, f in (("updates_hz", "page updates per second (median of run)", one),
                          ("updates_min_hz", "page updates, lowest second", one), ("rows_hz", "strip rows per second", one),
                          ("console_loop_misses", "console station loop misses", pct)):
        print(f"{label:40s} {'-':>22s} {_mm([r.get(key) for r in runs['with console']], f):>22s}")


if __name__ == "__main__":
    main()
