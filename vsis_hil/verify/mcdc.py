"""MC/DC-style coverage of the interlock's engage and disengage decisions.

Each :class:`Decision` of the interlock (arm an axis, engage, disengage, reset a latched fault) is
written as the requirement table states it: a Boolean formula over named conditions (IL-01, IL-03,
IL-04, IL-05, IL-06..IL-13, IL-15). Every condition has a *realisation*: how to make it true or
false in a concrete interlock state and tick input (e.g. "commands fresh" false is a command age of
``cmd_timeout_ticks`` and no command frame this tick). The analysis

1. evaluates the interlock under test (:class:`~servo_emulator.interlock.Interlock` or a mutant) on
   every combination of a decision's conditions, one :meth:`Interlock.step` each, and compares the
   outcome with the formula (a mismatch is a requirement violation);
2. for each condition, looks for a pair of combinations that differ in that condition only and give
   different outcomes (unique-cause MC/DC): the condition is shown to affect the decision
   independently;
3. for the disengage decision, also checks that the reported reason is the first cause in the
   priority of IL-14 and that it latches exactly for the latching reasons (IL-09..IL-13, IL-15).

It needs no bus; ``vsis-hil verify-interlocks --mcdc`` prints the tables.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Callable, Sequence

from servo_emulator.interlock import (DISENGAGE_PRIORITY, INTERLOCK, LATCHING, Interlock, InterlockInputs,
                                      InterlockOutputs, Reason, State, initial_state)
from servo_emulator.params import InterlockParams

__all__ = ["Condition", "Decision", "ConditionResult", "DecisionResult", "McdcResult", "decisions", "analyse", "rows",
           "to_json"]

Setter = Callable[[bool, dict, dict, InterlockParams], None]


@dataclass(frozen=True)
class Condition:
    name: str
    set: Setter
    """realise the condition (True/False) in the state and input keyword dicts"""
    applies: Callable[[InterlockParams], bool] = lambda p: True
    """False: the parameters switch the condition off, so it must not affect the outcome"""


@dataclass(frozen=True)
class Decision:
    name: str
    requirements: tuple[str, ...]
    conditions: tuple[Condition, ...]
    base_state: Callable[[InterlockParams], dict]
    base_inputs: Callable[[InterlockParams], dict]
    outcome: Callable[[InterlockOutputs], bool]
    expected: Callable[[dict, InterlockParams], bool]
    """the requirement's formula over {condition name: value}"""
    formula: str
    reasons: bool = False
    """also check the reason priority and the latching (disengage)"""


@dataclass
class ConditionResult:
    name: str
    independent: bool
    applies: bool = True
    vector_true: str = ""
    vector_false: str = ""
    outcome_true: bool | None = None
    outcome_false: bool | None = None


@dataclass
class DecisionResult:
    name: str
    requirements: tuple[str, ...]
    formula: str
    condition_names: tuple[str, ...]
    rows: int
    reasons_checked: bool = False
    mismatches: list[tuple[str, bool, bool]] = field(default_factory=list)
    """(vector, outcome, expected)"""
    reason_errors: list[tuple[str, str, str]] = field(default_factory=list)
    """(vector, observed reason/latch, expected)"""
    conditions: list[ConditionResult] = field(default_factory=list)

    @property
    def covered(self) -> int:
        """Conditions shown to act independently (or, switched off by the parameters, shown not to act)."""
        return sum(c.independent == c.applies for c in self.conditions)

    @property
    def passed(self) -> bool:
        return not self.mismatches and not self.reason_errors and self.covered == len(self.conditions)


@dataclass
class McdcResult:
    interlock: str
    decisions: list[DecisionResult]

    @property
    def passed(self) -> bool:
        return all(d.passed for d in self.decisions)


# --- realisations ------------------------------------------------------------------------------
def _inp(key: str, when_true=True, when_false=False) -> Setter:
    def f(v, st, inp, p):
        inp[key] = when_true if v else when_false
    return f


def _cmd_fresh(v, st, inp, p) -> None:
    inp["cmd_ok"] = v
    st["cmd_age_ticks"] = 0 if v else p.cmd_timeout_ticks


def _hb_fresh(v, st, inp, p) -> None:
    inp["heartbeat_ok"] = v
    st["heartbeat_age_ticks"] = 0 if v else p.heartbeat_timeout_ticks


def _e2e_ok(v, st, inp, p) -> None:
    # limit + 1 failures inside the window once this tick shifts the mask
    st["e2e_mask"] = 0 if v else (1 << (p.e2e_error_limit + 1)) - 1
    inp["cmd_e2e_error"] = False


def _stick(axis: str) -> Setter:
    def f(v, st, inp, p):
        inp[f"stick_{axis}_deg"] = 0.0 if v else p.stick_deadband_deg + 1.0
    return f


