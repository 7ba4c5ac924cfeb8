"""A compiled codec for the bench's DBC messages.

cantools parses and checks the DBC; this module compiles each message once, at DBC load, into
specialised Python functions (source built from the message's bit layout and ``exec``'d, the way
:mod:`dataclasses` and :func:`collections.namedtuple` generate code): one expression packs all
signals into one integer with the shifts, masks, scales and range limits as constants, one
unpacks them, and the E2E CRC is seven table lookups from the message's precomputed data-id state.
There is no per-signal loop, which makes a frame several times cheaper than the table-walking
codec (``tools/bench_protocol.py`` keeps that one as its baseline) and many times cheaper than
``cantools.Message.encode``, exact to the same bits (``tests/protocol/test_protocol_codec.py``
compares the two on every message).

Values come as a mapping of Python signal names (``encode``, ``decode``) or as a fixed-layout
record, a sequence in the order of :attr:`MessageCodec.fields` (``encode_record``,
``decode_record``). Frames come as ``bytes`` (``encode_frame``: what goes on the bus is what the
log records) or, for callers that patch them, as ``bytearray`` (``encode``).

Encoding is strict: every signal must be given, a value outside its DBC range raises
:class:`~vsis_hil.errors.EncodeError` naming the message, the signal and the range, never wraps.
The compiled functions only take the path where every check passes; anything else (a missing,
unknown, non-finite, out-of-range or non-numeric value) goes to the reference implementation
(:meth:`MessageCodec._encode_reference`), which raises the error with its exact text.
Only little-endian, non-multiplexed integer signals are supported; :mod:`vsis_hil.protocol.dbc`
refuses a DBC that has others.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

from vsis_hil.errors import EncodeError, ProtocolError
from vsis_hil.protocol.e2e import _TABLE, COUNTER_MODULO, crc_prefix, frame_crc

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


def _lit(value, ns: dict, name: str) -> str:
    """Source text for a constant: a literal for plain ints and finite floats (``repr`` round-trips
    a float exactly, and keeps int versus float, so the arithmetic is the reference's), else a name
    bound in the generated functions' namespace."""
    if type(value) is int or (type(value) is float and math.isfinite(value)):
        return f"({value!r})"
    ns[name] = value
    return name


def _compile(codec: "MessageCodec") -> dict:
    """The message's specialised functions: ``encode_frame``, ``encode_record``, ``decode``,
    ``decode_record`` and ``clip``, generated from its layout and ``exec``'d once.

    Every expression is the reference implementation's arithmetic with the constants folded in,
    so the bits are the same; a step is left out only where it is an identity on every value
    that can reach it (``(v - 0) / 1`` is ``v``, ``+ 0`` after a product of an int and a positive
    scale), and every failed check hands the call to the reference, which raises its error.
    """
    ns: dict = {"_T": _TABLE, "_enc_ref": codec._encode_reference, "_rec_ref": codec._encode_record_reference,
                "_dec_ref": codec._decode_reference}
    payload = codec._payload
    n = len(payload)
    dlc = codec.dlc
    vs = [f"v{i}" for i in range(n)]
    checks, packs, exprs, clips, rclips = [], [], [], [], []
    for i, s in enumerate(payload):
        mask = (1 << s.length) - 1
        eps = abs(s.scale) * 1e-6
        lo = _lit(s.minimum - eps, ns, f"_lo{i}")
        hi = _lit(s.maximum + eps, ns, f"_hi{i}")
        sc = _lit(s.scale, ns, f"_sc{i}")
        off = _lit(s.offset, ns, f"_off{i}")
        v = vs[i]
        checks.append(f"{lo} <= {v} <= {hi}")
        exact_int = max(abs(s.minimum), abs(s.maximum)) < 2.0 ** 53
        if s.scale == 1 and s.offset == 0 and exact_int:
            q = f"round({v})"
        elif s.offset == 0:
            q = f"round({v} / {sc})"
        elif s.scale == 1 and exact_int:
            q = f"round({v} - {off})"
        else:
            q = f"round(({v} - {off}) / {sc})"
        shift = f" << {s.start}" if s.start else ""
        packs.append(f"(({q} & {mask}){shift})")
        raw = f"((w >> {s.start}) & {mask})" if s.start else f"(w & {mask})"
        if s.signed:
            sign = 1 << (s.length - 1)
            raw = f"(({raw} ^ {sign}) - {sign})"
        if s.scale == 1 and s.offset == 0:
            exprs.append(raw)
        elif s.offset == 0 and type(s.offset) in (int, float) and s.scale > 0:
            exprs.append(f"{raw} * {sc}")
        else:
            exprs.append(f"{raw} * {sc} + {off}")
        mn = _lit(s.minimum, ns, f"_mn{i}")
        mx = _lit(s.maximum, ns, f"_mx{i}")
        clips.append(f"    v = out.get({s.py_name!r})\n"
                     f"    if v is not None:\n"
                     f"        if v < {mn}:\n"
                     f"            out[{s.py_name!r}] = {mn}\n"
                     f"        elif v > {mx}:\n"
                     f"            out[{s.py_name!r}] = {mx}\n")
        rclips.append(f"    if {v} < {mn}:\n"
                      f"        {v} = {mn}\n"
                      f"    elif {v} > {mx}:\n"
                      f"        {v} = {mx}\n")
    word = " | ".join(packs) if packs else "0"
    if codec.data_id is not None:
        overlap = any(s.start < 12 for s in payload)
        keep = f" & {((1 << (8 * dlc)) - 1) & ~0xFFF}" if overlap else ""
        crc = str(crc_prefix(codec.data_id))
        for k in range(1, dlc):
            crc = f"_T[{crc} ^ b[{k}]]"
        finish = [f"w = (({word}){keep}) | ((counter % {COUNTER_MODULO}) << 8)",
                  f"b = w.to_bytes({dlc}, 'little')",
                  f"return (w | {crc}).to_bytes({dlc}, 'little')"]
    else:
        finish = [f"return ({word}).to_bytes({dlc}, 'little')"]
    cond = " and ".join(checks) if checks else "True"

    def block(lines, depth):
        return "".join("    " * depth + line + "\n" for line in lines)

    fetch = [f"{v} = values[{s.py_name!r}]" for v, s in zip(vs, payload)]
    unpack = f"{', '.join(vs)}, = seq" if n else "() = seq"
    src = (
        "def encode_frame(values, counter=0):\n"
        "    try:\n"
        f"        if len(values) == {n}:\n"
        + block(fetch, 3)
        + f"            if {cond}:\n"
        + block(finish, 4)
        + "    except Exception:\n"
        "        pass\n"
        "    return _enc_ref(values, counter)\n"
        "\n"
        "def encode_record(seq, counter=0):\n"
        "    try:\n"
        + block([unpack], 2)
        + f"        if {cond}:\n"
        + block(finish, 3)
        + "    except Exception:\n"
        "        pass\n"
        "    return _rec_ref(seq, counter)\n"
        "\n"
        "def decode(data):\n"
        f"    if len(data) != {dlc}:\n"
        "        return _dec_ref(data)\n"
        "    w = int.from_bytes(data, 'little')\n"
        "    return {" + ", ".join(f"{s.py_name!r}: {e}" for s, e in zip(payload, exprs)) + "}\n"
        "\n"
        "def decode_record(data):\n"
        f"    if len(data) != {dlc}:\n"
        "        return tuple(_dec_ref(data).values())\n"
        "    w = int.from_bytes(data, 'little')\n"
        "    return (" + "".join(f"{e}, " for e in exprs) + ")\n"
        "\n"
        "def as_dict(rec):\n"
        + block([unpack.replace("seq", "rec")], 1)
        + "    return {" + ", ".join(f"{s.py_name!r}: {v}" for s, v in zip(payload, vs)) + "}\n"
        "\n"
        "def clip(values):\n"
        "    out = dict(values)\n"
        + "".join(clips) +
        "    return out\n"
        "\n"
        "def clip_record(rec):\n"
        + block([unpack.replace("seq", "rec")], 1)
        + "".join(rclips)
        + "    return (" + "".join(f"{v}, " for v in vs) + ")\n"
    )
    exec(compile(src, f"<codec {codec.name}>", "exec"), ns)
    ns["__source__"] = src
    return ns


class MessageCodec:
    """Encode and decode one DBC message; protected messages get counter and CRC.

    The per-message functions are attributes, compiled at construction (see :func:`_compile`):

    - ``encode_frame(values, counter=0) -> bytes``: pack a mapping of Python signal names;
    - ``encode_record(seq, counter=0) -> bytes``: pack a sequence in :attr:`fields` order;
    - ``decode(data) -> dict``: Python-named physical values (E2E fields excluded);
    - ``decode_record(data) -> tuple``: the same values in :attr:`fields` order;
    - ``as_dict(record) -> dict``: a record as the mapping ``decode`` returns;
    - ``clip(values) -> dict``: values limited to their DBC ranges;
    - ``clip_record(record) -> tuple``: the same for a record in :attr:`fields` order.

    :meth:`encode` is ``encode_frame`` as a ``bytearray``, for callers that patch a frame.
    """

    __slots__ = ("name", "bus", "frame_id", "dlc", "is_extended", "cycle_time_ms", "start_delay_ms", "min_interval_ms",
                 "send_type", "senders", "receivers", "data_id", "signals", "comment", "lockstep_only",
                 "fields", "index", "encode_frame", "encode_record", "decode", "decode_record", "as_dict", "clip",
                 "clip_record",
                 "_payload", "_enc", "_dec", "_py_names", "_source")

    def __init__(self, *, name: str, bus: str, frame_id: int, dlc: int, is_extended: bool,
                 cycle_time_ms: int | None, min_interval_ms: int | None, send_type: str,
                 senders: tuple[str, ...], data_id: int | None, signals: tuple[SignalCodec, ...],
                 comment: str | None = None, lockstep_only: bool = False, start_delay_ms: int = 0) -> None:
        self.name = name
        self.bus = bus
        self.frame_id = frame_id
        self.dlc = dlc
        self.is_extended = is_extended
        self.cycle_time_ms = cycle_time_ms
        #: a cyclic message's offset in its cycle (DBC ``GenMsgStartDelayTime``): it goes out when
        #: ``t_ms % cycle_time_ms == start_delay_ms``, so that a bus's messages do not all share one tick
        self.start_delay_ms = start_delay_ms
        self.min_interval_ms = min_interval_ms
        self.send_type = send_type
        self.senders = senders
        self.data_id = data_id
        self.signals = signals
        self.comment = comment
        self.lockstep_only = lockstep_only
        self.receivers = tuple(sorted({r for s in signals for r in s.receivers}))
        payload = tuple(s for s in signals if s.dbc_name not in _E2E_SIGNALS or data_id is None)
        self._payload = payload
        #: the Python signal names of a record, in DBC signal order (E2E fields excluded)
        self.fields: tuple[str, ...] = tuple(s.py_name for s in payload)
        #: Python signal name -> position in a record
        self.index: dict[str, int] = {py: i for i, py in enumerate(self.fields)}
        self._py_names = frozenset(self.fields)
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
        ns = _compile(self)
        self.encode_frame = ns["encode_frame"]
        self.encode_record = ns["encode_record"]
        self.decode = ns["decode"]
        self.decode_record = ns["decode_record"]
        self.as_dict = ns["as_dict"]
        self.clip = ns["clip"]
        self.clip_record = ns["clip_record"]
        self._source = ns["__source__"]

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
        return bytearray(self.encode_frame(values, counter))

    # -- the reference implementation: the compiled functions' fallback and their specification --
    def _encode_reference(self, values: Mapping[str, float], counter: int = 0) -> bytes:
        """Pack by walking the signal table; raises the errors the compiled path defers to it."""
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
        return bytes(data)

    def _encode_record_reference(self, seq, counter: int = 0) -> bytes:
        try:
            n = len(seq)
        except TypeError:
            raise EncodeError(f"{self.name}: expected a sequence of {len(self.fields)} values "
                              f"({', '.join(self.fields)}), got {seq!r}") from None
        if n != len(self.fields):
            raise EncodeError(f"{self.name}: expected {len(self.fields)} values ({', '.join(self.fields)}), "
                              f"got {n}")
        return self._encode_reference(dict(zip(self.fields, seq)), counter)

    def _decode_reference(self, data: bytes | bytearray) -> dict[str, float]:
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

    def _clip_reference(self, values: Mapping[str, float]) -> dict[str, float]:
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
    """Sender side of one message: keeps the alive counter and encodes the next frame.

    :meth:`encode_frame` and :meth:`encode_record` return the ``bytes`` that go on the bus, which
    are also the bytes a frame log records: a frame is encoded once.
    """

    __slots__ = ("codec", "counter", "_frame", "_record")

    def __init__(self, codec: MessageCodec) -> None:
        self.codec = codec
        self.counter = 0
        self._frame = codec.encode_frame
        self._record = codec.encode_record

    def encode_frame(self, values: Mapping[str, float] | tuple) -> bytes:
        """The next frame of ``values``: a mapping of Python signal names, or a record tuple in
        :attr:`~MessageCodec.fields` order (what node logic may return instead of a dict); the
        counter advances."""
        if type(values) is tuple:
            data = self._record(values, self.counter)
        else:
            data = self._frame(values, self.counter)
        self.counter = (self.counter + 1) % COUNTER_MODULO
        return data

    def encode_record(self, record: Sequence[float]) -> bytes:
        """The next frame of ``record`` (values in the codec's :attr:`~MessageCodec.fields` order)."""
        data = self._record(record, self.counter)
        self.counter = (self.counter + 1) % COUNTER_MODULO
        return data

    def encode(self, values: Mapping[str, float] | tuple) -> bytearray:
        """:meth:`encode_frame` as a ``bytearray``, for callers that patch a frame."""
        return bytearray(self.encode_frame(values))
