"""``replay sensors`` as a bench run with the plant replaced by the recording.

The flight-test engineer's workflow from docs/replay.md alone: a recording made by another
simulator (JSBSim's business jet, ``tests/helpers/other_sim.py``; the ``jsbsim`` extra, skipped
without it), its sensor columns mapped as the docs say, replayed with ``vsis-hil replay sensors
FLIGHT.csv --mapping M.yaml``: the live controller, servos and crew stations engage by the
scenario's sequence, bumplessly from the recorded state, and their commands answer the recorded
doublets. The same recording at 100 Hz replays with resampling and a warning; with the altitude
in feet labelled metres it is refused, naming the mistake.
"""

from __future__ import annotations

import json
import math

import can
import numpy as np
import pytest

from vsis_hil.cli import main
from vsis_hil.config import load_config
from vsis_hil.nodes.recorded import WithoutMessages
from vsis_hil.replay.benchrun import prepare_schedule, replay_sensors_run
from vsis_hil.replay.frames import Recording
from vsis_hil.replay.synth import scripted_frames

SENSORS = ("SensorRates", "SensorAngAccel", "SensorAttitude", "SensorAirData", "SensorAirData2",
           "SensorLoadFactor")


def _frame(protocol, name, values, t, bus=None, **e2e):
    codec = protocol.message(name, bus)
    return can.Message(timestamp=t, arbitration_id=codec.frame_id, channel=codec.bus, is_extended_id=False,
                       data=codec.encode(values, **e2e))


def test_prepare_schedule_puts_frames_on_their_ticks_and_says_what_it_left_out(protocol):
    """Ticks from the log times; two frames of a cyclic message in a tick: the newer goes out;
    two of an event message: the second a tick later; heartbeats and the controller's commands
    are not sent (the commands kept for the comparison); an unknown id is counted."""
    rates = {"p_rad_s": 0.01, "q_rad_s": -0.02, "r_rad_s": 0.0}
    setting = {"setting_id": 1, "value": 0.5, "sequence": 1}
    t0 = 1000.0
    frames = [_frame(protocol, "SensorRates", rates, t0),
              _frame(protocol, "SensorRates", {**rates, "q_rad_s": 0.03}, t0 + 0.0002),   # same tick
              _frame(protocol, "VssSetting", setting, t0),
              _frame(protocol, "VssSetting", {**setting, "sequence": 2}, t0 + 0.0003),     # same tick
              _frame(protocol, "SurfaceCmd", {"de_cmd_rad": -0.01, "da_cmd_rad": 0.0, "dr_cmd_rad": 0.0}, t0 + 0.001),
              _frame(protocol, "Heartbeat_PLANT", {"node_state": 2}, t0 + 0.001),
              can.Message(timestamp=t0 + 0.002, arbitration_id=0x7AB, channel="sim", is_extended_id=False,
                          data=b"\0" * 8),
              _frame(protocol, "SensorRates", rates, t0 + 0.003)]
    s = prepare_schedule(frames, protocol, 0.001)
    assert s.n_ticks == 4
    assert [(k, sorted(n for n, _ in v)) for k, v in sorted(s.frames.items())] == \
        [(0, ["SensorRates", "VssSetting"]), (1, ["VssSetting"]), (3, ["SensorRates"])]
    q = protocol.message("SensorRates").index["q_rad_s"]
    assert dict(s.frames[0])["SensorRates"][q] == pytest.approx(0.03, abs=1e-4)  # the newer of the tick
    seq = protocol.message("VssSetting").index["sequence"]
    assert dict(s.frames[1])["VssSetting"][seq] == 2
    assert s.moved == 1
    assert s.recorded_cmd == {1: pytest.approx((-0.01, 0.0, 0.0), abs=1e-5)}
    assert s.left_out == {"superseded in their tick (the newer kept)": 1,
                          "the controller's (compared, not sent)": 1, "heartbeats and clock": 1}
    assert s.unknown_ids == {"sim 0x7AB": 1}
    assert s.supplied == {"SensorRates", "VssSetting"}
    assert s.readings["q_rad_s"][2] == pytest.approx(0.03, abs=1e-4)  # held between frames


def test_a_live_node_leaves_the_recorded_messages_to_the_recording():
    class Crew:
        name, dbc_nodes, consumes, peers = "panel", ("SP_PANEL",), {}, ()

        def heartbeat_messages(self):
            return ("Heartbeat_SP_PANEL",)

        def init(self, ctx):
            pass

        def step(self, tick, inbox):
            return {"SafetyPilotPanel": (1,), "Other": (2,)}

        def finish(self):
            return {"presses": 3}

    w = WithoutMessages(Crew(), {"SafetyPilotPanel"})
    assert w.step(0, None) == {"Other": (2,)}
    assert w.heartbeat_messages() == ("Heartbeat_SP_PANEL",)
    assert w.dropped == 1
    assert w.finish() == {"presses": 3, "left_to_the_recording": ["SafetyPilotPanel"]}


