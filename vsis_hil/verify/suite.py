"""The verification suite: scenario registry, timing windows, results, and the run loop.

A :class:`Scenario` drives one requirement of the interlock table (``docs/servo.md``, IL-01..IL-18)
or one fault-injection case (FI-xx, each resting on a requirement) through a :class:`Ctx`, which
holds the :class:`~vsis_hil.verify.tester.BusTester`, the target, the expected thresholds
(:class:`~servo_emulator.params.InterlockParams` of the target) and the tolerances, and records
:class:`Check` rows: requirement, what was checked, expected, observed, measured time, pass/fail.

Timing windows (:class:`Timing`) are explicit per check: a nominal time from the requirement
table and the target's thresholds (e.g. IL-09: ``cmd_timeout_ticks + 1`` ms after the last valid
command), widened in real time by one tick of phase below and one tick plus the latency allowance
above; lock-step runs are exact unless a latency allowance is given.

In real time a failed attempt is repeated (``retries``) when the run itself was disturbed: the
tester's own 1 kHz loop or the target's status stream stalled longer than the command timeout
allows, so the stimulus the requirement presumes was not on the bus. Every attempt is reported.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Iterable, Sequence

from servo_emulator.interlock import Reason, State
from servo_emulator.params import InterlockParams
from vsis_hil.errors import NodeError

__all__ = ["VerifyParams", "Timing", "Check", "ScenarioResult", "SuiteResult", "Scenario", "Ctx",
           "Abort", "Inconclusive", "scenario", "run_suite"]


@dataclass(frozen=True)
class VerifyParams:
    """Tolerances and stimulus levels of the verification (not of the target)."""

    latency_ms: float | None = field(default=None, metadata={
        "ge": 0, "unit": "ms",
        "doc": "allowance for bus and loop latency on top of the nominal reaction time; default 10 ms in real "
               "time, 0 in lock-step (exact)"})
    jitter_ms: float = field(default=2.0, metadata={
        "ge": 0, "unit": "ms",
        "doc": "real time: how much earlier than nominal a reaction may come (the target's tick that saw the "
               "last frame ran late)"})
    hold_ms: float = field(default=40.0, metadata={
        "gt": 0, "unit": "ms", "doc": "how long a must-not-happen is watched (two InterlockStatus cycles)"})
    retries: int = field(default=2, metadata={
        "ge": 0, "le": 10, "doc": "real time: repeats of a failed attempt that the run's own stalls disturbed"})
    overpower_force_n: float = field(default=400.0, metadata={
        "gt": 0, "le": 1023, "unit": "N",
        "doc": "safety-pilot column force that overpowers the elevator servo (emulator default: G I_max / gearing "
               "= 299 N at trim)"})
    light_force_n: float = field(default=100.0, metadata={
        "ge": 0, "le": 1023, "unit": "N", "doc": "a resting hand on the column: must not count as overpowering"})
    surface_tol_rad: float = field(default=1e-3, metadata={
        "gt": 0, "unit": "rad", "doc": "declutched surface vs mechanical controls (IL-16), jump at activation (IL-17)"})
    settle_ms: float = field(default=150.0, metadata={
        "gt": 0, "unit": "ms", "doc": "time a declutched surface is given to follow a step of the mechanical controls"})
    e2e_max_delta_counter: int = field(default=3, metadata={
        "ge": 1, "le": 14, "doc": "largest counter step the receivers accept (E2E profile 1: steps 2.. are lost frames)"})
    startup_timeout_s: float = field(default=20.0, metadata={"gt": 0, "unit": "s"})
    controller_kind: str = field(default="standin", metadata={
        "choices": ("standin", "node"),
        "doc": "FI-08's controller process: a stand-in sending commands, or vsis-hil node controller "
               "(cross-process interfaces only)"})


class Timing:
    """Expected-time windows of one run, in ms.

    ``window(nominal)`` is ``[nominal, nominal + latency]`` in lock-step and
    ``[nominal - 1 - jitter, nominal + 1 + latency]`` in real time (one tick of phase between the
    tester's and the target's loops either side, the target's loop jitter below, the bus and loop
    latency above).
    """

    def __init__(self, mode: str, latency_ms: float | None, jitter_ms: float = 2.0) -> None:
        self.mode = mode
        self.latency_ms = (10.0 if mode == "realtime" else 0.0) if latency_ms is None else float(latency_ms)
        self.jitter_ms = float(jitter_ms)

    def window(self, nominal_ms: float) -> tuple[float, float]:
        if self.mode == "lockstep":
            return float(nominal_ms), float(nominal_ms) + self.latency_ms
        return max(0.0, nominal_ms - 1.0 - self.jitter_ms), nominal_ms + 1.0 + self.latency_ms

    def wait_ms(self, nominal_ms: float) -> float:
        """How long to keep watching for a reaction (beyond its window, to report how late it was)."""
        return self.window(nominal_ms)[1] + (50.0 if self.mode == "realtime" else 20.0)


@dataclass
class Check:
    """One verified statement."""

    requirement: str
    scenario: str
    name: str
    expected: str
    observed: str
    status: str
    """"pass", "fail", "skip", or "measured": the outcome of an attack the protection does not claim
    to stop (docs/verify.md), recorded as observed; it neither passes nor fails the run"""
    measured_ms: float | None = None
    window_ms: tuple[float, float] | None = None

    @property
    def passed(self) -> bool:
        return self.status != "fail"


@dataclass
class ScenarioResult:
    id: str
    title: str
    requirements: tuple[str, ...]
    checks: list[Check] = field(default_factory=list)
    attempts: int = 1
    notes: list[str] = field(default_factory=list)
    duration_s: float = 0.0

    @property
    def status(self) -> str:
        if any(c.status == "fail" for c in self.checks):
            return "fail"
        if self.checks and all(c.status in ("skip", "measured") for c in self.checks):
            return "skip"
        return "pass"


@dataclass
class SuiteResult:
    target: str
    mode: str
    interface: str
    interlock: InterlockParams
    verify: VerifyParams
    latency_ms: float
    scenarios: list[ScenarioResult] = field(default_factory=list)
    duration_s: float = 0.0
    stopped_early: bool = False
    target_e2e_errors: dict = field(default_factory=dict)

    @property
    def checks(self) -> list[Check]:
        return [c for s in self.scenarios for c in s.checks]

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks) and not any(self.target_e2e_errors.values())

    def failed_requirements(self) -> list[str]:
        return sorted({c.requirement for c in self.checks if c.status == "fail"})

    def counts(self) -> dict[str, int]:
        out = {"pass": 0, "fail": 0, "skip": 0, "measured": 0}
        for c in self.checks:
            out[c.status] += 1
        return out


class Abort(Exception):
    """The target did not reach a state a scenario needs: a failed check, the scenario ends."""

    def __init__(self, requirement: str, name: str, expected: str, observed: str) -> None:
        super().__init__(f"{requirement} {name}: expected {expected}, observed {observed}")
        self.requirement, self.name, self.expected, self.observed = requirement, name, expected, observed


class Inconclusive(Exception):
    """The run did not put the intended stimulus on the bus (the tester's own timing broke)."""


@dataclass(frozen=True)
class Scenario:
    id: str
    title: str
    requirements: tuple[str, ...]
    run: Callable[["Ctx"], None]
    needs: tuple[str, ...] = ()
    """capabilities the scenario cannot do without (target: power_cycle, servo_fault; run:
    realtime, lockstep, controller_process)"""
    doc: str = ""


def scenario(sid: str, title: str, requirements: Sequence[str] | None = None, needs: Sequence[str] = ()):
    """Mark a scenario function ``f(ctx)``: the decorated function carries its :class:`Scenario`
    as ``f.scenario``; :mod:`vsis_hil.verify.registry` collects them from the modules it lists."""
    def deco(fn):
        fn.scenario = Scenario(sid, title, tuple(requirements or (sid,)), fn, tuple(needs), (fn.__doc__ or "").strip())
        return fn
    return deco


def state_text(o) -> str:
    """Readable InterlockStatus values."""
    if o is None:
        return "no InterlockStatus frame"
    v = o.v if hasattr(o, "v") else o
    try:
        st = State(int(v["state"])).name
    except ValueError:
        st = f"state {v['state']}"
    try:
        rs = Reason(int(v["reason"])).name
    except ValueError:
        rs = f"reason {v['reason']}"
    return (f"{st}, {rs}, armed {int(v['armed_pitch'])}/{int(v['armed_roll'])}, latched {int(v['fault_latched'])}, "
            f"events {int(v['event_count'])}")


def fmt_ms(x: float | None) -> str:
    return "never" if x is None else f"{x:.1f} ms"


class Ctx:
    """What a scenario works with: the tester, the target, the thresholds, and its check list."""

    IL = "InterlockStatus"
    EL = "ElevatorServoStatus"
    AI = "AileronServoStatus"

    def __init__(self, tester, target, params: InterlockParams, verify: VerifyParams, timing: Timing,
                 scenario: Scenario, capabilities: frozenset[str]) -> None:
        self.t = tester
        self.target = target
        self.p = params
        self.v = verify
        self.timing = timing
        self.scenario = scenario
        self.capabilities = capabilities
        self.checks: list[Check] = []
        self.notes: list[str] = []
        self.intended_gaps: list[tuple[float, float]] = []
        """(start, end) ms of gaps in the target's frames the scenario caused (a power cycle)"""
        self.il_cycle_ms = float(tester.protocol.message("InterlockStatus").cycle_time_ms or 20)

    # -- recording --------------------------------------------------------------------------------
    def check(self, requirement: str, name: str, expected: str, observed: str, ok: bool, *,
              measured_ms: float | None = None, window: tuple[float, float] | None = None) -> bool:
        self.checks.append(Check(requirement, self.scenario.id, name, expected, observed, "pass" if ok else "fail",
                                 measured_ms, window))
        return ok

    def skip(self, requirement: str, name: str, reason: str) -> None:
        self.checks.append(Check(requirement, self.scenario.id, name, "-", reason, "skip"))

    def measure(self, requirement: str, name: str, limitation: str, observed: str,
                measured_ms: float | None = None) -> None:
        """Record what an attack the protection cannot stop did (``limitation`` says why not)."""
        self.checks.append(Check(requirement, self.scenario.id, name, limitation, observed, "measured", measured_ms))

    def timed(self, requirement: str, name: str, measured: float | None, nominal_ms: float,
              what: str = "") -> bool:
        lo, hi = self.timing.window(nominal_ms)
        ok = measured is not None and lo - 1e-9 <= measured <= hi + 1e-9
        exp = f"{what}{lo:.1f}..{hi:.1f} ms" if hi > lo else f"{what}{lo:.1f} ms"
        return self.check(requirement, name, exp, f"{what}{fmt_ms(measured)}", ok, measured_ms=measured,
                          window=(lo, hi))

    def require(self, condition: bool, why: str) -> None:
        """The stimulus a check presumes really was on the bus, else the attempt is void."""
        if not condition:
            raise Inconclusive(why)

    # -- observation helpers ----------------------------------------------------------------------
    def wait_il(self, pred, after: float, within_ms: float):
        return self.t.wait(self.IL, pred, after=after, within_ms=within_ms)

    def fresh_il(self, after: float):
        """The first InterlockStatus at or after ``after`` (periodic or on a transition)."""
        return self.wait_il(lambda o: True, after, self.il_cycle_ms + self.timing.wait_ms(0))

    def last_sent_before(self, message: str, t_ms: float) -> float | None:
        ts = [x for x in self.t.sent_frames(message) if x < t_ms]
        return ts[-1] if ts else None

    def servo_fault(self, axis: str, on: bool) -> float:
        """Raise or clear a servo fault through the target's fault port; returns the time of the
        request (the target applies it at its next tick)."""
        t0 = self.t.now_ms()
        self.target.set_servo_fault(axis, on)
        return t0

    # -- procedures -------------------------------------------------------------------------------
    def baseline(self) -> None:
        """Known start: everything released, hand on the stick, controller and plant alive, no
        fault, DECLUTCHED and not latched, E2E window clean."""
        t = self.t
        t.clear_faults()
        if "servo_fault" in self.capabilities:
            for axis in ("elevator", "aileron"):
                self.target.set_servo_fault(axis, False)
        e = t.set(sp_pitch=False, sp_roll=False, exp_pitch=False, exp_roll=False, disconnect=False,
                  column_force_n=0.0, wheel_force_n=0.0, fault_reset=False, stick_pitch_deg=0.0, stick_roll_deg=0.0,
                  hands_on=True, commands=True, heartbeat=True, controller_state="RUNNING",
                  he_nm=0.0, ha_nm=0.0, hr_nm=0.0, de_mech_rad=0.0, da_mech_rad=0.0, dr_mech_rad=0.0,
                  de_cmd_rad=0.0, da_cmd_rad=0.0, dr_cmd_rad=0.0)
        o = self.fresh_il(e)
        if o is None:
            raise Abort(self.scenario.requirements[0], "baseline", "InterlockStatus frames", "none from the target")
        if o["state"] == State.FAULT_LATCHED:
            r = t.set(fault_reset=True)
            self.wait_il(lambda x: x["state"] != State.FAULT_LATCHED, r, self.timing.wait_ms(0))
            t.set(fault_reset=False)
        e = t.now_ms()
        ok = self.wait_il(lambda x: x["state"] == State.DECLUTCHED and not x["fault_latched"]
                          and not x["armed_pitch"] and not x["armed_roll"], e, 2 * self.il_cycle_ms + 50)
        if ok is None:
            raise Abort(self.scenario.requirements[0], "baseline", "DECLUTCHED, not latched, nothing armed",
                        state_text(t.latest(self.IL)))
        # earlier E2E failures leave the window before the scenario acts
        t.sleep(max(self.p.e2e_window_ticks + 2, 5))
        # and a stream switched back on (a heartbeat stopped by the last scenario) is data again
        wait = getattr(t, "resync_due_ms", 0.0) - t.now_ms()
        if wait > 0:
            t.sleep(wait)

    def arm(self, requirement: str | None = None) -> float:
        """From the baseline: all four triggers -> ARMED; returns the time ARMED was reported."""
        self.baseline()
        e = self.t.set(sp_pitch=True, sp_roll=True, exp_pitch=True, exp_roll=True)
        o = self.wait_il(lambda x: x["state"] == State.ARMED, e, self.timing.wait_ms(0))
        if o is None:
            raise Abort(requirement or self.scenario.requirements[0], "arm", "ARMED after all four triggers",
                        state_text(self.t.latest(self.IL)))
        return o.t_ms

    def engage(self, requirement: str | None = None) -> float:
        """The nominal engage: all four triggers, hand on then off the stick -> ACTIVE on both axes.
        Returns the time the elevator reported Active."""
        req = requirement or self.scenario.requirements[0]
        self.arm(req)
        e = self.t.set(hands_on=False)
        el = self.t.wait(self.EL, lambda x: x["active"] == 1, after=e, within_ms=self.timing.wait_ms(0))
        ai = self.t.wait(self.AI, lambda x: x["active"] == 1, after=e, within_ms=self.timing.wait_ms(0))
        il = self.wait_il(lambda x: x["state"] == State.ACTIVE, e, self.timing.wait_ms(0))
        if el is None or ai is None or il is None:
            raise Abort(req, "engage", "ACTIVE after the hands-off initiation",
                        state_text(self.t.latest(self.IL)))
        # the clutch closes the tick after Active: let the servos take over before the scenario acts
        self.t.sleep(3)
        return el.t_ms

    def expect_disengage(self, requirement: str, what: str, t_from: float, reason: Reason, *, latched: bool,
                         nominal_ms: float, applied: float | None = None) -> float | None:
        """Both axes drop Active and declutch, the interlock reports ``reason``; times from ``t_from``.

        ``applied`` is when the stimulus went on the bus if later than ``t_from`` (a heartbeat
        stopped at ``applied`` was last sent at ``t_from``): the reaction is looked for from there,
        and Active must still be set just before it. Returns the measured time to Active cleared
        (elevator), or None.
        """
        t = self.t
        since = t_from if applied is None else max(t_from, applied)
        within = self.timing.wait_ms(nominal_ms) + (since - t_from)
        # the reaction must follow the stimulus: Active still set on the last frame before it
        prior = t.frames(self.EL, since - 50.0, since - 1e-6)
        early = None
        if prior and not prior[-1]["active"]:
            was = [o for o in prior if o["active"]]
            early = next((o for o in prior if not o["active"] and (not was or o.t_ms > was[-1].t_ms)), prior[-1])
        el = t.wait(self.EL, lambda x: x["active"] == 0, after=since, within_ms=within)
        ai = t.wait(self.AI, lambda x: x["active"] == 0, after=since, within_ms=within)
        de = t.wait(self.EL, lambda x: x["engaged"] == 0, after=since, within_ms=within + 1)
        want = State.FAULT_LATCHED if latched else State.DECLUTCHED
        il = self.wait_il(lambda x: x["state"] != State.ACTIVE, since, within)
        m = None if el is None else el.t_ms - t_from
        if early is not None:
            m = early.t_ms - t_from  # dropped before the stimulus: a negative time fails the window
        ma = None if ai is None else ai.t_ms - t_from
        md = None if de is None else de.t_ms - t_from
        exp = f"{want.name}, {reason.name}, latched {int(latched)}"
        ok = (il is not None and il["state"] == want and il["reason"] == reason
              and bool(il["fault_latched"]) == latched)
        self.check(requirement, f"{what}: state and reason", exp, state_text(il), ok)
        self.timed(requirement, f"{what}: elevator Active cleared", m, nominal_ms)
        lo, hi = self.timing.window(nominal_ms)
        lo1, hi1 = self.timing.window(nominal_ms + 1)
        ok2 = ma is not None and lo - 1e-9 <= ma <= hi + 1e-9 and md is not None and md <= hi1 + 1e-9
        self.check(requirement, f"{what}: aileron Active cleared, elevator declutched",
                   f"aileron {lo:.1f}..{hi:.1f} ms, declutched <= {hi1:.1f} ms",
                   f"aileron {fmt_ms(ma)}, declutched {fmt_ms(md)}", ok2, measured_ms=md)
        return m

    def expect_active_for(self, requirement: str, what: str, start: float, for_ms: float) -> bool:
        """Both axes stay Active and the interlock ACTIVE from ``start`` for ``for_ms``."""
        bad, n = self.t.hold(self.EL, lambda x: x["active"] == 1, start=start, for_ms=for_ms)
        bad_a, n_a = self.t.hold(self.AI, lambda x: x["active"] == 1, start=start, for_ms=for_ms)
        il_bad, _ = self.t.hold(self.IL, lambda x: x["state"] == State.ACTIVE, start=start, for_ms=for_ms)
        ok = bad is None and bad_a is None and il_bad is None and n > 0 and n_a > 0
        if ok:
            obs = f"Active on {n} elevator / {n_a} aileron frames"
        elif n == 0:
            obs = "no status frames"
        else:
            first = min((o.t_ms for o in (bad, bad_a, il_bad) if o is not None), default=start)
            obs = f"dropped after {first - start:.1f} ms: {state_text(self.t.latest(self.IL))}"
        return self.check(requirement, what, f"ACTIVE for {for_ms:.0f} ms", obs, ok)

    def expect_not_active_for(self, requirement: str, what: str, start: float, for_ms: float,
                              state: State | None = None) -> bool:
        """Neither axis Active (and the interlock not ACTIVE, or in ``state``) for ``for_ms``."""
        bad, n = self.t.hold(self.EL, lambda x: x["active"] == 0, start=start, for_ms=for_ms)
        il_pred = (lambda x: x["state"] != State.ACTIVE) if state is None else (lambda x: x["state"] == state)
        il_bad, n_il = self.t.hold(self.IL, il_pred, start=start, for_ms=for_ms)
        ok = bad is None and il_bad is None and n > 0 and n_il > 0
        exp = f"not ACTIVE for {for_ms:.0f} ms" if state is None else f"{state.name} for {for_ms:.0f} ms"
        if ok:
            obs = f"{state_text(self.t.latest(self.IL))} ({n} status frames)"
        elif n == 0 or n_il == 0:
            obs = "no status frames"
        else:
            o = il_bad or bad
            obs = f"after {o.t_ms - start:.1f} ms: {state_text(il_bad) if il_bad is not None else 'elevator Active'}"
        return self.check(requirement, what, exp, obs, ok)

    def expect_il(self, requirement: str, what: str, after: float, pred, expected: str, *,
                  nominal_ms: float | None = 0.0, periodic: bool = False):
        """An InterlockStatus satisfying ``pred`` after ``after``; timed when ``nominal_ms`` is given
        (``periodic``: the flag is only reported on the 50 Hz cycle, so the window grows by it)."""
        nominal = 0.0 if nominal_ms is None else nominal_ms
        within = self.timing.wait_ms(nominal) + (self.il_cycle_ms if periodic else 0.0)
        o = self.wait_il(pred, after, within)
        m = None if o is None else o.t_ms - after
        if nominal_ms is None or periodic:
            hi = self.timing.window(nominal)[1] + (self.il_cycle_ms if periodic else 0.0)
            ok = o is not None and m <= hi + 1e-9
            self.check(requirement, what, f"{expected} within {hi:.1f} ms",
                       f"{state_text(o if o is not None else self.t.latest(self.IL))} after {fmt_ms(m)}", ok,
                       measured_ms=m, window=(0.0, hi))
        else:
            lo, hi = self.timing.window(nominal)
            ok = o is not None and lo - 1e-9 <= m <= hi + 1e-9
            self.check(requirement, what, f"{expected} within {lo:.1f}..{hi:.1f} ms",
                       f"{state_text(o if o is not None else self.t.latest(self.IL))} after {fmt_ms(m)}", ok,
                       measured_ms=m, window=(lo, hi))
        return o

    def hold_il(self, requirement: str, what: str, start: float, pred, expected: str, for_ms: float | None = None) -> bool:
        """Every InterlockStatus from ``start`` for ``for_ms`` satisfies ``pred`` (at least two seen)."""
        for_ms = self.v.hold_ms if for_ms is None else for_ms
        bad, n = self.t.hold(self.IL, pred, start=start, for_ms=for_ms)
        ok = bad is None and n >= 1
        obs = (f"{state_text(self.t.latest(self.IL))} on {n} frames" if bad is None
               else f"after {bad.t_ms - start:.1f} ms: {state_text(bad)}")
        return self.check(requirement, what, f"{expected} for {for_ms:.0f} ms", obs if n else "no frames", ok)


#: real time: a stall of the tester's loop or of the target's status stream longer than this makes a
#: failed attempt untrustworthy (two 1 ms ticks: the command timeout is a few ticks)
STALL_MS = 2.0


def _disturbance(ctx: Ctx, start_ms: float) -> str | None:
    """Why a failed real-time attempt cannot be trusted, or None: the tester's own 1 kHz loop or the
    target's status stream stalled (outside the gaps the scenario made on purpose)."""
    t = ctx.t
    if t.mode != "realtime":
        return None
    late = max(t.loop_lateness_ms, default=0.0)
    if late > STALL_MS:
        return f"tester loop late by {late:.1f} ms"
    times = [o.t_ms for o in t.frames(Ctx.EL, start_ms)]
    gaps = [(a, b) for a, b in zip(times, times[1:]) if b - a > STALL_MS + 1.0
            and not any(lo <= b and a <= hi for lo, hi in ctx.intended_gaps)]
    if gaps:
        a, b = max(gaps, key=lambda g: g[1] - g[0])
        return f"target status stream stalled {b - a:.1f} ms"
    return None


def run_scenario(sc: Scenario, tester, target, params: InterlockParams, verify: VerifyParams, timing: Timing,
                 capabilities: frozenset[str]) -> ScenarioResult:
    res = ScenarioResult(sc.id, sc.title, sc.requirements)
    missing = [n for n in sc.needs if n not in capabilities]
    if missing:
        why = {"power_cycle": "the target has no power control", "servo_fault": "the target has no servo-fault injection",
               "realtime": "needs real time (wall clock)", "lockstep": "needs lock-step",
               "controller_process": "needs a controller process that can be killed"}
        res.checks.append(Check(sc.requirements[0], sc.id, sc.title, "-",
                                "skipped: " + "; ".join(why.get(n, n) for n in missing), "skip"))
        return res
    t0 = time.perf_counter()
    attempts = 1 + (verify.retries if tester.mode == "realtime" else 0)
    for attempt in range(1, attempts + 1):
        tester.clear_records()
        ctx = Ctx(tester, target, params, verify, timing, sc, capabilities)
        start = tester.now_ms()
        void = None
        try:
            sc.run(ctx)
        except Abort as err:
            ctx.checks.append(Check(err.requirement, sc.id, err.name, err.expected, err.observed, "fail"))
        except Inconclusive as err:
            void = str(err)
        except NodeError as err:
            ctx.checks.append(Check(sc.requirements[0], sc.id, "target on the bus", "answers", str(err), "fail"))
        failed = void is not None or any(c.status == "fail" for c in ctx.checks)
        if failed and void is None:
            void = _disturbance(ctx, start)
        res.checks, res.attempts = ctx.checks, attempt
        res.notes.extend(ctx.notes)
        if void is None or not failed:
            break
        res.notes.append(f"attempt {attempt} void: {void}")
        if attempt == attempts:
            res.checks.append(Check(sc.requirements[0], sc.id, "undisturbed attempt", "stimulus on the bus as intended",
                                    void, "fail"))
        # restore the target before trying again (latched faults, held triggers)
        tester.clear_faults()
    res.duration_s = time.perf_counter() - t0
    return res


def run_suite(tester, target, params: InterlockParams, *, scenarios: Sequence[Scenario],
              verify: VerifyParams | None = None, fail_fast: bool = False,
              interface: str = "", progress: Callable[[ScenarioResult], None] | None = None,
              extra_capabilities: Iterable[str] = ()) -> SuiteResult:
    """Run ``scenarios`` (:func:`vsis_hil.verify.registry.select`) against ``target`` through
    ``tester`` (both started).

    The tester must be started and the target answering; the caller stops them. ``fail_fast``
    stops at the first failing scenario (mutation runs need only one).
    """
    verify = verify or VerifyParams()
    timing = Timing(tester.mode, verify.latency_ms, verify.jitter_ms)
    caps = frozenset(target.capabilities) | {tester.mode} | set(extra_capabilities)
    if tester.bus_kwargs is not None:
        caps |= {"controller_process"}
    result = SuiteResult(target=target.describe(), mode=tester.mode, interface=interface, interlock=params,
                         verify=verify, latency_ms=timing.latency_ms)
    t0 = time.perf_counter()
    for sc in scenarios:
        r = run_scenario(sc, tester, target, params, verify, timing, caps)
        result.scenarios.append(r)
        if progress is not None:
            progress(r)
        lost = not target.alive() or any(c.name == "target on the bus" for c in r.checks)
        if lost or (fail_fast and r.status == "fail"):
            # a target that stopped answering fails every later scenario by timeout: say so once
            result.stopped_early = True
            break
    result.duration_s = time.perf_counter() - t0
    result.target_e2e_errors = {k: v for k, v in tester.target_e2e_errors.items() if v}
    return result
