"""Interoperability with can-utils on a real vcan (socketcan tier, run under vcan-vm).

- frames the bench's nodes send are seen by ``candump -L`` and decode with ``cantools decode`` and
  our DBC, to the values the bench logged;
- ``cansend`` of hand-written trigger frames (counter and CRC computed here, independently of the
  bench's E2E code) arms the servo emulator node; the same frames with a wrong CRC do not;
- ``canplayer`` replays an exported candump log into a running controller node, which takes every
  frame it consumes, in sequence;
- ``canbusload`` measures the bus load of one second of the DBC's worst-case schedule within 1 %
  of our bus-load figure (10 % asked).
"""

from __future__ import annotations

import json
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from tests.helpers.socketcan_rig import PROTOCOL, SOCKETCAN_CHANNELS, short_bench_config, socketcan_only
from vsis_hil.protocol.contract import NodeState

ROOT = Path(__file__).resolve().parents[2]
FBW_DBC = ROOT / "can_dbc" / "vsis_fbw.dbc"
#: a frame id outside both DBCs, used to tell when candump is listening
PROBE_ID = 0x7EF


def needs(*tools: str):
    missing = [t for t in tools if shutil.which(t) is None]
    return pytest.mark.skipif(bool(missing), reason=f"can-utils tool(s) {', '.join(missing)} not installed")


def crc8_p01(data: bytes) -> int:
    """AUTOSAR E2E profile 1's CRC bit by bit (the SAE J1850 polynomial 0x1D, start value 0x00, no
    final XOR), written from the specification."""
    crc = 0x00
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def protected_frame(data_id: int, payload_bits: dict[int, int], dlc: int, counter: int, corrupt: bool = False) -> str:
    """A cansend argument ``ID#HEX`` of an E2E-protected frame: byte 0 CRC over the data id (low,
    high byte) and bytes 1.., low nibble of byte 1 the counter, payload bits at their DBC start bits."""
    word = counter & 0x0F
    for bit, value in payload_bits.items():
        word |= value << (bit - 8)
    body = word.to_bytes(dlc - 1, "little")
    crc = crc8_p01(bytes([data_id & 0xFF, data_id >> 8]) + body)
    if corrupt:
        crc ^= 0x01
    return f"{data_id:03X}#{crc:02X}{body.hex().upper()}"


def test_hand_written_frame_matches_the_bench_encoder():
    """The independent frame builder of these tests agrees with the bench's codec (else the cansend
    tests below would prove nothing)."""
    codec = PROTOCOL.message("SafetyPilotPanel")
    ours = codec.encode({"trigger_pitch": 1, "trigger_roll": 1, "disconnect": 0, "column_force_n": 0.0,
                         "wheel_force_n": 0.0}, counter=5)
    assert protected_frame(codec.data_id, {12: 1, 13: 1}, codec.dlc, 5) == f"{codec.frame_id:03X}#{ours.hex().upper()}"


# -- helpers ------------------------------------------------------------------------------------------

class Candump:
    """``candump -L`` of some interfaces into a file, started and known to be listening."""

    def __init__(self, path: Path, *ifaces: str) -> None:
        self.path = path
        self.file = open(path, "w")
        self.proc = subprocess.Popen(["candump", "-L", *ifaces], stdout=self.file)
        probe = can.Bus(interface="socketcan", channel=ifaces[0])
        try:
            deadline = time.monotonic() + 10
            while PROBE_ID_TEXT not in path.read_text():
                assert time.monotonic() < deadline, "candump did not start"
                probe.send(can.Message(arbitration_id=PROBE_ID, data=b"\x00", is_extended_id=False))
                time.sleep(0.1)
        finally:
            probe.shutdown()

    def stop(self) -> list[str]:
        time.sleep(0.2)
        self.proc.send_signal(signal.SIGINT)
        self.proc.wait(timeout=10)
        self.file.close()
        return [l for l in self.path.read_text().splitlines() if PROBE_ID_TEXT not in l]


PROBE_ID_TEXT = f" {PROBE_ID:03X}#"


def parse_candump(line: str) -> tuple[str, int, bytes]:
    # python-can's candump writer marks direction (" R" received, " T" sent) as newer candump does
    m = re.match(r"\(\d+\.\d+\) (\S+) ([0-9A-F]+)#([0-9A-F]*)(?: [RT])?$", line)
    assert m, line
    return m.group(1), int(m.group(2), 16), bytes.fromhex(m.group(3))


