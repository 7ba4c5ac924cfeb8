"""``vsis-hil bench --console`` / ``--pace`` refusals and the lock-step pacer (no bus, no browser)."""

from __future__ import annotations

import pytest

from vsis_hil.bench.run import Pacer
from vsis_hil.cli import main


def test_the_console_needs_a_bus_another_process_can_reach(capsys):
    assert main(["bench", "--console", "--duration", "1"]) != 0
    err = capsys.readouterr().err
    assert "--console: expected a cross-process bus interface" in err and "'vsis_local'" in err


def test_pace_is_for_lock_step(capsys):
    assert main(["bench", "--pace", "1", "--mode", "realtime", "--duration", "1"]) != 0
    assert "--pace: expected lock-step mode for a paced run" in capsys.readouterr().err
    assert main(["bench", "--pace", "-1", "--duration", "1"]) != 0
    assert "deployment.pace: expected >= 0" in capsys.readouterr().err


def test_the_console_refuses_a_bad_port(capsys):
    assert main(["console", "--port", "70000"]) != 0
    assert "--port: expected 0..65535, got 70000" in capsys.readouterr().err


class FakeTime:
    def __init__(self) -> None:
        self.t = 10.0
        self.slept: list[float] = []

    def clock(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.t += s


def test_the_pacer_holds_each_tick_to_its_wall_clock_time():
    ft = FakeTime()
    pace = Pacer(0.001, 0.5, clock=ft.clock, sleep=ft.sleep)  # half speed: 2 ms a tick
    pace(1)  # the first tick sets the schedule
    ft.t += 0.0005  # the next tick took 0.5 ms: the pacer waits the rest of its 2 ms
    pace(2)
    assert ft.slept == [pytest.approx(0.0015)]
    ft.t += 0.5  # a slow tick (half a second): not made up by hurrying the next ones
    pace(3)
    ft.t += 0.0001
    pace(4)
    assert ft.slept[-1] == pytest.approx(0.0019)
