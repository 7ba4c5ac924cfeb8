"""The INDI variable-stability control law (Scholten et al. 2020, section III) as pure cores.

Modules, in the order of one control step:

- :mod:`~vsis_hil.control.filters`: sensor conditioning filters (value objects, vectorised)
- :mod:`~vsis_hil.control.model`: the controller's own aircraft model (inertia, effectiveness)
- :mod:`~vsis_hil.control.reference`: CAP and roll reference models (eq. 14-17)
- :mod:`~vsis_hil.control.outer`: Euler kinematics, linear controller support, sideslip (eq. 12)
- :mod:`~vsis_hil.control.indi`: INDI increment (eq. 11) and pseudo-control hedging (eq. 13)
- :mod:`~vsis_hil.control.settings`: run-time experimenter settings, stage then commit
- :mod:`~vsis_hil.control.law`: the whole step (:func:`law_step`) and :class:`ControlLaw`
- :mod:`~vsis_hil.control.capr`: the CAPR model (reference model alone) for the bench
- :mod:`~vsis_hil.control.design`: the reference model's K_theta, T_theta2 from a LOES fit of the plant

None of them imports ``can`` or ``mcap``.
"""

from vsis_hil.control.law import ControlLaw, LawInputs, SurfaceCommands
from vsis_hil.control.params import ControlParams, TrimInfo, VssSettings

__all__ = ["ControlLaw", "LawInputs", "SurfaceCommands", "ControlParams", "TrimInfo", "VssSettings"]
