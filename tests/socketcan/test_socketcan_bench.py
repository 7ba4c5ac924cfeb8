"""Done-when check of the real-vcan bench: a 5 s lock-step run over SocketCAN (vcan0/vcan1 in the
vcan guest) commands the same surface deflections as the same run over the in-process bus."""

from __future__ import annotations

import pytest

from tests.helpers.socketcan_rig import (SOCKETCAN_CHANNELS, SURFACE_LSB_RAD, interlock_states, short_bench_config,
                           socketcan_only, surface_commands)


@pytest.mark.slow
@socketcan_only
def test_five_seconds_lockstep_over_socketcan_equal_the_in_process_run(tmp_path):
    """Engaged from 0.2 s, the pilot model flying the task: every logged SurfaceCmd of the socketcan
    run equals the vsis_local run's within one LSB (1e-5 rad), and so do the interlock states."""
    from vsis_hil.bench.run import run_bench

    n = 5000
    # a thread per node: each node's own sockets and receive path, as separate processes have them
    can_run = run_bench(short_bench_config(SOCKETCAN_CHANNELS, 5.0), tmp_path / "socketcan", figures=False)
    local = run_bench(short_bench_config(None, 5.0), tmp_path / "vsis_local", figures=False)
    got, ref = surface_commands(can_run.mcap_path), surface_commands(local.mcap_path)
    # one frame per tick; the bench's log may miss its last ticks (its listener stops undrained)
    assert n - 10 <= min(len(got), len(ref)) and max(len(got), len(ref)) == n
    k = min(len(got), len(ref))
    worst = max(abs(a - b) for g, r in zip(got[:k], ref[:k]) for a, b in zip(g, r))
    assert worst <= SURFACE_LSB_RAD
    # not a comparison of constants: the engaged controller moves the elevator
    assert len({c[0] for c in got}) > 20
    il_got, il_ref = interlock_states(can_run.mcap_path), interlock_states(local.mcap_path)
    m = min(len(il_got), len(il_ref))
    assert il_got[:m] == il_ref[:m] and m >= 250
    assert can_run.summary["nodes"]["servo"]["final_state"] == "ACTIVE"
    for name, node in can_run.summary["nodes"].items():
        assert node["rx"]["e2e_errors"] == 0 and node["send_errors"] == 0, name
