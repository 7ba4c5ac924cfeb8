"""Worst-case bus load from the DBC cycle times.

Classic CAN (ISO 11898-1) worst-case frame length with bit stuffing, after Davis et al. (2007):

    bits(n) = g + 8n + 13 + floor((g + 8n - 1) / 4)

with g = 34 for an 11-bit identifier (54 for 29-bit) and n data bytes: 135 bits for an 8-byte
standard frame. The 13 bits are CRC delimiter, ACK, EOF and the 3-bit intermission, which are not
stuffed. For CAN FD the arbitration phase (SOF to BRS, plus the unstuffed tail: CRC delimiter, ACK,
EOF, intermission) runs at the nominal bitrate and the data phase (ESI, DLC, data, stuff count,
CRC-17/21 with its fixed stuff bits) at the data bitrate; dynamic stuffing is counted worst case
(one bit per four) on the stuffed part of each phase.

Cyclic messages count at their ``GenMsgCycleTime``; event messages at their ``GenMsgMinInterval``
(the fastest they may be sent). The budget is that of real-time operation: the lock-step clock and
its acknowledgements (DBC attribute ``VsisLockstepOnly``) exist only in lock-step mode, where time
is simulated and the bus is not bound to its bitrate; ``mode="lockstep"`` counts them too. Messages whose senders are all absent from the deployment (for
example the rudder servo when none is fitted) are left out.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

from vsis_hil.errors import BusLoadError
from vsis_hil.protocol.dbc import BusProtocol

FD_DLC = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


def classic_frame_bits(dlc: int, extended: bool = False) -> int:
    """Worst-case length in bits of a classic CAN data frame with ``dlc`` bytes."""
    if not 0 <= dlc <= 8:
        raise ValueError(f"classic CAN carries 0..8 data bytes, got {dlc}")
    g = 54 if extended else 34
    return g + 8 * dlc + 13 + (g + 8 * dlc - 1) // 4


def fd_frame_time_s(dlc: int, nominal_bitrate: int, data_bitrate: int, extended: bool = False,
                    brs: bool = True) -> float:
    """Worst-case duration of a CAN FD frame of ``dlc`` bytes (rounded up to a valid FD length)."""
    n = next((size for size in FD_DLC if size >= dlc), None)
    if n is None:
        raise ValueError(f"CAN FD carries at most 64 data bytes, got {dlc}")
    arb = (1 + 11 + 1 + 1 + 1 + 1 + 1) if not extended else (1 + 11 + 1 + 1 + 18 + 1 + 1 + 1 + 1)
    arb_stuffed = arb + (arb - 1) // 4
    tail = 1 + 1 + 1 + 7 + 3  # CRC delimiter, ACK, ACK delimiter, EOF, intermission
    crc_len = 17 if n <= 16 else 21
    data_dyn = 1 + 4 + 8 * n  # ESI, DLC, data
    data_stuffed = data_dyn + (data_dyn - 1) // 4
    stuff_count = 4
    fixed_stuff = (stuff_count + crc_len) // 4 + 1
    data_bits = data_stuffed + stuff_count + crc_len + fixed_stuff
    rate = data_bitrate if brs else nominal_bitrate
    return (arb_stuffed + tail) / nominal_bitrate + data_bits / rate


@dataclass(frozen=True)
class LoadRow:
    message: str
    frame_id: int
    dlc: int
    period_ms: float
    sender: str
    bits: float  # worst-case bits at the nominal bitrate (equivalent for FD)
    frames_per_s: float
    load_pct: float


@dataclass(frozen=True)
class BusLoadReport:
    bus: str
    bitrate: int
    data_bitrate: int | None
    fd: bool
    budget_pct: float
    rows: tuple[LoadRow, ...]

    @property
    def total_pct(self) -> float:
        return sum(r.load_pct for r in self.rows)

    @property
    def frames_per_s(self) -> float:
        return sum(r.frames_per_s for r in self.rows)

    @property
    def over_budget(self) -> bool:
        return self.total_pct > self.budget_pct

    def as_dict(self) -> dict:
        return {
            "bus": self.bus, "bitrate": self.bitrate, "data_bitrate": self.data_bitrate, "fd": self.fd,
            "budget_pct": self.budget_pct, "total_pct": round(self.total_pct, 3),
            "frames_per_s": round(self.frames_per_s, 1), "over_budget": self.over_budget,
            "messages": [
                {"message": r.message, "id": f"0x{r.frame_id:03X}", "dlc": r.dlc, "period_ms": r.period_ms,
                 "sender": r.sender, "worst_case_bits": r.bits, "frames_per_s": r.frames_per_s,
                 "load_pct": round(r.load_pct, 3)} for r in self.rows],
        }


def bus_load(bus: BusProtocol, *, bitrate: int, fd: bool = False, data_bitrate: int | None = None,
             budget_pct: float = 60.0, present_nodes: Iterable[str] | None = None,
             mode: str = "realtime", authenticated: Iterable[str] = ()) -> BusLoadReport:
    """Worst-case load of ``bus`` at ``bitrate`` with the nodes in ``present_nodes`` sending.

    ``mode`` "realtime" leaves out lock-step-only frames; "lockstep" counts one ClockAck per
    sending node and tick. A SecOC authenticator (``<message>Auth``) counts only when its message
    is in ``authenticated``; it goes out with every frame of its message.
    """
    authenticated = set(authenticated)
    if mode not in ("realtime", "lockstep"):
        raise ValueError(f"mode: expected 'realtime' or 'lockstep', got {mode!r}")
    present = None if present_nodes is None else set(present_nodes)
    rows = []
    for m in sorted(bus.messages.values(), key=lambda m: m.frame_id):
        if m.lockstep_only and mode == "realtime":
            continue
        if present is not None and not (set(m.senders) & present):
            continue
        if (m.name.endswith("Auth") and m.name[:-4] in bus.messages
                and m.name[:-4] not in authenticated):
            continue
        period = m.cycle_time_ms if m.send_type == "Cyclic" else m.min_interval_ms
        if not period:
            continue
        if fd:
            seconds = fd_frame_time_s(m.dlc, bitrate, data_bitrate or bitrate, m.is_extended)
            bits = seconds * bitrate
        else:
            bits = float(classic_frame_bits(m.dlc, m.is_extended))
            seconds = bits / bitrate
        fps = 1000.0 / period
        if m.lockstep_only and m.name == "ClockAck":
            fps *= len(set(m.senders) & present) if present is not None else len(m.senders)
        rows.append(LoadRow(m.name, m.frame_id, m.dlc, float(period), ",".join(m.senders), round(bits, 2),
                            fps, 100.0 * seconds * fps))
    return BusLoadReport(bus.name, bitrate, data_bitrate if fd else None, fd, budget_pct, tuple(rows))


def check_budget(reports: Iterable[BusLoadReport]) -> None:
    """Raise :class:`BusLoadError` naming every bus whose worst-case load exceeds its budget."""
    over = [r for r in reports if r.over_budget]
    if over:
        detail = "; ".join(f"bus {r.bus}: {r.total_pct:.1f} % worst case at {r.bitrate} bit/s, "
                           f"budget {r.budget_pct:g} %" for r in over)
        raise BusLoadError(f"bus load over budget: {detail} (lower cycle rates, split the bus, "
                           f"or use CAN FD)")


def busload_reports(cfg, buses, protocol=None):
    """Worst-case load of each of ``buses`` (name: :class:`~vsis_hil.protocol.buses.BusConfig`) with
    the nodes of the bench configuration ``cfg`` sending (its present nodes, its authenticated
    messages)."""
    from vsis_hil.protocol import load_protocol

    protocol = protocol or load_protocol()
    present = cfg.present_nodes()
    return [bus_load(protocol.bus(name), bitrate=b.bitrate, fd=b.fd, data_bitrate=b.data_bitrate,
                     budget_pct=b.budget_pct, present_nodes=present,
                     authenticated=cfg.security.messages if cfg.security.authentication else ())
            for name, b in buses.items() if name in protocol.buses]
