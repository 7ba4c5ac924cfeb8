"""A compiled codec for the bench's DBC messages.

cantools parses and checks the DBC; this module compiles each message once into a list of
(shift, mask, scale, offset, range) entries and packs frames with integer arithmetic, which is
several times faster than ``cantools.Message.encode`` (see ``tools/bench_protocol.py``) and exact
to the same bits (``tests/protocol/test_protocol_codec.py`` compares the two on every message).

Encoding is strict: every signal must be given, a value outside its DBC range raises
:class:`~vsis_hil.errors.EncodeError` naming the message, the signal and the range, never wraps.
Only little-endian, non-multiplexed integer signals are supported; :mod:`vsis_hil.protocol.dbc`
refuses a DBC that has others.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

from vsis_hil.errors import EncodeError, ProtocolError
from vsis_hil.protocol.e2e import COUNTER_MODULO, frame_crc

_E2E_SIGNALS = ("Crc", "Counter")


@dataclass(frozen=True)
class SignalCodec:
    dbc_name: str
    py_name: str
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    minimum: float
    maximum: float
    unit: str
    choices: Mapping[int, str] | None
    comment: str | None
    receivers: tuple[str, ...] = ()

    @property
    def integer(self) -> bool:
        return self.scale == 1 and self.offset == 0 and float(self.scale).is_integer()


class MessageCodec:
    """Encode and decode one DBC message; protected messages get counter and CRC."""

    __slots__ = ("name", "bus", "frame_id", "dlc", "is_extended", "cycle_time_ms", "min_interval_ms",
                 "send_type", "senders", "receivers", "data_id", "signals", "comment", "lockstep_only",
                 "_enc", "_dec", "_py_names")

    def __init__(self, *, name: str, bus: str, frame_id: int, dlc: int, is_extended: bool,
                 cycle_time_ms: int | None, min_interval_ms: int | None, send_type: str,
                 senders: tuple[str, ...], data_id: int | None, signals: tuple[SignalCodec, ...],
                 comment: str | None = None, lockstep_only: bool = False) -> None:
        self.name = name
        self.bus = bus
        self.frame_id = frame_id
        self.dlc = dlc
        self.is_extended = is_extended
        self.cycle_time_ms = cycle_time_ms
        self.min_interval_ms = min_interval_ms
        self.send_type = send_type
        self.senders = senders
        self.data_id = data_id
        self.signals = signals
        self.comment = comment
        self.lockstep_only = lockstep_only
        self.receivers = tuple(sorted({r for s in signals for r in s.receivers}))
        payload = [s for s in signals if s.dbc_name not in _E2E_SIGNALS or data_id is None]
        self._py_names = frozenset(s.py_name for s in payload)
        enc = []
        for s in payload:
            mask = (1 << s.length) - 1
            # a millionth of a step absorbs float noise of values computed as raw * scale
            eps = abs(s.scale) * 1e-6
            enc.append((s.py_name, s.dbc_name, s.start, mask, s.scale, s.offset, s.minimum - eps, s.maximum + eps, s))
        self._enc = tuple(enc)
        dec = []
        for s in payload:
            mask = (1 << s.length) - 1
            sign = (1 << (s.length - 1)) if s.signed else 0
            as_int = s.scale == 1 and s.offset == 0
            dec.append((s.py_name, s.start, mask, sign, 1 << s.length, s.scale, s.offset, as_int))
        self._dec = tuple(dec)

    @property
    def protected(self) -> bool:
        return self.data_id is not None

    @property
    def py_names(self) -> frozenset[str]:
        return self._py_names

    def encode(self, values: Mapping[str, float], counter: int = 0) -> bytearray:
        """Pack ``values`` (Python signal names) into frame bytes; protect if the message is.

        Raises
        ------
        EncodeError
            a signal missing, unknown, not finite, or outside its DBC range.
        """
        word = 0
        try:
            for py, dbc, start, mask, scale, offset, lo, hi, sig in self._enc:
                v = values[py]
                if not lo <= v <= hi:
                    raise EncodeError(self._range_text(sig, v))
                word |= (round((v - offset) / scale) & mask) << start
        except KeyError as err:
            raise EncodeError(f"{self.name}: signal {err.args[0]!r} missing "
                              f"(expected {', '.join(sorted(self._py_names))})") from None
        except TypeError:
            raise EncodeError(self._type_text(values)) from None
        if len(values) != len(self._enc):
            extra = sorted(set(values) - self._py_names)
            raise EncodeError(f"{self.name}: unknown signal {extra[0]!r} "
                              f"(expected {', '.join(sorted(self._py_names))})")
        data = bytearray(word.to_bytes(self.dlc, "little"))
        if self.data_id is not None:
            data[1] = (data[1] & 0xF0) | (counter % COUNTER_MODULO)
            data[0] = frame_crc(self.data_id, data)
        return data

    def decode(self, data: bytes | bytearray) -> dict[str, float]:
        """Unpack frame bytes into Python-named physical values (E2E fields excluded)."""
        if len(data) < self.dlc:
            raise ProtocolError(f"{self.name}: expected {self.dlc} data bytes, got {len(data)}")
        word = int.from_bytes(data[: self.dlc], "little")
        out = {}
        for py, start, mask, sign, span, scale, offset, as_int in self._dec:
            raw = (word >> start) & mask
            if raw & sign:
                raw -= span
            out[py] = raw if as_int else raw * scale + offset
        return out

    def clip(self, values: Mapping[str, float]) -> dict[str, float]:
        """``values`` limited to their signals' DBC ranges (a sensor or status at its range end).

        Non-finite values pass unchanged so that :meth:`encode` still refuses them; compare the
        result with the input to count what was limited.
        """
        out = dict(values)
        for py, dbc, start, mask, scale, offset, lo, hi, sig in self._enc:
            v = out.get(py)
            if v is None:
                continue
            if v < sig.minimum:
                out[py] = sig.minimum
            elif v > sig.maximum:
                out[py] = sig.maximum
        return out

    @staticmethod
    def counter_of(data: bytes | bytearray) -> int:
        return data[1] & 0x0F

    def _range_text(self, sig: SignalCodec, value: float) -> str:
        unit = f" {sig.unit}" if sig.unit else ""
        if isinstance(value, float) and not math.isfinite(value):
            return f"{self.name}.{sig.dbc_name} ({sig.py_name}): expected a finite number, got {value!r}"
        return (f"{self.name}.{sig.dbc_name} ({sig.py_name}): expected {sig.minimum:g}..{sig.maximum:g}{unit}, "
                f"got {value!r}")

    def _type_text(self, values: Mapping[str, float]) -> str:
        for py, dbc, *_ in self._enc:
            v = values.get(py)
            if not isinstance(v, (int, float)):
                return f"{self.name}.{dbc} ({py}): expected a number, got {v!r}"
        return f"{self.name}: expected numbers"

    def __repr__(self) -> str:
        return f"MessageCodec({self.name!r}, bus={self.bus!r}, id=0x{self.frame_id:03X}, dlc={self.dlc})"


class TxChannel:
    """Sender side of one message: keeps the alive counter and encodes the next frame."""

    __slots__ = ("codec", "counter")

    def __init__(self, codec: MessageCodec) -> None:
        self.codec = codec
        self.counter = 0

    def encode(self, values: Mapping[str, float]) -> bytearray:
        data = self.codec.encode(values, self.counter)
        self.counter = (self.counter + 1) % COUNTER_MODULO
        return data
