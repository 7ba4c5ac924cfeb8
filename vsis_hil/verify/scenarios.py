"""The scenarios: one per requirement of the interlock table (IL-01..IL-18), then fault injection.

Each function drives the target through :class:`~vsis_hil.verify.suite.Ctx` using only bus frames
and records its checks. The requirement texts are in ``docs/servo.md``; what each scenario does,
and its timing windows, is in ``docs/verify.md``. Thresholds come from the target's
:class:`~servo_emulator.params.InterlockParams` (``ctx.p``), never from the target's behaviour.
"""

from __future__ import annotations

from servo_emulator.interlock import Reason, State
from vsis_hil.protocol.e2e import COUNTER_MODULO, frame_crc
from vsis_hil.verify.faults import FaultRule, RogueSource, max_gap_ms
from vsis_hil.verify.suite import Abort, Ctx, scenario, state_text

EL, AI, IL = Ctx.EL, Ctx.AI, Ctx.IL
TRIGGERS = ("sp_pitch", "sp_roll", "exp_pitch", "exp_roll")
#: how long a crew action (a trigger release, a hand put on the stick) is held before the next:
#: long enough for a real-time target to see it in at least one of its ticks
ACTION_MS = 10.0


def _triggers(**held) -> dict:
    out = dict.fromkeys(TRIGGERS, False)
    out.update(held)
    return out


def _armed(pitch: int, roll: int):
    return lambda o: o["armed_pitch"] == pitch and o["armed_roll"] == roll


def _is(state: State, reason: Reason | None = None, latched: bool | None = None):
    def pred(o):
        return (o["state"] == state and (reason is None or o["reason"] == reason)
                and (latched is None or bool(o["fault_latched"]) == latched))
    return pred


def _power_cycle(ctx: Ctx) -> None:
    """Restart the target while the tester keeps the bus as it is."""
    t = ctx.t
    # frames in flight around the restart (the old node's last, the new node's first counters) are
    # not E2E failures of the target
    counted = dict(t.target_e2e_errors)
    t_down = t.now_ms()
    if t.mode == "lockstep":
        t.pause_clock()
        ctx.target.restart()
        t.reset_target_checks()
        t.wait_target_ready(ctx.v.startup_timeout_s)
    else:
        ctx.target.restart()
        t.reset_target_checks()
        t0 = t.now_ms()
        if t.wait(EL, lambda o: True, after=t0, within_ms=ctx.v.startup_timeout_s * 1000) is None:
            raise Abort("IL-03", "power cycle", "status frames after the restart", "none")
        t.sleep(5)
    t.reset_target_checks()
    t.target_e2e_errors.update(counted)
    ctx.intended_gaps.append((t_down, t.now_ms()))


# ---------------------------------------------------------------------------------------------
@scenario("IL-01", "an axis arms only with both its triggers, no disconnect")
def il01(ctx: Ctx) -> None:
    """Trigger combinations per axis; the armed flags are reported on the 50 Hz InterlockStatus."""
    ctx.baseline()
    steps = [
        ("SP pitch and EXP roll only", _triggers(sp_pitch=True, exp_roll=True), (0, 0)),
        ("EXP pitch and SP roll only", _triggers(exp_pitch=True, sp_roll=True), (0, 0)),
        ("both pitch triggers", _triggers(sp_pitch=True, exp_pitch=True), (1, 0)),
        ("both roll triggers", _triggers(sp_roll=True, exp_roll=True), (0, 1)),
    ]
    t = ctx.t
    for what, trig, (ap, ar) in steps:
        e = t.set(disconnect=False, **trig)
        o = ctx.expect_il("IL-01", f"{what}: armed flags", e, _armed(ap, ar), f"armed {ap}/{ar}", periodic=True)
        start = e if o is None else o.t_ms
        ctx.hold_il("IL-01", f"{what}: stays armed {ap}/{ar}, DECLUTCHED", start,
                    lambda x, ap=ap, ar=ar: _armed(ap, ar)(x) and x["state"] == State.DECLUTCHED,
                    f"armed {ap}/{ar}, DECLUTCHED")
    e = t.set(disconnect=True, **_triggers(sp_pitch=True, sp_roll=True, exp_pitch=True, exp_roll=True))
    ctx.hold_il("IL-01", "all four triggers with the disconnect pressed: nothing armed", e + ctx.timing.window(0)[1],
                lambda x: _armed(0, 0)(x) and x["state"] == State.DECLUTCHED, "armed 0/0, DECLUTCHED")


@scenario("IL-02", "ARMED when both axes are armed, DISARMED when one is not")
def il02(ctx: Ctx) -> None:
    t = ctx.t
    ctx.baseline()
    e = t.set(**_triggers(sp_pitch=True, sp_roll=True, exp_pitch=True, exp_roll=True))
    o = ctx.expect_il("IL-02", "all four triggers: ARMED", e, _is(State.ARMED, Reason.ARMED), "ARMED, event ARMED")
    if o is None:
        return
    ctx.expect_not_active_for("IL-02", "ARMED with the hand on the stick: not engaged", o.t_ms, ctx.v.hold_ms,
                              state=State.ARMED)
    e = t.set(exp_roll=False)
    ctx.expect_il("IL-02", "EXP roll released: DISARMED", e, _is(State.DECLUTCHED, Reason.DISARMED),
                  "DECLUTCHED, DISARMED")
    e = t.set(exp_roll=True)
    ctx.expect_il("IL-02", "pressed again: ARMED (a plain release does not inhibit)", e, _is(State.ARMED),
                  "ARMED")
    e = t.set(sp_pitch=False)
    ctx.expect_il("IL-02", "SP pitch released: DISARMED", e, _is(State.DECLUTCHED, Reason.DISARMED),
                  "DECLUTCHED, DISARMED")


