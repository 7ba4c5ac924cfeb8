"""The HIL preset: the servo emulators in their own process where a servo box sits, every other node
on the bench's real-time executive (multicast tier: two processes over udp_multicast)."""

from __future__ import annotations

import subprocess
import sys

import pytest
import yaml

from tests.helpers.tiers import MULTICAST_OK, MULTICAST_WHY
from vsis_hil.bench.run import run_bench
from vsis_hil.config import load_config, resolve_config_path

pytestmark = [pytest.mark.multicast, pytest.mark.skipif(not MULTICAST_OK, reason=MULTICAST_WHY)]


def test_hil_preset_servo_box_in_its_own_process(tmp_path):
    data = yaml.safe_load(resolve_config_path("hil").read_text())
    data["buses"] = {"fbw": {"interface": "udp_multicast", "channel": "239.74.163.11", "kwargs": {"port": 43511}},
                     "sim": {"interface": "udp_multicast", "channel": "239.74.163.12", "kwargs": {"port": 43512}}}
    data["deployment"]["startup_timeout_s"] = 60.0  # six processes' start-up on a loaded 2-core machine
    data["scenario"].update({"duration_s": 4.0, "task": {"start_s": 2.0},
                             "engage": {"sp_triggers_s": 0.2, "exp_triggers_s": 0.3, "hands_off_s": 0.5,
                                        "hands_on_s": 0.7}})
    cfg_path = tmp_path / "hil.yaml"
    cfg_path.write_text(yaml.safe_dump(data))
    servo = subprocess.Popen([sys.executable, "-m", "vsis_hil", "node", "servo", "--config", str(cfg_path),
                              "--duration", "6", "--log", str(tmp_path / "servo.mcap")],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        res = run_bench(load_config(cfg_path), tmp_path / "run", figures=False)
    finally:
        _, err = servo.communicate(timeout=30)
    assert servo.returncode == 0, err.decode()[-2000:]
    s = res.summary
    assert set(s["nodes"]) == {"panel", "experimenter", "stick", "controller", "plant"}
    log = s["log"]
    assert log["status"] == "ok" and log["missing_frames"] == {}
    # the servo box's frames reach the log through the bench's tap: a status frame per tick its own
    # loop ran (it skips ticks when the 2-core machine cannot give every loop its millisecond)
    n_ticks = 4000
    assert log["frames_by_message"]["fbw"]["ElevatorServoStatus"] >= 0.25 * n_ticks
    # the servo box armed on both crews' triggers, sent over the bus by the executive's cockpit
    # nodes; whether it then engages and stays engaged is the executive's real-time performance
    # (its tick must keep the 3-tick command watchdog fed), which the benchmarks measure
    from vsis_hil.mcaplog.reader import McapLog

    reasons = [m.data.get("reason") for m in McapLog(tmp_path / "servo.mcap").messages(topics=["/events/servo"])
               if m.data.get("name") == "interlock"]
    assert reasons and reasons[0] == "ARMED", reasons
    assert s["executive"]["timing"]["loops"] > 0 and s["executive"]["scheduler"]
    # the executive routes its own nodes' frames and bridges them to the buses: everything it sent
    # that a node outside reads went out (the preset's bus_publish: receivers keeps the sensor
    # frames only the controller reads in the process), the servo's came in
    ex = s["executive"]
    assert ex["routing"] == "in-process, bridged to the buses"
    br = ex["bridge"]
    private = ("SensorRates", "SensorAngAccel", "SensorAttitude", "SensorAirData", "SensorLoadFactor")
    public = sum(n for b in log["sent_frames"].values() for m, n in b.items() if m not in private)
    assert all(log["sent_frames"]["sim"][m] > 0 for m in private)
    assert br["tx"]["fbw"]["frames"] + br["tx"]["sim"]["frames"] == public
    assert br["tx"]["fbw"]["send_errors"] == br["tx"]["sim"]["send_errors"] == 0
    # the bridge's own datagrams are filtered out at its socket: no echo, no own id read back
    assert br["rx"]["fbw"]["echoes"] == 0 and br["rx"]["fbw"]["own_ids"] == 0 and br["rx"]["fbw"]["malformed"] == 0
    assert br["rx"]["fbw"]["delivered"] > 0.25 * n_ticks
