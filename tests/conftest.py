"""Shared fixtures: the bus interface tiers and a check that no test leaves a thread running.

The ``bus_interface`` fixture runs a test once per available python-can interface, as python-can's
own back-to-back suite does: ``virtual`` always; ``udp_multicast`` only inside a loopback-only
network namespace (``VSIS_LOOPBACK_NS=1`` set by ``.ci/run`` under ``loopback-ns``, and ``lo`` the
only interface); ``socketcan`` only when ``vcan0`` exists. Each non-default tier carries its marker,
so ``pytest -m multicast`` / ``-m socketcan`` select exactly that tier.
"""

from __future__ import annotations

import importlib.util
import sys
import threading
import uuid

import pytest

#: import names of the runtime and test dependencies the suite cannot run without
_NEEDED = {"can": "python-can", "cantools": "cantools", "numpy": "numpy", "scipy": "scipy", "numba": "numba",
           "mcap": "mcap", "yaml": "pyyaml", "matplotlib": "matplotlib", "tqdm": "tqdm",
           "hypothesis": "hypothesis", "jsonschema": "jsonschema"}


def pytest_configure(config):
    """One clear line, not dozens of collection errors, when the suite runs in a Python without the
    project installed."""
    missing = [dist for mod, dist in _NEEDED.items() if importlib.util.find_spec(mod) is None]
    if missing:
        raise pytest.UsageError(
            f"this Python ({sys.executable}) lacks the bench's dependencies: {', '.join(missing)}; install "
            f"them first, as README's test command does: pip install -c constraints.txt -e '.[test]'")


from tests.helpers.tiers import MULTICAST_OK, MULTICAST_WHY, SOCKETCAN_OK, SOCKETCAN_WHY  # noqa: E402


INTERFACE_PARAMS = [
    pytest.param("virtual", id="virtual"),
    pytest.param("vsis_local", id="vsis_local"),
    pytest.param("udp_multicast", id="udp_multicast", marks=[
        pytest.mark.multicast, pytest.mark.skipif(not MULTICAST_OK, reason=MULTICAST_WHY)]),
    pytest.param("socketcan", id="socketcan", marks=[
        pytest.mark.socketcan, pytest.mark.skipif(not SOCKETCAN_OK, reason=SOCKETCAN_WHY)]),
]

# one group and one UDP port per bus: sockets bound to the same port receive every group's datagrams
_MULTICAST_PORTS = iter(range(43200, 44000, 2))


@pytest.fixture(params=INTERFACE_PARAMS)
def bus_interface(request) -> str:
    return request.param


@pytest.fixture
def bus_channels(bus_interface):
    """python-can keyword arguments of two buses (fbw, sim) private to this test."""
    if bus_interface in ("virtual", "vsis_local"):
        tag = uuid.uuid4().hex[:8]
        return {"fbw": {"interface": bus_interface, "channel": f"t_fbw_{tag}"},
                "sim": {"interface": bus_interface, "channel": f"t_sim_{tag}"}}
    if bus_interface == "udp_multicast":
        port = next(_MULTICAST_PORTS)
        return {"fbw": {"interface": "udp_multicast", "channel": "239.74.163.1", "port": port},
                "sim": {"interface": "udp_multicast", "channel": "239.74.163.2", "port": port + 1}}
    return {"fbw": {"interface": "socketcan", "channel": "vcan0"},
            "sim": {"interface": "socketcan", "channel": "vcan1"}}


@pytest.fixture(autouse=True)
def no_leaked_threads():
    """Fail a test that leaves bus threads (Notifier, node loops) running."""
    before = {t.ident for t in threading.enumerate()}
    yield
    leaked = []
    for t in threading.enumerate():
        # library-owned pools that live for the process (dask's offload thread) are not leaks
        if t.ident in before or not t.is_alive() or t.daemon and t.name.startswith(("pydevd", "Dask-")):
            continue
        t.join(timeout=2.0)
        if t.is_alive():
            leaked.append(t.name)
    assert not leaked, f"threads left running: {leaked}"
