"""The protocol contract (vsis_hil.protocol.contract) against the DBC files themselves.

The expectations are read here independently of the bench's loader: messages, senders, receivers
and attributes with plain cantools, node ids and value tables straight from the DBC text. A signal
added to a copy of the DBC reaches the contract, the codec, the log schema and the bench's nodes
with no edit but in the node that sends it.
"""

from __future__ import annotations

import re
from enum import IntEnum
from pathlib import Path

import cantools
import pytest

from vsis_hil.errors import ProtocolError
from vsis_hil.protocol.contract import Contract, default_contract
from vsis_hil.protocol.dbc import check_protocol, default_dbc_paths, load_protocol

PATHS = default_dbc_paths()
DBCS = {bus: cantools.database.load_file(str(path), strict=True) for bus, path in PATHS.items()}
TEXT = {bus: path.read_text() for bus, path in PATHS.items()}


def _attr(obj, name, default=None):
    a = (obj.dbc.attributes if obj.dbc else {}).get(name)
    return default if a is None else a.value


def test_nodes_and_node_ids_are_the_dbc_s():
    c = default_contract()
    assert c.findings == []
    ids: dict[str, int] = {}
    for bus, text in TEXT.items():
        bu = re.search(r"^BU_:(.*)$", text, re.M).group(1).split()
        assert c.nodes[bus] == tuple(bu)
        for node, nid in re.findall(r'^BA_ "VsisNodeId" BU_ (\w+) (\d+);', text, re.M):
            assert ids.setdefault(node, int(nid)) == int(nid), node
        assert set(bu) <= set(ids), bus
    assert c.node_ids == ids
    assert c.node_names == {v: k for k, v in ids.items()}
    # the node ids are the ones the DBC's node comments state
    for text in TEXT.values():
        for node, nid in re.findall(r'^CM_ BU_ (\w+) "Node \w+ \(id (\d+)\)";', text, re.M):
            assert c.node_id(node) == int(nid)


def test_frame_ids_senders_and_receivers_per_node():
    c = default_contract()
    for bus, db in DBCS.items():
        for m in db.messages:
            assert c.frame_id(m.name, bus) == m.frame_id
            assert c.signal_names(m.name, bus).keys() <= {s.name for s in m.signals}
        for node in c.nodes[bus]:
            sends = tuple(m.name for m in db.messages if node in m.senders)
            receives = tuple(m.name for m in db.messages if any(node in s.receivers for s in m.signals))
            assert c.sends(node, bus) == sends, (bus, node)
            assert c.receives(node, bus) == receives, (bus, node)
    assert "SurfaceCmd" in c.sends("CONTROLLER") and "SurfaceCmd" in c.receives("SERVO_ELEV")
    assert c.receives("PLANT", "sim") == ("Clock",)


def test_heartbeat_and_clock_ids():
    c = default_contract()
    expected = {}
    for db in DBCS.values():
        for m in db.messages:
            if m.name.startswith("Heartbeat_"):
                node = m.name[len("Heartbeat_"):]
                assert m.senders == [node]
                expected[node] = m.frame_id
    assert c.heartbeat_ids == expected
    assert set(expected) == set(c.node_ids)  # every node has one
    assert c.heartbeats(("CONTROLLER", "PLANT")) == {expected["CONTROLLER"]: "CONTROLLER", expected["PLANT"]: "PLANT"}
    for db in DBCS.values():
        assert db.get_message_by_name("Clock").frame_id == c.clock_id
        assert db.get_message_by_name("ClockAck").frame_id == c.clock_ack_id
    with pytest.raises(ProtocolError, match="no heartbeat message Heartbeat_NOBODY in the DBC"):
        c.heartbeat_id("NOBODY")


@pytest.mark.parametrize("attr, message, signal", [
    ("SettingId", "VssSetting", "SettingId"), ("AckStatus", "VssSettingAck", "Status"),
    ("NodeState", "Heartbeat_PLANT", "NodeState"),
])
def test_value_tables_are_int_enums_of_the_val_lines(attr, message, signal):
    c = default_contract()
    bus = next(b for b, db in DBCS.items() if message in [m.name for m in db.messages])
    fid = DBCS[bus].get_message_by_name(message).frame_id
    line = re.search(rf'^VAL_ {fid} {signal} (.*);$', TEXT[bus], re.M).group(1)
    table = {name: int(v) for v, name in re.findall(r'(\d+) "(\w+)"', line)}
    enum = getattr(c, attr)
    assert issubclass(enum, IntEnum)
    assert {s.name: int(s) for s in enum} == table
    assert c.enum(message, signal) is enum or {s.name: int(s) for s in c.enum(message, signal)} == table


def test_an_unknown_value_table_is_refused_by_name():
    with pytest.raises(ProtocolError, match=r"SurfaceCmd.ElevatorCmd: expected a value table \(VAL_\), got none"):
        default_contract().enum("SurfaceCmd", "ElevatorCmd")


