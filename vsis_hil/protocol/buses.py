"""CAN buses from configuration: any python-can interface by name, several named buses.

No interface name appears in code paths: a deployment names its buses (``fbw``, ``sim``) and gives
each a python-can interface, channel and bitrate. ``interface: null`` leaves the choice to
python-can's own configuration (``~/.canrc``, ``CAN_INTERFACE`` / ``CAN_CHANNEL``), as its tools do.
Errors from python-can are wrapped in :class:`~vsis_hil.errors.BusError` naming the bus.

SocketCAN specifics (``docs/vcan.md``):

- receive buffer: :attr:`BusConfig.receive_buffer_bytes` sets ``SO_RCVBUF`` of each socketcan socket
  (python-can has no option for it). A socket that falls behind loses frames silently once its
  buffer is full; the kernel default (``net.core.rmem_default``, 208 KiB) holds only a few hundred
  frames, about 10 ms of the lock-step bench's traffic for a logger that sees every frame.
- ``ENOBUFS`` on send (the interface's transmit queue is full) is transient: :func:`send_frame`
  retries it a bounded number of times and says how many retries it took.
- error frames: python-can's socketcan bus reports ``state`` ACTIVE whatever the controller says;
  :func:`decode_error_frame` reads bus-off, error-passive and error-warning from the error
  frame's class bits and controller byte (``linux/can/error.h``).
"""

from __future__ import annotations

import argparse
import errno
import logging
import socket
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

from vsis_hil.errors import BusError, ConfigError


#: interfaces without a bitrate (simulated or kernel-configured buses)
_NO_BITRATE = ("virtual", "vsis_local", "udp_multicast", "socketcan")

_log = logging.getLogger(__name__)

#: SO_RCVBUFFORCE (linux/asm-generic/socket.h): as SO_RCVBUF, but past net.core.rmem_max (root only)
_SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)
_AF_CAN = getattr(socket, "AF_CAN", 29)
_warned: set[tuple[int, int]] = set()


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
    receive_buffer_bytes: int | None = field(default=1_048_576, metadata={
        "gt": 0, "unit": "B",
        "doc": "SO_RCVBUF of socketcan sockets (other interfaces ignore it); the kernel caps it at "
               "net.core.rmem_max unless the process is root; null = the kernel default"})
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
        bus = can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as err:
        shown = {k: v for k, v in kwargs.items() if k in ("interface", "channel", "bitrate", "fd")}
        raise BusError(f"cannot open bus {name!r} ({shown}): {err}") from err
    sock = getattr(bus, "socket", None)  # a SocketCAN bus, also when python-can's own configuration chose it
    if cfg.receive_buffer_bytes and isinstance(sock, socket.socket) and sock.family == _AF_CAN:
        got = set_receive_buffer(sock, cfg.receive_buffer_bytes)
        if got < cfg.receive_buffer_bytes and (got, cfg.receive_buffer_bytes) not in _warned:
            _warned.add((got, cfg.receive_buffer_bytes))  # once per process, not per node's bus
            _log.warning("bus %r: receive buffer %d B, asked for %d B (raise net.core.rmem_max or run as root)",
                         name, got, cfg.receive_buffer_bytes)
    return bus


def set_receive_buffer(sock: socket.socket, nbytes: int) -> int:
    """Set ``SO_RCVBUF`` of ``sock`` to ``nbytes``; return the usable size the kernel granted.

    Tries ``SO_RCVBUFFORCE`` first (root: not capped by ``net.core.rmem_max``), then ``SO_RCVBUF``.
    The kernel doubles the value it stores for its own bookkeeping and reports the doubled figure;
    the returned size is half of it, comparable with ``nbytes``.
    """
    try:
        sock.setsockopt(socket.SOL_SOCKET, _SO_RCVBUFFORCE, nbytes)
    except OSError:  # not root
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, nbytes)
    return sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) // 2


# -- sending ---------------------------------------------------------------------------------------------

