"""The bench configuration: one validated model, defaults -> YAML -> command line.

:func:`load_config` reads a YAML file (or none: the shipped defaults), rejects unknown keys and bad
values with a :class:`~vsis_hil.errors.ConfigError` naming the key path, and returns a frozen
:class:`BenchConfig`. Overrides from the command line are merged in the same function, so the
effective configuration written into the MCAP log is exactly what ran.

Top-level keys: ``buses``, ``condition``, ``plant``, ``servo``, ``interlock``, ``control``,
``scenario``, ``deployment``, ``logging``, ``security``. ``vsis-hil config show`` prints every key with its
default; ``vsis_hil/data/default.yaml`` is the shipped default scenario.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal, Mapping, Sequence

import yaml

from servo_emulator.params import InterlockParams, ServoParams
from sim_plant.params import PlantParams
from vsis_hil.control.params import ControlParams
from vsis_hil.errors import ConfigError
from vsis_hil.protocol.buses import BusConfig
from vsis_hil.schema import from_dict, merge, to_dict
from vsis_hil.stick import StickParams
from vsis_hil.task import RocTaskParams

#: the bench's node logics by the names a configuration uses (deployment.external, ``vsis-hil node``),
#: in the order a run builds them (:func:`vsis_hil.bench.world.make_logics`), each with the DBC
#: nodes it speaks for (the first acknowledges the lock-step clock's ticks); the buses each is on
#: are the DBC's (:func:`vsis_hil.bench.run.node_buses`)
BENCH_NODES: dict[str, tuple[str, ...]] = {
    "panel": ("SP_PANEL",), "experimenter": ("EXP_STATION",), "stick": ("STICK",), "controller": ("CONTROLLER",),
    "servo": ("SERVO_ELEV", "SERVO_AIL", "SERVO_RUD"), "plant": ("PLANT",),
}
NODE_NAMES = tuple(BENCH_NODES)


class _SettingNames(Sequence):
    """The settings a scenario may change: the DBC's ``VssSetting.SettingId`` table without its
    ``COMMIT``, read from the DBC when first asked (importing the configuration loads no DBC)."""

    def _names(self) -> tuple[str, ...]:
        names = self.__dict__.get("names")
        if names is None:
            from vsis_hil.protocol.contract import default_contract

            names = self.__dict__["names"] = tuple(s.name for s in default_contract().SettingId if s.name != "COMMIT")
        return names

    def __getitem__(self, i):
        return self._names()[i]

    def __len__(self) -> int:
        return len(self._names())

    def __repr__(self) -> str:
        return repr(self._names())


SETTING_NAMES: Sequence[str] = _SettingNames()


def _default_buses() -> dict[str, BusConfig]:
    return {"fbw": BusConfig(interface="vsis_local", channel="vsis_fbw"),
            "sim": BusConfig(interface="vsis_local", channel="vsis_sim")}


@dataclass(frozen=True)
class ConditionConfig:
    """The trim condition the run starts from."""

    alt_m: float = field(default=4000.0, metadata={"ge": -500, "le": 12000, "unit": "m", "doc": "pressure altitude"})
    tas_m_s: float | None = field(default=110.0, metadata={"unit": "m/s", "doc": "true airspeed (or give ias_m_s)"})
    ias_m_s: float | None = field(default=None, metadata={"unit": "m/s", "doc": "indicated airspeed (instead of tas_m_s)"})
    roc_m_s: float = field(default=0.0, metadata={"ge": -20, "le": 20, "unit": "m/s", "doc": "trimmed rate of climb"})
    mistrim_ias_m_s: float = field(default=0.0, metadata={
        "ge": -40, "le": 40, "unit": "m/s",
        "doc": "fly this much faster than the speed the elevator tab was trimmed at (trim-dependent headroom)"})

    def __post_init__(self) -> None:
        if (self.tas_m_s is None) == (self.ias_m_s is None):
            raise ConfigError("tas_m_s", f"expected exactly one of tas_m_s and ias_m_s, got "
                                         f"tas_m_s={self.tas_m_s}, ias_m_s={self.ias_m_s}")
        for key in ("tas_m_s", "ias_m_s"):
            v = getattr(self, key)
            if v is not None and not 30 <= v <= 300:
                raise ConfigError(key, f"expected 30..300, got {v!r}")


@dataclass(frozen=True)
class SettingChange:
    """An experimenter setting change at a time in the run (sent over CAN as VssSetting + COMMIT)."""

    t_s: float = field(default=0.0, metadata={"ge": 0, "unit": "s"})
    setting: str = field(default="ZETA_Q", metadata={"choices": SETTING_NAMES})
    value: float = 0.0

    def __post_init__(self) -> None:
        # the range the controller (or the servos, for their actuator model) would check on the bus:
        # a value it would refuse is refused here, before the run, not found REJECTED in the summary
        from vsis_hil.control.settings import check_setting_value

        check_setting_value(self.setting, self.value, key="value")


@dataclass(frozen=True)
class EngageSchedule:
    """The crew's engage sequence, in seconds from the start of the run."""

    sp_triggers_s: float | None = field(default=1.0, metadata={"unit": "s", "doc": "safety pilot presses both triggers (null: never)"})
    exp_triggers_s: float | None = field(default=1.5, metadata={"unit": "s", "doc": "experimenter presses both triggers (null: never)"})
    hands_off_s: float = field(default=2.0, metadata={"ge": 0, "unit": "s", "doc": "evaluation pilot takes the hand off the stick (initiation)"})
    hands_on_s: float = field(default=2.5, metadata={"ge": 0, "unit": "s", "doc": "evaluation pilot takes the stick again"})
    release_s: float | None = field(default=None, metadata={"unit": "s", "doc": "safety pilot releases the triggers (null: never)"})
    disconnect_s: float | None = field(default=None, metadata={"unit": "s", "doc": "safety pilot presses the disconnect"})

    def __post_init__(self) -> None:
        if self.hands_on_s < self.hands_off_s:
            raise ConfigError("hands_on_s", f"expected >= hands_off_s ({self.hands_off_s}), got {self.hands_on_s}")


