"""``vsis-hil vcan up|down``: the plan from the links' state, the errors a user meets (not root, no
vcan module, a name taken by a real interface), and the real thing in the vcan guest."""

from __future__ import annotations

import json
import os
import subprocess

import pytest

from tests.helpers.socketcan_rig import VCAN_PRESENT, socketcan_only
from vsis_hil.cli import main
from vsis_hil.errors import BusError
from vsis_hil.vcan import Link, module_loaded, parse_ifaces, plan_down, plan_up, vcan_up


def _commands(steps):
    return [s.command for s in steps]


def test_plan_up_creates_missing_interfaces_with_the_mtu_of_the_frames():
    notes, steps = plan_up(["vcan0", "vcan1"], fd=False, links={}, vcan_loaded=False)
    assert _commands(steps) == [
        "modprobe vcan",
        "ip link add dev vcan0 type vcan", "ip link set dev vcan0 mtu 16", "ip link set dev vcan0 up",
        "ip link add dev vcan1 type vcan", "ip link set dev vcan1 mtu 16", "ip link set dev vcan1 up"]
    _, fd_steps = plan_up(["vcan0"], fd=True, links={}, vcan_loaded=True)
    assert _commands(fd_steps) == ["ip link add dev vcan0 type vcan", "ip link set dev vcan0 mtu 72",
                                   "ip link set dev vcan0 up"]


def test_plan_up_is_idempotent_and_fixes_what_differs():
    links = {"vcan0": Link("vcan0", "vcan", 16, True),      # as wanted
             "vcan1": Link("vcan1", "vcan", 72, True),      # FD MTU on a classic bench: down, MTU, up
             "vcan2": Link("vcan2", "vcan", 16, False)}     # down
    notes, steps = plan_up(["vcan0", "vcan1", "vcan2"], fd=False, links=links, vcan_loaded=True)
    assert _commands(steps) == ["ip link set dev vcan1 down", "ip link set dev vcan1 mtu 16",
                                "ip link set dev vcan1 up", "ip link set dev vcan2 up"]
    assert notes == ["kernel module vcan already loaded", "vcan0 already up with MTU 16 (classic CAN)"]


@pytest.mark.parametrize("plan", [lambda l: plan_up(["can0"], False, l, True), lambda l: plan_down(["can0"], l)])
def test_a_real_interface_of_that_name_is_left_alone(plan):
    with pytest.raises(BusError, match=r"^can0 .*not a vcan interface \(kind can\)"):
        plan({"can0": Link("can0", "can", 16, True)})


def test_plan_down_deletes_present_vcans_only():
    notes, steps = plan_down(["vcan0", "vcan1"], {"vcan0": Link("vcan0", "vcan", 16, True)})
    assert _commands(steps) == ["ip link delete dev vcan0"]
    assert notes == ["vcan1 not present"]


@pytest.mark.parametrize("text, expected", [(None, ("vcan0", "vcan1")), ("vcan2", ("vcan2",)),
                                            (" vcan0 , vcan3 ", ("vcan0", "vcan3"))])
def test_iface_list(text, expected):
    assert parse_ifaces(text) == expected


@pytest.mark.parametrize("text", ["a" * 16, "vc an", ",", "x/y"])
def test_bad_iface_names_are_refused(text):
    with pytest.raises(BusError, match=r"^--ifaces: expected"):
        parse_ifaces(text)


def test_not_root_is_a_clear_error(capsys):
    with pytest.raises(BusError, match=r"^vsis-hil vcan up needs root .*sudo.*--dry-run"):
        vcan_up(["vcan0"], geteuid=lambda: 1000)


def test_dry_run_needs_no_root_and_changes_nothing(capsys):
    assert main(["vcan", "up", "--fd", "--dry-run", "--ifaces", "vcan7", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["dry_run"] and [s["command"] for s in rep["steps"]][-3:] == [
        "ip link add dev vcan7 type vcan", "ip link set dev vcan7 mtu 72", "ip link set dev vcan7 up"]
    assert rep["links"] == {"vcan7": None}


def _kernel_has_vcan() -> bool:
    if module_loaded("vcan") or VCAN_PRESENT:
        return True
    try:  # modprobe's dry run finds a module that is available but not loaded
        return subprocess.run(["modprobe", "-n", "-q", "vcan"], capture_output=True).returncode == 0
    except OSError:
        return False


@pytest.mark.skipif(_kernel_has_vcan(), reason="this kernel has the vcan module")
def test_up_on_a_kernel_without_vcan_says_so(capsys):
    """This machine's kernel has no CAN: ``vcan up`` stops with one error line naming the missing
    module, and creates nothing."""
    code = main(["vcan", "up", "--ifaces", "vcan5"])
    err = capsys.readouterr().err
    assert code == 1
    if os.geteuid() == 0:
        # (where modprobe itself is missing, package kmod, the line says so)
        assert err.startswith(("error: the kernel has no vcan module (modprobe vcan: ",
                               "error: the kernel has no vcan module loaded (modprobe vcan: the modprobe command"))
        assert "CONFIG_CAN_VCAN" in err
    else:
        assert err.startswith("error: vsis-hil vcan up needs root")
    assert len(err.strip().splitlines()) == 1
    assert "vcan5" not in subprocess.run(["ip", "link", "show"], capture_output=True, text=True).stdout


@socketcan_only
@pytest.mark.skipif(os.geteuid() != 0, reason="creating interfaces needs root")
def test_up_and_down_in_the_vcan_guest(capsys):
    """In the guest (root, vcan loaded): up creates vcan2 for classic CAN, --fd changes its MTU,
    up again changes nothing, down deletes it; each step is said."""
    def links():
        out = subprocess.run(["ip", "-json", "-details", "link", "show"], capture_output=True, text=True).stdout
        return {l["ifname"]: l for l in json.loads(out)}

    try:
        assert main(["vcan", "up", "--ifaces", "vcan2"]) == 0
        text = capsys.readouterr().out
        assert "ran: ip link add dev vcan2 type vcan" in text and "vsis-hil bench -i socketcan -c vcan2" in text
        l = links()["vcan2"]
        assert (l["linkinfo"]["info_kind"], l["mtu"], "UP" in l["flags"]) == ("vcan", 16, True)

        assert main(["vcan", "up", "--fd", "--ifaces", "vcan2"]) == 0
        assert "ran: ip link set dev vcan2 mtu 72" in capsys.readouterr().out
        assert links()["vcan2"]["mtu"] == 72

        assert main(["vcan", "up", "--fd", "--ifaces", "vcan2", "--json"]) == 0
        rep = json.loads(capsys.readouterr().out)
        assert rep["steps"] == [] and rep["links"]["vcan2"] == {"kind": "vcan", "mtu": 72, "up": True}
    finally:
        assert main(["vcan", "down", "--ifaces", "vcan2"]) == 0
    assert "ran: ip link delete dev vcan2" in capsys.readouterr().out
    assert "vcan2" not in links()
