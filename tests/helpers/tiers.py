"""Which test tiers this environment can run (imported by the conftest and by the tests that need it)."""

from __future__ import annotations

import importlib.util
import os


def _interfaces() -> list[str]:
    """Network interfaces of this process's namespace (sysfs may show the host's)."""
    import socket

    try:
        return sorted(name for _, name in socket.if_nameindex())
    except OSError:
        return []


def multicast_available() -> tuple[bool, str]:
    if os.environ.get("VSIS_LOOPBACK_NS") != "1":
        return False, "udp_multicast runs only inside a loopback-only namespace (VSIS_LOOPBACK_NS=1, see .ci/run)"
    if _interfaces() != ["lo"]:
        return False, f"udp_multicast needs lo as the only interface, found {_interfaces()}"
    if importlib.util.find_spec("msgpack") is None:
        return False, "udp_multicast needs msgpack (python-can[multicast])"
    return True, ""


def socketcan_available() -> tuple[bool, str]:
    if "vcan0" not in _interfaces():
        return False, "no vcan0 interface (this kernel has no SocketCAN; run under vcan-vm)"
    return True, ""


def browser_available() -> tuple[bool, str]:
    """Headless Chromium from the system's packages, its driver, and Selenium (the browser tier)."""
    import shutil

    missing = [exe for exe in ("chromium", "chromedriver") if shutil.which(exe) is None]
    if missing:
        return False, f"no {' or '.join(missing)} on PATH (apt-get install chromium chromium-driver; .ci/run does)"
    if importlib.util.find_spec("selenium") is None:
        return False, "no selenium (pip install -e '.[browser]'; .ci/run does)"
    return True, ""


MULTICAST_OK, MULTICAST_WHY = multicast_available()
SOCKETCAN_OK, SOCKETCAN_WHY = socketcan_available()
BROWSER_OK, BROWSER_WHY = browser_available()
