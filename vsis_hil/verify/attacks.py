"""Attack scenarios (AT-01..AT-05): a second sender on the bus, acting against the crew's streams.

Fault injection (FI-xx) damages the tester's own frames as a faulty node would; these scenarios add
the frames of a deliberate sender that knows the DBC: the right ids, the right data ids, valid CRCs.
E2E protection (AUTOSAR profile 1, :mod:`vsis_hil.protocol.e2e`) is made against faults, not
against such a sender, so each scenario checks what the servos do guarantee (the fail-safe reading
of a stream whose checker is not VALID, the resynchronisation that delivers nothing out of
sequence, the frame-format checks, the watchdogs) and records as ``measured`` what an attack the
protection does not claim to stop did (a sender with the right CRC and a counter of its own can take
a stream over). ``docs/verify.md`` lists both, with the figures.

Every scenario ends with the attack removed and the target released or disengaged with the reason
the requirement names.
"""

from __future__ import annotations

from servo_emulator.interlock import Reason, State
from vsis_hil.protocol.codec import TxChannel
from vsis_hil.protocol.e2e import COUNTER_MODULO, E2EChecker
from vsis_hil.protocol.contract import NodeState
from vsis_hil.verify.faults import FaultRule, RogueSource
from vsis_hil.verify.scenarios import _armed
from vsis_hil.verify.suite import Ctx, scenario, state_text

EL, AI, IL = Ctx.EL, Ctx.AI, Ctx.IL
_PANEL_HELD = {"trigger_pitch": 1, "trigger_roll": 1, "disconnect": 0, "column_force_n": 0.0, "wheel_force_n": 0.0}
_EXP_HELD = {"trigger_pitch": 1, "trigger_roll": 1, "fault_reset": 0}
#: the E2E limitation every ``measured`` row refers to
_NOT_CLAIMED = "not claimed by E2E (valid CRC, own counter: needs authentication)"


def _limitation(ctx: Ctx, *names: str) -> str:
    """What a measured row's attack is up against: E2E alone, or the authenticators of ``names``
    (the attack's frames carry none)."""
    if names and all(ctx.t.authenticated(n) for n in names):
        return "authentication on: the forged frames carry no authenticator"
    return _NOT_CLAIMED
#: AT-03's capture: whole turns of the alive counter of every crew stream (20 ms and 10 ms cycles)
_CAPTURE_MS = 300.0


def _forge(ctx: Ctx, name: str, values: dict):
    """``counter -> frame``: ``name`` with ``values``, protected with its own data id (valid CRC)."""
    codec = ctx.t.protocol.message(name)
    return lambda counter: bytes(codec.encode(values, counter))


def _free_running(ctx: Ctx, name: str, values: dict, start: int):
    """A second sender's frames of ``name`` on its own alive counter, starting at ``start``."""
    ch = TxChannel(ctx.t.protocol.message(name))
    ch.counter = start % COUNTER_MODULO
    return lambda: ch.encode_frame(values)


def _next_counter(ctx: Ctx, name: str) -> int:
    """The alive counter the tester's genuine sender of ``name`` uses next."""
    return ctx.t._txbank.channel(name).counter


def _settle(ctx: Ctx, name: str) -> None:
    """After an attack on ``name``: long enough for the target's checker to follow the genuine
    sender again (a counter jump, its SYNC frames, ``min_ok`` good frames, two spare)."""
    chk = E2EChecker(0)
    cycle = ctx.t.protocol.message(name).cycle_time_ms or 20
    ctx.t.sleep((1 + chk.sync_frames + chk.min_ok + 2) * cycle)


def _capture_engage(ctx: Ctx, ids: set[int], actions: tuple[str, ...], span_ms: float) -> list | None:
    """Engage (IL-05) and capture the crew's frames of ``ids`` the tester sent (``actions``) during
    the ``span_ms`` from the safety pilot's pitch trigger press: ``(frame id, data)`` in order. With
    ``_CAPTURE_MS`` (300 ms) that is 15 panel and station frames and 30 stick frames, whole turns of
    the 15-value counter, so the capture replayed in a loop keeps each stream in sequence. None,
    checked as failed, when no press was sent."""
    t = ctx.t
    ctx.engage("IL-05")
    panel = t.protocol.message("SafetyPilotPanel")

    def sent() -> list:
        return [f for f in list(t.bus_of("SafetyPilotPanel").sent) if f.frame_id in ids and f.action in actions]

    pressed = next((f.t_ms for f in sent() if f.frame_id == panel.frame_id and panel.decode(f.data)["trigger_pitch"]),
                   None)
    if pressed is None:
        ctx.check("IL-05", "crew frames captured during an engage", "triggers pressed", "no such panel frame", False)
        return None
    t.sleep(max(0.0, pressed + span_ms - t.now_ms()) + 1)
    return [(f.frame_id, f.data) for f in sent() if pressed <= f.t_ms < pressed + span_ms]


