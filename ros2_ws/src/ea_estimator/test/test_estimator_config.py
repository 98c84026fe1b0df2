"""EstimatorConfig: defaults mirror paper_text.yaml, presets load, invalid values are refused."""

from __future__ import annotations

from pathlib import Path

import pytest
from ea_estimator.config import EstimatorConfig
from ea_model.config import ConfigError, field_specs, from_params, load_params_file

CONFIG_DIR = Path(__file__).resolve().parents[4] / "config"


def _preset(name: str) -> dict:
    path = CONFIG_DIR / f"{name}.yaml"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    return load_params_file(path)


def test_defaults_mirror_paper_text() -> None:
    flat = _preset("paper_text")
    assert from_params(EstimatorConfig, flat, "estimator.") == EstimatorConfig()


def test_paper_code_preset() -> None:
    config = from_params(EstimatorConfig, _preset("paper_code"), "estimator.")
    assert config.process_noise_std == pytest.approx((1e-4, 1e-4, 1e-4, 7.0710678118654755e-4))
    assert config.initial_std == pytest.approx((0.05, 0.02, 0.005, 0.005))
    assert config.gating_enabled is True
    assert config.gate_probability == pytest.approx(0.9999)
    assert config.period_steps == 1  # not in the preset: the default, every step


@pytest.mark.parametrize("path", sorted(CONFIG_DIR.glob("*.yaml")), ids=lambda p: p.stem)
def test_preset_keys_are_estimator_parameters_and_the_rest_defaults(path: Path) -> None:
    specs = field_specs(EstimatorConfig, "estimator.")
    flat = load_params_file(path)
    keys = {k for k in flat if k.startswith("estimator.")}
    assert keys <= set(specs)
    config = from_params(EstimatorConfig, flat, "estimator.", str(path))
    for name in set(specs) - keys:  # what a preset leaves out (e.g. estimator.period_steps) is the default
        value: object = config
        for part in name.removeprefix("estimator.").split("."):  # nested sections: estimator.ukf.alpha
            value = getattr(value, part)
        assert value == specs[name][0], name


RANGE = r"is out of range; allowed "
BAD_VALUES = [
    ("estimator.process_noise_std", [1e-6, 1e-4, 1e-6], r"'estimator\.process_noise_std' has 3 elements; expected 4"),
    ("estimator.process_noise_std", [1e-6, -1e-4, 1e-6, 1e-4],
     r"'estimator\.process_noise_std\[1\]' = -0\.0001 " + RANGE + r"\[0\.0, inf\]"),
    ("estimator.initial_std", [0.05, 0.0, 0.005, 0.005],
     r"'estimator\.initial_std\[1\]' = 0\.0 " + RANGE + r"\(0\.0, inf\]"),
    ("estimator.gate_probability", 0.0, r"'estimator\.gate_probability' = 0\.0 " + RANGE + r"\(0\.0, 1\.0\]"),
    ("estimator.gate_probability", 1.0, r"estimator\.gate_probability = 1\.0.*\(0, 1\)"),
    ("estimator.gate_probability", 1.5, r"estimator\.gate_probability' = 1\.5 " + RANGE),
    ("estimator.gating_enabled", 1, r"estimator\.gating_enabled' = 1: expected true or false"),
    ("estimator.period_steps", 0, r"estimator\.period_steps' = 0 " + RANGE + r"\[1, inf\]"),
    ("estimator.period_steps", 2.0, r"estimator\.period_steps' = 2\.0: expected an integer"),
]


@pytest.mark.parametrize(("key", "value", "needle"), BAD_VALUES)
def test_invalid_values_raise_naming_the_field(key: str, value: object, needle: str) -> None:
    with pytest.raises(ConfigError, match=needle):
        from_params(EstimatorConfig, {key: value}, "estimator.")


def test_direct_construction_is_validated() -> None:
    with pytest.raises(ConfigError, match=r"estimator\.gate_probability"):
        EstimatorConfig(gate_probability=1.0)
    with pytest.raises(ConfigError, match=r"estimator\.initial_std has 3 elements"):
        EstimatorConfig(initial_std=(1.0, 1.0, 1.0))


def test_every_estimator_parameter_is_read_only() -> None:
    """Nothing of the filter changes in flight (only controller.mode does)."""
    specs = field_specs(EstimatorConfig, "estimator.")
    assert all(meta["read_only"] for _, meta in specs.values())
