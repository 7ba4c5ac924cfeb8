"""Helpers of the replay tests (a module of its own: ``conftest`` is not a unique module name)."""

from __future__ import annotations


def frame_keys(frames):
    """(bus, id, data) of every frame, in order: what a replay must reproduce exactly."""
    return [(m.channel, m.arbitration_id, bytes(m.data)) for m in frames]


def relative_times(frames):
    t0 = frames[0].timestamp
    return [m.timestamp - t0 for m in frames]
