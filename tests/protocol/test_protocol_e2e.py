"""E2E protection: the CRC against its standard check value, and the receiver state machine
against injected corruption, repetition, loss, reordering and timeout."""

from __future__ import annotations

import pytest

from vsis_hil.protocol import load_protocol
from vsis_hil.protocol.codec import TxChannel
from vsis_hil.protocol.e2e import E2EChecker, E2EOutcome as O, E2EState as S, crc8_j1850, frame_crc


def test_crc8_sae_j1850_check_value():
    assert crc8_j1850(b"123456789") == 0x4B
    assert crc8_j1850(b"") == 0x00  # init 0xFF xor final 0xFF
    # AUTOSAR CRC library examples for CRC8 (SAE J1850)
    assert crc8_j1850(bytes([0x00, 0x00, 0x00, 0x00])) == 0x59
    assert crc8_j1850(bytes([0xF2, 0x01, 0x83])) == 0x37
    assert crc8_j1850(bytes([0x0F, 0xAA, 0x00, 0x55])) == 0x79


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


@pytest.fixture
def tx():
    return TxChannel(load_protocol().message("SurfaceCmd"))


def frame(tx, de=0.0):
    return tx.encode({"de_cmd_rad": de, "da_cmd_rad": 0.0, "dr_cmd_rad": 0.0})


def make_checker(tx, **kw):
    clock = Clock()
    return E2EChecker(tx.codec.data_id, timeout_s=0.003, clock=clock, **kw), clock


def test_nominal_sequence_goes_nodata_init_valid(tx):
    chk, clock = make_checker(tx)
    assert chk.state is S.NODATA
    assert chk.check(frame(tx)) is O.OK
    assert chk.state is S.INIT
    clock.t += 0.001
    assert chk.check(frame(tx)) is O.OK
    assert chk.state is S.VALID
    for _ in range(40):  # counter wraps 14 -> 0 several times
        clock.t += 0.001
        assert chk.check(frame(tx)) is O.OK
    assert chk.counts["OK"] == 42 and chk.state is S.VALID


def test_corruption_is_wrong_crc(tx):
    chk, clock = make_checker(tx)
    chk.check(frame(tx)); chk.check(frame(tx))
    bad = frame(tx)
    bad[5] ^= 0x10
    assert chk.check(bad) is O.WRONG_CRC
    assert chk.counts["WRONG_CRC"] == 1


def test_masquerade_other_data_id_fails_crc(tx):
    """The same bytes on another message id (other data id) do not pass."""
    f = frame(tx)
    other = E2EChecker(tx.codec.data_id + 1)
    assert other.check(f) is O.WRONG_CRC
    assert frame_crc(tx.codec.data_id, f) == f[0]


def test_repetition_loss_and_reordering(tx):
    chk, clock = make_checker(tx)
    f1, f2 = frame(tx), frame(tx)
    assert chk.check(f1) is O.OK and chk.check(f2) is O.OK
    assert chk.check(f2) is O.REPEATED
    frame(tx)  # one lost
    assert chk.check(frame(tx)) is O.LOST and chk.lost_frames == 1
    for _ in range(5):
        frame(tx)  # five lost: beyond max_delta_counter
    assert chk.check(frame(tx)) is O.WRONG_SEQUENCE
    # the new counter is followed, but its first sync_frames frames are SYNC: no data, no error
    for _ in range(chk.sync_frames):
        assert chk.check(frame(tx)) is O.SYNC
    assert chk.check(frame(tx)) is O.OK and chk.counts["SYNC"] == chk.sync_frames
    older = frame(tx)
    newer = frame(tx)
    assert chk.check(newer) is O.LOST  # newer arrives first: one (older) missing
    assert chk.check(older) is O.WRONG_SEQUENCE  # reordered: step of 14 back


def test_a_frame_out_of_sequence_and_the_next_in_sequence_with_it_deliver_nothing(tx):
    """Profile 1's SYNC (issue 15, finding 2): genuine 0, 1, 2, then a second sender's 9 (WRONG_SEQUENCE)
    and 10: the 10 used to be OK (the checker had taken the 9's counter). Now it and the next ones
    in that sequence are SYNC, and a genuine frame in between is WRONG_SEQUENCE again."""
    chk, clock = make_checker(tx)
    for _ in range(3):
        assert chk.check(frame(tx)) in (O.OK,)
    rogue = TxChannel(tx.codec)
    rogue.counter = 9
    values = {f: 0 for f in tx.codec.fields}
    assert chk.check(rogue.encode_frame(values)) is O.WRONG_SEQUENCE
    assert chk.check(rogue.encode_frame(values)) is O.SYNC
    assert chk.check(frame(tx)) is O.WRONG_SEQUENCE  # the genuine sender's next frame
    assert chk.counts["OK"] == 3 and chk.counts["SYNC"] == 1


def test_error_budget_makes_channel_invalid_and_recovery_needs_min_ok(tx):
    chk, clock = make_checker(tx, max_errors=3, min_ok=2)
    chk.check(frame(tx)); chk.check(frame(tx))
    assert chk.state is S.VALID
    for _ in range(3):
        bad = frame(tx)
        bad[0] ^= 0xFF
        chk.check(bad)
    assert chk.state is S.INVALID
    # the corrupted frames used counters: the next good one is a new sequence, then SYNC
    assert chk.check(frame(tx)) is O.WRONG_SEQUENCE and chk.state is S.INVALID
    for _ in range(chk.sync_frames):
        assert chk.check(frame(tx)) is O.SYNC and chk.state is S.INVALID
    assert chk.check(frame(tx)) is O.OK and chk.state is S.INVALID
    assert chk.check(frame(tx)) is O.OK and chk.state is S.VALID