@dataclass(frozen=True)
class ScenarioConfig:
    """What is flown."""

    duration_s: float = field(default=60.0, metadata={"ge": 0.05, "le": 3600, "unit": "s"})
    model: Literal["FULL", "CAPR"] = field(default="FULL", metadata={
        "choices": ("FULL", "CAPR"), "doc": "FULL: reference model + INDI + servos + aircraft; CAPR: the reference model alone"})
    engage: EngageSchedule = field(default_factory=EngageSchedule)
    task: RocTaskParams = field(default_factory=RocTaskParams)
    stick: StickParams = field(default_factory=lambda: StickParams(hands_on_from_s=0.0))
    settings_changes: tuple[SettingChange, ...] = ()
    seed: int | None = field(default=None, metadata={
        "doc": "one seed for the whole run: sensor noise (seed), turbulence (seed + 1) and the pilot's "
               "remnant (seed + 2); null keeps plant.sensors.seed, plant.turbulence.seed, scenario.stick.seed"})


@dataclass(frozen=True)
class DeploymentConfig:
    """Where the nodes run and how time advances."""

    mode: Literal["offline", "lockstep", "realtime"] = field(default="lockstep", metadata={
        "choices": ("offline", "lockstep", "realtime")})
    placement: Literal["threads", "executive", "processes"] = field(default="executive", metadata={
        "choices": ("threads", "executive", "processes"),
        "doc": "threads: every node in this process, a thread each; executive: every node in this process on "
               "one thread (one real-time loop; in lock-step routed tick by tick, or clock and nodes taking turns "
               "when a node or a bus is outside the process); processes: one "
               "process per node over a cross-process interface"})
    quantise_offline: bool = field(default=True, metadata={"doc": "offline mode passes values through the frame codec, as on the bus"})
    engine: Literal["nodes", "compiled"] = field(default="nodes", metadata={
        "choices": ("nodes", "compiled"),
        "doc": "offline: nodes steps each node's logic in Python; compiled flies the same closed loop as one "
               "compiled kernel (the batch path's: about 10x the nodes' speed, ~110x real time for the default 60 s), unquantised and without frames "
               "(quantise_offline and logging.raw_frames false), in the batch path's scope"})
    external: tuple[str, ...] = field(default=(), metadata={
        "doc": "nodes not started by the bench (a real device answers on the bus): controller, servo, plant, stick, panel, experimenter"})
    startup_timeout_s: float = field(default=60.0, metadata={
        "gt": 0, "unit": "s", "doc": "how long the bench waits for every node's first heartbeat (node processes "
                                     "import, trim and load their compiled kernels first)"})
    tick_timeout_s: float = field(default=10.0, metadata={"gt": 0, "unit": "s"})
    pace: float = field(default=0.0, metadata={
        "ge": 0, "le": 100, "doc": "lock-step: simulated seconds per wall-clock second the clock keeps to at most "
                                  "(1: wall-clock speed, for a person at the console; 0: as fast as the nodes go)"})
    rt_priority: int = field(default=50, metadata={
        "ge": 0, "le": 99, "doc": "real time: SCHED_FIFO priority of the loop thread when the system permits "
                                  "it (0: the normal scheduler)"})
    rt_cpus: tuple[int, ...] = field(default=(), metadata={
        "doc": "real time: CPUs the loop thread is pinned to (empty: no pinning)"})
    bus_publish: Literal["all", "receivers"] = field(default="all", metadata={
        "choices": ("all", "receivers"),
        "doc": "real-time executive with external nodes: which of its frames go on the buses. all: every frame, "
               "as the real buses carry them; receivers: heartbeats and the messages a DBC receiver outside "
               "the bench process reads (the rest is logged, not sent; each udp_multicast datagram costs the "
               "sender 20-30 us)"})
    rt_spin_us: float = field(default=200.0, metadata={
        "ge": 0, "le": 1000, "unit": "us", "doc": "real time: the loop sleeps until this long before a tick's "
                                                  "start and spins for the rest"})