def _state_is(state: State, otherwise: State) -> Setter:
    def f(v, st, inp, p):
        st["state"] = state if v else otherwise
        st["fault_reason"] = Reason.COMMAND_STALE if st["state"] == State.FAULT_LATCHED else Reason.NONE
    return f


def _not_inhibited(axis: str) -> Setter:
    def f(v, st, inp, p):
        st[f"inhibit_{axis}"] = not v
    return f


def _seen(v, st, inp, p) -> None:
    st["hands_on_seen"] = v


def _overpowered(v, st, inp, p) -> None:
    st["overpower_ticks"] = p.overpower_ticks - 1
    inp["overpowered"] = v


def _state(**kw):
    def f(p):
        d = initial_state()._asdict()
        d.update(inhibit_pitch=False, inhibit_roll=False, cmd_age_ticks=0, heartbeat_age_ticks=0)
        d.update(kw)
        return d
    return f


def _inputs(**kw):
    def f(p):
        d = InterlockInputs()._asdict()
        d.update(cmd_ok=True, heartbeat_ok=True)
        d.update(kw)
        return d
    return f


_TRIG = ("sp_trig_pitch", "sp_trig_roll", "exp_trig_pitch", "exp_trig_roll")
_ALL_HELD = dict.fromkeys(_TRIG, True)


def decisions() -> list[Decision]:
    """The interlock's decisions, as the requirement table states them."""
    arm = Decision(
        "arm the pitch axis", ("IL-01", "IL-03"),
        (Condition("SP pitch trigger held", _inp("sp_trig_pitch")),
         Condition("EXP pitch trigger held", _inp("exp_trig_pitch")),
         Condition("disconnect not pressed", _inp("sp_disconnect", False, True)),
         Condition("no release pending (IL-03)", _not_inhibited("pitch")),
         Condition("no fault latched", _state_is(State.DECLUTCHED, State.FAULT_LATCHED))),
        _state(), _inputs(hands_on=True), lambda o: o.armed_pitch,
        lambda c, p: all(c.values()), "AND of all")
    engage = Decision(
        "engage (ARMED -> ACTIVE)", ("IL-04", "IL-05"),
        (Condition("state ARMED", _state_is(State.ARMED, State.DECLUTCHED)),
         *(Condition(f"{t.replace('_trig_', ' ').replace('sp', 'SP').replace('exp', 'EXP')} trigger held", _inp(t))
           for t in _TRIG),
         Condition("disconnect not pressed", _inp("sp_disconnect", False, True)),
         Condition("hand off the stick", _inp("hands_on", False, True)),
         Condition("pitch stick in the deadband", _stick("pitch")),
         Condition("roll stick in the deadband", _stick("roll")),
         Condition("hand seen on the stick while ARMED", _seen, lambda p: p.require_hands_on_first),
         Condition("heartbeat fresh", _hb_fresh),
         Condition("commands fresh", _cmd_fresh),
         Condition("E2E failures within the limit", _e2e_ok),
         Condition("no servo fault", _inp("servo_fault", False, True))),
        _state(state=State.ARMED, hands_on_seen=True), _inputs(hands_on=False, **_ALL_HELD),
        lambda o: o.state == State.ACTIVE and o.event == Reason.ENGAGED,
        lambda c, p: all(v for k, v in c.items() if k != "hand seen on the stick while ARMED")
        and (c["hand seen on the stick while ARMED"] or not p.require_hands_on_first),
        "AND of all (the hands-on condition only with require_hands_on_first)")
    disengage = Decision(
        "disengage (from ACTIVE)", ("IL-06", "IL-07", "IL-08", "IL-09", "IL-10", "IL-11", "IL-12", "IL-13", "IL-14"),
        (Condition("servo fault", _inp("servo_fault")),
         Condition("disconnect pressed", _inp("sp_disconnect")),
         Condition("overpowered for overpower_ticks", _overpowered),
         Condition("SP pitch trigger released", _inp("sp_trig_pitch", False, True)),
         Condition("SP roll trigger released", _inp("sp_trig_roll", False, True)),
         Condition("EXP pitch trigger released", _inp("exp_trig_pitch", False, True)),
         Condition("EXP roll trigger released", _inp("exp_trig_roll", False, True)),
         Condition("heartbeat lost", lambda v, st, inp, p: _hb_fresh(not v, st, inp, p)),
         Condition("E2E failures above the limit", lambda v, st, inp, p: _e2e_ok(not v, st, inp, p)),
         Condition("commands stale", lambda v, st, inp, p: _cmd_fresh(not v, st, inp, p))),
        _state(state=State.ACTIVE, hands_on_seen=True), _inputs(hands_on=False, **_ALL_HELD),
        lambda o: not o.active, lambda c, p: any(c.values()), "OR of all", reasons=True)
    reset = Decision(
        "reset a latched fault", ("IL-12", "IL-15"),
        (Condition("fault latched", _state_is(State.FAULT_LATCHED, State.DECLUTCHED)),
         Condition("reset requested", _inp("reset_request")),
         Condition("no servo fault", _inp("servo_fault", False, True))),
        _state(), _inputs(), lambda o: o.event == Reason.FAULT_RESET and o.state == State.DECLUTCHED,
        lambda c, p: all(c.values()), "AND of all")
    return [arm, engage, disengage, reset]


