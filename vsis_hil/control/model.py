"""The controller's own aircraft model: inertia and control effectiveness (paper eq. 1-11).

INDI needs only two pieces of aircraft knowledge: the inertia tensor ``J`` and the control
effectiveness ``Mc`` (moment per rad of each surface) at the current dynamic pressure::

    J  = [[Ixx, 0, -Ixz], [0, Iyy, 0], [-Ixz, 0, Izz]]
    Mc = qbar S [[b Cl_da, 0, b Cl_dr], [0, cbar Cm_de, 0], [b Cn_da, 0, b Cn_dr]],  u = [da, de, dr]

They come from :class:`~vsis_hil.control.params.AircraftModelParams`, which is the controller's, not
the plant's: mismatch factors let a study make them differ (the paper flew a Citation I model on a
Citation II). The dynamic pressure is computed from measured TAS and the ISA density at the measured
pressure altitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from numba import njit

from vsis_hil.control.params import AircraftModelParams, ModelMismatch
from vsis_hil.errors import ConfigError

__all__ = ["AircraftModel", "isa_density", "model_params_from_coefficient_file"]

_RHO0 = 1.225
_T0 = 288.15
_LAPSE = 0.0065
_G0 = 9.80665
_R = 287.05287
_H_TROP = 11000.0
_EXP_TROP = _G0 / (_R * _LAPSE) - 1.0  # 4.2559
_T_TROP = _T0 - _LAPSE * _H_TROP
_RHO_TROP = _RHO0 * (_T_TROP / _T0) ** _EXP_TROP


@njit(cache=True)
def isa_density(alt_m: float) -> float:
    """ISA density at pressure altitude ``alt_m`` (troposphere and lower stratosphere), kg/m^3.

    A scalar numba kernel (the compiled law tick calls it).
    """
    if alt_m <= _H_TROP:
        return _RHO0 * (1.0 - _LAPSE * alt_m / _T0) ** _EXP_TROP
    return _RHO_TROP * math.exp(-_G0 * (alt_m - _H_TROP) / (_R * _T_TROP))


@dataclass(frozen=True, eq=False)
class AircraftModel:
    """Inertia and control effectiveness of the controller's model, mismatch factors applied.

    Attributes
    ----------
    j : ndarray, shape (3, 3)
        Inertia tensor, kg m^2.
    mc_per_qbar : ndarray, shape (3, 3)
        ``Mc / qbar``: moment (N m) per rad of ``[da, de, dr]`` per Pa of dynamic pressure.
    params : AircraftModelParams
    """

    j: np.ndarray
    mc_per_qbar: np.ndarray
    params: AircraftModelParams

    @classmethod
    def from_params(cls, p: AircraftModelParams) -> "AircraftModel":
        m = p.mismatch
        b2 = p.mass_kg * p.b_m ** 2
        ixx = b2 * p.kx2 * m.ixx
        iyy = p.mass_kg * p.cbar_m ** 2 * p.ky2 * m.iyy
        izz = b2 * p.kz2 * m.izz
        ixz = b2 * p.kxz * m.ixz
        j = np.array([[ixx, 0.0, -ixz], [0.0, iyy, 0.0], [-ixz, 0.0, izz]])
        sb = p.s_m2 * p.b_m
        sc = p.s_m2 * p.cbar_m
        mc = np.array([
            [sb * p.cl_da * m.cl_da, 0.0, sb * p.cl_dr * m.cl_dr],
            [0.0, sc * p.cm_de * m.cm_de, 0.0],
            [sb * p.cn_da * m.cn_da, 0.0, sb * p.cn_dr * m.cn_dr],
        ])
        return cls(j=j, mc_per_qbar=mc, params=p)

    def mc(self, qbar_pa: float) -> np.ndarray:
        """Control effectiveness ``Mc`` at ``qbar_pa``, N m/rad, shape (3, 3)."""
        return qbar_pa * self.mc_per_qbar

    def effectiveness(self, qbar_pa: float) -> np.ndarray:
        """``B = J^-1 Mc``: body angular acceleration (rad/s^2) per rad of ``[da, de, dr]``."""
        return np.linalg.solve(self.j, self.mc(qbar_pa))


def _coefficient_path(name_or_path: str | Path) -> Path:
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.exists():
        return path
    from importlib import resources  # a set name: the plant's data directory

    return Path(str(resources.files("sim_plant") / "data" / f"{name_or_path}.yaml"))


def model_params_from_coefficient_file(name_or_path: str | Path, mass_kg: float | None = None,
                                       mismatch: ModelMismatch | None = None) -> AircraftModelParams:
    """Build the controller's model from a coefficient set in the plant's file format.

    The plant's data files (``sim_plant/data/<name>.yaml``: sections ``aircraft``, ``symmetric``,
    ``asymmetric``) hold geometry, inertia radii, mass and the derivative table. The controller reads
    the same format but keeps its own copy of the numbers, so a study can pair one set for the plant
    with another for the controller (the paper's Citation I model on the Citation II).

    Parameters
    ----------
    name_or_path : str or Path
        A YAML file, or the name of a set shipped with the plant (``citation2``, ``ce500_landing``).
    mass_kg : float, optional
        Mass to scale the inertia radii with (default: the file's).
    mismatch : ModelMismatch, optional
    """
    import yaml

    path = _coefficient_path(name_or_path)
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise ConfigError(str(path), f"expected a readable YAML coefficient file, got {err}") from err

    def section(name: str) -> Mapping[str, Any]:
        sec = doc.get(name) if isinstance(doc, Mapping) else None
        if not isinstance(sec, Mapping):
            raise ConfigError(f"{path}:{name}", "expected a mapping section, got none")
        return sec

    def number(sec_name: str, key: str) -> float:
        sec = section(sec_name)
        value = sec.get(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{path}:{sec_name}.{key}", f"expected a number, got {value!r}")
        return float(value)

    kwargs: dict[str, Any] = dict(
        s_m2=number("aircraft", "wing_area_m2"), cbar_m=number("aircraft", "chord_m"),
        b_m=number("aircraft", "span_m"), kx2=number("aircraft", "kx2"),
        ky2=number("aircraft", "ky2"), kz2=number("aircraft", "kz2"), kxz=number("aircraft", "kxz"),
        cm_de=number("symmetric", "Cmde"),
        cl_da=number("asymmetric", "Clda"), cl_dr=number("asymmetric", "Cldr"),
        cn_da=number("asymmetric", "Cnda"), cn_dr=number("asymmetric", "Cndr"),
    )
    if mass_kg is not None:
        kwargs["mass_kg"] = float(mass_kg)
    elif "mass_kg" in section("aircraft"):
        kwargs["mass_kg"] = number("aircraft", "mass_kg")
    if mismatch is not None:
        kwargs["mismatch"] = mismatch
    return AircraftModelParams(**kwargs)
