"""Start-up, shutdown and failure of bench runs: missing peers, Ctrl-C, real-time mode, processes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
from mcap.reader import make_reader

from tests.helpers.tiers import MULTICAST_OK, MULTICAST_WHY
from vsis_hil.bench.run import run_bench
from vsis_hil.config import load_config
from vsis_hil.errors import NodeError
from vsis_hil.mcaplog.reader import McapLog, iter_decoded
from vsis_hil.schema import merge

SHORT = {"scenario": {"duration_s": 2.0, "task": {"start_s": 1.0},
                      "engage": {"sp_triggers_s": 0.2, "exp_triggers_s": 0.3, "hands_off_s": 0.5, "hands_on_s": 0.7}}}


def test_missing_node_is_a_clear_error(tmp_path):
    cfg = load_config(overrides=merge(SHORT, {"deployment": {"external": ["plant"], "startup_timeout_s": 1.0}}))
    with pytest.raises(NodeError, match=r"no heartbeat from PLANT within 1 s"):
        run_bench(cfg, tmp_path, figures=False)
    # the log is still a finished, readable file
    assert McapLog(tmp_path / "run.mcap").complete


@pytest.mark.realtime
@pytest.mark.parametrize("placement", ["executive", "threads"])
def test_realtime_run_measures_its_loops(tmp_path, placement):
    cfg = load_config(overrides=merge(SHORT, {"deployment": {"mode": "realtime", "placement": placement}}))
    res = run_bench(cfg, tmp_path, figures=False)
    rt = res.summary["realtime"]
    assert set(rt) == {"panel", "experimenter", "stick", "controller", "servo", "plant"}
    for node, t in rt.items():
        assert t["loops"] > 500 and 0.0 <= t["deadline_miss_rate"] <= 1.0, node
        assert t["jitter_p99_us"] >= t["jitter_mean_us"] >= 0.0
    # on a loaded machine one thread per node can miss so many ticks that the interlock drops the
    # mode and the controller goes quiet; the controller still sent commands every loop it ran
    frames = sum(1 for _ in iter_decoded(res.mcap_path, "/can/fbw/SurfaceCmd"))
    sent = rt["controller"]["loops"] - res.summary["nodes"]["controller"]["fail_silent_ticks"]
    assert frames >= 0.9 * sent > 0


@pytest.mark.slow  # a 60 s bench in a fresh interpreter, interrupted once it has logged frames
def test_interrupt_finishes_the_log(tmp_path):
    out = tmp_path / "run"
    # Ctrl-C's default action in the bench, also when this test runs with SIGINT ignored (a
    # background job of a non-interactive shell passes that on, and Python then installs no handler)
    proc = subprocess.Popen([sys.executable, "-m", "vsis_hil", "bench", "--duration", "60", "--out", str(out),
                             "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        # no wall-clock deadline: on a loaded machine the run only gets slower; it interrupts a
        # run that has logged frames, and a run that ended first (60 s simulated) fails the test
        while not (out / "run.mcap").exists() or (out / "run.mcap").stat().st_size < 50_000:
            assert proc.poll() is None, proc.stderr.read().decode()
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=600)  # a hang guard, not a timing check
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, err.decode()
    log = McapLog(out / "run.mcap")
    assert log.complete and not log.truncated
    with open(out / "run.mcap", "rb") as f:
        assert sum(1 for _ in make_reader(f).iter_messages(topics=["/can/fbw/SurfaceCmd"])) > 100


@pytest.mark.multicast
@pytest.mark.skipif(not MULTICAST_OK, reason=MULTICAST_WHY)
def test_processes_over_multicast_match_offline(tmp_path):
    buses = {"fbw": {"interface": "udp_multicast", "channel": "239.74.163.1", "kwargs": {"port": 43501}},
             "sim": {"interface": "udp_multicast", "channel": "239.74.163.2", "kwargs": {"port": 43502}}}
    ls = run_bench(load_config(overrides=merge(SHORT, {"buses": buses, "deployment": {
        "mode": "lockstep", "placement": "processes"}})), tmp_path / "mc", figures=False)
    off = run_bench(load_config(overrides=merge(SHORT, {"deployment": {"mode": "offline"}})), tmp_path / "off",
                    figures=False)
    a = [tuple(m.data.values()) for m in iter_decoded(ls.mcap_path, "/can/fbw/SurfaceCmd")]
    b = [tuple(m.data.values()) for m in iter_decoded(off.mcap_path, "/can/fbw/SurfaceCmd")]
    assert len(a) == len(b) == 2000 and a == b
    assert set(ls.summary["nodes"]) == {"panel", "experimenter", "stick", "controller", "servo", "plant"}


@pytest.mark.multicast
@pytest.mark.skipif(not MULTICAST_OK, reason=MULTICAST_WHY)
def test_killed_node_process_is_named(tmp_path):
    buses = {"fbw": {"interface": "udp_multicast", "channel": "239.74.163.3", "kwargs": {"port": 43503}},
             "sim": {"interface": "udp_multicast", "channel": "239.74.163.4", "kwargs": {"port": 43504}}}
    cfg = load_config(overrides=merge(SHORT, {"buses": buses, "scenario": {"duration_s": 30.0},
                                              "deployment": {"mode": "lockstep", "placement": "processes",
                                                             "tick_timeout_s": 3.0}}))
    import threading

    def killer():
        deadline = time.monotonic() + 90  # six node processes start within the 60 s start-up timeout
        while time.monotonic() < deadline:
            out = subprocess.run(["pgrep", "-f", f"vsis_hil node servo --config {tmp_path}"], capture_output=True, text=True).stdout.split()
            if out and (tmp_path / "nodes" / "servo.mcap").exists():
                time.sleep(1.0)
                os.kill(int(out[0]), signal.SIGKILL)
                return
            time.sleep(0.1)

    t = threading.Thread(target=killer)
    t.start()
    try:
        with pytest.raises(NodeError, match=r"servo \(exit -9"):
            run_bench(cfg, tmp_path, figures=False)
    finally:
        t.join()


@pytest.mark.multicast
@pytest.mark.skipif(not MULTICAST_OK, reason=MULTICAST_WHY)
def test_a_dead_node_ends_a_realtime_processes_run_at_once(tmp_path):
    """Real time, one process per node: a node killed mid-run ends the run within a few seconds,
    named, instead of the others running on to the scenario's end."""
    buses = {"fbw": {"interface": "udp_multicast", "channel": "239.74.163.5", "kwargs": {"port": 43505}},
             "sim": {"interface": "udp_multicast", "channel": "239.74.163.6", "kwargs": {"port": 43506}}}
    cfg = load_config(overrides=merge(SHORT, {"buses": buses, "scenario": {"duration_s": 40.0},
                                              "deployment": {"mode": "realtime", "placement": "processes"}}))
    import threading

    killed = []

    def killer():
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            out = subprocess.run(["pgrep", "-f", f"vsis_hil node stick --config {tmp_path}"], capture_output=True,
                                 text=True).stdout.split()
            if out and (tmp_path / "nodes" / "stick.mcap").exists():
                time.sleep(2.0)
                os.kill(int(out[0]), signal.SIGKILL)
                killed.append(time.monotonic())
                return
            time.sleep(0.1)

    t = threading.Thread(target=killer)
    t.start()
    try:
        with pytest.raises(NodeError, match=r"stick \(exit -9"):
            run_bench(cfg, tmp_path, figures=False)
        ended = time.monotonic()
    finally:
        t.join()
    assert killed and ended - killed[0] < 10.0, "the run went on after the node died"


