"""CAN buses from configuration: any python-can interface by name, several named buses.

No interface name appears in code paths: a deployment names its buses (``fbw``, ``sim``) and gives
each a python-can interface, channel and bitrate. ``interface: null`` leaves the choice to
python-can's own configuration (``~/.canrc``, ``CAN_INTERFACE`` / ``CAN_CHANNEL``), as its tools do.
Errors from python-can are wrapped in :class:`~vsis_hil.errors.BusError` naming the bus.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field, replace
from typing import Any, Mapping

from vsis_hil.errors import BusError, ConfigError


#: interfaces without a bitrate (simulated or kernel-configured buses)
_NO_BITRATE = ("virtual", "vsis_local", "udp_multicast", "socketcan")


@dataclass(frozen=True)
class BusConfig:
    """One named CAN bus."""

    interface: str | None = field(default="vsis_local", metadata={
        "doc": "python-can interface name (vsis_local, virtual, socketcan, udp_multicast, pcan, ...); "
               "null = python-can's own configuration"})
    channel: str | None = field(default=None, metadata={"doc": "channel (vcan0, can0, a virtual channel name, a multicast group)"})
    bitrate: int = field(default=1_000_000, metadata={"gt": 0, "le": 1_000_000, "unit": "bit/s",
                                                      "doc": "nominal (arbitration) bitrate"})
    fd: bool = field(default=False, metadata={"doc": "CAN FD frames"})
    data_bitrate: int | None = field(default=None, metadata={"unit": "bit/s", "doc": "CAN FD data-phase bitrate"})
    budget_pct: float = field(default=60.0, metadata={"gt": 0, "le": 100, "unit": "%",
                                                       "doc": "refuse a deployment whose worst-case load exceeds this"})
    receive_own_messages: bool = False
    kwargs: dict[str, Any] = field(default_factory=dict, metadata={
        "doc": "extra keyword arguments passed to can.Bus (e.g. receive buffer size)"})

    def __post_init__(self) -> None:
        if self.data_bitrate is not None and self.data_bitrate < self.bitrate:
            raise ConfigError("data_bitrate", f"expected >= bitrate ({self.bitrate}), got {self.data_bitrate}")
        if self.data_bitrate is not None and not self.fd:
            raise ConfigError("data_bitrate", "expected only with fd: true, got a data bitrate on a classic bus")

    def bus_kwargs(self) -> dict[str, Any]:
        kw: dict[str, Any] = dict(self.kwargs)
        if self.interface is not None:
            kw["interface"] = self.interface
        if self.channel is not None:
            kw["channel"] = self.channel
        if self.interface not in _NO_BITRATE:
            kw.setdefault("bitrate", self.bitrate)
        if self.fd:
            kw["fd"] = True
            if self.data_bitrate and self.interface not in (*_NO_BITRATE, "socketcan"):
                kw.setdefault("data_bitrate", self.data_bitrate)
        kw["receive_own_messages"] = self.receive_own_messages
        return kw


def open_bus(name: str, cfg: BusConfig, **overrides: Any):
    """Open bus ``name`` with python-can; :class:`BusError` names the bus on failure."""
    import can

    kwargs = cfg.bus_kwargs()
    kwargs.update(overrides)
    try:
        return can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as err:
        shown = {k: v for k, v in kwargs.items() if k in ("interface", "channel", "bitrate", "fd")}
        raise BusError(f"cannot open bus {name!r} ({shown}): {err}") from err


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """python-can's bus flags, applying to every bus of the deployment.

    ``-c`` takes one channel per bus, comma separated in the order of the deployment's buses
    (``-c vcan0,vcan1`` puts ``fbw`` on vcan0 and ``sim`` on vcan1); ``--bus NAME=CHANNEL`` sets
    one bus.
    """
    g = parser.add_argument_group("bus (python-can conventions)")
    g.add_argument("-i", "--interface", help="python-can interface for every bus (e.g. socketcan, virtual, udp_multicast)")
    g.add_argument("-c", "--channel", help="channel(s), comma separated in bus order (e.g. vcan0,vcan1)")
    g.add_argument("-b", "--bitrate", type=int, help="nominal bitrate of every bus, bit/s")
    g.add_argument("--fd", action="store_true", default=None, help="use CAN FD frames on every bus")
    g.add_argument("--data-bitrate", type=int, help="CAN FD data-phase bitrate, bit/s")
    g.add_argument("--bus", action="append", default=[], metavar="NAME=CHANNEL",
                   help="channel of one named bus (repeatable)")


def apply_bus_arguments(buses: Mapping[str, BusConfig], args: argparse.Namespace) -> dict[str, BusConfig]:
    """Bus configurations with the command-line flags applied (CLI overrides YAML)."""
    out = dict(buses)
    names = list(out)
    common: dict[str, Any] = {}
    if getattr(args, "interface", None):
        common["interface"] = args.interface
    if getattr(args, "bitrate", None):
        common["bitrate"] = args.bitrate
    if getattr(args, "fd", None):
        common["fd"] = True
    if getattr(args, "data_bitrate", None):
        common["data_bitrate"] = args.data_bitrate
        common["fd"] = True
    for n in names:
        if common:
            out[n] = replace(out[n], **common)
    if getattr(args, "channel", None):
        chans = [c.strip() for c in args.channel.split(",")]
        if len(chans) not in (1, len(names)):
            raise ConfigError("--channel", f"expected 1 or {len(names)} channels ({', '.join(names)}), got {len(chans)}")
        if len(chans) == 1 and len(names) > 1:
            raise ConfigError("--channel", f"expected one channel per bus ({', '.join(names)}), got 1; "
                                           f"use -c a,b or --bus NAME=CHANNEL")
        for n, c in zip(names, chans):
            out[n] = replace(out[n], channel=c)
    for item in getattr(args, "bus", []) or []:
        if "=" not in item:
            raise ConfigError("--bus", f"expected NAME=CHANNEL, got {item!r}")
        n, c = item.split("=", 1)
        if n not in out:
            raise ConfigError("--bus", f"expected a bus name ({', '.join(names)}), got {n!r}")
        out[n] = replace(out[n], channel=c)
    return out
