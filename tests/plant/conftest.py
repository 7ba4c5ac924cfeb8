"""Fixtures of the plant tests: default parameters, trims, a coefficient set without aerodynamics."""

from __future__ import annotations

import pytest
import yaml

from sim_plant.coefficients import DATA_DIR
from sim_plant.params import PlantParams
from sim_plant.trim import trim


@pytest.fixture(scope="session")
def params() -> PlantParams:
    return PlantParams()


@pytest.fixture(scope="session")
def trim_4000(params):
    return trim(params, 4000.0, tas_m_s=110.0)


@pytest.fixture(scope="session")
def trim_2000(params):
    return trim(params, 2000.0, tas_m_s=90.0)


@pytest.fixture(scope="session")
def no_aero_set(tmp_path_factory) -> str:
    """The citation2 file with every derivative set to zero: a body with mass and inertia only."""
    data = yaml.safe_load((DATA_DIR / "citation2.yaml").read_text())
    for section in ("symmetric", "asymmetric"):
        data[section] = {k: 0.0 for k in data[section]}
    data["name"] = "no_aero"
    path = tmp_path_factory.mktemp("sets") / "no_aero.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)
