"""Coefficient files, parameters, hinge moments, sensors and turbulence."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from sim_plant.coefficients import DATA_DIR, available_sets, load_coefficient_set
from sim_plant.hinge import hinge_moments, hinge_moments_array
from sim_plant.params import SENSOR_NAMES, HingeParams, SensorParams, plant_params_from_dict
from sim_plant.sensors import SensorModel
from sim_plant.simulator import PlantSimulator
from sim_plant.turbulence import DrydenTurbulence
from vsis_hil.errors import ConfigError
from vsis_hil.schema import from_dict


def _write(tmp_path, name, mutate):
    data = yaml.safe_load((DATA_DIR / "citation2.yaml").read_text())
    mutate(data)
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_shipped_sets_load():
    assert {"citation2", "ce500_landing"} <= set(available_sets())
    cs = load_coefficient_set("citation2")
    assert cs.symmetric.Cmde == -1.1642 and cs.asymmetric.Clda == -0.23088
    assert cs.global_.CLa == 5.084
    ce = load_coefficient_set("ce500_landing")
    assert ce.symmetric.CZadot == -1.43 and ce.aircraft["span_m"] == 13.36


@pytest.mark.parametrize("name, mutate, message", [
    ("bad_type.yaml", lambda d: d["symmetric"].__setitem__("CZa", "steep"),
     r"bad_type.yaml: symmetric.CZa: expected a number, got 'steep'"),
    ("missing_derivative.yaml", lambda d: d["asymmetric"].pop("Cnr"),
     r"missing_derivative.yaml: asymmetric.Cnr: required key missing"),
    ("missing_section.yaml", lambda d: d.pop("global"),
     r"missing_section.yaml: global: required section missing"),
    ("unknown_key.yaml", lambda d: d["symmetric"].__setitem__("CZbeta", 1.0),
     r"unknown_key.yaml: symmetric.CZbeta: unknown key"),
    ("negative_cla.yaml", lambda d: d["global"].__setitem__("CLa", -5.0),
     r"negative_cla.yaml: global.CLa: expected > 0, got -5.0"),
    ("bad_aircraft.yaml", lambda d: d["aircraft"].__setitem__("wingspan", 15.0),
     r"bad_aircraft.yaml: aircraft.wingspan: unknown key"),
])
def test_bad_coefficient_file_names_file_and_key(tmp_path, name, mutate, message):
    with pytest.raises(ConfigError, match=message):
        load_coefficient_set(_write(tmp_path, name, mutate))


def test_coefficient_file_not_yaml_or_missing(tmp_path):
    broken = tmp_path / "broken.yaml"
    broken.write_text("symmetric: [1, 2\n")
    with pytest.raises(ConfigError, match=r"broken.yaml: not valid YAML"):
        load_coefficient_set(str(broken))
    with pytest.raises(ConfigError, match=r"no coefficient set .*nonexistent.yaml \(shipped sets: ce500_landing, citation2"):
        load_coefficient_set("nonexistent")


def test_plant_params_from_partial_mapping_keeps_defaults():
    p = plant_params_from_dict({"aircraft": {"mass_kg": 5500}, "sensors": {"q_rad_s": {"bias": 0.002}}})
    assert p.aircraft.mass_kg == 5500.0 and p.aircraft.span_m == 15.911
    assert p.sensors.q_rad_s.bias == 0.002 and p.sensors.q_rad_s.noise_sd == 6.3e-4
    assert p.sensors.alt_m.noise_sd == 0.5 and p.sensors.beta_rad.noise_sd == 8.7e-4
    assert p.sensors.phi_rad.noise_sd == 3.2e-5
    with pytest.raises(ConfigError, match=r"plant.aircraft.mass_kg: expected > 0, got -1.0"):
        plant_params_from_dict({"aircraft": {"mass_kg": -1.0}})
    with pytest.raises(ConfigError, match=r"plant.turbulence.intensity: expected one of 'off', 'light', 'moderate', got 'severe'"):
        plant_params_from_dict({"turbulence": {"intensity": "severe"}})
    with pytest.raises(ConfigError, match=r"plant.aircraft.de_min_rad: expected < de_max_rad"):
        plant_params_from_dict({"aircraft": {"de_min_rad": 0.5}})


def test_hinge_moment_signs_and_magnitude_at_4000m_110ms(trim_4000):
    hp = HingeParams()
    q = trim_4000.qbar_pa
    d = math.radians(1.0)
    he, ha, hr = hinge_moments(hp, q, 0.0, 0.0, d, d, d, 0.0)
    # positive deflection: the air pushes the surface back
    assert he < 0 and ha < 0 and hr < 0
    # a few tens to a hundred N m per degree of elevator (docs/plant.md)
    assert -120.0 < he < -60.0
    assert he == pytest.approx(q * 2.3 * 0.55 * -0.85 * d)
    # positive angle of attack pushes the elevator trailing edge up; positive sideslip the rudder left
    assert hinge_moments(hp, q, 0.05, 0.0, 0, 0, 0, 0)[0] < 0
    assert hinge_moments(hp, q, 0.0, 0.05, 0, 0, 0, 0)[2] > 0
    # a trailing-edge-down tab drives the elevator trailing edge up
    assert hinge_moments(hp, q, 0.0, 0.0, 0, 0, 0, d)[0] < 0
    arr = hinge_moments_array(hp, [q, 2 * q], 0.0, 0.0, d, d, d, 0.0)
    np.testing.assert_allclose(arr[0], (he, ha, hr))
    np.testing.assert_allclose(arr[1], (2 * he, 2 * ha, 2 * hr))


def test_simulator_hinge_moment_follows_an_elevator_step(params, trim_4000):
    sim = PlantSimulator(params, trim_4000)
    u = list(trim_4000.inputs.as_tuple())
    u[0] += math.radians(1.0)
    out = sim.step(u)
    expected = hinge_moments(params.hinge, trim_4000.qbar_pa, trim_4000.alpha_rad, 0.0, u[0], 0.0, 0.0, u[3])[0]
    assert out.he_nm == pytest.approx(expected, rel=1e-12)
    assert out.he_nm < -60.0


def test_sensor_noise_bias_quantisation_and_seed():
    sp = from_dict(SensorParams, {"q_rad_s": {"bias": 0.01}, "seed": 3})
    truth = np.zeros(len(SENSOR_NAMES))
    s = SensorModel(sp)
    samples = np.array([s.sample(truth) for _ in range(20000)])
    iq, ialt = SENSOR_NAMES.index("q_rad_s"), SENSOR_NAMES.index("alt_m")
    assert samples[:, iq].mean() == pytest.approx(0.01, abs=2e-5)
    assert samples[:, iq].std() == pytest.approx(6.3e-4, rel=0.05)
    assert samples[:, ialt].std() == pytest.approx(0.5, rel=0.05)
    # every reading sits on its quantisation grid (the DBC resolution: 1e-4 rad/s, 0.05 m)
    np.testing.assert_allclose(samples[:, iq] / 1e-4, np.round(samples[:, iq] / 1e-4), atol=1e-6)
    np.testing.assert_allclose(samples[:, ialt] / 0.05, np.round(samples[:, ialt] / 0.05), atol=1e-6)
    s.reset()
    np.testing.assert_array_equal(s.sample(truth), samples[0])
    other = SensorModel(from_dict(SensorParams, {"seed": 4}))
    assert not np.array_equal(other.sample(truth), samples[0])


def test_sensor_delay_in_samples():
    sp = from_dict(SensorParams, {"noise": False, "p_rad_s": {"delay_samples": 5}})
    s = SensorModel(sp)
    ip, iq = SENSOR_NAMES.index("p_rad_s"), SENSOR_NAMES.index("q_rad_s")
    out = []
    for k in range(12):
        truth = np.zeros(len(SENSOR_NAMES))
        truth[ip] = truth[iq] = 0.1 * k
        out.append(s.sample(truth))
    out = np.array(out)
    np.testing.assert_allclose(out[5:, ip], 0.1 * np.arange(7), atol=1e-12)
    np.testing.assert_allclose(out[:5, ip], 0.0, atol=1e-12)   # the line starts filled with the first value
    np.testing.assert_allclose(out[:, iq], 0.1 * np.arange(12), atol=1e-12)


def test_accelerometer_location_sees_pitch_acceleration(params, trim_4000):
    from dataclasses import replace
    forward = replace(params, sensors=replace(params.sensors, accel_location_m=(5.0, 0.0, 0.0), noise=False))
    u = list(trim_4000.inputs.as_tuple())
    u[0] += math.radians(2.0)  # nose-down pitch acceleration
    at_cg = PlantSimulator(params, trim_4000).step(u).truth
    ahead = PlantSimulator(forward, trim_4000).step(u).truth
    g = params.aircraft.g_m_s2
    # 5 m ahead of the centre of gravity a nose-down q_dot adds a downward acceleration q_dot x
    assert ahead["nz_g"] - at_cg["nz_g"] == pytest.approx(at_cg["q_dot_rad_s2"] * 5.0 / g, rel=1e-6)


def test_dryden_turbulence_intensity_and_seed():
    from sim_plant.params import TurbulenceParams
    t = DrydenTurbulence(TurbulenceParams(intensity="moderate", seed=5), 110.0, 4000.0, 1e-3, n_aircraft=64)
    g = np.array([t.step() for _ in range(15000)])
    assert g.shape == (15000, 64, 3)
    np.testing.assert_allclose(g[3000:].std(axis=(0, 1)), 3.0, rtol=0.1)
    t.reset()
    np.testing.assert_array_equal(t.step(), g[0])
    off = DrydenTurbulence(TurbulenceParams(), 110.0, 4000.0, 1e-3)
    assert off.step() == (0.0, 0.0, 0.0)


def test_turbulence_moves_the_aircraft(params, trim_4000):
    from dataclasses import replace
    p = replace(params, turbulence=replace(params.turbulence, intensity="light"))
    sim = PlantSimulator(p, trim_4000)
    alphas = [sim.step(trim_4000.inputs).truth["alpha_rad"] for _ in range(3000)]
    assert np.std(alphas) > 1e-3


def test_tab_for_zero_hinge_moment_zeroes_the_elevator_load(trim_4000):
    from sim_plant.hinge import elevator_hinge_moment, tab_for_zero_hinge_moment
    h = HingeParams().elevator
    tab = tab_for_zero_hinge_moment(h, 0.06, -0.02)
    assert elevator_hinge_moment(h, trim_4000.qbar_pa, 0.06, -0.02, tab) == pytest.approx(0.0, abs=1e-9)
    assert tab_for_zero_hinge_moment(h, trim_4000.alpha_rad, trim_4000.de_rad) == pytest.approx(trim_4000.tab_rad)