@dataclass(frozen=True)
class LoggingConfig:
    chunk_seconds: float = field(default=1.0, metadata={"gt": 0, "le": 10, "unit": "s",
                                                        "doc": "longest time a chunk stays open (what a killed run can lose)"})
    diag_every_ticks: int = field(default=10, metadata={"ge": 1, "doc": "log node diagnostics every N ticks, at tick % N == N // 2 (off the ticks of the 10 and 20 ms messages)"})
    raw_frames: bool = field(default=True, metadata={"doc": "log every bus frame raw as well as decoded"})
    realtime_buffer_blocks: int = field(default=256, metadata={
        "ge": 1, "doc": "real time: frame blocks (8192 frames each) the nodes may fill while the log writer "
                        "catches up; beyond them frames are counted as dropped and the log's status says so"})


#: the messages authenticated by default when authentication is on: the crew's and the settings'
#: frames (the 1 kHz SurfaceCmd's authenticator does not fit the classic 1 Mbit/s fbw bus's budget)
DEFAULT_AUTHENTICATED = ("SafetyPilotPanel", "ExperimenterTriggers", "VssSetting")
AUTHENTICABLE = ("SafetyPilotPanel", "ExperimenterTriggers", "VssSetting", "SurfaceCmd")


@dataclass(frozen=True)
class SecurityConfig:
    """SecOC-style authentication of frames on the buses (:mod:`vsis_hil.protocol.secoc`)."""

    authentication: bool = field(default=False, metadata={
        "doc": "send an authenticator (freshness value and truncated AES-CMAC) after every frame of "
               "security.messages, and refuse those frames without a valid one, where frames cross a bus "
               "(threads, processes, external nodes, verify-interlocks); in-process routes carry no third sender"})
    key_file: str | None = field(default=None, metadata={
        "doc": "the 128-bit key shared by the nodes: a file of 32 hex digits readable by its owner only, kept "
               "outside the repository (vsis-hil keygen FILE makes one)"})
    messages: tuple[str, ...] = field(default=DEFAULT_AUTHENTICATED, metadata={
        "doc": "the messages authenticated: SafetyPilotPanel, ExperimenterTriggers, VssSetting, SurfaceCmd (the "
               "last adds a frame every 1 ms: 13.5 % of a classic 1 Mbit/s bus, over its budget; use CAN FD)"})

    freshness_window_ms: float | None = field(default=1000.0, metadata={
        "gt": 0, "unit": "ms", "doc": "real time: a receiver takes only freshness values within this many ms of its "
                                      "own wall clock (the nodes' clocks must agree to better than that; null: "
                                      "only the rising-freshness check). Lock-step runs faster than the clock "
                                      "and checks the rise only"})

    def __post_init__(self) -> None:
        unknown = [m for m in self.messages if m not in AUTHENTICABLE]
        if unknown:
            raise ConfigError("security.messages", f"expected messages among {', '.join(AUTHENTICABLE)}, "
                                                   f"got {unknown[0]!r}")
        if len(set(self.messages)) != len(self.messages):
            raise ConfigError("security.messages", f"expected each message once, got {list(self.messages)}")


