"""SecOC-style authentication: the CMAC, the key file, the authenticator layout, the receiver's checks."""

from __future__ import annotations

import os
import stat
import time

import cantools
import pytest
from cryptography.hazmat.primitives import cmac
from cryptography.hazmat.primitives.ciphers import algorithms

from vsis_hil.config import load_config
from vsis_hil.errors import ConfigError
from vsis_hil.protocol import load_protocol
from vsis_hil.protocol.busload import bus_load
from vsis_hil.protocol.busload import busload_reports
from vsis_hil.protocol.dbc import default_dbc_paths
from vsis_hil.protocol.secoc import (FRESHNESS_EPOCH_MS, Cmac, SecOC, auth_pairs, generate_key_file, pack_auth,
                                     read_key_file, unpack_auth)

PROTOCOL = load_protocol()

# RFC 4493, section 4: AES-128 key and the four examples
RFC_KEY = bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")
RFC_MSG = bytes.fromhex("6bc1bee22e409f96e93d7e117393172aae2d8a571e03ac9c9eb76fac45af8e51"
                        "30c81c46a35ce411e5fbc1191a0a52eff69f2445df4f9b17ad2b417be66c3710")
RFC_TAGS = {0: "bb1d6929e95937287fa37d129b756746", 16: "070a16b46b4d4144f79bdd9dd04a287c",
            40: "dfa66747de9ae63030ca32611497c827", 64: "51f0bebf7e3b9d92fc49741779363cfe"}


@pytest.fixture
def key_file(tmp_path):
    return generate_key_file(tmp_path / "bench.key")


@pytest.mark.parametrize("n", sorted(RFC_TAGS))
def test_cmac_matches_rfc4493(n):
    assert Cmac(RFC_KEY).tag(RFC_MSG[:n]).hex() == RFC_TAGS[n]


def test_cmac_reused_context_gives_the_same_tag_as_a_fresh_one_for_every_length():
    rng_key = bytes(range(16))
    c = Cmac(rng_key)
    for n in range(0, 40):
        msg = bytes((7 * i + n) % 256 for i in range(n))
        ref = cmac.CMAC(algorithms.AES(rng_key))
        ref.update(msg)
        assert c.tag(msg) == ref.finalize(), n


def test_key_file_is_written_owner_only_and_read_back(key_file, tmp_path):
    mode = stat.S_IMODE(os.stat(key_file).st_mode)
    assert mode == 0o600
    key = read_key_file(key_file)
    assert len(key) == 16 and key_file.read_text().strip() == key.hex()
    assert generate_key_file(tmp_path / "other.key").read_text() != key_file.read_text()  # random
    with pytest.raises(ConfigError, match="exists; give --force"):
        generate_key_file(key_file)
    generate_key_file(key_file, force=True)
    assert read_key_file(key_file) != key


@pytest.mark.parametrize("content, mode, match", [
    (None, 0o600, "key file not found"),
    ("00" * 16, 0o644, "accessible by group or others .*0644"),
    ("00" * 15, 0o600, "expected 32 hex digits, got 30 characters"),
    ("zz" * 16, 0o600, "expected 32 hex digits"),
])
def test_bad_key_files_are_refused_naming_the_key(tmp_path, content, mode, match):
    p = tmp_path / "k.key"
    if content is not None:
        p.write_text(content + "\n")
        p.chmod(mode)
    with pytest.raises(ConfigError, match=match) as err:
        read_key_file(p)
    assert err.value.path == "security.key_file"


def test_authentication_on_without_a_key_file_is_a_config_error():
    cfg = load_config(None, {"security": {"authentication": True}})
    with pytest.raises(ConfigError, match="security.key_file"):
        SecOC.from_config(PROTOCOL, cfg.security)
    with pytest.raises(ConfigError, match="security.messages.*Stick"):
        load_config(None, {"security": {"messages": ["Stick"]}})
    assert SecOC.from_config(PROTOCOL, load_config().security) is None  # off by default


def test_the_dbc_pairs_each_authenticated_message_with_its_authenticator():
    pairs = auth_pairs(PROTOCOL)
    assert {n: (p.frame_id, p.auth_id, p.data_id) for n, p in pairs.items()} == {
        "SafetyPilotPanel": (0x20, 0x21, 32), "ExperimenterTriggers": (0x30, 0x31, 48),
        "SurfaceCmd": (0x40, 0x41, 64), "VssSetting": (0x300, 0x302, 768)}
    for p in pairs.values():
        data, auth = PROTOCOL.message(p.message), PROTOCOL.message(p.auth)
        assert auth.senders == data.senders
        assert (auth.cycle_time_ms, auth.min_interval_ms, auth.send_type) == (
            data.cycle_time_ms, data.min_interval_ms, data.send_type)


