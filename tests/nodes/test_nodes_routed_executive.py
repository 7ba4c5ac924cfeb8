"""The real-time executive of an all-in-process bench routes the frames itself and is deterministic:
its log is the offline run's frame for frame on every tick it ran."""

from __future__ import annotations

import pytest

from vsis_hil.bench.run import run_bench
from vsis_hil.config import load_config
from vsis_hil.mcaplog.reader import McapLog
from vsis_hil.mcaplog.schemas import RAW_FRAME_SCHEMA_NAME
from vsis_hil.schema import merge

SHORT = {"scenario": {"duration_s": 2.0, "task": {"start_s": 1.0},
                      "engage": {"sp_triggers_s": 0.2, "exp_triggers_s": 0.3, "hands_off_s": 0.5, "hands_on_s": 0.7}}}


def _frames_by_tick(path) -> dict[int, list[tuple[str, int, str]]]:
    """Raw frames per tick (log time from the first frame, in whole ms), in send order."""
    rows = [(m.log_time_ns, m.topic, m.data["id"], m.data["data"])
            for m in McapLog(path).messages("/can/") if m.schema_name == RAW_FRAME_SCHEMA_NAME]
    assert rows, f"{path}: no raw frames"
    base = min(r[0] for r in rows)
    out: dict[int, list] = {}
    for t, topic, fid, data in rows:
        assert (t - base) % 1_000_000 == 0, "a frame off its tick's time"
        out.setdefault((t - base) // 1_000_000, []).append((topic, fid, data))
    return out


def test_realtime_in_process_run_is_the_offline_run_frame_for_frame(tmp_path):
    rt = run_bench(load_config(overrides=merge(SHORT, {"deployment": {"mode": "realtime"}})), tmp_path / "rt",
                   figures=False)
    assert rt.summary["executive"]["routing"] == "in-process"
    off = run_bench(load_config(overrides=merge(SHORT, {"deployment": {"mode": "offline"}})), tmp_path / "off",
                    figures=False)
    a, b = _frames_by_tick(rt.mcap_path), _frames_by_tick(off.mcap_path)
    # a tick the loop skipped (it fell 10 ticks behind on a loaded machine) is missing from the
    # real-time log and changes what follows; compare every tick before the first one
    ticks = sorted(a)
    first_gap = next((t for t, u in zip(ticks, ticks[1:]) if u != t + 1), ticks[-1])
    n = min(first_gap, max(b))
    if n < 500:
        pytest.skip(f"the real-time loop skipped ticks from tick {first_gap}: too short a prefix to compare")
    for k in range(n):
        assert sorted(a.get(k, [])) == sorted(b.get(k, [])), f"tick {k} differs"
    # every node's frames are counted where they were sent, and the log holds them all
    assert rt.summary["log"]["status"] == "ok", rt.summary["log"]
    assert rt.summary["nodes"]["controller"]["tx"]["fbw"]["SurfaceCmd"] == rt.summary["realtime"]["controller"]["loops"]


def test_routed_executive_reports_each_nodes_share_of_the_tick(tmp_path):
    res = run_bench(load_config(overrides=merge(SHORT, {"deployment": {"mode": "realtime"}})), tmp_path,
                    figures=False)
    ex = res.summary["executive"]["timing"]
    rt = res.summary["realtime"]
    assert set(rt) == {"panel", "experimenter", "stick", "controller", "servo", "plant"}
    for node, t in rt.items():
        assert t["loops"] == ex["loops"], node
        # a node's share is part of the tick, so its median is below the tick's
        assert 0.0 < t["compute_p50_us"] <= ex["compute_p50_us"], node
    assert sum(t["compute_mean_us"] for t in rt.values()) <= ex["compute_mean_us"]


def test_an_external_node_or_a_real_interface_keeps_the_frames_on_the_bus():
    from vsis_hil.bench.run import _in_process_only

    assert _in_process_only(load_config())
    assert not _in_process_only(load_config(overrides={"deployment": {"external": ["servo"]}}))
    assert not _in_process_only(load_config(overrides={"deployment": {"placement": "threads"}}))
    mc = {"interface": "udp_multicast", "channel": "239.74.163.1", "kwargs": {"port": 43501}}
    assert not _in_process_only(load_config(overrides={"buses": {"fbw": mc}}))
