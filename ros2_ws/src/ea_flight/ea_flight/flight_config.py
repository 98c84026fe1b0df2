"""One resolved configuration for a whole flight, and the parameter schema it is built from.

The schema is the tree of config dataclasses below :class:`FlightConfig`: each package owns its
sections (``ea_model.settings.SECTIONS``, ``ea_sim.config.SECTIONS``, ...) and :data:`SCHEMA` is
their union, the one table from dotted prefix to dataclass that the loop, the graph supervisor and
``run.py`` use (each node declares the sections of its own package). A preset (``config/*.yaml``,
a standard ROS 2 params file) only sets values: :func:`flight_config` loads it once per run,
refuses an unknown or mistyped key naming the file, the key and the allowed names, applies
overrides, and derives the nominal initial conditions (``initial.*``) from the reference at t = 0.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import TypeVar

import yaml
from ea_controller.config import SECTIONS as CONTROLLER_SECTIONS
from ea_controller.config import ControllerConfig, XdotSource
from ea_estimator.config import SECTIONS as ESTIMATOR_SECTIONS
from ea_estimator.config import EstimatorConfig
from ea_model.config import (
    NOT_A_PARAMETER,
    ConfigError,
    FieldSpecs,
    Sections,
    check_known,
    coerce_to_specs,
    from_params,
    load_params_file,
    nest,
    params_from_document,
    section,
    sections_specs,
    to_params,
)
from ea_model.params import VehicleParams
from ea_model.plant_config import InitialCommand, PlantConfig
from ea_model.sensor_schedule import sensor_schedule
from ea_model.sensor_suite import SensorsConfig
from ea_model.settings import SECTIONS as MODEL_SECTIONS
from ea_model.settings import InitialConditions, RunSettings
from ea_reference.config import SECTIONS as REFERENCE_SECTIONS
from ea_reference.config import ReferenceConfig
from ea_reference.summary import ReferenceSummary, reference_summary
from ea_sim.config import SECTIONS as SIM_SECTIONS

T = TypeVar("T")

SCHEMA: Sections = {**MODEL_SECTIONS, **SIM_SECTIONS, **ESTIMATOR_SECTIONS, **REFERENCE_SECTIONS,
                    **CONTROLLER_SECTIONS}
"""Every section of a flight's parameters: dotted prefix → config dataclass."""

DERIVED_PREFIXES = ("initial.",)
"""Sections a preset does not set: ea_bringup derives them for each flight."""

SOURCE_CONFIG_DIR = Path(__file__).resolve().parents[2] / "ea_bringup" / "config"
"""The presets in a source tree (ea_bringup ships them as package data: share/ea_bringup/config)."""

YAML_LOADER: type[yaml.SafeLoader] = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
"""libyaml's safe loader when PyYAML has it (the same documents, ~8x faster to parse: a stored configuration
and the presets are parsed for every recording scored), else PyYAML's own."""


def _schema_section(cls: type[T]) -> T:
    """The FlightConfig field of section ``cls``, under the prefix its package's SECTIONS give it."""
    return section(cls, next(prefix for prefix, owner in SCHEMA.items() if owner is cls))


@dataclass(frozen=True)
class FlightConfig:
    """Every parameter of a flight, typed and validated (the sections of :data:`SCHEMA`)."""

    settings: RunSettings = _schema_section(RunSettings)
    vehicle: VehicleParams = _schema_section(VehicleParams)
    initial: InitialConditions = _schema_section(InitialConditions)
    plant: PlantConfig = _schema_section(PlantConfig)
    sensors: SensorsConfig = _schema_section(SensorsConfig)
    estimator: EstimatorConfig = _schema_section(EstimatorConfig)
    reference: ReferenceConfig = _schema_section(ReferenceConfig)
    controller: ControllerConfig = _schema_section(ControllerConfig)
    preset: str = dataclasses.field(default="custom", metadata=NOT_A_PARAMETER)

    @classmethod
    def from_flat(cls, flat: Mapping[str, object], source: str = "parameters", preset: str = "custom"
                  ) -> FlightConfig:
        """Build from flat dotted parameters (unknown names refused); cross-field rules checked."""
        check_known(flat, parameter_specs(), source)
        config = dataclasses.replace(from_params(cls, flat, "", source), preset=preset)
        config.check(source)
        return config

    def to_flat(self) -> dict[str, object]:
        """The flat dotted parameters (plain values) of this configuration."""
        return to_params(self, "")

    def check(self, source: str = "parameters") -> None:
        """Rules across sections: sensor rates and control/estimation periods must be whole numbers of steps."""
        dt = self.settings.dt
        try:
            sensor_schedule(self.sensors, self.plant.faults, dt, 1)
        except ConfigError as err:
            raise ConfigError(f"{source}: {err}") from None
        if self.controller.xdot_source == XdotSource.SENSOR:
            imu = self.sensors.imu
            missing = [name for name, on in (("sensors.imu.accel_enabled", imu.accel_enabled),
                                             ("sensors.imu.gyro_enabled", imu.gyro_enabled)) if not on]
            if missing:
                raise ConfigError(f"{source}: parameter 'controller.xdot_source' = 'sensor' needs the accelerometer "
                                  f"and the gyro, but {' and '.join(missing)} = false (this preset measures no "
                                  "specific force); use xdot_source model or observer")
            from ea_controller.indi import butterworth_coefficients  # pulls the kernels (numba): sensor xdot only

            try:
                butterworth_coefficients(self.controller.sensor_filter_cutoff_hz, dt)
            except ConfigError as err:
                raise ConfigError(f"{source}: {err}") from None
        control, estimation = self.controller.period_steps, self.estimator.period_steps
        if control % estimation:
            raise ConfigError(f"{source}: parameter 'controller.period_steps' = {control} is not a multiple of "
                              f"'estimator.period_steps' = {estimation} (the controller needs an estimate at "
                              "each of its steps)")

    def steps(self, duration_s: float | None = None) -> int:
        """Physics steps of a flight of ``duration_s`` (default sim.duration_s)."""
        return round((self.plant.duration_s if duration_s is None else duration_s) / self.settings.dt)

    def reference_summary(self) -> ReferenceSummary:
        """Headline numbers of the reference (kind, period, mean and max speed; no generator is built)."""
        return reference_summary(self.reference)