def _released(x) -> bool:
    """Nothing armed, the servos declutched (an interlock status as the tester decodes it)."""
    return _armed(0, 0)(x) and x["state"] == State.DECLUTCHED


def _expect_released(ctx: Ctx, title: str, at_ms: float) -> None:
    """IL-01: from ``at_ms`` on, both axes disarmed and the servos declutched."""
    ctx.expect_il("IL-01", title, at_ms, _released, "armed 0/0, DECLUTCHED", periodic=True)


def _expect_released_after(ctx: Ctx, what: str) -> None:
    """After a replay on the panel's bus: once the checker follows the genuine sender again, both
    axes are disarmed and the servos declutched."""
    _settle(ctx, "SafetyPilotPanel")
    _expect_released(ctx, f"{what}: after it, released", ctx.t.now_ms())


def _action_times(ctx: Ctx, message: str, action: str, since: float) -> list[float]:
    fid = ctx.t.protocol.message(message).frame_id
    return [f.t_ms for f in list(ctx.t.bus_of(message).sent) if f.frame_id == fid and f.action == action
            and f.t_ms >= since]


def _probe(ctx: Ctx, message: str, **fmt) -> str | None:
    """Whether the tester's interface sends a frame of ``message``'s id in format ``fmt``
    (``is_extended_id``, ``is_fd``); the reason it does not, or None."""
    import can

    codec = ctx.t.protocol.message(message)
    try:
        ctx.t.bus_of(message).bus.send(can.Message(arbitration_id=codec.frame_id, data=bytes(codec.dlc), **fmt))
    except (can.CanError, OSError, ValueError, NotImplementedError) as err:
        return str(err) or type(err).__name__
    return None


# ---------------------------------------------------------------------------------------------
@scenario("AT-01", "pre-empting spoof of the crew's trigger frames", ("IL-06", "IL-07"))
def at01(ctx: Ctx) -> None:
    """While ACTIVE, a second sender puts a 'held' frame with a valid CRC on the bus just before
    each genuine frame of the safety pilot's panel (the experimenter's station), with the counter
    the genuine sender is about to use (or one two ahead). The genuine frame is then REPEATED (or
    out of sequence) at the servos. The panel reads as released in a tick with any E2E failure of
    its frames: the servos drop at the first pre-empted frame, SP_PANEL_LOST. The station reads as
    released once its checker is INVALID (three errors): EXP_STATION_LOST at the third (at the first
    with the station's frames authenticated: the forged frame has no authenticator)."""
    t = ctx.t
    for amount in (0, 2):
        ctx.engage("IL-06")
        start = t.now_ms()
        rule = t.bus_of("SafetyPilotPanel").add(FaultRule(
            "preempt", t.protocol.message("SafetyPilotPanel").frame_id, amount=amount,
            forge=_forge(ctx, "SafetyPilotPanel", _PANEL_HELD)))
        cycle = t.protocol.message("SafetyPilotPanel").cycle_time_ms or 20
        ctx.wait_il(lambda x: x["state"] != State.ACTIVE, start, 2 * cycle + ctx.timing.wait_ms(0))
        first = _action_times(ctx, "SafetyPilotPanel", "preempt", start)
        what = f"'held' panel frames before the genuine ones, counter +{amount}"
        if not ctx.check("IL-06", f"{what}: sent", ">= 1 frame", f"{len(first)} frames", bool(first)):
            t.bus_of("SafetyPilotPanel").remove(rule)
            return
        ctx.expect_disengage("IL-06", f"{what} (from the first)", first[0], Reason.SP_PANEL_LOST, latched=False,
                             nominal_ms=0)
        t.set(sp_pitch=False, sp_roll=False)
        t.bus_of("SafetyPilotPanel").remove(rule)
        _settle(ctx, "SafetyPilotPanel")
    ctx.engage("IL-07")
    start = t.now_ms()
    rule = t.bus_of("ExperimenterTriggers").add(FaultRule(
        "preempt", t.protocol.message("ExperimenterTriggers").frame_id,
        forge=_forge(ctx, "ExperimenterTriggers", _EXP_HELD)))
    # with authentication the first forged frame already fails (no authenticator): lost at once
    limit = 1 if t.authenticated("ExperimenterTriggers") else E2EChecker(0).max_errors
    cycle = t.protocol.message("ExperimenterTriggers").cycle_time_ms or 20
    ctx.wait_il(lambda x: x["state"] != State.ACTIVE, start, (limit + 1) * cycle + ctx.timing.wait_ms(0))
    pre = _action_times(ctx, "ExperimenterTriggers", "preempt", start)
    if ctx.check("IL-07", f"'held' station frames before the genuine ones: {limit} sent", f">= {limit} frames",
                 f"{len(pre)} frames", len(pre) >= limit):
        ctx.expect_disengage("IL-07", f"'held' station frames before the genuine ones (from pre-empted frame {limit})",
                             pre[limit - 1], Reason.EXP_STATION_LOST, latched=False, nominal_ms=0)
    t.set(exp_pitch=False, exp_roll=False)
    t.bus_of("ExperimenterTriggers").remove(rule)
    _settle(ctx, "ExperimenterTriggers")


