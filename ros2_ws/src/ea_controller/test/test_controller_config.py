"""Controller parameters: defaults mirror the presets, validation names the culprit."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pytest
from ea_controller.config import SECTIONS, ControllerConfig, FlatnessConfig, LqrConfig, Mode, VirtualInputLaw
from ea_model.config import ConfigError, check_known, field_specs, from_params, load_params_file

CONFIG_DIR = Path(__file__).resolve().parents[4] / "config"
PREFIX = "controller."
SPECS = field_specs(ControllerConfig, PREFIX)


def controller_config(flat: Mapping[str, Any], source: str = "parameters") -> ControllerConfig:
    """What a node does with its ``controller.`` parameters: refuse unknown names, then build and validate."""
    check_known([k for k in flat if k.startswith(PREFIX)], SPECS, source)
    return from_params(ControllerConfig, flat, PREFIX, source)


def test_the_section_is_the_schema_of_the_controller() -> None:
    assert dict(SECTIONS) == {PREFIX: ControllerConfig}


@pytest.mark.parametrize("preset", ["paper_text", "paper_code"])
def test_presets_load_and_defaults_mirror_them(preset: str) -> None:
    flat = load_params_file(CONFIG_DIR / f"{preset}.yaml")
    cfg = controller_config(flat, source=preset)
    assert cfg.mode in ("baseline", "ea") and isinstance(cfg.mode, Mode)
    assert cfg.virtual_input == ("flatness" if preset == "paper_text" else "lqr")
    assert isinstance(cfg.virtual_input, VirtualInputLaw)
    # Every key of the preset section is a known parameter, what a preset leaves out (the control period) is
    # the default, and the gains equal the defaults.
    section = {k for k in flat if k.startswith(PREFIX)}
    assert section <= set(SPECS)
    assert "controller.period_steps" not in section and cfg.period_steps == 1
    assert cfg.lqr == LqrConfig()
    assert cfg.flatness == FlatnessConfig()


def test_defaults_are_the_paper_text_preset() -> None:
    flat = load_params_file(CONFIG_DIR / "paper_text.yaml")
    assert controller_config(flat) == ControllerConfig()


def test_nested_values_are_read() -> None:
    cfg = controller_config({
        "controller.mode": "ea",
        "controller.period_steps": 5,
        "controller.lqr.angular_acceleration_budget": [1.0, 2.0, 3.0],
        "controller.flatness.position_gain": [1, 2, 3],
    })
    assert cfg.mode == Mode.EA
    assert cfg.period_steps == 5
    assert cfg.lqr.angular_acceleration_budget == (1.0, 2.0, 3.0)
    assert cfg.flatness.position_gain == (1.0, 2.0, 3.0)
    assert all(isinstance(v, float) for v in cfg.flatness.position_gain)
    assert list(cfg.flatness.packed) == [1.0, 2.0, 3.0, *FlatnessConfig().packed[3:]]


@pytest.mark.parametrize(
    ("flat", "needle"),
    [
        ({"controller.mode": "aware"}, r"'controller\.mode' = 'aware': allowed values are one of 'baseline', 'ea'"),
        ({"controller.virtual_input": "pid"}, r"'controller\.virtual_input' = 'pid'.*'lqr', 'flatness'"),
        ({"controller.lqr.position_tolerance": 0.0},
         r"'controller\.lqr\.position_tolerance' = 0\.0 is out of range; allowed \(0\.0, inf\]"),
        ({"controller.lqr.angular_acceleration_budget": [1.0, 2.0]}, r"has 2 elements; expected 3"),
        ({"controller.flatness.rate_gain": [1.0, -1.0, 1.0]}, r"controller\.flatness\.rate_gain\[1\]' = -1\.0"),
        ({"controller.flatness.max_thrust_fraction": 1.5}, r"max_thrust_fraction' = 1\.5 is out of range"),
        ({"controller.period_steps": 0}, r"'controller\.period_steps' = 0 is out of range; allowed \[1, inf\]"),
        ({"controller.flatness.kp": [1.0, 1.0, 1.0]}, r"unknown parameter 'controller\.flatness\.kp'"),
        ({"controller.lqr": 3}, r"unknown parameter 'controller\.lqr'"),
        ({"controller.mdoe": "ea"}, r"unknown parameter 'controller\.mdoe'; did you mean 'controller\.mode'"),
    ],
)
def test_invalid_values_raise_naming_the_parameter(flat: dict, needle: str) -> None:
    with pytest.raises(ConfigError, match=needle):
        controller_config(flat)


def test_only_mode_is_settable_in_flight() -> None:
    writable = {name for name, (_, meta) in SPECS.items() if not meta["read_only"]}
    assert writable == {"controller.mode"}
    assert SPECS["controller.mode"][1]["choices"] == ("baseline", "ea")
    assert SPECS["controller.virtual_input"][1]["choices"] == ("lqr", "flatness")


def test_configs_are_frozen_and_hashable() -> None:
    cfg = ControllerConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.mode = Mode.EA  # type: ignore[misc]
    assert hash(cfg.lqr) == hash(LqrConfig())
    assert hash(cfg) == hash(ControllerConfig())