def _sensor_recording(protocol, duration_s):
    """The scripted task's sensor frames only (no servo status, stick or crew frames)."""
    ids = {protocol.message(m).frame_id for m in SENSORS}
    frames = [m for m in scripted_frames(duration_s, protocol=protocol, noise=0.0)
              if m.channel == "sim" and m.arbitration_id in ids]
    return Recording("sensors.log", "candump", frames)


def test_a_run_that_never_engages_says_so_and_still_plots(protocol, tmp_path):
    """Without the safety pilot's triggers nothing engages: the report says when (never), why
    there is no comparison, and --plot writes its figure."""
    cfg = load_config(None, overrides={"scenario": {"engage": {"sp_triggers_s": None}}})
    png = tmp_path / "never.png"
    r = replay_sensors_run(_sensor_recording(protocol, 1.2), cfg, out_dir=tmp_path / "run", plot=png,
                           figures=False)
    assert r["engage"]["engaged"] is False and r["engage"]["engaged_s"] == 0.0
    assert r["comparison"]["samples"] == 0
    assert "the recording has no SurfaceCmd frames" in r["comparison"]["why_none"]
    assert r["fail_silent"]["ticks"] == 0
    assert r["e2e_errors"]["total"] == 0
    assert png.stat().st_size > 1000
    assert json.loads((tmp_path / "run" / "replay.json").read_text())["engage"]["engaged"] is False


