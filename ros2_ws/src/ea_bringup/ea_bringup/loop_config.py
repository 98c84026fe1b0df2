"""One resolved configuration for a whole flight: every package's parameters from one params file.

The ROS-free closed loop uses it directly; the nodes build the same dataclasses from their declared
ROS parameters (read from the same file), so both see identical numbers.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from ea_controller.config import ControllerConfig, controller_config_from_params
from ea_estimator.config import EstimatorConfig
from ea_model.config import ConfigError, from_params, load_params_file
from ea_model.params import VehicleParams
from ea_model.settings import RunSettings
from ea_reference.config import ReferenceConfig
from ea_sim.config import PlantConfig, SensorsConfig, sensors_config_from_params, steps_per_sample

CONFIG_DIR = Path(__file__).resolve().parents[4] / "config"


@dataclass(frozen=True)
class FlightConfig:
    """Every parameter of a flight, typed and validated."""

    preset: str
    settings: RunSettings
    vehicle: VehicleParams
    plant: PlantConfig
    sensors: SensorsConfig
    estimator: EstimatorConfig
    reference: ReferenceConfig
    controller: ControllerConfig
    params: Mapping[str, Any]  # the flat dotted parameters it was built from


def preset_path(preset: str) -> Path:
    """config/<preset>.yaml, or ``preset`` itself if it is a path to a params file."""
    candidate = Path(preset)
    if candidate.suffix in (".yaml", ".yml") and candidate.is_file():
        return candidate
    path = CONFIG_DIR / f"{preset}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))
        raise ConfigError(f"unknown preset '{preset}': no {path}; known presets: {', '.join(known)}")
    return path


def parse_override(text: str) -> tuple[str, Any]:
    """``name:=value`` (ROS style, value parsed as YAML) into (name, value)."""
    if ":=" not in text:
        raise ConfigError(f"override '{text}' is not of the form name:=value")
    name, value = text.split(":=", 1)
    return name.strip(), yaml.safe_load(value)


def known_parameter_names() -> set[str]:
    """Every dotted parameter name a flight understands."""
    return set(load_params_file(preset_path("paper_text")))


def flight_config(preset: str = "paper_text", overrides: Mapping[str, Any] | Sequence[str] = ()) -> FlightConfig:
    """Load a preset, apply overrides, validate everything; raise ConfigError naming what is wrong."""
    path = preset_path(preset)
    flat = load_params_file(path)
    known = known_parameter_names()
    source = str(path)
    for name in flat:
        if name not in known:
            raise ConfigError(f"{source}: unknown parameter '{name}'")
    items = overrides.items() if isinstance(overrides, Mapping) else (parse_override(o) for o in overrides)
    for name, value in items:
        if name not in known:
            raise ConfigError(f"override: unknown parameter '{name}' (value {value!r}; known names: see "
                              f"{preset_path('paper_text')})")
        flat[name] = value
        source = f"{path} (with overrides)"
    settings = from_params(RunSettings, flat, "", source)
    sensors = sensors_config_from_params(flat, source)
    for kind in ("imu", "attitude", "position", "velocity"):
        # every sensor rate must divide the step rate 1/dt (checked here, before any node or loop starts)
        try:
            steps_per_sample(getattr(sensors, kind).rate_hz, settings.dt, f"sensors.{kind}.rate_hz")
        except ConfigError as err:
            raise ConfigError(f"{source}: {err}") from None
    return FlightConfig(
        preset=path.stem,
        settings=settings,
        vehicle=from_params(VehicleParams, flat, "vehicle.", source),
        plant=from_params(PlantConfig, flat, "sim.", source),
        sensors=sensors,
        estimator=from_params(EstimatorConfig, flat, "estimator.", source),
        reference=from_params(ReferenceConfig, flat, "reference.", source),
        controller=controller_config_from_params(flat),
        params=dict(flat),
    )
