"""The bench configuration: one validated model, defaults -> YAML -> command line.

:func:`load_config` reads a YAML file (or none: the shipped defaults), rejects unknown keys and bad
values with a :class:`~vsis_hil.errors.ConfigError` naming the key path, and returns a frozen
:class:`BenchConfig`. Overrides from the command line are merged in the same function, so the
effective configuration written into the MCAP log is exactly what ran.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from vsis_hil.errors import ConfigError
from vsis_hil.protocol.buses import BusConfig
from vsis_hil.schema import from_dict, merge, to_dict


def _default_buses() -> dict[str, BusConfig]:
    return {"fbw": BusConfig(interface="virtual", channel="vsis_fbw"),
            "sim": BusConfig(interface="virtual", channel="vsis_sim")}


@dataclass(frozen=True)
class BenchConfig:
    buses: dict[str, BusConfig] = field(default_factory=_default_buses, metadata={
        "doc": "named CAN buses: fbw (controller, servos, cockpit) and sim (plant sensors and loads)"})
    rudder_servo: bool = field(default=False, metadata={"doc": "a rudder (yaw-damper) servo is fitted"})

    def __post_init__(self) -> None:
        missing = [b for b in ("fbw", "sim") if b not in self.buses]
        if missing:
            raise ConfigError("buses", f"expected buses fbw and sim, got {', '.join(self.buses) or 'none'}")

    def present_nodes(self) -> list[str]:
        nodes = ["CONTROLLER", "SERVO_ELEV", "SERVO_AIL", "PLANT", "STICK", "SP_PANEL", "EXP_STATION", "CLOCK"]
        if self.rudder_servo:
            nodes.append("SERVO_RUD")
        return nodes


def read_yaml(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise ConfigError("", f"configuration file not found: {p}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ConfigError("", f"{p}: not valid YAML: {err}") from None
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        raise ConfigError("", f"{p}: expected a mapping at the top level, got {type(data).__name__}")
    return dict(data)


def load_config(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> BenchConfig:
    """Defaults, then the YAML file at ``path``, then ``overrides``; validated."""
    data: dict[str, Any] = {}
    if path is not None:
        data = read_yaml(path)
    if overrides:
        data = merge(data, overrides)
    return from_dict(BenchConfig, data)


def effective_config(cfg: BenchConfig) -> dict[str, Any]:
    return to_dict(cfg)
