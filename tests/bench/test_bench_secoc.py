"""A bench run with authenticated frames: the nodes share a key file, every authenticated frame goes
out with its authenticator, the servos accept them all and engage, and bad key settings stop the
run before it starts."""

from __future__ import annotations

import json

import pytest

from vsis_hil.bench.run import run_bench
from vsis_hil.config import load_config
from vsis_hil.errors import ConfigError
from vsis_hil.mcaplog.reader import iter_decoded
from vsis_hil.protocol.secoc import generate_key_file, unpack_auth
from vsis_hil.schema import merge

from tests.helpers.tiers import MULTICAST_OK, MULTICAST_WHY

SHORT = {
    "scenario": {"duration_s": 3.0, "task": {"start_s": 1.0},
                 "engage": {"sp_triggers_s": 0.2, "exp_triggers_s": 0.3, "hands_off_s": 0.5, "hands_on_s": 0.7},
                 "settings_changes": [{"t_s": 1.5, "setting": "ZETA_Q", "value": 0.6}]},
    "deployment": {"mode": "lockstep", "placement": "threads"},
}


def _topic(path, topic: str) -> list:
    return [m for m in iter_decoded(path, topic) if m.topic == topic]


def _cfg(tmp_path, **security):
    key = generate_key_file(tmp_path / "bench.key")
    return load_config(overrides=merge(SHORT, {"security": {"authentication": True, "key_file": str(key),
                                                            **security}}))


def test_an_authenticated_run_engages_and_logs_every_authenticator(tmp_path):
    cfg = _cfg(tmp_path)
    res = run_bench(cfg, tmp_path / "run", figures=False)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert [e["reason"] for e in summary["metrics"]["interlock_events"]] == ["ARMED", "ENGAGED"]
    servo = summary["nodes"]["servo"]["secoc"]
    assert {k: v for k, v in servo["counts"].items() if k != "ok"} == dict.fromkeys(
        ("mac", "stale", "future", "missing", "orphan", "malformed"), 0)
    # 3 s of the 20 ms crew frames (150 each) and the settings transaction (setting + COMMIT)
    assert servo["counts"]["ok"] == 150 + 150 + 2
    assert summary["nodes"]["controller"]["secoc"]["counts"]["ok"] == 2  # the controller checks the settings
    panel = _topic(res.mcap_path, "/can/fbw/SafetyPilotPanel")
    auth = _topic(res.mcap_path, "/can/fbw/SafetyPilotPanelAuth")
    assert len(auth) == len(panel) == 150
    fresh = [m.data["Freshness"] for m in auth]
    assert all(b > a for a, b in zip(fresh, fresh[1:]))  # rising
    assert not _topic(res.mcap_path, "/can/fbw/SurfaceCmdAuth")  # not in the default list
    assert summary["log"]["status"] == "ok"
    # the bus load measured from the log (tools/bench_secoc.py): the authenticators at their rates
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "bench_secoc", Path(__file__).resolve().parents[2] / "tools" / "bench_secoc.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    load = tool.load_from_log(res.mcap_path)["buses"]["fbw"]
    assert load["messages"]["SafetyPilotPanelAuth"]["frames_per_s"] == pytest.approx(50.0, rel=0.02)
    assert 0.5 < load["authenticators_load_pct"] < load["authenticators_worst_pct"] <= 1.4


def test_surfacecmd_authentication_is_refused_over_the_classic_bus_budget(tmp_path):
    from vsis_hil.errors import BusLoadError

    cfg = _cfg(tmp_path, messages=["SafetyPilotPanel", "ExperimenterTriggers", "VssSetting", "SurfaceCmd"])
    with pytest.raises(BusLoadError, match="bus fbw: 65.4 %"):
        run_bench(cfg, tmp_path / "run", figures=False)


@pytest.mark.parametrize("change, match", [
    ({"key_file": None}, "security.key_file: expected the path of a key file"),
    ({"key_file": "/nonexistent/k.key"}, "security.key_file: key file not found"),
])
def test_bad_key_settings_stop_the_run_before_it_starts(tmp_path, change, match):
    cfg = load_config(overrides=merge(SHORT, {"security": {"authentication": True, **change}}))
    with pytest.raises(ConfigError, match=match):
        run_bench(cfg, tmp_path / "run", figures=False)
    assert not (tmp_path / "run" / "run.mcap").exists()


@pytest.mark.multicast
@pytest.mark.skipif(not MULTICAST_OK, reason=MULTICAST_WHY)
def test_the_realtime_executives_bus_bridge_authenticates_what_it_sends(tmp_path):
    """The executive in real time with a bus others can reach (the HIL placement's shape, here
    with every node in the process): the bridge puts each authenticated frame on the bus with its
    authenticator, and both are in the log."""
    base = _cfg(tmp_path)
    cfg = load_config(overrides=merge(SHORT, {
        "security": {"authentication": True, "key_file": base.security.key_file},
        "deployment": {"mode": "realtime", "placement": "executive"},
        "buses": {"fbw": {"interface": "udp_multicast", "channel": "239.74.163.31", "kwargs": {"port": 43331}}},
        "scenario": {"duration_s": 1.0}}))
    res = run_bench(cfg, tmp_path / "run", figures=False)
    panel = _topic(res.mcap_path, "/can/fbw/SafetyPilotPanel")
    auth = _topic(res.mcap_path, "/can/fbw/SafetyPilotPanelAuth")
    assert len(panel) >= 40 and len(auth) == len(panel)


def test_the_bridge_refuses_authenticated_messages_from_an_external_sender(tmp_path):
    base = _cfg(tmp_path)
    cfg = load_config(overrides=merge(SHORT, {
        "security": {"authentication": True, "key_file": base.security.key_file},
        "deployment": {"mode": "realtime", "placement": "executive", "external": ["panel"], "startup_timeout_s": 1.0},
        "scenario": {"duration_s": 0.5}}))
    with pytest.raises(ConfigError, match="SafetyPilotPanel from outside it"):
        run_bench(cfg, tmp_path / "run", figures=False)


def test_authenticator_freshness_in_the_log_is_the_senders_clock(tmp_path):
    import time

    from vsis_hil.protocol.secoc import FRESHNESS_EPOCH_MS

    res = run_bench(_cfg(tmp_path), tmp_path / "run", figures=False)
    frames = _topic(res.mcap_path, "/can/fbw/ExperimenterTriggersAuth")
    now = time.time() * 1000 - FRESHNESS_EPOCH_MS
    assert frames and all(now - 120_000 < m.data["Freshness"] <= now + 1 for m in frames)
    assert unpack_auth(bytes(8)) == (0, 0)