#: the reason each disengage condition reports (IL-14's priority order is DISENGAGE_PRIORITY)
_CAUSE_REASON = {
    "servo fault": Reason.SERVO_FAULT, "disconnect pressed": Reason.SP_DISCONNECT,
    "overpowered for overpower_ticks": Reason.OVERPOWERED,
    "SP pitch trigger released": Reason.SP_TRIGGER_RELEASED, "SP roll trigger released": Reason.SP_TRIGGER_RELEASED,
    "EXP pitch trigger released": Reason.EXP_TRIGGER_RELEASED, "EXP roll trigger released": Reason.EXP_TRIGGER_RELEASED,
    "heartbeat lost": Reason.CONTROLLER_HEARTBEAT_LOST, "E2E failures above the limit": Reason.COMMAND_E2E_FAILED,
    "commands stale": Reason.COMMAND_STALE,
}


def _vector(values: Sequence[bool]) -> str:
    return "".join("1" if v else "0" for v in values)


def analyse(lock: Interlock = INTERLOCK, params: InterlockParams | None = None,
            only: Sequence[str] | None = None) -> McdcResult:
    """MC/DC analysis of ``lock`` under ``params`` (default thresholds); ``only``: decision names."""
    from servo_emulator.interlock import InterlockState

    p = params or InterlockParams()
    results = []
    for d in decisions():
        if only is not None and d.name not in only:
            continue
        names = tuple(c.name for c in d.conditions)
        outcomes: dict[tuple[bool, ...], bool] = {}
        res = DecisionResult(d.name, d.requirements, d.formula, names, rows=0, reasons_checked=d.reasons)
        for combo in itertools.product((False, True), repeat=len(d.conditions)):
            st, inp = d.base_state(p), d.base_inputs(p)
            for cond, v in zip(d.conditions, combo):
                cond.set(v, st, inp, p)
            out, _ = lock.step(p, InterlockState(**st), InterlockInputs(**inp))
            got = bool(d.outcome(out))
            outcomes[combo] = got
            res.rows += 1
            values = dict(zip(names, combo))
            want = bool(d.expected(values, p))
            if got != want:
                res.mismatches.append((_vector(combo), got, want))
            if d.reasons and want:
                causes = {_CAUSE_REASON[n] for n, v in values.items() if v}
                first = next(r for r in DISENGAGE_PRIORITY if r in causes)
                latched = first in LATCHING
                if out.event != first or out.fault_latched != latched:
                    res.reason_errors.append((_vector(combo), f"{out.event.name}, latched {int(out.fault_latched)}",
                                              f"{first.name}, latched {int(latched)}"))
        for i, (name, cond) in enumerate(zip(names, d.conditions)):
            applies = bool(cond.applies(p))
            cr = ConditionResult(name, False, applies)
            for combo, got in outcomes.items():
                if not combo[i]:
                    continue
                other = combo[:i] + (False,) + combo[i + 1:]
                if outcomes[other] != got:
                    cr = ConditionResult(name, True, applies, _vector(combo), _vector(other), got, outcomes[other])
                    break
            res.conditions.append(cr)
        results.append(res)
    return McdcResult(getattr(lock, "name", type(lock).__name__), results)


def rows(result: McdcResult) -> list[list]:
    """One row per condition: decision, condition, the independence pair, shown."""
    out = []
    for d in result.decisions:
        for i, c in enumerate(d.conditions):
            pair = (f"{c.vector_true} -> {int(c.outcome_true)}, {c.vector_false} -> {int(c.outcome_false)}"
                    if c.independent else "no pair flips the outcome")
            if c.applies:
                shown = "yes" if c.independent else "NO"
            else:
                shown = "off by parameter" if not c.independent else "NO (acts although off)"
            out.append([d.name, i + 1, c.name, pair, shown])
    return out


def to_json(result: McdcResult) -> dict:
    return {
        "interlock": result.interlock, "passed": result.passed,
        "decisions": [{
            "decision": d.name, "requirements": list(d.requirements), "formula": d.formula,
            "conditions": list(d.condition_names), "rows": d.rows, "covered": d.covered, "passed": d.passed,
            "mismatches": [{"vector": v, "outcome": g, "expected": w} for v, g, w in d.mismatches],
            "reason_errors": [{"vector": v, "observed": o, "expected": e} for v, o, e in d.reason_errors],
            "pairs": [{"condition": c.name, "independent": c.independent, "applies": c.applies, "true": c.vector_true,
                       "false": c.vector_false, "outcome_true": c.outcome_true, "outcome_false": c.outcome_false}
                      for c in d.conditions],
        } for d in result.decisions],
    }


