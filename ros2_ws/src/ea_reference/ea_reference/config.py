"""Typed, validated parameters of the reference generator (section ``reference`` of config/*.yaml).

Build it from a flat ROS parameter dictionary with
``ea_model.config.from_params(ReferenceConfig, flat, "reference.")``. Every field is also
validated on direct construction (``ReferenceConfig(period_s=-1)`` raises
:class:`ea_model.config.ConfigError` naming ``reference.period_s``), and the cross-field rules
that a single range cannot express are checked in ``__post_init__``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from enum import StrEnum

from ea_model.config import ConfigError, Sections, check_value, spec


class ReferenceKind(StrEnum):
    """Reference trajectory: tilted lemniscate, hover at the center, or the lateral velocity step."""

    LEMNISCATE = "lemniscate"
    HOVER = "hover"
    LATERAL_STEP = "lateral_step"


class ReferenceStart(StrEnum):
    """How a lemniscate starts: in motion on the curve, or at rest with a time-scaling ramp."""

    ON_REFERENCE = "on_reference"
    FROM_HOVER = "from_hover"


class YawMode(StrEnum):
    """Lemniscate heading: tangent to the horizontal path, or zero."""

    TANGENT = "tangent"
    ZERO = "zero"


class ReferenceConstruction(StrEnum):
    """How the reference attitude and rates follow from the flat outputs: exact differential flatness, or the
    public code's f_Trajectory.m (roll/pitch split of the yaw-frame acceleration, numerical rates)."""

    FLATNESS = "flatness"
    PAPER_CODE = "paper_code"


PREFIX = "reference."

_SOURCE = "ReferenceConfig"


