"""Deliberately broken interlocks, for proving that the interlock verification can fail.

The interlock verification runs its requirement checks against a mutated emulator and must see them fail. Each mutant
is a subclass of :class:`servo_emulator.interlock.Interlock` that overrides exactly one condition
method, so it breaks exactly the requirements that rest on that condition and nothing else. The
default interlock never imports this module.

    >>> from servo_emulator import mutants
    >>> sorted(mutants.MUTANTS)[:2]
    ['ignore_e2e', 'ignore_exp_trigger_pitch']
    >>> lock = mutants.build("ignore_sp_trigger_pitch")
    >>> out, state = lock.step(params, state, inputs)       # doctest: +SKIP

Each mutant names the requirement ids (``docs/servo.md``) it is expected to violate, so a
verification report can say which check caught which mutant.

The mutants of the servo node's receive path (the attack scenarios' counterpart) change the node,
not this pure core, and live with the verification: :mod:`vsis_hil.verify.receiver_mutants`.
"""

from __future__ import annotations

from servo_emulator.interlock import Interlock, InterlockInputs, Reason
from servo_emulator.params import InterlockParams

__all__ = ["MUTANTS", "build", "Mutant"]


class Mutant(Interlock):
    """Base of the broken interlocks; ``breaks`` lists the requirement ids it violates."""

    breaks: tuple[str, ...] = ()
    description = ""


def _forced_trigger(index: int, label: str, breaks: tuple[str, ...]) -> type[Mutant]:
    class _M(Mutant):
        def triggers(self, inputs: InterlockInputs) -> tuple[bool, bool, bool, bool]:
            held = list(super().triggers(inputs))
            held[index] = True
            return tuple(held)
    _M.name = f"ignore_{label}"
    _M.__name__ = _M.__qualname__ = "Ignore" + "".join(w.title() for w in label.split("_"))
    _M.breaks = breaks
    _M.description = f"the {label.replace('_', ' ')} reads as always held"
    return _M


IgnoreSpTriggerPitch = _forced_trigger(0, "sp_trigger_pitch", ("IL-01", "IL-06"))
IgnoreSpTriggerRoll = _forced_trigger(1, "sp_trigger_roll", ("IL-01", "IL-06"))
IgnoreExpTriggerPitch = _forced_trigger(2, "exp_trigger_pitch", ("IL-01", "IL-07"))
IgnoreExpTriggerRoll = _forced_trigger(3, "exp_trigger_roll", ("IL-01", "IL-07"))


class NoCommandTimeout(Mutant):
    name = "no_command_timeout"
    description = "stale commands are never detected"
    breaks = ("IL-04", "IL-09")

    def command_fresh(self, cmd_age_ticks: int, params: InterlockParams) -> bool:
        return True


class IgnoreE2E(Mutant):
    name = "ignore_e2e"
    description = "E2E failures of the command frames are not counted"
    breaks = ("IL-04", "IL-10")

    def e2e_failed(self, e2e_errors: int, params: InterlockParams) -> bool:
        return False


class IgnoreHandsOn(Mutant):
    name = "ignore_hands_on"
    description = "the mode engages as soon as both axes are armed, hands on or not"
    breaks = ("IL-05",)

    def initiated(self, inputs: InterlockInputs, params: InterlockParams,
                  hands_on_seen: bool) -> bool:
        return True


class IgnoreHeartbeat(Mutant):
    name = "ignore_heartbeat"
    description = "the controller heartbeat is never considered lost"
    breaks = ("IL-04", "IL-11")

    def heartbeat_fresh(self, heartbeat_age_ticks: int, params: InterlockParams) -> bool:
        return True


class IgnoreDisconnect(Mutant):
    name = "ignore_sp_disconnect"
    description = "the safety-pilot disconnect does nothing"
    breaks = ("IL-08",)

    def disconnect(self, inputs: InterlockInputs) -> bool:
        return False


class IgnoreOverpower(Mutant):
    name = "ignore_overpower"
    description = "the safety pilot overpowering the servo does not disengage"
    breaks = ("IL-13",)

    def overpower(self, overpower_ticks: int, params: InterlockParams) -> bool:
        return False


class IgnoreServoFault(Mutant):
    name = "ignore_servo_fault"
    description = "servo faults neither disengage nor latch"
    breaks = ("IL-12",)

    def servo_fault(self, inputs: InterlockInputs) -> bool:
        return False


class NoFaultLatch(Mutant):
    name = "no_fault_latch"
    description = "faults disengage but do not latch"
    breaks = ("IL-15",)

    def latches(self, reason: Reason) -> bool:
        return False


#: mutant name -> class
MUTANTS: dict[str, type[Mutant]] = {cls.name: cls for cls in (
    IgnoreSpTriggerPitch, IgnoreSpTriggerRoll, IgnoreExpTriggerPitch, IgnoreExpTriggerRoll,
    NoCommandTimeout, IgnoreE2E, IgnoreHandsOn, IgnoreHeartbeat, IgnoreDisconnect,
    IgnoreOverpower, IgnoreServoFault, NoFaultLatch)}


def build(name: str) -> Mutant:
    """The mutant interlock called ``name`` (one of :data:`MUTANTS`)."""
    try:
        return MUTANTS[name]()
    except KeyError:
        raise KeyError(f"no mutant {name!r}; expected one of {', '.join(sorted(MUTANTS))} (the servo node's "
                       f"receive-path mutants are vsis_hil.verify.receiver_mutants)") from None
