"""Codec round trips of every message at its range limits, one step beyond, and against cantools."""

from __future__ import annotations

import math
import random

import pytest

from vsis_hil.errors import EncodeError
from vsis_hil.protocol import load_protocol

PROTOCOL = load_protocol()
MESSAGES = sorted(PROTOCOL.all_messages(), key=lambda m: (m.bus, m.frame_id))
IDS = [f"{m.bus}:{m.name}" for m in MESSAGES]


def _payload(m):
    return [s for s in m.signals if s.py_name not in ("crc", "counter") or not m.protected]


def _values(m, pick):
    return {s.py_name: pick(s) for s in _payload(m)}


@pytest.mark.parametrize("m", MESSAGES, ids=IDS)
@pytest.mark.parametrize("edge", ["minimum", "maximum"])
def test_round_trip_at_range_limits(m, edge):
    values = _values(m, lambda s: getattr(s, edge))
    data = m.encode(values, counter=7)
    assert len(data) == m.dlc
    back = m.decode(data)
    for s in _payload(m):
        # exact to half a quantisation step
        assert back[s.py_name] == pytest.approx(values[s.py_name], abs=abs(s.scale) / 2 + 1e-12), s.dbc_name


@pytest.mark.parametrize("m", MESSAGES, ids=IDS)
def test_one_step_beyond_range_is_a_clear_error(m):
    for s in _payload(m):
        for edge, step in (("minimum", -1), ("maximum", +1)):
            values = _values(m, lambda x: x.minimum)
            values[s.py_name] = getattr(s, edge) + step * abs(s.scale)
            with pytest.raises(EncodeError) as info:
                m.encode(values)
            text = str(info.value)
            assert text.startswith(f"{m.name}.{s.dbc_name} ({s.py_name}): expected "), text
            assert f"got {values[s.py_name]!r}" in text


@pytest.mark.parametrize("m", MESSAGES, ids=IDS)
def test_matches_cantools_bit_for_bit(m):
    """The compiled codec produces the bytes cantools produces, and decodes cantools' bytes."""
    db = PROTOCOL.bus(m.bus).db
    cm = db.get_message_by_name(m.name)
    rng = random.Random(m.frame_id)
    for _ in range(20):
        values = {}
        for s in m.signals:
            raw_lo, raw_hi = math.ceil((s.minimum - s.offset) / s.scale - 1e-9), math.floor((s.maximum - s.offset) / s.scale + 1e-9)
            values[s.dbc_name] = rng.randint(raw_lo, raw_hi) * s.scale + s.offset
        ours_in = {s.py_name: values[s.dbc_name] for s in _payload(m)}
        counter = int(values["Counter"]) if m.protected else 0
        ours = m.encode(ours_in, counter=counter)
        theirs_in = dict(values)
        if m.protected:
            theirs_in["Crc"] = ours[0]
        theirs = cm.encode(theirs_in, strict=True, scaling=True)
        assert bytes(ours) == theirs
        decoded = cm.decode(theirs, decode_choices=False)
        for s in _payload(m):
            assert m.decode(theirs)[s.py_name] == pytest.approx(decoded[s.dbc_name], abs=1e-9)


def test_missing_and_unknown_signals_are_named():
    m = PROTOCOL.message("SurfaceCmd")
    with pytest.raises(EncodeError, match=r"^SurfaceCmd: signal 'dr_cmd_rad' missing \(expected da_cmd_rad, de_cmd_rad, dr_cmd_rad\)$"):
        m.encode({"de_cmd_rad": 0.0, "da_cmd_rad": 0.0})
    with pytest.raises(EncodeError, match=r"^SurfaceCmd: unknown signal 'x_rad'"):
        m.encode({"de_cmd_rad": 0.0, "da_cmd_rad": 0.0, "dr_cmd_rad": 0.0, "x_rad": 1.0})
    with pytest.raises(EncodeError, match=r"^SurfaceCmd.ElevatorCmd \(de_cmd_rad\): expected a finite number, got nan$"):
        m.encode({"de_cmd_rad": float("nan"), "da_cmd_rad": 0.0, "dr_cmd_rad": 0.0})
    with pytest.raises(EncodeError, match=r"^SurfaceCmd.ElevatorCmd \(de_cmd_rad\): expected a number, got 'a'$"):
        m.encode({"de_cmd_rad": "a", "da_cmd_rad": 0.0, "dr_cmd_rad": 0.0})


def test_resolution_fits_the_physics():
    """Surface positions to 1e-5 rad or finer, rates to 1e-4 rad/s, current to 0.01 A."""
    for name in ("SurfaceCmd", "ElevatorServoStatus", "AileronServoStatus", "MechControls"):
        for s in PROTOCOL.message(name).signals:
            if s.unit == "rad":
                assert s.scale <= 1e-5, (name, s.dbc_name)
    for s in PROTOCOL.message("SensorRates").signals:
        if s.unit == "rad/s":
            assert s.scale <= 1e-4
    assert PROTOCOL.message("ElevatorServoStatus").signals[4].dbc_name == "Current"
    assert PROTOCOL.message("ElevatorServoStatus").signals[4].scale <= 0.01


def test_short_frame_is_rejected_not_crashed():
    from vsis_hil.errors import ProtocolError
    with pytest.raises(ProtocolError, match=r"SensorRates: expected 8 data bytes, got 3"):
        PROTOCOL.message("SensorRates").decode(b"\x00\x01\x02")


