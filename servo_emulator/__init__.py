"""Emulator of the Citation II autopilot servos that the experimental fly-by-wire system drives.

Torque-limited servos (current band, cable stretch, hinge-moment load, rate limit, transport
delay, mechanical stops, FL135 torque reduction) and the dual-trigger engage interlock, as pure
cores (Scholten et al. 2020, section VI; DESIGN 2.2). See ``docs/servo.md``.

Modules: :mod:`~servo_emulator.params` (configuration), :mod:`~servo_emulator.model` (non-linear
servo), :mod:`~servo_emulator.first_order` (first-order approximation and the kernel stepping it
beside the non-linear model), :mod:`~servo_emulator.bank` (``ServoAxis`` and ``ServoBank``),
:mod:`~servo_emulator.interlock` (engage interlock), :mod:`~servo_emulator.mutants` (broken
interlocks for verification). The static authority and its calibration need the plant as well and
live in :mod:`vsis_hil.authority`; the command line (``vsis-hil servo``) in :mod:`vsis_hil.cli.servo`.
"""