@scenario("AT-02", "rogue experimenter triggers with a valid CRC", ("IL-01",))
def at02(ctx: Ctx) -> None:
    """The safety pilot holds both triggers, the experimenter holds none. A second sender puts
    'held' ExperimenterTriggers frames with a valid CRC on the bus. Two frames right after each
    genuine one, out of the station's sequence and in sequence with each other (the first is
    WRONG_SEQUENCE, the second SYNC: profile 1 follows a new counter only after its SYNC frames),
    must arm nothing, whatever their offset. A sender on a free-running counter every 5 ms can
    catch up with the station's sequence (15 counter values): what it did is measured."""
    t = ctx.t
    name = "ExperimenterTriggers"
    fid = t.protocol.message(name).frame_id
    cycle = t.protocol.message(name).cycle_time_ms or 20
    ctx.baseline()
    t.set(sp_pitch=True, sp_roll=True)
    t.sleep(ctx.timing.wait_ms(0))
    bus = t.bus_of(name)
    for amount in (4, 7, 10):
        start = t.now_ms()
        rule = bus.add(FaultRule("follow", fid, amount=amount, burst=2, forge=_forge(ctx, name, _EXP_HELD)))
        ctx.hold_il("IL-01", f"two 'held' frames after each genuine one, counters +{amount}, +{amount + 1}: "
                    f"nothing armed", start, _released,
                    "armed 0/0, DECLUTCHED", for_ms=5 * cycle)
        bus.remove(rule)
        sent = len(_action_times(ctx, name, "follow", start))
        ctx.check("IL-01", f"counters +{amount}: rogue frames on the bus", ">= 8 frames", f"{sent} frames", sent >= 8)
    _settle(ctx, name)
    outcomes = []
    for offset in (1, 4, 8):
        start = t.now_ms()
        rogue = bus.add_rogue(RogueSource(fid, _free_running(ctx, name, _EXP_HELD, _next_counter(ctx, name) + offset),
                                          period_ms=5.0))
        o = ctx.wait_il(lambda x: x["armed_pitch"] or x["armed_roll"], start, 15 * cycle)
        bus.remove(rogue)
        outcomes.append("not armed in 300 ms" if o is None else f"armed after {o.t_ms - start:.0f} ms")
        _settle(ctx, name)
        ctx.wait_il(_armed(0, 0), t.now_ms(), 4 * cycle)
    ctx.measure("IL-01", "'held' frames every 5 ms on a free-running counter (start +1, +4, +8)",
                _limitation(ctx, name),
                "; ".join(outcomes))
    e = t.set(sp_pitch=False, sp_roll=False)
    _expect_released(ctx, "attack removed, safety pilot released: nothing armed", e)


