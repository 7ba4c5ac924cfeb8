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

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from sim_plant import kernels
from sim_plant.eom import STATE_NAMES, ControlInputs, PlantModel
from sim_plant.params import SENSOR_NAMES, PlantParams
from sim_plant.sensors import SensorModel
from sim_plant.trim import TrimResult
from sim_plant.turbulence import DrydenTurbulence

__all__ = ["PlantOutputs", "PlantSimulator", "true_readings", "DT_S"]

#: the bench's plant step, 1 kHz
DT_S = 1e-3
#: samples of random numbers drawn at a time (the sensor model's block)
_BLOCK = 1024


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


def true_readings(model: PlantModel, x: Sequence[float], xdot: Sequence[float], aux: Sequence[float],
                  accel_location_m: Sequence[float] = (0.0, 0.0, 0.0)) -> tuple:
    """The 18 true readings (:data:`~sim_plant.params.SENSOR_NAMES`) from a state, its derivative and
    the auxiliary values of ``model.rhs(..., full=True)``; also returns ``(mach, alpha_fus_rad)``.

    Rates, angular accelerations, attitude and load factors are in the fuselage reference axes
    (pitched ``reference.alpha_rad`` above the model's body axes); load factors at
    ``accel_location_m`` (fuselage axes from the centre of gravity): ``nx = f_x/g``, ``ny = f_y/g``,
    ``nz = -f_z/g`` (1 in level flight), ``f`` the specific force. The arithmetic is
    :func:`sim_plant.kernels.true_readings`.

    Returns
    -------
    (readings, mach, alpha_fus_rad) : (tuple of 18 floats, float, float)
    """
    k = kernels.pack_plant(model.constants, model.reference.alpha_rad, accel_location_m)
    r = np.empty(len(SENSOR_NAMES))
    mach, alpha_f = kernels.true_readings(np.asarray(x, dtype=float), np.asarray(xdot, dtype=float),
                                          np.asarray(aux, dtype=float), k, r)
    return tuple(r.tolist()), float(mach), float(alpha_f)