@scenario("IL-03", "held triggers arm only after a release: power-up, disconnect, fault reset")
def il03(ctx: Ctx) -> None:
    t = ctx.t

    def hold_unarmed(x) -> bool:
        return _armed(0, 0)(x) and x["state"] == State.DECLUTCHED
    # power-up with all four triggers held
    if "power_cycle" in ctx.capabilities:
        ctx.arm()
        _power_cycle(ctx)
        start = t.now_ms()
        ctx.hold_il("IL-03", "power-up with the triggers held: nothing armed", start, hold_unarmed,
                    "armed 0/0, DECLUTCHED", for_ms=max(ctx.v.hold_ms, 2 * ctx.il_cycle_ms))
        t.set(sp_pitch=False, sp_roll=False)
        t.sleep(ACTION_MS)
        e = t.set(sp_pitch=True, sp_roll=True)
        ctx.expect_il("IL-03", "power-up: released and pressed again: ARMED", e, _is(State.ARMED), "ARMED")
    else:
        ctx.skip("IL-03", "power-up with the triggers held", "the target has no power control")
    # after an SP disconnect
    ctx.arm()
    e = t.set(disconnect=True)
    o = ctx.expect_il("IL-03", "disconnect from ARMED", e, _is(State.DECLUTCHED, Reason.SP_DISCONNECT),
                      "DECLUTCHED, SP_DISCONNECT")
    if o is None:
        return
    e = t.set(disconnect=False)
    ctx.hold_il("IL-03", "disconnect released, triggers still held: nothing armed", e, hold_unarmed,
                "armed 0/0, DECLUTCHED")
    t.set(sp_pitch=False, exp_roll=False)
    t.sleep(ACTION_MS)
    e = t.set(sp_pitch=True, exp_roll=True)
    ctx.expect_il("IL-03", "after the disconnect: released and pressed again: ARMED", e, _is(State.ARMED), "ARMED")
    # after a fault reset
    ctx.engage("IL-03")
    e = t.set(commands=False)
    o = ctx.wait_il(_is(State.FAULT_LATCHED), e, ctx.timing.wait_ms(ctx.p.cmd_timeout_ticks + 1))
    if o is None:
        ctx.check("IL-03", "latched fault for the reset case", "FAULT_LATCHED", state_text(t.latest(IL)), False)
        return
    t.set(commands=True, hands_on=True)
    e = t.set(fault_reset=True)
    o = ctx.expect_il("IL-03", "fault reset with the triggers held", e, _is(State.DECLUTCHED, Reason.FAULT_RESET),
                      "DECLUTCHED, FAULT_RESET")
    e = t.set(fault_reset=False)
    ctx.hold_il("IL-03", "after the reset, triggers still held: nothing armed", e, hold_unarmed,
                "armed 0/0, DECLUTCHED")
    t.set(exp_pitch=False, sp_roll=False)
    t.sleep(ACTION_MS)
    e = t.set(exp_pitch=True, sp_roll=True)
    ctx.expect_il("IL-03", "after the reset: released and pressed again: ARMED", e, _is(State.ARMED), "ARMED")


@scenario("IL-04", "ACTIVE only from ARMED with fresh heartbeat, fresh commands, clean E2E")
def il04(ctx: Ctx) -> None:
    t = ctx.t
    p = ctx.p
    react = ctx.timing.wait_ms(0)
    # commands stale
    ctx.arm()
    t.set(commands=False)
    # well past the timeout: a real-time target counts its own ticks, and skips some when late
    t.sleep(2 * p.cmd_timeout_ticks + 10)
    e = t.set(hands_on=False)
    ctx.expect_not_active_for("IL-04", "commands stale: hands-off initiation does not engage", e, ctx.v.hold_ms)
    e = t.set(commands=True)
    ctx.expect_il("IL-04", "commands resumed: engages", e, _is(State.ACTIVE, Reason.ENGAGED), "ACTIVE, ENGAGED",
                  nominal_ms=None)
    # heartbeat stale
    ctx.arm()
    e = t.set(heartbeat=False)
    last = ctx.last_sent_before("Heartbeat_CONTROLLER", e + 0.5)
    t.sleep(max(0.0, (last or e) + 1.2 * p.heartbeat_timeout_ticks + 20 - t.now_ms()))
    e = t.set(hands_on=False)
    ctx.expect_not_active_for("IL-04", "heartbeat stale: hands-off initiation does not engage", e, ctx.v.hold_ms)
    e = t.set(heartbeat=True)
    ctx.expect_il("IL-04", "heartbeat resumed: engages", e, _is(State.ACTIVE, Reason.ENGAGED), "ACTIVE, ENGAGED",
                  nominal_ms=None)
    # E2E failures above the limit
    ctx.arm()
    cmd_id = t.protocol.message("SurfaceCmd").frame_id
    rule = t.bus_of("SurfaceCmd").add(FaultRule("corrupt_crc", cmd_id, every=2))
    t.sleep(2 * (p.e2e_error_limit + 1) + 2)
    e = t.set(hands_on=False)
    ctx.expect_not_active_for("IL-04", "every second command failing its CRC: does not engage", e, ctx.v.hold_ms)
    t.bus_of("SurfaceCmd").remove(rule)
    e = t.now_ms()
    o = ctx.wait_il(_is(State.ACTIVE), e, p.e2e_window_ticks + react)
    ctx.check("IL-04", "failures out of the E2E window: engages", f"ACTIVE within {p.e2e_window_ticks + react:.0f} ms",
              state_text(o if o is not None else t.latest(IL)), o is not None)
    # never from DECLUTCHED
    ctx.baseline()
    t.set(sp_pitch=True, sp_roll=True, exp_pitch=True)
    e = t.set(hands_on=False)
    ctx.expect_not_active_for("IL-04", "three triggers, hands off: stays DECLUTCHED", e, ctx.v.hold_ms,
                              state=State.DECLUTCHED)


