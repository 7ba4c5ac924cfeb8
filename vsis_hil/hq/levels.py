"""MIL-STD-1797A / MIL-F-8785C handling-qualities levels used by the analysis (DESIGN 3).

Short-period CAP and damping, per flight-phase category (DESIGN 3)::

    Cat A: Level 1 CAP 0.28-3.6,  zeta 0.35-1.30;  Level 2 CAP 0.16-10, zeta 0.25-2.0
    Cat B: Level 1 CAP 0.085-3.6, zeta 0.30-2.0;   Level 2 CAP 0.038-10, zeta 0.20-2.0
    Cat C: Level 1 CAP 0.16-3.6,  zeta 0.35-1.30;  Level 2 CAP 0.05-10,  zeta 0.25-2.0
    Level 3: zeta >= 0.15 (any CAP)

Equivalent time delay: Level 1 <= 0.10 s, Level 2 <= 0.20 s, Level 3 <= 0.25 s. Roll-mode time
constant, Class II, Cat A/B: Level 1 <= 1.4 s, Level 2 <= 3.0 s; Level 3 <= 10 s is MIL-F-8785C's
figure (DESIGN gives Levels 1 and 2 only), applied to Cat C as well. A level of 4 reads "worse
than Level 3".
"""

from __future__ import annotations

__all__ = ["CAP_ZETA_LIMITS", "LEVEL3_ZETA_MIN", "CATEGORIES", "cap_zeta_level", "delay_level", "roll_level",
           "level_text"]

#: category -> level -> ((CAP min, CAP max) [1/(g s^2)], (zeta min, zeta max))
CAP_ZETA_LIMITS: dict[str, dict[int, tuple[tuple[float, float], tuple[float, float]]]] = {
    "A": {1: ((0.28, 3.6), (0.35, 1.30)), 2: ((0.16, 10.0), (0.25, 2.0))},
    "B": {1: ((0.085, 3.6), (0.30, 2.0)), 2: ((0.038, 10.0), (0.20, 2.0))},
    "C": {1: ((0.16, 3.6), (0.35, 1.30)), 2: ((0.05, 10.0), (0.25, 2.0))},
}
LEVEL3_ZETA_MIN = 0.15
CATEGORIES = ("A", "B", "C")
_DELAY_S = (0.10, 0.20, 0.25)
_ROLL_T_S = (1.4, 3.0, 10.0)


def _check(category: str) -> dict:
    try:
        return CAP_ZETA_LIMITS[category]
    except KeyError:
        from vsis_hil.errors import ConfigError

        raise ConfigError("category", f"expected one of {', '.join(CATEGORIES)}, got {category!r}") from None


def cap_zeta_level(cap: float, zeta: float, category: str = "A") -> int:
    """Level (1, 2, 3; 4 = worse than 3) of a short period with ``cap`` [1/(g s^2)] and ``zeta``."""
    lim = _check(category)
    for level in (1, 2):
        (c0, c1), (z0, z1) = lim[level]
        if c0 <= cap <= c1 and z0 <= zeta <= z1:
            return level
    return 3 if zeta >= LEVEL3_ZETA_MIN else 4


def delay_level(tau_s: float) -> int:
    """Level of an equivalent time delay ``tau_s`` [s]."""
    for level, limit in enumerate(_DELAY_S, start=1):
        if tau_s <= limit:
            return level
    return 4


def roll_level(t_r_s: float, category: str = "A") -> int:
    """Level of a roll-mode time constant ``t_r_s`` [s], Class II (MIL-F-8785C)."""
    _check(category)
    if not t_r_s > 0:
        return 4
    for level, limit in enumerate(_ROLL_T_S, start=1):
        if t_r_s <= limit:
            return level
    return 4


def level_text(level: int) -> str:
    return ">3" if level > 3 else str(level)