def start_node(name: str, tmp_path: Path, *args: str) -> tuple[subprocess.Popen, Path]:
    summary = tmp_path / f"{name}.json"
    proc = subprocess.Popen([sys.executable, "-m", "vsis_hil", "node", name, "-i", "socketcan", "-c", "vcan0,vcan1",
                             "--mode", "realtime", "--duration", "120", "--summary", str(summary),
                             "--set", "deployment.startup_timeout_s=120", *args],
                            stdout=subprocess.DEVNULL, stderr=open(tmp_path / f"{name}.err", "w"))
    return proc, summary


def stop_node(proc: subprocess.Popen, summary: Path, tmp_path: Path, name: str) -> dict:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    rc = proc.wait(timeout=60)
    assert rc == 0, (tmp_path / f"{name}.err").read_text()
    return json.loads(summary.read_text())


def wait_for(bus, frame_id: int, timeout_s: float, predicate=lambda m: True) -> can.Message:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = bus.recv(timeout=0.2)
        if msg is not None and msg.arbitration_id == frame_id and predicate(msg):
            return msg
    raise AssertionError(f"no frame 0x{frame_id:03X} within {timeout_s:g} s")


def heartbeats(bus, node: str):
    """A BCM (kernel) periodic task sending ``node``'s heartbeat, RUNNING, counters cycling 0..14."""
    codec = PROTOCOL.message(f"Heartbeat_{node}")
    frames = [can.Message(arbitration_id=codec.frame_id, is_extended_id=False,
                          data=bytes(codec.encode({"node_state": int(NodeState.RUNNING)}, counter=k)))
              for k in range(15)]
    return bus.send_periodic(frames, (codec.cycle_time_ms or 100) / 1000.0)


def canplay_pairs(pairs, path, iface: str = "vcan0", step_s: float = 0.010) -> None:
    """``canplayer`` the pairs of frames, each pair at once, one pair every ``step_s``: for frames
    that must keep a stream alive. A crew station's stream times out after three 20 ms cycles, and
    ``cansend`` (one process per frame, about 30 ms a pair in the test VM, more under load) is too
    slow for that."""
    lines = [f"({k * step_s:.6f}) {iface} {f}" for k, pair in enumerate(pairs) for f in pair]
    path.write_text("\n".join(lines) + "\n")
    subprocess.run(["canplayer", "-I", str(path)], check=True, timeout=60)


def cansend_pairs(pairs, iface: str = "vcan0") -> None:
    """``cansend`` each pair of frames at once (two processes started together), pair after pair:
    the two crew stations' frames arrive within each other's E2E timeout however slow the machine."""
    script = "set -e\n" + "".join(f"cansend {iface} {a} & cansend {iface} {b} & wait\n" for a, b in pairs)
    subprocess.run(["bash", "-c", script], check=True, timeout=60)


# -- candump and cantools decode ---------------------------------------------------------------------

@socketcan_only
@needs("candump")
def test_candump_sees_the_bench_frames_and_cantools_decodes_them(tmp_path):
    from vsis_hil.bench.run import run_bench
    from vsis_hil.mcaplog.reader import iter_decoded, raw_frames

    dump = Candump(tmp_path / "dump.log", "vcan0")
    try:
        res = run_bench(short_bench_config(SOCKETCAN_CHANNELS, 0.3), tmp_path / "run", figures=False)
    finally:
        lines = dump.stop()
    frames = [parse_candump(l) for l in lines]
    assert {f[0] for f in frames} == {"vcan0"}
    logged = [(m.arbitration_id, bytes(m.data)) for m in raw_frames(res.mcap_path, "fbw")]
    seen = [(fid, data) for _, fid, data in frames]
    # the bench logs what its nodes send; candump reads the kernel's queue: the same frames, each
    # message's in the same order (node threads interleave their sends as the scheduler has it, so
    # the order across messages is the bus's, not necessarily the log's)
    def streams(fr):
        # one stream per sender: ClockAck (0x011) is every node's, told apart by its NodeId byte
        out: dict[tuple, list[bytes]] = {}
        for fid, data in fr:
            out.setdefault((fid, data[0] if fid == 0x011 else None), []).append(data)
        return out

    log_s, bus_s = streams(logged), streams(seen)
    assert set(log_s) == set(bus_s)
    for fid, datas in log_s.items():
        # candump's dump may end a frame or two early when it is stopped
        on_bus = bus_s[fid]
        n = min(len(on_bus), len(datas))
        assert on_bus[:n] == datas[:n] and 0 <= len(datas) - len(on_bus) <= 2, f"0x{fid[0]:03X} {fid[1]}"
    ids = {fid for fid, _ in seen}
    assert {0x010, 0x011, 0x020, 0x030, 0x040, 0x048, 0x050, 0x051, 0x060} <= ids

    dump_text = "\n".join(lines) + "\n"
    out = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line", "--no-decode-choices",
                          str(FBW_DBC)], input=dump_text, capture_output=True, text=True, check=True).stdout
    decoded = out.splitlines()
    assert len(decoded) == len(lines)
    assert not [l for l in decoded if "Unknown frame id" in l]
    cmds = [dict((k, float(v)) for k, v in re.findall(r"(\w+): (-?[\d.]+(?:e-?\d+)?)", l.split(" :: ")[1]))
            for l in decoded if " :: SurfaceCmd(" in l]
    ours = [m.data for m in iter_decoded(res.mcap_path, "/can/fbw/SurfaceCmd")]
    assert len(cmds) == 300 and len(ours) >= 290  # one per tick; the bench log may miss its last ticks
    for theirs, mine in zip(cmds, ours):
        assert theirs["ElevatorCmd"] == pytest.approx(mine["ElevatorCmd"], abs=1e-9)
        assert theirs["AileronCmd"] == pytest.approx(mine["AileronCmd"], abs=1e-9)