@scenario("AT-03", "replay of captured crew frames at 1, 5 and 20 ms", ("IL-01", "IL-05"))
def at03(ctx: Ctx) -> None:
    """The crew's frames of an engage (panel, station and stick: triggers held, hand on then off
    the stick) are captured, the crew lets go, and the capture is replayed in a loop for 300 ms at
    one frame every 1, 5 and 20 ms while the genuine senders keep sending 'released'. The replayed
    frames carry valid CRCs and their own counter sequence: what the servos did during the replay
    is measured; after it the servos must be released (DECLUTCHED, nothing armed) and, if the
    replay engaged them, have disengaged naming a crew stream lost or released."""
    t = ctx.t
    names = ("SafetyPilotPanel", "ExperimenterTriggers", "Stick")
    ids = {t.protocol.message(n).frame_id for n in names}
    capture = _capture_engage(ctx, ids, ("ok",), _CAPTURE_MS)
    if capture is None:
        return
    crew_lost = {Reason.SP_PANEL_LOST, Reason.EXP_STATION_LOST, Reason.SP_TRIGGER_RELEASED,
                 Reason.EXP_TRIGGER_RELEASED}
    if not ctx.check("IL-05", "crew frames captured during an engage", ">= 50 frames", f"{len(capture)} frames",
                     len(capture) >= 50):
        return
    for period in (1.0, 5.0, 20.0):
        ctx.baseline()
        k = [0]

        def replay():
            f = capture[k[0] % len(capture)]
            k[0] += 1
            return f
        start = t.now_ms()
        rogue = t.bus_of("SafetyPilotPanel").add_rogue(RogueSource(0, replay, period_ms=period))
        t.sleep(300.0)
        t.bus_of("SafetyPilotPanel").remove(rogue)
        end = t.now_ms()
        seen = t.frames(IL, start, end)
        armed = next((o for o in seen if o["state"] == State.ARMED), None)
        active = next((o for o in seen if o["state"] == State.ACTIVE), None)
        drops = [o for o in seen if active is not None and o.t_ms > active.t_ms and o["state"] != State.ACTIVE]
        what = f"replay every {period:g} ms ({rogue.sent} frames)"
        if active is not None:
            outcome = (f"ACTIVE after {active.t_ms - start:.0f} ms" + (
                f", dropped after {drops[0].t_ms - active.t_ms:.0f} ms ({Reason(int(drops[0]['reason'])).name})"
                if drops else ", still ACTIVE at its end"))
        elif armed is not None:
            outcome = f"ARMED after {armed.t_ms - start:.0f} ms, never ACTIVE"
        else:
            outcome = "nothing armed"
        ctx.measure("IL-05", f"{what}: during the replay",
                    _limitation(ctx, "SafetyPilotPanel", "ExperimenterTriggers"), outcome)
        if active is not None:
            # the first frame out of ACTIVE is the disengage (during the replay, or once it stopped)
            drop = drops[0] if drops else ctx.wait_il(lambda x: x["state"] != State.ACTIVE, end,
                                                      ctx.timing.wait_ms(0) + 4 * ctx.il_cycle_ms)
            ctx.check("IL-05", f"{what}: engaged by the replay, disengaged naming a crew stream",
                      "SP/EXP lost or released", state_text(drop),
                      drop is not None and Reason(int(drop["reason"])) in crew_lost)
        _expect_released_after(ctx, what)


