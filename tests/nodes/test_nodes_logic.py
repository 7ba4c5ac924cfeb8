"""The bench's node logics over the offline router: frame rates, settings over CAN, model switch."""

from __future__ import annotations

from collections import Counter

import pytest

from vsis_hil.bench.world import build_world, make_logics
from vsis_hil.config import load_config
from vsis_hil.nodes.base import NodeLogic
from vsis_hil.nodes.offline import OfflineRouter
from vsis_hil.protocol.contract import AckStatus, SettingId

SETTING_IDS = {s.name: int(s) for s in SettingId}
ACK_STATUS = {s.name: int(s) for s in AckStatus}

ENGAGE = {"scenario": {"task": {"kind": "none"},
                       "engage": {"sp_triggers_s": 0.1, "exp_triggers_s": 0.1, "hands_off_s": 0.3, "hands_on_s": 0.5}}}


class Recorder(NodeLogic):
    """Counts every message it is given to consume."""

    name = "recorder"
    dbc_nodes = ()

    def __init__(self, consumes):
        self.consumes = consumes
        self.counts = Counter()

    def step(self, tick, inbox):
        for name, n in inbox.fresh.items():
            self.counts[name] += n
        return {}


class Station(NodeLogic):
    """Sends scripted VssSetting frames and records the acknowledgements."""

    name = "station"
    dbc_nodes = ("EXP_STATION",)
    consumes = {"VssSettingAck": "fbw"}

    def __init__(self, script):
        self.script = dict(script)
        self.acks = []

    def step(self, tick, inbox):
        if inbox.fresh.get("VssSettingAck"):
            self.acks.append((tick, inbox.get("VssSettingAck")))
        out = {"ExperimenterTriggers": {"trigger_pitch": 1, "trigger_roll": 1, "fault_reset": 0}} if tick % 20 == 0 else {}
        if tick in self.script:
            out["VssSetting"] = self.script[tick]
        return out


def world(extra=None):
    from vsis_hil.schema import merge

    return build_world(load_config(overrides=merge(ENGAGE, extra or {})))


def test_plant_publishes_at_the_dbc_rates():
    w = world()
    logics = make_logics(w, ["plant"])
    rec = Recorder({m: "sim" for m in ("SensorRates", "SensorAngAccel", "SensorAttitude", "SensorAirData",
                                       "SensorAirData2", "SensorLoadFactor", "SurfaceLoads", "MechControls",
                                       "Heartbeat_PLANT")})
    router = OfflineRouter(w.protocol, [logics["plant"], rec])
    router.run(1001)
    c = rec.counts
    assert c["SensorRates"] == c["SensorAngAccel"] == c["SurfaceLoads"] == 1000  # 1 kHz (sent at ticks 0..999)
    assert c["SensorAttitude"] == 200 and c["SensorAirData"] == c["SensorAirData2"] == 100
    assert c["SensorLoadFactor"] == c["MechControls"] == 100 and c["Heartbeat_PLANT"] == 10


def test_settings_over_can_stage_commit_and_reject():
    w = world()
    logics = make_logics(w, ["controller", "servo", "plant", "stick", "panel"])
    ids = SETTING_IDS
    station = Station({
        1000: {"setting_id": ids["CAP"], "value": 0.45, "sequence": 1},
        1010: {"setting_id": ids["ZETA_Q"], "value": 0.25, "sequence": 2},
        1020: {"setting_id": ids["COMMIT"], "value": 0.0, "sequence": 3},
        1100: {"setting_id": ids["ZETA_Q"], "value": -1.0, "sequence": 4},  # out of range
        1110: {"setting_id": ids["COMMIT"], "value": 0.0, "sequence": 5},   # the transaction had a rejection
        1200: {"setting_id": 42, "value": 1.0, "sequence": 6},              # unknown setting
    })
    router = OfflineRouter(w.protocol, [station, *logics.values()])
    router.run(1300)
    status = {a["sequence"]: a["status"] for _, a in station.acks}
    assert status == {1: ACK_STATUS["STAGED"], 2: ACK_STATUS["STAGED"], 3: ACK_STATUS["APPLIED"],
                      4: ACK_STATUS["REJECTED_RANGE"], 5: ACK_STATUS["REJECTED_RANGE"],
                      6: ACK_STATUS["REJECTED_UNKNOWN"]}
    s = logics["controller"].law.settings
    assert (s.cap, s.zeta_q) == pytest.approx((0.45, 0.25), abs=1e-6)  # the rejected value was never applied


