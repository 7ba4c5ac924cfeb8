"""Replay of recorded flight data through the real bus protocol, and log interchange.

Recordings (CAN logs python-can reads, our MCAP, CSV with a YAML mapping, MATLAB .mat) are read
and checked whole (:mod:`~vsis_hil.replay.inputs`) into a frame sequence
(:mod:`~vsis_hil.replay.frames`), then

* ``frames`` mode (:mod:`~vsis_hil.replay.player`) sends the frames onto the buses with their
  original timing, absolutely scheduled (:mod:`~vsis_hil.replay.timing`);
* ``sensors`` and ``commands`` modes (:mod:`~vsis_hil.replay.openloop`) feed the recorded sensor
  and stick frames into the live controller logic, or the recorded surface commands into the live
  servo emulators and plant, and compare their outputs with the recorded ones.

:mod:`~vsis_hil.replay.export` writes bench logs as candump/.asc/.blf/.trc/CSV/.mat,
:mod:`~vsis_hil.replay.canio` lets python-can's own ``can_logger``/``can_player`` use our MCAP,
and :mod:`~vsis_hil.replay.synth` makes synthetic flight recordings in every format. The user's
guide is ``docs/replay.md``.
"""

from vsis_hil.replay.frames import Recording, decode_frames, protocol_decoder, resolve_channels
from vsis_hil.replay.inputs import load_mapping, load_recording
from vsis_hil.replay.timing import TimingOptions, TimingReport, run_schedule, schedule

__all__ = ["Recording", "load_recording", "load_mapping", "resolve_channels", "decode_frames",
           "protocol_decoder", "TimingOptions", "TimingReport", "schedule", "run_schedule"]
