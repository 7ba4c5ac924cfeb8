"""What the verification runs against: the servo emulator (thread or process) or an external box.

A target has a name, a start/stop life cycle and optional capabilities the suite uses where a
requirement cannot be driven from the bus alone:

``power_cycle``
    restart the servos (IL-03: triggers already held at power-up);
``servo_fault``
    raise and clear a servo's built-in-test fault (IL-12). On the emulator this sets
    ``AxisInputs.fault_inject``, the bench's fault-injection input; a real servo box needs its own
    means (a test connector), so an external target has neither capability and the suite reports
    those checks as skipped, with the reason.

:class:`EmulatorThread` runs :class:`vsis_hil.nodes.servo.ServoNode` under
:class:`vsis_hil.runtime.busrunner.BusRunner` in this process, on its own bus objects of the same
channels (the in-process interfaces ``virtual`` and ``vsis_local`` need that). :class:`EmulatorProcess`
runs the same node in a child process (``python -m vsis_hil.verify.emulator``), for cross-process
interfaces (SocketCAN, UDP multicast); its fault port is the child's stdin. Both read their buses
through :class:`~vsis_hil.verify.buswrap.ReadFilteredBus` (see there why).
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from typing import Mapping

from servo_emulator.interlock import INTERLOCK, Interlock
from servo_emulator.model import I_FAULT
from servo_emulator.params import InterlockParams, ServoParams
from vsis_hil.errors import NodeError

__all__ = ["Target", "ExternalTarget", "EmulatorThread", "EmulatorProcess", "FaultableServoNode",
           "IN_PROCESS_INTERFACES", "emulator_target"]

#: python-can interfaces whose buses exist only inside one process
IN_PROCESS_INTERFACES = ("virtual", "vsis_local")


class Target:
    """Base: a target that needs no starting (whatever answers on the bus)."""

    name = "external"
    capabilities: frozenset[str] = frozenset()

    def start(self) -> None:
        """Start the target (no-op for an external one)."""

    def stop(self) -> dict:
        """Stop the target; returns its summary (empty for an external one)."""
        return {}

    def restart(self) -> None:
        raise NodeError(f"target {self.name}: no power control")

    def set_servo_fault(self, axis: str, on: bool) -> None:
        raise NodeError(f"target {self.name}: no servo-fault injection")

    def alive(self) -> bool:
        return True

    def describe(self) -> str:
        return self.name


class ExternalTarget(Target):
    """Whatever answers on the bus: a real servo box, an FBW computer, or a node started elsewhere."""


class _FaultBank:
    """A :class:`~servo_emulator.bank.ServoBank` whose axes can be given a built-in-test fault."""

    def __init__(self, bank, faults: Mapping[str, bool]) -> None:
        self._bank = bank
        self._faults = faults

    def step(self, inputs):
        if any(self._faults.values()):
            inputs = {a: (i._replace(fault_inject=True) if self._faults.get(a) else i) for a, i in inputs.items()}
        return self._bank.step(inputs)

    def step_arrays(self) -> None:
        # the node's fast path: the fault port sets the input row's fault flag the node cleared
        for k, name in enumerate(self._bank.names):
            if self._faults.get(name):
                self._bank.inputs[k, I_FAULT] = 1.0
        self._bank.step_arrays()

    def __getattr__(self, name):
        return getattr(self._bank, name)


class FaultableServoNode:
    """Factory of :class:`~vsis_hil.nodes.servo.ServoNode` instances with a fault port.

    The node is the shipped one; only its servo bank is wrapped so that ``faults[axis] = True``
    raises that axis's built-in-test fault (``AxisInputs.fault_inject``) from the next tick on.
    """

    def __init__(self, servo: ServoParams, interlock: InterlockParams, *, interlock_logic: Interlock = INTERLOCK,
                 trim_rad: Mapping[str, float] | None = None, receiver_mutant: str | None = None) -> None:
        self.servo = servo
        self.interlock = interlock
        self.interlock_logic = interlock_logic
        #: a broken receive path (vsis_hil.verify.receiver_mutants.RECEIVER_MUTANTS) applied to every node built
        self.receiver_mutant = receiver_mutant
        self.trim_rad = dict(trim_rad or {"elevator": 0.0, "aileron": 0.0, "rudder": 0.0})
        self.faults: dict[str, bool] = {}

    def build(self):
        from vsis_hil.nodes.servo import ServoNode

        faults = self.faults
        broken = None
        if self.receiver_mutant:
            from vsis_hil.verify.receiver_mutants import RECEIVER_MUTANTS

            broken = RECEIVER_MUTANTS[self.receiver_mutant]()

        class _Node(ServoNode):
            def init(self, ctx) -> None:
                super().init(ctx)
                self.bank = _FaultBank(self.bank, faults)
                if broken is not None:
                    broken.apply(self)

        return _Node(self.servo, self.interlock, trim_rad=self.trim_rad, interlock_logic=self.interlock_logic)


class EmulatorThread(Target):
    """The servo emulator node in a thread of this process.

    Parameters
    ----------
    protocol : the compiled DBC.
    bus_kwargs : python-can keyword arguments per bus name (``fbw``, ``sim``); the emulator opens
        its own bus objects with them.
    mode : "realtime" or "lockstep".
    """

    name = "emulator (thread)"
    capabilities = frozenset({"power_cycle", "servo_fault"})

    def __init__(self, protocol, bus_kwargs: Mapping[str, Mapping], *, mode: str = "realtime",
                 servo: ServoParams | None = None, interlock: InterlockParams | None = None,
                 interlock_logic: Interlock = INTERLOCK, startup_timeout_s: float = 20.0,
                 realtime=None, receiver_mutant: str | None = None, secoc=None) -> None:
        self.protocol = protocol
        #: the key and messages the emulator verifies (a SecOC), or None
        self.secoc = secoc
        #: real time: the emulator's loop thread under these RealtimeSettings (SCHED_FIFO, spin)
        self.realtime = realtime
        self.bus_kwargs = {b: dict(kw) for b, kw in bus_kwargs.items()}
        self.mode = mode
        self.factory = FaultableServoNode(servo or ServoParams(), interlock or InterlockParams(),
                                          interlock_logic=interlock_logic, receiver_mutant=receiver_mutant)
        self.startup_timeout_s = startup_timeout_s
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._buses: list = []
        self._error: BaseException | None = None
        self.runner = None
        self.summaries: list[dict] = []

    def describe(self) -> str:
        logic = self.factory.interlock_logic
        broken = self.factory.receiver_mutant
        return f"servo emulator (thread), interlock {logic.name}" + (f", receive path {broken}" if broken else "")

    def start(self) -> None:
        import can

        from vsis_hil.runtime.busrunner import BusRunner
        from vsis_hil.verify.buswrap import ReadFilteredBus

        if self._thread is not None:
            return
        self._stop = threading.Event()
        self._error = None
        buses = {}
        try:
            for b, kw in self.bus_kwargs.items():
                buses[b] = ReadFilteredBus(can.Bus(**kw))
                self._buses.append(buses[b])
        except (can.CanError, OSError, ValueError) as err:
            self._close_buses()
            raise NodeError(f"emulator: cannot open its buses: {err}") from err
        self.runner = BusRunner(self.factory.build(), self.protocol, buses, mode=self.mode, stop=self._stop,
                                startup_timeout_s=self.startup_timeout_s,
                                realtime=self.realtime if self.mode == "realtime" else None,
                                realtime_process_wide=False, secoc=self.secoc)

        def run():
            try:
                self.runner.run()
            except BaseException as err:  # reported by stop() and alive()
                self._error = err

        self._thread = threading.Thread(target=run, name="verify-emulator", daemon=True)
        self._thread.start()

    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def stop(self) -> dict:
        if self._thread is None:
            return {}
        self._stop.set()
        self._thread.join(timeout=5.0)
        hung = self._thread.is_alive()
        self._thread = None
        self._close_buses()
        if hung:
            raise NodeError("emulator thread did not stop within 5 s")
        summary = dict(self.runner.summary) if self.runner is not None else {}
        self.summaries.append(summary)
        if self._error is not None and not isinstance(self._error, NodeError):
            raise NodeError(f"emulator failed: {self._error!r}") from self._error
        return summary

    def restart(self) -> None:
        self.stop()
        self.start()

    def set_servo_fault(self, axis: str, on: bool) -> None:
        self.factory.faults[axis] = bool(on)

    def _close_buses(self) -> None:
        for bus in self._buses:
            bus.shutdown()
        self._buses = []


class EmulatorProcess(Target):
    """The servo emulator node in a child process (``python -m vsis_hil.verify.emulator``).

    The child's stdin is its fault port: ``fault AXIS 0|1`` lines, each acknowledged with ``ok`` on
    its stdout once applied.
    """

    name = "emulator (process)"
    capabilities = frozenset({"power_cycle", "servo_fault"})

    def __init__(self, bus_kwargs: Mapping[str, Mapping], *, mode: str = "realtime",
                 servo: ServoParams | None = None, interlock: InterlockParams | None = None,
                 mutant: str | None = None, startup_timeout_s: float = 20.0, realtime=None,
                 security=None) -> None:
        from vsis_hil.schema import to_dict

        self.bus_kwargs = {b: dict(kw) for b, kw in bus_kwargs.items()}
        self.mode = mode
        self.config = {"servo": to_dict(servo or ServoParams()), "interlock": to_dict(interlock or InterlockParams())}
        if security is not None and security.authentication:
            # the key file's path, never the key: the child reads the file itself
            self.config["security"] = to_dict(security)
        if realtime is not None:  # the child's loop under RealtimeSettings (its process to itself)
            self.config["realtime"] = {"priority": realtime.priority, "cpus": list(realtime.cpus),
                                       "spin_s": realtime.spin_s}
        self.mutant = mutant
        self.startup_timeout_s = startup_timeout_s
        self.proc: subprocess.Popen | None = None
        self.summaries: list[dict] = []

    def describe(self) -> str:
        from vsis_hil.verify.receiver_mutants import RECEIVER_MUTANTS

        if self.mutant in RECEIVER_MUTANTS:
            return f"servo emulator (process), interlock default, receive path {self.mutant}"
        return f"servo emulator (process), interlock {self.mutant or 'default'}"

    def command(self) -> list[str]:
        cmd = [sys.executable, "-m", "vsis_hil.verify.emulator", "--mode", self.mode,
               "--buses-json", json.dumps(self.bus_kwargs), "--config-json", json.dumps(self.config),
               "--startup-timeout", str(self.startup_timeout_s)]
        if self.mutant:
            cmd += ["--mutant", self.mutant]
        return cmd

    def start(self) -> None:
        if self.proc is not None:
            return
        self.proc = subprocess.Popen(self.command(), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, bufsize=1)
        line = self.proc.stdout.readline().strip()
        if line != "ready":
            err = self._finish()
            raise NodeError(f"emulator process did not start: {line!r} {err.strip()}")

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def set_servo_fault(self, axis: str, on: bool) -> None:
        if not self.alive():
            raise NodeError("emulator process is not running")
        self.proc.stdin.write(f"fault {axis} {int(bool(on))}\n")
        self.proc.stdin.flush()
        answer = self.proc.stdout.readline().strip()
        if answer != "ok":
            raise NodeError(f"emulator process refused the fault command: {answer!r}")

    def stop(self) -> dict:
        if self.proc is None:
            return {}
        err = self._finish()
        summary = {"returncode": self.proc.returncode}
        if err.strip():
            summary["stderr"] = err.strip()[-2000:]
        self.summaries.append(summary)
        self.proc = None
        return summary

    def restart(self) -> None:
        self.stop()
        self.start()

    def _finish(self) -> str:
        p = self.proc
        if p.poll() is None:
            try:
                p.stdin.close()
            except OSError:
                pass
            p.terminate()
            try:
                p.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5.0)
        try:
            return p.stderr.read() or ""
        finally:
            p.stdout.close()
            p.stderr.close()


def emulator_target(protocol, bus_kwargs: Mapping[str, Mapping], *, mode: str, placement: str | None = None,
                    servo: ServoParams | None = None, interlock: InterlockParams | None = None,
                    mutant: str | None = None, realtime=None, security=None) -> Target:
    """The emulator as a thread (in-process interfaces) or a process (cross-process ones);
    ``realtime``: the thread's loop settings (:class:`~vsis_hil.runtime.realtime.RealtimeSettings`);
    ``security``: the configuration's :class:`~vsis_hil.config.SecurityConfig` (authentication)."""
    from servo_emulator import mutants
    from vsis_hil.verify.receiver_mutants import RECEIVER_MUTANTS

    interfaces = {kw.get("interface") for kw in bus_kwargs.values()}
    if placement is None:
        placement = "thread" if interfaces <= set(IN_PROCESS_INTERFACES) else "process"
    if placement not in ("thread", "process"):
        raise ValueError(f"placement: expected 'thread' or 'process', got {placement!r}")
    if placement == "process":
        if interfaces & set(IN_PROCESS_INTERFACES):
            from vsis_hil.errors import ConfigError
            raise ConfigError("--placement", f"expected a cross-process interface for an emulator process, got "
                                             f"{', '.join(sorted(i for i in interfaces if i))}")
        return EmulatorProcess(bus_kwargs, mode=mode, servo=servo, interlock=interlock, mutant=mutant,
                               realtime=realtime, security=security)
    receiver = mutant if mutant in RECEIVER_MUTANTS else None
    logic = mutants.build(mutant) if mutant and receiver is None else INTERLOCK
    from vsis_hil.protocol.secoc import SecOC

    return EmulatorThread(protocol, bus_kwargs, mode=mode, servo=servo, interlock=interlock, interlock_logic=logic,
                          realtime=realtime, receiver_mutant=receiver, secoc=SecOC.from_config(protocol, security))

