"""The one parameter schema: presets validate, unknown and derived keys are refused, configs round-trip.

The schema is the union of the packages' ``SECTIONS`` tables (``ea_model.settings``, ``ea_sim.config``,
``ea_estimator.config``, ``ea_reference.config``, ``ea_controller.config``); ``ea_flight.flight_config``
builds a :class:`FlightConfig` from a preset file with it. (This test lives with ``ea_model.config``,
the schema machinery, and uses ``ea_flight.flight_config`` as its one consumer.)
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from ea_controller.config import SECTIONS as CONTROLLER_SECTIONS
from ea_estimator.config import SECTIONS as ESTIMATOR_SECTIONS
from ea_flight.flight_config import (
    SCHEMA,
    FlightConfig,
    config_from_params_text,
    flight_config,
    parameter_specs,
    params_file_text,
)
from ea_model.config import ConfigError, load_params_file
from ea_model.plant_config import InitialCommand
from ea_model.settings import SECTIONS as MODEL_SECTIONS
from ea_reference.config import SECTIONS as REFERENCE_SECTIONS
from ea_reference.reference import make_reference
from ea_sim.config import SECTIONS as SIM_SECTIONS

CONFIG_DIR = Path(__file__).resolve().parents[4] / "config"
PRESETS = sorted(CONFIG_DIR.glob("*.yaml"))


def preset_document(path: Path) -> dict:
    """The parsed params file (``/**: ros__parameters: ...``)."""
    return yaml.safe_load(path.read_text())


def write_preset(tmp_path: Path, document: dict, name: str = "edited.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path


def test_there_are_presets() -> None:
    assert {p.stem for p in PRESETS} >= {"paper_text", "paper_code"}


def test_schema_is_the_union_of_the_package_sections() -> None:
    union = {**MODEL_SECTIONS, **SIM_SECTIONS, **ESTIMATOR_SECTIONS, **REFERENCE_SECTIONS, **CONTROLLER_SECTIONS}
    assert dict(SCHEMA) == union
    prefixes = list(union)
    assert len(prefixes) == len(set(prefixes))  # no package redefines another's section


@pytest.mark.parametrize("path", PRESETS, ids=lambda p: p.stem)
def test_every_preset_validates(path: Path) -> None:
    config = flight_config(str(path))
    assert config.preset == path.stem
    flat = load_params_file(path)
    assert set(flat) <= set(parameter_specs())  # every key of the file is a schema parameter
    # What the file sets is what the config holds (derived initial.* aside, which a preset does not set).
    resolved = config.to_flat()
    for name, value in flat.items():
        assert resolved[name] == value, name  # ints compare equal to the float fields they fill


@pytest.mark.parametrize("path", PRESETS, ids=lambda p: p.stem)
@pytest.mark.parametrize("initial_command", [None, *InitialCommand])
def test_initial_conditions_are_the_reference_at_t0(path: Path, initial_command: InitialCommand | None) -> None:
    """initial.state = the reference state at t = 0; initial.command = (T0, 0, 0, 0) with T0 per sim.initial_command."""
    overrides = {} if initial_command is None else {"sim.initial_command": initial_command.value}
    config = flight_config(str(path), overrides)
    start = make_reference(config.reference, config.vehicle).at(0.0)
    np.testing.assert_array_equal(np.asarray(config.initial.state), start.state13())
    vehicle = config.vehicle
    thrust = {InitialCommand.REFERENCE: start.thrust, InitialCommand.HOVER: vehicle.mass * vehicle.gravity,
              InitialCommand.ZERO: 0.0}[config.plant.initial_command]
    assert config.initial.command == pytest.approx((thrust, 0.0, 0.0, 0.0), rel=1e-15, abs=0.0)


@pytest.mark.parametrize("path", PRESETS, ids=lambda p: p.stem)
@pytest.mark.parametrize("overrides", [{}, {"controller.mode": "ea", "seed": 7, "sim.faults": "position_outage:1-2"},
                                       {"reference.kind": "lateral_step", "controller.period_steps": 4,
                                        "estimator.period_steps": 2, "sensors.velocity.enabled": True}])
def test_flat_round_trip(path: Path, overrides: dict) -> None:
    config = flight_config(str(path), overrides)
    flat = config.to_flat()
    assert set(flat) == set(parameter_specs())  # every parameter, no more
    assert FlightConfig.from_flat(flat, "round trip", preset=config.preset) == config
    # and through the resolved params file a run stores with its recording
    assert config_from_params_text(params_file_text(config), "stored") == FlightConfig.from_flat(flat, "again")


def test_unknown_key_in_a_preset_is_refused_naming_file_key_and_close_matches(tmp_path: Path) -> None:
    document = preset_document(CONFIG_DIR / "paper_text.yaml")
    document["/**"]["ros__parameters"]["estimator"]["gate_probabilty"] = 0.99  # sic
    path = write_preset(tmp_path, document, "typo.yaml")
    with pytest.raises(ConfigError) as error:
        flight_config(str(path))
    message = str(error.value)
    assert str(path) in message
    assert "'estimator.gate_probabilty'" in message
    assert re.search(r"did you mean 'estimator\.gate_probability'", message)


def test_unknown_section_in_a_preset_is_refused(tmp_path: Path) -> None:
    document = preset_document(CONFIG_DIR / "paper_text.yaml")
    document["/**"]["ros__parameters"]["vehicel"] = {"mass": 1.0}  # sic
    path = write_preset(tmp_path, document, "section.yaml")
    with pytest.raises(ConfigError, match=re.escape(str(path)) + r".*'vehicel\.mass'.*did you mean 'vehicle\.mass'"):
        flight_config(str(path))


@pytest.mark.parametrize("key", ["state", "command"])
def test_initial_conditions_in_a_preset_are_refused(tmp_path: Path, key: str) -> None:
    document = preset_document(CONFIG_DIR / "paper_text.yaml")
    value = [0.0] * 6 + [1.0] + [0.0] * 6 if key == "state" else [9.5, 0.0, 0.0, 0.0]
    document["/**"]["ros__parameters"]["initial"] = {key: value}
    path = write_preset(tmp_path, document, "initial.yaml")
    with pytest.raises(ConfigError, match=re.escape(str(path)) + rf".*'initial\.{key}'.*derived"):
        flight_config(str(path))


@pytest.mark.parametrize("node", ["ea_controller", "/ea_controller", "/**/ea_controller"])
@pytest.mark.parametrize("with_wildcard", [True, False])
def test_node_named_section_is_refused_naming_file_section_and_why(tmp_path: Path, node: str,
                                                                   with_wildcard: bool) -> None:
    """ROS would apply a node-named section to that node only; a flight has one configuration for every node
    and for the core backend, so the file is refused (never read with the section skipped)."""
    document = preset_document(CONFIG_DIR / "paper_text.yaml") if with_wildcard else {}
    document[node] = {"ros__parameters": {"controller": {"mode": "ea"}}}
    path = write_preset(tmp_path, document, "per_node.yaml")
    with pytest.raises(ConfigError) as error:
        flight_config(str(path))
    message = str(error.value)
    assert "\n" not in message
    for needle in (str(path), f"section '{node}' is not allowed", "only '/**'", "shared by every node",
                   "core backend"):
        assert needle in message, (needle, message)
    with pytest.raises(ConfigError, match=f"section '{re.escape(node)}' is not allowed"):  # a stored params text too
        config_from_params_text(yaml.safe_dump(document), "stored")


def test_wildcard_section_holds_only_ros_parameters(tmp_path: Path) -> None:
    document = preset_document(CONFIG_DIR / "paper_text.yaml")
    document["/**"]["parameters"] = {"seed": 3}  # sic: beside ros__parameters, ROS would not read it
    path = write_preset(tmp_path, document, "beside.yaml")
    with pytest.raises(ConfigError, match=re.escape(str(path)) + r".*'/\*\*' has 'parameters'; only 'ros__parameters'"):
        flight_config(str(path))
    empty = write_preset(tmp_path, {"/**": {"ros__parameters": None}}, "empty.yaml")
    assert flight_config(str(empty)).to_flat() == flight_config(str(write_preset(tmp_path, {}, "none.yaml"))).to_flat()
    listed = write_preset(tmp_path, {"/**": {"ros__parameters": [1, 2]}}, "listed.yaml")
    with pytest.raises(ConfigError, match=r"ros__parameters' must be a map"):
        flight_config(str(listed))


def test_node_prefixed_override_is_refused_with_the_reason() -> None:
    with pytest.raises(ConfigError, match=r"override ea_controller\.controller\.mode:='ea': a node prefix "
                                          r"\('ea_controller\.'\) is not allowed: one flight configuration is shared "
                                          r"by every node.*set 'controller\.mode'"):
        flight_config("paper_text", ["ea_controller.controller.mode:=ea"])


def test_unknown_override_is_refused_naming_it() -> None:
    with pytest.raises(ConfigError, match=r"controller\.mdoe.*did you mean 'controller\.mode'"):
        flight_config("paper_text", ["controller.mdoe:=ea"])


@pytest.mark.parametrize(("override", "needle"), [
    ({"vehicle.mass": -1.0}, r"'vehicle\.mass' = -1\.0 is out of range; allowed \(0\.0, inf\]"),
    ({"controller.mode": "aware"}, r"'controller\.mode' = 'aware'.*'baseline', 'ea'"),
    ({"sensors.position.rate_hz": 300.0}, r"sensors\.position\.rate_hz.*whole number of steps"),
    ({"controller.period_steps": 3, "estimator.period_steps": 2}, r"controller\.period_steps.*multiple"),
])
def test_invalid_values_name_field_value_and_what_is_allowed(override: dict, needle: str) -> None:
    with pytest.raises(ConfigError, match=needle):
        flight_config("paper_text", override)
