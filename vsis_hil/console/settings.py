"""The settings the console edits, and the transaction the page stages before it commits.

The contract is the protocol's: the DBC's ``VssSetting.SettingId`` value table names the settings,
the law's :class:`~vsis_hil.control.params.VssSettings` gives their ranges and units (what the
controller checks at run time), and the servos' ``ACTUATOR_MODEL`` is 0 or 1. A value the bus would
refuse is refused here, when it is staged, with the reason the controller would give, and it is
never staged: a commit sends only values that passed, so the console never sends a transaction it
knows the controller must reject. The controller still checks everything again (another station, or
a combination only the law can judge) and its answer is what the page shows as the outcome.

A transaction may mix the servos' ``ACTUATOR_MODEL`` with the law's settings: the controller's
answer to the ``COMMIT`` decides it for every node (the servos apply their part only on
``APPLIED``), so it applies all or nothing.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping

from vsis_hil.control.params import VssSettings
from vsis_hil.control.settings import FOREIGN_SETTINGS, SETTING_FIELDS, check_setting_value
from vsis_hil.errors import ConfigError
from vsis_hil.protocol.contract import AckStatus, SettingId

__all__ = ["SettingSpec", "setting_specs", "initial_values", "Stage", "ACK_NAMES", "COMMIT_ID"]

COMMIT_ID = int(SettingId.COMMIT)
#: VssSettingAck.Status code -> name
ACK_NAMES: dict[int, str] = {int(s): s.name for s in AckStatus}
_FIELDS = {f.name: f for f in dataclasses.fields(VssSettings)}
#: the page's labels of the on/off and two-way settings
_CHOICES: dict[str, tuple[tuple[int, str], ...]] = {
    "PCH": ((0, "off"), (1, "on")),
    "CAPR_MODE": ((0, "off (INDI)"), (1, "on (reference model alone)")),
    "ACTUATOR_MODEL": ((0, "non-linear servo model"), (1, "first order")),
}


@dataclass(frozen=True)
class SettingSpec:
    """One setting of ``VssSetting`` as the page shows it."""

    name: str               #: DBC value-table name (CAP, ZETA_Q, ...)
    setting_id: int         #: DBC SettingId
    owner: str              #: "controller" (the law) or "servos"
    kind: str               #: "number" or "choice"
    lo: float | None = None  #: smallest value accepted (inclusive)
    hi: float | None = None  #: largest value accepted (inclusive)
    unit: str = ""
    doc: str = ""
    choices: tuple[tuple[int, str], ...] = ()
    field: str | None = None  #: the VssSettings field, for the law's settings

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["choices"] = [list(c) for c in self.choices]
        return d


def setting_specs() -> tuple[SettingSpec, ...]:
    """Every setting of the DBC's ``VssSetting`` (COMMIT aside), in SettingId order."""
    out = []
    for name, sid in sorted(((s.name, int(s)) for s in SettingId), key=lambda kv: kv[1]):
        if name == "COMMIT":
            continue
        if name in FOREIGN_SETTINGS:
            out.append(SettingSpec(name, sid, "servos", "choice", 0, 1, doc="servo emulator's actuator model",
                                   choices=_CHOICES[name]))
            continue
        fname = SETTING_FIELDS[name]
        meta = _FIELDS[fname].metadata
        if name in _CHOICES:
            out.append(SettingSpec(name, sid, "controller", "choice", 0, 1, doc=meta.get("doc", ""),
                                   choices=_CHOICES[name], field=fname))
        else:
            out.append(SettingSpec(name, sid, "controller", "number", float(meta["ge"]), float(meta["le"]),
                                   unit=meta.get("unit", ""), doc=meta.get("doc", ""), field=fname))
    return tuple(out)


def initial_values(settings: VssSettings, actuator_model: str) -> dict[str, float]:
    """The values in force at the start of a run, by DBC name: the configuration's."""
    out: dict[str, float] = {}
    for spec in setting_specs():
        if spec.field is not None:
            out[spec.name] = float(getattr(settings, spec.field))
        else:
            out[spec.name] = 1.0 if actuator_model == "first_order" else 0.0
    return out


def _number(name: str, raw: Any) -> float:
    """The page's input as a number (a JSON number, a bool, or text such as "0.45")."""
    if isinstance(raw, bool):
        return 1.0 if raw else 0.0
    if isinstance(raw, (int, float)):
        value = float(raw)
    elif isinstance(raw, str):
        try:
            value = float(raw.strip())
        except ValueError:
            raise ConfigError(name, f"expected a number, got {raw!r}") from None
    else:
        raise ConfigError(name, f"expected a number, got {raw!r}")
    if not math.isfinite(value):
        raise ConfigError(name, f"expected a finite number, got {raw!r}")
    return value


class Stage:
    """The staged transaction: values checked one by one, sent together on commit."""

    def __init__(self) -> None:
        self._specs = {s.name: s for s in setting_specs()}
        self._items: dict[str, float] = {}

    @property
    def specs(self) -> Mapping[str, SettingSpec]:
        return self._specs

    @property
    def items(self) -> dict[str, float]:
        return dict(self._items)

    def stage(self, name: str, raw: Any) -> float:
        """Stage ``name`` = ``raw``; raises :class:`ConfigError` (nothing staged) with the reason."""
        key = str(name).upper()
        spec = self._specs.get(key)
        if spec is None:
            raise ConfigError(str(name), f"unknown setting (expected one of {', '.join(self._specs)})")
        value = _number(key, raw)
        if spec.kind == "choice":
            if value not in (0.0, 1.0):
                labels = ", ".join(f"{v} ({t})" for v, t in spec.choices)
                raise ConfigError(key, f"expected {labels}, got {raw!r}")
            value = float(int(value))
        try:
            check_setting_value(key, int(value) if spec.kind == "choice" else value, key=key)
        except ConfigError as err:  # the bus's reason, under the setting's name once
            detail = err.detail[len(key) + 2:] if err.detail.startswith(f"{key}: ") else err.detail
            raise ConfigError(key, detail) from None
        self._items[key] = value
        return value

    def unstage(self, name: str) -> None:
        self._items.pop(str(name).upper(), None)

    def clear(self) -> None:
        self._items.clear()

    def frames(self) -> list[tuple[int, float]]:
        """The transaction as ``(SettingId, value)`` pairs, COMMIT last; the stage is left as is."""
        if not self._items:
            raise ConfigError("commit", "nothing staged")
        pairs = [(self._specs[n].setting_id, v) for n, v in self._items.items()]
        return pairs + [(COMMIT_ID, 0.0)]