def test_timeout_on_monotonic_clock_not_frame_timestamps(tx):
    chk, clock = make_checker(tx)
    chk.check(frame(tx)); clock.t = 0.001; chk.check(frame(tx))
    clock.t = 0.004
    assert chk.poll() is None  # exactly 3 ms after the last valid frame: still fresh
    clock.t = 0.0041
    assert chk.poll() is O.TIMEOUT
    assert chk.poll() is None  # reported once per gap
    assert chk.state is S.INVALID and not chk.fresh
    clock.t = 0.005
    chk.check(frame(tx))
    assert chk.fresh and chk.state is S.INVALID
    chk.check(frame(tx))
    assert chk.state is S.VALID


def test_counter_fifteen_is_never_sent_and_rejected(tx):
    seen = {tx.codec.counter_of(frame(tx)) for _ in range(60)}
    assert seen == set(range(15))
    chk, _ = make_checker(tx)
    f = frame(tx)
    f[1] |= 0x0F
    f[0] = frame_crc(tx.codec.data_id, f)
    assert chk.check(f) is O.WRONG_SEQUENCE


def _reference_check(self, frame, now=None):
    """E2EChecker.check without its CRC and steady-state fast paths: the CRC from frame_crc, then the
    state machine as specified."""
    now = self.clock() if now is None else now
    if len(frame) < 2 or frame[0] != frame_crc(self.data_id, frame):
        return self._record(O.WRONG_CRC, now)
    return self._check_sequence(frame[1] & 0x0F, now)


class _ReferenceChecker(E2EChecker):
    check = _reference_check


@pytest.mark.parametrize("length", [8, 4, 1])
def test_fast_path_keeps_the_state_machine(length):
    """A long random stream of good, corrupted, repeated, skipped and late frames: the checker
    with its fast path and the plain state machine agree on every outcome, state and count."""
    import random

    rng = random.Random(length)
    did = 0x1A2B
    ours, ref = E2EChecker(did, timeout_s=0.003), _ReferenceChecker(did, timeout_s=0.003)
    t, counter = 0.0, 0
    for _ in range(5000):
        t += rng.choice((0.001, 0.001, 0.001, 0.002, 0.005))
        r = rng.random()
        if r < 0.80:
            counter = (counter + 1) % 15
        elif r < 0.86:
            counter = (counter + rng.randint(2, 6)) % 15
        data = bytearray(rng.randrange(256) for _ in range(length))
        if length >= 2:
            data[1] = (data[1] & 0xF0) | (15 if rng.random() < 0.01 else counter)
            data[0] = frame_crc(did, data)
            if rng.random() < 0.04:
                data[rng.randrange(length)] ^= 1 << rng.randrange(8)
        if rng.random() < 0.05:
            assert ours.poll(t) == ref.poll(t)
        data = bytes(data)
        assert ours.check(data, t) is ref.check(data, t)
        assert (ours.state, ours.counts, ours.lost_frames, ours.fresh, ours._recent) == \
               (ref.state, ref.counts, ref.lost_frames, ref.fresh, ref._recent)
    assert ours.counts["OK"] > 1000 or length < 2


def test_crc_tail_continues_the_data_id_state():
    from vsis_hil.protocol.e2e import crc_prefix, crc_tail

    for n in (1, 2, 5, 8, 12):
        f = bytes(range(30, 30 + n))
        # profile 1: the J1850 polynomial from start value 0x00, no final XOR
        assert crc_tail(crc_prefix(0x0BCD), f) == frame_crc(0x0BCD, f) == \
            crc8_j1850(bytes([0xCD, 0x0B]) + f[1:], crc=0x00, final_xor=False)


def test_every_protected_message_is_autosar_profile_1():
    """The frames of every protected DBC message, at every counter value and with payloads from
    all-zero to all-one, are what AUTOSAR E2E profile 1 (``autosar-e2e``'s ``e2e_p01_protect``,
    data id mode BOTH, CRC at byte 0, counter in the low nibble of byte 1) writes, and its
    ``e2e_p01_check`` accepts ours: a P01 ECU and the bench understand each other."""
    import random

    from e2e import p01  # autosar-e2e, a test dependency

    from vsis_hil.protocol import load_protocol

    proto = load_protocol()
    rng = random.Random(1)
    n = 0
    for b in proto.buses:
        for codec in proto.bus(b).messages.values():
            if not codec.protected:
                continue
            for counter in range(15):
                for fill in (0x00, 0xFF, None):
                    body = bytearray(codec.dlc)
                    for i in range(1, codec.dlc):
                        body[i] = fill if fill is not None else rng.randrange(256)
                    body[1] = (body[1] & 0xF0) | counter
                    ref = bytearray(body)
                    p01.e2e_p01_protect(ref, codec.data_id, data_id_mode=p01.E2E_P01_DATAID_BOTH,
                                        increment_counter=False)
                    assert frame_crc(codec.data_id, body) == ref[0], (codec.name, counter, body.hex())
                    body[0] = ref[0]
                    assert p01.e2e_p01_check(bytearray(body), codec.data_id, data_id_mode=p01.E2E_P01_DATAID_BOTH)
                    n += 1
            # and what the codec itself encodes (counter from the sender's own sequence)
            data = codec.encode_record(tuple(0 if sig.minimum <= 0 <= sig.maximum else sig.minimum
                                             for sig in codec._payload), 7)
            ref = bytearray(data)
            p01.e2e_p01_protect(ref, codec.data_id, data_id_mode=p01.E2E_P01_DATAID_BOTH, increment_counter=False)
            assert bytes(ref) == bytes(data), codec.name
    assert n > 100