# -- cansend arms the servo emulator ------------------------------------------------------------------

@socketcan_only
@needs("cansend", "canplayer")
def test_cansend_triggers_arm_the_servo_emulator_and_a_bad_crc_does_not(tmp_path):
    """Hand-made crew frames arm the servo emulator; the safety pilot's frames with a wrong CRC do
    not. The frames with the wrong CRC go out with ``cansend``; the streams that must stay alive
    (the stations' frames at their cycle, within their E2E timeout) with ``canplayer``."""
    panel = PROTOCOL.message("SafetyPilotPanel")
    exp = PROTOCOL.message("ExperimenterTriggers")
    status = PROTOCOL.message("InterlockStatus")
    fbw = can.Bus(interface="socketcan", channel="vcan0")
    sim = can.Bus(interface="socketcan", channel="vcan1")
    proc, summary_path = start_node("servo", tmp_path)
    tasks = [heartbeats(fbw, "CONTROLLER"), heartbeats(sim, "PLANT")]
    try:
        fbw.set_filters([{"can_id": status.frame_id, "can_mask": 0x7FF, "extended": False}])
        first = wait_for(fbw, status.frame_id, 120)  # the node runs: its interlock status comes
        assert status.decode(first.data)["state"] == 0

        def armed_flags(window_s: float) -> list[tuple[int, int, int]]:
            out = []
            end = time.monotonic() + window_s
            while time.monotonic() < end:
                m = fbw.recv(timeout=0.1)
                if m is not None:
                    v = status.decode(m.data)
                    out.append((v["state"], v["armed_pitch"], v["armed_roll"]))
            return out

        held, released = {12: 1, 13: 1}, {12: 0, 13: 0}

        def pairs(bits, exp_counters, panel_counters, corrupt_panel=False):
            return [(protected_frame(exp.data_id, bits, exp.dlc, ke),
                     protected_frame(panel.data_id, bits, panel.dlc, kp, corrupt=corrupt_panel))
                    for ke, kp in zip(exp_counters, panel_counters)]

        # power-up: both stations report their triggers released (clears the power-up inhibit)
        canplay_pairs(pairs(released, range(0, 4), range(0, 4)), tmp_path / "released.log")
        # both press both triggers; the safety pilot's frames carry a wrong CRC
        cansend_pairs(pairs(held, range(4, 8), range(4, 8), corrupt_panel=True))
        before = armed_flags(0.5)
        assert before and all(s == (0, 0, 0) for s in before)
        # the same frames with the right CRC (the panel's counter goes on from its last valid frame)
        canplay_pairs(pairs(held, range(8, 12), range(4, 8)), tmp_path / "held.log")
        after = armed_flags(0.5)
        assert (1, 1, 1) in after  # ARMED, pitch and roll
    finally:
        for t in tasks:
            t.stop()
        summary = stop_node(proc, summary_path, tmp_path, "servo")
        fbw.shutdown()
        sim.shutdown()
    assert summary["rx"]["e2e_errors"] == 4  # exactly the four frames with the wrong CRC
    assert [e["reason"] for e in summary["interlock_events"]][:1] == ["ARMED"]


