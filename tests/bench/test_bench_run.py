"""The bench end to end: outputs, offline vs lock-step agreement, the paper's qualitative results."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader

from vsis_hil.bench.run import run_bench
from vsis_hil.cli import main
from vsis_hil.config import load_config
from vsis_hil.mcaplog.reader import iter_decoded

# a compressed engage sequence so short runs reach the task
SHORT = {
    "scenario": {"duration_s": 3.0, "task": {"start_s": 1.0},
                 "engage": {"sp_triggers_s": 0.2, "exp_triggers_s": 0.3, "hands_off_s": 0.5, "hands_on_s": 0.7}},
}


def cfg_with(extra=None, **deployment):
    from vsis_hil.schema import merge

    over = merge(SHORT, extra or {})
    if deployment:
        over = merge(over, {"deployment": deployment})
    return load_config(overrides=over)


def surface_commands(path):
    return [(m.log_time_ns, tuple(round(v, 5) for v in (m.data["ElevatorCmd"], m.data["AileronCmd"], m.data["RudderCmd"])))
            for m in iter_decoded(path, "/can/fbw/SurfaceCmd")]


def test_bench_writes_log_summary_and_figure(tmp_path):
    res = run_bench(cfg_with(mode="offline"), tmp_path)
    assert (tmp_path / "run.mcap").exists() and (tmp_path / "summary.json").exists()
    assert (tmp_path / "run.png").stat().st_size > 10_000
    summary = json.loads((tmp_path / "summary.json").read_text())
    for key in ("performance_ratio", "pitch_control_activity_deg2", "saturation", "increment", "tracking",
                "interlock_events"):
        assert key in summary["metrics"], key
    assert [e["reason"] for e in summary["metrics"]["interlock_events"]] == ["ARMED", "ENGAGED"]
    # the plain mcap reader sees every bus frame and every node's diagnostics
    topics = {}
    with open(res.mcap_path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            topics[channel.topic] = topics.get(channel.topic, 0) + 1
    assert topics["/can/fbw/SurfaceCmd"] == 3000 and topics["/can/sim/SensorRates"] == 3000
    assert topics["/can/fbw/raw"] > 9000 and topics["/can/sim/raw"] > 9000
    for t in ("/diag/controller", "/diag/servo", "/plant/truth", "/events/servo"):
        assert t in topics, t


@pytest.mark.slow  # four 3 s benches; the socketcan contract's short runs check lock-step = offline by default
def test_offline_and_lockstep_agree(tmp_path):
    """Same seeded scenario: identical surface commands frame for frame, metrics within 1 %."""
    off = run_bench(cfg_with(mode="offline"), tmp_path / "off", figures=False)
    ls = run_bench(cfg_with(mode="lockstep"), tmp_path / "ls", figures=False)
    th = run_bench(cfg_with(mode="lockstep", placement="threads"), tmp_path / "th", figures=False)
    a, b, t = surface_commands(off.mcap_path), surface_commands(ls.mcap_path), surface_commands(th.mcap_path)
    assert len(a) == len(b) == len(t) == 3000
    assert [v for _, v in a] == [v for _, v in b] == [v for _, v in t]
    ma, mb = off.summary["metrics"], ls.summary["metrics"]
    assert mb["performance_ratio"] == pytest.approx(ma["performance_ratio"], rel=0.01)
    assert mb["tracking"]["pitch"]["nrms"] == pytest.approx(ma["tracking"]["pitch"]["nrms"], rel=0.01)
    # unquantised offline (the batch path) agrees with the bus path to the signal quantisation
    raw = run_bench(cfg_with(mode="offline", quantise_offline=False), tmp_path / "raw", figures=False)
    c = surface_commands(raw.mcap_path)
    diff = np.abs(np.array([v for _, v in a]) - np.array([v for _, v in c]))
    assert diff.max() <= 2e-4  # radians: a few LSB of 1e-5 rad after the closed loop
    assert raw.summary["metrics"]["performance_ratio"] == pytest.approx(ma["performance_ratio"], abs=0.02)


def test_bench_cli_json_and_error(tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["bench", "--mode", "offline", "--duration", "1", "--out", str(out), "--no-figures", "--json",
                 "--set", "scenario.task.start_s=0.5"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["scenario"]["mode"] == "offline" and doc["files"]["mcap"].endswith("run.mcap")
    assert main(["bench", "--out", str(out), "--set", "scenario.duration_s=-1"]) == 1
    assert capsys.readouterr().err == "error: scenario.duration_s: expected >= 0.05, got -1.0\n"


def test_in_process_lockstep_is_routed_and_measures_from_memory(tmp_path):
    """The default bench (lock-step, every node in this process on private buses) steps the nodes
    through the router: no Clock or ClockAck frame (nothing outside the process needs them), the
    same frames as offline; its measures come from the diagnostics kept in memory, equal to the
    ones read back from its log."""
    from vsis_hil.bench.metrics import series_from_mcap

    off = run_bench(cfg_with(mode="offline"), tmp_path / "off", figures=False)
    ls = run_bench(cfg_with(mode="lockstep"), tmp_path / "ls", figures=False)
    assert ls.summary["executive"]["routing"] == "in-process" and ls.summary["scenario"]["mode"] == "lockstep"
    a, b = surface_commands(off.mcap_path), surface_commands(ls.mcap_path)
    assert len(b) == 3000 and [v for _, v in a] == [v for _, v in b]
    topics = {m.topic for m in iter_decoded(ls.mcap_path, "/can/")}
    assert not {"/can/fbw/Clock", "/can/sim/Clock", "/can/fbw/ClockAck", "/can/sim/ClockAck"} & topics
    assert ls.summary["log"]["status"] == "ok"
    # the measures from memory are the ones computed from the log read back
    from vsis_hil.bench.metrics import frame_series
    from vsis_hil.bench.run import run_measures
    from vsis_hil.bench.world import build_world
    from vsis_hil.mcaplog.reader import McapLog

    t0 = int(McapLog(ls.mcap_path).metadata()["run"]["t0_ns"])
    series, events, _ = series_from_mcap([ls.mcap_path], t0_ns=t0)
    again = run_measures(build_world(cfg_with(mode="lockstep")), series, events,
                         frame_series([ls.mcap_path], t0_ns=t0))
    assert json.loads(json.dumps(again, default=float)) == json.loads(json.dumps(ls.summary["metrics"], default=float))
    assert [e["reason"] for e in ls.summary["metrics"]["interlock_events"]] == ["ARMED", "ENGAGED"]


def test_each_bench_node_is_on_the_buses_its_dbc_nodes_use_and_speaks_for_them():
    """A bench node is named once (config.BENCH_NODES, with its DBC nodes); its buses come from
    the DBC: every message its logic consumes or sends is on one of them, and none is left idle."""
    from vsis_hil.bench.run import NODE_DBC, node_buses
    from vsis_hil.bench.world import build_world, make_logics
    from vsis_hil.config import BENCH_NODES, NODE_NAMES

    world = build_world(load_config(overrides={"scenario": {"duration_s": 1.0}}))
    proto = world.protocol
    assert tuple(BENCH_NODES) == NODE_NAMES
    assert {n: node_buses(proto, n) for n in NODE_NAMES} == {
        "panel": ("fbw",), "experimenter": ("fbw",), "stick": ("fbw", "sim"), "controller": ("fbw", "sim"),
        "servo": ("fbw", "sim"), "plant": ("fbw", "sim")}
    for name, logic in make_logics(world).items():
        assert logic.dbc_nodes[0] == NODE_DBC[name] and set(logic.dbc_nodes) <= set(BENCH_NODES[name])
        used = set(logic.consumes.values()) | {b for b in proto.buses for d in logic.dbc_nodes
                                               if proto.contract.sends(d, b)}
        assert used == set(node_buses(proto, name)), name
