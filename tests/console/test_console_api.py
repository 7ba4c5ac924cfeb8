"""The console's API, model and station logic without a bus or a browser.

Frames are encoded with the protocol's own transmit channels (valid E2E counters and CRCs) and fed
to the model as the monitor would; the station's logic is stepped as the bus runner steps it.
"""

from __future__ import annotations

import json
import urllib.error
import urllib.request

import pytest

from vsis_hil.config import load_config
from vsis_hil.console.server import build_meta
from vsis_hil.console.monitor import ConsoleModel
from vsis_hil.console.server import ConsoleApp, ConsoleServer
from vsis_hil.console.settings import COMMIT_ID, initial_values, setting_specs
from vsis_hil.console.station import ConsoleStation, Transactions, Triggers
from vsis_hil.nodes.base import Inbox, NodeContext
from vsis_hil.protocol import load_protocol
from vsis_hil.protocol.codec import TxChannel


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture(scope="module")
def protocol():
    return load_protocol()


@pytest.fixture
def rig(protocol):
    cfg = load_config(overrides={"control": {"settings": {"cap": 0.9}}})
    clock = FakeClock()
    model = ConsoleModel(protocol, initial_values(cfg.control.settings, cfg.servo.model), task=cfg.scenario.task,
                         dt_s=cfg.control.dt_s, clock=clock)
    triggers, transactions = Triggers(clock=clock), Transactions(clock=clock)
    app = ConsoleApp(model, triggers, transactions, build_meta(cfg, "lockstep", "A", setting_specs()), clock=clock)
    tx = {}

    def send(name, values, corrupt=False, bus=None):
        codec = protocol.message(name, bus)
        ch = tx.setdefault(name, TxChannel(codec))
        data = bytearray(ch.encode_frame(values))
        if corrupt:
            data[-1] ^= 0x40
        model.frame(codec.bus, codec.frame_id, bytes(data))
    return app, model, clock, send


def test_the_first_page_controls_the_others_watch(rig):
    app, model, clock, send = rig
    assert app.claim({"client": "a"}) == (200, {"role": "control", "reason": ""})
    status, role = app.claim({"client": "b"})
    assert status == 200 and role == {"role": "read-only", "reason": "another page has control of this console"}
    status, body = app.stage_value({"client": "b", "name": "CAP", "value": 0.45})
    assert status == 403 and body["error"].startswith("read-only")
    assert app.stage.items == {}
    assert app.trigger({"client": "b", "axis": "pitch", "held": True})[0] == 403
    assert not app.triggers.held("pitch")
    # the holder goes away (its stream closes): its triggers let go, the next page may take control
    assert app.trigger({"client": "a", "axis": "pitch", "held": True})[0] == 200
    app.leave("a")
    assert not app.triggers.held("pitch")
    assert app.claim({"client": "b"})[1]["role"] == "control"
    # a holder that stops asking loses control after the lease
    clock.t += app.lease_s + 0.1
    assert app.claim({"client": "c"})[1]["role"] == "control"


def test_a_console_with_another_station_on_the_bus_is_read_only_for_everyone(protocol):
    cfg = load_config()
    model = ConsoleModel(protocol, initial_values(cfg.control.settings, cfg.servo.model))
    app = ConsoleApp(model, Triggers(), Transactions(), {}, read_only="another experimenter station is on the bus")
    assert app.claim({"client": "a"})[1] == {"role": "read-only", "reason": "another experimenter station is on the bus"}
    assert app.commit({"client": "a"})[0] == 403
    assert not app.controlled.is_set()


def test_refused_input_shows_its_reason_and_stages_nothing(rig):
    app, model, clock, send = rig
    app.claim({"client": "a"})
    status, body = app.stage_value({"client": "a", "name": "CAP", "value": 20})
    assert status == 400 and body["error"] == "CAP: expected <= 10.0, got 20.0" and body["stage"] == {}
    assert any(e["kind"] == "refused" and "CAP" in e["text"] for e in model.status()["events"])
    assert app.trigger({"client": "a", "axis": "yaw", "held": True}) == \
        (400, {"error": "axis: expected one of pitch, roll, got 'yaw'"})
    assert app.trigger({"client": "a", "axis": "pitch", "held": "yes"})[0] == 400
    assert app.commit({"client": "a"}) == (400, {"error": "commit: nothing staged"})
    assert app.claim({})[0] == 400


