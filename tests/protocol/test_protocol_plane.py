"""The frame plane against the Python inbox and E2E checker it replaces in the router: the same
frames give the same outcomes, states, counts, decoded records, events and statistics."""

from __future__ import annotations

import random

import numpy as np
import pytest

from vsis_hil.nodes.base import Inbox, NodeLogic
from vsis_hil.nodes.offline import OfflineRouter, PlaneInbox
from vsis_hil.protocol.codec import TxChannel
from vsis_hil.protocol.dbc import load_protocol
from vsis_hil.protocol.e2e import COUNTER_MODULO, frame_crc

PROTOCOL = load_protocol()
CONSUMES = {"SurfaceCmd": "fbw", "VssSetting": "fbw", "SafetyPilotPanel": "fbw", "Heartbeat_CONTROLLER": "fbw",
            "SensorRates": "sim", "ElevatorServoStatus": "fbw", "SensorAirData": "sim"}


class Listener(NodeLogic):
    name = "listener"
    dbc_nodes = ("SERVO_ELEV",)
    consumes = CONSUMES

    def step(self, tick, inbox):
        return {}


def _values(codec, rng: random.Random) -> dict:
    """Random in-range values of every signal of ``codec``."""
    out = {}
    for sig in codec._payload:
        lo, hi = sig.minimum, sig.maximum
        if sig.scale == 1 and sig.offset == 0:
            out[sig.py_name] = rng.randint(int(lo), int(hi))
        else:
            out[sig.py_name] = rng.uniform(lo, hi)
    return out


def _stream(rng: random.Random, n: int):
    """(tick, now, [(message, frame bytes)], poll?) per step: good frames mixed with corrupted,
    repeated, skipped-counter, counter-15, truncated and missing ones."""
    tx = {name: TxChannel(PROTOCOL.message(name, bus)) for name, bus in CONSUMES.items()}
    last: dict[str, bytes] = {}
    t = 0.0
    for k in range(n):
        t += rng.choice((0.001, 0.001, 0.001, 0.002, 0.004, 0.012))
        frames = []
        for name in rng.sample(sorted(CONSUMES), rng.randint(0, len(CONSUMES))):
            codec = tx[name].codec
            r = rng.random()
            if r < 0.06 and name in last:
                data = last[name]  # repeated
            elif r < 0.10:
                b = bytearray(tx[name].encode_frame(_values(codec, rng)))
                b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)  # corrupted
                data = bytes(b)
            elif r < 0.14:
                for _ in range(rng.randint(1, 6)):  # frames lost on the way
                    tx[name].encode_frame(_values(codec, rng))
                data = tx[name].encode_frame(_values(codec, rng))
            elif r < 0.16 and codec.protected:
                b = bytearray(codec.encode(_values(codec, rng), 0))
                b[1] = (b[1] & 0xF0) | 15  # the counter value profile 1 never sends, with a right CRC
                b[0] = frame_crc(codec.data_id, b)
                data = bytes(b)
            elif r < 0.18:
                data = tx[name].encode_frame(_values(codec, rng))[: rng.randrange(codec.dlc)]  # truncated
            else:
                data = tx[name].encode_frame(_values(codec, rng))
            last[name] = data
            frames.append((name, data))
        yield k, t, frames, rng.random() < 0.7


def _snapshot(inbox, names):
    out = {}
    for name in names:
        chk = inbox.checker(name)
        out[name] = (inbox.record(name), inbox.get(name), inbox.fresh.get(name), inbox.last_tick.get(name),
                     [o.name for o in inbox.errors.get(name, [])], inbox.events.get(name),
                     None if chk is None else (chk.state, chk.fresh, chk.valid, dict(chk.counts), chk.lost_frames))
    out["stats"] = vars(inbox.stats).copy()
    return out


@pytest.mark.parametrize("seed", range(4))
def test_plane_inbox_is_the_python_inbox_frame_for_frame(seed):
    rng = random.Random(seed)
    clock = [0.0]
    ref = Inbox(PROTOCOL, CONSUMES, clock=lambda: clock[0])
    faults_ref, faults_plane = [], []
    ref.on_fault = lambda name, o: faults_ref.append((name, o.name))
    router = OfflineRouter(PROTOCOL, [Listener()])
    plane = router.inbox(router.logics[0])
    assert isinstance(plane, PlaneInbox)
    plane.on_fault = lambda name, o: faults_plane.append((name, o.name))
    names = sorted(CONSUMES)
    seen_states = set()
    for k, t, frames, poll in _stream(rng, 3000):
        clock[0] = t
        for inbox in (ref, plane):
            inbox.begin_tick()
            for name, data in frames:
                inbox.deliver_frame(name, data, k, t)
            if poll:
                inbox.poll_timeouts(t)
        a, b = _snapshot(ref, names), _snapshot(plane, names)
        assert a == b, f"seed {seed}, step {k}"
        seen_states |= {v[-1][0].name for key, v in a.items() if key != "stats" and v[-1] is not None}
    assert faults_ref == faults_plane
    outcomes = {o for _, o in faults_ref}
    # the stream reached every outcome and state the checker has
    assert outcomes == {"WRONG_CRC", "REPEATED", "WRONG_SEQUENCE", "TIMEOUT"}, outcomes
    assert seen_states >= {"INIT", "VALID", "INVALID"}, seen_states
    assert ref.stats.malformed > 0 and ref.stats.e2e_errors > 0


