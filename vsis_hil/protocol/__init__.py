"""The bench's CAN protocol: the DBC contract, the codec, E2E protection and the bus-load budget.

The DBC files under ``can_dbc/`` are the single source of truth. :func:`load_protocol` reads them
once (cantools, strict), checks the contract and compiles every message into a fast codec; nodes
encode and decode through :class:`~vsis_hil.protocol.codec.MessageCodec` objects and protect
safety-relevant frames with :mod:`~vsis_hil.protocol.e2e`.
"""

from vsis_hil.protocol.dbc import Protocol, load_protocol
from vsis_hil.protocol.e2e import E2EChecker, E2EOutcome, E2EState, crc8_j1850

__all__ = ["Protocol", "load_protocol", "E2EChecker", "E2EOutcome", "E2EState", "crc8_j1850"]