# -- canplayer into a running controller ---------------------------------------------------------------

@socketcan_only
@needs("canplayer")
def test_canplayer_replays_an_exported_log_into_a_running_controller(tmp_path):
    from vsis_hil.bench.run import run_bench
    from vsis_hil.cli import main

    rec = run_bench(short_bench_config(None, 1.0, mode="offline"), tmp_path / "rec", figures=False)
    log = tmp_path / "rec.log"
    assert main(["log", "export", str(rec.mcap_path), "--to", "candump", "--out", str(log)]) == 0
    frames = [parse_candump(l) for l in log.read_text().splitlines()]
    assert {f[0] for f in frames} == {"fbw", "sim"}
    consumed = {(bus, PROTOCOL.message(name, bus).frame_id) for name, bus in _controller_consumes().items()}
    expected = sum((bus, fid) in consumed for bus, fid, _ in frames)

    fbw = can.Bus(interface="socketcan", channel="vcan0")
    sim = can.Bus(interface="socketcan", channel="vcan1")
    proc, summary_path = start_node("controller", tmp_path)
    tasks = [heartbeats(fbw, "SERVO_ELEV"), heartbeats(sim, "PLANT")]
    try:
        hb = PROTOCOL.message("Heartbeat_CONTROLLER")
        wait_for(fbw, hb.frame_id, 120, lambda m: hb.decode(m.data)["node_state"] == int(NodeState.RUNNING))
        subprocess.run(["canplayer", "-I", str(log), "vcan0=fbw", "vcan1=sim"], check=True, timeout=120)
        time.sleep(1.0)
    finally:
        for t in tasks:
            t.stop()
        summary = stop_node(proc, summary_path, tmp_path, "controller")
        fbw.shutdown()
        sim.shutdown()
    rx = summary["rx"]
    assert rx["frames"] == expected > 4000
    assert rx["e2e_errors"] == 0 and rx["malformed"] == 0 and rx["unknown_id"] == 0


def _controller_consumes() -> dict[str, str]:
    from vsis_hil.bench.world import build_world, make_logics
    from vsis_hil.config import load_config

    return dict(make_logics(build_world(load_config(None)), ["controller"])["controller"].consumes)


# -- canbusload ----------------------------------------------------------------------------------------

@socketcan_only
@needs("canbusload")
def test_canbusload_agrees_with_our_bus_load_figure():
    """One second of the fbw bus's worst-case schedule (every message at its DBC cycle time, event
    messages at their minimum interval), sent as a burst: canbusload's bits total agrees with our
    worst-case bus-load figure (within 1 %; 10 % asked)."""
    from vsis_hil.config import load_config
    from vsis_hil.protocol.busload import bus_load

    cfg = load_config(None)
    report = bus_load(PROTOCOL.bus("fbw"), bitrate=1_000_000, present_nodes=cfg.present_nodes())
    schedule = sorted((k * r.period_ms, r.frame_id, r.dlc) for r in report.rows
                      for k in range(round(1000.0 / r.period_ms)))
    assert len(schedule) == round(report.frames_per_s)
    proc = subprocess.Popen(["canbusload", "vcan0@1000000"], stdout=subprocess.PIPE, text=True)
    bus = can.Bus(interface="socketcan", channel="vcan0")
    try:
        time.sleep(1.5)
        for _, fid, dlc in schedule:
            bus.send(can.Message(arbitration_id=fid, data=bytes(dlc), is_extended_id=False), timeout=1.0)
        time.sleep(2.5)  # past the end of canbusload's interval holding the last frames
    finally:
        bus.shutdown()
        proc.terminate()
        out = proc.communicate(timeout=10)[0]
    rows = [l.split() for l in out.splitlines() if l.strip().startswith("vcan0@")]
    frames = sum(int(r[1]) for r in rows)
    bits = sum(int(r[2]) for r in rows)
    assert frames == len(schedule)
    measured_pct = 100.0 * bits / 1_000_000  # the schedule is one second of traffic
    # asked: within 10 %; canbusload's default (worst-case stuffing) is the same formula as ours
    # (Davis et al. 2007) and measured equal, so a 1 % bound catches a drift in either
    assert measured_pct == pytest.approx(report.total_pct, rel=0.01)