def test_plane_decodes_every_message_as_the_codec_does():
    """Every message of both buses, random values: the plane's record is ``decode_record``'s, its
    integer fields as int."""
    rng = random.Random(7)
    for bus in ("fbw", "sim"):
        names = sorted(PROTOCOL.bus(bus).messages)

        class All(NodeLogic):
            name = "all"
            consumes = {n: bus for n in names}

            def step(self, tick, inbox):
                return {}

        router = OfflineRouter(PROTOCOL, [All()])
        inbox = router.inbox(router.logics[0])
        for k in range(30):
            for name in names:
                codec = PROTOCOL.message(name, bus)
                # consecutive counters: every frame is valid, each one decoded
                data = bytes(codec.encode(_values(codec, rng), k % COUNTER_MODULO))
                inbox.deliver_frame(name, data, k, 0.0)
                got, want = inbox.record(name), codec.decode_record(data)
                assert got == want and [type(v) for v in got] == [type(v) for v in want], name
        assert inbox.stats.e2e_errors == 0 and inbox.stats.frames == 30 * len(names)


def _edge_values(codec, rng: random.Random) -> tuple:
    """Values of every signal of ``codec`` in field order: range limits, exact rounding ties
    (half a step) and random values."""
    out = []
    for sig in codec._payload:
        r = rng.random()
        if r < 0.2:
            v = rng.choice((sig.minimum, sig.maximum))
        elif r < 0.4 and sig.scale != 1:
            k = rng.randint(int((sig.minimum - sig.offset) / sig.scale), int((sig.maximum - sig.offset) / sig.scale) - 1)
            v = (k + 0.5) * sig.scale + sig.offset  # a tie between two raw values
        elif sig.scale == 1 and sig.offset == 0:
            v = rng.randint(int(sig.minimum), int(sig.maximum))
        else:
            v = rng.uniform(sig.minimum, sig.maximum)
        out.append(v)
    return tuple(out)


def test_send_plane_encodes_every_message_as_the_codec_does():
    """Every message of both buses: the compiled encoder's frames (counter and CRC included) and
    its log records are the codec's bytes, and a value out of range or not finite is refused at
    the frame it is in."""
    from vsis_hil.mcaplog.recorder import RECORD
    from vsis_hil.protocol.plane import TxPlane

    rng = random.Random(11)
    names = sorted({c.name for b in PROTOCOL.buses for c in PROTOCOL.bus(b).messages.values()
                    if c.name not in ("Clock", "ClockAck")})
    txp = TxPlane(PROTOCOL, None, ["fbw", "sim"])
    counters = {}
    for rep in range(20):
        plan, vals, want = [], [], []
        for name in names:
            m = txp.index(name)
            codec = txp.codecs[m]
            rec = _edge_values(codec, rng)
            c = counters.get(name, 0)
            want.append((codec, codec.encode_record(rec, c)))
            counters[name] = (c + 1) % COUNTER_MODULO if codec.protected else 0
            plan += [m, len(vals)]
            vals += rec
        n = len(plan) // 2
        block = np.zeros(n * RECORD.size, dtype=np.uint8)
        none = np.zeros(8 * n, dtype=np.uint8)
        k = txp.encode(np.array(vals, dtype=np.float64), np.array(plan, dtype=np.int64), n, none,
                       np.zeros(n, dtype=np.int64), block, 0, 7, 123, 456)
        assert k == 0  # no plane: nothing to deliver
        for j, (codec, data) in enumerate(want):
            tick, log_ns, wall_ns, fid, bus, flags, dlc, raw = RECORD.unpack_from(block.tobytes(), j * RECORD.size)
            assert (tick, log_ns, wall_ns, fid, flags, dlc) == (7, 123, 456, codec.frame_id, 0, codec.dlc)
            assert raw[:dlc] == data, f"{codec.name}: {raw[:dlc].hex()} != {data.hex()}"
            assert ["fbw", "sim"][bus] == codec.bus
    # refused: the frame's index, and nothing sent from it on
    m = txp.index("SurfaceCmd")
    for bad in (10.0, float("nan"), float("inf")):
        k = txp.encode(np.array([0.0, 0.0, 0.0, bad, 0.0, 0.0]), np.array([m, 0, m, 3], dtype=np.int64), 2,
                       np.zeros(16, dtype=np.uint8), np.zeros(2, dtype=np.int64), None, 0, 0, 0, 0)
        assert k == -2, bad


def test_router_raises_the_codecs_error_for_a_refused_value(tmp_path):
    """A logic that sends a value outside its DBC range: the run stops with the codec's error
    naming the message and the signal, on the compiled send side as on the per-frame one."""
    from vsis_hil.errors import EncodeError
    from vsis_hil.mcaplog.recorder import FrameRecorder

    class Wild(NodeLogic):
        name = "wild"
        dbc_nodes = ("CONTROLLER",)

        def step(self, tick, inbox):
            return {"SurfaceCmd": {"de_cmd_rad": 3.0 if tick == 2 else 0.0, "da_cmd_rad": 0.0, "dr_cmd_rad": 0.0}}

    rec = FrameRecorder(lambda *a: None, ["fbw", "sim"], lambda: None)
    compiled = OfflineRouter(PROTOCOL, [Wild(), Listener()], recorder=rec, log_ns=lambda k: k)
    per_frame = OfflineRouter(PROTOCOL, [Wild(), Listener()], frame_sink=lambda *a: None)
    errors = []
    for router in (compiled, per_frame):
        with pytest.raises(EncodeError) as info:
            router.run(5)
        errors.append(str(info.value))
    assert errors[0] == errors[1] and "SurfaceCmd" in errors[0] and "ElevatorCmd" in errors[0], errors
