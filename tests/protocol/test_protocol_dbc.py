"""The DBC contract: the shipped files load cleanly in plain cantools, broken files are refused."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import cantools
import pytest

from vsis_hil.cli import main
from vsis_hil.errors import ProtocolError
from vsis_hil.protocol.dbc import check_protocol, default_dbc_paths, load_protocol

BROKEN = Path(__file__).parent.parent / "data" / "dbc"


@pytest.mark.parametrize("bus", ["fbw", "sim"])
def test_shipped_dbc_loads_in_plain_cantools_without_warnings(bus):
    path = default_dbc_paths()[bus]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        db = cantools.database.load_file(str(path), strict=True)
    assert len(db.messages) >= 10
    out = subprocess.run([sys.executable, "-m", "cantools", "dump", str(path)],
                         capture_output=True, text=True, check=True)
    assert "Cycle time" in out.stdout and out.stderr == ""


def test_every_message_has_cycle_sender_and_protection_where_safety_relevant():
    p = load_protocol()
    protected = {"SurfaceCmd", "SafetyPilotPanel", "ExperimenterTriggers", "InterlockStatus", "Stick",
                 "VssSetting", "SensorRates", "SensorAngAccel", "SurfaceLoads",
                 "ElevatorServoStatus", "AileronServoStatus", "Heartbeat_CONTROLLER"}
    for m in p.all_messages():
        assert m.senders, m.name
        assert m.cycle_time_ms or m.min_interval_ms, m.name
        if m.name in protected:
            assert m.protected, m.name
    ids = [m.data_id for m in p.all_messages() if m.protected and m.name not in ("Clock",)]
    # data ids are unique per message name (Clock and heartbeats exist once per bus)
    names = {m.data_id: m.name for m in p.all_messages() if m.protected}
    assert len(names) == len(set(ids))


@pytest.mark.parametrize("fixture, expected", [
    ("duplicate_frame_id.dbc", "MechControls: duplicate frame id 0x80 (also SurfaceLoads)"),
    ("missing_message.dbc", "missing_message.dbc: required message SensorAngAccel missing"),
    ("missing_signal.dbc", "missing_signal.dbc: SensorAirData: required signal Beta missing"),
    ("range_too_wide.dbc", "SensorRates.P: range [-5|5] not representable in 16 bits (max [-3.2768|3.2767])"),
])
def test_broken_dbc_is_refused_with_the_fault_named(fixture, expected):
    paths = default_dbc_paths()
    paths["sim"] = BROKEN / fixture
    _, findings = check_protocol(paths)
    assert any(expected in f for f in findings), findings
    with pytest.raises(ProtocolError, match="DBC contract broken"):
        load_protocol(paths)


def test_signal_beyond_frame_is_refused_at_load():
    paths = default_dbc_paths()
    paths["sim"] = BROKEN / "signal_beyond_frame.dbc"
    with pytest.raises(ProtocolError, match=r"signal_beyond_frame.dbc: cannot load DBC: .*The signal R does not fit"):
        load_protocol(paths)


def test_dbc_check_cli(capsys):
    assert main(["dbc", "check"]) == 0
    assert "contract satisfied" in capsys.readouterr().out
    assert main(["dbc", "check", "--dbc", f"sim={BROKEN / 'missing_message.dbc'}"]) == 1
    assert "required message SensorAngAccel missing" in capsys.readouterr().out


def test_catalogue_lists_every_message(capsys):
    assert main(["dbc", "catalogue", "--markdown"]) == 0
    out = capsys.readouterr().out
    for m in load_protocol().all_messages():
        assert f"| {m.name} |" in out


def test_a_start_delay_outside_its_cycle_is_refused(tmp_path):
    """GenMsgStartDelayTime places a cyclic frame in its cycle; 25 ms in a 20 ms cycle is no place."""
    paths = default_dbc_paths()
    text = paths["fbw"].read_text().replace('BA_ "GenMsgStartDelayTime" BO_ 32 2;', 'BA_ "GenMsgStartDelayTime" BO_ 32 25;')
    assert 'BO_ 32 25;' in text
    paths["fbw"] = tmp_path / "vsis_fbw.dbc"
    paths["fbw"].write_text(text)
    _, findings = check_protocol(paths)
    assert any("SafetyPilotPanel" in f and "GenMsgStartDelayTime 25 ms outside its cycle (0 to 19 ms)" in f
               for f in findings), findings


def test_start_delays_give_the_send_schedule():
    from vsis_hil.nodes.base import send_schedule

    p = load_protocol()
    assert send_schedule(p, "SafetyPilotPanel") == (20, 2)
    assert send_schedule(p, "Heartbeat_PLANT") == (100, 83)
    assert send_schedule(p, "SensorAttitude") == (5, 0)
    assert send_schedule(p, "SafetyPilotPanel", dt_s=0.002) == (10, 1)  # a 2 ms tick
