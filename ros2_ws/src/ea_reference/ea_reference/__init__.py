"""ea_reference: flat-output references (tilted lemniscate, hover, lateral velocity step) for the stack.

ROS-free: the trajectories (:mod:`ea_reference.trajectories`), differential flatness
(:mod:`ea_reference.flatness`) and the configured generator (:mod:`ea_reference.reference`) are plain
functions and frozen dataclasses over numpy; the ROS node wraps them.
"""

from ea_reference.config import ReferenceConfig
from ea_reference.reference import (
    FlatOutputs,
    Reference,
    ReferenceSamples,
    make_reference,
    reference_summary,
    resolved_period,
)
from ea_reference.trajectories import (
    lemniscate_arc_length,
    lemniscate_max_speed,
    lemniscate_mean_speed,
    lemniscate_period_for_speed,
)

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