@cache
def with_duration(config: FlightConfig, duration_s: float | None) -> FlightConfig:
    """``config`` with sim.duration_s set (None: unchanged)."""
    if duration_s is None:
        return config
    return dataclasses.replace(config, plant=dataclasses.replace(config.plant, duration_s=float(duration_s)))


def parameter_specs() -> FieldSpecs:
    """``{dotted name: (default, metadata)}`` of every flight parameter (the schema, flattened)."""
    return sections_specs(SCHEMA)


def preset_directories() -> list[Path]:
    """Where presets are looked up: the installed share/ea_bringup/config (ament index), then the source tree."""
    found: list[Path] = []
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory  # optional (ROS)

        try:
            share = Path(get_package_share_directory("ea_bringup")) / "config"
            if share.is_dir() and any(share.glob("*.yaml")):
                found.append(share)
        except (PackageNotFoundError, OSError):  # OSError: no AMENT_PREFIX_PATH (a plain interpreter)
            pass
    except ImportError:
        pass
    if SOURCE_CONFIG_DIR.is_dir() and SOURCE_CONFIG_DIR not in found:
        found.append(SOURCE_CONFIG_DIR)
    return found


def known_presets() -> list[str]:
    """Names of the presets found (see :func:`preset_directories`)."""
    return sorted({p.stem for d in preset_directories() for p in d.glob("*.yaml")})


def preset_path(preset: str) -> Path:
    """The params file of a preset name, or ``preset`` itself if it is a path to a params file."""
    candidate = Path(preset)
    if candidate.suffix in (".yaml", ".yml") and candidate.is_file():
        return candidate
    for directory in preset_directories():
        path = directory / f"{preset}.yaml"
        if path.is_file():
            return path
    raise ConfigError(f"unknown preset '{preset}'; known presets: {', '.join(known_presets()) or 'none found'} "
                      f"(looked in {', '.join(str(d) for d in preset_directories())})")


def parse_override(text: str) -> tuple[str, object]:
    """``name:=value`` (ROS style, value parsed as YAML) into (name, value)."""
    if ":=" not in text:
        raise ConfigError(f"override '{text}' is not of the form name:=value")
    name, value = text.split(":=", 1)
    return name.strip(), yaml.safe_load(value)


def check_override(name: str, value: object, known: Mapping[str, object]) -> None:
    """Refuse an override whose name the schema ``known`` does not define, naming it and the close matches.

    A node prefix (``ea_controller.controller.mode``) is refused with the reason: one flight
    configuration is shared by every node and by the core backend, so no parameter applies to one node.
    """
    source = f"override {name}:={value!r}"
    node, _, rest = name.partition(".")
    if name not in known and rest in known:
        raise ConfigError(f"{source}: a node prefix ('{node}.') is not allowed: one flight configuration is shared "
                          f"by every node and by the core backend; set '{rest}' (it applies to every node)")
    check_known([name], known, source)