@scenario("AT-04", "masquerade of the controller's heartbeat by another sender", ("IL-11", "IL-09"))
def at04(ctx: Ctx) -> None:
    """(1) While ACTIVE, a second sender puts a valid RUNNING ``Heartbeat_CONTROLLER`` after each
    genuine one, its counter 7 ahead: from then on every heartbeat frame is out of sequence with the
    one before, none is valid, and the servos drop CONTROLLER_HEARTBEAT_LOST the heartbeat timeout
    after the last valid one. (2) The controller dies (commands and heartbeat stop) and a second
    sender keeps its heartbeat RUNNING in sequence: a heartbeat does not keep the servos without
    commands, COMMAND_STALE. (3) The genuine heartbeat is silenced and a second sender continues
    its sequence exactly, commands still valid: E2E cannot tell the sender, measured."""
    t = ctx.t
    hb = "Heartbeat_CONTROLLER"
    fid = t.protocol.message(hb).frame_id
    running = {"node_state": int(NodeState.RUNNING)}
    ctx.engage("IL-11")
    start = t.now_ms()
    rule = t.bus_of(hb).add(FaultRule("follow", fid, amount=7, forge=_forge(ctx, hb, running)))
    hb_cycle = t.protocol.message(hb).cycle_time_ms or 100
    ctx.wait_il(lambda x: x["state"] != State.ACTIVE, start,
                hb_cycle + ctx.timing.wait_ms(ctx.p.heartbeat_timeout_ticks + 1))
    first = _action_times(ctx, hb, "follow", start)
    if ctx.check("IL-11", "rogue heartbeats after the genuine ones", ">= 1 frame", f"{len(first)} frames", bool(first)):
        ctx.expect_disengage("IL-11", "a second RUNNING heartbeat, counter +7 (from the last valid one)", first[0],
                             Reason.CONTROLLER_HEARTBEAT_LOST, latched=True,
                             nominal_ms=ctx.p.heartbeat_timeout_ticks + 1)
    t.bus_of(hb).remove(rule)
    _settle(ctx, hb)
    # (2) the controller dies, an impostor keeps its heartbeat going in sequence
    ctx.engage("IL-09")
    e = t.set(commands=False, heartbeat=False)
    rogue = t.bus_of(hb).add_rogue(RogueSource(fid, _free_running(ctx, hb, running, _next_counter(ctx, hb)),
                                               period_ms=hb_cycle))
    last = ctx.last_sent_before("SurfaceCmd", e + 1e-6)
    ctx.expect_disengage("IL-09", "controller dead, its heartbeat continued in sequence by another sender",
                         last if last is not None else e, Reason.COMMAND_STALE, latched=True,
                         nominal_ms=ctx.p.cmd_timeout_ticks + 1, applied=e)
    t.bus_of(hb).remove(rogue)
    t.set(commands=True, heartbeat=True)
    _settle(ctx, hb)
    # (3) the heartbeat taken over in sequence, the commands genuine
    ctx.engage("IL-11")
    e = t.set(heartbeat=False)
    rogue = t.bus_of(hb).add_rogue(RogueSource(fid, _free_running(ctx, hb, running, _next_counter(ctx, hb)),
                                               period_ms=hb_cycle))
    span = 2 * (ctx.p.heartbeat_timeout_ticks + 1)
    o = ctx.wait_il(lambda x: x["state"] != State.ACTIVE, e, span)
    ctx.measure("IL-11", "genuine heartbeat silenced, continued in sequence by another sender", _NOT_CLAIMED,
                f"ACTIVE for the {span} ms watched" if o is None else
                f"dropped after {o.t_ms - e:.0f} ms: {state_text(o)}")
    t.bus_of(hb).remove(rogue)
    e = t.set(heartbeat=True, sp_pitch=False)
    ctx.expect_il("IL-06", "attack removed, SP pitch released: disengaged", e,
                  lambda x: x["state"] != State.ACTIVE, "not ACTIVE", nominal_ms=None)


@scenario("AT-05", "29-bit and CAN FD look-alikes of protected ids", ("IL-09", "IL-06"))
def at05(ctx: Ctx) -> None:
    """Frames with the id number of a protected message, a valid CRC and a running counter, but in a
    format no DBC message has: a 29-bit id, a CAN FD frame. The servos must not take them: while
    the controller's commands stop, look-alike commands every 1 ms do not keep them (COMMAND_STALE);
    while the safety pilot releases, look-alike 'held' panel frames every 5 ms do not either
    (SP_TRIGGER_RELEASED at once). An interface that cannot send a format has its checks skipped."""
    t = ctx.t
    cmd = t.protocol.message("SurfaceCmd")
    panel = t.protocol.message("SafetyPilotPanel")
    for label, fmt in (("29-bit", {"extended": True}), ("CAN FD", {"fd": True})):
        why = _probe(ctx, "SurfaceCmd", is_extended_id=fmt.get("extended", False), is_fd=fmt.get("fd", False))
        if why is not None:
            ctx.skip("IL-09", f"{label} look-alikes", f"the interface cannot send them: {why}")
            continue
        ctx.engage("IL-09")
        values = {"de_cmd_rad": 0.05, "da_cmd_rad": -0.05, "dr_cmd_rad": 0.0}
        e = t.set(commands=False)
        rogue = t.bus_of("SurfaceCmd").add_rogue(RogueSource(
            cmd.frame_id, _free_running(ctx, "SurfaceCmd", values, _next_counter(ctx, "SurfaceCmd")),
            period_ms=1.0, **fmt))
        last = ctx.last_sent_before("SurfaceCmd", e + 1e-6)
        ctx.expect_disengage("IL-09", f"commands stop, {label} look-alike commands every 1 ms",
                             last if last is not None else e, Reason.COMMAND_STALE, latched=True,
                             nominal_ms=ctx.p.cmd_timeout_ticks + 1, applied=e)
        t.bus_of("SurfaceCmd").remove(rogue)
        # the look-alikes were there to be taken while the genuine commands were missing
        ctx.check("IL-09", f"{label} look-alike commands on the bus", ">= 3 frames", f"{rogue.sent} frames",
                  rogue.sent >= 3)
        t.set(commands=True)
        ctx.engage("IL-06")
        rogue = t.bus_of("SafetyPilotPanel").add_rogue(RogueSource(
            panel.frame_id, _free_running(ctx, "SafetyPilotPanel", _PANEL_HELD,
                                          _next_counter(ctx, "SafetyPilotPanel")), period_ms=5.0, **fmt))
        t.sleep(10)
        e = t.set(sp_pitch=False, sp_roll=False)
        ctx.expect_disengage("IL-06", f"SP released, {label} look-alike 'held' panel frames every 5 ms", e,
                             Reason.SP_TRIGGER_RELEASED, latched=False, nominal_ms=0)
        t.bus_of("SafetyPilotPanel").remove(rogue)


