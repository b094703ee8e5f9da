"""Model configs: named configs, ROS 2 params files, overrides and every validation error."""

import pytest

from caterpillar_bringup.science import config
from segment_controller.errors import ParameterError


def test_named_configs_carry_table_1_defaults():
    assert set(config.PAPER_CONFIGS) | set(config.BODY_CONFIGS) == set(config.CONFIG_NAMES)
    for name in config.PAPER_CONFIGS:
        cfg = config.load(name)
        assert cfg.name == name
        assert (cfg.m, cfg.k, cfg.c, cfg.L_bar, cfg.A) == (0.3, 100.0, 1.0, 0.5, 0.3)
        assert (cfg.omega, cfg.epsilon, cfg.sigma, cfg.p) == (3.14, 0.2, 0.2, 10.0)
    assert config.load("model_ii").masses == 12
    assert config.load("robot_inching").alphas() == (10.0, 0.0, 0.0, 10.0, 10.0)
    assert config.load("robot_crawling").waveform == "robot"


def test_overrides_and_aliases():
    cfg = config.load("model_ii", config.parse_set(["p=1", "sigma=0", "N=6", "alpha=[1, 0, 0, 0, 1, 0]"]))
    assert (cfg.p, cfg.sigma, cfg.masses) == (1.0, 0.0, 6)
    assert cfg.alphas() == (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)


def test_flat_yaml_and_ros_params_yaml(tmp_path):
    flat = tmp_path / "flat.yaml"
    flat.write_text("masses: 4\nlayout: model_iii\n")
    assert config.load(str(flat)).masses == 4
    ros = tmp_path / "ros.yaml"
    ros.write_text("/**:\n  ros__parameters:\n    masses: 5\n    sigma: 0.5\n")
    cfg = config.load(str(ros))
    assert (cfg.masses, cfg.sigma) == (5, 0.5)


@pytest.mark.parametrize("overrides,name", [
    ({"masses": 1}, "masses"),
    ({"m": -0.3}, "m="),
    ({"A": 1.0}, "A="),
    ({"alpha": [1.0, 0.0]}, "alpha"),
    ({"dt": 0.05, "control_dt": 0.05}, "dt="),
    ({"control_dt": 0.0015}, "control_dt"),
    ({"layout": "millipede"}, "layout"),
    ({"feedback": "doubled"}, "feedback"),
    ({"initial_phase": "chaos"}, "initial_phase"),
    ({"masses": 2.5}, "masses"),
    ({"sigma": "strong"}, "sigma"),
    ({"p": -1.0}, "p="),
    ({"bogus": 1}, "bogus"),
])
def test_every_invalid_value_is_refused_by_name(overrides, name):
    with pytest.raises(ParameterError, match=name):
        config.load("model_ii", overrides)


def test_bad_files_are_named(tmp_path):
    with pytest.raises(config.ConfigError, match="missing.yaml"):
        config.load(str(tmp_path / "missing.yaml"))
    bad = tmp_path / "bad.yaml"
    bad.write_text("masses: [1,\n")
    with pytest.raises(config.ConfigError, match="bad.yaml is not valid YAML"):
        config.load(str(bad))
    wrong = tmp_path / "wrong.yaml"
    wrong.write_text("masses: 12\nsigmaa: 0.1\n")
    with pytest.raises(config.ConfigError, match="wrong.yaml.*sigmaa"):
        config.load(str(wrong))
    with pytest.raises(config.ConfigError, match="unknown config 'model_x'"):
        config.load("model_x")


def test_set_needs_name_equals_value():
    with pytest.raises(ParameterError, match="NAME=VALUE"):
        config.parse_set(["sigma"])