def test_cli_plot_of_replay_synth_output_does_not_crash(tmp_path, capsys):
    """``--plot`` on ``replay synth`` output (it raised 'Number of rows must be a positive
    integer, not 0'): the bench run engages from the recorded servo status and plots."""
    assert main(["replay", "synth", "--out", str(tmp_path), "--duration", "1", "--formats", "mcap"]) == 0
    capsys.readouterr()
    png = tmp_path / "p.png"
    assert main(["replay", "sensors", str(tmp_path / "flight.mcap"), "--plot", str(png), "--out",
                 str(tmp_path / "run"), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "engaged" in out and "fail-silent ticks" in out and "sensor age SensorRates" in out
    assert png.stat().st_size > 1000


def test_sensors_replay_refuses_the_processes_placement(protocol, tmp_path):
    from vsis_hil.errors import ConfigError

    cfg = load_config(None, overrides={"deployment": {"placement": "processes"},
                                       "buses": {"fbw": {"interface": "socketcan", "channel": "vcan0"},
                                                 "sim": {"interface": "socketcan", "channel": "vcan1"}}})
    with pytest.raises(ConfigError, match="expected executive or threads for a sensors replay"):
        replay_sensors_run(_sensor_recording(protocol, 0.2), cfg, out_dir=tmp_path)


# -- another simulator's recording -----------------------------------------------------------------

@pytest.fixture(scope="module")
def jsbsim_flight():
    pytest.importorskip("jsbsim", reason="the jsbsim extra (pip install -e '.[jsbsim]')")
    from tests.helpers import other_sim

    return other_sim.fly(11.0)


@pytest.fixture(scope="module")
def jsbsim_files(jsbsim_flight, tmp_path_factory):
    from tests.helpers import other_sim

    d = tmp_path_factory.mktemp("jsbsim")
    return {"1kHz": other_sim.write_recording(jsbsim_flight, d, stem="flight"),
            "100Hz": other_sim.write_recording(jsbsim_flight, d, every=10, stem="flight100"),
            "feet": other_sim.write_recording(jsbsim_flight, d, altitude_in_feet=True, stem="feet")}


@pytest.mark.slow  # fast (3 s), but the jsbsim extra is installed in CI's slow tier, not the default one
def test_feet_as_metres_is_refused_naming_the_unit_mistake(jsbsim_files, tmp_path, capsys):
    csv, yml = jsbsim_files["feet"]
    rc = main(["replay", "sensors", str(csv), "--mapping", str(yml), "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert rc != 0
    assert "the air data is not plausible" in err and "Altitude in feet (x 0.3048)" in err, err
    assert not (tmp_path / "run").exists()  # refused before anything ran


def _replay_cli(csv, yml, out, capsys, *extra):
    png = out / "replay.png"
    assert main(["replay", "sensors", str(csv), "--mapping", str(yml), "--out", str(out / "run"),
                 "--plot", str(png), "--json", *extra]) == 0
    captured = capsys.readouterr()
    return json.loads(captured.out), captured.err, png


def _assert_answers_the_doublets(r, flight):
    """Engaged by the scenario (2 s) for the rest; bumpless; the commands flat until each doublet
    and then opposing it: nose down (the elevator doublet starts with a positive command) ->
    trailing edge up, right wing down -> right aileron down (positive: rolls left)."""
    from tests.helpers import other_sim

    dt = r["dt_s"]
    eng = r["engage"]
    assert eng["engaged"] and eng["first_s"] == pytest.approx(2.0, abs=0.02)
    assert eng["engaged_s"] > r["ticks"] * dt - 2.1
    assert r["fail_silent"]["fraction"] < 0.01
    assert r["e2e_errors"]["total"] == 0
    assert r["comparison"]["samples"] == 0 and "no SurfaceCmd" in r["comparison"]["why_none"]
    live = np.asarray(r["_live_cmd"])
    k_eng = int(round(eng["first_s"] / dt))
    de, da = np.degrees(live[:, 0]), np.degrees(live[:, 1])
    # bumpless: over the engage and the quiet second after it the command moves < 0.05 deg
    t_pitch, t_roll = other_sim.PITCH_DOUBLET_S[0], other_sim.ROLL_DOUBLET_S[0]
    quiet = slice(k_eng - 20, int(t_pitch / dt))
    assert np.nanmax(np.abs(de[quiet] - de[k_eng - 20])) < 0.05
    assert np.nanmax(np.abs(da[k_eng - 20:int(t_roll / dt)] - da[k_eng - 20])) < 0.05
    # the doublets: the recorded attitude moves, the command answers against it by degrees
    k_mid = int(other_sim.PITCH_DOUBLET_S[1] / dt)
    theta = flight["theta"]
    assert theta[k_mid] - theta[int(t_pitch / dt)] < math.radians(-1.0)   # nose down
    assert de[k_mid] - de[int(t_pitch / dt)] < -2.0                          # trailing edge up
    k_mid = int(other_sim.ROLL_DOUBLET_S[1] / dt)
    phi = flight["phi"]
    assert phi[k_mid] > math.radians(3.0)                                    # right wing down
    assert da[k_mid] - da[int(t_roll / dt)] > 2.0                            # rolls left


def _live_cmd(out):
    """The live SurfaceCmd by tick from the run's log (the report keeps no series)."""
    from vsis_hil.protocol import load_protocol
    from vsis_hil.replay.inputs import load_recording

    p = load_protocol()
    codec = p.message("SurfaceCmd")
    rec = load_recording(out / "run" / "run.mcap")
    first = rec.frames[0].timestamp
    rows = {}
    for m in rec.frames:
        if m.channel == "fbw" and m.arbitration_id == codec.frame_id:
            v = codec.decode(bytes(m.data))
            rows[int(round((m.timestamp - first) / 0.001))] = (v["de_cmd_rad"], v["da_cmd_rad"])
    n = max(rows) + 1
    a = np.full((n, 2), np.nan)
    for k, v in rows.items():
        a[k] = v
    return a


@pytest.mark.slow  # 11 s of flight in lock-step (about 10 s)
def test_jsbsim_recording_replays_in_lockstep(jsbsim_files, jsbsim_flight, tmp_path, capsys):
    csv, yml = jsbsim_files["1kHz"]
    r, err, png = _replay_cli(csv, yml, tmp_path, capsys)
    assert "not plausible" not in err and "resampled" not in err
    assert r["run_mode"] == "lockstep" and r["buses"] == {"fbw": "vsis_local", "sim": "vsis_local"}
    assert r["taken"]["condition"] == {"alt_m": 4000.0, "tas_m_s": pytest.approx(110.0, abs=0.05),
                                       "from": "the recording's first air data"}
    r["_live_cmd"] = _live_cmd(tmp_path)
    _assert_answers_the_doublets(r, jsbsim_flight)
    assert r["sensor_age"]["messages"]["SensorRates"]["max_ms"] == 1.0
    assert png.stat().st_size > 1000 and (tmp_path / "run" / "summary.json").exists()


@pytest.mark.realtime  # 11 s on the 1 kHz wall-clock loop
def test_jsbsim_recording_replays_in_real_time(jsbsim_files, jsbsim_flight, tmp_path, capsys):
    csv, yml = jsbsim_files["1kHz"]
    r, _err, png = _replay_cli(csv, yml, tmp_path, capsys, "--mode", "realtime")
    assert r["run_mode"] == "realtime" and r["buses"] == {"fbw": "vsis_local", "sim": "vsis_local"}
    r["_live_cmd"] = _live_cmd(tmp_path)
    _assert_answers_the_doublets(r, jsbsim_flight)
    assert png.stat().st_size > 1000


@pytest.mark.slow  # 11 s of flight in lock-step
def test_the_same_recording_at_100_hz_is_resampled_with_a_warning(jsbsim_files, jsbsim_flight, tmp_path, capsys):
    csv, yml = jsbsim_files["100Hz"]
    r, err, _png = _replay_cli(csv, yml, tmp_path, capsys)
    assert "SensorRates recorded every 10 ms, its DBC cycle is 1 ms: resampled by linear interpolation" in err
    assert set(r["recording"]["resampled"]) >= {"SensorRates", "SensorAngAccel"}
    assert r["sensor_age"]["messages"]["SensorRates"]["max_ms"] == 1.0
    r["_live_cmd"] = _live_cmd(tmp_path)
    _assert_answers_the_doublets(r, jsbsim_flight)


@pytest.mark.slow  # a 4 s lock-step bench run, then its replay
def test_a_bench_run_replayed_as_a_bench_run_reproduces_its_commands(tmp_path):
    """The recording supplies the stick, triggers, servo status and settings: the live controller
    sees what it saw in the run, and its commands over the engaged window are the recorded ones."""
    from vsis_hil.bench.run import run_bench
    from vsis_hil.replay.inputs import load_recording
    from vsis_hil.replay.openloop import _run_config

    cfg = load_config(None, overrides={"scenario": {"duration_s": 4.0}})
    mcap = run_bench(cfg, tmp_path / "bench", figures=False).mcap_path
    rec = load_recording(mcap)
    run_cfg, t0_s, source = _run_config(rec, None)
    r = replay_sensors_run(rec, run_cfg, config_source=source, t0_s=t0_s, out_dir=tmp_path / "replay",
                           figures=False)
    assert r["taken"]["engage"].startswith("the recording's trigger frames")
    assert r["engage"]["first_s"] == pytest.approx(2.0, abs=0.01)
    c = r["comparison"]
    assert c["samples"] >= 1990 and c["within_quantisation"], c
    assert all(v["max_error_counts"] == 0 for v in c["signals"].values()), c


@pytest.mark.slow  # 4.5 s of flight on one thread per node, then offline
@pytest.mark.parametrize("extra", [("--placement", "threads"), ("--mode", "offline")], ids=["threads", "offline"])
def test_jsbsim_recording_in_the_other_placements_and_modes(jsbsim_files, jsbsim_flight, tmp_path, capsys, extra):
    """The threads placement (each node its own thread on bus objects, the lock-step clock on the
    buses) and the offline mode engage and command as the routed lock-step does."""
    csv, yml = jsbsim_files["1kHz"]
    r, _err, _png = _replay_cli(csv, yml, tmp_path, capsys, "--end", "4.5", *extra)
    assert r[{"--placement": "placement", "--mode": "run_mode"}[extra[0]]] == extra[1]
    assert r["engage"]["first_s"] == pytest.approx(2.0, abs=0.02)
    assert r["fail_silent"]["ticks"] == 0 and r["e2e_errors"]["total"] == 0
    live = _live_cmd(tmp_path)
    dt = r["dt_s"]
    # the pitch doublet's first half (3.0-4.0 s, nose down) is answered trailing edge up
    assert np.degrees(live[int(4.0 / dt), 0] - live[int(3.0 / dt), 0]) < -2.0


@pytest.mark.multicast  # the lock-step clock and every node's frames over udp_multicast
def test_sensors_bench_run_over_udp_multicast(protocol, tmp_path):
    buses = {"fbw": {"interface": "udp_multicast", "channel": "239.74.163.41", "kwargs": {"port": 43541}},
             "sim": {"interface": "udp_multicast", "channel": "239.74.163.42", "kwargs": {"port": 43542}}}
    cfg = load_config(None, overrides={"buses": buses})
    r = replay_sensors_run(_sensor_recording(protocol, 3.0), cfg, out_dir=tmp_path / "run", figures=False)
    assert r["buses"] == {"fbw": "udp_multicast", "sim": "udp_multicast"}
    assert r["engage"]["first_s"] == pytest.approx(2.0, abs=0.01)
    assert r["fail_silent"]["ticks"] == 0 and r["e2e_errors"]["total"] == 0
    assert r["bench"]["log"] == "ok"