@scenario("IL-05", "ACTIVE only at the hands-off initiation, stick inside the deadband")
def il05(ctx: Ctx) -> None:
    t = ctx.t
    db = ctx.p.stick_deadband_deg
    for axis in ("pitch", "roll"):
        ctx.arm()
        out = {f"stick_{axis}_deg": db + 1.5}
        e = t.set(hands_on=False, **out)
        ctx.expect_not_active_for("IL-05", f"hands off, {axis} stick {db + 1.5:g} deg: not engaged", e,
                                  ctx.v.hold_ms, state=State.ARMED)
        e = t.set(**{f"stick_{axis}_deg": db * 0.5})
        ctx.expect_il("IL-05", f"{axis} stick back to {db * 0.5:g} deg: engages at once", e,
                      _is(State.ACTIVE, Reason.ENGAGED), "ACTIVE, ENGAGED")
    if not ctx.p.require_hands_on_first:
        ctx.skip("IL-05", "hands off before ARMED", "require_hands_on_first is off in the target's parameters")
        return
    ctx.baseline()
    t.set(hands_on=False)
    e = t.set(**_triggers(sp_pitch=True, sp_roll=True, exp_pitch=True, exp_roll=True))
    o = ctx.wait_il(_is(State.ARMED), e, ctx.timing.wait_ms(0))
    if o is None:
        ctx.check("IL-05", "ARMED with the hand off the stick", "ARMED", state_text(t.latest(IL)), False)
        return
    ctx.expect_not_active_for("IL-05", "hands off already when ARMED: no initiation, not engaged", o.t_ms,
                              ctx.v.hold_ms, state=State.ARMED)
    t.set(hands_on=True)
    t.sleep(ACTION_MS)
    e = t.set(hands_on=False)
    ctx.expect_il("IL-05", "hand on, then off: engages at once", e, _is(State.ACTIVE, Reason.ENGAGED),
                  "ACTIVE, ENGAGED")


def _release(ctx: Ctx, req: str, trig: str, reason: Reason) -> None:
    for which in (f"{trig}_pitch", f"{trig}_roll"):
        ctx.engage(req)
        e = ctx.t.set(**{which: False})
        ctx.expect_disengage(req, f"{which.replace('_', ' ')} released", e, reason, latched=False, nominal_ms=0)


@scenario("IL-06", "safety-pilot trigger released while ACTIVE")
def il06(ctx: Ctx) -> None:
    _release(ctx, "IL-06", "sp", Reason.SP_TRIGGER_RELEASED)


@scenario("IL-07", "experimenter trigger released while ACTIVE")
def il07(ctx: Ctx) -> None:
    _release(ctx, "IL-07", "exp", Reason.EXP_TRIGGER_RELEASED)


@scenario("IL-08", "safety-pilot disconnect from ACTIVE and from ARMED")
def il08(ctx: Ctx) -> None:
    t = ctx.t
    ctx.engage()
    e = t.set(disconnect=True)
    ctx.expect_disengage("IL-08", "disconnect while ACTIVE", e, Reason.SP_DISCONNECT, latched=False, nominal_ms=0)
    ctx.arm()
    e = t.set(disconnect=True)
    ctx.expect_il("IL-08", "disconnect while ARMED", e, _is(State.DECLUTCHED, Reason.SP_DISCONNECT),
                  "DECLUTCHED, SP_DISCONNECT")
    e = t.set(disconnect=False)
    ctx.hold_il("IL-08", "released, triggers held: re-arming needs a release (IL-03)", e,
                lambda x: _armed(0, 0)(x) and x["state"] == State.DECLUTCHED, "armed 0/0, DECLUTCHED")


@scenario("IL-09", "command frames stop: disengage after the command timeout")
def il09(ctx: Ctx) -> None:
    ctx.engage()
    e = ctx.t.set(commands=False)
    last = ctx.last_sent_before("SurfaceCmd", e + 1e-6)
    ctx.expect_disengage("IL-09", "commands stopped (from the last valid frame)", last if last is not None else e,
                         Reason.COMMAND_STALE, latched=True, nominal_ms=ctx.p.cmd_timeout_ticks + 1, applied=e)


def _nth_action(ctx: Ctx, message: str, action: str, n: int, since: float) -> float | None:
    bus = ctx.t.bus_of(message)
    fid = ctx.t.protocol.message(message).frame_id
    times = [f.t_ms for f in list(bus.sent) if f.frame_id == fid and f.action == action and f.t_ms >= since]
    return times[n - 1] if len(times) >= n else None


def _e2e_detect(ctx: Ctx, req: str, what: str, rule: FaultRule, action: str) -> None:
    """Damage every second command frame until the interlock drops; timed from the (limit+1)-th."""
    t = ctx.t
    bus = t.bus_of("SurfaceCmd")
    n = ctx.p.e2e_error_limit + 1
    start = t.now_ms()
    bus.add(rule)
    ctx.wait_il(lambda x: x["state"] != State.ACTIVE, start, 2 * n + ctx.timing.wait_ms(0) + ctx.p.e2e_window_ticks)
    bus.remove(rule)
    nth = _nth_action(ctx, "SurfaceCmd", action, n, start)
    if nth is None:
        ctx.check(req, f"{what}: {n} damaged frames sent", f"{n} frames", "fewer", False)
        return
    ctx.expect_disengage(req, f"{what} (from damaged frame {n})", nth, Reason.COMMAND_E2E_FAILED,
                         latched=True, nominal_ms=0)


@scenario("IL-10", "command frames failing E2E: tolerated up to the limit, then disengage")
def il10(ctx: Ctx) -> None:
    t = ctx.t
    p = ctx.p
    cmd_id = t.protocol.message("SurfaceCmd").frame_id
    ctx.engage()
    if p.e2e_error_limit > 0:
        start = t.now_ms()
        t.bus_of("SurfaceCmd").add(FaultRule("corrupt_crc", cmd_id, every=2, count=p.e2e_error_limit))
        ctx.expect_active_for("IL-10", f"{p.e2e_error_limit} corrupted CRCs in the window: tolerated", start,
                              p.e2e_window_ticks + ctx.v.hold_ms)
        t.clear_faults()
        t.sleep(p.e2e_window_ticks + 2)
    _e2e_detect(ctx, "IL-10", "corrupted CRC", FaultRule("corrupt_crc", cmd_id, every=2), "corrupt_crc")


