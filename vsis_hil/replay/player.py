"""``frames`` mode: the raw frames of a recording onto the buses, with their original timing.

The recording is read and checked whole before the first frame goes out
(:func:`~vsis_hil.replay.inputs.load_recording`), every frame's bus is resolved before sending,
and then :func:`~vsis_hil.replay.timing.run_schedule` sends each frame at its absolute time. A
bus that refuses a frame stops the replay with :class:`~vsis_hil.errors.BusError` naming the bus
and the frame.
"""

from __future__ import annotations

import contextlib
from typing import Iterator, Mapping, Sequence

import can

from vsis_hil.errors import BusError, ConfigError
from vsis_hil.protocol.buses import BusConfig, open_bus
from vsis_hil.replay.timing import TimingOptions, TimingReport, run_schedule, schedule

__all__ = ["replay_frames", "open_buses"]


@contextlib.contextmanager
def open_buses(configs: Mapping[str, BusConfig], names: Sequence[str] | None = None
               ) -> Iterator[dict[str, can.BusABC]]:
    """Open the named buses (default all of ``configs``) and shut them all down afterwards."""
    names = list(configs) if names is None else list(names)
    opened: dict[str, can.BusABC] = {}
    try:
        for n in names:
            if n not in configs:
                raise ConfigError("buses", f"expected a configured bus ({', '.join(configs)}), got {n!r}")
            opened[n] = open_bus(n, configs[n])
        yield opened
    finally:
        for bus in opened.values():
            bus.shutdown()


def replay_frames(frames: Sequence[can.Message], buses: Mapping[str, can.BusABC],
                  options: TimingOptions | None = None, **timing_kw) -> TimingReport:
    """Send ``frames`` (``channel`` = bus name, ``timestamp`` = log time) onto ``buses``.

    Parameters
    ----------
    frames : sequence of can.Message
        Usually ``load_recording(...).frames``.
    buses : mapping
        Bus name -> open python-can bus; every bus the frames name must be there.
    options : TimingOptions, optional
        Speed, window, loop; ``timing_kw`` passes them directly (``replay_frames(f, b, afap=True)``).
    **timing_kw
        ``clock`` and ``sleep`` go to :func:`run_schedule`; the rest build the TimingOptions.

    Returns
    -------
    TimingReport
        Frames sent and the timing error of each.
    """
    run_kw = {k: timing_kw.pop(k) for k in ("clock", "sleep") if k in timing_kw}
    if options is None:
        options = TimingOptions(**timing_kw)
    elif timing_kw:
        raise ConfigError("options", "expected TimingOptions or keyword arguments, got both")
    index, offsets = schedule([m.timestamp for m in frames], options)
    missing = sorted({frames[i].channel for i in set(index.tolist())} - set(buses))
    if missing:
        raise ConfigError("buses", f"expected an open bus for {', '.join(map(str, missing))} "
                                   f"(the recording has frames on it), have {', '.join(buses) or 'none'}")
    # bound methods and messages resolved once: the send loop does nothing else
    sends = [buses[frames[i].channel].send for i in index.tolist()]
    msgs = [frames[i] for i in index.tolist()]

    def send(j: int) -> None:
        try:
            sends[j](msgs[j])
        except can.CanError as err:
            m = msgs[j]
            raise BusError(f"bus {m.channel!r} refused frame {int(index[j]) + 1} of the recording "
                           f"(id 0x{m.arbitration_id:X}, log time {m.timestamp:.6f} s): {err}") from err

    report = run_schedule(offsets, send, options, **run_kw)
    for m in msgs:
        report.frames_per_bus[m.channel] = report.frames_per_bus.get(m.channel, 0) + 1
    return report