#: retries of a send the interface refused for a full transmit queue, and the first back-off;
#: the back-off doubles, so the retries of one frame add at most 0.7 ms (less than a 1 kHz tick)
SEND_RETRIES = 3
SEND_BACKOFF_S = 1e-4


def _transient(err: Exception) -> bool:
    code = getattr(err, "error_code", None)
    if code in (errno.ENOBUFS, errno.EAGAIN):
        return True
    # python-can's socketcan bus raises this, without an errno, when the socket is not writable
    return code is None and "buffer full" in str(err).lower()


def send_frame(bus, msg, *, retries: int = SEND_RETRIES, backoff_s: float = SEND_BACKOFF_S,
               sleep: Callable[[float], None] = time.sleep) -> int:
    """Send ``msg`` on ``bus``, retrying a full transmit queue (``ENOBUFS``) up to ``retries`` times.

    Returns
    -------
    int
        The retries the frame needed (0: sent at the first attempt).

    Raises
    ------
    can.CanError
        any other send error at once; a full queue after the last retry. Its ``retries``
        attribute holds the retries made.
    """
    import can

    delay = backoff_s
    for attempt in range(retries + 1):
        try:
            bus.send(msg)
            return attempt
        except can.CanError as err:
            if attempt == retries or not _transient(err):
                err.retries = attempt
                raise
        sleep(delay)
        delay *= 2
    raise AssertionError("unreachable")  # pragma: no cover


# -- error frames ----------------------------------------------------------------------------------------

#: error classes in the can_id of a SocketCAN error frame (linux/can/error.h, CAN_ERR_*)
ERROR_CLASSES: dict[int, str] = {
    0x001: "tx_timeout", 0x002: "lost_arbitration", 0x004: "controller", 0x008: "protocol",
    0x010: "transceiver", 0x020: "no_ack", 0x040: "bus_off", 0x080: "bus_error", 0x100: "restarted",
    0x200: "error_counters",
}
#: controller status bits in data[1] of an error frame of class "controller" (CAN_ERR_CRTL_*)
CONTROLLER_STATUS: dict[int, str] = {
    0x01: "rx_overflow", 0x02: "tx_overflow", 0x04: "rx_warning", 0x08: "tx_warning",
    0x10: "rx_passive", 0x20: "tx_passive", 0x40: "active",
}
#: fault confinement states, least to most severe (ISO 11898-1 error counters 96 / 128 / 256)
BUS_STATES = ("error_active", "error_warning", "error_passive", "bus_off")


@dataclass(frozen=True)
class ErrorFrameInfo:
    """What one SocketCAN error frame says.

    ``state`` is the fault confinement state the frame reports, or None when it reports none
    (a protocol or ACK error alone); ``tx_errors`` / ``rx_errors`` are the controller's error
    counters when the driver sends them (class ``error_counters``).
    """

    classes: tuple[str, ...]
    controller: tuple[str, ...]
    state: str | None
    tx_errors: int | None = None
    rx_errors: int | None = None

    def as_dict(self) -> dict:
        return {"classes": list(self.classes), "controller": list(self.controller), "state": self.state,
                "tx_errors": self.tx_errors, "rx_errors": self.rx_errors}


def decode_error_frame(can_id: int, data: bytes | bytearray) -> ErrorFrameInfo:
    """Decode a SocketCAN error frame: ``can_id`` without CAN_ERR_FLAG (python-can's
    ``arbitration_id``) and its 8 data bytes."""
    data = bytes(data) + bytes(max(0, 8 - len(data)))
    classes = tuple(name for bit, name in ERROR_CLASSES.items() if can_id & bit)
    ctrl = tuple(name for bit, name in CONTROLLER_STATUS.items() if data[1] & bit) if can_id & 0x004 else ()
    tx = rx = None
    if can_id & 0x200:
        tx, rx = data[6], data[7]
    if can_id & 0x040:
        state = "bus_off"
    elif "tx_passive" in ctrl or "rx_passive" in ctrl:
        state = "error_passive"
    elif "tx_warning" in ctrl or "rx_warning" in ctrl:
        state = "error_warning"
    elif "active" in ctrl or can_id & 0x100:
        state = "error_active"
    elif tx is not None:
        worst = max(tx, rx)
        state = "error_passive" if worst >= 128 else "error_warning" if worst >= 96 else "error_active"
    else:
        state = None
    return ErrorFrameInfo(classes, ctrl, state, tx, rx)


