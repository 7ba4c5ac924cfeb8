"""``vsis-hil bench --console``: the run's experimenter station is the console, in its own process."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import threading
from pathlib import Path

import yaml

from vsis_hil.errors import ConfigError, NodeError

__all__ = ["with_console", "start_console", "ConsoleProcess"]


def with_console(cfg):
    """``cfg`` with the experimenter external (the console answers for EXP_STATION); refuses buses
    that another process cannot reach."""
    local = [b for b, c in cfg.buses.items() if c.interface in ("vsis_local", "virtual")]
    if local:
        raise ConfigError("--console", f"expected a cross-process bus interface for the console's own process "
                                       f"(-i socketcan -c vcan0,vcan1; -i udp_multicast inside a private network "
                                       f"namespace; a CAN adapter), got buses.{local[0]}.interface "
                                       f"{cfg.buses[local[0]].interface!r} (in-process only)")
    external = tuple(cfg.deployment.external)
    if "experimenter" not in external:
        external = external + ("experimenter",)
    return dataclasses.replace(cfg, deployment=dataclasses.replace(cfg.deployment, external=external))


class ConsoleProcess:
    """A running ``vsis-hil console``: its URL, and :meth:`stop`."""

    def __init__(self, proc: subprocess.Popen, url: str, err_path: Path) -> None:
        self.proc = proc
        self.url = url
        self.err_path = err_path

    def stop(self, timeout_s: float = 5.0) -> int | None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=timeout_s)
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        return self.proc.returncode


def start_console(cfg, out: Path, *, port: int = 8080, ready_timeout_s: float = 60.0,
                  announce=sys.stderr, trim_info=None, open_browser: bool = True) -> ConsoleProcess:
    """Start ``vsis-hil console`` on ``cfg``'s buses for this run (its configuration, summary and
    stderr go into ``out``); returns once it serves its page, opened in the desktop's browser when
    there is a desktop and ``open_browser``. ``trim_info``: the run's (its K_theta and T_theta2 give
    the console's pitch-rate reference the controller's)."""
    from vsis_hil.config import effective_config

    ref = cfg.control.reference
    if trim_info is not None and (ref.k_theta is None or ref.t_theta2_s is None):
        ref = dataclasses.replace(ref, k_theta=ref.k_theta if ref.k_theta is not None else trim_info.k_theta,
                                  t_theta2_s=ref.t_theta2_s if ref.t_theta2_s is not None else trim_info.t_theta2_s)
        cfg = dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, reference=ref))

    cfg_path = out / "console-config.yaml"
    cfg_path.write_text(yaml.safe_dump(effective_config(cfg), sort_keys=False))
    err_path = out / "console.err"
    cmd = [sys.executable, "-m", "vsis_hil", "console", "--config", str(cfg_path), "--port", str(port),
           "--mode", cfg.deployment.mode, "--summary", str(out / "console.json"), "--parent-pid", str(os.getpid())]
    with open(err_path, "wb") as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True)
    lines: list[str] = []

    def read() -> None:
        line = proc.stdout.readline()
        if line:
            lines.append(line.strip())
    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    reader.join(ready_timeout_s)
    if not lines or not lines[0].startswith("console: "):
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=5)
        tail = err_path.read_text(errors="replace").strip().splitlines()
        raise NodeError(f"the console did not start: {tail[-1] if tail else 'no output'} (see {err_path})")
    url = lines[0].split(" ", 2)[1]
    if announce is not None:
        wait = cfg.deployment.startup_timeout_s
        print(f"experimenter's console: {url}  (open it: the run starts when a page is open, within {wait:g} s)",
              file=announce, flush=True)
    if open_browser and (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or sys.platform == "darwin"):
        import webbrowser

        webbrowser.open(url)  # a desktop session: the page opens by itself
    return ConsoleProcess(proc, url, err_path)