def test_a_transaction_goes_out_one_frame_per_min_interval_commit_last(rig, protocol):
    app, model, clock, send = rig
    app.claim({"client": "a"})
    assert app.stage_value({"client": "a", "name": "CAP", "value": "0.45"})[0] == 200
    assert app.stage_value({"client": "a", "name": "ZETA_Q", "value": 0.7})[0] == 200
    status, body = app.commit({"client": "a"})
    assert status == 200 and body["transaction"]["names"] == ["CAP", "ZETA_Q"]
    assert app.stage.items == {}
    # one transaction at a time
    app.stage_value({"client": "a", "name": "CAP", "value": 0.5})
    assert app.commit({"client": "a"})[0] == 409
    station = ConsoleStation(app.triggers, app.transactions)
    station.init(NodeContext(protocol=protocol))
    inbox = Inbox(protocol, {}, clock=clock)
    sent = []
    for k in range(40):
        out = station.step(k, inbox)
        if "VssSetting" in out:
            sent.append((k, out["VssSetting"]))
    assert [(k, s["setting_id"], s["value"], s["sequence"]) for k, s in sent] == \
        [(0, 1, 0.45, 0), (10, 2, 0.7, 1), (20, COMMIT_ID, 0.0, 2)]
    assert app.transactions.current.status == "sent"
    # the frames and the controller's answers as the monitor hears them
    for _, s in sent:
        send("VssSetting", s)
    for seq, sid, status in ((0, 1, 0), (1, 2, 0), (2, COMMIT_ID, 1)):
        send("VssSettingAck", {"setting_id": sid, "status": status, "sequence": seq})
    tr = app.transactions.current
    assert tr.status == "APPLIED" and tr.reason == "applied: CAP = 0.45, ZETA_Q = 0.7"
    st = model.status()
    assert st["in_force"]["CAP"] == pytest.approx(0.45) and st["in_force"]["ZETA_Q"] == pytest.approx(0.7)
    assert st["in_force_since"]["OMEGA_P"] == "configuration"
    assert [a["status"] for a in st["acks"]] == ["STAGED", "STAGED", "APPLIED"]


def test_a_rejected_commit_changes_nothing_in_force(rig):
    app, model, clock, send = rig
    send("VssSetting", {"setting_id": 1, "value": 0.45, "sequence": 7})
    send("VssSetting", {"setting_id": COMMIT_ID, "value": 0.0, "sequence": 8})
    send("VssSettingAck", {"setting_id": 1, "status": 0, "sequence": 7})
    send("VssSettingAck", {"setting_id": COMMIT_ID, "status": 2, "sequence": 8})
    st = model.status()
    assert st["in_force"]["CAP"] == 0.9
    assert st["acks"][-1]["status"] == "REJECTED_RANGE" and st["acks"][-1]["reason"].startswith("transaction not applied")


def test_an_unanswered_commit_ends_as_no_answer(rig, protocol):
    app, model, clock, send = rig
    app.claim({"client": "a"})
    app.stage_value({"client": "a", "name": "CAP", "value": 0.45})
    app.commit({"client": "a"})
    station = ConsoleStation(app.triggers, app.transactions)
    station.init(NodeContext(protocol=protocol))
    for k in range(30):
        station.step(k, Inbox(protocol, {}, clock=clock))
    clock.t += app.transactions.answer_timeout_s + 0.1
    assert not app.transactions.busy()
    assert app.transactions.current.status == "NO_ANSWER"


