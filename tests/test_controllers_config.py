"""Configs: validation messages, unknown keys, TOML and mapping round trips."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers import (
    AFIRConfig,
    AFIRController,
    ConfigError,
    OpenLoopConfig,
    OpenLoopController,
    PIDConfig,
    PIDController,
)


@pytest.mark.parametrize(
    ("cls", "kwargs", "match"),
    [
        (AFIRConfig, {"taps": 0}, r"^AFIRConfig\.taps must be an integer in 1..1000, got 0$"),
        (AFIRConfig, {"taps": 2.5}, r"AFIRConfig\.taps must be an integer in 1..1000, got 2\.5"),
        (AFIRConfig, {"taps": True}, r"AFIRConfig\.taps must be an integer in 1..1000, got True"),
        (AFIRConfig, {"step_size": 0.0}, r"AFIRConfig\.step_size must be a finite number > 0, got 0\.0"),
        (AFIRConfig, {"step_size": -0.1}, r"AFIRConfig\.step_size must be .* got -0\.1"),
        (AFIRConfig, {"leakage": 0.0}, r"AFIRConfig\.leakage must be a number in \(0, 1\], got 0\.0"),
        (AFIRConfig, {"leakage": 1.0001}, r"AFIRConfig\.leakage must be a number in \(0, 1\], got 1\.0001"),
        (AFIRConfig, {"leakage": math.nan}, r"AFIRConfig\.leakage must be .* got nan"),
        (AFIRConfig, {"eps": 0.0}, r"AFIRConfig\.eps must be a finite number > 0"),
        (AFIRConfig, {"seed": 1.5}, r"AFIRConfig\.seed must be an integer, got 1\.5"),
        (AFIRConfig, {"u_max": -1.0}, r"AFIRConfig\.u_max must be a finite number of volts > 0"),
        (AFIRConfig, {"slew_rate": 0.0}, r"AFIRConfig\.slew_rate must be .*V/s > 0, got 0\.0"),
        (AFIRConfig, {"init": "rand"}, r'AFIRConfig\.init must be "randn", "zeros" .* got \'rand\''),
        (AFIRConfig, {"init": [1.0, 2.0, 3.0]}, r"AFIRConfig\.init must hold taps=10 weights.*got shape \(3,\)"),
        (AFIRConfig, {"taps": 2, "init": np.zeros((3, 4))}, r"taps=2 weights.*got shape \(3, 4\)"),
        (AFIRConfig, {"taps": 2, "init": [1.0, math.inf]}, r"AFIRConfig\.init weights must be finite"),
        (PIDConfig, {"kp": math.inf}, r"PIDConfig\.kp must be a finite number, got inf"),
        (PIDConfig, {"tf": -0.01}, r"PIDConfig\.tf must be a finite number of seconds >= 0, got -0\.01"),
        (PIDConfig, {"derivative_on": "err"}, r"PIDConfig\.derivative_on must be one of .*did you mean 'error'"),
        (OpenLoopConfig, {"u_max": 0}, r"OpenLoopConfig\.u_max must be .* got 0"),
    ],
)
def test_bad_config_values_are_rejected_with_a_clear_message(cls, kwargs, match):
    with pytest.raises(ConfigError, match=match):
        cls(**kwargs)


def test_config_error_is_a_value_error():
    assert issubclass(ConfigError, ValueError)


def test_unknown_keys_are_rejected_with_a_suggestion():
    with pytest.raises(ConfigError, match=r"AFIRConfig has no field 'tap'; did you mean 'taps'\?"):
        AFIRConfig.from_toml("tap = 3\n")
    with pytest.raises(ConfigError, match=r"PIDConfig has no field 'kdd'; did you mean 'kd'\?"):
        PIDConfig.from_mapping({"kdd": 1.0})


def test_invalid_toml_and_missing_files_raise_config_error(tmp_path):
    with pytest.raises(ConfigError, match="invalid TOML"):
        AFIRConfig.from_toml("taps = = 3\n")
    with pytest.raises(ConfigError, match="no TOML file at"):
        AFIRConfig.from_toml(str(tmp_path / "missing.toml"))


@pytest.mark.parametrize("dt", [0.0, -1e-3, math.nan, math.inf])
def test_dt_must_be_positive_and_finite(dt):
    with pytest.raises(ValueError, match="dt must be a finite sample period in seconds > 0"):
        AFIRController(AFIRConfig(), dt)


@pytest.mark.parametrize("batch", [0, -2, 1.5, True])
def test_batch_must_be_none_or_a_positive_int(batch):
    with pytest.raises(ValueError, match="batch must be None"):
        PIDController(PIDConfig(), 1e-3, batch=batch)


def test_controller_rejects_the_wrong_config_type():
    with pytest.raises(ConfigError, match="config must be a AFIRConfig instance.*got PIDConfig"):
        AFIRController(PIDConfig(), 1e-3)


ROUND_TRIP = [
    AFIRConfig(),
    AFIRConfig(taps=3, step_size=0.25, leakage=1, eps=1e-12, init=[0.1, -2.0, 3.5], seed=7,
               slew_rate=None),
    AFIRConfig(taps=2, init=np.arange(6.0).reshape(3, 2)),
    AFIRConfig(init="zeros", u_max=5.5, slew_rate=123.456),
    PIDConfig(),
    PIDConfig(kp=1.25, ki=0.0, kd=-0.5, tf=0.0, derivative_on="error", slew_rate=None),
    OpenLoopConfig(),
    OpenLoopConfig(u_max=3.0, slew_rate=20.0),
]


@pytest.mark.parametrize("cfg", ROUND_TRIP, ids=repr)
def test_toml_round_trip_gives_an_equal_config(cfg, tmp_path):
    text = cfg.to_toml()
    assert type(cfg).from_toml(text) == cfg
    path = tmp_path / "controller.toml"
    path.write_text(text)
    assert type(cfg).from_toml(path) == cfg
    assert type(cfg).from_toml(str(path)) == cfg
    assert type(cfg).from_mapping(cfg.to_mapping()) == cfg


def test_toml_lists_every_field_and_spells_none_as_off():
    text = AFIRConfig(slew_rate=None).to_toml()
    for name in AFIRConfig.field_names():
        assert f"{name} = " in text
    assert 'slew_rate = "off"' in text
    assert 'eps = 1e-09' in text and "seed = 0" in text


def test_controller_config_toml_is_the_full_config():
    ctl = OpenLoopController(OpenLoopConfig(u_max=4.0), 1e-3)
    assert OpenLoopConfig.from_toml(ctl.config_toml()) == ctl.config


def test_config_is_frozen_and_normalised():
    cfg = AFIRConfig.from_mapping({"taps": np.int64(3), "step_size": 1, "init": [1, 2, 3]})
    assert type(cfg.taps) is int and type(cfg.step_size) is float
    assert cfg.init == (1.0, 2.0, 3.0)
    hash(cfg)
    with pytest.raises(AttributeError):
        cfg.taps = 4  # type: ignore[misc]


def test_controllers_accept_a_mapping_or_none_for_config():
    assert AFIRController({"taps": 4}, 1e-3).config == AFIRConfig(taps=4)
    assert PIDController(None, 1e-3).config == PIDConfig()