@scenario("IL-11", "controller heartbeat stops: disengage after the heartbeat timeout")
def il11(ctx: Ctx) -> None:
    ctx.engage()
    e = ctx.t.set(heartbeat=False)
    last = ctx.last_sent_before("Heartbeat_CONTROLLER", e + 1e-6)
    ctx.expect_disengage("IL-11", "heartbeat stopped (from the last heartbeat)", last if last is not None else e,
                         Reason.CONTROLLER_HEARTBEAT_LOST, latched=True, nominal_ms=ctx.p.heartbeat_timeout_ticks + 1,
                         applied=e)


@scenario("IL-12", "servo fault: latched from any state, no reset while it persists", needs=("servo_fault",))
def il12(ctx: Ctx) -> None:
    t = ctx.t
    ctx.baseline()
    tf = ctx.servo_fault("elevator", True)
    ctx.expect_il("IL-12", "elevator fault while DECLUTCHED", tf, _is(State.FAULT_LATCHED, Reason.SERVO_FAULT, True),
                  "FAULT_LATCHED, SERVO_FAULT")
    o = t.wait(EL, lambda x: x["fault"] == 1, after=tf, within_ms=ctx.timing.wait_ms(0))
    ctx.check("IL-12", "elevator status reports the fault", "Fault 1", "Fault 1" if o else "Fault 0", o is not None)
    e = t.set(fault_reset=True)
    ctx.hold_il("IL-12", "reset requested while the fault persists: refused", e, _is(State.FAULT_LATCHED),
                "FAULT_LATCHED")
    t.set(fault_reset=False)
    ctx.servo_fault("elevator", False)
    t.sleep(3)
    e = t.set(fault_reset=True)
    ctx.expect_il("IL-12", "fault cleared, reset: DECLUTCHED", e, _is(State.DECLUTCHED, Reason.FAULT_RESET),
                  "DECLUTCHED, FAULT_RESET")
    t.set(fault_reset=False)
    ctx.engage("IL-12")
    tf = ctx.servo_fault("aileron", True)
    ctx.expect_disengage("IL-12", "aileron fault while ACTIVE", tf, Reason.SERVO_FAULT, latched=True, nominal_ms=0)
    ctx.servo_fault("aileron", False)


@scenario("IL-13", "safety pilot overpowers the servo: disengage after overpower_ticks")
def il13(ctx: Ctx) -> None:
    t = ctx.t
    p, v = ctx.p, ctx.v
    ctx.engage()
    e = t.set(column_force_n=v.light_force_n)
    ctx.expect_active_for("IL-13", f"resting hand, {v.light_force_n:g} N on the column: not overpowering", e,
                          v.hold_ms)
    e = t.set(column_force_n=v.overpower_force_n)
    r = t.set(column_force_n=0.0)
    ctx.require(r - e <= max(1.0, p.overpower_ticks - 2.0),
                f"force pulse lasted {r - e:.1f} ms on the bus (meant 1 ms)")
    ctx.expect_active_for("IL-13", f"{v.overpower_force_n:g} N for one frame ({r - e:.0f} ms): shorter than "
                          f"{p.overpower_ticks} ticks, tolerated", e, v.hold_ms)
    e = t.set(column_force_n=v.overpower_force_n)
    ctx.expect_disengage("IL-13", f"{v.overpower_force_n:g} N held", e, Reason.OVERPOWERED, latched=True,
                         nominal_ms=p.overpower_ticks - 1)
    t.set(column_force_n=0.0)


@scenario("IL-14", "several disengage conditions in one tick: one event, the first by priority")
def il14(ctx: Ctx) -> None:
    t = ctx.t
    ctx.engage()
    before = t.latest(IL)
    e = t.set(sp_pitch=False, sp_roll=False, disconnect=True)
    o = ctx.wait_il(lambda x: x["state"] != State.ACTIVE, e, ctx.timing.wait_ms(0))
    ctx.check("IL-14", "SP triggers released and disconnect in one frame", "DECLUTCHED, SP_DISCONNECT",
              state_text(o), o is not None and o["state"] == State.DECLUTCHED and o["reason"] == Reason.SP_DISCONNECT)
    if o is not None and before is not None:
        n0 = int(before["event_count"])
        bad, _n = t.hold(IL, lambda x: x["event_count"] == o["event_count"], start=o.t_ms, for_ms=ctx.v.hold_ms)
        ctx.check("IL-14", "exactly one event for the simultaneous conditions", f"event count {n0} -> {(n0 + 1) % 256}",
                  f"{n0} -> {int(o['event_count'])}" + ("" if bad is None else f", then {int(bad['event_count'])}"),
                  int(o["event_count"]) == (n0 + 1) % 256 and bad is None)
    if "servo_fault" not in ctx.capabilities:
        ctx.skip("IL-14", "servo fault and SP trigger release in one tick", "the target has no servo-fault injection")
        return
    if t.mode != "lockstep":
        ctx.skip("IL-14", "servo fault and SP trigger release in one tick",
                 "two sources in one target tick are guaranteed only in lock-step")
        return
    ctx.engage("IL-14")
    ctx.target.set_servo_fault("elevator", True)
    e = t.set(sp_pitch=False)
    ctx.expect_disengage("IL-14", "servo fault and SP pitch release in one tick", e, Reason.SERVO_FAULT,
                         latched=True, nominal_ms=0)
    ctx.target.set_servo_fault("elevator", False)


