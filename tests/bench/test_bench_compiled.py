"""``deployment.engine: compiled``: the offline run on the batch's compiled closed loop writes the
log and the summary the node path writes for the same run (offline, unquantised, no frame log)."""

from __future__ import annotations

import json
import socket

import numpy as np
import pytest

import vsis_hil.hq.offline  # noqa: F401  (registers the engine)
from vsis_hil.bench import run as bench_run
from vsis_hil.bench.run import offline_engine, run_bench
from vsis_hil.cli import main
from vsis_hil.config import load_config
from vsis_hil.errors import ConfigError
from vsis_hil.mcaplog import McapLog
from vsis_hil.mcaplog.child import WriterChild
from vsis_hil.schema import merge

#: an early engage, the task from 1 s, a hands-off spell, a seeded pilot remnant and a weak
#: elevator servo under a sluggish setting, so that the servo saturates
SCENARIO = {"scenario": {"duration_s": 6.0, "task": {"start_s": 1.0},
                         "engage": {"sp_triggers_s": 0.2, "exp_triggers_s": 0.3, "hands_off_s": 0.5, "hands_on_s": 0.7},
                         "stick": {"seed": 7, "pitch": {"remnant": 0.5, "command_lag_s": 0.0}, "roll": {"remnant": 0.2}}},
            "control": {"settings": {"cap": 0.25, "zeta_q": 0.15}}, "servo": {"elevator": {"i_max_a": 0.5}}}
UNQUANTISED = {"deployment": {"mode": "offline", "quantise_offline": False}, "logging": {"raw_frames": False}}


def _cfg(preset=None, *extra, engine="nodes"):
    over = merge(SCENARIO, UNQUANTISED)
    for e in extra:
        over = merge(over, e)
    return load_config(preset, overrides=merge(over, {"deployment": {"engine": engine}}))


def _log(path):
    """Per topic: (log time from the run's earliest message, record) in log order."""
    out: dict[str, list] = {}
    for m in McapLog(path).messages():
        out.setdefault(m.topic, []).append((m.log_time_ns, m.data))
    t0 = min(t for recs in out.values() for t, _ in recs)
    return {topic: [(t - t0, r) for t, r in recs] for topic, recs in out.items()}


#: per variant: the preset, overrides, and the interlock's transitions the run has
VARIANTS = {
    "three_axes": (None, {}, ["ARMED", "ENGAGED"]),
    # the safety pilot disconnects the servos at 4 s
    "two_axis": ("two_axis", {"scenario": {"engage": {"disconnect_s": 4.0}}}, ["ARMED", "ENGAGED", "SP_DISCONNECT"]),
    # a tight position monitor: the elevator servo reports a fault once engaged, the interlock latches
    "servo_fault": (None, {"servo": {"elevator": {"monitor_error_rad": 0.0005, "monitor_time_s": 0.01}}},
                    ["ARMED", "ENGAGED", "SERVO_FAULT"]),
    # the first-order servo model in place of the non-linear one
    "first_order": (None, {"servo": {"model": "first_order"}}, ["ARMED", "ENGAGED"]),
    # a steady wind, and transport delays on two sensors
    "wind_delay": (None, {"plant": {"turbulence": {"wind_ned_m_s": [6.0, -4.0, 0.5]},
                                    "sensors": {"q_rad_s": {"delay_samples": 20}, "alpha_rad": {"delay_samples": 5}}}},
                   ["ARMED", "ENGAGED"]),
    # moderate Dryden turbulence, and the scenario's seed for the noise, the turbulence and the remnant
    "turbulence": (None, {"plant": {"turbulence": {"intensity": "moderate"}}, "scenario": {"seed": 11}},
                   ["ARMED", "ENGAGED"]),
}


@pytest.fixture(scope="module", params=list(VARIANTS))
def both(request, tmp_path_factory):
    """The same run on both engines."""
    preset, extra, _ = VARIANTS[request.param]
    out = {}
    for engine in ("nodes", "compiled"):
        res = run_bench(_cfg(preset, extra, engine=engine), tmp_path_factory.mktemp(engine), figures=False)
        out[engine] = (res, _log(res.mcap_path))
    return request.param, out


def test_the_compiled_engine_logs_what_the_nodes_log(both):
    """Same topics, counts and log times; same fields with the same JSON types; every value within
    1e-9 of the node path's (they agree to the bit here: the same kernels in the same order), and
    the interlock's events alike. The run is not trivial: the servos engage, the elevator saturates."""
    variant, out = both
    preset, _, transitions = VARIANTS[variant]
    nodes, compiled = out["nodes"][1], out["compiled"][1]
    assert sorted(compiled) == sorted(nodes)
    assert {"/plant/truth", "/diag/controller", "/diag/servo", "/events/servo"} <= set(compiled)
    for topic, want in nodes.items():
        got = compiled[topic]
        assert len(got) == len(want), topic
        assert [t for t, _ in got] == [t for t, _ in want], topic
        if topic in ("/events/servo", "/log"):
            strip = (lambda r: {k: v for k, v in r.items() if k != "timestamp"}) if topic == "/log" else dict
            assert [strip(r) for _, r in got] == [strip(r) for _, r in want]
            continue
        assert list(got[0][1]) == list(want[0][1]), topic
        for field in want[0][1]:
            a = [r[field] for _, r in want]
            b = [r[field] for _, r in got]
            assert [type(v) for v in b] == [type(v) for v in a], (topic, field)
            np.testing.assert_allclose(np.array(b, dtype=float), np.array(a, dtype=float), rtol=0, atol=1e-9,
                                       err_msg=f"{topic} {field}")
    servo = [r for _, r in nodes["/diag/servo"]]
    assert max(r["interlock_state"] for r in servo) >= 2  # engaged
    assert sum(r["de_saturated"] for r in servo) >= (10 if variant != "servo_fault" else 0)
    reasons = [r["reason"] for _, r in nodes["/events/servo"]]
    assert reasons == transitions
    assert ("dr_surface_rad" in servo[0]) is (preset is None)
    if variant == "servo_fault":
        assert servo[-1]["interlock_state"] == 3  # FAULT_LATCHED, on both (compared above)
    assert [t for t, _ in compiled["/events/servo"]] == sorted(t for t, _ in compiled["/events/servo"])


