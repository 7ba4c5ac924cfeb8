"""Shared fixtures: the bus interface tiers and a leak check for virtual buses and threads.

The ``bus_interface`` fixture runs a test once per available python-can interface, as python-can's
own back-to-back suite does: ``virtual`` always; ``udp_multicast`` only inside a loopback-only
network namespace (``VSIS_LOOPBACK_NS=1`` set by ``.ci/run`` under ``loopback-ns``, and ``lo`` the
only interface); ``socketcan`` only when ``vcan0`` exists. Each non-default tier carries its marker,
so ``pytest -m multicast`` / ``-m socketcan`` select exactly that tier.
"""

from __future__ import annotations

import os
import threading
import uuid

import pytest


def _interfaces() -> list[str]:
    try:
        return sorted(os.listdir("/sys/class/net"))
    except OSError:
        return []


def multicast_available() -> tuple[bool, str]:
    if os.environ.get("VSIS_LOOPBACK_NS") != "1":
        return False, "udp_multicast runs only inside a loopback-only namespace (VSIS_LOOPBACK_NS=1, see .ci/run)"
    if _interfaces() != ["lo"]:
        return False, f"udp_multicast needs lo as the only interface, found {_interfaces()}"
    try:
        import msgpack  # noqa: F401
    except ImportError:
        return False, "udp_multicast needs msgpack (python-can[multicast])"
    return True, ""


def socketcan_available() -> tuple[bool, str]:
    if not os.path.exists("/sys/class/net/vcan0"):
        return False, "no vcan0 interface (this kernel has no SocketCAN; run under vcan-vm)"
    return True, ""


MULTICAST_OK, MULTICAST_WHY = multicast_available()
SOCKETCAN_OK, SOCKETCAN_WHY = socketcan_available()

INTERFACE_PARAMS = [
    pytest.param("virtual", id="virtual"),
    pytest.param("udp_multicast", id="udp_multicast", marks=[
        pytest.mark.multicast, pytest.mark.skipif(not MULTICAST_OK, reason=MULTICAST_WHY)]),
    pytest.param("socketcan", id="socketcan", marks=[
        pytest.mark.socketcan, pytest.mark.skipif(not SOCKETCAN_OK, reason=SOCKETCAN_WHY)]),
]

_MULTICAST_GROUPS = iter(f"239.74.163.{i}" for i in range(2, 250))


@pytest.fixture(params=INTERFACE_PARAMS)
def bus_interface(request) -> str:
    return request.param


@pytest.fixture
def bus_channels(bus_interface):
    """Two channels (fbw, sim) private to this test on the chosen interface."""
    if bus_interface == "virtual":
        tag = uuid.uuid4().hex[:8]
        return {"fbw": f"t_fbw_{tag}", "sim": f"t_sim_{tag}"}
    if bus_interface == "udp_multicast":
        return {"fbw": next(_MULTICAST_GROUPS), "sim": next(_MULTICAST_GROUPS)}
    return {"fbw": "vcan0", "sim": "vcan1"}


@pytest.fixture(autouse=True)
def no_leaked_threads():
    """Fail a test that leaves bus threads (Notifier, node loops) running."""
    before = {t.ident for t in threading.enumerate()}
    yield
    leaked = []
    for t in threading.enumerate():
        if t.ident in before or not t.is_alive() or t.daemon and t.name.startswith("pydevd"):
            continue
        t.join(timeout=2.0)
        if t.is_alive():
            leaked.append(t.name)
    assert not leaked, f"threads left running: {leaked}"