def initial_conditions(flat: Mapping[str, object], source: str) -> dict[str, list[float]]:
    """``initial.state`` and ``initial.command`` for a flight: the reference state at t = 0, and the wrench
    the rotors deliver then (sim.initial_command: the reference's collective thrust, m g, or zero)."""
    # The generator pulls ea_model's compiled kernels (numba, ~0.3 s): imported only when a new flight's
    # initial conditions are derived, never by what reads a stored configuration (scoring a recording).
    from ea_reference.reference import make_reference  # heavy: the kernels (see above)

    vehicle = from_params(VehicleParams, flat, "vehicle.", source)
    reference = make_reference(from_params(ReferenceConfig, flat, "reference.", source), vehicle).at(0.0)
    start = from_params(PlantConfig, flat, "sim.", source).initial_command
    thrust = {InitialCommand.REFERENCE: float(reference.thrust), InitialCommand.HOVER: vehicle.hover_thrust,
              InitialCommand.ZERO: 0.0}[start]
    return {"initial.state": [float(v) for v in reference.state13()], "initial.command": [thrust, 0.0, 0.0, 0.0]}


def flight_config(preset: str = "paper_text", overrides: Mapping[str, object] | Sequence[str] = ()) -> FlightConfig:
    """Load a preset, apply overrides, derive the initial conditions, validate everything.

    Raises ConfigError naming the file (or override), the key, the value and what is allowed.
    """
    path = preset_path(preset)
    flat = load_params_file(path)
    known = parameter_specs()
    derived = [name for name in flat if name.startswith(DERIVED_PREFIXES)]
    if derived:
        raise ConfigError(f"{path}: parameter '{derived[0]}' is derived for each flight (from the reference at "
                          "t = 0); a preset must not set it (override it with -p if you must)")
    check_known(flat, known, str(path))
    items = overrides.items() if isinstance(overrides, Mapping) else (parse_override(o) for o in overrides)
    explicit: dict[str, object] = {}
    for name, value in items:
        check_override(name, value, known)
        explicit[name] = value
    source = f"{path}" + (" (with overrides)" if explicit else "")
    flat.update(explicit)
    derived_values = initial_conditions(flat, source)
    for name, value in derived_values.items():
        flat.setdefault(name, value)
    return FlightConfig.from_flat(flat, source, preset=path.stem)


def config_from_params_text(text: str, source: str) -> FlightConfig:
    """The FlightConfig of a resolved params file's text (as stored in a bag or record)."""
    try:
        document = yaml.load(text, Loader=YAML_LOADER) or {}
    except yaml.YAMLError as err:
        raise ConfigError(f"{source}: stored parameters are not valid YAML: {err}") from err
    return FlightConfig.from_flat(params_from_document(document, source), source, preset="custom")


@cache
def _preset_parameters(path: Path, modified_ns: int) -> dict[str, object]:
    """The flat parameters of a preset file (``ea_model.config.load_params_file``, parsed with YAML_LOADER),
    once per file version and process (``modified_ns``: its mtime, so an edited preset is read again)."""
    try:
        document = yaml.load(path.read_text(), Loader=YAML_LOADER) or {}
    except yaml.YAMLError as err:
        raise ConfigError(f"params file {path} is not valid YAML: {err}") from err
    return params_from_document(document, str(path))


def closest_preset(flat: Mapping[str, object]) -> tuple[str, dict[str, object]]:
    """The preset the run parameters differ least from, and those differences (the overrides).

    The resolved parameters store values only, not the preset's name; this recovers it.
    """
    best: tuple[int, str, dict[str, object]] | None = None
    defaults = {name: default for name, (default, _meta) in parameter_specs().items()}
    for directory in preset_directories():
        for path in sorted(directory.glob("*.yaml")):
            # a preset leaves unset names at their defaults
            preset = {**defaults, **_preset_parameters(path, path.stat().st_mtime_ns)}
            diff = {k: v for k, v in flat.items()
                    if not k.startswith(DERIVED_PREFIXES) and (k not in preset or not _same(preset[k], v))}
            if best is None or len(diff) < best[0]:
                best = (len(diff), path.stem, diff)
    return ("custom", dict(flat)) if best is None else (best[1], best[2])


def _same(a: object, b: object) -> bool:
    """A preset value and a run's are the same parameter value (numbers: to 1e-12 relative, as numpy's
    ``isclose(a, b, rtol=1e-12, atol=0)``: |a - b| <= 1e-12 |b|, infinities equal only to themselves)."""
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, int | float) and isinstance(b, int | float) and not isinstance(a, bool | str):
        x, y = float(a), float(b)
        if math.isinf(x) or math.isinf(y):
            return x == y
        return abs(x - y) <= 1e-12 * abs(y)
    return bool(a == b)


def params_file_text(config: FlightConfig, comment: str = "resolved parameters of one flight") -> str:
    """The configuration as one standard ROS 2 params file (``/**: ros__parameters:``), values typed for rclpy."""
    document = {"/**": {"ros__parameters": nest(coerce_to_specs(config.to_flat(), parameter_specs()))}}
    return f"# {comment} (written by ea_bringup)\n" + yaml.safe_dump(document, sort_keys=True,
                                                                     default_flow_style=None)