class PlantSimulator:
    """One simulated aircraft stepping at a fixed rate.

    Two ways to drive it: :meth:`step` returns a :class:`PlantOutputs` (dicts of readings), and
    :meth:`step_into` is the allocation-free path of the plant node, which fills the preallocated
    :attr:`out` array (layout of :mod:`sim_plant.kernels`: ``sensors``, ``truth``, ``loads`` and
    ``air`` are views into it) and advances :attr:`x`. Both run the compiled
    :func:`sim_plant.kernels.plant_full_step`.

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

    @property
    def state(self) -> tuple:
        """The true state as a tuple of 14 floats."""
        return tuple(self.x.tolist())

    @state.setter
    def state(self, value: Sequence[float]) -> None:
        self.x[:] = value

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
            #: packed parameters: aerodynamics, readings at the accelerometer location, hinge moments
            self.k = kernels.pack_plant(self.model.constants, trim_result.reference.alpha_rad,
                                        self.params.sensors.accel_location_m, self.params.hinge)
            P = np.zeros(kernels.N_P)
            P[kernels.P_K:kernels.P_K + kernels.N_K] = self.k
            P[kernels.P_SP:kernels.P_SP + self.sensors.sp.size] = self.sensors.sp.ravel()
            P[kernels.P_T:kernels.P_T + kernels.N_T] = self.turbulence.t
            self._P = P
            n_len = self.sensors.buf.shape[1]
            self._mem = np.zeros(kernels.mem_size(n_len))
            self._block = np.zeros((_BLOCK, kernels.B_COLS))
            m = self._mem
            #: views into the kernel's memory: the state (advanced in place), the inputs the caller
            #: may write for :meth:`step_into`, and the outputs of the last step
            self.x = m[kernels.M_X:kernels.M_X + len(STATE_NAMES)]
            self.u = m[kernels.M_U:kernels.M_U + 5]
            self.out = m[kernels.M_OUT:kernels.M_OUT + kernels.N_OUT]
            self.sensors_out = self.out[kernels.O_SENS:kernels.O_SENS + len(SENSOR_NAMES)]
            self.truth_out = self.out[kernels.O_TRUTH:kernels.O_TRUTH + len(SENSOR_NAMES)]
            self.loads_out = self.out[kernels.O_LOAD:kernels.O_LOAD + 3]
            self.air_out = self.out[kernels.O_AIR:kernels.O_AIR + 6]
            m[kernels.M_LEN] = n_len
            m[kernels.M_TURB] = 1.0 if self.turbulence.enabled else 0.0
        x = tuple(float(v) for v in (state if state is not None else self.trim.state))
        if len(x) != len(STATE_NAMES):
            raise ValueError(f"state: expected {len(STATE_NAMES)} values, got {len(x)}")
        m = self._mem
        m[kernels.M_X:kernels.M_X + len(STATE_NAMES)] = x
        m[kernels.M_GUST:kernels.M_GUST + 3] = 0.0
        m[kernels.M_SST:kernels.M_SST + 2] = 0.0
        m[kernels.M_TX:kernels.M_TX + 5] = 0.0
        self.time_s = float(time_s)
        self.turbulence.reset()
        self.sensors.reset()
        self._refill()

    def _refill(self) -> None:
        """The next 1024 samples of sensor noise (times the deviation, plus the bias) and turbulence
        white noise, from the two seeded generators (the sequences of :class:`SensorModel` and
        :class:`DrydenTurbulence`)."""
        s, t, b = self.sensors, self.turbulence, self._block
        if s.any_noise:
            b[:, kernels.B_SENS:kernels.B_SENS + len(SENSOR_NAMES)] = (
                s._rng.standard_normal((_BLOCK, len(SENSOR_NAMES))) * s.noise_sd + s.bias)
        else:
            b[:, kernels.B_SENS:kernels.B_SENS + len(SENSOR_NAMES)] = s.bias
        if t.enabled:
            b[:, kernels.B_TURB:kernels.B_TURB + 3] = t._rng.standard_normal((_BLOCK, 3))
        self._mem[kernels.M_ROW] = 0.0

    def step_into(self, u: np.ndarray | None = None, dt_s: float | None = None) -> None:
        """Outputs at the current time with inputs ``u`` (5 floats, :data:`~sim_plant.eom.INPUT_NAMES`;
        ``None``: the values written into :attr:`u`) into :attr:`out`, then advance :attr:`x` one
        step; nothing is allocated."""
        if u is not None:
            self.u[:] = u
        dt = self.dt_s if dt_s is None else dt_s
        if kernels.plant_sim_tick(self._mem, self._P, self._block, dt) == _BLOCK:
            self._refill()
        self.time_s += dt

    def step(self, inputs: ControlInputs | Sequence[float], dt_s: float | None = None) -> PlantOutputs:
        """Outputs at the current time with ``inputs`` applied, then advance one step."""
        self.u[:] = inputs.as_tuple() if isinstance(inputs, ControlInputs) else tuple(inputs)
        x = self.state
        t = self.time_s
        self.step_into(None, dt_s)
        o = self.out.tolist()
        sens = o[kernels.O_SENS:kernels.O_SENS + len(SENSOR_NAMES)]
        truth = o[kernels.O_TRUTH:kernels.O_TRUTH + len(SENSOR_NAMES)]
        he, ha, hr = o[kernels.O_LOAD:kernels.O_LOAD + 3]
        qbar, mach, rho, tas, alpha_f, beta = o[kernels.O_AIR:kernels.O_AIR + 6]
        return PlantOutputs(time_s=t, state=x, truth=dict(zip(SENSOR_NAMES, truth)),
                            sensors=dict(zip(SENSOR_NAMES, sens)), he_nm=he, ha_nm=ha, hr_nm=hr,
                            qbar_pa=qbar, mach=mach, rho_kg_m3=rho, tas_m_s=tas, alpha_rad=alpha_f, beta_rad=beta)

    def advance(self, inputs: ControlInputs | Sequence[float], n_steps: int, dt_s: float | None = None) -> tuple:
        """``n_steps`` steps of the dynamics only (no outputs, sensors or turbulence): the fast path
        for offline runs with held inputs. Returns the final state."""
        dt = self.dt_s if dt_s is None else dt_s
        u = np.array(inputs.as_tuple() if isinstance(inputs, ControlInputs) else tuple(inputs), dtype=float)
        kernels.plant_advance(self.x, u, np.zeros(3), self.k, float(dt), int(n_steps),
                              self._mem[kernels.M_WORK:kernels.M_WORK + kernels.N_WORK])
        self.time_s += n_steps * dt
        return self.state
