"""ReferenceConfig: YAML presets load, defaults mirror paper_text.yaml, bad values name the field."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from ea_model.config import ConfigError, from_params, load_params_file
from ea_reference.config import ReferenceConfig

REPO = Path(__file__).resolve().parents[4]
PRESETS = [REPO / "config" / "paper_text.yaml", REPO / "config" / "paper_code.yaml"]


@pytest.mark.parametrize("path", PRESETS, ids=lambda p: p.name)
def test_presets_load_and_every_key_is_a_field(path: Path) -> None:
    flat = load_params_file(path)
    keys = {k[len("reference."):] for k in flat if k.startswith("reference.")}
    assert keys, "preset has no reference section"
    fields = set(ReferenceConfig.__dataclass_fields__)
    assert keys <= fields, f"unknown reference keys {keys - fields}"
    config = from_params(ReferenceConfig, flat, "reference.", str(path))
    for key in keys:
        value = flat["reference." + key]
        expected = tuple(float(v) for v in value) if isinstance(value, list) else value
        assert getattr(config, key) == expected


def test_defaults_mirror_paper_text_yaml() -> None:
    flat = load_params_file(PRESETS[0])
    default = ReferenceConfig()
    for key, value in flat.items():
        if key.startswith("reference."):
            expected = tuple(float(v) for v in value) if isinstance(value, list) else value
            assert getattr(default, key[len("reference."):]) == expected, key


def test_ints_are_normalized_to_floats() -> None:
    config = from_params(ReferenceConfig, {"reference.period_s": 30, "reference.amplitude": [5, 2, 1]},
                         "reference.")
    assert isinstance(config.period_s, float) and config.period_s == 30.0
    assert config.amplitude == (5.0, 2.0, 1.0)


BAD_VALUES = [
    ("period_s", 0.0),
    ("period_s", -3.0),
    ("period_s", "fast"),
    ("period_s", float("nan")),
    ("mean_speed_mps", -1.0),
    ("amplitude", [5.0, -1.0, 1.0]),
    ("amplitude", [5.0, 2.0]),
    ("center", [0.0, 0.0]),
    ("kind", "circle"),
    ("start", "standing"),
    ("yaw_mode", "north"),
    ("ramp_duration_s", 0.0),
    ("step_start_s", -1.0),
    ("step_duration_s", 0.0),
    ("step_rise_s", 0.0),
    ("step_velocity_mps", True),
]


@pytest.mark.parametrize(("key", "value"), BAD_VALUES, ids=[f"{k}={v!r}" for k, v in BAD_VALUES])
def test_bad_values_raise_naming_the_field(key: str, value: object) -> None:
    with pytest.raises(ConfigError, match=re.escape(f"reference.{key}")):
        from_params(ReferenceConfig, {"reference." + key: value}, "reference.")


def test_direct_construction_is_validated_too() -> None:
    with pytest.raises(ConfigError, match=re.escape("reference.period_s")):
        ReferenceConfig(period_s=-1.0)


@pytest.mark.parametrize(
    ("flat", "field"),
    [
        ({"kind": "lateral_step", "step_rise_s": 3.0, "step_duration_s": 2.0}, "step_rise_s"),
        ({"kind": "lateral_step", "step_start_s": 0.1, "step_rise_s": 0.5}, "step_start_s"),
        ({"kind": "lemniscate", "amplitude": [0.0, 2.0, 1.0]}, "amplitude"),
        ({"kind": "lemniscate", "amplitude": [5.0, 0.0, 1.0]}, "amplitude"),
        ({"kind": "lemniscate", "amplitude": [0.0, 0.0, 0.0], "yaw_mode": "zero", "mean_speed_mps": 2.0},
         "mean_speed_mps"),
    ],
)
def test_cross_field_rules(flat: dict, field: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(f"reference.{field}")):
        from_params(ReferenceConfig, {"reference." + k: v for k, v in flat.items()}, "reference.")


def test_cross_field_rules_only_for_their_kind() -> None:
    # A degenerate lemniscate amplitude does not matter for a hover, nor step values for a lemniscate.
    ReferenceConfig(kind="hover", amplitude=(0.0, 0.0, 0.0))
    ReferenceConfig(kind="lemniscate", step_rise_s=5.0)
    ReferenceConfig(kind="lemniscate", amplitude=(0.0, 0.0, 3.0), yaw_mode="zero")