def test_authenticator_layout_decodes_with_cantools_and_the_mac_is_the_cmac_of_the_secoc_input(key_file):
    secoc = SecOC(PROTOCOL, read_key_file(key_file))
    now = [5_000]
    auth = secoc.authenticator(clock=lambda: now[0])
    frame = bytes.fromhex("a1b2c3d4e5")
    # time-based: the clock, or the last value + 1 when the clock has not moved past it
    names = [auth.auth_frame("SafetyPilotPanel", frame) for _ in range(3)]
    assert [unpack_auth(d)[0] for _n, _i, d in names] == [5_000, 5_001, 5_002]
    now[0] = 9_000
    name, fid, data = auth.auth_frame("SafetyPilotPanel", frame)
    assert (name, fid, len(data)) == ("SafetyPilotPanelAuth", 0x21, 8)
    db = cantools.database.load_file(str(default_dbc_paths()["fbw"]))
    sig = db.decode_message(fid, data)
    assert sig["Freshness"] == 9_000
    expect = Cmac(read_key_file(key_file)).tag((32).to_bytes(2, "big") + frame + (9_000).to_bytes(5, "big"))[:3]
    assert sig["Mac"] == int.from_bytes(expect, "big")
    # the real clock: ms since 2026-01-01, within a second of the host's
    fv = unpack_auth(SecOC(PROTOCOL, bytes(16)).authenticator().auth_frame("SurfaceCmd", bytes(8))[2])[0]
    assert abs(fv - (time.time() * 1000 - FRESHNESS_EPOCH_MS)) < 1000


def _pair(secoc, name="SurfaceCmd", frame=b"\x11" * 8):
    return frame, secoc.authenticator(), secoc.verifier([name])


def test_receiver_accepts_authentic_frames_and_refuses_by_reason(key_file):
    secoc = SecOC(PROTOCOL, read_key_file(key_file), ["SurfaceCmd"])
    frame, tx, rx = _pair(secoc)
    a1 = tx.auth_frame("SurfaceCmd", frame)[2]
    a2 = tx.auth_frame("SurfaceCmd", frame)[2]
    assert rx.frame("SurfaceCmd", frame) is None
    assert rx.auth("SurfaceCmd", a1) == (frame, None)
    # replay of the first pair: MAC good, freshness not above the last accepted
    rx.frame("SurfaceCmd", frame)
    assert rx.auth("SurfaceCmd", a1) == (None, "stale")
    # the frame altered after it was authenticated
    rx.frame("SurfaceCmd", b"\x12" + frame[1:])
    assert rx.auth("SurfaceCmd", a2) == (None, "mac")
    # a frame without authenticator, displaced by the next
    rx.frame("SurfaceCmd", frame)
    assert rx.frame("SurfaceCmd", frame) == "missing"
    assert rx.auth("SurfaceCmd", a2) == (frame, None)  # the held one is a2's frame
    assert rx.auth("SurfaceCmd", a2) == (None, "orphan")
    rx.frame("SurfaceCmd", frame)
    assert rx.auth("SurfaceCmd", a2[:7]) == (None, "malformed")
    # another key: every MAC fails
    other = SecOC(PROTOCOL, bytes(16), ["SurfaceCmd"]).authenticator()
    assert rx.auth("SurfaceCmd", other.auth_frame("SurfaceCmd", frame)[2]) == (None, "mac")
    assert rx.counts == {"ok": 2, "mac": 2, "stale": 1, "future": 0, "missing": 1, "orphan": 1, "malformed": 1}
    assert rx.per_message["SurfaceCmd"]["mac"] == 2
    assert rx.last_freshness("SurfaceCmd") == unpack_auth(a2)[0]


