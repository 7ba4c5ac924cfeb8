"""Deliberately broken receive paths of the servo node, for proving that the attack scenarios can fail.

:data:`RECEIVER_MUTANTS` break the servo node's receive path instead of the interlock
(:class:`ReceiverMutant`: the interlock stays the shipped one, the node is changed once it has
started), so that the attack scenarios (AT-xx) are shown to fail when the protection they rest on
is missing. The interlock's own mutants are :mod:`servo_emulator.mutants`; :data:`NAMES` lists both
kinds.
"""

from __future__ import annotations

from servo_emulator.mutants import MUTANTS
from vsis_hil.protocol.e2e import E2EState

__all__ = ["ReceiverMutant", "RECEIVER_MUTANTS", "NAMES"]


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


#: every mutant's name, both kinds (the interlock's and the receive path's)
NAMES: tuple[str, ...] = tuple(sorted({*MUTANTS, *RECEIVER_MUTANTS}))