@pytest.mark.parametrize("dt_s", [0.001, 0.002])
def test_cycle_ticks_follow_cycle_time_and_start_delay(dt_s):
    c = default_contract()
    tick_ms = dt_s * 1000
    for bus, db in DBCS.items():
        for m in db.messages:
            cycle_ms = m.cycle_time or 1
            delay_ms = _attr(m, "GenMsgStartDelayTime", 0) or 0
            cycle = max(1, round(cycle_ms / tick_ms))
            assert c.cycle_ticks(m.name, dt_s, bus) == (cycle, round(delay_ms / tick_ms) % cycle), m.name
    assert c.cycle_ticks("Heartbeat_PLANT") == (100, 83)
    assert c.cycle_ticks("SensorAttitude") == (5, 0)


def test_a_core_vocabulary_missing_from_the_dbc_is_named():
    c = default_contract()
    c.check_names("answers", ("STAGED", "APPLIED"), c.AckStatus)
    with pytest.raises(ProtocolError, match=r"answers: POSTPONED not in the DBC's table \(have STAGED, APPLIED"):
        c.check_names("answers", ("STAGED", "POSTPONED"), c.AckStatus)


def test_a_node_without_an_id_and_a_clash_are_findings(tmp_path):
    paths = dict(PATHS)
    text = TEXT["sim"].replace('BA_ "VsisNodeId" BU_ PLANT 5;\n', "")
    text = text.replace('BA_ "VsisNodeId" BU_ SERVO_RUD 4;', 'BA_ "VsisNodeId" BU_ SERVO_RUD 3;')
    paths["sim"] = tmp_path / "vsis_sim.dbc"
    paths["sim"].write_text(text)
    _, findings = check_protocol(paths)
    assert "vsis_sim.dbc: node PLANT: no VsisNodeId" in findings  # each file names its nodes' ids
    assert "vsis_sim.dbc: node SERVO_RUD: VsisNodeId 3, 4 on another bus" in findings


def test_the_contract_is_built_once_per_protocol():
    p = load_protocol()
    assert p.contract is p.contract is default_contract()
    assert isinstance(p.contract, Contract)


# -- a signal added to the DBC ---------------------------------------------------------------------

_TRIM = (' SG_ TrimSwitch : 45|2@1+ (1,0) [0|2] "" CONTROLLER,SERVO_ELEV\n')
_TRIM_VAL = 'VAL_ 96 TrimSwitch 0 "NONE" 1 "NOSE_UP" 2 "NOSE_DOWN" ;\n'


def _with_trim_switch(tmp_path: Path) -> dict[str, Path]:
    """The shipped DBC files with one signal more: the stick's trim switch, with its value table."""
    text = TEXT["fbw"]
    anchor = ' SG_ HandsOn : 44|1@1+ (1,0) [0|1] "" CONTROLLER,SERVO_ELEV\n'
    assert text.count(anchor) == 1
    text = text.replace(anchor, anchor + _TRIM) + _TRIM_VAL
    paths = dict(PATHS)
    paths["fbw"] = tmp_path / "vsis_fbw.dbc"
    paths["fbw"].write_text(text)
    return paths


def test_an_added_signal_reaches_the_contract_the_codec_and_the_log_schema(tmp_path):
    from vsis_hil.mcaplog.decoded import decode_tables, log_schemas

    p = load_protocol(_with_trim_switch(tmp_path))
    c = p.contract
    assert c.findings == []
    assert c.signal_names("Stick")["TrimSwitch"] == "trim_switch"  # snake case, no unit: no name-table edit
    trim = c.enum("Stick", "TrimSwitch")
    assert [(s.name, int(s)) for s in trim] == [("NONE", 0), ("NOSE_UP", 1), ("NOSE_DOWN", 2)]
    assert "Stick" in c.receives("CONTROLLER", "fbw")
    codec = p.message("Stick")
    assert codec.fields == ("pitch_deg", "roll_deg", "hands_on", "trim_switch")
    frame = codec.encode_frame({"pitch_deg": 1.5, "roll_deg": -2.0, "hands_on": 1, "trim_switch": int(trim.NOSE_DOWN)})
    assert codec.decode(frame) == pytest.approx({"pitch_deg": 1.5, "roll_deg": -2.0, "hands_on": 1, "trim_switch": 2})
    # the same frame in plain cantools, from the fixture file
    db = cantools.database.load_file(str(tmp_path / "vsis_fbw.dbc"), strict=True)
    assert db.decode_message("Stick", frame, decode_choices=False)["TrimSwitch"] == 2
    assert "TrimSwitch" in log_schemas(p)("Stick")["properties"]
    name, _dlc, sigs, _schema = decode_tables(p, ["fbw"])["fbw"][codec.frame_id]
    assert name == "Stick" and "TrimSwitch" in [s[0] for s in sigs]


