"""Aerodynamic coefficient sets: data files, loaded and validated.

A coefficient set is a YAML file (``sim_plant/data/<name>.yaml`` or any path) with sections
``symmetric`` and ``asymmetric`` (the linear model's stability-axis derivatives, per rad, rates
non-dimensional: ``q c/V``, ``p b/2V``, ``r b/2V``, ``alpha_dot c/V``, ``beta_dot b/V``),
``global`` (lift curve, polar and pitching moment at zero angle of attack, used by the trim) and an
optional ``aircraft`` section (geometry, inertia radii, mass the set belongs to; see
:func:`sim_plant.params.aircraft_for_set`). Errors name the file and the key::

    bad.yaml: symmetric.CZa: expected a number, got 'steep'
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from vsis_hil.errors import ConfigError
from vsis_hil.schema import from_dict

DATA_DIR = Path(__file__).with_name("data")

__all__ = ["SymmetricDerivatives", "AsymmetricDerivatives", "GlobalCoefficients", "CoefficientSet",
           "load_coefficient_set", "available_sets", "DATA_DIR"]


def _req(doc: str) -> Any:
    return field(metadata={"doc": doc})


@dataclass(frozen=True)
class SymmetricDerivatives:
    """X, Z force and pitching-moment derivatives (stability axes, per rad, rates non-dimensional)."""

    CXu: float = _req("dCX/d(u/V), including the dynamic-pressure change")
    CXa: float = _req("dCX/dalpha")
    CXadot: float = _req("dCX/d(alpha_dot c/V)")
    CXq: float = _req("dCX/d(q c/V)")
    CXde: float = _req("dCX/ddelta_e")
    CZu: float = _req("dCZ/d(u/V)")
    CZa: float = _req("dCZ/dalpha")
    CZadot: float = _req("dCZ/d(alpha_dot c/V)")
    CZq: float = _req("dCZ/d(q c/V)")
    CZde: float = _req("dCZ/ddelta_e")
    Cmu: float = _req("dCm/d(u/V)")
    Cma: float = _req("dCm/dalpha")
    Cmadot: float = _req("dCm/d(alpha_dot c/V)")
    Cmq: float = _req("dCm/d(q c/V)")
    Cmde: float = _req("dCm/ddelta_e")
    CZtab: float = _req("dCZ/ddelta_tab (elevator trim tab)")
    Cmtab: float = _req("dCm/ddelta_tab (elevator trim tab)")


@dataclass(frozen=True)
class AsymmetricDerivatives:
    """Side force, rolling and yawing moment derivatives (stability axes)."""

    CYb: float = _req("dCY/dbeta")
    CYbdot: float = _req("dCY/d(beta_dot b/V)")
    CYp: float = _req("dCY/d(p b/2V)")
    CYr: float = _req("dCY/d(r b/2V)")
    CYda: float = _req("dCY/ddelta_a")
    CYdr: float = _req("dCY/ddelta_r")
    Clb: float = _req("dCl/dbeta")
    Clp: float = _req("dCl/d(p b/2V)")
    Clr: float = _req("dCl/d(r b/2V)")
    Clda: float = _req("dCl/ddelta_a")
    Cldr: float = _req("dCl/ddelta_r")
    Cnb: float = _req("dCn/dbeta")
    Cnbdot: float = _req("dCn/d(beta_dot b/V)")
    Cnp: float = _req("dCn/d(p b/2V)")
    Cnr: float = _req("dCn/d(r b/2V)")
    Cnda: float = _req("dCn/ddelta_a")
    Cndr: float = _req("dCn/ddelta_r")


@dataclass(frozen=True)
class GlobalCoefficients:
    """Where the aircraft trims: ``CL = CL0 + CLa alpha + CLde de + CLtab tab`` (alpha of the fuselage
    reference line), ``CD = CD0 + CL^2/(pi A e)``, ``Cm = Cm0 + Cma alpha + Cmde de + Cmtab tab``."""

    CL0: float = _req("lift coefficient at zero angle of attack and deflections")
    CLa: float = field(metadata={"gt": 0, "doc": "lift-curve slope, per rad"})
    CLde: float = _req("lift due to elevator, per rad")
    CD0: float = field(metadata={"ge": 0, "doc": "zero-lift drag coefficient"})
    oswald_e: float = field(metadata={"gt": 0, "le": 1.5, "doc": "Oswald efficiency factor"})
    CL_max: float = field(metadata={"gt": 0, "doc": "maximum lift coefficient: below it no trim"})
    Cm0: float = _req("pitching moment at zero angle of attack and deflections")


@dataclass(frozen=True)
class CoefficientSet:
    """One validated coefficient set."""

    name: str
    description: str = ""
    source: str = ""
    symmetric: SymmetricDerivatives = field(default=None)  # type: ignore[assignment]
    asymmetric: AsymmetricDerivatives = field(default=None)  # type: ignore[assignment]
    global_: GlobalCoefficients = field(default=None)  # type: ignore[assignment]
    aircraft: dict[str, Any] = field(default_factory=dict)
    path: str = ""


_AIRCRAFT_KEYS = ("wing_area_m2", "chord_m", "span_m", "kx2", "ky2", "kz2", "kxz", "mass_kg",
                  "thrust_max_per_engine_n", "engine_count", "spool_tau_s")


def available_sets() -> list[str]:
    """Names of the coefficient sets shipped in ``sim_plant/data``."""
    return sorted(p.stem for p in DATA_DIR.glob("*.yaml"))


def _resolve(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.parent != Path("."):
        return p
    return DATA_DIR / f"{name_or_path}.yaml"


@functools.lru_cache(maxsize=32)
def _load(path_str: str) -> CoefficientSet:
    path = Path(path_str)
    label = path.name
    try:
        text = path.read_text()
    except FileNotFoundError:
        known = ", ".join(available_sets())
        raise ConfigError("aircraft.coefficient_set",
                          f"no coefficient set {path} (shipped sets: {known})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ConfigError(label, f"not valid YAML: {err}") from None
    if not isinstance(data, Mapping):
        raise ConfigError(label, f"expected a mapping at the top level, got {type(data).__name__}")
    allowed = {"name", "description", "source", "symmetric", "asymmetric", "global", "aircraft"}
    for key in data:
        if key not in allowed:
            raise ConfigError(f"{label}: {key}", f"unknown key (expected one of: {', '.join(sorted(allowed))})")
    for key in ("symmetric", "asymmetric", "global"):
        if key not in data:
            raise ConfigError(f"{label}: {key}", "required section missing")
    try:
        sym = from_dict(SymmetricDerivatives, data["symmetric"], "symmetric")
        asym = from_dict(AsymmetricDerivatives, data["asymmetric"], "asymmetric")
        glob = from_dict(GlobalCoefficients, data["global"], "global")
    except ConfigError as err:
        raise ConfigError(f"{label}: {err.path}", err.detail) from None
    aircraft = data.get("aircraft") or {}
    if not isinstance(aircraft, Mapping):
        raise ConfigError(f"{label}: aircraft", f"expected a mapping, got {type(aircraft).__name__}")
    for key, value in aircraft.items():
        if key not in _AIRCRAFT_KEYS:
            raise ConfigError(f"{label}: aircraft.{key}", f"unknown key (expected one of: {', '.join(_AIRCRAFT_KEYS)})")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{label}: aircraft.{key}", f"expected a number, got {value!r}")
    return CoefficientSet(name=str(data.get("name", path.stem)), description=str(data.get("description", "")),
                          source=str(data.get("source", "")), symmetric=sym, asymmetric=asym,
                          global_=glob, aircraft=dict(aircraft), path=str(path))


def load_coefficient_set(name_or_path: str) -> CoefficientSet:
    """Load a coefficient set by name (``citation2``, ``ce500_landing``) or by file path.

    Raises
    ------
    vsis_hil.errors.ConfigError
        file missing, not YAML, a section or derivative missing, an unknown key, a non-number;
        the message names the file and the key.
    """
    return _load(str(_resolve(name_or_path).resolve()))