def test_triggers_are_held_while_renewed_and_go_out_on_the_dbc_cycle(rig, protocol):
    app, model, clock, send = rig
    app.claim({"client": "a"})
    station = ConsoleStation(app.triggers, app.transactions)
    station.init(NodeContext(protocol=protocol))
    inbox = Inbox(protocol, {}, clock=clock)
    app.trigger({"client": "a", "axis": "roll", "held": True})
    frames = [(k, out["ExperimenterTriggers"]) for k in range(60)
              if "ExperimenterTriggers" in (out := station.step(k, inbox))]
    assert [k for k, _ in frames] == [7, 27, 47]  # GenMsgCycleTime 20 ms, start delay 7 ms
    assert frames[0][1] == {"trigger_pitch": 0, "trigger_roll": 1, "fault_reset": 0}
    clock.t += app.triggers.hold_s + 0.01  # not renewed: the hand has let go
    assert station.step(67, inbox)["ExperimenterTriggers"]["trigger_roll"] == 0


def test_the_model_counts_e2e_errors_and_lists_the_disengages(rig):
    app, model, clock, send = rig
    il = {"state": 2, "reason": 1, "armed_pitch": 1, "armed_roll": 1, "fault_latched": 0, "event_count": 3}
    send("InterlockStatus", il)
    send("InterlockStatus", il, corrupt=True)
    send("InterlockStatus", {**il, "state": 0, "reason": 3, "armed_pitch": 0, "armed_roll": 0, "event_count": 4})
    st = model.status()
    # the corrupted frame took its alive counter with it: the next one shows the loss
    assert st["e2e"] == {"InterlockStatus": {"WRONG_CRC": 1, "LOST": 1}} and st["e2e_total"] == 2
    assert st["interlock"]["state"] == "DECLUTCHED" and st["interlock"]["reason"] == "EXP_TRIGGER_RELEASED"
    assert [d["reason"] for d in st["disengages"]] == ["EXP_TRIGGER_RELEASED"]


def test_the_strips_rows_follow_the_clock(rig):
    app, model, clock, send = rig
    assert model.sample() is None  # no run yet: no time
    send("Clock", {"tick": 6000}, bus="fbw")
    send("SensorAirData2", {"ias_m_s": 100.0, "alt_m": 4000.0, "roc_m_s": 1.5})
    send("ElevatorServoStatus", {"surface_rad": -0.01, "servo_rad": -0.01, "current_a": 1.0, "engaged": 1, "active": 1,
                                 "saturated": 1, "torque_limited": 0, "fault": 0, "reduction_active": 0})
    send("ElevatorServoAux", {"headroom_up_a": 1.0, "headroom_down_a": 1.0, "headroom_up_rad": 0.02,
                              "headroom_down_rad": 0.03, "i_max_a": 5.0, "actuator_model": 0})
    send("Stick", {"pitch_deg": 2.0, "roll_deg": 0.0, "hands_on": 1})
    send("SensorRates", {"p_rad_s": 0.0, "q_rad_s": -0.05, "r_rad_s": 0.0})
    row = model.sample()
    assert row["t"] == 6.0 and row["roc"] == pytest.approx(1.5, abs=1e-3)
    task = model.task
    assert row["roc_cmd"] == pytest.approx(task.command_m_s(6.0), abs=1e-4)
    assert row["de_ach"] == pytest.approx(-0.573, abs=1e-3)
    assert row["de_hi"] == pytest.approx(0.573, abs=1e-3) and row["de_lo"] == pytest.approx(-2.292, abs=1e-3)
    assert row["de_sat"] == 1 and row["de_comb"] == 1  # saturated, stick nose-up while pitching down
    assert [r["i"] for r in model.rows_since(0)] == [0]
    assert model.rows_since(1) == []


def _get(url):
    with urllib.request.urlopen(url, timeout=5) as r:
        return r.status, r.headers.get("Content-Type"), r.read()


def _post(url, body: bytes):
    req = urllib.request.Request(url, data=body, headers={"Content-Type": "application/json"}, method="POST")
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status, json.load(r)
    except urllib.error.HTTPError as err:
        return err.code, json.load(err)


