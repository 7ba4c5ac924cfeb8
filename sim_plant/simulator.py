"""The stateful plant the CAN node and the bench drive: one aircraft, fixed step, sensors included.

:class:`PlantSimulator` wraps the pure parts (:class:`~sim_plant.eom.PlantModel`,
:func:`true_readings`, :func:`~sim_plant.hinge.hinge_moments`, :class:`~sim_plant.sensors.SensorModel`,
:class:`~sim_plant.turbulence.DrydenTurbulence`) and keeps the state between steps.

Timing convention (as python-control's discrete systems): ``step(u_k)`` returns the outputs
``y_k = h(x_k, u_k)`` at the *start* of the step, time ``t_k``, and advances the state to
``x_{k+1}``. The outputs therefore see the inputs of the same tick at once where the physics does
(angular and linear accelerations, hinge moments), and no extra derivative evaluation is spent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from sim_plant import atmosphere
from sim_plant.eom import STATE_NAMES, ControlInputs, PlantModel, euler_from_quat, rk4
from sim_plant.hinge import hinge_moments
from sim_plant.params import SENSOR_NAMES, PlantParams
from sim_plant.sensors import SensorModel
from sim_plant.trim import TrimResult
from sim_plant.turbulence import DrydenTurbulence

__all__ = ["PlantOutputs", "PlantSimulator", "true_readings", "DT_S"]

#: the bench's plant step, 1 kHz
DT_S = 1e-3


@dataclass
class PlantOutputs:
    """Everything the plant tells the world at one sample (time ``time_s``, the start of the step).

    ``state`` is the true state (model body axes, :data:`~sim_plant.eom.STATE_NAMES`), ``truth``
    and ``sensors`` the true and the measured readings as dicts keyed by
    :data:`~sim_plant.params.SENSOR_NAMES`; hinge moments [N m], positive in the direction of
    positive deflection.
    """

    time_s: float
    state: tuple
    truth: dict
    sensors: dict
    he_nm: float
    ha_nm: float
    hr_nm: float
    qbar_pa: float
    mach: float
    rho_kg_m3: float
    tas_m_s: float
    alpha_rad: float
    beta_rad: float

    def state_dict(self) -> dict:
        return dict(zip(STATE_NAMES, self.state))


def true_readings(model: PlantModel, x: Sequence[float], xdot: Sequence[float], aux: Sequence[float],
                  accel_location_m: Sequence[float] = (0.0, 0.0, 0.0)) -> tuple:
    """The 18 true readings (:data:`~sim_plant.params.SENSOR_NAMES`) from a state, its derivative and
    the auxiliary values of ``model.rhs(..., full=True)``; also returns ``(mach, alpha_fus_rad)``.

    Rates, angular accelerations, attitude and load factors are in the fuselage reference axes
    (pitched ``reference.alpha_rad`` above the model's body axes); load factors at
    ``accel_location_m`` (fuselage axes from the centre of gravity): ``nx = f_x/g``, ``ny = f_y/g``,
    ``nz = -f_z/g`` (1 in level flight), ``f`` the specific force.

    Returns
    -------
    (readings, mach, alpha_fus_rad) : (tuple of 18 floats, float, float)
    """
    ar = model.reference.alpha_rad
    ca, sa = math.cos(ar), math.sin(ar)
    g = model.aircraft.g_m_s2
    V, alpha_b, beta, qbar, rho, _adot, fx, fy, fz = aux
    p, q, r = x[3], x[4], x[5]
    pd, qd, rd = xdot[3], xdot[4], xdot[5]
    # body (reference stability) axes -> fuselage axes: a rotation by alpha_ref about y
    pf, rf = p * ca - r * sa, p * sa + r * ca
    pdf, rdf = pd * ca - rd * sa, pd * sa + rd * ca
    fxf, fzf = fx * ca - fz * sa, fx * sa + fz * ca
    rx, ry, rz = accel_location_m
    if rx or ry or rz:
        # f_loc = f + omega_dot x r + omega x (omega x r)
        wxr = (q * rz - rf * ry, rf * rx - pf * rz, pf * ry - q * rx)
        fxf += qd * rz - rdf * ry + q * wxr[2] - rf * wxr[1]
        fy += rdf * rx - pdf * rz + rf * wxr[0] - pf * wxr[2]
        fzf += pdf * ry - qd * rx + pf * wxr[1] - q * wxr[0]
    h2, s2 = math.cos(0.5 * ar), math.sin(0.5 * ar)
    q0, q1, q2, q3 = x[6], x[7], x[8], x[9]
    # fuselage attitude: q (x) (cos a/2, 0, sin a/2, 0)
    phi, theta, psi = euler_from_quat(q0 * h2 - q2 * s2, q1 * h2 + q3 * s2, q2 * h2 + q0 * s2, q3 * h2 - q1 * s2)
    h = x[12]
    t_k, p_pa, _rho, a_m_s = atmosphere.isa(h)
    mach = V / a_m_s
    qc = p_pa * ((1.0 + 0.2 * mach * mach) ** 3.5 - 1.0)
    ias = atmosphere.A0_M_S * math.sqrt(5.0 * ((qc / atmosphere.P0_PA + 1.0) ** (2.0 / 7.0) - 1.0))
    alpha_f = alpha_b + ar
    return ((pf, q, rf, pdf, qd, rdf, phi, theta, psi, V, alpha_f, beta, ias, h, xdot[12],
             fxf / g, fy / g, -fzf / g), mach, alpha_f)


class PlantSimulator:
    """One simulated aircraft stepping at a fixed rate.

    Parameters
    ----------
    params : PlantParams
    trim_result : TrimResult
        the initial condition and the reference of the aerodynamic expansion.
    dt_s : float
        default step [s] (1 kHz).

    Examples
    --------
    >>> from sim_plant.params import PlantParams
    >>> from sim_plant.trim import trim
    >>> p = PlantParams()
    >>> sim = PlantSimulator(p, trim(p, 4000.0, tas_m_s=110.0))
    >>> out = sim.step(sim.trim.inputs)
    >>> round(out.truth["tas_m_s"], 6)
    110.0
    """

    def __init__(self, params: PlantParams, trim_result: TrimResult, dt_s: float = DT_S) -> None:
        self.params = params
        self.dt_s = float(dt_s)
        self.reset(trim_result)

    def reset(self, trim_result: TrimResult | None = None, state: Sequence[float] | None = None,
              time_s: float = 0.0) -> None:
        """Back to a trim (a new one re-expands the aerodynamics about it), optionally to a given
        ``state`` (14 values, model body axes); restarts noise and turbulence from their seeds."""
        if trim_result is not None:
            self.trim = trim_result
            self.model = PlantModel(self.params.aircraft, trim_result.reference,
                                    self.params.turbulence.wind_ned_m_s)
            self.turbulence = DrydenTurbulence(self.params.turbulence, trim_result.tas_m_s,
                                               trim_result.alt_m, self.dt_s)
            self.sensors = SensorModel(self.params.sensors)
        self.state = tuple(float(v) for v in (state if state is not None else self.trim.state))
        if len(self.state) != len(STATE_NAMES):
            raise ValueError(f"state: expected {len(STATE_NAMES)} values, got {len(self.state)}")
        self.time_s = float(time_s)
        self.turbulence.reset()
        self.sensors.reset()
        self._rhs = self.model.rhs
        self._loc = tuple(self.params.sensors.accel_location_m)

    def step(self, inputs: ControlInputs | Sequence[float], dt_s: float | None = None) -> PlantOutputs:
        """Outputs at the current time with ``inputs`` applied, then advance one step."""
        dt = self.dt_s if dt_s is None else dt_s
        u = inputs.as_tuple() if isinstance(inputs, ControlInputs) else tuple(inputs)
        gust = self.turbulence.step()
        x = self.state
        xdot, aux = self._rhs(x, u, gust, True)
        readings, mach, alpha_f = true_readings(self.model, x, xdot, aux, self._loc)
        he, ha, hr = hinge_moments(self.params.hinge, aux[3], alpha_f, aux[2], u[0], u[1], u[2], u[3])
        measured = self.sensors.sample(np.array(readings)).tolist()
        out = PlantOutputs(time_s=self.time_s, state=x, truth=dict(zip(SENSOR_NAMES, readings)),
                           sensors=dict(zip(SENSOR_NAMES, measured)), he_nm=he, ha_nm=ha, hr_nm=hr,
                           qbar_pa=aux[3], mach=mach, rho_kg_m3=aux[4], tas_m_s=aux[0],
                           alpha_rad=alpha_f, beta_rad=aux[2])
        self.state = rk4(self._rhs, x, u, gust, dt, xdot)
        self.time_s += dt
        return out

    def advance(self, inputs: ControlInputs | Sequence[float], n_steps: int, dt_s: float | None = None) -> tuple:
        """``n_steps`` steps of the dynamics only (no outputs, sensors or turbulence): the fast path
        for offline runs with held inputs. Returns the final state."""
        dt = self.dt_s if dt_s is None else dt_s
        u = inputs.as_tuple() if isinstance(inputs, ControlInputs) else tuple(inputs)
        x = self.state
        rhs = self._rhs
        zero = (0.0, 0.0, 0.0)
        for _ in range(n_steps):
            x = rk4(rhs, x, u, zero, dt)
        self.state = x
        self.time_s += n_steps * dt
        return x