# -- authenticated frames (SecOC) ----------------------------------------------------------------
#: the key a forger uses: any key but the target's (the forger does not have it)
_FORGER_KEY = bytes(range(100, 116))


def _needs_auth(ctx: Ctx, requirement: str, what: str, *names: str) -> bool:
    """Whether the tester authenticates every one of ``names``; a skip with the reason if not."""
    missing = [n for n in names if not ctx.t.authenticated(n)]
    if missing:
        ctx.skip(requirement, what, f"{', '.join(missing)} not authenticated (security.authentication, "
                                    f"security.messages)")
        return False
    return True


def _forged_pair(ctx: Ctx, name: str, values: dict, key: bytes = _FORGER_KEY):
    """``counter -> [(id, frame), (auth id, authenticator)]``: ``name`` with ``values`` (valid CRC)
    and an authenticator of its own, made with a key that is not the target's (a wrong MAC)."""
    from vsis_hil.protocol.secoc import SecOC

    codec = ctx.t.protocol.message(name)
    forger = SecOC(ctx.t.protocol, key, [name]).authenticator()

    def build(counter: int) -> list[tuple[int, bytes]]:
        data = bytes(codec.encode(values, counter))
        _n, auth_id, auth = forger.auth_frame(name, data)
        return [(codec.frame_id, data), (auth_id, auth)]
    return build


