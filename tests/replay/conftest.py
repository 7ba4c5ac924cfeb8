"""Fixtures of the replay tests: one synthetic recording written in every input format."""

from __future__ import annotations

import uuid

import can
import pytest

from vsis_hil.protocol import load_protocol
from vsis_hil.replay.synth import scripted_frames, write_formats


@pytest.fixture(scope="session")
def protocol():
    return load_protocol()


@pytest.fixture(scope="session")
def synth_frames(protocol):
    """0.3 s of the scripted task with sensor noise: about 2200 frames on both buses."""
    return scripted_frames(0.3, protocol=protocol, noise=1.0, seed=7)


@pytest.fixture(scope="session")
def synth_files(synth_frames, protocol, tmp_path_factory):
    """format -> path of ``synth_frames`` written in that format."""
    return write_formats(synth_frames, tmp_path_factory.mktemp("synth"), "flight", protocol=protocol)


@pytest.fixture
def virtual_buses():
    """Two private virtual channels: senders and receivers for fbw and sim, shut down after."""
    tag = uuid.uuid4().hex[:8]
    opened = []

    def bus(name):
        b = can.Bus(interface="virtual", channel=f"replay_{name}_{tag}")
        opened.append(b)
        return b

    tx = {n: bus(n) for n in ("fbw", "sim")}
    rx = {n: bus(n) for n in ("fbw", "sim")}
    yield tx, rx
    for b in opened:
        b.shutdown()
