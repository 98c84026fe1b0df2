"""The parameter schema: typed config dataclasses ↔ flat dotted ROS parameters, with validation.

The config dataclasses of every package are the one source of parameter names, types, ranges and
defaults. A field is declared with :func:`spec` (description and allowed range) or, for a group of
parameters, with :func:`section` (a nested dataclass under a dotted sub-prefix, e.g.
``controller.lqr.``). ROS 2 params files (``/**: ros__parameters:`` with nested maps; no node-named
sections, see :func:`params_from_document`) flatten into dotted names such as ``vehicle.mass``;
:func:`from_params` builds a dataclass from such a flat mapping, :func:`to_params` flattens it back,
and :func:`field_specs` gives what a node needs to declare each parameter with a
``ParameterDescriptor``. Unknown names are refused by :func:`check_known` with the file, the key and
the allowed names.

Field types: ``bool``, ``int``, ``float``, ``str``, a :class:`enum.StrEnum` of
:mod:`ea_model.vocabulary` (values are checked against its members) and ``tuple[T, ...]`` of those.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Iterable, Mapping
from enum import StrEnum
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar, cast, get_type_hints

import yaml

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

T = TypeVar("T")

WILDCARD_NODE = "/**"

ParameterValue = bool | int | float | str | list[bool] | list[int] | list[float] | list[str]
FieldMeta = Mapping[str, object]
"""A field's spec metadata (description, minimum, maximum, exclusive_minimum, choices, read_only, length)."""
FieldSpecs = dict[str, tuple[object, FieldMeta]]
"""dotted parameter name -> (default as a plain value, spec metadata): what a node declares."""


class ConfigError(ValueError):
    """A parameter is unknown, of the wrong type or out of range; the message says which."""


NOT_A_PARAMETER: dict[str, object] = {"not_a_parameter": True}
"""Field metadata of a dataclass field that the schema walk skips (a label, not a ROS parameter)."""


def spec(
    default: T,
    description: str,
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    exclusive_minimum: bool = False,
    choices: tuple[str, ...] | None = None,
    read_only: bool = True,
    length: int | None = None,
) -> T:
    """A dataclass field with a description and the allowed range (applied to every element).

    For an enum-typed field the choices are the enum's values (``choices`` is then not needed).
    """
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
        value = cast(T, tuple(default))
        return dataclasses.field(default_factory=lambda: value, metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def section(cls: type[T], prefix: str) -> T:
    """A nested parameter group: the dataclass ``cls`` under the dotted sub-prefix ``prefix`` (e.g. ``'lqr.'``;
    ``''`` puts its names at the level of the enclosing dataclass)."""
    if prefix and not prefix.endswith("."):
        raise ValueError(f"section prefix {prefix!r} must end with '.'")
    return dataclasses.field(default_factory=cls, metadata={"nested": prefix})


def _choices(meta: FieldMeta) -> tuple[str, ...]:
    choices = meta.get("choices")
    return tuple(str(c) for c in choices) if isinstance(choices, tuple | list) else ()


def _bound(meta: FieldMeta, key: str) -> float | None:
    bound = meta.get(key)
    return float(bound) if isinstance(bound, int | float) else None


def allowed_text(meta: FieldMeta) -> str:
    """Human-readable allowed range of a field, for error messages and descriptors."""
    choices = _choices(meta)
    if choices:
        return "one of " + ", ".join(repr(str(c)) for c in choices)
    lo, hi = meta.get("minimum"), meta.get("maximum")
    lo_bracket = "(" if meta.get("exclusive_minimum") else "["
    if lo is None and hi is None:
        return "any finite value"
    return f"{lo_bracket}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]"


def _check_scalar(name: str, value: object, kind: type, meta: FieldMeta, source: str) -> object:
    where = f"{source}: parameter '{name}'"
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} = {value!r}: expected true or false")
        return value
    if isinstance(kind, type) and issubclass(kind, StrEnum):
        allowed = {"choices": tuple(member.value for member in kind)}
        if not isinstance(value, str):
            raise ConfigError(f"{where} = {value!r}: expected a string ({allowed_text(allowed)})")
        if value not in allowed["choices"]:
            raise ConfigError(f"{where} = {value!r}: allowed values are {allowed_text(allowed)}")
        return kind(value)
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} = {value!r}: expected a string ({allowed_text(meta)})")
        if _choices(meta) and value not in _choices(meta):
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
    if not isinstance(value, int | float):
        return value
    lo, hi = _bound(meta, "minimum"), _bound(meta, "maximum")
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