def note_error_frame(bus_errors: dict[str, dict], bus: str, info: ErrorFrameInfo) -> bool:
    """Count a decoded error frame in ``bus_errors[bus]`` (frames, their classes, the last error
    counters, the last and the worst fault confinement state); True when the bus's state or its
    set of error classes changed (what deserves an event)."""
    st = bus_errors.setdefault(bus, {"error_frames": 0, "classes": {}, "state": None, "worst_state": None})
    st["error_frames"] += 1
    new_class = False
    for c in info.classes:
        new_class |= c not in st["classes"]
        st["classes"][c] = st["classes"].get(c, 0) + 1
    if info.tx_errors is not None:
        st["tx_errors"], st["rx_errors"] = info.tx_errors, info.rx_errors
    changed = info.state is not None and info.state != st["state"]
    if changed:
        st["state"] = info.state
        if st["worst_state"] is None or BUS_STATES.index(info.state) > BUS_STATES.index(st["worst_state"]):
            st["worst_state"] = info.state
    return changed or new_class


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
    if getattr(args, "bitrate", None) is not None:
        common["bitrate"] = args.bitrate
    if getattr(args, "fd", None):
        common["fd"] = True
    if getattr(args, "data_bitrate", None) is not None:
        common["data_bitrate"] = args.data_bitrate
        common["fd"] = True
    for n in names:
        if common:
            out[n] = _validated(out[n], common, "--bus-flags")
    if getattr(args, "channel", None):
        chans = [c.strip() for c in args.channel.split(",")]
        if len(chans) not in (1, len(names)):
            raise ConfigError("--channel", f"expected 1 or {len(names)} channels ({', '.join(names)}), got {len(chans)}")
        if len(chans) == 1 and len(names) > 1:
            raise ConfigError("--channel", f"expected one channel per bus ({', '.join(names)}), got 1; "
                                           f"use -c a,b or --bus NAME=CHANNEL")
        for n, c in zip(names, chans):
            out[n] = _validated(out[n], {"channel": c}, "--channel")
    for item in getattr(args, "bus", []) or []:
        if "=" not in item:
            raise ConfigError("--bus", f"expected NAME=CHANNEL, got {item!r}")
        n, c = item.split("=", 1)
        if n not in out:
            raise ConfigError("--bus", f"expected a bus name ({', '.join(names)}), got {n!r}")
        out[n] = _validated(out[n], {"channel": c}, "--bus")
    return out


def _validated(cfg: BusConfig, changes: Mapping[str, Any], flag: str) -> BusConfig:
    """``cfg`` with command-line ``changes``, checked like the YAML (ranges, types)."""
    from vsis_hil.schema import from_dict, to_dict

    data = to_dict(cfg)
    data.update(changes)
    try:
        return from_dict(BusConfig, data)
    except ConfigError as err:
        raise ConfigError(flag, err.detail if err.path in changes else str(err)) from None


def set_receive_filters(bus, ids) -> bool:
    """Receive only ``ids`` where the interface filters before the reader (SocketCAN's kernel
    filters, vsis_local's send-side filters). Where python-can would filter in ``recv`` itself the
    filters are left off: ``recv(timeout=0)`` returns None at the first rejected frame even with
    accepted frames queued behind it, which would leave frames waiting a tick; the node's own
    dispatch ignores what it does not consume anyway. Returns whether filters were set."""
    import can

    if isinstance(bus, can.BusABC) and type(bus)._apply_filters is can.BusABC._apply_filters:
        return False
    set_filters = getattr(bus, "set_filters", None)  # wrappers around a bus filter as they see fit
    if set_filters is None:
        return False
    set_filters([{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in sorted(ids)])
    return True