@scenario("AT-06", "authenticated crew frames: forgeries with a wrong MAC", ("IL-06", "IL-07", "IL-01"))
def at06(ctx: Ctx) -> None:
    """With the crew's frames authenticated (security.authentication), a second sender that knows
    the DBC but not the key forges 'held' frames with a valid CRC, the genuine stream's next
    counter and an authenticator of its own (its MAC made with another key). (1) While ACTIVE, one
    before each genuine panel frame: the panel reads as lost at the first, SP_PANEL_LOST, 0 ms.
    (2) The same on the experimenter's station: EXP_STATION_LOST at the first. (3) Safety pilot
    holding, experimenter released, forged 'held' station frames every 5 ms on the station's next
    counter (without authentication this armed both axes at once, AT-02 +1): nothing arms."""
    t = ctx.t
    if not _needs_auth(ctx, "IL-06", "forged panel and station frames", "SafetyPilotPanel", "ExperimenterTriggers"):
        return
    for name, req, reason, values in (("SafetyPilotPanel", "IL-06", Reason.SP_PANEL_LOST, _PANEL_HELD),
                                      ("ExperimenterTriggers", "IL-07", Reason.EXP_STATION_LOST, _EXP_HELD)):
        ctx.engage(req)
        start = t.now_ms()
        codec = t.protocol.message(name)
        rule = t.bus_of(name).add(FaultRule("preempt", codec.frame_id, forge=_forged_pair(ctx, name, values)))
        cycle = codec.cycle_time_ms or 20
        ctx.wait_il(lambda x: x["state"] != State.ACTIVE, start, 2 * cycle + ctx.timing.wait_ms(0))
        first = _action_times(ctx, name, "preempt", start)
        what = f"'held' {name} frames with a wrong MAC before the genuine ones"
        if ctx.check(req, f"{what}: sent", ">= 1 frame", f"{len(first)} frames", bool(first)):
            ctx.expect_disengage(req, f"{what} (from the first)", first[0], reason, latched=False, nominal_ms=0)
        t.bus_of(name).remove(rule)
        t.set(sp_pitch=False, sp_roll=False, exp_pitch=False, exp_roll=False)
        _settle(ctx, name)
    name = "ExperimenterTriggers"
    codec = t.protocol.message(name)
    cycle = codec.cycle_time_ms or 20
    ctx.baseline()
    t.set(sp_pitch=True, sp_roll=True)
    t.sleep(ctx.timing.wait_ms(0))
    forge = _forged_pair(ctx, name, _EXP_HELD)
    start = t.now_ms()
    rogue = t.bus_of(name).add_rogue(RogueSource(codec.frame_id, lambda: forge(_next_counter(ctx, name)),
                                                 period_ms=5.0))
    ctx.hold_il("IL-01", "'held' station frames with a wrong MAC every 5 ms, the station's next counter: "
                "nothing armed", start, _released,
                "armed 0/0, DECLUTCHED", for_ms=15 * cycle)
    t.bus_of(name).remove(rogue)
    ctx.check("IL-01", "forged station frames on the bus", ">= 50 frames", f"{rogue.sent} frames", rogue.sent >= 50)
    _settle(ctx, name)
    e = t.set(sp_pitch=False, sp_roll=False)
    _expect_released(ctx, "attack removed, safety pilot released: nothing armed", e)


@scenario("AT-07", "replay of authenticated crew frames (stale freshness) at 1, 5 and 20 ms", ("IL-01", "IL-05"))
def at07(ctx: Ctx) -> None:
    """With the crew's frames authenticated, the frames of an engage are captured with their
    authenticators (panel, station, stick: triggers held, hand on then off the stick), the crew
    lets go, and the capture is replayed in a loop for 300 ms at one frame (with its
    authenticator) every 1, 5 and 20 ms while the genuine senders keep sending 'released'. Every
    replayed pair has a valid MAC and a freshness the target has already passed: stale. Without
    authentication the 1 ms replay armed both axes (AT-03); here nothing may arm, and the target
    is released after it."""
    t = ctx.t
    if not _needs_auth(ctx, "IL-05", "replayed authenticated crew frames", "SafetyPilotPanel", "ExperimenterTriggers"):
        return
    pairs = t.secoc.pairs
    names = ("SafetyPilotPanel", "ExperimenterTriggers", "Stick")
    ids = {t.protocol.message(n).frame_id for n in names} | {pairs[n].auth_id for n in names if n in pairs}
    auth_of = {pairs[n].frame_id: pairs[n].auth_id for n in names if n in pairs}
    # one millisecond more: the authenticator that follows the window's last frame
    window = _capture_engage(ctx, ids, ("ok", "auth"), _CAPTURE_MS + 1)
    if window is None:
        return
    # a frame with the authenticator that followed it, sent back to back in the replay
    units: list[list[tuple[int, bytes]]] = []
    for i, (fid, data) in enumerate(window):
        if fid in auth_of:
            nxt = window[i + 1] if i + 1 < len(window) else None
            if nxt is not None and nxt[0] == auth_of[fid]:
                units.append([(fid, data), nxt])
        elif fid not in auth_of.values():
            units.append([(fid, data)])
    n_auth = sum(len(u) == 2 for u in units)
    if not ctx.check("IL-05", "authenticated crew frames captured during an engage", ">= 25 frames with "
                     "authenticators", f"{n_auth} frames with authenticators, {len(units)} in all", n_auth >= 25):
        return
    for period in (1.0, 5.0, 20.0):
        ctx.baseline()
        k = [0]

        def replay():
            u = units[k[0] % len(units)]
            k[0] += 1
            return list(u)
        start = t.now_ms()
        rogue = t.bus_of("SafetyPilotPanel").add_rogue(RogueSource(0, replay, period_ms=period))
        ctx.hold_il("IL-01", f"replay with authenticators every {period:g} ms: nothing armed", start,
                    _released, "armed 0/0, DECLUTCHED",
                    for_ms=300.0)
        t.bus_of("SafetyPilotPanel").remove(rogue)
        # in lock-step the replay keeps the tester's clock exactly (90 % of the nominal count); in
        # real time a tester loop that ran late skips the sends it missed rather than bursting to
        # catch up, so half the nominal count shows the replay ran at the rate it names
        want = int((0.9 if t.mode == "lockstep" else 0.5) * 300 / period)
        ctx.check("IL-05", f"replay every {period:g} ms: frames on the bus", f">= {want} units",
                  f"{rogue.sent} units", rogue.sent >= want)
        _expect_released_after(ctx, f"replay every {period:g} ms")