@cache
def _hints(cls: Any) -> dict[str, Any]:
    return get_type_hints(cls)


def field_metadata(cls: type, field_name: str) -> dict[str, object]:
    """The spec metadata of ``cls.field_name``, with ``choices`` filled in from an enum type."""
    field = {f.name: f for f in dataclasses.fields(cls)}[field_name]
    meta = dict(field.metadata)
    kind, _ = _element_kind(_hints(cls)[field_name])
    if isinstance(kind, type) and issubclass(kind, StrEnum):
        meta["choices"] = tuple(member.value for member in kind)
    return meta


def check_value(cls: type, field_name: str, value: object, source: str, prefix: str = "") -> object:
    """Validate (and normalize) one value for ``cls.field_name``; raise ConfigError if invalid."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    field = fields[field_name]
    kind, is_seq = _element_kind(_hints(cls)[field_name])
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


def _is_parameter(field: dataclasses.Field[Any]) -> bool:
    return not field.metadata.get("not_a_parameter", False)


def _nested(field: dataclasses.Field[Any]) -> str | None:
    prefix = field.metadata.get("nested")
    return prefix if isinstance(prefix, str) else None


def from_params(cls: type[T], flat: Mapping[str, object], prefix: str, source: str = "parameters") -> T:
    """Build dataclass ``cls`` (and its nested sections) from flat dotted parameters under ``prefix``.

    Parameters absent from ``flat`` keep their defaults; names under ``prefix`` that ``cls`` does
    not know are not checked here (see :func:`check_known`).
    """
    values: dict[str, object] = {}
    hints = _hints(cast(Any, cls))
    for field in dataclasses.fields(cls):  # type: ignore[arg-type]
        if not _is_parameter(field):
            continue
        nested = _nested(field)
        if nested is not None:
            values[field.name] = from_params(hints[field.name], flat, prefix + nested, source)
            continue
        key = prefix + field.name
        if key in flat:
            values[field.name] = check_value(cls, field.name, flat[key], source, prefix)
    return cls(**values)


def _plain(value: object) -> object:
    if isinstance(value, StrEnum):
        return value.value
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


def to_params(obj: DataclassInstance, prefix: str) -> dict[str, object]:
    """Flatten a parameter dataclass (and its sections) into dotted ROS parameter names and plain values."""
    out: dict[str, object] = {}
    for field in dataclasses.fields(obj):
        if not _is_parameter(field):
            continue
        value = getattr(obj, field.name)
        nested = _nested(field)
        if nested is not None:
            out.update(to_params(value, prefix + nested))
        else:
            out[prefix + field.name] = _plain(value)
    return out


def field_specs(cls: type, prefix: str) -> FieldSpecs:
    """``{dotted name: (default, metadata)}`` for every field (sections flattened): what a node declares."""
    out: FieldSpecs = {}
    default_obj = cls()
    hints = _hints(cls)
    for field in dataclasses.fields(cls):
        if not _is_parameter(field):
            continue
        nested = _nested(field)
        if nested is not None:
            out.update(field_specs(hints[field.name], prefix + nested))
            continue
        out[prefix + field.name] = (_plain(getattr(default_obj, field.name)), field_metadata(cls, field.name))
    return out


Sections = Mapping[str, type]
"""A parameter-schema table: dotted prefix (``'vehicle.'``, ``''`` for top-level names) → config dataclass."""


def sections_specs(sections: Sections) -> FieldSpecs:
    """The field specs of every section of a schema table."""
    out: FieldSpecs = {}
    for prefix, cls in sections.items():
        out.update(field_specs(cls, prefix))
    return out


def check_known(flat: Iterable[str], known: Iterable[str], source: str) -> None:
    """Refuse names that the schema does not define, naming the source, the key and the close matches."""
    known_set = set(known)
    unknown = sorted(name for name in flat if name not in known_set)
    if not unknown:
        return
    name = unknown[0]
    close = difflib.get_close_matches(name, sorted(known_set), n=3, cutoff=0.6)
    section_prefix = name.rsplit(".", 1)[0] + "." if "." in name else ""
    siblings = sorted(k for k in known_set if k.startswith(section_prefix) and "." not in k[len(section_prefix):])
    hint = f"did you mean {', '.join(repr(c) for c in close)}? " if close else ""
    listing = siblings if siblings else sorted(known_set)
    more = f" (and {len(unknown) - 1} more unknown)" if len(unknown) > 1 else ""
    raise ConfigError(f"{source}: unknown parameter '{name}'{more}; {hint}allowed names"
                      f"{' in ' + repr(section_prefix) if siblings else ''}: {', '.join(listing)}")


def flatten(tree: Mapping[str, object], prefix: str = "") -> dict[str, object]:
    """Flatten nested maps into dotted names, as ROS 2 does for params files."""
    out: dict[str, object] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def nest(flat: Mapping[str, object]) -> dict[str, object]:
    """Dotted names back into nested maps (the inverse of :func:`flatten`)."""
    tree: dict[str, Any] = {}  # nested maps of any depth
    for name, value in flat.items():
        node = tree
        *parents, leaf = name.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return tree


def load_params_file(path: str | Path) -> dict[str, object]:
    """Read a ROS 2 params file into flat dotted names (its one ``/**`` section; see :func:`params_from_document`)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"params file {path} does not exist")
    try:
        document = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise ConfigError(f"params file {path} is not valid YAML: {err}") from err
    return params_from_document(document, str(path))


def params_from_document(document: object, source: str) -> dict[str, object]:
    """The flat parameters of an already parsed params-file document: its ``/**: ros__parameters:`` section.

    Any other section is refused, never skipped: in ROS a node-named section (``ea_controller:``) applies
    to that node only, but a flight has one configuration, shared by every node and by the core backend
    (bit-identical to the graph), so a parameter cannot differ between nodes.
    """
    if not isinstance(document, Mapping):
        raise ConfigError(f"params file {source}: top level must be a map of node names")
    others = [str(node) for node in document if node != WILDCARD_NODE]
    if others:
        raise ConfigError(f"params file {source}: section '{others[0]}' is not allowed, only '{WILDCARD_NODE}': one "
                          "flight configuration is shared by every node and by the core backend, so no parameter "
                          "may apply to one node only")
    if WILDCARD_NODE not in document:
        return {}
    body = document[WILDCARD_NODE]
    if not isinstance(body, Mapping) or "ros__parameters" not in body:
        raise ConfigError(f"params file {source}: section '{WILDCARD_NODE}' lacks 'ros__parameters'")
    extra = [str(key) for key in body if key != "ros__parameters"]
    if extra:
        raise ConfigError(f"params file {source}: section '{WILDCARD_NODE}' has '{extra[0]}'; only "
                          "'ros__parameters' is allowed there")
    parameters = body["ros__parameters"]
    if parameters is None:
        return {}
    if not isinstance(parameters, Mapping):
        raise ConfigError(f"params file {source}: '{WILDCARD_NODE}: ros__parameters' must be a map of parameters, "
                          f"not {parameters!r}")
    return flatten(parameters)


def coerce_to_specs(flat: Mapping[str, object], specs: FieldSpecs) -> dict[str, object]:
    """Values as rclpy accepts them for the declared types: 5 → 5.0 for a float parameter, tuples as lists."""
    out: dict[str, object] = {}
    for name, value in flat.items():
        default = specs[name][0] if name in specs else None
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        elif (isinstance(default, list) and default and isinstance(default[0], float)
              and isinstance(value, list | tuple)):
            value = [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
        else:
            value = _plain(value)
        out[name] = value
    return out
