"""What the bus defines, read once from the compiled DBC: the one place every module asks.

A :class:`Contract` is built from a :class:`~vsis_hil.protocol.dbc.Protocol` (``protocol.contract``)
and answers, from the DBC alone:

- the messages and their signals with the Python names (:mod:`vsis_hil.protocol.names` holds the
  one name table), frame ids, per bus;
- the nodes of each bus (``BU_``) with their node ids (node attribute ``VsisNodeId``), the messages
  each node sends (the message's senders) and receives (a signal's receivers);
- the send schedule of a cyclic message in ticks of a given step (``GenMsgCycleTime``,
  ``GenMsgStartDelayTime``);
- the value tables (``VAL_``) as :class:`~enum.IntEnum` classes: :attr:`Contract.SettingId`,
  :attr:`Contract.AckStatus`, :attr:`Contract.NodeState`, any other by :meth:`Contract.enum`;
- each node's heartbeat frame id (``Heartbeat_<node>``, its node state) and the lock-step clock's
  ``Clock`` and ``ClockAck`` ids.

Everything is computed when the contract is built; a node or runner copies what it needs into its
own attributes at construction, so nothing here runs per tick. :func:`default_contract` is the
contract of the shipped DBC files. The contract's own checks (one node id per node on every bus,
unique ids, a heartbeat of the node's own, one clock id on every bus) are findings of
:func:`~vsis_hil.protocol.dbc.check_protocol`, like the rest of the DBC check.

The cores (``sim_plant``, ``servo_emulator``, ``vsis_hil.control``) never import this module: their
own constants (the plant's sensor order, the law's setting names and answers) are checked against it
by the node adapters when they are built.
"""

from __future__ import annotations

from enum import IntEnum
from typing import TYPE_CHECKING, Iterable, Mapping

from vsis_hil.errors import ProtocolError

if TYPE_CHECKING:
    from vsis_hil.protocol.codec import MessageCodec
    from vsis_hil.protocol.dbc import Protocol

__all__ = ["Contract", "default_contract", "TICK_S", "HEARTBEAT_PREFIX", "NODE_ID_ATTRIBUTE"]

#: the bench's step, s (the DBC's cycle times are whole milliseconds)
TICK_S = 0.001
#: heartbeat messages are named ``Heartbeat_<DBC node>``
HEARTBEAT_PREFIX = "Heartbeat_"
#: the DBC node attribute holding a node's numeric id (``ClockAck.NodeId``)
NODE_ID_ATTRIBUTE = "VsisNodeId"

#: value tables the bench names, as (message, signal) of the table (``None``: any heartbeat's)
_NAMED_TABLES = {"SettingId": ("VssSetting", "SettingId"), "AckStatus": ("VssSettingAck", "Status"),
                 "NodeState": (None, "NodeState")}


def _node_id_of(node) -> int | None:
    attrs = getattr(getattr(node, "dbc", None), "attributes", None) or {}
    a = attrs.get(NODE_ID_ATTRIBUTE)
    return None if a is None or not a.value else int(a.value)