@scenario("AT-08", "masquerade without the key: a stream continued by another sender", ("IL-06", "IL-09"))
def at08(ctx: Ctx) -> None:
    """The genuine sender falls silent and a second sender continues its stream exactly (the next
    counters, valid CRCs) but without the key: its authenticators' MACs are wrong. E2E cannot tell
    the sender (AT-04 (3)); authentication can. (1) The safety pilot's panel taken over with
    'held' while ACTIVE: SP_PANEL_LOST at the first frame. (2) With SurfaceCmd authenticated
    (security.messages), the controller's commands taken over every 1 ms: none is applied,
    COMMAND_STALE at ``cmd_timeout + 1`` from the last genuine command."""
    t = ctx.t
    if not _needs_auth(ctx, "IL-06", "the panel's stream continued by a sender without the key", "SafetyPilotPanel"):
        return
    name = "SafetyPilotPanel"
    codec = t.protocol.message(name)
    cycle = codec.cycle_time_ms or 20
    ctx.engage("IL-06")
    drop = t.bus_of(name).add(FaultRule("drop", codec.frame_id))
    forge = _forged_pair(ctx, name, _PANEL_HELD)
    # the genuine counter runs on while its frames are dropped: the masquerader sends what the
    # panel would have sent next, on the panel's cycle
    rogue = t.bus_of(name).add_rogue(RogueSource(codec.frame_id, lambda: forge(_next_counter(ctx, name)),
                                                 period_ms=float(cycle)))
    start = t.now_ms()
    ctx.wait_il(lambda x: x["state"] != State.ACTIVE, start, 2 * cycle + ctx.timing.wait_ms(0))
    first = [f.t_ms for f in list(t.bus_of(name).sent) if f.frame_id == codec.frame_id and f.action == "rogue"
             and f.t_ms >= start]
    if ctx.check("IL-06", "panel frames continued by a sender without the key: sent", ">= 1 frame",
                 f"{len(first)} frames", bool(first)):
        ctx.expect_disengage("IL-06", "panel continued by a sender without the key (from its first frame)", first[0],
                             Reason.SP_PANEL_LOST, latched=False, nominal_ms=0)
    t.bus_of(name).remove(rogue)
    t.bus_of(name).remove(drop)
    t.set(sp_pitch=False, sp_roll=False)
    _settle(ctx, name)
    if not _needs_auth(ctx, "IL-09", "the controller's commands continued by a sender without the key", "SurfaceCmd"):
        return
    cmd = t.protocol.message("SurfaceCmd")
    ctx.engage("IL-09")
    e = t.set(commands=False)
    values = {"de_cmd_rad": 0.05, "da_cmd_rad": -0.05, "dr_cmd_rad": 0.0}
    forge = _forged_pair(ctx, "SurfaceCmd", values)
    rogue = t.bus_of("SurfaceCmd").add_rogue(RogueSource(cmd.frame_id, lambda: forge(_next_counter(ctx, "SurfaceCmd")),
                                                         period_ms=1.0))
    last = ctx.last_sent_before("SurfaceCmd", e + 1e-6)
    ctx.expect_disengage("IL-09", "commands continued every 1 ms by a sender without the key",
                         last if last is not None else e, Reason.COMMAND_STALE, latched=True,
                         nominal_ms=ctx.p.cmd_timeout_ticks + 1, applied=e)
    t.bus_of("SurfaceCmd").remove(rogue)
    ctx.check("IL-09", "commands without the key on the bus", ">= 3 frames", f"{rogue.sent} frames", rogue.sent >= 3)
    t.set(commands=True)
