"""Deliberately broken interlocks, for proving that the interlock verification can fail.

Issue 9 runs its requirement checks against a mutated emulator and must see them fail. Each mutant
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

:data:`RECEIVER_MUTANTS` break the servo node's receive path instead of the interlock
(:class:`ReceiverMutant`: the interlock stays the shipped one, the node is changed once it has
started), so that the attack scenarios (AT-xx) are shown to fail when the protection they rest on
is missing. :data:`NAMES` lists both kinds; :func:`build` builds interlock mutants only.
"""

from __future__ import annotations

from servo_emulator.interlock import Interlock, InterlockInputs, Reason
from servo_emulator.params import InterlockParams

__all__ = ["MUTANTS", "RECEIVER_MUTANTS", "NAMES", "build", "Mutant", "ReceiverMutant"]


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


class ReceiverMutant:
    """Base of the broken receive paths of the servo node (:class:`vsis_hil.nodes.servo.ServoNode`).

    :meth:`apply` changes a started node (after its ``init``); ``breaks`` lists the requirement ids
    whose attack scenarios must fail.
    """

    name = ""
    description = ""
    breaks: tuple[str, ...] = ()

    def apply(self, node) -> None:
        raise NotImplementedError


class AcceptInvalidTriggerStream(ReceiverMutant):
    name = "accept_invalid_trigger_stream"
    description = ("a crew trigger stream counts while it is fresh, whatever its E2E checker's state, and E2E "
                   "failures of the safety pilot's panel are ignored (the node before its fail-safe reading)")
    breaks = ("IL-06", "IL-07")

    def apply(self, node) -> None:
        from vsis_hil.protocol.e2e import E2EState

        def trigger_bits(inbox, name, rec):
            if rec is None:
                return True, True, False
            chk = inbox.checker(name)
            if chk is not None and chk.state is not E2EState.NODATA and not chk.fresh:
                return False, False, True
            ip, ir = node._ix_trig[name]
            return bool(rec[ip]), bool(rec[ir]), False
        node._trigger_bits = trigger_bits


class AdoptRejectedCounter(ReceiverMutant):
    name = "adopt_rejected_counter"
    description = ("the E2E checkers take the counter of a frame they rejected as out of sequence and accept the "
                   "next frame in sequence with it (no SYNC frames): a second sender takes a stream over with two "
                   "frames")
    breaks = ("IL-01",)

    def apply(self, node) -> None:
        step = node.step
        done = []

        def first_step(tick, inbox):
            if not done:
                for name in node.consumes:
                    chk = inbox.checker(name)
                    if chk is not None:
                        chk.sync_frames = 0
                done.append(True)
            return step(tick, inbox)
        node.step = first_step


#: receive-path mutant name -> class
RECEIVER_MUTANTS: dict[str, type[ReceiverMutant]] = {cls.name: cls for cls in (
    AcceptInvalidTriggerStream, AdoptRejectedCounter)}
#: every mutant's name, both kinds
NAMES: tuple[str, ...] = tuple(sorted({*MUTANTS, *RECEIVER_MUTANTS}))


def build(name: str) -> Mutant:
    """The mutant interlock called ``name`` (one of :data:`MUTANTS`)."""
    try:
        return MUTANTS[name]()
    except KeyError:
        extra = (f" ({name} is a receive-path mutant of the servo node, see RECEIVER_MUTANTS)"
                 if name in RECEIVER_MUTANTS else "")
        raise KeyError(f"no mutant {name!r}; expected one of {', '.join(sorted(MUTANTS))}{extra}") \
            from None
