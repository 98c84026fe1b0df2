"""Parameters: ROS 2 params files ↔ typed dataclasses, with validation.

The YAML files in ``config/`` are standard ROS 2 params files (``/**: ros__parameters:``
with nested maps, which ROS flattens into dotted names such as ``vehicle.mass``). They are the
only source of parameter values; the dataclass defaults mirror them. Every dataclass field can
carry range metadata (see :func:`spec`) that is used both here, to validate values before
anything starts, and by the nodes, to build their ``ParameterDescriptor`` ranges.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar, get_type_hints

import yaml

T = TypeVar("T")

WILDCARD_NODE = "/**"


class ConfigError(ValueError):
    """A parameter is unknown, of the wrong type or out of range; the message says which."""


def spec(
    default: Any,
    description: str,
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    exclusive_minimum: bool = False,
    choices: tuple[str, ...] | None = None,
    read_only: bool = True,
    length: int | None = None,
) -> Any:
    """A dataclass field with a description and the allowed range (applied to every element)."""
    metadata = {
        "description": description,
        "minimum": minimum,
        "maximum": maximum,
        "exclusive_minimum": exclusive_minimum,
        "choices": choices,
        "read_only": read_only,
        "length": length,
    }
    if isinstance(default, list | tuple):
        value = tuple(default)
        return dataclasses.field(default_factory=lambda: value, metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def allowed_text(meta: Mapping[str, Any]) -> str:
    """Human-readable allowed range of a field, for error messages and descriptors."""
    if meta.get("choices"):
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    lo, hi = meta.get("minimum"), meta.get("maximum")
    lo_bracket = "(" if meta.get("exclusive_minimum") else "["
    if lo is None and hi is None:
        return "any finite value"
    return f"{lo_bracket}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]"


def _check_scalar(name: str, value: Any, kind: type, meta: Mapping[str, Any], source: str) -> Any:
    where = f"{source}: parameter '{name}'"
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} = {value!r}: expected true or false")
        return value
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} = {value!r}: expected a string ({allowed_text(meta)})")
        if meta.get("choices") and value not in meta["choices"]:
            raise ConfigError(f"{where} = {value!r}: allowed values are {allowed_text(meta)}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} = {value!r}: expected an integer")
    elif kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where} = {value!r}: expected a number")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{where} = {value!r}: expected a finite number")
    lo, hi = meta.get("minimum"), meta.get("maximum")
    below = lo is not None and (value <= lo if meta.get("exclusive_minimum") else value < lo)
    if below or (hi is not None and value > hi):
        raise ConfigError(f"{where} = {value!r} is out of range; allowed {allowed_text(meta)}")
    return value


def _element_kind(hint: Any) -> tuple[type, bool]:
    """(scalar type, is_sequence) of a field annotation such as ``float`` or ``tuple[float, ...]``."""
    origin = getattr(hint, "__origin__", None)
    if origin in (tuple, list):
        return hint.__args__[0], True
    return hint, False


def check_value(cls: type, field_name: str, value: Any, source: str, prefix: str = "") -> Any:
    """Validate (and normalize) one value for ``cls.field_name``; raise ConfigError if invalid."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = get_type_hints(cls)
    field = fields[field_name]
    kind, is_seq = _element_kind(hints[field_name])
    name = prefix + field_name
    if is_seq:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{source}: parameter '{name}' = {value!r}: expected a list")
        length = field.metadata.get("length")
        if length is not None and len(value) != length:
            raise ConfigError(
                f"{source}: parameter '{name}' has {len(value)} elements; expected {length}"
            )
        return tuple(
            _check_scalar(f"{name}[{i}]", v, kind, field.metadata, source) for i, v in enumerate(value)
        )
    return _check_scalar(name, value, kind, field.metadata, source)


def from_params(cls: type[T], flat: Mapping[str, Any], prefix: str, source: str = "parameters") -> T:
    """Build dataclass ``cls`` from flat dotted parameters under ``prefix`` (e.g. ``'vehicle.'``)."""
    values = {}
    for field in dataclasses.fields(cls):
        key = prefix + field.name
        if key in flat:
            values[field.name] = check_value(cls, field.name, flat[key], source, prefix)
    return cls(**values)


def to_params(obj: Any, prefix: str) -> dict[str, Any]:
    """Flatten a parameter dataclass into dotted ROS parameter names and plain values."""
    out: dict[str, Any] = {}
    for field in dataclasses.fields(obj):
        value = getattr(obj, field.name)
        out[prefix + field.name] = list(value) if isinstance(value, tuple) else value
    return out


def field_specs(cls: type, prefix: str) -> dict[str, tuple[Any, Mapping[str, Any]]]:
    """``{dotted name: (default, metadata)}`` for every field: what a node needs to declare it."""
    out = {}
    default_obj = cls()
    for field in dataclasses.fields(cls):
        value = getattr(default_obj, field.name)
        out[prefix + field.name] = (list(value) if isinstance(value, tuple) else value, field.metadata)
    return out


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten nested maps into dotted names, as ROS 2 does for params files."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def load_params_file(path: str | Path, node_name: str | None = None) -> dict[str, Any]:
    """Read a ROS 2 params file into flat dotted names.

    Parameters under the ``/**`` wildcard apply to every node; a section named after
    ``node_name`` (if given) is merged on top, exactly as ``--params-file`` would.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"params file {path} does not exist")
    try:
        document = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise ConfigError(f"params file {path} is not valid YAML: {err}") from err
    if not isinstance(document, Mapping):
        raise ConfigError(f"params file {path}: top level must be a map of node names")
    flat: dict[str, Any] = {}
    for section in (WILDCARD_NODE, node_name):
        if section is None or section not in document:
            continue
        body = document[section]
        if not isinstance(body, Mapping) or "ros__parameters" not in body:
            raise ConfigError(f"params file {path}: section '{section}' lacks 'ros__parameters'")
        flat.update(flatten(body["ros__parameters"]))
    return flat