@dataclass(frozen=True)
class BenchConfig:
    buses: dict[str, BusConfig] = field(default_factory=_default_buses, metadata={
        "doc": "named CAN buses: fbw (controller, servos, cockpit) and sim (plant sensors and loads)"})
    condition: ConditionConfig = field(default_factory=ConditionConfig)
    plant: PlantParams = field(default_factory=PlantParams)
    servo: ServoParams = field(default_factory=ServoParams)
    interlock: InterlockParams = field(default_factory=InterlockParams)
    control: ControlParams = field(default_factory=ControlParams)
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    deployment: DeploymentConfig = field(default_factory=DeploymentConfig)
    logging: LoggingConfig = field(default_factory=LoggingConfig)
    security: SecurityConfig = field(default_factory=SecurityConfig)

    def __post_init__(self) -> None:
        unknown = [b for b in self.buses if b not in ("fbw", "sim")]
        if unknown:
            raise ConfigError(f"buses.{unknown[0]}", "unknown bus (expected fbw, sim: the DBC's buses)")
        unknown = [n for n in self.deployment.external if n not in NODE_NAMES]
        if unknown:
            raise ConfigError("deployment.external", f"expected node names ({', '.join(NODE_NAMES)}), got {unknown[0]!r}")
        if self.deployment.placement == "processes":
            local = [b for b, c in self.buses.items() if c.interface in ("vsis_local", "virtual")]
            if local:
                raise ConfigError(f"buses.{local[0]}.interface",
                                  f"expected a cross-process interface (socketcan, udp_multicast, an adapter) for "
                                  f"placement 'processes', got {self.buses[local[0]].interface!r} (in-process only)")

    @property
    def rudder_servo(self) -> bool:
        return self.servo.rudder is not None

    def present_nodes(self) -> list[str]:
        nodes = ["CONTROLLER", "SERVO_ELEV", "SERVO_AIL", "PLANT", "STICK", "SP_PANEL", "EXP_STATION", "CLOCK"]
        if self.rudder_servo:
            nodes.append("SERVO_RUD")
        return nodes


class _Loader(yaml.SafeLoader):
    """YAML 1.1 as PyYAML reads it, and numbers in exponent form without a dot (``1e9``, ``-2E-3``)
    as floats, as YAML 1.2 and JSON read them (PyYAML's 1.1 resolver makes them strings)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"))


def load_yaml(text: str):
    """Parse YAML text the way every configuration, mapping and override of the bench is read."""
    return yaml.load(text, Loader=_Loader)


def read_text_file(path: str | Path, what: str = "configuration file") -> str:
    """The text of ``path`` (UTF-8), or a :class:`ConfigError` naming the file and what is wrong."""
    p = Path(path)
    try:
        return p.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise ConfigError("", f"{what} not found: {p}") from None
    except IsADirectoryError:
        raise ConfigError("", f"{p}: expected a {what}, got a directory") from None
    except PermissionError:
        raise ConfigError("", f"{p}: {what} not readable (permission denied)") from None
    except UnicodeDecodeError as err:
        raise ConfigError("", f"{p}: expected UTF-8 text, got byte 0x{err.object[err.start]:02X} at offset "
                              f"{err.start}") from None


def read_yaml(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    text = read_text_file(p)
    try:
        data = load_yaml(text)
    except yaml.YAMLError as err:
        raise ConfigError("", f"{p}: not valid YAML: {err}") from None
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        raise ConfigError("", f"{p}: expected a mapping at the top level, got {type(data).__name__}")
    return dict(data)


def default_config_path() -> Path:
    return Path(str(resources.files("vsis_hil").joinpath("data/default.yaml")))


def preset_names() -> list[str]:
    """Names of the shipped configurations (``--config NAME``): ``default``, ``hil``, ..."""
    folder = resources.files("vsis_hil").joinpath("data")
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml"))


def resolve_config_path(path: str | Path | None) -> Path:
    """The file ``path`` names: an existing file, or a shipped preset by its bare name."""
    if path is None:
        return default_config_path()
    p = Path(path)
    if not p.exists() and isinstance(path, str) and path in preset_names():
        return Path(str(resources.files("vsis_hil").joinpath(f"data/{path}.yaml")))
    if not p.exists():
        raise ConfigError("", f"configuration file not found: {p} (shipped presets: {', '.join(preset_names())})")
    return p


def load_config(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> BenchConfig:
    """Defaults, then the shipped default scenario, a shipped preset by name (``hil``) or the YAML
    file at ``path``, then ``overrides``."""
    data = read_yaml(resolve_config_path(path))
    if overrides:
        data = merge(data, overrides)
    return from_dict(BenchConfig, data)


def effective_config(cfg: BenchConfig) -> dict[str, Any]:
    return to_dict(cfg)