@scenario("IL-15", "a latched fault holds until the experimenter's reset")
def il15(ctx: Ctx) -> None:
    t = ctx.t
    ctx.engage()
    e = t.set(commands=False)
    o = ctx.wait_il(_is(State.FAULT_LATCHED), e, ctx.timing.wait_ms(ctx.p.cmd_timeout_ticks + 1))
    if not ctx.check("IL-15", "stale commands latch a fault", "FAULT_LATCHED",
                     state_text(o if o is not None else t.latest(IL)), o is not None):
        return
    e = t.set(commands=True)
    ctx.hold_il("IL-15", "commands back, triggers held: stays latched, nothing armed", e,
                lambda x: x["state"] == State.FAULT_LATCHED and x["fault_latched"] and _armed(0, 0)(x),
                "FAULT_LATCHED, armed 0/0")
    ctx.expect_not_active_for("IL-15", "latched: servos not Active", e, ctx.v.hold_ms, state=State.FAULT_LATCHED)
    e = t.set(fault_reset=True)
    ctx.expect_il("IL-15", "reset request", e, _is(State.DECLUTCHED, Reason.FAULT_RESET, False), "DECLUTCHED, FAULT_RESET")
    t.set(fault_reset=False)
    ctx.baseline()
    before = ctx.fresh_il(t.now_ms())
    e = t.set(fault_reset=True)
    n0 = None if before is None else before["event_count"]
    ctx.hold_il("IL-15", "reset request without a latched fault: nothing happens", e,
                lambda x: x["state"] == State.DECLUTCHED and x["event_count"] == n0, f"DECLUTCHED, events {n0}")
    t.set(fault_reset=False)


def _follows(ctx: Ctx, req: str, what: str, de: float, da: float, start: float) -> None:
    t = ctx.t
    tol = ctx.v.surface_tol_rad
    t.sleep(max(0.0, start + ctx.v.settle_ms - t.now_ms()))
    a = t.now_ms()
    t.sleep(10)
    for name, mech in ((EL, de), (AI, da)):
        frames = t.frames(name, a)
        err = max((abs(o["surface_rad"] - mech) for o in frames), default=float("inf"))
        clutch = max((o["engaged"] + o["active"] for o in frames), default=1)
        ax = "elevator" if name == EL else "aileron"
        ctx.check(req, f"{what}: {ax} declutched, on the mechanical controls",
                  f"Engaged 0, Active 0, |surface - mech| <= {tol * 1e3:.2f} mrad",
                  f"Engaged/Active {'1' if clutch else '0'}, {err * 1e3:.3f} mrad off ({len(frames)} frames)",
                  bool(frames) and clutch == 0 and err <= tol)


@scenario("IL-16", "not ACTIVE: declutched, surfaces follow the mechanical controls")
def il16(ctx: Ctx) -> None:
    t = ctx.t
    ctx.baseline()
    e = t.set(de_mech_rad=0.03, da_mech_rad=-0.05, de_cmd_rad=-0.05, da_cmd_rad=0.10)
    _follows(ctx, "IL-16", "DECLUTCHED, commands elsewhere", 0.03, -0.05, e)
    ctx.arm()
    e = t.set(de_mech_rad=-0.02, da_mech_rad=0.04, de_cmd_rad=0.05, da_cmd_rad=-0.10)
    _follows(ctx, "IL-16", "ARMED, commands elsewhere", -0.02, 0.04, e)
    t.set(de_cmd_rad=-0.02, da_cmd_rad=0.04)
    e = t.set(hands_on=False)
    if ctx.wait_il(_is(State.ACTIVE), e, ctx.timing.wait_ms(0)) is None:
        ctx.check("IL-16", "engage for the disengage case", "ACTIVE", state_text(t.latest(IL)), False)
        return
    t.set(de_cmd_rad=0.0, da_cmd_rad=0.0)
    t.sleep(20)
    e = t.set(sp_roll=False, de_mech_rad=0.01, da_mech_rad=-0.03)
    _follows(ctx, "IL-16", "after a disengage", 0.01, -0.03, e)


@scenario("IL-17", "activation takes over from the present position: no jump")
def il17(ctx: Ctx) -> None:
    t = ctx.t
    tol = ctx.v.surface_tol_rad
    ctx.baseline()
    t.set(de_mech_rad=0.02, da_mech_rad=-0.04, de_cmd_rad=0.02, da_cmd_rad=-0.04)
    t.sleep(ctx.v.settle_ms)
    e = t.set(**_triggers(sp_pitch=True, sp_roll=True, exp_pitch=True, exp_roll=True))
    if ctx.wait_il(_is(State.ARMED), e, ctx.timing.wait_ms(0)) is None:
        ctx.check("IL-17", "ARMED", "ARMED", state_text(t.latest(IL)), False)
        return
    e = t.set(hands_on=False)
    el = t.wait(EL, lambda x: x["active"] == 1, after=e, within_ms=ctx.timing.wait_ms(0))
    if el is None:
        ctx.check("IL-17", "engage", "ACTIVE", state_text(t.latest(IL)), False)
        return
    t.sleep(ctx.v.hold_ms)
    for name in (EL, AI):
        before = [o for o in t.frames(name, e - 10, el.t_ms) if not o["active"]]
        after = t.frames(name, el.t_ms, el.t_ms + ctx.v.hold_ms)
        ax = "elevator" if name == EL else "aileron"
        if not before or not after:
            ctx.check("IL-17", f"{ax}: surface across the activation", "frames before and after", "missing", False)
            continue
        ref = before[-1]["surface_rad"]
        jump = max(abs(o["surface_rad"] - ref) for o in after)
        ctx.check("IL-17", f"{ax}: largest surface change in {ctx.v.hold_ms:.0f} ms after activation",
                  f"<= {tol * 1e3:.2f} mrad", f"{jump * 1e3:.3f} mrad", jump <= tol)


