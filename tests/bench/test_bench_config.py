"""The configuration model: defaults, YAML, overrides, and a table of bad input with exact error text."""

from __future__ import annotations

import pytest

from vsis_hil.cli import main
from vsis_hil.config import BenchConfig, load_config
from vsis_hil.errors import ConfigError


def test_shipped_default_is_the_default_scenario():
    cfg = load_config()
    assert (cfg.condition.alt_m, cfg.condition.tas_m_s) == (4000.0, 110.0)
    assert (cfg.control.settings.cap, cfg.control.settings.zeta_q) == (0.9, 0.5)
    assert cfg.scenario.model == "FULL" and cfg.scenario.duration_s == 60.0
    assert cfg.scenario.stick.source == "pilot" and cfg.scenario.stick.pitch.crossover_rad_s == 2.0
    assert cfg.deployment.mode == "lockstep" and cfg.buses["fbw"].interface == "vsis_local"
    assert cfg.deployment.placement == "executive"


def test_partial_sections_keep_their_own_defaults():
    cfg = load_config(overrides={"scenario": {"stick": {"roll": {"remnant": 0.1}}},
                                 "buses": {"fbw": {"budget_pct": 70}}})
    assert cfg.scenario.stick.roll.crossover_rad_s == 0.5 and cfg.scenario.stick.roll.remnant == 0.1
    assert cfg.buses["fbw"].budget_pct == 70 and cfg.buses["fbw"].channel == "vsis_fbw"
    assert cfg.buses["sim"].channel == "vsis_sim"



def test_a_section_default_kept_between_loads_is_never_changed_by_one():
    """The sections' defaults are computed once per field; one load's overrides must not reach the
    next load, nor a value shared with another configuration."""
    a = load_config(overrides={"scenario": {"stick": {"roll": {"remnant": 0.1}}},
                               "buses": {"fbw": {"kwargs": {"port": 43401}}}})
    b = load_config()
    assert a.scenario.stick.roll.remnant == 0.1 and b.scenario.stick.roll.remnant != 0.1
    assert a.buses["fbw"].kwargs == {"port": 43401} and b.buses["fbw"].kwargs == {}
    a.buses["fbw"].kwargs["port"] = 1  # a caller changing its own copy
    assert load_config().buses["fbw"].kwargs == {} and b.buses["fbw"].kwargs == {}
    assert load_config() == b

def test_yaml_then_overrides(tmp_path):
    f = tmp_path / "bench.yaml"
    f.write_text("plant:\n  aircraft:\n    mass_kg: 5500\nscenario:\n  duration_s: 10\n")
    cfg = load_config(f, overrides={"scenario": {"duration_s": 3.0}})
    assert cfg.plant.aircraft.mass_kg == 5500.0
    assert cfg.scenario.duration_s == 3.0
    assert cfg.condition == BenchConfig().condition  # untouched sections keep their defaults