def test_a_restarted_sender_stays_above_its_earlier_run_and_a_capture_of_it_is_stale(key_file):
    """Time-based freshness: a capture of an earlier run cannot outbid the genuine sender's frames at a
    restarted receiver (a counter from 1 would let it), and with a window the receiver refuses
    values far from its clock either way."""
    secoc = SecOC(PROTOCOL, read_key_file(key_file), ["SafetyPilotPanel"])
    frame = bytes(5)
    clock = [1_000_000]
    yesterday = secoc.authenticator(clock=lambda: clock[0])
    capture = [yesterday.auth_frame("SafetyPilotPanel", frame)[2] for _ in range(50)]
    clock[0] += 86_400_000  # a day later: sender and receiver restarted
    today = secoc.authenticator(clock=lambda: clock[0])
    rx = secoc.verifier(["SafetyPilotPanel"], window_ms=1000.0, clock=lambda: clock[0])
    rx.frame("SafetyPilotPanel", frame)
    assert rx.auth("SafetyPilotPanel", capture[-1]) == (None, "stale")  # older than the window
    rx.frame("SafetyPilotPanel", frame)
    assert rx.auth("SafetyPilotPanel", today.auth_frame("SafetyPilotPanel", frame)[2]) == (frame, None)
    no_window = secoc.verifier(["SafetyPilotPanel"])
    no_window.frame("SafetyPilotPanel", frame)
    no_window.auth("SafetyPilotPanel", today.auth_frame("SafetyPilotPanel", frame)[2])
    for old in capture:
        no_window.frame("SafetyPilotPanel", frame)
        assert no_window.auth("SafetyPilotPanel", old) == (None, "stale")
    # a sender whose clock runs 5 s ahead: refused as from the future where a window is kept
    ahead = secoc.authenticator(clock=lambda: clock[0] + 5_000)
    rx.frame("SafetyPilotPanel", frame)
    assert rx.auth("SafetyPilotPanel", ahead.auth_frame("SafetyPilotPanel", frame)[2]) == (None, "future")
    assert unpack_auth(pack_auth(2**40 - 1, 2**24 - 1)) == (2**40 - 1, 2**24 - 1)


def test_bus_load_counts_authenticators_only_for_authenticated_messages():
    fbw = PROTOCOL.bus("fbw")
    base = bus_load(fbw, bitrate=1_000_000)
    crew = bus_load(fbw, bitrate=1_000_000, authenticated=["SafetyPilotPanel", "ExperimenterTriggers", "VssSetting"])
    every = bus_load(fbw, bitrate=1_000_000, authenticated=list(auth_pairs(PROTOCOL)))
    # 8-byte frames, 135 bits worst case: 50 + 50 + 100 (VssSetting's 10 ms minimum interval) per s
    assert crew.total_pct - base.total_pct == pytest.approx(135 * 200 / 1e4)
    assert every.total_pct - crew.total_pct == pytest.approx(135 * 1000 / 1e4)  # SurfaceCmdAuth, 1 kHz
    cfg = load_config(None, {"security": {"authentication": True}})
    fbw_r = next(r for r in busload_reports(cfg, cfg.buses) if r.bus == "fbw")
    assert not fbw_r.over_budget
    cfg = load_config(None, {"security": {"authentication": True, "messages": list(auth_pairs(PROTOCOL))}})
    fbw_r = next(r for r in busload_reports(cfg, cfg.buses) if r.bus == "fbw")
    assert fbw_r.over_budget  # the classic 1 Mbit/s bus cannot carry the 1 kHz command's authenticator


def test_keygen_command_writes_a_key_and_refuses_to_overwrite(tmp_path, capsys):
    from vsis_hil.cli import main

    p = tmp_path / "sub" / "k.key"
    assert main(["keygen", str(p)]) == 0
    assert len(read_key_file(p)) == 16
    assert main(["keygen", str(p)]) != 0
    assert "exists; give --force" in capsys.readouterr().err
    assert main(["keygen", str(p), "--force"]) == 0


def _bench_secoc():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "tools" / "bench_secoc.py"
    spec = importlib.util.spec_from_file_location("bench_secoc", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_log_load_tool_counts_exact_frame_lengths():
    """tools/bench_secoc.py's exact frame length: CRC-15/CAN (check value 0x059E over '123456789'),
    and a length between the unstuffed frame and the worst case the budget counts."""
    import random

    from vsis_hil.protocol.busload import classic_frame_bits

    tool = _bench_secoc()
    bits = [(b >> (7 - i)) & 1 for b in b"123456789" for i in range(8)]
    assert tool._crc15(bits) == 0x059E
    rng = random.Random(7)
    for _ in range(200):
        n = rng.randrange(9)
        data = bytes(rng.randrange(256) for _ in range(n))
        fid = rng.randrange(0x800)
        got = tool.frame_bits(fid, data)
        assert 47 + 8 * n <= got <= classic_frame_bits(n), (fid, data, got)
    # all-zero payload: the longest runs, the most stuff bits
    assert tool.frame_bits(0x000, bytes(8)) > tool.frame_bits(0x555, bytes.fromhex("5555555555555555"))