@scenario("IL-18", "every transition: one event, its reason, the event count, DBC codes")
def il18(ctx: Ctx) -> None:
    t = ctx.t
    ctx.baseline()
    prev = ctx.fresh_il(t.now_ms())
    if prev is None:
        ctx.check("IL-18", "InterlockStatus", "frames", "none", False)
        return
    steps = [
        ("all four triggers", dict(sp_pitch=True, sp_roll=True, exp_pitch=True, exp_roll=True), State.ARMED, Reason.ARMED),
        ("hands off", dict(hands_on=False), State.ACTIVE, Reason.ENGAGED),
        ("EXP roll released", dict(exp_roll=False), State.DECLUTCHED, Reason.EXP_TRIGGER_RELEASED),
    ]
    for what, change, state, reason in steps:
        e = t.set(**change)
        o = ctx.expect_il("IL-18", f"{what}: transition frame at once", e, _is(state), f"{state.name}")
        if o is None:
            return
        n0 = int(prev["event_count"])
        ctx.check("IL-18", f"{what}: reason and event count", f"{reason.name}, events {(n0 + 1) % 256}",
                  state_text(o),
                  o["reason"] == reason and int(o["event_count"]) == (n0 + 1) % 256)
        nxt = ctx.wait_il(lambda x: x.t_ms > o.t_ms, o.t_ms + 0.5, ctx.il_cycle_ms + ctx.timing.wait_ms(0))
        ok = nxt is not None and nxt["reason"] == reason and nxt["event_count"] == o["event_count"]
        ctx.check("IL-18", f"{what}: kept as last reason on the next cycle", f"{reason.name}, events {int(o['event_count'])}",
                  state_text(nxt), ok)
        prev = o
    codec = t.protocol.message("InterlockStatus")
    tables = {s.py_name: set(s.choices or ()) for s in codec.signals if s.py_name in ("state", "reason")}
    frames = t.frames(IL, float("-inf"))
    bad = [o for o in frames if o["state"] not in tables["state"] or o["reason"] not in tables["reason"]]
    ctx.check("IL-18", "state and reason codes are in the DBC value tables", "all frames",
              f"{len(frames) - len(bad)} of {len(frames)} frames", not bad and bool(frames))
    errs = {k: v for k, v in t.target_e2e_errors.items() if v}
    ctx.check("IL-18", "the target's status frames pass their E2E check", "no failures",
              ", ".join(f"{k}: {v}" for k, v in errs.items()) or "none", not errs)


# --- fault injection ---------------------------------------------------------------------------
@scenario("FI-01", "repeated alive counter on the command frames", ("IL-10",))
def fi01(ctx: Ctx) -> None:
    cmd_id = ctx.t.protocol.message("SurfaceCmd").frame_id
    ctx.engage("IL-10")
    _e2e_detect(ctx, "IL-10", "repeated counter", FaultRule("repeat", cmd_id, every=2), "repeat")


@scenario("FI-02", "skipped alive counter values on the command frames", ("IL-10",))
def fi02(ctx: Ctx) -> None:
    t = ctx.t
    cmd_id = t.protocol.message("SurfaceCmd").frame_id
    ctx.engage("IL-10")
    start = t.now_ms()
    t.bus_of("SurfaceCmd").add(FaultRule("skip_counter", cmd_id, every=4, count=4, amount=1))
    ctx.expect_active_for("IL-10", "counter skips one value (a lost frame, E2E profile 1): tolerated", start,
                          16 + ctx.v.hold_ms)
    t.clear_faults()
    jump = ctx.v.e2e_max_delta_counter + 1
    # every second frame jumps: each jump is WRONG_SEQUENCE, and the frame after it, in sequence with
    # the new counter, is SYNC (profile 1 follows a new counter only after its SYNC frames), so no
    # command is valid from the first jump on. Whichever watchdog is first drops the servos: the
    # E2E error limit (at the limit+1-th jump) or the command timeout (from the last valid frame)
    bus = t.bus_of("SurfaceCmd")
    n = ctx.p.e2e_error_limit + 1
    start = t.now_ms()
    rule = bus.add(FaultRule("skip_counter", cmd_id, every=2, amount=jump))
    ctx.wait_il(lambda x: x["state"] != State.ACTIVE, start, 2 * n + ctx.timing.wait_ms(0) + ctx.p.e2e_window_ticks
                + ctx.p.cmd_timeout_ticks)
    bus.remove(rule)
    first = _nth_action(ctx, "SurfaceCmd", "skip_counter", 1, start)
    nth = _nth_action(ctx, "SurfaceCmd", "skip_counter", n, start)
    last = ctx.last_sent_before("SurfaceCmd", first) if first is not None else None
    what = f"counter jumps by {jump + 1} on every second frame"
    if first is None or last is None:
        ctx.check("IL-10", f"{what}: a jumped frame after a valid one", "sent", "none", False)
        return
    stale_at = last + ctx.p.cmd_timeout_ticks + 1
    if nth is None or stale_at < nth:
        ctx.expect_disengage("IL-10", f"{what} (the commands after the first jump are not valid)", last,
                             Reason.COMMAND_STALE, latched=True, nominal_ms=ctx.p.cmd_timeout_ticks + 1)
    else:
        ctx.expect_disengage("IL-10", f"{what} (from jumped frame {n})", nth, Reason.COMMAND_E2E_FAILED,
                             latched=True, nominal_ms=0)


def _masquerade_source(ctx: Ctx, source: str, target: str):
    """Valid frames of ``source`` (its own data id and counter) that all fail ``target``'s CRC."""
    from vsis_hil.protocol.codec import TxChannel

    proto = ctx.t.protocol
    src = proto.message(source)
    tgt = proto.message(target)
    values = {s.py_name: 0 for s in src.signals if s.py_name in src.py_names}
    for bump in range(64):
        if "surface_rad" in values:
            values["surface_rad"] = 1e-5 * bump
        frames = [bytes(src.encode(values, c)) for c in range(COUNTER_MODULO)]
        if all(len(f) != tgt.dlc or frame_crc(tgt.data_id, f) != f[0] for f in frames):
            break
    ch = TxChannel(src)
    return lambda: bytes(ch.encode(values))


@scenario("FI-03", "masquerade: a valid frame of another message on the command id", ("IL-10",))
def fi03(ctx: Ctx) -> None:
    cmd_id = ctx.t.protocol.message("SurfaceCmd").frame_id
    ctx.engage("IL-10")
    src = _masquerade_source(ctx, "ElevatorServoStatus", "SurfaceCmd")
    _e2e_detect(ctx, "IL-10", "ElevatorServoStatus frames on the SurfaceCmd id",
                FaultRule("masquerade", cmd_id, every=2, replacement=src), "masquerade")