@pytest.mark.parametrize("override, message", [
    ({"servo": {"elevator": {"i_max_a": -1.0}}}, "servo.elevator.i_max_a: expected > 0, got -1.0"),
    ({"scenario": {"model": "X"}}, "scenario.model: expected one of 'FULL', 'CAPR', got 'X'"),
    ({"buses": {"fbw": {"bitrate": "fast"}}}, "buses.fbw.bitrate: expected an integer, got 'fast'"),
    ({"buses": {"fbw": {"bitrate": 2_000_000}}}, "buses.fbw.bitrate: expected <= 1000000, got 2000000"),
    ({"nope": 1}, "nope: unknown key (expected one of: buses, condition, control, deployment, interlock, "
                  "logging, plant, scenario, security, servo)"),
    ({"security": {"messages": ["Stick"]}}, "security.messages: expected messages among SafetyPilotPanel, "
     "ExperimenterTriggers, VssSetting, SurfaceCmd, got 'Stick'"),
    ({"security": {"freshness_window_ms": 0}}, "security.freshness_window_ms: expected > 0, got 0.0"),
    ({"scenario": {"duration_s": 0}}, "scenario.duration_s: expected >= 0.05, got 0.0"),
    ({"scenario": {"settings_changes": [{"t_s": 1, "setting": "CAPX", "value": 1}]}},
     "scenario.settings_changes[0].setting: expected one of 'CAP', 'ZETA_Q', 'OMEGA_P', 'ZETA_P', "
     "'STICK_GAIN_PITCH', 'STICK_GAIN_ROLL', 'STICK_DELAY', 'PCH', 'ACTUATOR_MODEL', 'CAPR_MODE', got 'CAPX'"),
    ({"deployment": {"mode": "fast"}}, "deployment.mode: expected one of 'offline', 'lockstep', 'realtime', got 'fast'"),
    ({"condition": {"alt_m": "high"}}, "condition.alt_m: expected a number, got 'high'"),
    ({"condition": {"tas_m_s": 10}}, "condition.tas_m_s: expected 30..300, got 10.0"),
    ({"scenario": {"engage": {"hands_on_s": 1.0}}}, "scenario.engage.hands_on_s: expected >= hands_off_s (2.0), got 1.0"),
    ({"buses": {"fbw": {"fd": False, "data_bitrate": 5_000_000}}},
     "buses.fbw.data_bitrate: expected only with fd: true, got a data bitrate on a classic bus"),
    ({"buses": {"can0": {}}}, "buses.can0: unknown bus (expected fbw, sim: the DBC's buses)"),
    ({"deployment": {"external": ["servoo"]}},
     "deployment.external: expected node names (panel, experimenter, stick, controller, servo, plant), got 'servoo'"),
    ({"deployment": {"placement": "processes"}},
     "buses.fbw.interface: expected a cross-process interface (socketcan, udp_multicast, an adapter) for "
     "placement 'processes', got 'vsis_local' (in-process only)"),
    ({"logging": {"diag_every_ticks": 0}}, "logging.diag_every_ticks: expected >= 1, got 0"),
])
def test_bad_config_names_key_expectation_and_value(override, message):
    with pytest.raises(ConfigError) as info:
        load_config(overrides=override)
    assert str(info.value) == message


def test_bad_yaml_files(tmp_path):
    missing = tmp_path / "none.yaml"
    with pytest.raises(ConfigError, match=f"configuration file not found: {missing}"):
        load_config(missing)
    bad = tmp_path / "bad.yaml"
    bad.write_text("scenario: [1, 2\n")
    with pytest.raises(ConfigError, match="bad.yaml: not valid YAML"):
        load_config(bad)
    top = tmp_path / "list.yaml"
    top.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="list.yaml: expected a mapping at the top level, got list"):
        load_config(top)


def test_cli_reports_config_error_as_one_line(tmp_path, capsys):
    f = tmp_path / "bench.yaml"
    f.write_text("buses:\n  fbw: {bitrate: -5}\n  sim: {}\n")
    assert main(["busload", "--config", str(f)]) == 1
    err = capsys.readouterr().err
    assert err == "error: buses.fbw.bitrate: expected > 0, got -5\n"


def test_exact_following_preset_beside_the_papers():
    """The exact-following preset is the default scenario with K_theta_ddot 1.0 and PCH off; the
    default keeps the paper's Table 1 (K_theta_ddot 0.70, PCH on, the actuator-model form)."""
    from vsis_hil.config import preset_names
    from vsis_hil.schema import to_dict

    assert {"default", "exact"} <= set(preset_names())
    paper, exact = load_config(), load_config("exact")
    assert paper.control.gains.k_theta_ddot == 0.70 and paper.control.settings.pch
    assert paper.control.indi.pch_form == "actuator_model"
    assert exact.control.gains.k_theta_ddot == 1.0 and not exact.control.settings.pch
    a, b = to_dict(paper), to_dict(exact)
    b["control"]["gains"]["k_theta_ddot"] = a["control"]["gains"]["k_theta_ddot"]
    b["control"]["settings"]["pch"] = a["control"]["settings"]["pch"]
    assert a == b


