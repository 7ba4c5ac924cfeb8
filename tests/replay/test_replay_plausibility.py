"""A recording's air data is checked against the standard atmosphere and itself before a replay:
feet labelled metres and knots labelled m/s pass every range check, and are refused naming the
likely mistake (issue 20)."""

from __future__ import annotations

import pytest

from vsis_hil.cli import main
from vsis_hil.protocol import load_protocol
from vsis_hil.replay.plausibility import FT, KT, check_air_data
from vsis_hil.replay.synth import scripted_frames, write_formats

PROTOCOL = load_protocol()


@pytest.fixture(scope="module")
def flight():
    """30 s of the scripted climb/descent task at 4000 m, 110 m/s TAS (every sensor frame)."""
    return scripted_frames(30.0, noise=1.0, seed=3)


def _scaled(frames, changes: dict[tuple[str, str], float]):
    """A copy of ``frames`` with signals scaled ((message, py name) -> factor), re-encoded."""
    import can

    out = []
    for m in frames:
        codec = next((c for c in PROTOCOL.bus(m.channel).messages.values() if c.frame_id == m.arbitration_id), None)
        mine = {py: f for (name, py), f in changes.items() if codec is not None and codec.name == name}
        if not mine:
            out.append(m)
            continue
        values = codec.decode(bytes(m.data))
        for py, f in mine.items():
            values[py] *= f
        data = codec.encode(values, codec.counter_of(bytes(m.data)))
        out.append(can.Message(timestamp=m.timestamp, arbitration_id=m.arbitration_id, data=data,
                               is_extended_id=False, channel=m.channel, check=False))
    return out


def test_a_consistent_recording_passes(flight):
    res = check_air_data(flight, PROTOCOL)
    assert res.ok, res.problems
    assert set(res.checks) == {"tas_ias", "ias", "roc", "nz", "pitch_rate", "roll_rate"}, res.checks


def test_altitude_in_feet_is_named(flight):
    res = check_air_data(_scaled(flight, {("SensorAirData2", "alt_m"): 1 / FT}), PROTOCOL)
    assert not res.ok
    assert any("Tas / SensorAirData2.Ias" in p and "Altitude in feet" in p for p in res.problems), res.problems
    assert any("Roc" in p and "Altitude in feet" in p for p in res.problems), res.problems


def test_speeds_in_knots_are_named(flight):
    both = check_air_data(_scaled(flight, {("SensorAirData2", "ias_m_s"): 1 / KT,
                                           ("SensorAirData", "tas_m_s"): 1 / KT}), PROTOCOL)
    assert any("Ias reaches" in p and "in knots it would be" in p for p in both.problems), both.problems
    tas = check_air_data(_scaled(flight, {("SensorAirData", "tas_m_s"): 1 / KT}), PROTOCOL)
    assert any("Tas in knots" in p for p in tas.problems), tas.problems


def test_replay_refuses_an_implausible_recording(flight, tmp_path, capsys):
    """The feet-as-metres recording through `vsis-hil replay sensors`: refused with the mistake
    named, nothing replayed; --no-plausibility replays it with a warning."""
    bad = write_formats(_scaled(flight, {("SensorAirData2", "alt_m"): 1 / FT}), tmp_path, "feet", ["candump"])
    rc = main(["replay", "sensors", bad["candump"]])
    err = capsys.readouterr().err
    assert rc == 1 and "the air data is not plausible" in err and "Altitude in feet" in err, err
    assert "Traceback" not in err


def test_the_rates_and_the_load_factor_are_checked_against_the_attitude_and_1_g(flight):
    res = check_air_data(flight, PROTOCOL)
    assert {"nz", "pitch_rate", "roll_rate"} <= set(res.checks), res.checks
    # the first 10 s pitch at most 2.9 deg/s: in deg/s they pass the DBC's range (3.27 rad/s)
    gentle = [m for m in flight if m.timestamp - flight[0].timestamp < 9.9]
    deg = check_air_data(_scaled(gentle, {("SensorRates", "q_rad_s"): 180 / 3.141592653589793}), PROTOCOL)
    assert any("SensorRates.Q is" in p and "SensorRates.Q in deg/s (x 0.01745)" in p for p in deg.problems), \
        deg.problems
    sign = check_air_data(_scaled(flight, {("SensorRates", "p_rad_s"): -1.0}), PROTOCOL)
    assert any("SensorRates.P of the opposite sign" in p for p in sign.problems), sign.problems
    nz = check_air_data(_scaled(flight, {("SensorLoadFactor", "nz_g"): -1.0}), PROTOCOL)
    assert any("Nz has a median of -1.0" in p and "opposite sign" in p for p in nz.problems), nz.problems


def test_heavy_sensor_noise_is_not_taken_for_a_unit_mistake():
    """Ten times the default noise (altitude 5 m, attitude 5e-3 rad): the gains are regressed on
    the less noisy side, so noise does not pull them away from 1."""
    res = check_air_data(scripted_frames(30.0, noise=10.0, seed=3), PROTOCOL)
    assert res.ok, res.problems