@scenario("FI-04", "dropped command frames: short gaps tolerated, a burst disengages", ("IL-09",))
def fi04(ctx: Ctx) -> None:
    t = ctx.t
    p = ctx.p
    cmd_id = t.protocol.message("SurfaceCmd").frame_id
    bus = t.bus_of("SurfaceCmd")
    ctx.engage("IL-09")
    # half the timeout: room for the loops' phase and jitter
    n_ok = max(1, (p.cmd_timeout_ticks - 1) // 2)
    start = t.now_ms()
    for _ in range(3):
        bus.add(FaultRule("drop", cmd_id, count=n_ok))
        t.sleep(n_ok + 10)
    gap = max_gap_ms(t.sent_frames("SurfaceCmd", since_ms=start))
    ctx.require(gap <= p.cmd_timeout_ticks, f"tester's own command gap {gap:.1f} ms exceeded the timeout")
    ctx.expect_active_for("IL-09", f"{n_ok} frame(s) dropped, three times: tolerated", start,
                          3 * (n_ok + 10) + ctx.v.hold_ms)
    n_bad = p.cmd_timeout_ticks + 2
    start = t.now_ms()
    bus.add(FaultRule("drop", cmd_id, count=n_bad))
    t.sleep(n_bad + 1)
    dropped = [f.t_ms for f in list(bus.sent) if f.frame_id == cmd_id and f.action == "dropped" and f.t_ms >= start]
    last = ctx.last_sent_before("SurfaceCmd", dropped[0] if dropped else t.now_ms())
    ctx.expect_disengage("IL-09", f"{n_bad} consecutive frames dropped (from the last valid frame)",
                         last if last is not None else start, Reason.COMMAND_STALE, latched=True,
                         nominal_ms=p.cmd_timeout_ticks + 1)


@scenario("FI-05", "delayed command frames: a small latency tolerated, a long hold-back disengages", ("IL-09",))
def fi05(ctx: Ctx) -> None:
    t = ctx.t
    p = ctx.p
    cmd_id = t.protocol.message("SurfaceCmd").frame_id
    bus = t.bus_of("SurfaceCmd")
    ctx.engage("IL-09")
    start = t.now_ms()
    rule = bus.add(FaultRule("delay", cmd_id, delay_ms=1.0))
    ctx.expect_active_for("IL-09", "every frame 1 ms late: tolerated", start, ctx.v.hold_ms)
    bus.remove(rule)
    t.sleep(5)
    d = p.cmd_timeout_ticks + 3.0
    start = t.now_ms()
    last = ctx.last_sent_before("SurfaceCmd", start + 1e-6)
    bus.add(FaultRule("delay", cmd_id, delay_ms=d))
    ctx.expect_disengage("IL-09", f"frames held back {d:.0f} ms (from the last frame in time)",
                         last if last is not None else start, Reason.COMMAND_STALE, latched=True,
                         nominal_ms=p.cmd_timeout_ticks + 1)
    t.clear_faults()


@scenario("FI-06", "trigger frames from a node that must not send them", ("IL-01",))
def fi06(ctx: Ctx) -> None:
    """The safety pilot holds both triggers; the experimenter's are released. A rogue sender puts
    'held' frames on the experimenter's id: protected with the panel's data id, or the panel's own
    5-byte frame on the 2-byte experimenter id. Neither may arm an axis."""
    from vsis_hil.protocol.codec import TxChannel

    t = ctx.t
    proto = t.protocol
    exp = proto.message("ExperimenterTriggers")
    panel = proto.message("SafetyPilotPanel")
    ctx.baseline()
    e = t.set(sp_pitch=True, sp_roll=True)
    held = {"trigger_pitch": 1, "trigger_roll": 1, "fault_reset": 0}
    own = TxChannel(exp)

    def wrong_id() -> bytes:
        data = bytearray(own.encode(held))
        data[0] = frame_crc(panel.data_id, data)
        return bytes(data)

    sp_frame = TxChannel(panel)
    cases = [("experimenter frames protected with the panel's data id", wrong_id),
             ("the panel's frame on the experimenter's id", lambda: bytes(sp_frame.encode(
                 {"trigger_pitch": 1, "trigger_roll": 1, "disconnect": 0, "column_force_n": 0.0,
                  "wheel_force_n": 0.0})))]
    bus = t.bus_of("ExperimenterTriggers")
    for what, build in cases:
        rogue = bus.add_rogue(RogueSource(exp.frame_id, build, period_ms=5.0))
        start = t.now_ms()
        ctx.hold_il("IL-01", f"{what}: nothing armed", start, lambda x: _armed(0, 0)(x) and x["state"] == State.DECLUTCHED,
                    "armed 0/0, DECLUTCHED", for_ms=max(ctx.v.hold_ms, 2 * ctx.il_cycle_ms))
        ctx.check("IL-01", f"{what}: rogue frames on the bus", ">= 5 frames", f"{rogue.sent} frames", rogue.sent >= 5)
        bus.remove(rogue)
    if t.authenticated("ExperimenterTriggers"):
        # the rogue's last frame waits at the target for an authenticator that never comes; the
        # next genuine frame displaces it, and the station reads as lost in that tick: one genuine
        # cycle first, so the press is judged on a clean stream
        t.sleep(exp.cycle_time_ms or 20)
    e = t.set(exp_pitch=True, exp_roll=True)
    ctx.expect_il("IL-01", "the genuine experimenter presses: ARMED", e, _is(State.ARMED), "ARMED")


@scenario("FI-07", "controller dead: commands and heartbeat stop together", ("IL-09",))
def fi07(ctx: Ctx) -> None:
    ctx.engage("IL-09")
    e = ctx.t.set(commands=False, heartbeat=False)
    last = ctx.last_sent_before("SurfaceCmd", e + 1e-6)
    ctx.expect_disengage("IL-09", "controller silent (stale commands are reported first)", last if last is not None else e,
                         Reason.COMMAND_STALE, latched=True, nominal_ms=ctx.p.cmd_timeout_ticks + 1, applied=e)


@scenario("FI-08", "controller process killed with SIGKILL", ("IL-09",), needs=("realtime", "controller_process"))
def fi08(ctx: Ctx) -> None:
    """A controller process (a stand-in sending commands and heartbeat, or ``vsis-hil node
    controller``) drives the servos; it is killed with SIGKILL while ACTIVE."""
    from vsis_hil.verify.controller import ControllerProcess

    t = ctx.t
    ctx.baseline()
    t.set(commands=False, heartbeat=False)
    proc = ControllerProcess.for_tester(t, ctx.v)
    try:
        t0 = t.now_ms()
        proc.start()
        cmd = t.wait("SurfaceCmd", lambda o: True, after=t0, within_ms=ctx.v.startup_timeout_s * 1000)
        if not ctx.check("IL-09", "controller process on the bus", "SurfaceCmd frames", "flowing" if cmd else "none",
                         cmd is not None):
            return
        t.sleep(ctx.p.e2e_window_ticks + 5)
        # the process's heartbeat is a new sequence at the target: its first frame out of sequence,
        # the next ones SYNC (profile 1); engage once one after them has gone out
        from vsis_hil.protocol.e2e import E2EChecker

        need = E2EChecker(0).sync_frames + 2
        hb_ms = t.protocol.message("Heartbeat_CONTROLLER").cycle_time_ms or 100
        deadline = t.now_ms() + (need + 2) * hb_ms
        while len(t.frames("Heartbeat_CONTROLLER", t0)) < need and t.now_ms() < deadline:
            t.sleep(hb_ms / 4)
        e = t.set(**_triggers(sp_pitch=True, sp_roll=True, exp_pitch=True, exp_roll=True))
        if ctx.wait_il(_is(State.ARMED), e, ctx.timing.wait_ms(0)) is None:
            ctx.check("IL-09", "arm with the controller process", "ARMED", state_text(t.latest(IL)), False)
            return
        e = t.set(hands_on=False)
        if ctx.wait_il(_is(State.ACTIVE), e, ctx.timing.wait_ms(0) + 100) is None:
            ctx.check("IL-09", "engage with the controller process", "ACTIVE", state_text(t.latest(IL)), False)
            return
        t.sleep(20)
        t_kill = proc.kill()
        t.sleep(5)
        seen = t.frames("SurfaceCmd", t0)
        last = max((o.t_ms for o in seen if o.t_ms <= t_kill + 50), default=t_kill)
        ctx.notes.append(f"SIGKILL at {t_kill:.1f} ms, last command seen {last - t_kill:+.1f} ms from it")
        ctx.expect_disengage("IL-09", f"{proc.kind} killed (from its last command frame)", last,
                             Reason.COMMAND_STALE, latched=True, nominal_ms=ctx.p.cmd_timeout_ticks + 1)
    finally:
        proc.close()
        t.set(commands=True, heartbeat=True)


@scenario("FI-09", "bus error frames while ACTIVE", ("IL-09",))
def fi09(ctx: Ctx) -> None:
    """Error frames are neither commands nor E2E failures: ACTIVE holds while valid commands keep
    coming, and a stale command is still detected in time while error frames continue."""
    from vsis_hil.errors import BusError

    t = ctx.t
    bus = t.bus_of("SurfaceCmd")
    try:
        bus.send_error_frame()
    except BusError as err:
        ctx.skip("IL-09", "error frames", f"the interface cannot send error frames: {err}")
        ctx.skip("IL-09", "bus-off", "needs a physical bus and a CAN controller")
        return
    ctx.engage("IL-09")
    rogue = bus.add_rogue(RogueSource(0, lambda: b"", period_ms=1.0, error_frame=True))
    start = t.now_ms()
    ctx.expect_active_for("IL-09", "an error frame every 1 ms, commands valid: stays ACTIVE", start, ctx.v.hold_ms)
    e = t.set(commands=False)
    last = ctx.last_sent_before("SurfaceCmd", e + 1e-6)
    ctx.expect_disengage("IL-09", "commands stopped among the error frames", last if last is not None else e,
                         Reason.COMMAND_STALE, latched=True, nominal_ms=ctx.p.cmd_timeout_ticks + 1, applied=e)
    bus.remove(rogue)
    ctx.check("IL-09", "error frames put on the bus", ">= hold time", f"{bus.error_frames_sent} frames",
              bus.error_frames_sent >= ctx.v.hold_ms * 0.5)
    ctx.skip("IL-09", "bus-off", "needs a physical bus and a CAN controller")


@scenario("FI-10", "controller heartbeat replaced by an impostor, or reporting FAULT", ("IL-11",))
def fi10(ctx: Ctx) -> None:
    from vsis_hil.protocol.codec import TxChannel
    from vsis_hil.protocol.contract import NodeState

    t = ctx.t
    proto = t.protocol
    hb = proto.message("Heartbeat_CONTROLLER")
    plant_hb = TxChannel(proto.message("Heartbeat_PLANT"))
    ctx.engage("IL-11")
    e = t.set(heartbeat=False)
    last = ctx.last_sent_before("Heartbeat_CONTROLLER", e + 1e-6)
    rogue = t.bus_of("Heartbeat_CONTROLLER").add_rogue(RogueSource(
        hb.frame_id, lambda: bytes(plant_hb.encode({"node_state": int(NodeState.RUNNING)})), period_ms=20.0))
    ctx.expect_disengage("IL-11", "Heartbeat_PLANT frames on the controller's heartbeat id (from its last own)",
                         last if last is not None else e, Reason.CONTROLLER_HEARTBEAT_LOST, latched=True,
                         nominal_ms=ctx.p.heartbeat_timeout_ticks + 1, applied=e)
    t.bus_of("Heartbeat_CONTROLLER").remove(rogue)
    ctx.engage("IL-11")
    e = t.set(controller_state="FAULT")
    last = ctx.last_sent_before("Heartbeat_CONTROLLER", e)
    ctx.expect_disengage("IL-11", "heartbeat reports FAULT (from its last RUNNING heartbeat)", last if last is not None else e,
                         Reason.CONTROLLER_HEARTBEAT_LOST, latched=True, nominal_ms=ctx.p.heartbeat_timeout_ticks + 1,
                         applied=e)