def test_the_compiled_engine_reports_the_same_measures(both):
    """summary.json: the same metrics to 1e-9, the engine named, no frames, the log complete."""
    variant, out = both
    a, b = out["nodes"][0].summary, out["compiled"][0].summary

    def flat(d, p=""):
        for k, v in d.items():
            if isinstance(v, dict):
                yield from flat(v, f"{p}{k}.")
            else:
                yield f"{p}{k}", v

    ma, mb = dict(flat(a["metrics"])), dict(flat(b["metrics"]))
    assert ma.keys() == mb.keys()
    for k, v in ma.items():
        if isinstance(v, float):
            assert mb[k] == pytest.approx(v, abs=1e-9, nan_ok=True), k
        else:
            assert mb[k] == v, k
    assert ma["saturation.elevator.total_s"] > (0.1 if variant != "servo_fault" else -1)
    assert b["nodes"]["compiled"]["servo_fault"] is (variant == "servo_fault")
    assert a["scenario"]["engine"] == "nodes" and b["scenario"]["engine"] == "compiled"
    assert b["log"]["status"] == "ok" and b["log"]["frames"] == {}
    assert b["nodes"]["compiled"]["ticks"] == 6000
    assert json.loads((out["compiled"][0].mcap_path.parent / "summary.json").read_text())["scenario"]["engine"] == "compiled"


@pytest.mark.parametrize("extra, key", [
    ({"deployment": {"mode": "lockstep"}}, "deployment.engine"),
    ({"deployment": {"quantise_offline": True}}, "deployment.quantise_offline"),
    ({"logging": {"raw_frames": True}}, "logging.raw_frames"),
])
def test_the_compiled_engine_refuses_what_it_does_not_fly(tmp_path, extra, key):
    """Named by its key, before anything is written (``engine: nodes`` flies these)."""
    cfg = _cfg(None, extra, engine="compiled")
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        run_bench(cfg, tmp_path / "out", figures=False)
    assert not (tmp_path / "out" / "run.mcap").exists()


def test_a_writer_started_ahead_is_stopped_when_the_run_is_refused(tmp_path):
    """``vsis-hil bench`` starts the log writer's process before it loads the run: a run refused
    before its log opens leaves no such process behind, and the process is refused with a live
    socket of its own beside it (the socket goes to the process)."""
    writer = WriterChild()
    with pytest.raises(ConfigError, match=r"logging\.raw_frames"):
        run_bench(_cfg(None, {"logging": {"raw_frames": True}}, engine="compiled"), tmp_path / "out",
                  figures=False, writer=writer)
    assert writer.proc.wait(timeout=5) is not None
    writer = WriterChild()
    sock = socket.socket()
    try:
        with pytest.raises(ValueError, match="live socket"):
            run_bench(_cfg(), tmp_path / "out2", figures=False, writer=writer, live=sock)
    finally:
        sock.close()
    assert writer.proc.wait(timeout=5) is not None
    assert not (tmp_path / "out" / "run.mcap").exists() and not (tmp_path / "out2" / "run.mcap").exists()


def test_an_engine_not_loaded_is_named(monkeypatch):
    monkeypatch.setattr(bench_run, "OFFLINE_ENGINES", {})
    with pytest.raises(ConfigError, match=r"deployment\.engine.*vsis_hil\.hq\.offline"):
        offline_engine(_cfg(engine="compiled"))
    assert offline_engine(_cfg()) is None


def test_cli_engine_compiled_sets_what_it_needs(tmp_path, capsys):
    """``--engine compiled`` flies offline, unquantised and without frames without further flags;
    asking for lock-step, quantisation or frames beside it (``--mode`` or ``--set``) is refused
    naming the key, not silently overridden."""
    assert main(["bench", "--engine", "compiled", "--duration", "1", "--quiet", "--no-figures",
                 "--out", str(tmp_path / "a")]) == 0
    s = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert s["scenario"]["engine"] == "compiled" and s["scenario"]["mode"] == "offline"
    assert s["speed_x_realtime"] > 0
    assert main(["log", "info", str(tmp_path / "a" / "run.mcap")]) == 0
    assert "complete" in capsys.readouterr().out
    for given, key in ((["--mode", "lockstep"], "deployment.engine"),
                       (["--set", "deployment.mode=lockstep"], "deployment.engine"),
                       (["--set", "logging.raw_frames=true"], "logging.raw_frames"),
                       (["--set", "deployment.quantise_offline=true"], "deployment.quantise_offline")):
        assert main(["bench", "--engine", "compiled", *given, "--duration", "1", "--quiet", "--no-figures",
                     "--out", str(tmp_path / "b")]) == 1, given
        assert key in capsys.readouterr().err, given
