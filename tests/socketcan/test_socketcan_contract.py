"""The bus contract, run on every interface tier (virtual, vsis_local, udp_multicast, socketcan):
codec round trip through the bus, E2E checks of frames that crossed it, the engage interlock
driven over it, and a short lock-step bench run that must equal the offline run frame for frame.

``tests/nodes/test_nodes_contract.py`` adds the node exchange contract on the same tiers.
"""

from __future__ import annotations

import random
import time

import can
import pytest

from servo_emulator.interlock import Reason, State
from servo_emulator.params import InterlockParams, ServoParams
from tests.helpers.socketcan_rig import (PROTOCOL, SURFACE_LSB_RAD, interlock_states, open_buses, run_lockstep,
                           short_bench_config, surface_commands)
from vsis_hil.nodes.base import NodeLogic
from vsis_hil.nodes.cockpit import ExperimenterNode, PanelNode
from vsis_hil.nodes.offline import OfflineRouter
from vsis_hil.nodes.servo import ServoNode
from vsis_hil.protocol.codec import TxChannel
from vsis_hil.protocol.e2e import E2EChecker, E2EOutcome


def _recv_n(bus, n: int, timeout_s: float = 10.0) -> list[can.Message]:
    out = []
    deadline = time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < deadline:
        msg = bus.recv(timeout=0.2)
        if msg is not None and not msg.is_error_frame:
            out.append(msg)
    return out


