"""Controller parameters: defaults mirror the presets, validation names the culprit."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from ea_controller.config import (
    ControllerConfig,
    FlatnessConfig,
    LqrConfig,
    controller_config_from_params,
    controller_field_specs,
    controller_parameter_names,
)
from ea_model.config import ConfigError, load_params_file

CONFIG_DIR = Path(__file__).resolve().parents[4] / "config"


@pytest.mark.parametrize("preset", ["paper_text", "paper_code"])
def test_presets_load_and_defaults_mirror_them(preset):
    flat = load_params_file(CONFIG_DIR / f"{preset}.yaml")
    cfg = controller_config_from_params(flat, source=preset)
    assert cfg.mode in ("baseline", "ea")
    assert cfg.virtual_input == ("flatness" if preset == "paper_text" else "lqr")
    # Every field of the preset section is a known parameter, and the gains equal the defaults.
    section = {k for k in flat if k.startswith("controller.")}
    assert section == controller_parameter_names()
    assert cfg.lqr == LqrConfig()
    assert cfg.flatness == FlatnessConfig()


def test_defaults_are_the_paper_text_preset():
    flat = load_params_file(CONFIG_DIR / "paper_text.yaml")
    assert controller_config_from_params(flat) == ControllerConfig()


def test_nested_values_are_read():
    cfg = controller_config_from_params({
        "controller.mode": "ea",
        "controller.lqr.angular_acceleration_budget": [1.0, 2.0, 3.0],
        "controller.flatness.position_gain": [1, 2, 3],
    })
    assert cfg.mode == "ea"
    assert cfg.lqr.angular_acceleration_budget == (1.0, 2.0, 3.0)
    assert cfg.flatness.position_gain == (1.0, 2.0, 3.0)


@pytest.mark.parametrize(
    ("flat", "needle"),
    [
        ({"controller.mode": "aware"}, "controller.mode"),
        ({"controller.virtual_input": "pid"}, "controller.virtual_input"),
        ({"controller.lqr.position_tolerance": 0.0}, "controller.lqr.position_tolerance"),
        ({"controller.lqr.angular_acceleration_budget": [1.0, 2.0]}, "expected 3"),
        ({"controller.flatness.rate_gain": [1.0, -1.0, 1.0]}, "controller.flatness.rate_gain[1]"),
        ({"controller.flatness.kp": [1.0, 1.0, 1.0]}, "controller.flatness.kp"),
        ({"controller.lqr": 3}, "controller.lqr"),
    ],
)
def test_invalid_values_raise_naming_the_parameter(flat, needle):
    with pytest.raises(ConfigError, match=needle.replace("[", r"\[").replace("]", r"\]")):
        controller_config_from_params(flat)


def test_only_mode_is_settable_in_flight():
    specs = controller_field_specs()
    assert set(specs) == controller_parameter_names()
    writable = {name for name, (_, meta) in specs.items() if not meta["read_only"]}
    assert writable == {"controller.mode"}
    assert specs["controller.mode"][1]["choices"] == ("baseline", "ea")


def test_configs_are_frozen_and_hashable():
    cfg = ControllerConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.mode = "ea"  # type: ignore[misc]
    assert hash(cfg.lqr) == hash(LqrConfig())