@dataclass(frozen=True)
class ReferenceConfig:
    """What reference to fly (paper sections "Baseline Analysis" and "Awareness Analysis").

    Defaults mirror ``config/paper_text.yaml``. ``step_rise_s`` and ``yaw_mode`` are additions of
    this package (not in the paper): the paper's lateral velocity *step* is smoothed over
    ``step_rise_s`` so that its acceleration is not a Dirac, and ``yaw_mode`` picks the heading.
    ``construction`` and ``gradient_step_s`` choose how attitude and rates follow from the flat
    outputs: exact flatness (default), or the public code's f_Trajectory.m (:mod:`ea_reference.paper_code`).
    """

    kind: ReferenceKind = spec(
        ReferenceKind.LEMNISCATE,
        "reference kind: tilted lemniscate (Baseline Analysis), hover at the center, or the lateral "
        "velocity step of the Awareness Analysis",
    )
    period_s: float = spec(
        20.0, "lemniscate period T [s] (ignored if mean_speed_mps > 0)", minimum=0.0, exclusive_minimum=True
    )
    mean_speed_mps: float = spec(
        0.0, "lemniscate mean speed v_xi = arc length / T [m/s]; > 0 overrides period_s", minimum=0.0
    )
    amplitude: tuple[float, ...] = spec(
        (5.0, 2.5, 2.5),
        "lemniscate amplitudes (a_x, a_y, a_z) [m]: x = a_x sin wt, y = a_y sin 2wt, z = a_z sin wt",
        minimum=0.0,
        length=3,
    )
    center: tuple[float, ...] = spec(
        (0.0, 0.0, 0.0), "center of the lemniscate, hover point and step start (ENU world) [m]", length=3
    )
    start: ReferenceStart = spec(
        ReferenceStart.ON_REFERENCE,
        "lemniscate start: on_reference (in motion on the curve at t=0) or from_hover (at rest at t=0, "
        "C^4 time-scaling ramp; the curve is then delayed by ramp_duration_s / 2)",
    )
    ramp_duration_s: float = spec(
        5.0, "from_hover: length of the time-scaling ramp [s]", minimum=0.0, exclusive_minimum=True
    )
    yaw_mode: YawMode = spec(
        YawMode.TANGENT,
        "lemniscate heading: tangent to the horizontal path (continuous) or zero",
    )
    construction: ReferenceConstruction = spec(
        ReferenceConstruction.FLATNESS,
        "attitude and rates of the reference: flatness (exact, R from the thrust direction and the yaw, rates "
        "and angular acceleration in closed form) or paper_code (the public code's f_Trajectory.m: roll/pitch "
        "from the yaw-frame acceleration, not ZYX-exact; Euler rates by numerical differences; reproduces the "
        "code, not a recommended reference)",
    )
    gradient_step_s: float = spec(
        0.001,
        "paper_code construction: spacing h of f_Trajectory.m's numerical gradient [s] (central differences, "
        "one-sided at t = 0; the code differentiates on its solution grid, h = dt = 0.001 s); unused by flatness",
        minimum=0.0, exclusive_minimum=True,
    )
    step_velocity_mps: float = spec(5.0, "lateral_step: commanded v_ref,y [m/s] (sign = direction)")
    step_start_s: float = spec(2.0, "lateral_step: time of the rising edge (mid-rise) [s]", minimum=0.0)
    step_duration_s: float = spec(
        2.0, "lateral_step: time from rising to falling edge (mid-rise) [s]", minimum=0.0,
        exclusive_minimum=True,
    )
    step_rise_s: float = spec(
        0.5,
        "lateral_step: rise time of the C^4 smoothstep that replaces each velocity edge [s]",
        minimum=0.0,
        exclusive_minimum=True,
    )

    @property
    def amplitude_xyz(self) -> tuple[float, float, float]:
        """``amplitude`` as the 3-tuple (a_x, a_y, a_z) [m] (its length is checked)."""
        return (self.amplitude[0], self.amplitude[1], self.amplitude[2])

    @property
    def center_xyz(self) -> tuple[float, float, float]:
        """``center`` as the 3-tuple (x, y, z) [m] (its length is checked)."""
        return (self.center[0], self.center[1], self.center[2])

    def __post_init__(self) -> None:
        # Per-field ranges (also when constructed directly, not only through from_params).
        for field in dataclasses.fields(self):
            value = check_value(type(self), field.name, getattr(self, field.name), _SOURCE, PREFIX)
            object.__setattr__(self, field.name, value)
        # Cross-field rules.
        ax, ay, az = self.amplitude
        if self.kind == ReferenceKind.LEMNISCATE:
            if self.mean_speed_mps > 0.0 and ax == ay == az == 0.0:
                raise ConfigError(
                    f"{_SOURCE}: parameter '{PREFIX}mean_speed_mps' = {self.mean_speed_mps} needs a "
                    f"non-zero '{PREFIX}amplitude' (the path has no length)"
                )
            if self.yaw_mode == YawMode.TANGENT and (ax == 0.0 or ay == 0.0):
                raise ConfigError(
                    f"{_SOURCE}: parameter '{PREFIX}amplitude' = {list(self.amplitude)}: a tangent yaw "
                    f"needs a_x > 0 and a_y > 0 (else the horizontal tangent vanishes or flips); "
                    f"set '{PREFIX}yaw_mode' to 'zero'"
                )
        if self.kind == ReferenceKind.LATERAL_STEP:
            if self.step_rise_s > self.step_duration_s:
                raise ConfigError(
                    f"{_SOURCE}: parameter '{PREFIX}step_rise_s' = {self.step_rise_s} exceeds "
                    f"'{PREFIX}step_duration_s' = {self.step_duration_s}: the step would never reach "
                    f"its velocity"
                )
            if self.step_start_s < 0.5 * self.step_rise_s:
                raise ConfigError(
                    f"{_SOURCE}: parameter '{PREFIX}step_start_s' = {self.step_start_s} is below "
                    f"step_rise_s / 2 = {0.5 * self.step_rise_s}: the vehicle would not start in hover"
                )


SECTIONS: Sections = {"reference.": ReferenceConfig}
"""The schema section of the reference generator."""