class Contract:
    """The bus as the DBC defines it (see the module docstring).

    Parameters
    ----------
    protocol : Protocol
        The compiled DBC files, one per bus.

    Attributes
    ----------
    nodes : dict[str, tuple[str, ...]]
        Per bus, its nodes in ``BU_`` order.
    node_ids : dict[str, int]
        DBC node -> node id (``VsisNodeId``), over all buses.
    heartbeat_ids : dict[str, int]
        DBC node -> frame id of its ``Heartbeat_<node>`` message.
    clock_id, clock_ack_id : int
        Frame ids of ``Clock`` and ``ClockAck`` (the same on every bus that has them).
    findings : list[str]
        What the DBC gets wrong for the contract (empty when all is well).
    """

    def __init__(self, protocol: "Protocol") -> None:
        self.protocol = protocol
        self.findings: list[str] = []
        self.nodes: dict[str, tuple[str, ...]] = {}
        self.node_ids: dict[str, int] = {}
        for bus_name, bus in protocol.buses.items():
            db_nodes = tuple(getattr(bus.db, "nodes", ()) or ())
            self.nodes[bus_name] = tuple(n.name for n in db_nodes)
            for n in db_nodes:
                nid = _node_id_of(n)
                if nid is None:
                    self.findings.append(f"{bus.path.name}: node {n.name}: no {NODE_ID_ATTRIBUTE}")
                elif self.node_ids.setdefault(n.name, nid) != nid:
                    self.findings.append(f"{bus.path.name}: node {n.name}: {NODE_ID_ATTRIBUTE} {nid}, "
                                         f"{self.node_ids[n.name]} on another bus")
        seen: dict[int, str] = {}
        for name, nid in self.node_ids.items():
            if nid in seen:
                self.findings.append(f"node id {nid} of {name} is also {seen[nid]}'s")
            seen.setdefault(nid, name)
        #: node id -> DBC node
        self.node_names: dict[int, str] = {v: k for k, v in self.node_ids.items()}
        self.heartbeat_ids: dict[str, int] = {}
        node_states: dict[str, dict] = {}
        for codec in protocol.all_messages():
            if codec.name.startswith(HEARTBEAT_PREFIX):
                node = codec.name[len(HEARTBEAT_PREFIX):]
                if node not in self.node_ids:
                    self.findings.append(f"{codec.name}: no DBC node {node}")
                elif node not in codec.senders:
                    self.findings.append(f"{codec.name}: sent by {', '.join(codec.senders)}, not by {node}")
                elif self.heartbeat_ids.setdefault(node, codec.frame_id) != codec.frame_id:
                    self.findings.append(f"{codec.name}: frame id 0x{codec.frame_id:03X} on one bus, "
                                         f"0x{self.heartbeat_ids[node]:03X} on another")
                sig = next((s for s in codec.signals if s.dbc_name == "NodeState"), None)
                node_states[codec.name] = {int(v): str(n) for v, n in (sig.choices or {}).items()} if sig else {}
        if len({tuple(sorted(v.items())) for v in node_states.values()}) > 1:
            self.findings.append(f"the heartbeats' NodeState value tables differ ({', '.join(sorted(node_states))})")
        #: heartbeat frame id -> DBC node
        self.heartbeat_nodes: dict[int, str] = {v: k for k, v in self.heartbeat_ids.items()}
        self.clock_id = self._one_id("Clock")
        self.clock_ack_id = self._one_id("ClockAck")
        self._enums: dict[tuple[str, str], type[IntEnum]] = {}
        for attr, (message, signal) in _NAMED_TABLES.items():
            if message is None:
                message = next((f"{HEARTBEAT_PREFIX}{n}" for n in self.heartbeat_ids), f"{HEARTBEAT_PREFIX}CONTROLLER")
            try:
                setattr(self, attr, self.enum(message, signal, attr))
            except ProtocolError as err:
                self.findings.append(str(err))

    # -- messages and signals ---------------------------------------------------------------------
    def _one_id(self, name: str) -> int | None:
        ids = {b: bus.messages[name].frame_id for b, bus in self.protocol.buses.items() if name in bus.messages}
        if len(set(ids.values())) > 1:
            self.findings.append(f"{name}: frame ids differ between buses "
                                 f"({', '.join(f'{b} 0x{i:03X}' for b, i in ids.items())})")
        return next(iter(ids.values()), None)

    def message(self, name: str, bus: str | None = None) -> "MessageCodec":
        """The compiled message ``name`` (on ``bus``; needed only for names on several buses)."""
        return self.protocol.message(name, bus)

    def frame_id(self, name: str, bus: str | None = None) -> int:
        return self.protocol.message(name, bus).frame_id

    def signal_names(self, name: str, bus: str | None = None) -> dict[str, str]:
        """DBC signal name -> Python name of message ``name`` (E2E ``Crc``/``Counter`` excluded);
        a message on several buses (``Clock``) is taken from the first that has it."""
        if bus is None:
            bus = next((b for b, p in self.protocol.buses.items() if name in p.messages), None)
            if bus is None:
                raise ProtocolError(f"no message {name!r} in the protocol")
        codec = self.protocol.message(name, bus)
        return {s.dbc_name: s.py_name for s in codec.signals if s.py_name in codec.index}

    def sends(self, node: str, bus: str | None = None) -> tuple[str, ...]:
        """The messages ``node`` sends (it is a sender), on ``bus`` or every bus, in DBC order."""
        return self._select(bus, lambda c: node in c.senders)

    def receives(self, node: str, bus: str | None = None) -> tuple[str, ...]:
        """The messages ``node`` receives (a receiver of at least one signal), in DBC order."""
        return self._select(bus, lambda c: node in c.receivers)

    def _select(self, bus, keep) -> tuple[str, ...]:
        buses = self.protocol.buses if bus is None else {bus: self.protocol.bus(bus)}
        out: list[str] = []
        for b in buses.values():
            out.extend(n for n, c in b.messages.items() if keep(c) and n not in out)
        return tuple(out)

    def bus_of(self, name: str) -> str:
        return self.protocol.bus_of(name)

    # -- schedule ---------------------------------------------------------------------------------
    def cycle_ticks(self, name: str, dt_s: float = TICK_S, bus: str | None = None) -> tuple[int, int]:
        """``(cycle, phase)`` in ticks of ``dt_s`` of cyclic message ``name``: it goes out on the ticks
        ``k`` with ``k % cycle == phase`` (``GenMsgCycleTime``, ``GenMsgStartDelayTime``); an event
        message (no cycle time) is due every tick."""
        codec = self.protocol.message(name, bus)
        tick_ms = dt_s * 1000.0
        cycle = max(1, round((codec.cycle_time_ms or 1) / tick_ms))
        return cycle, round(codec.start_delay_ms / tick_ms) % cycle

    # -- value tables -----------------------------------------------------------------------------
    def enum(self, message: str, signal: str, name: str | None = None) -> type[IntEnum]:
        """The value table (``VAL_``) of ``message.signal`` (DBC names) as an :class:`IntEnum`."""
        key = (message, signal)
        cls = self._enums.get(key)
        if cls is not None:
            return cls
        try:
            codec = self.protocol.message(message)
        except ProtocolError:
            raise ProtocolError(f"no message {message} for the value table of {message}.{signal}") from None
        sig = next((s for s in codec.signals if s.dbc_name == signal), None)
        if sig is None or not sig.choices:
            raise ProtocolError(f"{message}.{signal}: expected a value table (VAL_), got none")
        members = {str(label): int(value) for value, label in sorted(sig.choices.items())}
        cls = IntEnum(name or f"{message}{signal}", members)
        cls.__doc__ = f"DBC value table of {message}.{signal}."
        self._enums[key] = cls
        return cls

    # -- nodes ------------------------------------------------------------------------------------
    def node_id(self, node: str) -> int:
        try:
            return self.node_ids[node]
        except KeyError:
            raise ProtocolError(f"no DBC node {node!r} (have {', '.join(self.node_ids)})") from None

    def heartbeat_id(self, node: str) -> int:
        try:
            return self.heartbeat_ids[node]
        except KeyError:
            raise ProtocolError(f"no heartbeat message {HEARTBEAT_PREFIX}{node} in the DBC") from None

    def heartbeats(self, nodes: Iterable[str]) -> dict[int, str]:
        """Heartbeat frame id -> node, of ``nodes``."""
        return {self.heartbeat_id(n): n for n in nodes}

    def check_names(self, what: str, names: Iterable[str], table: Mapping[str, int] | type[IntEnum]) -> None:
        """Raise :class:`ProtocolError` unless every one of ``names`` (a core's own constants) is a
        member of ``table`` (a DBC value table): how a core's vocabulary is held to the DBC."""
        have = table.__members__ if isinstance(table, type) else table
        missing = [n for n in names if n not in have]
        if missing:
            raise ProtocolError(f"{what}: {', '.join(missing)} not in the DBC's table "
                                f"(have {', '.join(have)})")


def default_contract() -> Contract:
    """The contract of the shipped DBC files (loaded and checked once per process)."""
    from vsis_hil.protocol.dbc import load_protocol

    return load_protocol().contract


def __getattr__(name: str):
    # the shipped DBC's value tables the bench names (``from vsis_hil.protocol.contract import
    # NodeState``): read from the DBC when first imported, the module itself loads no DBC
    if name in _NAMED_TABLES:
        return getattr(default_contract(), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