def test_actuator_model_switch_over_can():
    w = world()
    logics = make_logics(w, ["controller", "servo", "plant", "stick", "panel"])
    ids = SETTING_IDS
    station = Station({500: {"setting_id": ids["ACTUATOR_MODEL"], "value": 1.0, "sequence": 1},
                       510: {"setting_id": ids["COMMIT"], "value": 0.0, "sequence": 2}})
    router = OfflineRouter(w.protocol, [station, *logics.values()])
    router.run(600)
    assert logics["servo"].bank.model == "first_order"
    assert [a["status"] for _, a in station.acks] == [ACK_STATUS["STAGED"], ACK_STATUS["APPLIED"]]


def _transaction(frames: dict, ticks: int = 700):
    w = world()
    logics = make_logics(w, ["controller", "servo", "plant", "stick", "panel"])
    station = Station(frames)
    router = OfflineRouter(w.protocol, [station, *logics.values()])
    router.run(ticks)
    return logics, {a["sequence"]: a["status"] for _, a in station.acks}


def test_a_commit_applies_all_or_nothing_across_the_nodes():
    """A transaction with the servos' actuator model and the law's settings: one value rejected
    and the COMMIT rejected, nothing changes anywhere (before, the servos applied their model on
    any COMMIT: the law kept its settings, the servos changed theirs, half a transaction). All
    values valid, both parts apply together."""
    ids = SETTING_IDS
    bad_law = {500: {"setting_id": ids["ACTUATOR_MODEL"], "value": 1.0, "sequence": 1},
               510: {"setting_id": ids["CAP"], "value": -3.0, "sequence": 2},      # out of range
               520: {"setting_id": ids["COMMIT"], "value": 0.0, "sequence": 3}}
    logics, status = _transaction(bad_law)
    assert status == {1: ACK_STATUS["STAGED"], 2: ACK_STATUS["REJECTED_RANGE"], 3: ACK_STATUS["REJECTED_RANGE"]}
    assert logics["servo"].bank.model == "nonlinear" and logics["controller"].law.settings.cap != -3.0
    bad_servo = {500: {"setting_id": ids["CAP"], "value": 0.45, "sequence": 1},
                 510: {"setting_id": ids["ACTUATOR_MODEL"], "value": 7.0, "sequence": 2},  # no such model
                 520: {"setting_id": ids["COMMIT"], "value": 0.0, "sequence": 3}}
    logics, status = _transaction(bad_servo)
    assert status == {1: ACK_STATUS["STAGED"], 2: ACK_STATUS["REJECTED_RANGE"], 3: ACK_STATUS["REJECTED_RANGE"]}
    assert logics["servo"].bank.model == "nonlinear"
    assert logics["controller"].law.settings.cap == pytest.approx(world().cfg.control.settings.cap)
    good = {500: {"setting_id": ids["ACTUATOR_MODEL"], "value": 1.0, "sequence": 1},
            510: {"setting_id": ids["CAP"], "value": 0.45, "sequence": 2},
            520: {"setting_id": ids["COMMIT"], "value": 0.0, "sequence": 3}}
    logics, status = _transaction(good)
    assert status[3] == ACK_STATUS["APPLIED"]
    assert logics["servo"].bank.model == "first_order"
    assert logics["controller"].law.settings.cap == pytest.approx(0.45, abs=1e-6)


def test_the_servos_apply_on_the_answer_to_their_commit_only():
    """The servos follow the controller's answer to the COMMIT they saw (its sequence): an
    answer to another setting, or to an earlier COMMIT, applies nothing; a COMMIT the controller
    never answers leaves the model as it was. A model staged after a rejected transaction applies
    with the next COMMIT."""
    ids = SETTING_IDS
    frames = {500: {"setting_id": ids["ACTUATOR_MODEL"], "value": 1.0, "sequence": 1},
              510: {"setting_id": ids["CAP"], "value": -3.0, "sequence": 2},
              520: {"setting_id": ids["COMMIT"], "value": 0.0, "sequence": 3},      # rejected
              600: {"setting_id": ids["ACTUATOR_MODEL"], "value": 1.0, "sequence": 4},
              610: {"setting_id": ids["COMMIT"], "value": 0.0, "sequence": 5}}      # applied
    logics, status = _transaction(frames)
    assert status[3] == ACK_STATUS["REJECTED_RANGE"] and status[5] == ACK_STATUS["APPLIED"]
    assert logics["servo"].bank.model == "first_order"
    # the controller silent: the servos see the COMMIT but no answer, and apply nothing
    w = world()
    logics = make_logics(w, ["servo", "plant", "stick", "panel"])
    station = Station({500: {"setting_id": ids["ACTUATOR_MODEL"], "value": 1.0, "sequence": 1},
                       510: {"setting_id": ids["COMMIT"], "value": 0.0, "sequence": 2}})
    OfflineRouter(w.protocol, [station, *logics.values()]).run(600)
    assert logics["servo"].bank.model == "nonlinear"


