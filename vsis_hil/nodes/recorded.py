"""The plant replaced by a recording, and live nodes whose messages a recording supplies.

:class:`RecordedPlantNode` stands where the 6-DOF plant node stands in a bench run (the DBC node
PLANT, on both buses): instead of simulating the aircraft it sends, at each tick, the recorded
frames of that tick (sensors, and whatever else the recording supplies: stick, servo status,
crew triggers, settings), so the controller, the servo emulators and the crew stations run
against recorded flight data in any time mode and placement the bench has. The frames go out
as values on the node's own alive counters (the router encodes and protects them as any node's):
a recording from another simulator has no counters of ours.

It also watches the run for the replay's report: the live ``SurfaceCmd`` frames, and whether the
servos were active as the controller saw it (from the live servos, or from the recorded servo
status when the recording supplies it), tick by tick, and when each sensor message was sent, from
which the age of the controller's sensor data follows.

:class:`WithoutMessages` wraps a live node so that it does not send the messages the recording
supplies (a recorded stick replaces the stick node's, recorded triggers the panel's); the node
still runs and sends the rest, its heartbeats included.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from vsis_hil.nodes.base import Inbox, NodeLogic, diag_due
from vsis_hil.nodes.plant import SENSOR_FRAMES

__all__ = ["RecordedPlantNode", "WithoutMessages", "STATUS_MESSAGES"]

#: the servo status messages the controller reads (surface position, active, saturated)
STATUS_MESSAGES = ("ElevatorServoStatus", "AileronServoStatus", "RudderServoStatus")


class RecordedPlantNode(NodeLogic):
    """Sends a recording's frames tick by tick in place of the plant.

    Parameters
    ----------
    schedule : mapping of int to sequence of (str, tuple)
        Tick of the run -> the messages to send then, each as its record (values in the codec's
        ``fields`` order, as :meth:`~vsis_hil.protocol.codec.MessageCodec.decode_record` gives).
    n_ticks : int
        Ticks of the run (the watch arrays' length).
    rudder_servo : bool
        The run has a rudder servo (its status is watched as well).
    truth_every_ticks : int
        ``/plant/truth`` (the recorded readings, for the bench's measures and figure) every N ticks.
    """

    name = "plant"
    dbc_nodes = ("PLANT",)
    peers = ("CONTROLLER", "SERVO_ELEV")

    def __init__(self, schedule: Mapping[int, Sequence[tuple[str, tuple]]], n_ticks: int, *,
                 rudder_servo: bool = False, truth_every_ticks: int = 10) -> None:
        self.schedule = schedule
        self.n_ticks = int(n_ticks)
        self.truth_every = truth_every_ticks
        self.supplied = frozenset(name for frames in schedule.values() for name, _ in frames)
        status = [m for m in STATUS_MESSAGES[:3 if rudder_servo else 2]]
        #: status messages the live servos send (the recording's own are known without listening)
        self.status_live = tuple(m for m in status if m not in self.supplied)
        self.status_all = tuple(status)
        consumes = {"SurfaceCmd": "fbw"}
        consumes.update({m: "fbw" for m in self.status_live})
        self.consumes = consumes

    def init(self, ctx) -> None:
        super().init(ctx)
        n = self.n_ticks + 2
        proto = ctx.protocol
        #: the live commands by the tick they were sent at (NaN: none)
        self.cmd = np.full((n, 3), np.nan)
        cmd = proto.message("SurfaceCmd").index
        self._ix_cmd = (cmd["de_cmd_rad"], cmd["da_cmd_rad"], cmd["dr_cmd_rad"])
        #: the servos active as the controller sees them at each tick (elevator and aileron)
        self.active = np.zeros(n, dtype=bool)
        self.surface = np.full((n, 3), np.nan)
        st = proto.message("ElevatorServoStatus").index
        self._ix_surface, self._ix_active = st["surface_rad"], st["active"]
        #: sensor message -> ticks it was sent at
        self.sent_ticks: dict[str, list[int]] = {m: [] for m in SENSOR_FRAMES}
        self._latest_status: dict[str, tuple] = {}
        self._readings: dict[str, float] = {}
        self._fields = {m: proto.message(m).fields for m in SENSOR_FRAMES}
        self._status_sent: dict[str, tuple] = {}
        self.frames_sent = 0

    def step(self, tick: int, inbox: Inbox) -> Mapping[str, tuple]:
        record = inbox.record
        if inbox.fresh.get("SurfaceCmd") and tick >= 1:
            c = record("SurfaceCmd")
            i, j, k = self._ix_cmd
            self.cmd[tick - 1] = (c[i], c[j], c[k])
        # what the controller sees at this tick: the status sent before it
        latest = self._latest_status
        for m in self.status_live:
            r = record(m)
            if r is not None:
                latest[m] = r
        latest.update(self._status_sent)
        self._status_sent = {}
        el, ai = latest.get("ElevatorServoStatus"), latest.get("AileronServoStatus")
        if tick < self.active.size:
            self.active[tick] = bool(el and ai and el[self._ix_active] and ai[self._ix_active])
            for a, m in enumerate(self.status_all):
                r = latest.get(m)
                if r is not None:
                    self.surface[tick, a] = r[self._ix_surface]
        out: dict[str, tuple] = {}
        for name, rec in self.schedule.get(tick, ()):
            out[name] = rec
            sent = self.sent_ticks.get(name)
            if sent is not None:
                sent.append(tick)
                self._readings.update(zip(self._fields[name], rec))
            elif name in STATUS_MESSAGES:
                self._status_sent[name] = rec
        self.frames_sent += len(out)
        if diag_due(tick, self.truth_every) and self._readings:
            truth = dict(self._readings)
            s = self.surface[min(tick, self.surface.shape[0] - 1)]
            for a, key in enumerate(("de_rad", "da_rad", "dr_rad")):
                if np.isfinite(s[a]):
                    truth[key] = float(s[a])
            self.ctx.log("/plant/truth", truth)
        return out

    def sensor_age_ticks(self, message: str, first: int, last: int) -> np.ndarray:
        """Age, in ticks, of the controller's newest ``message`` at each tick of ``first..last``
        (a frame sent at tick ``j`` is read at ``j + 1``: age 1 at best); NaN before the first."""
        ticks = np.arange(first, last + 1)
        sent = np.asarray(self.sent_ticks.get(message, ()), dtype=np.int64)
        if not sent.size or not ticks.size:
            return np.full(ticks.size, np.nan)
        idx = np.searchsorted(sent, ticks, side="left") - 1  # the last frame sent before the tick
        age = np.where(idx >= 0, ticks - sent[np.clip(idx, 0, None)], -1).astype(float)
        age[idx < 0] = np.nan
        return age

    def finish(self) -> dict:
        return {"recorded_frames_sent": self.frames_sent, "supplied_messages": sorted(self.supplied)}


class WithoutMessages(NodeLogic):
    """A live node that leaves out the messages in ``drop`` (the recording sends those)."""

    def __init__(self, inner: NodeLogic, drop) -> None:
        self.inner = inner
        self.drop = frozenset(drop)
        self.name = inner.name
        self.dbc_nodes = inner.dbc_nodes
        self.consumes = inner.consumes
        self.peers = inner.peers
        self.dropped = 0

    def heartbeat_messages(self) -> tuple[str, ...]:
        return self.inner.heartbeat_messages()

    def init(self, ctx) -> None:
        super().init(ctx)
        self.inner.init(ctx)

    def step(self, tick: int, inbox: Inbox):
        out = self.inner.step(tick, inbox)
        if not out or self.drop.isdisjoint(out):
            return out
        kept = {k: v for k, v in out.items() if k not in self.drop}
        self.dropped += len(out) - len(kept)
        return kept

    def finish(self) -> dict:
        summary = dict(self.inner.finish() or {})
        summary["left_to_the_recording"] = sorted(self.drop)
        return summary

    def __getattr__(self, name: str) -> Any:
        # the wrapped node's own figures and state (read by the bench's summaries)
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)
