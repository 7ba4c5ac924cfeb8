"""Hinge moments of the elevator, aileron and rudder: the servo load.

The moment the air exerts on a surface about its hinge, positive in the direction of positive
deflection (DESIGN 2.2: the servo current, hence the torque-limited authority, follows from it)::

    H = qbar * S_s * c_s * (Ch0 + Ch_alpha * flow_angle + Ch_delta * delta [+ Ch_tab * tab])   [N m]

Deflection signs are the derivative table's: elevator positive trailing edge down, aileron positive
right aileron down (``Clda < 0``), rudder positive trailing edge left (``Cndr < 0``). The flow angle
is measured so that a positive flow angle loads the surface the way a positive deflection does:
``alpha`` for the elevator (and the aileron circuit, where it cancels: ``Ch_alpha = 0`` by default),
``-beta`` for the rudder (a positive sideslip pushes the rudder's trailing edge to the left).
Only the elevator has a trim-tab input. The coefficients are our assumptions (docs/plant.md).
"""

from __future__ import annotations

import numpy as np

from sim_plant.params import ElevatorHinge, HingeParams, SurfaceHinge

__all__ = ["hinge_moments", "hinge_moments_array", "elevator_hinge_moment", "tab_for_zero_hinge_moment"]


def elevator_hinge_moment(h: ElevatorHinge, qbar_pa: float, alpha_rad: float, de_rad: float,
                          tab_rad: float) -> float:
    """Elevator hinge moment [N m]."""
    return qbar_pa * h.area_m2 * h.chord_m * (h.ch0 + h.ch_alpha * alpha_rad + h.ch_delta * de_rad
                                              + h.ch_tab * tab_rad)


def _surface(h: SurfaceHinge, qbar_pa, flow_rad, delta_rad):
    return qbar_pa * h.area_m2 * h.chord_m * (h.ch0 + h.ch_alpha * flow_rad + h.ch_delta * delta_rad)


def hinge_moments(hinge_params: HingeParams, qbar_pa: float, alpha_rad: float, beta_rad: float,
                  de_rad: float, da_rad: float, dr_rad: float, tab_rad: float) -> tuple[float, float, float]:
    """Hinge moments of elevator, aileron circuit and rudder.

    Parameters
    ----------
    hinge_params : HingeParams
    qbar_pa : float
        dynamic pressure [Pa].
    alpha_rad, beta_rad : float
        angle of attack of the fuselage reference line and sideslip angle [rad] (as the plant's
        air-data outputs ``alpha_rad`` and ``beta_rad``).
    de_rad, da_rad, dr_rad : float
        surface deflections [rad], signs as the module docstring.
    tab_rad : float
        elevator trim-tab deflection [rad], positive trailing edge down.

    Returns
    -------
    (he_nm, ha_nm, hr_nm) : tuple of float
        hinge moments [N m], positive in the direction of positive deflection.
    """
    hp = hinge_params
    return (elevator_hinge_moment(hp.elevator, qbar_pa, alpha_rad, de_rad, tab_rad),
            _surface(hp.aileron, qbar_pa, alpha_rad, da_rad),
            _surface(hp.rudder, qbar_pa, -beta_rad, dr_rad))


def hinge_moments_array(hinge_params: HingeParams, qbar_pa, alpha_rad, beta_rad, de_rad, da_rad,
                        dr_rad, tab_rad) -> np.ndarray:
    """:func:`hinge_moments` over arrays of any common shape; returns shape ``(..., 3)``."""
    he, ha, hr = hinge_moments(hinge_params, *(np.asarray(a, dtype=float) for a in
                                               (qbar_pa, alpha_rad, beta_rad, de_rad, da_rad, dr_rad, tab_rad)))
    return np.stack(np.broadcast_arrays(he, ha, hr), axis=-1)


def tab_for_zero_hinge_moment(h: ElevatorHinge, alpha_rad: float, de_rad: float) -> float:
    """Trim-tab angle [rad] that makes the elevator hinge moment zero at ``alpha_rad``, ``de_rad``."""
    if h.ch_tab == 0.0:
        raise ValueError("the elevator hinge model has ch_tab = 0: the tab cannot trim the hinge moment")
    return -(h.ch0 + h.ch_alpha * alpha_rad + h.ch_delta * de_rad) / h.ch_tab
