"""Headline numbers of a configured reference (kind, period, mean and max speed, arc length), for reports and scores.

Closed form but for the lemniscate's arc length (:func:`ea_reference.trajectories.lemniscate_arc_length`).
Light on purpose: it imports neither the generator (:mod:`ea_reference.reference`, which pulls ea_model's
compiled kernels) nor scipy for the presets' amplitudes, so a process that only reads a stored
configuration (scoring a recording) summarizes its reference without them.
"""

from __future__ import annotations

from typing import TypedDict

from ea_reference.config import ReferenceConfig, ReferenceKind
from ea_reference.trajectories import lemniscate_arc_length, lemniscate_max_speed, lemniscate_period_for_speed


class ReferenceSummary(TypedDict):
    """What :func:`reference_summary` returns."""

    kind: str  # a ReferenceKind value
    period_s: float | None  # lemniscate period T [s]; None for the other kinds
    mean_speed_mps: float
    max_speed_mps: float
    arc_length_m: float


def resolved_period(config: ReferenceConfig) -> float | None:
    """Lemniscate period [s]: from mean_speed_mps if > 0, else period_s; None for other kinds."""
    if config.kind != ReferenceKind.LEMNISCATE:
        return None
    if config.mean_speed_mps > 0.0:
        return lemniscate_period_for_speed(config.mean_speed_mps, config.amplitude_xyz)
    return config.period_s


def reference_summary(config: ReferenceConfig) -> ReferenceSummary:
    """Headline numbers of a reference for reports.

    Keys: kind, period_s (None unless lemniscate), mean_speed_mps, max_speed_mps, arc_length_m
    (one lemniscate cycle; for lateral_step the commanded displacement). For lateral_step the mean
    speed is the one held during the step (= |step_velocity_mps|); hover gives zeros. The speeds of a
    from_hover lemniscate are those after its ramp (the ramp only slows it down).
    """
    if config.kind == ReferenceKind.HOVER:
        return {"kind": "hover", "period_s": None, "mean_speed_mps": 0.0, "max_speed_mps": 0.0,
                "arc_length_m": 0.0}
    if config.kind == ReferenceKind.LATERAL_STEP:
        speed = abs(config.step_velocity_mps)
        return {"kind": "lateral_step", "period_s": None, "mean_speed_mps": speed, "max_speed_mps": speed,
                "arc_length_m": speed * config.step_duration_s}
    period = resolved_period(config)
    assert period is not None
    length = lemniscate_arc_length(config.amplitude_xyz)
    return {
        "kind": "lemniscate",
        "period_s": period,
        "mean_speed_mps": length / period,
        "max_speed_mps": lemniscate_max_speed(period, config.amplitude_xyz),
        "arc_length_m": length,
    }


__all__ = ["ReferenceSummary", "reference_summary", "resolved_period"]