def test_pch_form_is_checked():
    with pytest.raises(ConfigError, match=r"control\.indi\.pch_form: expected one of 'actuator_model', 'eq13', got 'eq12'"):
        load_config(overrides={"control": {"indi": {"pch_form": "eq12"}}})


def test_scenario_presets_differ_from_the_default_only_where_they_say():
    """The paper preset fits three servo axes; two_axis drops the rudder, bank swaps the task (and
    the roll pilot's command lag), mistrim flies 10 m/s IAS faster than trimmed; nothing else differs."""
    from vsis_hil.config import preset_names
    from vsis_hil.schema import to_dict

    assert {"two_axis", "bank", "mistrim"} <= set(preset_names())
    paper = load_config()
    assert paper.rudder_servo and list(paper.servo.axes()) == ["elevator", "aileron", "rudder"]
    assert "SERVO_RUD" in paper.present_nodes()
    two, bank, mis = load_config("two_axis"), load_config("bank"), load_config("mistrim")
    assert not two.rudder_servo and "SERVO_RUD" not in two.present_nodes()
    assert bank.scenario.task.kind == "bank" and bank.scenario.stick.roll.command_lag_s == 1.0
    assert mis.condition.mistrim_ias_m_s == 10.0
    a = to_dict(paper)
    for cfg, changed in ((two, ("servo",)), (bank, ("scenario",)), (mis, ("condition",))):
        b = to_dict(cfg)
        assert [k for k in a if a[k] != b[k]] == list(changed)
    ta, tb = to_dict(paper)["scenario"], to_dict(bank)["scenario"]
    assert [k for k in ta if ta[k] != tb[k]] == ["task", "stick"]
    assert to_dict(paper)["scenario"]["stick"]["pitch"] == tb["stick"]["pitch"]


def test_updated_converts_the_named_sections_as_a_whole_load_does():
    from vsis_hil.schema import from_dict, merge, to_dict, updated

    base = to_dict(load_config())
    change = {"control": {"settings": {"cap": 0.25, "zeta_q": 1.0}}, "scenario": {"stick": {"pitch": {"remnant": 0.2}}}}
    whole = from_dict(BenchConfig, merge(base, change))
    first = from_dict(BenchConfig, base)
    assert updated(first, {k: merge(base[k], v) for k, v in change.items()}) == whole
    # a partial section keeps the section's own defaults, as in from_dict
    assert updated(first, {"buses": {"fbw": {"budget_pct": 70}}}).buses["fbw"].channel == "vsis_fbw"
    with pytest.raises(ConfigError, match=r"^control.settings.cap: expected >= "):
        updated(first, {"control": merge(base["control"], {"settings": {"cap": -1.0}})})
    with pytest.raises(ConfigError, match=r"^contrl: unknown key \(expected one of: .*control"):
        updated(first, {"contrl": {}})


def test_updated_reports_as_from_dict_does_and_a_grid_refuses_what_a_load_refuses():
    from vsis_hil.hq.limits import _configs
    from vsis_hil.schema import from_dict, merge, to_dict, updated

    base = to_dict(load_config())
    first = from_dict(BenchConfig, base)
    # an unknown key is named before any value is checked, as from_dict names it
    with pytest.raises(ConfigError, match=r"^contrl: unknown key"):
        updated(first, {"control": merge(base["control"], {"settings": {"cap": -1.0}}), "contrl": {}})
    assert updated(first, None) == first
    # 50.0 == 50, but an integer setting refuses a float in a grid as in a load
    bad = merge(base, {"deployment": {"rt_priority": 50.0}})
    with pytest.raises(ConfigError, match=r"^deployment.rt_priority: expected an integer, got 50.0$"):
        from_dict(BenchConfig, bad)
    with pytest.raises(ConfigError, match=r"^deployment.rt_priority: expected an integer, got 50.0$"):
        _configs([base, bad])
