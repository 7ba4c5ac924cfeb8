"""What the console knows of the run: every frame of the DBC it hears, checked and decoded.

:class:`ConsoleModel` takes raw frames (``frame(bus, frame_id, data)``) from any source, checks
each protected one with its own E2E checker (as any receiver would: the counts are the errors the
console sees on the bus), keeps the latest valid frame of each message (decoded with the protocol's
codec when the page asks for it), the
node heartbeats, the interlock's transitions (the event list, the disengage reasons), every setting
frame and acknowledgement on the bus (so the values in force follow any experimenter station's
applied transactions, this console's or another's), and the frame timing. :meth:`sample` takes one
row of the strips from the latest values; the page gets rows and status through :meth:`snapshot`.

:class:`BusMonitor` feeds a model from open python-can buses on one receive thread; it never
sends.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from typing import Any, Callable, Mapping

from vsis_hil.console.settings import ACK_NAMES, COMMIT_ID
from vsis_hil.protocol.dbc import Protocol
from vsis_hil.protocol.e2e import E2EChecker, E2EOutcome
from vsis_hil.protocol.contract import default_contract

__all__ = ["ConsoleModel", "BusMonitor", "INTERLOCK_STATES", "INTERLOCK_REASONS", "other_station"]

_RAD2DEG = 180.0 / math.pi
_CONTRACT = default_contract()
_NODE_STATE_NAMES = {int(s): s.name for s in _CONTRACT.NodeState}
_SETTING_NAMES = {int(s): s.name for s in _CONTRACT.SettingId}
_HB_NODES = dict(_CONTRACT.heartbeat_nodes)
#: reasons that end an engagement (DBC InterlockStatus.Reason): what the page lists as disengages
_DISENGAGE = {"SP_TRIGGER_RELEASED", "EXP_TRIGGER_RELEASED", "SP_DISCONNECT", "COMMAND_STALE",
              "COMMAND_E2E_FAILED", "CONTROLLER_HEARTBEAT_LOST", "SERVO_FAULT", "OVERPOWERED",
              "SP_PANEL_LOST", "EXP_STATION_LOST"}


def _value_table(protocol: Protocol, message: str, signal: str) -> dict[int, str]:
    """A DBC value table (``VAL_``) of ``message.signal`` as {value: name}."""
    db = protocol.bus(protocol.bus_of(message)).db
    choices = db.get_message_by_name(message).get_signal_by_name(signal).choices or {}
    return {int(k): str(v) for k, v in choices.items()}


_OK, _SYNC, _LOST = E2EOutcome.OK, E2EOutcome.SYNC, E2EOutcome.LOST
#: the lock-step clock's stop frame
_STOP = (0xFFFFFFFF).to_bytes(4, "little")
#: messages handled as they arrive (the others are kept raw until the page asks)
_SPECIAL = {"Clock", "InterlockStatus", "VssSetting", "VssSettingAck"}

INTERLOCK_STATES: dict[int, str] = {}
INTERLOCK_REASONS: dict[int, str] = {}


class _Rate:
    """Arrivals of one message over the last ``window_s``: rate and the longest gap."""

    __slots__ = ("times", "window_s")

    def __init__(self, window_s: float = 1.0) -> None:
        self.times: collections.deque = collections.deque()
        self.window_s = window_s

    def add(self, t: float) -> None:
        self.times.append(t)
        while self.times and self.times[0] < t - self.window_s:
            self.times.popleft()

    def summary(self, now: float) -> dict:
        ts = [t for t in self.times if t >= now - self.window_s]
        if len(ts) < 2:
            return {"hz": len(ts) / self.window_s, "max_gap_ms": None, "p50_gap_ms": None}
        gaps = sorted(b - a for a, b in zip(ts, ts[1:]))
        return {"hz": len(ts) / self.window_s, "max_gap_ms": gaps[-1] * 1e3,
                "p50_gap_ms": gaps[len(gaps) // 2] * 1e3}


class ConsoleModel:
    """The console's picture of the run, fed frame by frame; thread-safe.

    Parameters
    ----------
    protocol : the compiled DBC.
    initial : the settings in force at the start (DBC name -> value), from the configuration.
    task : the rate-of-climb task (``command_m_s(t)``, ``active(t)``, ``band_frac``) or None.
    roc_offset_m_s : the trim rate of climb the task's command is flown about.
    dt_s : the bus's tick (lock-step: the clock frame's tick -> simulated time).
    history_s : how much of the strips the model keeps.
    sample_hz : rows of the strips per second (:meth:`sample`'s caller keeps the pace).
    clock : the wall clock (monotonic, s).
    """

    def __init__(self, protocol: Protocol, initial: Mapping[str, float], *, task=None, roc_offset_m_s: float = 0.0,
                 dt_s: float = 0.001, history_s: float = 60.0, sample_hz: float = 25.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.protocol = protocol
        self.lock = threading.Lock()
        self.clock = clock
        self.task = task
        self.roc_offset = roc_offset_m_s
        self.dt_s = dt_s
        self.sample_hz = sample_hz
        if not INTERLOCK_STATES:
            INTERLOCK_STATES.update(_value_table(protocol, "InterlockStatus", "State"))
            INTERLOCK_REASONS.update(_value_table(protocol, "InterlockStatus", "Reason"))
        self._codecs = {b: dict(protocol.bus(b).by_id) for b in protocol.buses}
        self._by_name = {c.name: c for b in protocol.buses for c in protocol.bus(b).by_id.values()}
        self._lookup: dict[tuple[str, int], tuple] = {}
        #: message -> the latest valid frame's bytes; its decoded values, once asked for
        self._raw: dict[str, bytes] = {}
        self._decoded: dict[str, tuple[bytes, dict]] = {}
        self._last_tick: int | None = None
        self.e2e: dict[str, dict[str, int]] = {}
        self.frames: dict[str, int] = {b: 0 for b in protocol.buses}
        self.unknown_frames = 0
        self.heartbeats: dict[str, tuple[str, float]] = {}
        self.events: collections.deque = collections.deque(maxlen=300)
        self.disengages: collections.deque = collections.deque(maxlen=50)
        self.acks: collections.deque = collections.deque(maxlen=100)
        self.in_force: dict[str, float] = dict(initial)
        self.in_force_since: dict[str, str] = {k: "configuration" for k in initial}
        #: setting frames seen since the last COMMIT: sequence -> (setting id, value)
        self._staged_seen: dict[int, tuple[int, float]] = {}
        #: COMMIT frames waiting for their answer: sequence -> the transaction's (id, value) pairs
        self._commits: dict[int, list[tuple[int, float]]] = {}
        self._setting_frames: dict[int, tuple[int, float]] = {}
        self._rows: collections.deque = collections.deque(maxlen=max(10, int(history_s * sample_hz)))
        self._row_seq = 0
        self._rates = {"SurfaceCmd": _Rate(), "Clock": _Rate(), "ElevatorServoStatus": _Rate()}
        self._t_run0: float | None = None
        self._interlock_key = None
        self._clock_stopped = False
        self.created = clock()
        #: the pitch-rate reference replayed from the bus (:mod:`vsis_hil.console.reference`), once known
        self.pitch_reference = None
        #: listeners of each acknowledgement (the station's transaction bookkeeping)
        self.on_ack: list[Callable[[dict], None]] = []

    # -- frames ----------------------------------------------------------------------------------------
    def frame(self, bus: str, frame_id: int, data: bytes, t: float | None = None) -> None:
        """One frame heard on ``bus``; never raises. The cyclic 1 kHz frames are checked and kept
        raw (decoded when the page needs them); the event-like ones are handled at once."""
        entry = self._lookup.get((bus, frame_id))
        with self.lock:
            self.frames[bus] = self.frames.get(bus, 0) + 1
            if entry is None:
                entry = self._learn(bus, frame_id)
                if entry is None:
                    self.unknown_frames += 1
                    return
            codec, checker, rate, special = entry
            if len(data) != codec.dlc:
                self.unknown_frames += 1
                return
            name = codec.name
            if rate is not None or checker is not None:
                t = self.clock() if t is None else t
            if checker is not None:
                outcome = checker.check(data, t)
                if outcome is not _OK:
                    if outcome is _SYNC:
                        return
                    counts = self.e2e.setdefault(name, {})
                    counts[outcome.name] = counts.get(outcome.name, 0) + 1
                    if outcome is not _LOST:
                        return
            self._raw[name] = data
            if rate is not None:
                rate.add(t)
                if self._t_run0 is None and name == "SurfaceCmd":
                    # real time: the controller commands from its loop's first tick on
                    self._t_run0 = t
            if not special:
                return
            if name == "Clock":
                if data == _STOP:
                    self._clock_stopped = True
                    self._event("run", "lock-step clock stopped: the run has ended")
                return
            values = self._get(name)
            ack = None
            if name.startswith("Heartbeat_"):
                node = _HB_NODES[frame_id]
                state = _NODE_STATE_NAMES.get(int(values["node_state"]), str(values["node_state"]))
                self.heartbeats[node] = (state, self.clock() if t is None else t)
            elif name == "InterlockStatus":
                self._interlock(values)
            elif name == "VssSetting":
                self._setting(values)
            elif name == "VssSettingAck":
                ack = self._ack(values)
        if ack is not None:
            for cb in list(self.on_ack):
                cb(ack)

    def _learn(self, bus: str, frame_id: int):
        """The lookup entry of a frame id first heard: (codec, E2E checker, rate, handled at once)."""
        codec = self._codecs.get(bus, {}).get(frame_id)
        if codec is None:
            return None
        checker = E2EChecker(codec.data_id, timeout_s=math.inf, clock=self.clock) if codec.protected else None
        special = codec.name in _SPECIAL or codec.name.startswith("Heartbeat_")
        entry = self._lookup[(bus, frame_id)] = (codec, checker, self._rates.get(codec.name), special)
        return entry

    def _get(self, name: str) -> dict | None:
        """The latest valid values of ``name`` (decoded once per new frame)."""
        data = self._raw.get(name)
        if data is None:
            return None
        cached = self._decoded.get(name)
        if cached is not None and cached[0] is data:
            return cached[1]
        codec = self._by_name[name]
        values = codec.decode(data)
        self._decoded[name] = (data, values)
        return values

    def heard(self, name: str) -> bool:
        """Whether a valid frame of message ``name`` has come in."""
        with self.lock:
            return name in self._raw

    @property
    def latest(self) -> dict[str, dict]:
        """Every message's latest valid values, decoded."""
        with self.lock:
            return {n: self._get(n) for n in self._raw}

    def _tick(self) -> int | None:
        data = self._raw.get("Clock")
        if data is None or data == _STOP:
            return self._last_tick
        self._last_tick = int.from_bytes(data[:4], "little")
        return self._last_tick

    def sim_time(self) -> float | None:
        """Seconds into the run: lock-step, the clock's tick; real time, since the first
        ``SurfaceCmd`` the console heard (the controller's loop sends one every tick from its
        first), up to the last one (the time stops when the run does)."""
        tick = self._tick()
        if tick is not None:
            return tick * self.dt_s
        if self._t_run0 is not None:
            # up to the last frame heard (plus a rate's gap): the time stops when the run does
            last = self._rates["SurfaceCmd"].times
            now = self.clock()
            if last and now > last[-1] + 0.1:
                now = last[-1]
            return now - self._t_run0
        return None

    def _event(self, kind: str, text: str, **extra: Any) -> None:
        t = self.sim_time()
        self.events.append({"t": None if t is None else round(t, 3), "kind": kind, "text": text, **extra})

    def _interlock(self, v: dict) -> None:
        key = (int(v["state"]), int(v["reason"]), int(v["event_count"]))
        if key == self._interlock_key:
            return
        old = self._interlock_key
        self._interlock_key = key
        state = INTERLOCK_STATES.get(key[0], str(key[0]))
        reason = INTERLOCK_REASONS.get(key[1], str(key[1]))
        arms = f"armed pitch {int(v['armed_pitch'])}, roll {int(v['armed_roll'])}"
        self._event("interlock", f"{state}: {reason} ({arms})", state=state, reason=reason)
        if old is not None and reason in _DISENGAGE:
            t = self.sim_time()
            self.disengages.append({"t": None if t is None else round(t, 3), "reason": reason, "state": state})

    def _setting(self, v: dict) -> None:
        sid, seq, value = int(v["setting_id"]), int(v["sequence"]), float(v["value"])
        self._setting_frames[seq] = (sid, value)
        if sid == COMMIT_ID:
            self._commits[seq] = list(self._staged_seen.values())
            self._staged_seen = {}
        else:
            self._staged_seen[seq] = (sid, value)

    def _ack(self, v: dict) -> dict | None:
        sid, seq, status = int(v["setting_id"]), int(v["sequence"]), int(v["status"])
        sname = _SETTING_NAMES.get(sid, str(sid))
        status_name = ACK_NAMES.get(status, str(status))
        sent = self._setting_frames.get(seq)
        value = sent[1] if sent is not None and sent[0] == sid else None
        reason = _ACK_REASONS.get(status_name, "")
        t = self.sim_time()
        ack = {"t": None if t is None else round(t, 3), "sequence": seq, "setting": sname, "value": value,
               "status": status_name, "reason": reason}
        if sid == COMMIT_ID:
            items = self._commits.pop(seq, [])
            names = [_SETTING_NAMES.get(i, str(i)) for i, _ in items]
            ack["items"] = names
            if status_name == "APPLIED":
                when = f"applied at t = {t:.2f} s" if t is not None else "applied"
                for i, val in items:
                    n = _SETTING_NAMES.get(i)
                    if n is not None:
                        self.in_force[n] = val
                        self.in_force_since[n] = when
                ack["reason"] = "applied: " + (", ".join(f"{n} = {val:g}" for n, (_, val) in zip(names, items))
                                               or "nothing of the law's")
            else:
                ack["reason"] = "transaction not applied: " + (reason or status_name)
        self.acks.append(ack)
        self._event("setting", f"{sname} seq {seq}: {status_name}" + (f" ({ack['reason']})" if ack["reason"] else ""))
        return ack

    def note(self, kind: str, text: str, **extra: Any) -> None:
        """An event from the console itself (a refused input, a trigger pressed)."""
        with self.lock:
            self._event(kind, text, **extra)

    # -- the strips ------------------------------------------------------------------------------------
    def sample(self) -> dict | None:
        """Take one row of the strips from the latest values (None before the run has a time)."""
        with self.lock:
            t = self.sim_time()
            if t is None:
                return None
            get = self._get
            air2 = get("SensorAirData2") or {}
            rates = get("SensorRates") or {}
            stick = get("Stick") or {}
            cmd = get("SurfaceCmd") or {}
            il = get("InterlockStatus") or {}
            row: dict[str, Any] = {"i": self._row_seq, "t": round(t, 3)}
            roc = air2.get("roc_m_s")
            row["roc"] = _r(roc)
            if self.task is not None:
                active = bool(self.task.active(t))
                row["roc_cmd"] = _r(self.task.command_m_s(t) + self.roc_offset) if active else None
                row["band"] = _r(self.task.band_frac * abs(self.task.command_m_s(t))) if active else None
            q = rates.get("q_rad_s")
            p = rates.get("p_rad_s")
            row["q"] = _r(q, _RAD2DEG)
            if self.pitch_reference is not None:
                elev = get("ElevatorServoStatus") or {}
                air = get("SensorAirData") or {}
                row["qref"] = _r(self.pitch_reference.step(
                    t, stick_deg=stick.get("pitch_deg"), hands_on=bool(stick.get("hands_on", 0)), q_rad_s=q,
                    active=bool(elev.get("active", 0)), tas_m_s=air.get("tas_m_s"), settings=self.in_force), _RAD2DEG)
            row["p"] = _r(p, _RAD2DEG)
            sp, sr = stick.get("pitch_deg"), stick.get("roll_deg")
            row["sp"], row["sr"] = _r(sp), _r(sr)
            for short, axis, cmd_key, rate, st in (("de", "Elevator", "de_cmd_rad", q, sp),
                                                   ("da", "Aileron", "da_cmd_rad", p, sr)):
                status = get(f"{axis}ServoStatus") or {}
                aux = get(f"{axis}ServoAux") or {}
                ach = status.get("surface_rad")
                row[f"{short}_cmd"] = _r(cmd.get(cmd_key), _RAD2DEG)
                row[f"{short}_srv"] = _r(status.get("servo_rad"), _RAD2DEG)
                row[f"{short}_ach"] = _r(ach, _RAD2DEG)
                up, dn = aux.get("headroom_up_rad"), aux.get("headroom_down_rad")
                row[f"{short}_hi"] = _r(None if ach is None or up is None else ach + up, _RAD2DEG)
                row[f"{short}_lo"] = _r(None if ach is None or dn is None else ach - dn, _RAD2DEG)
                sat = bool(status.get("saturated", 0))
                row[f"{short}_sat"] = int(sat)
                # the combined flag (saturated while the pilot's input opposes the present rate)
                row[f"{short}_comb"] = int(sat and st is not None and rate is not None and st * rate < 0)
                row[f"{short}_act"] = int(status.get("active", 0))
            row["il"] = INTERLOCK_STATES.get(int(il["state"]), "") if il else None
            self._row_seq += 1
            self._rows.append(row)
            return row

    def rows_since(self, index: int) -> list[dict]:
        with self.lock:
            if not self._rows or index >= self._row_seq:
                return []
            first = self._rows[0]["i"]
            return list(self._rows)[max(0, index - first):]

    def status(self) -> dict:
        """Everything but the strips: interlock, heartbeats, settings in force, acks, events, timing."""
        now = self.clock()
        with self.lock:
            il = self._get("InterlockStatus")
            interlock = None
            if il:
                interlock = {"state": INTERLOCK_STATES.get(int(il["state"]), str(il["state"])),
                             "reason": INTERLOCK_REASONS.get(int(il["reason"]), str(il["reason"])),
                             "armed_pitch": int(il["armed_pitch"]), "armed_roll": int(il["armed_roll"]),
                             "fault_latched": int(il["fault_latched"]), "event_count": int(il["event_count"])}
            axes = {}
            for axis in ("Elevator", "Aileron"):
                st = self._get(f"{axis}ServoStatus") or {}
                aux = self._get(f"{axis}ServoAux") or {}
                axes[axis.lower()] = {"engaged": int(st.get("engaged", 0)), "active": int(st.get("active", 0)),
                                      "saturated": int(st.get("saturated", 0)), "fault": int(st.get("fault", 0)),
                                      "actuator_model": aux.get("actuator_model")}
            in_force = dict(self.in_force)
            model = axes["elevator"]["actuator_model"]
            if model is not None and "ACTUATOR_MODEL" in in_force:
                # the servos report the model they run: that is the value in force
                in_force["ACTUATOR_MODEL"] = float(model)
            timing = {name: r.summary(now) for name, r in self._rates.items()}
            t = self.sim_time()
            return {
                "t": None if t is None else round(t, 3),
                "tick": self._tick(),
                "run_ended": self._clock_stopped,
                "interlock": interlock,
                "axes": axes,
                "heartbeats": {n: {"state": s, "age_s": round(now - ts, 2)} for n, (s, ts) in self.heartbeats.items()},
                "in_force": in_force,
                "in_force_since": dict(self.in_force_since),
                "acks": list(self.acks)[-20:],
                "events": list(self.events)[-60:],
                "disengages": list(self.disengages),
                "e2e": {k: dict(v) for k, v in self.e2e.items()},
                "e2e_total": sum(sum(v.values()) for v in self.e2e.values()),
                "frames": dict(self.frames),
                "timing": timing,
                "rows": self._row_seq,
            }


#: what each acknowledgement status means for the page (the frame carries the code only)
_ACK_REASONS = {
    "STAGED": "", "APPLIED": "",
    "REJECTED_RANGE": "a value outside the law's range, or a combination the law cannot realise",
    "REJECTED_UNKNOWN": "a setting the controller does not know",
    "REJECTED_STATE": "nothing staged to commit",
    "REJECTED_E2E": "the controller received a corrupted or out-of-sequence setting frame",
}


def _r(v, scale: float = 1.0, nd: int = 4):
    if v is None:
        return None
    x = float(v) * scale
    return round(x, nd) if math.isfinite(x) else None


def _deep_buffer(sock, nbytes: int = 8 << 20) -> None:
    """Let the kernel queue seconds of the buses' traffic for the monitor, so a console starved
    of CPU for a moment hears every frame late rather than loses some (root may exceed the
    system's rmem_max; others get what it allows)."""
    import socket

    for opt in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
        if opt is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, opt, nbytes)
            return
        except OSError:
            continue