def test_the_http_api_serves_the_page_the_meta_and_the_stream(rig):
    app, model, clock, send = rig
    server = ConsoleServer(app, port=0, update_hz=20).start()
    try:
        url = server.url
        status, ctype, page = _get(url)
        assert status == 200 and ctype.startswith("text/html") and b"console.js" in page
        assert b"http" not in page.replace(b"http-equiv", b"")  # nothing from the network
        status, ctype, js = _get(url + "console.js")
        assert status == 200 and b"EventSource" in js
        meta = json.loads(_get(url + "api/meta")[2])
        assert [s["name"] for s in meta["settings"]][:2] == ["CAP", "ZETA_Q"]
        assert meta["levels"]["A"]["1"] == [[0.28, 3.6], [0.35, 1.3]]
        assert _post(url + "api/claim", b'{"client": "p1"}') == (200, {"role": "control", "reason": ""})
        assert _post(url + "api/stage", b"[1, 2]")[0] == 400
        status, body = _post(url + "api/stage", b"{not json")
        assert status == 400 and "expected a JSON object" in body["error"]
        assert _post(url + "api/stage", b'{"client": "p1", "name": "CAP", "value": 0.45}')[0] == 200
        assert _post(url + "api/nothing", b"{}")[0] == 404
        with urllib.request.urlopen(url + "api/stream?client=p1", timeout=5) as r:
            assert r.headers.get("Content-Type") == "text/event-stream"
            line = r.readline()
            assert line.startswith(b"data: ")
            first = json.loads(line[6:])
            assert first["stage"] == {"CAP": 0.45} and first["role"]["role"] == "control"
    finally:
        server.close()


def test_the_pitch_reference_is_the_laws_cap_model_on_the_stick_frames():
    from vsis_hil.console.reference import PitchReference
    from vsis_hil.control.reference import cap_model

    settings = {"CAP": 0.9, "ZETA_Q": 0.5, "STICK_GAIN_PITCH": 0.0125, "STICK_DELAY": 0.0}
    ref = PitchReference(1.2, 1.4, pitch_full_travel=20.0, hands_required=True)
    kw = dict(hands_on=True, tas_m_s=110.0, settings=settings)
    # not engaged: it follows the aircraft
    assert ref.step(0.0, stick_deg=0.0, q_rad_s=0.01, active=False, **kw) == 0.01
    # engaged, a 10 deg aft stick held: rows 40 ms apart give the law's 1 ms model at the same instants
    # (exact zero-order hold either way)
    law = cap_model(0.9, 0.5, 1.2, 1.4, 110.0, 0.001)
    state = (0.0, 0.01, 0.01 * law.d1)  # the tracked state (acceleration 0, input 0)
    u = 0.0125 * 10.0 / 20.0
    for k in range(1, 101):
        got = ref.step(0.04 * k, stick_deg=10.0, q_rad_s=0.0, active=True, **kw)
        held = 0.0 if k == 1 else u  # over each row's interval the input of the row before holds
        for _ in range(40):
            _, state = law.step(state, held, 0.0)
        assert got == pytest.approx(state[1], abs=2e-4), k
    for k in range(101, 500):  # and settles on the model's steady rate
        got = ref.step(0.04 * k, stick_deg=10.0, q_rad_s=0.0, active=True, **kw)
    assert got == pytest.approx(law.steady_rate_gain() * u, rel=1e-3)
    # hands off: no request
    ref2 = PitchReference(1.2, 1.4, pitch_full_travel=20.0, hands_required=True)
    ref2.step(0.0, stick_deg=0.0, q_rad_s=0.0, active=False, **kw)
    for k in range(1, 50):
        r = ref2.step(0.04 * k, stick_deg=10.0, q_rad_s=0.0, active=True, hands_on=False, tas_m_s=110.0,
                      settings=settings)
    assert r == pytest.approx(0.0, abs=1e-9)
