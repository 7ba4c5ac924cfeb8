"""The scenarios of the interlock verification, collected from the modules that define them.

:data:`SCENARIO_MODULES` lists the modules in the order their scenarios run: the requirement
cases and fault injections (:mod:`vsis_hil.verify.scenarios`), then the attacks
(:mod:`vsis_hil.verify.attacks`). Each scenario is a function marked with
:func:`vsis_hil.verify.suite.scenario`; a new one goes into one of these modules (or a new module
added here) and nowhere else.
"""

from __future__ import annotations

from types import ModuleType
from typing import Iterable

from vsis_hil.errors import ConfigError
from vsis_hil.verify import attacks, scenarios
from vsis_hil.verify.suite import Scenario

__all__ = ["SCENARIO_MODULES", "SCENARIOS", "scenarios_of", "select"]

#: the modules whose scenarios make the suite, in the order they run
SCENARIO_MODULES: tuple[ModuleType, ...] = (scenarios, attacks)


def scenarios_of(module: ModuleType) -> list[Scenario]:
    """The scenarios ``module`` defines (not those it imports), in the order it defines them."""
    return [fn.scenario for fn in vars(module).values()
            if isinstance(getattr(fn, "scenario", None), Scenario) and fn.__module__ == module.__name__]


def _registry() -> dict[str, Scenario]:
    out: dict[str, Scenario] = {}
    for module in SCENARIO_MODULES:
        for sc in scenarios_of(module):
            if sc.id in out:
                raise ValueError(f"scenario {sc.id} defined twice: in {out[sc.id].run.__module__} and {module.__name__}")
            out[sc.id] = sc
    return out


#: scenario id -> scenario, in the order they run
SCENARIOS: dict[str, Scenario] = _registry()


def select(ids: Iterable[str] | None = None) -> list[Scenario]:
    """Scenarios by id or requirement id (all when ``ids`` is empty), in registry order."""
    if not ids:
        return list(SCENARIOS.values())
    want = {i.strip().upper() for i in ids if i.strip()}
    unknown = sorted(w for w in want if w not in SCENARIOS and not any(w in s.requirements for s in SCENARIOS.values()))
    if unknown:
        raise ConfigError("--only", f"expected scenario or requirement ids ({', '.join(SCENARIOS)}), got {unknown[0]!r}")
    return [s for s in SCENARIOS.values() if s.id in want or want & set(s.requirements)]
