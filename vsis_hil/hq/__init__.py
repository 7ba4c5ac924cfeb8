"""Handling-qualities analysis of the bench (paper sections II, IV, V; DESIGN 3).

What the pilot gets for what the experimenter asked: the vectorised closed loop that flies many
runs at once (:mod:`vsis_hil.hq.batch`), the achieved CAP, damping, delay and roll time constant
from a frequency sweep of the full system (:mod:`vsis_hil.hq.verify`), the MIL-STD-1797A levels
(:mod:`vsis_hil.hq.levels`), the system-limit map of actuator saturation over CAP x damping and
over altitude x speed (:mod:`vsis_hil.hq.limits`), the charts (:mod:`vsis_hil.hq.charts`) and the
``vsis-hil hq`` commands (:mod:`vsis_hil.cli.hq`). docs/hq.md has the measured numbers.
"""