def test_the_bench_runs_an_added_signal_with_an_edit_only_in_its_sender(tmp_path):
    """The stick sends the new signal (the one edit: its sender); the controller, the servos and
    the plant run on the fixture DBC unchanged and command exactly what they command on the shipped
    one, frame for frame."""
    from vsis_hil.bench.world import build_world, make_logics
    from vsis_hil.config import load_config
    from vsis_hil.nodes.base import NodeLogic
    from vsis_hil.nodes.cockpit import StickNode
    from vsis_hil.nodes.offline import OfflineRouter

    class TrimStick(StickNode):
        def init(self, ctx):
            super().init(ctx)
            self.trim = int(ctx.protocol.contract.enum("Stick", "TrimSwitch").NOSE_UP)

        def step(self, tick, inbox):
            out = super().step(tick, inbox)
            if "Stick" in out:
                out = {**out, "Stick": {**out["Stick"], "trim_switch": self.trim}}
            return out

    class Tap(NodeLogic):
        name = "tap"
        dbc_nodes = ()
        consumes = {"SurfaceCmd": "fbw", "Stick": "fbw"}

        def __init__(self):
            self.commands, self.sticks = [], []

        def step(self, tick, inbox):
            if inbox.fresh.get("SurfaceCmd"):
                self.commands.append((tick, dict(inbox.get("SurfaceCmd"))))
            if inbox.fresh.get("Stick"):
                self.sticks.append(dict(inbox.get("Stick")))
            return {}

    cfg = load_config(overrides={"scenario": {"seed": 7, "engage": {
        "sp_triggers_s": 0.05, "exp_triggers_s": 0.05, "hands_off_s": 0.1, "hands_on_s": 0.2}}})
    names = ["controller", "servo", "plant", "stick", "panel", "experimenter"]

    def run(protocol, stick_cls):
        w = build_world(cfg, protocol)
        logics = make_logics(w, names)
        s = logics["stick"]
        if stick_cls is not None:
            logics["stick"] = stick_cls(s.source, s.task, roc_offset_m_s=s.roc_offset)
        tap = Tap()
        OfflineRouter(w.protocol, [*logics.values(), tap]).run(600)
        return tap, logics

    shipped, _ = run(load_protocol(), None)
    added, logics = run(load_protocol(_with_trim_switch(tmp_path)), TrimStick)
    assert len(added.commands) == len(shipped.commands) > 500
    assert added.commands == shipped.commands
    assert added.sticks and all(s["trim_switch"] == 1 for s in added.sticks)
    assert [{k: v for k, v in s.items() if k != "trim_switch"} for s in added.sticks] == shipped.sticks


# -- the cores' own sensor order, held to the DBC ---------------------------------------------------

def test_the_cores_sensor_readings_are_the_dbc_s():
    """The plant's output order and the law's input order stay core constants (their kernels index
    them); the node adapters take the frames from the DBC and hold both to it."""
    from sim_plant.params import SENSOR_NAMES as PLANT_READINGS
    from vsis_hil.control.law import SENSOR_NAMES as LAW_READINGS
    from vsis_hil.nodes.controller import sensor_messages
    from vsis_hil.nodes.plant import sensor_frames

    c = default_contract()
    frames = sensor_frames(c)
    db = DBCS["sim"]
    for m, fields in frames.items():
        msg = db.get_message_by_name(m)
        assert msg.senders == ["PLANT"]
        assert fields == tuple(c.signal_names(m)[s.name] for s in msg.signals if s.name not in ("Crc", "Counter"))
    assert sorted(f for fs in frames.values() for f in fs) == sorted(PLANT_READINGS)
    assert set(sensor_messages(c)) == set(frames)
    assert set(LAW_READINGS) <= set(PLANT_READINGS)


def test_a_reading_the_dbc_drops_is_refused_by_the_plant_and_the_controller(tmp_path):
    from vsis_hil.nodes.controller import sensor_messages
    from vsis_hil.nodes.plant import sensor_frames

    paths = dict(PATHS)
    text = TEXT["sim"]
    line = next(l for l in text.splitlines(keepends=True) if l.startswith(" SG_ Nz :"))
    paths["sim"] = tmp_path / "vsis_sim.dbc"
    paths["sim"].write_text(text.replace(line, ""))
    protocol, findings = check_protocol(paths)
    assert "vsis_sim.dbc: SensorLoadFactor: required signal Nz missing" in findings
    with pytest.raises(ProtocolError, match="the plant's readings nz_g are on no PLANT message of the DBC"):
        sensor_frames(protocol.contract)
    with pytest.raises(ProtocolError, match="the control law reads nz_g, which no PLANT message of the DBC carries"):
        sensor_messages(protocol.contract)


def test_a_sensor_signal_the_plant_does_not_compute_is_refused_by_name(tmp_path):
    from vsis_hil.nodes.plant import sensor_frames

    paths = dict(PATHS)
    anchor = next(l for l in TEXT["sim"].splitlines(keepends=True) if l.startswith(" SG_ Beta :"))
    paths["sim"] = tmp_path / "vsis_sim.dbc"
    paths["sim"].write_text(TEXT["sim"].replace(anchor, anchor + ' SG_ VaneHeat : 60|1@1+ (1,0) [0|1] "" CONTROLLER\n'))
    protocol = load_protocol(paths)
    assert protocol.message("SensorAirData").fields[-1] == "vane_heat"
    with pytest.raises(ProtocolError, match=r"SensorAirData: the plant computes no reading vane_heat \(its readings: p_rad_s, "):
        sensor_frames(protocol.contract)
