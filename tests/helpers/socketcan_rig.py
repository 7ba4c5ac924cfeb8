"""Helpers of the interface-tier tests: lock-step runs of node logics on real buses, bench
configurations on the tier's buses, and reading surface commands back from a run's log."""

from __future__ import annotations

from typing import Mapping, Sequence

import can
import pytest

from vsis_hil.config import load_config
from vsis_hil.nodes.base import NodeLogic
from vsis_hil.runtime.busrunner import BusRunner
from vsis_hil.runtime.lockstep import ClockNode, run_threads
from vsis_hil.protocol import load_protocol

PROTOCOL = load_protocol()
#: one step of the 17-bit surface command signals, rad
SURFACE_LSB_RAD = 1e-5


def open_buses(channels: Mapping[str, dict], names: Sequence[str] = ("fbw", "sim")) -> dict[str, can.BusABC]:
    return {b: can.Bus(**channels[b]) for b in names}


def run_lockstep(channels: Mapping[str, dict], logics: Mapping[NodeLogic, Sequence[str]], n_ticks: int, *,
                 wrap=None, log=None, before_start=None):
    """Run ``logics`` (each on its buses) for ``n_ticks`` under a :class:`ClockNode`, one thread each.

    ``wrap(bus_name, bus)`` may replace a node's bus (fault injection); ``before_start(runners)``
    runs after every bus is open and filtered, before any node thread starts. Returns
    ``(ticks done, runners)``; a node's exception fails the run.
    """
    opened: list = []
    runners: list[BusRunner] = []
    for logic, names in logics.items():
        bs = open_buses(channels, names)
        opened += bs.values()
        if wrap is not None:
            bs = {b: wrap(b, bus) for b, bus in bs.items()}
        runners.append(BusRunner(logic, PROTOCOL, bs, mode="lockstep", log=log))
    used = sorted({b for names in logics.values() for b in names})
    cbuses = open_buses(channels, used)
    opened += cbuses.values()
    expected = {b: {lg.dbc_nodes[0] for lg, names in logics.items() if b in names} for b in used}
    clock = ClockNode(PROTOCOL, cbuses, expected)
    if before_start is not None:
        before_start(runners)
    try:
        done = run_threads(clock, runners, n_ticks)
    finally:
        for b in opened:
            b.shutdown()
    return done, runners


def bus_configs(channels: Mapping[str, dict]) -> dict[str, dict]:
    """The ``buses`` section of a bench configuration for the tier's channels."""
    out = {}
    for name, kw in channels.items():
        kw = dict(kw)
        out[name] = {"interface": kw.pop("interface"), "channel": kw.pop("channel"), "kwargs": kw}
    return out


def short_bench_config(channels: Mapping[str, dict] | None, duration_s: float, mode: str = "lockstep",
                       placement: str | None = "threads", **extra):
    """The default scenario with the crew's engage sequence early enough for a short run:
    triggers at 50 / 100 ms, hands off at 200 ms, back on at 250 ms. ``placement`` None keeps the
    shipped default."""
    over = {"scenario": {"duration_s": duration_s,
                         "engage": {"sp_triggers_s": 0.05, "exp_triggers_s": 0.1, "hands_off_s": 0.2,
                                    "hands_on_s": 0.25}},
            "deployment": {"mode": mode, "startup_timeout_s": 60.0, "tick_timeout_s": 30.0}}
    if placement is not None:
        over["deployment"]["placement"] = placement
    if channels is not None:
        over["buses"] = bus_configs(channels)
    for k, v in extra.items():
        over.setdefault(k, {}).update(v)
    return load_config(None, overrides=over)


def surface_commands(mcap_path) -> list[tuple[float, float, float]]:
    """Every logged ``SurfaceCmd`` frame of a run, decoded, in log order."""
    from vsis_hil.mcaplog.reader import iter_decoded

    return [(m.data["ElevatorCmd"], m.data["AileronCmd"], m.data["RudderCmd"])
            for m in iter_decoded(mcap_path, "/can/fbw/SurfaceCmd")]


def interlock_states(mcap_path) -> list[tuple[int, int, int]]:
    """Every logged ``InterlockStatus`` frame as (state, armed_pitch, armed_roll)."""
    from vsis_hil.mcaplog.reader import iter_decoded

    return [(m.data["State"], m.data["ArmedPitch"], m.data["ArmedRoll"])
            for m in iter_decoded(mcap_path, "/can/fbw/InterlockStatus")]


def _vcan_present() -> bool:
    import socket

    try:
        return "vcan0" in {name for _, name in socket.if_nameindex()}
    except OSError:
        return False


VCAN_PRESENT = _vcan_present()


def socketcan_only(fn):
    """Mark a test of the socketcan tier: it needs the real vcan0/vcan1 (same rule as the tier fixture)."""
    fn = pytest.mark.skipif(not VCAN_PRESENT, reason="no vcan0 interface (this kernel has no SocketCAN; "
                                                     "run under vcan-vm)")(fn)
    return pytest.mark.socketcan(fn)

SOCKETCAN_CHANNELS = {"fbw": {"interface": "socketcan", "channel": "vcan0"},
                      "sim": {"interface": "socketcan", "channel": "vcan1"}}
