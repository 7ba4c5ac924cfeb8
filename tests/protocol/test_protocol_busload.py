"""Bus-load numbers against a hand calculation."""

from __future__ import annotations

import json

import pytest

from vsis_hil.cli import main
from vsis_hil.errors import BusLoadError
from vsis_hil.protocol import load_protocol
from vsis_hil.protocol.busload import bus_load, check_budget, classic_frame_bits, fd_frame_time_s


# 34 + 8n bits are exposed to stuffing (at most one stuff bit per four bits after the first),
# 13 are not: 47 + 8n + floor((33 + 8n) / 4)
@pytest.mark.parametrize("dlc, bits", [(0, 47 + 8), (1, 55 + 10), (2, 63 + 12), (4, 79 + 16), (5, 87 + 18),
                                       (6, 95 + 20), (8, 111 + 24)])
def test_classic_worst_case_bits(dlc, bits):
    assert classic_frame_bits(dlc) == bits
    assert classic_frame_bits(8) == 135


def test_extended_frame_bits():
    assert classic_frame_bits(8, extended=True) == 54 + 64 + 13 + (54 + 64 - 1) // 4  # 160


def test_fbw_and_sim_totals_by_hand():
    p = load_protocol()
    present = ["CONTROLLER", "SERVO_ELEV", "SERVO_AIL", "PLANT", "STICK", "SP_PANEL", "EXP_STATION", "CLOCK"]
    # fbw: SurfaceCmd + 2 servo status at 1 kHz; aux x2 at 50 Hz; SP panel (5 B) 50 Hz;
    # experimenter (2 B) 50 Hz; interlock (4 B) 50 Hz; stick (6 B) 100 Hz; settings (8 B) and ack (4 B)
    # at their 10 ms minimum interval; 6 heartbeats (2 B) at 10 Hz (no rudder; the clock's is sent in
    # lock-step only)
    fbw_bits = (135 * 3000 + 135 * 100 + 105 * 50 + 75 * 50 + 95 * 50 + 115 * 100
                + 135 * 100 + 95 * 100 + 75 * 60)
    r = bus_load(p.bus("fbw"), bitrate=1_000_000, present_nodes=present)
    assert r.total_pct == pytest.approx(fbw_bits / 1e4, rel=1e-9)
    # sim: SurfaceLoads + rates + accel at 1 kHz; attitude 200 Hz; 3 air-data/load frames
    # and MechControls at 100 Hz; plant heartbeat 10 Hz
    sim_bits = 135 * 3000 + 135 * 200 + 135 * 400 + 75 * 10
    r = bus_load(p.bus("sim"), bitrate=1_000_000, present_nodes=present)
    assert r.total_pct == pytest.approx(sim_bits / 1e4, rel=1e-9)
    assert r.total_pct < 60


def test_lockstep_mode_counts_clock_and_one_ack_per_node():
    p = load_protocol()
    present = ["CONTROLLER", "SERVO_ELEV", "SERVO_AIL", "PLANT", "CLOCK"]
    rt = bus_load(p.bus("sim"), bitrate=1_000_000, present_nodes=present)
    ls = bus_load(p.bus("sim"), bitrate=1_000_000, present_nodes=present, mode="lockstep")
    # Clock (4 bytes, 95 bits) and three acks (6 bytes, 115 bits) every millisecond
    assert ls.total_pct - rt.total_pct == pytest.approx((95 + 3 * 115) * 1000 / 1e4)


def test_default_deployment_fits_with_and_without_rudder():
    p = load_protocol()
    for present in (None, ["CONTROLLER", "SERVO_ELEV", "SERVO_AIL", "PLANT", "CLOCK"]):
        reports = [bus_load(p.bus(b), bitrate=1_000_000, present_nodes=present) for b in ("fbw", "sim")]
        check_budget(reports)


def test_over_budget_is_refused_with_numbers():
    p = load_protocol()
    r = bus_load(p.bus("fbw"), bitrate=250_000)
    with pytest.raises(BusLoadError, match=r"bus fbw: 1\d\d\.\d % worst case at 250000 bit/s, budget 60 %"):
        check_budget([r])


def test_fd_frame_time_is_shorter_with_a_fast_data_phase():
    classic = classic_frame_bits(8) / 1e6
    fd = fd_frame_time_s(8, 1_000_000, 5_000_000)
    assert 0.3 * classic < fd < 0.5 * classic
    assert fd_frame_time_s(64, 1_000_000, 5_000_000) > fd


def test_busload_cli_table_and_json(capsys):
    assert main(["busload"]) == 0
    out = capsys.readouterr().out
    assert "fbw" in out and "sim" in out and "ok" in out
    assert main(["busload", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert {b["bus"] for b in doc["buses"]} == {"fbw", "sim"} and doc["over_budget"] is False
    assert main(["busload", "-b", "500000"]) == 1
    assert "OVER" in capsys.readouterr().out