def _sample_values(codec, rng: random.Random) -> dict[str, float]:
    """A value of every payload signal, on its quantisation grid, inside its DBC range."""
    values = {}
    for s in codec.signals:
        if s.py_name not in codec.py_names:
            continue
        lo = round((s.minimum - s.offset) / s.scale)
        hi = int((s.maximum - s.offset) // s.scale)
        raw = rng.randint(lo, hi)
        values[s.py_name] = raw if s.integer else raw * s.scale + s.offset
    return values


@pytest.mark.parametrize("bus_name", ["fbw", "sim"])
def test_every_message_crosses_the_bus_bit_exact(bus_interface, bus_channels, bus_name):
    """Each DBC message, encoded with its counter and CRC, arrives with the same bytes, passes its E2E
    check and decodes to the values sent within one quantisation step."""
    rng = random.Random(10)
    buses = open_buses(bus_channels, [bus_name])
    rx = can.Bus(**bus_channels[bus_name])
    try:
        sent = []
        for codec in sorted(PROTOCOL.bus(bus_name).messages.values(), key=lambda c: c.frame_id):
            values = _sample_values(codec, rng)
            data = bytes(codec.encode(values, counter=7))
            buses[bus_name].send(can.Message(arbitration_id=codec.frame_id, data=data, is_extended_id=codec.is_extended))
            sent.append((codec, values, data))
        got = _recv_n(rx, len(sent))
    finally:
        rx.shutdown()
        for b in buses.values():
            b.shutdown()
    assert [m.arbitration_id for m in got] == [c.frame_id for c, _, _ in sent]
    for msg, (codec, values, data) in zip(got, sent):
        assert bytes(msg.data) == data, codec.name
        if codec.protected:
            assert E2EChecker(codec.data_id).check(msg.data) is E2EOutcome.OK, codec.name
        decoded = codec.decode(msg.data)
        for s in codec.signals:
            if s.py_name in values:
                assert decoded[s.py_name] == pytest.approx(values[s.py_name], abs=s.scale / 2), (codec.name, s.py_name)


def test_e2e_checks_frames_that_crossed_the_bus(bus_interface, bus_channels):
    """Good, corrupted, repeated, skipped and masqueraded frames of a protected message keep their
    E2E outcome across the bus: the bus neither repairs nor spoils them."""
    cmd = PROTOCOL.message("SurfaceCmd")
    other = PROTOCOL.message("ElevatorServoStatus")
    tx = TxChannel(cmd)
    frames: list[tuple[int, bytes]] = []
    for k in range(3):
        frames.append((cmd.frame_id, bytes(tx.encode({"de_cmd_rad": 0.01 * k, "da_cmd_rad": 0.0, "dr_cmd_rad": 0.0}))))
    bad = bytearray(tx.encode({"de_cmd_rad": 0.05, "da_cmd_rad": 0.0, "dr_cmd_rad": 0.0}))
    bad[5] ^= 0x10
    frames.append((cmd.frame_id, bytes(bad)))                      # corrupted payload
    frames.append((cmd.frame_id, frames[2][1]))                    # repeated
    tx.counter = (tx.counter + 1) % 15                             # one frame lost
    frames.append((cmd.frame_id, bytes(tx.encode({"de_cmd_rad": 0.06, "da_cmd_rad": 0.0, "dr_cmd_rad": 0.0}))))
    frames.append((other.frame_id, frames[0][1]))                  # a command frame on another id
    expected = [E2EOutcome.OK, E2EOutcome.OK, E2EOutcome.OK, E2EOutcome.WRONG_CRC, E2EOutcome.REPEATED,
                E2EOutcome.LOST, E2EOutcome.WRONG_CRC]
    buses = open_buses(bus_channels, ["fbw"])
    rx = can.Bus(**bus_channels["fbw"])
    try:
        for fid, data in frames:
            buses["fbw"].send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        got = _recv_n(rx, len(frames))
    finally:
        rx.shutdown()
        buses["fbw"].shutdown()
    checkers = {cmd.frame_id: E2EChecker(cmd.data_id), other.frame_id: E2EChecker(other.data_id)}
    outcomes = [checkers[m.arbitration_id].check(m.data) for m in got]
    assert outcomes == expected


class CrewStub(NodeLogic):
    """Speaks as the controller: a constant surface command every tick, its heartbeat, and the
    evaluation pilot's stick (hand on until ``hands_off_tick``); records every InterlockStatus."""

    name = "controller"
    dbc_nodes = ("CONTROLLER",)
    consumes = {"InterlockStatus": "fbw"}

    def __init__(self, hands_off_tick: int) -> None:
        self.hands_off_tick = hands_off_tick

    def init(self, ctx):
        super().init(ctx)
        self.status: list[tuple[int, int, int, int]] = []

    def step(self, tick, inbox):
        if inbox.fresh.get("InterlockStatus"):
            s = inbox.get("InterlockStatus")
            self.status.append((tick, s["state"], s["armed_pitch"], s["armed_roll"]))
        out = {"SurfaceCmd": {"de_cmd_rad": -0.0116, "da_cmd_rad": 0.0, "dr_cmd_rad": 0.0}}
        if tick % 10 == 0:
            out["Stick"] = {"pitch_deg": 0.0, "roll_deg": 0.0, "hands_on": int(tick < self.hands_off_tick)}
        return out


def _interlock_logics():
    servo = ServoNode(ServoParams(), InterlockParams(), trim_rad={"elevator": -0.0116, "aileron": 0.0})
    return [PanelNode(triggers_s=0.02, disconnect_s=0.2), ExperimenterNode(triggers_s=0.04), CrewStub(100), servo]


def test_interlock_engages_and_disconnects_over_the_bus(bus_interface, bus_channels):
    """Both crew triggers arm the servo emulator, hands-off engages it, the safety pilot's disconnect
    drops it, each seen in InterlockStatus over the bus, at the ticks of the offline run."""
    n = 260
    panel, exp, crew, servo = _interlock_logics()
    done, runners = run_lockstep(bus_channels, {panel: ("fbw",), exp: ("fbw",), crew: ("fbw",),
                                                servo: ("fbw", "sim")}, n)
    assert done == n
    ref = _interlock_logics()
    OfflineRouter(PROTOCOL, ref).run(n)
    assert servo.events == ref[3].events
    assert [e["reason"] for e in servo.events] == ["ARMED", "ENGAGED", "SP_DISCONNECT"]
    assert crew.status == ref[2].status
    # the experimenter's trigger (held from 40 ms) goes out with its next frame on the DBC schedule
    # (cycle and start delay), arms at the next tick, and the status goes out at once
    from vsis_hil.nodes.base import send_schedule

    cycle, phase = send_schedule(PROTOCOL, "ExperimenterTriggers")
    sent = next(k for k in range(40, 40 + cycle) if k % cycle == phase)
    armed = next(s for s in crew.status if s[2] and s[3])
    assert armed[1] == State.ARMED and sent + 1 <= armed[0] <= sent + 3
    active = next(s for s in crew.status if s[1] == State.ACTIVE)
    assert 101 <= active[0] <= 103
    assert crew.status[-1][1] == State.DECLUTCHED and not crew.status[-1][2]
    assert servo.il_out.last_reason == Reason.SP_DISCONNECT
    assert all(r.summary["rx"]["e2e_errors"] == 0 for r in runners)


@pytest.mark.parametrize("placement", ["threads", "executive"])
def test_short_lockstep_bench_run_equals_offline(bus_interface, bus_channels, placement, tmp_path):
    """A 0.4 s lock-step bench run (engage at 0.2 s) over the tier's buses, a thread per node or all
    nodes on one, logs the same surface commands and interlock states as the offline run, frame for
    frame, within one LSB."""
    from vsis_hil.bench.run import run_bench

    bus = run_bench(short_bench_config(bus_channels, 0.4, placement=placement), tmp_path / "bus", figures=False)
    off = run_bench(short_bench_config(None, 0.4, mode="offline"), tmp_path / "offline", figures=False)
    got, ref = surface_commands(bus.mcap_path), surface_commands(off.mcap_path)
    # the bench's log listener stops without draining its bus: the last tick's frames may be missing
    assert len(ref) == 400 and len(got) in (399, 400)
    worst = max(abs(a - b) for g, r in zip(got[:399], ref) for a, b in zip(g, r))
    assert worst <= SURFACE_LSB_RAD
    il_got, il_ref = interlock_states(bus.mcap_path), interlock_states(off.mcap_path)
    assert il_got == il_ref[:len(il_got)] and len(il_got) >= len(il_ref) - 1
    events = bus.summary["nodes"]["servo"]["interlock_events"]
    assert [e["reason"] for e in events] == ["ARMED", "ENGAGED"]
    for name, node in bus.summary["nodes"].items():
        assert node["rx"]["e2e_errors"] == 0, name
        assert node.get("send_errors", 0) == 0, name  # (none sent on a bus when routed in-process)