class BusMonitor:
    """A receive thread feeding ``model`` from open buses (name -> python-can bus); sends nothing.

    On SocketCAN and udp_multicast it reads the frames straight from the buses' sockets (the bus
    runner's links, no ``can.Message`` per frame), waiting on all of them at once; on other
    interfaces it polls python-can's ``recv``."""

    def __init__(self, model: ConsoleModel, buses: Mapping[str, Any]) -> None:
        from vsis_hil.nodes.bridge import raw_link

        self.model = model
        self.buses = dict(buses)
        self._links = {n: raw_link(b) for n, b in self.buses.items()}
        for link in self._links.values():
            if link is not None:
                _deep_buffer(link.sock)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="console-rx", daemon=True)

    def start(self) -> "BusMonitor":
        self._thread.start()
        return self

    def _run(self) -> None:
        import select

        from vsis_hil.mcaplog.recorder import FLAG_ERROR, FLAG_EXTENDED, FLAG_REMOTE
        from vsis_hil.nodes.bridge import ECHO

        skip = FLAG_ERROR | FLAG_EXTENDED | FLAG_REMOTE  # formats no DBC message has
        frame = self.model.frame
        socks = {link.sock: (n, link) for n, link in self._links.items() if link is not None}
        polled = [(n, b) for n, b in self.buses.items() if self._links[n] is None]
        while not self._stop.is_set():
            try:
                if socks:
                    ready, _, _ = select.select(list(socks), [], [], 0.02 if polled else 0.1)
                    for sock in ready:
                        name, link = socks[sock]
                        while (f := link.recv()) is not None:
                            if f is ECHO or f[2] & skip:
                                continue
                            frame(name, f[0], f[1])
                for name, bus in polled:
                    msg = bus.recv(timeout=0.0 if socks else 0.05)
                    while msg is not None:
                        if not (msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id):
                            frame(name, msg.arbitration_id, bytes(msg.data))
                        msg = bus.recv(timeout=0.0)
            except (OSError, ValueError):  # a bus that went away: nothing more to hear
                return

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        for link in self._links.values():
            if link is not None:
                link.close()


def other_station(model, seconds: float) -> bool:
    """Whether another experimenter station is on the bus: its heartbeat or triggers within ``seconds``."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if model.heard("Heartbeat_EXP_STATION") or model.heard("ExperimenterTriggers"):
            return True
        time.sleep(0.02)
    return False
