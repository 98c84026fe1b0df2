"""ea_reference: flat-output references (tilted lemniscate, hover, lateral velocity step) for the stack.

ROS-free: the trajectories (:mod:`ea_reference.trajectories`), differential flatness
(:mod:`ea_reference.flatness`) and the configured generator (:mod:`ea_reference.reference`) are plain
functions and frozen dataclasses over numpy; the ROS node wraps them.

The names below are imported on first use (PEP 562 ``__getattr__``): the generator pulls ea_model's
compiled rotation kernels (numba), which the parameter schema (:mod:`ea_reference.config`, imported
through this package by every configuration reader) and the reference summary do not need.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from ea_reference.config import ReferenceConfig

if TYPE_CHECKING:
    from ea_reference.reference import FlatOutputs, Reference, ReferenceSamples, make_reference
    from ea_reference.summary import reference_summary, resolved_period
    from ea_reference.trajectories import (
        lemniscate_arc_length,
        lemniscate_max_speed,
        lemniscate_mean_speed,
        lemniscate_period_for_speed,
    )

#: The module of each lazily imported name.
_LAZY = {
    "FlatOutputs": "ea_reference.reference",
    "Reference": "ea_reference.reference",
    "ReferenceSamples": "ea_reference.reference",
    "make_reference": "ea_reference.reference",
    "reference_summary": "ea_reference.summary",
    "resolved_period": "ea_reference.summary",
    "lemniscate_arc_length": "ea_reference.trajectories",
    "lemniscate_max_speed": "ea_reference.trajectories",
    "lemniscate_mean_speed": "ea_reference.trajectories",
    "lemniscate_period_for_speed": "ea_reference.trajectories",
}


def __getattr__(name: str) -> object:
    """A name of :data:`_LAZY`, imported from its module on first use (then cached in the package)."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'ea_reference' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


__all__ = [
    "FlatOutputs",
    "Reference",
    "ReferenceConfig",
    "ReferenceSamples",
    "lemniscate_arc_length",
    "lemniscate_max_speed",
    "lemniscate_mean_speed",
    "lemniscate_period_for_speed",
    "make_reference",
    "reference_summary",
    "resolved_period",
]
