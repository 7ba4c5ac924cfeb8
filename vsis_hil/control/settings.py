"""Run-time experimenter settings: stage, then commit all at once, or nothing.

The experimenter station sends one ``VssSetting`` frame per value and a ``COMMIT``; the controller
answers each with a ``VssSettingAck`` status. This module is the controller's side of that exchange
without the bus: :class:`SettingsBuffer` checks each staged value against the field's range (the
metadata of :class:`~vsis_hil.control.params.VssSettings`) and on commit builds one new settings
object from the current one and every staged value. A commit is one transaction: a value that fails
its check is rejected at once with a reason and never staged, and it also spoils the transaction,
so the following commit applies nothing (a transaction is never applied half). A commit whose
combination the law cannot realise is rejected the same way. Either way the stage is cleared and
the current settings stay. The law then applies a committed set bumplessly at its next step.

Settings are named as in the DBC's ``VssSetting.SettingId`` value table (``CAP``, ``ZETA_Q``, ...) and
answers as in ``VssSettingAck.Status``; the numbers of both live only in the DBC. The controller node
translates (:class:`~vsis_hil.protocol.contract.Contract`) and checks at construction that every name
here is in the DBC's tables.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from enum import Enum
from typing import Any, Callable

from vsis_hil.control.params import VssSettings
from vsis_hil.errors import ConfigError
from vsis_hil.schema import check_constraints

__all__ = ["SettingStatus", "SettingAnswer", "SettingsBuffer", "SETTING_FIELDS", "FOREIGN_SETTINGS"]


class SettingStatus(Enum):
    """Outcome of staging or committing a setting, by its name in the DBC's ``VssSettingAck.Status``
    table (the numbers are the DBC's)."""

    STAGED = "STAGED"
    APPLIED = "APPLIED"
    REJECTED_RANGE = "REJECTED_RANGE"
    REJECTED_UNKNOWN = "REJECTED_UNKNOWN"
    REJECTED_STATE = "REJECTED_STATE"
    REJECTED_E2E = "REJECTED_E2E"


#: DBC setting name -> VssSettings field (ACTUATOR_MODEL belongs to the servos, not the law)
SETTING_FIELDS: dict[str, str] = {
    "CAP": "cap",
    "ZETA_Q": "zeta_q",
    "OMEGA_P": "omega_p_rad_s",
    "ZETA_P": "zeta_p",
    "STICK_GAIN_PITCH": "stick_gain_pitch",
    "STICK_GAIN_ROLL": "stick_gain_roll",
    "STICK_DELAY": "stick_delay_s",
    "PCH": "pch",
    "CAPR_MODE": "capr_mode",
}
#: settings of the same DBC message that other nodes own (the servos' actuator-model switch): the
#: law answers them REJECTED_UNKNOWN but they do not spoil its transaction
FOREIGN_SETTINGS: tuple[str, ...] = ("ACTUATOR_MODEL",)
_FIELDS = {f.name: f for f in dataclasses.fields(VssSettings)}


@dataclass(frozen=True)
class SettingAnswer:
    """Answer to a stage or commit: status, the setting's field name, and a readable reason."""

    status: SettingStatus
    name: str
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.status in (SettingStatus.STAGED, SettingStatus.APPLIED)


def _field_name(key: Any) -> str | None:
    if isinstance(key, str):
        if key in _FIELDS:
            return key
        return SETTING_FIELDS.get(key.upper())
    return None


def _coerce(name: str, value: Any) -> Any:
    """Check type and range of one value; raises ConfigError with the reason."""
    f = _FIELDS[name]
    if f.type in (bool, "bool"):
        # booleans arrive from the bus as 0.0 / 1.0
        if isinstance(value, bool):
            return value
        if isinstance(value, (int, float)) and value in (0, 1):
            return bool(value)
        raise ConfigError(name, f"expected 0 or 1 (false/true), got {value!r}")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(name, f"expected a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(name, f"expected a finite number, got {value!r}")
    check_constraints(name, value, f.metadata)
    return value


def check_setting_value(setting: str, value: Any, key: str = "value") -> None:
    """Refuse a value the bus would refuse for ``setting`` (a DBC setting name, e.g. ``ZETA_Q``):
    the law's range for its own settings, 0 or 1 for the servos' ``ACTUATOR_MODEL``. Raises
    :class:`ConfigError` under ``key``, naming the setting, the range and the value."""
    if setting in FOREIGN_SETTINGS:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value not in (0, 1):
            raise ConfigError(key, f"{setting}: expected 0 (non-linear servo model) or 1 (first order), got {value!r}")
        return
    name = _field_name(setting)
    if name is None:
        raise ConfigError(key, f"{setting}: not a setting of the law")
    try:
        _coerce(name, value)
    except ConfigError as err:
        raise ConfigError(key, f"{setting}: {err.detail}") from None


class SettingsBuffer:
    """Staged values on top of the current :class:`VssSettings`.

    Parameters
    ----------
    current : VssSettings
    validate : callable, optional
        ``validate(new_settings)`` raises :class:`ConfigError` for a combination that cannot be
        applied (e.g. a stick delay longer than the delay buffer, a reference model the sample rate
        cannot realise); called on commit before anything changes.
    """

    def __init__(self, current: VssSettings, validate: Callable[[VssSettings], Any] | None = None) -> None:
        self._current = current
        self._staged: dict[str, Any] = {}
        self._spoiled: SettingAnswer | None = None
        self._validate = validate

    @property
    def current(self) -> VssSettings:
        return self._current

    @property
    def staged(self) -> dict[str, Any]:
        return dict(self._staged)

    def stage(self, key: str | int, value: Any) -> SettingAnswer:
        """Stage one value (by DBC setting name or field name; any other key is unknown).

        A rejected value is not staged and makes the next :meth:`commit` apply nothing; a setting
        another node owns (:data:`FOREIGN_SETTINGS`) is answered ``REJECTED_UNKNOWN`` and ignored.
        """
        foreign = key.upper() if isinstance(key, str) and key.upper() in FOREIGN_SETTINGS else None
        if foreign is not None:
            return SettingAnswer(SettingStatus.REJECTED_UNKNOWN, foreign,
                                 f"{foreign} is not the control law's (the servos own it)")
        name = _field_name(key)
        if name is None:
            answer = SettingAnswer(SettingStatus.REJECTED_UNKNOWN, str(key),
                                   f"unknown setting {key!r} (expected one of {', '.join(SETTING_FIELDS)})")
        else:
            try:
                self._staged[name] = _coerce(name, value)
                return SettingAnswer(SettingStatus.STAGED, name)
            except ConfigError as err:
                answer = SettingAnswer(SettingStatus.REJECTED_RANGE, name, str(err))
        if self._spoiled is None:
            self._spoiled = answer
        return answer

    def clear(self) -> None:
        """Drop the staged values and any rejection: a fresh transaction."""
        self._staged = {}
        self._spoiled = None

    def commit(self) -> tuple[SettingAnswer, VssSettings | None]:
        """Build the new settings from every staged value, or nothing.

        Returns
        -------
        answer : SettingAnswer
            ``APPLIED``; ``REJECTED_STATE`` (nothing staged); or the status of the transaction's
            first rejected value, or ``REJECTED_RANGE`` when the combination fails validation.
            Unless applied, the current settings stay; the stage is cleared in every case.
        new : VssSettings or None
            The new settings when applied.
        """
        staged, spoiled = self._staged, self._spoiled
        self.clear()
        if spoiled is not None:
            return SettingAnswer(spoiled.status, "COMMIT",
                                 f"transaction not applied: {spoiled.reason}"), None
        if not staged:
            return SettingAnswer(SettingStatus.REJECTED_STATE, "COMMIT", "nothing staged"), None
        try:
            new = dataclasses.replace(self._current, **staged)
            if self._validate is not None:
                self._validate(new)
        except ConfigError as err:
            return SettingAnswer(SettingStatus.REJECTED_RANGE, "COMMIT",
                                 f"transaction not applied: {err}"), None
        self._current = new
        return SettingAnswer(SettingStatus.APPLIED, "COMMIT", ", ".join(sorted(staged))), new