@pytest.mark.multicast
@pytest.mark.skipif(not MULTICAST_OK, reason=MULTICAST_WHY)
def test_a_killed_bench_leaves_no_node_process_behind(tmp_path):
    """SIGKILL of the bench (no chance to clean up): its node processes stop within seconds (each
    watches that the bench is still its parent), rather than commanding on unlogged."""
    cfg = tmp_path / "cfg.yaml"
    import yaml

    cfg.write_text(yaml.safe_dump({"buses": {
        "fbw": {"interface": "udp_multicast", "channel": "239.74.163.7", "kwargs": {"port": 43507}},
        "sim": {"interface": "udp_multicast", "channel": "239.74.163.8", "kwargs": {"port": 43508}}},
        "deployment": {"mode": "realtime", "placement": "processes"}}))
    out = tmp_path / "run"
    bench = subprocess.Popen([sys.executable, "-m", "vsis_hil", "bench", "--config", str(cfg), "--duration", "60",
                              "--out", str(out), "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def nodes():
        return subprocess.run(["pgrep", "-f", f"vsis_hil node .* --config {out}"], capture_output=True,
                              text=True).stdout.split()
    try:
        deadline = time.monotonic() + 90
        while len(nodes()) < 6 or not (out / "nodes" / "controller.mcap").exists():
            assert bench.poll() is None and time.monotonic() < deadline, "the bench did not start its nodes"
            time.sleep(0.2)
        time.sleep(1.0)
        bench.kill()
        bench.wait()
        # each node notices within 0.2 s and then finishes its log (at most 5 s, by its alarm)
        deadline = time.monotonic() + 30.0
        while nodes() and time.monotonic() < deadline:
            time.sleep(0.1)
        left = {pid: _proc_state(pid) for pid in nodes()}
        assert not left, f"node processes outlived the bench: {left}"
        # and each left a finished log
        for name in ("controller", "servo", "plant"):
            assert McapLog(out / "nodes" / f"{name}.mcap").complete, name
    finally:
        if bench.poll() is None:
            bench.kill()
        for pid in nodes():
            os.kill(int(pid), signal.SIGKILL)


@pytest.mark.multicast
@pytest.mark.realtime
@pytest.mark.skipif(not MULTICAST_OK, reason=MULTICAST_WHY)
def test_a_killed_bench_stops_commanding_and_the_servo_box_declutches(tmp_path):
    """The servos as a box of their own (``deployment.external: [servo]``, a ``vsis-hil node servo``
    the bench did not start) engaged by the bench; the bench is SIGKILLed. Its node processes stop
    at once (the kernel's parent-death signal, the parent watch behind it), so the controller's
    commands stop within a second, and the servo box declutches by its own watchdogs (stale
    commands, lost heartbeat, a crew stream timed out), not by anything the dead bench sent.
    Real time, seven processes of 1 kHz loops: on a host busy with other work the crew's streams
    time out and the bench never holds an engagement (marked realtime: run with nothing else)."""
    import can
    import json
    import yaml

    from servo_emulator.interlock import Reason, State
    from vsis_hil.protocol import load_protocol

    proto = load_protocol()
    il, cmd = proto.message("InterlockStatus"), proto.message("SurfaceCmd")
    buses = {"fbw": {"interface": "udp_multicast", "channel": "239.74.163.9", "kwargs": {"port": 43509}},
             "sim": {"interface": "udp_multicast", "channel": "239.74.163.10", "kwargs": {"port": 43510}}}
    cfg = tmp_path / "cfg.yaml"
    # six Python 1 kHz loops under the normal scheduler on a shared host miss ticks: the relaxed command
    # timeout of the real-time verification keeps the engagement from latching COMMAND_STALE on its own
    cfg.write_text(yaml.safe_dump({"buses": buses, "interlock": {"cmd_timeout_ticks": 25},
                                   "deployment": {"mode": "realtime", "placement": "processes",
                                                  "external": ["servo"]}}))
    out = tmp_path / "run"
    box = subprocess.Popen([sys.executable, "-m", "vsis_hil", "node", "servo", "--config", str(cfg), "--duration", "300",
                            "--summary", str(tmp_path / "servo.json")], stdout=subprocess.DEVNULL,
                           stderr=open(tmp_path / "servo.err", "wb"))
    listener = can.Bus(interface="udp_multicast", channel="239.74.163.9", port=43509)
    bench = None

    def nodes():
        return subprocess.run(["pgrep", "-f", f"vsis_hil node .* --config {out}"], capture_output=True,
                              text=True).stdout.split()
    try:
        bench = subprocess.Popen([sys.executable, "-m", "vsis_hil", "bench", "--config", str(cfg), "--duration", "60",
                                  "--out", str(out), "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 150
        state, seen = None, []
        while state != State.ACTIVE:
            assert time.monotonic() < deadline and bench.poll() is None and box.poll() is None, \
                f"never engaged (bench {bench.poll()}, box {box.poll()}, states seen {seen[-8:]})"
            msg = listener.recv(0.1)
            if msg is not None and msg.arbitration_id == il.frame_id:
                state = il.decode(msg.data)["state"]
                if not seen or seen[-1] != state:
                    seen.append(state)
        time.sleep(0.5)
        bench.kill()
        t_kill = time.monotonic()
        bench.wait()
        last_cmd, drop = t_kill, None
        while time.monotonic() < t_kill + 5.0:
            msg = listener.recv(0.05)
            if msg is None:
                continue
            if msg.arbitration_id == cmd.frame_id:
                last_cmd = time.monotonic()
            elif msg.arbitration_id == il.frame_id and drop is None:
                v = il.decode(msg.data)
                if v["state"] != State.ACTIVE:
                    drop = (time.monotonic(), Reason(int(v["reason"])), State(int(v["state"])))
        assert last_cmd - t_kill < 1.0, f"commands went on {last_cmd - t_kill:.1f} s after the bench died"
        assert drop is not None, "the servo box stayed ACTIVE"
        watchdogs = {Reason.COMMAND_STALE, Reason.CONTROLLER_HEARTBEAT_LOST, Reason.SP_PANEL_LOST,
                     Reason.EXP_STATION_LOST}
        assert drop[1] in watchdogs and drop[0] - t_kill < 1.5, drop
        deadline = time.monotonic() + 30.0
        while nodes() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not {pid: _proc_state(pid) for pid in nodes()}, "node processes outlived the bench"
    finally:
        listener.shutdown()
        if bench is not None and bench.poll() is None:
            bench.kill()
        for pid in nodes():
            os.kill(int(pid), signal.SIGKILL)
        box.terminate()
        box.wait(timeout=15)
    events = json.loads((tmp_path / "servo.json").read_text())["interlock_events"]
    assert events[-1]["reason"] == drop[1].name and events[-1]["from"] == "ACTIVE", events[-3:]


def _proc_state(pid: str) -> str:
    """A process's command line and scheduler state, for a failure message."""
    try:
        cmd = open(f"/proc/{pid}/cmdline", "rb").read().replace(b"\0", b" ").decode(errors="replace")
        state = next((ln for ln in open(f"/proc/{pid}/status") if ln.startswith("State:")), "").strip()
        return f"{cmd.strip()} [{state}]"
    except OSError:
        return "gone"


def test_controller_fails_silent_when_its_sensors_stop(tmp_path):
    """The plant stops sending mid-run: the controller sends no more commands and the servo
    interlock declutches on the stale command (COMMAND_STALE)."""
    from vsis_hil.bench.world import build_world, make_logics
    from vsis_hil.nodes.offline import OfflineRouter

    cfg = load_config(overrides=merge(SHORT, {"scenario": {"duration_s": 3.0}}))
    world = build_world(cfg)
    logics = make_logics(world)
    plant = logics["plant"]
    original = plant.step
    plant.step = lambda tick, inbox: original(tick, inbox) if tick < 1500 else {}
    router = OfflineRouter(world.protocol, list(logics.values()))
    router.run(3000)
    summary = router.finish()
    assert 1400 <= summary["controller"]["fail_silent_ticks"] <= 1500
    reasons = [e["reason"] for e in summary["servo"]["interlock_events"]]
    assert reasons == ["ARMED", "ENGAGED", "COMMAND_STALE"]
    stale = summary["servo"]["interlock_events"][-1]["tick"]
    assert 1500 < stale < 1515  # sensor timeout (3 ms) + one tick per link + command timeout (3 ticks)


@pytest.mark.parametrize("placement", ["executive", "threads"])
def test_lockstep_heartbeats_run_on_from_start_up_and_the_clock_beats(tmp_path, placement):
    """A receiver that E2E-checks every heartbeat of a lock-step run from its start-up on counts no
    error: the alive counters run on from the WAITING heartbeats into the run (they used to restart
    at tick 0, which a receiver counts as REPEATED), and the clock sends its own heartbeat on its
    DBC cycle (declared and never sent before)."""
    from vsis_hil.mcaplog.schemas import RAW_FRAME_SCHEMA_NAME
    from vsis_hil.protocol.dbc import load_protocol
    from vsis_hil.protocol.e2e import E2EChecker
    from vsis_hil.protocol.contract import NodeState

    res = run_bench(load_config(overrides=merge(SHORT, {"scenario": {"duration_s": 1.0},
                                                        "deployment": {"mode": "lockstep", "placement": placement}})),
                    tmp_path, figures=False)
    protocol = load_protocol()
    frames: dict[str, list[bytes]] = {}
    for m in McapLog(res.mcap_path).messages("/can/"):
        if m.schema_name != RAW_FRAME_SCHEMA_NAME:
            continue
        bus = m.topic.split("/")[2]
        codec = protocol.bus(bus).by_id.get(m.data["id"])
        if codec is not None and codec.name.startswith("Heartbeat_"):
            frames.setdefault(codec.name, []).append(bytes.fromhex(m.data["data"]))
    if placement == "executive":  # every node stepped in this process: no clock, no start-up wait
        assert {"Heartbeat_CONTROLLER", "Heartbeat_PLANT"} <= set(frames) and "Heartbeat_CLOCK" not in frames
    else:
        assert {"Heartbeat_CONTROLLER", "Heartbeat_PLANT", "Heartbeat_CLOCK"} <= set(frames), sorted(frames)
    for name, datas in frames.items():
        chk = E2EChecker(protocol.message(name).data_id, timeout_s=float("inf"), clock=lambda: 0.0)
        outcomes = [chk.check(d).name for d in datas]
        assert set(outcomes) == {"OK"}, (name, outcomes)
    if placement == "executive":
        return
    states = [protocol.message("Heartbeat_CLOCK").decode(d)["node_state"] for d in frames["Heartbeat_CLOCK"]]
    running = [s for s in states if s == NodeState.RUNNING]
    assert len(running) == 10 and states[0] == NodeState.WAITING, states  # 1 s at 100 ms
