"""The crew's nodes: the evaluation pilot's stick, the safety-pilot panel, the experimenter station.

They script what a flight-test crew does (DESIGN 2.2, issue "bench" item 3): the safety pilot and
the experimenter press their triggers per axis, the evaluation pilot initiates hands-off, then flies
the task; the experimenter changes settings during the run, each as ``VssSetting`` frames followed
by a ``COMMIT``. Any of them can be replaced by a real device on the bus.
"""

from __future__ import annotations

from typing import Mapping, Sequence

from vsis_hil.nodes.base import Inbox, NodeLogic, send_schedule
from vsis_hil.stick import StickObservation, StickSource
from vsis_hil.task import RocTaskParams


class StickNode(NodeLogic):
    """The evaluation pilot: a stick source flying the task from what the pilot sees."""

    name = "stick"
    dbc_nodes = ("STICK",)
    peers = ("CONTROLLER",)

    def __init__(self, source: StickSource, task: RocTaskParams, *, roc_offset_m_s: float = 0.0) -> None:
        self.source = source
        self.task = task
        self.roc_offset = roc_offset_m_s
        self.consumes = {"SensorAirData2": "sim", "SensorAttitude": "sim"}

    def init(self, ctx) -> None:
        super().init(ctx)
        self.cycle, self.phase = send_schedule(ctx.protocol, "Stick", ctx.dt_s)
        self.value = (0.0, 0.0, True)
        # positions in the inbox's records: the pilot's two readings without a dict per tick
        self._i_roc = ctx.protocol.message("SensorAirData2", "sim").index["roc_m_s"]
        self._i_phi = ctx.protocol.message("SensorAttitude", "sim").index["phi_rad"]

    def step(self, tick: int, inbox: Inbox) -> Mapping[str, Mapping[str, float]]:
        t = tick * self.ctx.dt_s
        air = inbox.record("SensorAirData2")
        att = inbox.record("SensorAttitude")
        roc = air[self._i_roc] if air else 0.0
        phi = att[self._i_phi] if att else 0.0
        cmd = self.task.command_m_s(t) + self.roc_offset
        phi_cmd = self.task.bank_command_rad(t)
        obs = StickObservation(roc_error_m_s=cmd - roc, roc_command_m_s=cmd, phi_error_rad=phi_cmd - phi,
                               phi_command_rad=phi_cmd, task_active=self.task.active(t))
        self.value = self.source.step(t, obs)
        if tick % self.cycle != self.phase:
            return {}
        pq, pr, hands = self.value
        return {"Stick": {"pitch_deg": pq, "roll_deg": pr, "hands_on": int(hands)}}


def _held(t: float, on: float | None, off: float | None) -> bool:
    return on is not None and t >= on and (off is None or t < off)


class PanelNode(NodeLogic):
    """The safety pilot's panel: both triggers from ``triggers_s`` until ``release_s``."""

    name = "panel"
    dbc_nodes = ("SP_PANEL",)
    consumes: dict = {}

    def __init__(self, triggers_s: float | None, release_s: float | None = None,
                 disconnect_s: float | None = None, disconnect_hold_s: float = 0.5) -> None:
        self.triggers_s = triggers_s
        self.release_s = release_s
        self.disconnect_s = disconnect_s
        self.disconnect_hold_s = disconnect_hold_s

    def init(self, ctx) -> None:
        super().init(ctx)
        self.cycle, self.phase = send_schedule(ctx.protocol, "SafetyPilotPanel", ctx.dt_s)

    def step(self, tick: int, inbox: Inbox) -> Mapping[str, Mapping[str, float]]:
        if tick % self.cycle != self.phase:
            return {}
        t = tick * self.ctx.dt_s
        held = int(_held(t, self.triggers_s, self.release_s))
        disc = self.disconnect_s is not None and self.disconnect_s <= t < self.disconnect_s + self.disconnect_hold_s
        return {"SafetyPilotPanel": {"trigger_pitch": held, "trigger_roll": held, "disconnect": int(disc),
                                     "column_force_n": 0.0, "wheel_force_n": 0.0}}


class ExperimenterNode(NodeLogic):
    """The experimenter station: triggers, and settings changes at given times."""

    name = "experimenter"
    dbc_nodes = ("EXP_STATION",)

    def __init__(self, triggers_s: float | None, changes: Sequence[tuple[float, str, float]] = (),
                 release_s: float | None = None) -> None:
        self.triggers_s = triggers_s
        self.release_s = release_s
        self.consumes = {"VssSettingAck": "fbw", "InterlockStatus": "fbw"}
        # group changes at the same time into one transaction: stage each, then COMMIT
        by_time: dict[float, list[tuple[str, float]]] = {}
        for t, name, value in sorted(changes, key=lambda c: c[0]):
            by_time.setdefault(float(t), []).append((name, float(value)))
        self.transactions = sorted(by_time.items())

    def init(self, ctx) -> None:
        super().init(ctx)
        self.cycle, self.phase = send_schedule(ctx.protocol, "ExperimenterTriggers", ctx.dt_s)
        gap = max(1, round((ctx.protocol.message("VssSetting").min_interval_ms or 10) / (ctx.dt_s * 1000)))
        self.queue: list[tuple[int, dict]] = []
        setting_id = ctx.protocol.contract.SettingId
        seq = 0
        for t, items in self.transactions:
            k = round(t / ctx.dt_s)
            for name, value in items:
                self.queue.append((k, {"setting_id": int(setting_id[name]), "value": value, "sequence": seq % 256}))
                seq += 1
                k += gap
            self.queue.append((k, {"setting_id": int(setting_id.COMMIT), "value": 0.0, "sequence": seq % 256}))
            seq += 1
        self.acks: list[dict] = []

    def step(self, tick: int, inbox: Inbox) -> Mapping[str, Mapping[str, float]]:
        out: dict[str, dict] = {}
        for a in inbox.events.get("VssSettingAck", ()):
            self.acks.append({**a, "tick": tick})
        if self.queue and self.queue[0][0] <= tick:
            out["VssSetting"] = self.queue.pop(0)[1]
        if tick % self.cycle == self.phase:
            held = int(_held(tick * self.ctx.dt_s, self.triggers_s, self.release_s))
            out["ExperimenterTriggers"] = {"trigger_pitch": held, "trigger_roll": held, "fault_reset": 0}
        return out

    def finish(self) -> dict:
        return {"setting_acks": list(self.acks)}