def _random_values(m, rng, beyond=False):
    """Values on the quantisation grid and between grid points, as ints where the signal is
    integer; with ``beyond`` one signal a step outside its range."""
    values = {}
    for s in _payload(m):
        x = rng.uniform(s.minimum, s.maximum)
        if s.scale == 1 and s.offset == 0:
            x = round(x)
        values[s.py_name] = x
    if beyond and values:
        s = rng.choice(_payload(m))
        values[s.py_name] = s.maximum + abs(s.scale) if rng.random() < 0.5 else s.minimum - abs(s.scale)
    return values


@pytest.mark.parametrize("m", MESSAGES, ids=IDS)
def test_compiled_functions_match_the_reference_implementation(m):
    """The generated pack/unpack give the reference's bytes and values exactly (same types, same
    floats), from mappings and from records, for every counter value."""
    rng = random.Random(1000 + m.frame_id)
    for k in range(60):
        values = _random_values(m, rng)
        ref = m._encode_reference(values, k % 17)
        data = m.encode_frame(values, k % 17)
        assert type(data) is bytes and data == ref
        assert m.encode_record(tuple(values[f] for f in m.fields), k % 17) == ref
        assert m.encode_record([values[f] for f in m.fields], k % 17) == ref
        assert m.encode(values, k % 17) == bytearray(ref)
        dec = m.decode(data)
        want = m._decode_reference(data)
        assert list(dec.items()) == list(want.items())
        assert [type(v) for v in dec.values()] == [type(v) for v in want.values()]
        rec = m.decode_record(data)
        assert rec == tuple(want.values()) and m.as_dict(rec) == want
        # any payload bytes decode as the reference decodes them
        noise = bytes(rng.randrange(256) for _ in range(m.dlc))
        assert m.decode(noise) == m._decode_reference(noise)
        assert m.decode_record(noise) == tuple(m._decode_reference(noise).values())
        wide = {py: v * 1.5 for py, v in values.items()}
        assert m.clip(wide) == m._clip_reference(wide)
        clipped = m.clip_record(tuple(wide[f] for f in m.fields))
        assert type(clipped) is tuple and clipped == tuple(m._clip_reference(wide)[f] for f in m.fields)


@pytest.mark.parametrize("m", MESSAGES, ids=IDS)
def test_compiled_errors_are_the_reference_errors(m):
    rng = random.Random(2000 + m.frame_id)
    for _ in range(20):
        values = _random_values(m, rng, beyond=True)
        with pytest.raises(EncodeError) as ours:
            m.encode_frame(values)
        with pytest.raises(EncodeError) as ref:
            m._encode_reference(values)
        assert str(ours.value) == str(ref.value)
        with pytest.raises(EncodeError) as rec:
            m.encode_record(tuple(values[f] for f in m.fields))
        assert str(rec.value) == str(ref.value)


def test_record_errors_name_the_layout():
    m = PROTOCOL.message("SurfaceCmd")
    assert m.fields == ("de_cmd_rad", "da_cmd_rad", "dr_cmd_rad")
    assert m.index == {"de_cmd_rad": 0, "da_cmd_rad": 1, "dr_cmd_rad": 2}
    with pytest.raises(EncodeError, match=r"^SurfaceCmd: expected 3 values \(de_cmd_rad, da_cmd_rad, dr_cmd_rad\), got 2$"):
        m.encode_record((0.0, 0.0))
    with pytest.raises(EncodeError, match=r"^SurfaceCmd.ElevatorCmd \(de_cmd_rad\): expected a finite number, got inf$"):
        m.encode_record((float("inf"), 0.0, 0.0))
    with pytest.raises(EncodeError, match=r"^SurfaceCmd.AileronCmd \(da_cmd_rad\): expected a number, got None$"):
        m.encode_record((0.0, None, 0.0))


def test_numpy_scalars_encode_as_floats():
    import numpy as np

    m = PROTOCOL.message("ElevatorServoStatus")
    values = {"surface_rad": np.float64(-0.01234), "servo_rad": np.float64(0.0125), "current_a": np.float64(1.23),
              "engaged": np.int64(1), "active": np.float64(1.0), "saturated": 0, "torque_limited": False,
              "fault": 0, "reduction_active": 0}
    assert m.encode_frame(values, 3) == m._encode_reference(values, 3)


def test_tx_channel_frames_are_bytes_and_count():
    from vsis_hil.protocol.codec import TxChannel

    m = PROTOCOL.message("SurfaceCmd")
    tx = TxChannel(m)
    frames = [tx.encode_frame({"de_cmd_rad": 0.01, "da_cmd_rad": 0.0, "dr_cmd_rad": 0.0}),
              tx.encode_record((0.01, 0.0, 0.0)), tx.encode_frame((0.01, 0.0, 0.0)),
              bytes(tx.encode({"de_cmd_rad": 0.01, "da_cmd_rad": 0.0, "dr_cmd_rad": 0.0}))]
    assert all(type(f) is bytes for f in frames[:3])
    assert [m.counter_of(f) for f in frames] == [0, 1, 2, 3]
    assert frames == [m._encode_reference({"de_cmd_rad": 0.01, "da_cmd_rad": 0.0, "dr_cmd_rad": 0.0}, k)
                      for k in range(4)]
    with pytest.raises(EncodeError):
        tx.encode_record((9.0, 0.0, 0.0))
    assert tx.counter == 4  # a refused frame takes no counter value
