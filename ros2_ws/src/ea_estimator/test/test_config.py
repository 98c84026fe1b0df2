"""EstimatorConfig: defaults mirror paper_text.yaml, presets load, invalid values are refused."""

from __future__ import annotations

from pathlib import Path

import pytest
from ea_estimator.config import EstimatorConfig
from ea_model.config import ConfigError, from_params, load_params_file

CONFIG_DIR = Path(__file__).resolve().parents[4] / "config"


def _preset(name: str) -> dict:
    path = CONFIG_DIR / f"{name}.yaml"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    return load_params_file(path)


def test_defaults_mirror_paper_text():
    flat = _preset("paper_text")
    assert from_params(EstimatorConfig, flat, "estimator.") == EstimatorConfig()


def test_paper_code_preset():
    config = from_params(EstimatorConfig, _preset("paper_code"), "estimator.")
    assert config.process_noise_std == pytest.approx((1e-4, 1e-4, 1e-4, 7.0710678118654755e-4))
    assert config.initial_std == pytest.approx((0.05, 0.02, 0.005, 0.005))
    assert config.gating_enabled is True
    assert config.gate_probability == pytest.approx(0.9999)


@pytest.mark.parametrize(
    "key, value",
    [
        ("estimator.process_noise_std", [1e-6, 1e-4, 1e-6]),
        ("estimator.process_noise_std", [1e-6, -1e-4, 1e-6, 1e-4]),
        ("estimator.initial_std", [0.05, 0.0, 0.005, 0.005]),
        ("estimator.gate_probability", 0.0),
        ("estimator.gate_probability", 1.0),
        ("estimator.gate_probability", 1.5),
        ("estimator.gating_enabled", 1),
    ],
)
def test_invalid_values_raise(key, value):
    with pytest.raises(ConfigError):
        from_params(EstimatorConfig, {key: value}, "estimator.")


def test_direct_construction_is_validated():
    with pytest.raises(ConfigError):
        EstimatorConfig(gate_probability=1.0)
    with pytest.raises(ConfigError):
        EstimatorConfig(initial_std=(1.0, 1.0, 1.0))
