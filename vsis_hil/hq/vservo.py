"""The servo axis of :mod:`servo_emulator`, stepped for N independent runs at once.

Not a second implementation: every run is one row of 2-D float64 arrays and one call of the
kernel the servo node uses (:func:`servo_emulator.first_order.servo_step`, through
:func:`~servo_emulator.first_order.servo_step_rows`), so a batch run is the node's servo bit for
bit, non-finite inputs (built-in-test faults), headroom, the safety pilot's force and the
first-order model included. Each run has its own coefficients, transport delay and model, so a
batch may mix servo parameters.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np

from servo_emulator import model as nl
from servo_emulator.bank import check_model
from servo_emulator.first_order import MODELS, N_AXIS_COEFF, pack_axis, servo_step_rows
from servo_emulator.params import ServoAxisParams

__all__ = ["BatchServoAxis", "BatchServoOutputs"]


class BatchServoOutputs(NamedTuple):
    """One sample of N servo axes; every field shape ``(N,)`` (see :class:`servo_emulator.model.AxisOutputs`)."""

    surface_rad: np.ndarray
    servo_rad: np.ndarray
    current_a: np.ndarray
    i_max_a: np.ndarray
    saturated: np.ndarray
    torque_limited: np.ndarray
    reduction_active: np.ndarray
    overpowered: np.ndarray
    fault: np.ndarray
    cmd_delayed_rad: np.ndarray
    rate_limited: np.ndarray
    engaged: np.ndarray
    load_current_a: np.ndarray
    headroom_up_a: np.ndarray
    headroom_down_a: np.ndarray
    headroom_up_rad: np.ndarray
    headroom_down_rad: np.ndarray


_FLOAT_FIELDS = (("surface_rad", nl.O_SURFACE), ("servo_rad", nl.O_SERVO), ("current_a", nl.O_CURRENT),
                 ("i_max_a", nl.O_I_MAX), ("cmd_delayed_rad", nl.O_CMD_DELAYED), ("load_current_a", nl.O_LOAD),
                 ("headroom_up_a", nl.O_UP_A), ("headroom_down_a", nl.O_DOWN_A),
                 ("headroom_up_rad", nl.O_UP_RAD), ("headroom_down_rad", nl.O_DOWN_RAD))
_BOOL_FIELDS = (("saturated", nl.O_SAT), ("torque_limited", nl.O_TL), ("reduction_active", nl.O_RED),
                ("overpowered", nl.O_OVERPOWERED), ("fault", nl.O_FAULT), ("rate_limited", nl.O_RATE_LIMITED),
                ("engaged", nl.O_ENGAGED))


class BatchServoAxis:
    """N servo axes (one per run) with their state; :meth:`step` advances all by one sample.

    Parameters
    ----------
    params : ServoAxisParams or sequence of N
    n : int
        Batch size.
    dt : float
        Sample time, s (the same for every run).
    surface_rad, hinge_moment_nm : array_like, shape (N,) or scalar
        Initial state as :func:`servo_emulator.model.initial_state`: declutched, at rest.
    model : {"nonlinear", "first_order"} or sequence of N
        The reported model per run, as :class:`servo_emulator.bank.ServoAxis`.
    """

    def __init__(self, params: ServoAxisParams | Sequence[ServoAxisParams], n: int, dt: float = 1e-3,
                 surface_rad=0.0, hinge_moment_nm=0.0, model: str | Sequence[str] = "nonlinear") -> None:
        plist = [params] * n if isinstance(params, ServoAxisParams) else list(params)
        if len(plist) != n:
            raise ValueError(f"params: expected {n} (one per run), got {len(plist)}")
        self.n = n
        self.dt = float(dt)
        self.params = plist
        delays = [nl.prepare(p, self.dt).n_delay for p in plist]
        self.n_delay = max(delays) if delays else 0
        self.coeffs = np.array([pack_axis(p, self.dt) for p in plist]).reshape(n, N_AXIS_COEFF)
        self.state_rows = np.zeros((n, nl.state_size(self.n_delay)))
        self.inputs = np.zeros((n, nl.N_IN))
        self.outputs = np.zeros((n, nl.N_OUT))
        self.nl_outputs = np.zeros((n, nl.N_OUT))
        self.reset(surface_rad, hinge_moment_nm)
        self.set_model(model)

    def reset(self, surface_rad=0.0, hinge_moment_nm=0.0) -> None:
        """Declutched and at rest, as :func:`servo_emulator.model.initial_state` (the model stays)."""
        n = self.n
        surf = np.broadcast_to(np.asarray(surface_rad, dtype=float), (n,))
        h0 = np.broadcast_to(np.asarray(hinge_moment_nm, dtype=float), (n,))
        fo_on = self.state_rows[:, nl.S_FO_ON].copy()
        self.state_rows[:] = 0.0
        for k, p in enumerate(self.params):
            nl.state_array(nl.initial_state(p, float(surf[k]), float(h0[k])), self.n_delay, out=self.state_rows[k])
        self.state_rows[:, nl.S_FO_D] = self.state_rows[:, nl.S_D]
        self.state_rows[:, nl.S_FO_ON] = fo_on
        self._stepped = False

    def set_model(self, model: str | Sequence[str]) -> None:
        """Select the reported model per run (a name for all, or one per run); bumpless."""
        names = [model] * self.n if isinstance(model, str) else list(model)
        if len(names) != self.n:
            raise ValueError(f"model: expected {self.n} (one per run), got {len(names)}")
        on = np.array([MODELS.index(check_model(m)) for m in names], dtype=float)
        if self._stepped:
            # the first order starts from the present surface, as ServoAxis.set_model
            start = (on != 0.0) & (self.state_rows[:, nl.S_FO_ON] == 0.0)
            self.state_rows[start, nl.S_FO_D] = self.nl_outputs[start, nl.O_SURFACE]
        self.state_rows[:, nl.S_FO_ON] = on

    @property
    def model(self) -> tuple[str, ...]:
        """The reported model of every run."""
        return tuple(MODELS[int(v)] for v in self.state_rows[:, nl.S_FO_ON])

    def step(self, cmd_rad, hinge_moment_nm, pressure_alt_m, engaged, mech_rad, sp_force_n=0.0,
             fault_inject=False, hinge_gradient_nm_rad=np.nan) -> BatchServoOutputs:
        """Advance every axis by one sample; arguments are arrays of shape (N,) (or scalars).

        Same meaning as :class:`servo_emulator.model.AxisInputs`.
        """
        u = self.inputs
        u[:, nl.I_CMD] = cmd_rad
        u[:, nl.I_H] = hinge_moment_nm
        u[:, nl.I_ALT] = pressure_alt_m
        u[:, nl.I_ENGAGED] = engaged
        u[:, nl.I_MECH] = mech_rad
        u[:, nl.I_FORCE] = sp_force_n
        u[:, nl.I_GRAD] = hinge_gradient_nm_rad
        u[:, nl.I_FAULT] = fault_inject
        servo_step_rows(self.coeffs, self.state_rows, u, self.outputs, self.nl_outputs)
        self._stepped = True
        o = self.outputs
        fields = {name: o[:, k].copy() for name, k in _FLOAT_FIELDS}
        fields.update({name: o[:, k] != 0.0 for name, k in _BOOL_FIELDS})
        return BatchServoOutputs(**fields)
