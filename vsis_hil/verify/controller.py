"""A controller process for the killed-controller scenario (FI-08), and the pipe gateway it needs.

Two kinds of process:

``standin``
    :mod:`vsis_hil.verify.standin`: ``SurfaceCmd`` every 1 ms and ``Heartbeat_CONTROLLER`` every
    100 ms, properly protected, with the tester's present command values. On a cross-process
    interface it opens the bus itself; on an in-process one (``virtual``, ``vsis_local``) it writes
    its frames to a pipe and a gateway thread here puts them on the bus with its own bus object,
    so the frames stop the instant the process dies, as on a real bus.
``node``
    the bench's own ``vsis-hil node controller`` in real time (cross-process interfaces only),
    from a generated configuration that puts it on the tester's channels.

:meth:`ControllerProcess.kill` sends SIGKILL and returns the tester time of the kill.
"""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

from vsis_hil.errors import NodeError
from vsis_hil.verify.targets import IN_PROCESS_INTERFACES

__all__ = ["ControllerProcess", "write_bench_config"]


def write_bench_config(path: Path, bus_kwargs: dict, **sections) -> Path:
    """A bench configuration YAML that puts a ``vsis-hil node`` on the buses given as python-can
    keyword arguments (real time), with further top-level ``sections`` (e.g. ``interlock``)."""
    import yaml

    buses = {}
    for b, kw in bus_kwargs.items():
        kw = dict(kw)
        entry = {"interface": kw.pop("interface", None), "channel": kw.pop("channel", None)}
        kw.pop("receive_own_messages", None)
        if kw:
            entry["kwargs"] = kw
        buses[b] = entry
    doc = {"buses": buses, "deployment": {"mode": "realtime"}, **sections}
    Path(path).write_text(yaml.safe_dump(doc))
    return Path(path)


class ControllerProcess:
    """A controller in a child process, on the tester's ``fbw`` bus.

    Parameters
    ----------
    tester : the :class:`~vsis_hil.verify.tester.BusTester` (its protocol, stimulus, bus kwargs).
    kind : "standin" or "node".
    """

    def __init__(self, tester, kind: str = "standin") -> None:
        if kind not in ("standin", "node"):
            raise ValueError(f"kind: expected 'standin' or 'node', got {kind!r}")
        if tester.bus_kwargs is None:
            raise NodeError("a controller process needs the buses' python-can arguments")
        self.tester = tester
        self.kind = "vsis-hil node controller" if kind == "node" else "stand-in controller"
        self._kind = kind
        self.kwargs = tester.bus_kwargs
        self.in_process = self.kwargs["fbw"].get("interface") in IN_PROCESS_INTERFACES
        if kind == "node" and self.in_process:
            raise NodeError("vsis-hil node controller needs a cross-process interface (socketcan, udp_multicast)")
        self.proc: subprocess.Popen | None = None
        self._gateway: threading.Thread | None = None
        self._bus = None
        self._tmp: tempfile.TemporaryDirectory | None = None
        self.forwarded = 0

    @classmethod
    def for_tester(cls, tester, verify=None) -> "ControllerProcess":
        return cls(tester, getattr(verify, "controller_kind", "standin"))

    def _frames(self) -> list[dict]:
        proto = self.tester.protocol
        s = self.tester.stim
        cmd = proto.message("SurfaceCmd")
        hb = proto.message("Heartbeat_CONTROLLER")
        from vsis_hil.protocol.contract import NodeState

        cmd_data = cmd.encode({"de_cmd_rad": s.de_cmd_rad, "da_cmd_rad": s.da_cmd_rad, "dr_cmd_rad": s.dr_cmd_rad}, 0)
        hb_data = hb.encode({"node_state": int(NodeState.RUNNING)}, 0)
        return [{"id": cmd.frame_id, "data_id": cmd.data_id, "payload": bytes(cmd_data).hex(), "period_ms": 1},
                {"id": hb.frame_id, "data_id": hb.data_id, "payload": bytes(hb_data).hex(),
                 "period_ms": hb.cycle_time_ms or 100}]

    def command(self) -> list[str]:
        if self._kind == "node":
            return [sys.executable, "-m", "vsis_hil", "node", "controller", "--mode", "realtime",
                    "--config", str(self._config_file())]
        cmd = [sys.executable, "-m", "vsis_hil.verify.standin", "--frames", json.dumps(self._frames())]
        if self.in_process:
            return cmd + ["--stdout"]
        return cmd + ["--bus-json", json.dumps(self.kwargs["fbw"])]

    def _config_file(self) -> Path:
        self._tmp = tempfile.TemporaryDirectory(prefix="vsis-verify-")
        return write_bench_config(Path(self._tmp.name) / "controller.yaml", self.kwargs)

    def start(self) -> None:
        stdout = subprocess.PIPE if (self.in_process and self._kind == "standin") else subprocess.DEVNULL
        self.proc = subprocess.Popen(self.command(), stdout=stdout, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"})
        if stdout is subprocess.PIPE:
            import can

            self._bus = can.Bus(**self.kwargs["fbw"])
            self._gateway = threading.Thread(target=self._forward, name="verify-controller-gateway", daemon=True)
            self._gateway.start()

    def _forward(self) -> None:
        import can

        pipe = self.proc.stdout
        while True:
            head = pipe.read(3)
            if len(head) < 3:
                return
            fid, n = struct.unpack("<HB", head)
            data = pipe.read(n)
            if len(data) < n:
                return
            self._bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
            self.forwarded += 1

    def kill(self) -> float:
        """SIGKILL the process; returns the tester time just before the signal."""
        if self.proc is None or self.proc.poll() is not None:
            raise NodeError(f"{self.kind} is not running")
        t = self.tester.now_ms()
        os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait(timeout=5.0)
        return t

    def close(self) -> None:
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.kill()
            self.proc.wait(timeout=5.0)
            if self.proc.stdout is not None:
                self.proc.stdout.close()
            if self.proc.stderr is not None:
                self.proc.stderr.close()
        if self._gateway is not None:
            self._gateway.join(timeout=5.0)
            self._gateway = None
        if self._bus is not None:
            self._bus.shutdown()
            self._bus = None
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None