def test_settings_change_mid_run_is_bumpless():
    """Damping 0.5 -> 0.15 while engaged (as in the flight test): no step in the surface command."""
    cfg_extra = {"scenario": {"settings_changes": [{"t_s": 1.0, "setting": "ZETA_Q", "value": 0.15}],
                              "stick": {"source": "script", "script": [
                                  {"axis": "pitch", "kind": "sweep", "start_s": 0.6, "amplitude_deg": 2.0,
                                   "f0_rad_s": 1.0, "f1_rad_s": 3.0, "duration_s": 2.0}]}}}
    w = world(cfg_extra)
    logics = make_logics(w)
    cmds = []
    ctl = logics["controller"]
    orig = ctl.step
    i_de = w.protocol.message("SurfaceCmd").index["de_cmd_rad"]

    def step(tick, inbox):
        out = orig(tick, inbox)
        if "SurfaceCmd" in out:
            cmds.append(out["SurfaceCmd"][i_de])  # a record, in the codec's field order
        return out
    ctl.step = step
    router = OfflineRouter(w.protocol, list(logics.values()))
    router.run(1400)
    assert ctl.law.settings.zeta_q == 0.15
    commit_tick = 1010  # the experimenter's COMMIT follows the setting frame by the 10 ms minimum interval
    steps = [abs(b - a) for a, b in zip(cmds, cmds[1:])]
    around = steps[commit_tick - 20:commit_tick + 20]
    elsewhere = steps[700:commit_tick - 50]
    assert max(around) <= 3 * max(elsewhere) + 1e-5


def test_every_setting_frame_of_a_tick_is_handled():
    """Two setting frames drained in one real-time tick: both are staged, then committed."""
    from vsis_hil.protocol.codec import TxChannel

    w = world()
    logics = make_logics(w, ["controller"])
    ctl = logics["controller"]
    router = OfflineRouter(w.protocol, [ctl])
    router.run(5)
    tx = TxChannel(w.protocol.message("VssSetting"))
    inbox = router.inbox(ctl)
    inbox.begin_tick()
    for sid, value, seq in ((SETTING_IDS["CAP"], 0.45, 1), (SETTING_IDS["ZETA_Q"], 0.25, 2)):
        inbox.deliver_frame("VssSetting", bytes(tx.encode({"setting_id": sid, "value": value, "sequence": seq})), 5)
    ctl.step(5, inbox)
    inbox.begin_tick()
    inbox.deliver_frame("VssSetting", bytes(tx.encode({"setting_id": SETTING_IDS["COMMIT"], "value": 0.0,
                                                        "sequence": 3})), 6)
    ctl.step(6, inbox)
    assert [a["status"] for a in ctl.setting_answers] == ["STAGED", "STAGED", "APPLIED"]
    assert (ctl.law.settings.cap, ctl.law.settings.zeta_q) == pytest.approx((0.45, 0.25), abs=1e-6)


def test_servo_command_age_before_the_first_command_is_the_ticks_run():
    """No controller on the bus: the servo's diagnostics report the command's age as the ticks it
    has run without one (a plottable number), not the interlock's internal cap."""
    w = world()
    servo = make_logics(w, names=("servo",))["servo"]
    diags = []
    router = OfflineRouter(w.protocol, [servo], log=lambda topic, data, tick: diags.append((topic, tick, data)))
    router.run(40)
    ages = [(tick, d["cmd_age_ticks"]) for topic, tick, d in diags if topic == "/diag/servo"]
    assert ages == [(5, 6), (15, 16), (25, 26), (35, 36)]
