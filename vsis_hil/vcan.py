"""Virtual SocketCAN interfaces for the bench: ``vsis-hil vcan up|down``.

A Linux kernel with ``CONFIG_CAN_VCAN`` gives the bench real SocketCAN buses without hardware: each
``vcanN`` is a loopback CAN interface every process on the machine can open, and can-utils
(candump, cansend, canplayer, canbusload) see the same frames as the bench's nodes. Setting one up
takes root: load the ``vcan`` module, create the link, set its MTU (16 for classic CAN frames, 72
for CAN FD), bring it up. This module plans those steps from the current state of the links (so
``up`` is idempotent and fixes a wrong MTU), runs them with ``ip`` and ``modprobe``, and explains
each; any failure is a :class:`~vsis_hil.errors.BusError` saying what is missing.

The plan is pure (:func:`plan_up`, :func:`plan_down` take the links and the module state as
arguments), so it can be shown without root (``--dry-run``) and tested on any kernel.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Sequence

from vsis_hil.errors import BusError

#: MTU of a CAN interface carrying classic frames (struct can_frame) or CAN FD frames (canfd_frame)
CAN_MTU = 16
CANFD_MTU = 72
DEFAULT_IFACES = ("vcan0", "vcan1")


@dataclass(frozen=True)
class Link:
    """A network interface as ``ip -details link`` reports it."""

    name: str
    kind: str | None  # "vcan", "can", ... (linkinfo.info_kind); None for a plain device
    mtu: int
    up: bool


@dataclass(frozen=True)
class Step:
    """One command of a plan and what it achieves."""

    argv: tuple[str, ...]
    why: str

    @property
    def command(self) -> str:
        return " ".join(self.argv)


@dataclass
class VcanReport:
    """What ``vcan up`` / ``vcan down`` did (or would do, with ``dry_run``)."""

    action: str
    ifaces: tuple[str, ...]
    fd: bool
    dry_run: bool
    notes: list[str] = field(default_factory=list)
    steps: list[Step] = field(default_factory=list)
    links: dict[str, Link | None] = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"action": self.action, "ifaces": list(self.ifaces), "fd": self.fd, "dry_run": self.dry_run,
                "notes": list(self.notes),
                "steps": [{"command": s.command, "why": s.why} for s in self.steps],
                "links": {n: None if l is None else {"kind": l.kind, "mtu": l.mtu, "up": l.up}
                          for n, l in self.links.items()}}


def parse_ifaces(text: str | None) -> tuple[str, ...]:
    """``"vcan0,vcan1"`` -> ``("vcan0", "vcan1")``; names checked as Linux interface names."""
    if not text:
        return DEFAULT_IFACES
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    for n in names:
        if len(n) > 15 or "/" in n or any(c.isspace() for c in n) or n in (".", ".."):
            raise BusError(f"--ifaces: expected interface names of at most 15 characters, got {n!r}")
    if not names:
        raise BusError("--ifaces: expected at least one interface name, got none")
    return names


# -- the state of the machine ----------------------------------------------------------------------

def _run(argv: Sequence[str]) -> subprocess.CompletedProcess:
    return subprocess.run(list(argv), capture_output=True, text=True, check=False)


def read_links(run: Callable[[Sequence[str]], subprocess.CompletedProcess] = _run) -> dict[str, Link]:
    """Every interface of this network namespace, from ``ip -json -details link show``."""
    if shutil.which("ip") is None and run is _run:
        raise BusError("the ip command (iproute2) is not installed; it is needed to create vcan interfaces")
    res = run(["ip", "-json", "-details", "link", "show"])
    if res.returncode != 0:
        raise BusError(f"ip link show failed: {res.stderr.strip() or res.returncode}")
    links = {}
    for item in json.loads(res.stdout or "[]"):
        kind = (item.get("linkinfo") or {}).get("info_kind")
        links[item["ifname"]] = Link(item["ifname"], kind, int(item.get("mtu", 0)), "UP" in item.get("flags", ()))
    return links


def module_loaded(name: str = "vcan", sys_module: Path = Path("/sys/module")) -> bool:
    """The kernel module ``name`` is loaded (or built in with parameters)."""
    return (sys_module / name).is_dir()


# -- plans -------------------------------------------------------------------------------------------

def plan_up(ifaces: Sequence[str], fd: bool, links: Mapping[str, Link], vcan_loaded: bool) -> tuple[list[str], list[Step]]:
    """Steps that make every interface of ``ifaces`` an up vcan with the MTU of ``fd``.

    Returns ``(notes, steps)``: notes say what is already as wanted. An interface of that name
    that is not a vcan (a real CAN adapter, an Ethernet port) is refused, never changed.
    """
    mtu = CANFD_MTU if fd else CAN_MTU
    frames = "CAN FD" if fd else "classic CAN"
    notes: list[str] = []
    steps: list[Step] = []
    if vcan_loaded:
        notes.append("kernel module vcan already loaded")
    else:
        steps.append(Step(("modprobe", "vcan"), "load the kernel's virtual CAN driver"))
    for name in ifaces:
        link = links.get(name)
        if link is not None and link.kind != "vcan":
            raise BusError(f"{name} exists and is not a vcan interface (kind {link.kind or 'none'}); "
                           f"it is left alone: choose other names with --ifaces")
        if link is None:
            steps.append(Step(("ip", "link", "add", "dev", name, "type", "vcan"), f"create {name}"))
            steps.append(Step(("ip", "link", "set", "dev", name, "mtu", str(mtu)),
                              f"{name} carries {frames} frames (MTU {mtu})"))
            steps.append(Step(("ip", "link", "set", "dev", name, "up"), f"bring {name} up"))
            continue
        if link.mtu != mtu:
            if link.up:  # the vcan driver refuses an MTU change while the link is up
                steps.append(Step(("ip", "link", "set", "dev", name, "down"), f"take {name} down to change its MTU"))
            steps.append(Step(("ip", "link", "set", "dev", name, "mtu", str(mtu)),
                              f"{name} carries {frames} frames (MTU {mtu}, was {link.mtu})"))
            steps.append(Step(("ip", "link", "set", "dev", name, "up"), f"bring {name} up"))
        elif not link.up:
            steps.append(Step(("ip", "link", "set", "dev", name, "up"), f"bring {name} up"))
        else:
            notes.append(f"{name} already up with MTU {mtu} ({frames})")
    return notes, steps


def plan_down(ifaces: Sequence[str], links: Mapping[str, Link]) -> tuple[list[str], list[Step]]:
    """Steps that delete the vcan interfaces of ``ifaces``; other kinds are refused."""
    notes: list[str] = []
    steps: list[Step] = []
    for name in ifaces:
        link = links.get(name)
        if link is None:
            notes.append(f"{name} not present")
        elif link.kind != "vcan":
            raise BusError(f"{name} is not a vcan interface (kind {link.kind or 'none'}); it is left alone")
        else:
            steps.append(Step(("ip", "link", "delete", "dev", name), f"delete {name}"))
    return notes, steps


# -- doing it ----------------------------------------------------------------------------------------

def _require_root(action: str, geteuid: Callable[[], int]) -> None:
    if geteuid() != 0:
        raise BusError(f"vsis-hil vcan {action} needs root (creating network interfaces does): "
                       f"run it with sudo, or see the commands with --dry-run")


def _execute(steps: Sequence[Step], run) -> None:
    for step in steps:
        try:
            res = run(step.argv)
        except FileNotFoundError:
            if step.argv[0] == "modprobe":
                raise BusError(f"the kernel has no vcan module loaded ({step.command}: the modprobe command is not "
                               f"installed, package kmod, to load it). Install kmod and retry; a kernel built "
                               f"without virtual CAN (CONFIG_CAN_VCAN) needs linux-modules-extra-$(uname -r) on "
                               f"Debian/Ubuntu cloud kernels, or a kernel that has it") from None
            raise BusError(f"{step.command}: the {step.argv[0]} command is not installed") from None
        if res.returncode == 0:
            continue
        detail = (res.stderr or res.stdout or "").strip() or f"exit {res.returncode}"
        if step.argv[0] == "modprobe":
            raise BusError(f"the kernel has no vcan module ({step.command}: {detail}). This kernel was built "
                           f"without virtual CAN (CONFIG_CAN_VCAN); on Debian/Ubuntu cloud kernels install "
                           f"linux-modules-extra-$(uname -r), or use a kernel that has it")
        raise BusError(f"{step.command} failed: {detail}")


def vcan_up(ifaces: Sequence[str] = DEFAULT_IFACES, fd: bool = False, *, dry_run: bool = False,
            run=_run, geteuid: Callable[[], int] = os.geteuid,
            is_loaded: Callable[[], bool] = module_loaded) -> VcanReport:
    """Create and bring up ``ifaces`` as vcan interfaces (MTU 72 with ``fd``, else 16)."""
    if not dry_run:
        _require_root("up", geteuid)
    report = VcanReport("up", tuple(ifaces), fd, dry_run)
    links = read_links(run)
    report.notes, report.steps = plan_up(ifaces, fd, links, is_loaded())
    if not dry_run:
        _execute(report.steps, run)
        links = read_links(run)
    report.links = {n: links.get(n) for n in ifaces}
    return report


def vcan_down(ifaces: Sequence[str] = DEFAULT_IFACES, *, dry_run: bool = False, run=_run,
              geteuid: Callable[[], int] = os.geteuid) -> VcanReport:
    """Delete the vcan interfaces ``ifaces`` (absent ones are left as they are)."""
    if not dry_run:
        _require_root("down", geteuid)
    report = VcanReport("down", tuple(ifaces), False, dry_run)
    links = read_links(run)
    report.notes, report.steps = plan_down(ifaces, links)
    if not dry_run:
        _execute(report.steps, run)
        links = read_links(run)
    report.links = {n: links.get(n) for n in ifaces}
    return report
