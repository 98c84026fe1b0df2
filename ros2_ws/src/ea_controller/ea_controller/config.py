"""Controller parameters (section ``controller`` of config/*.yaml) as typed, validated dataclasses.

``controller.mode`` (baseline | ea) is the only parameter that may change in flight
(``read_only=False``); the node applies a change at the next control step. Everything else is
fixed for a run.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ea_model.config import ConfigError, field_specs, from_params, spec

PREFIX = "controller."
LQR_PREFIX = "controller.lqr."
FLATNESS_PREFIX = "controller.flatness."

MODES = ("baseline", "ea")
VIRTUAL_INPUTS = ("lqr", "flatness")


@dataclass(frozen=True)
class LqrConfig:
    """Bryson weights of the LQR virtual input: Q = diag(1/tolerance^2), R = diag(1/budget^2)."""

    position_tolerance: float = spec(
        0.75, "acceptable position error [m] (Q = 1/tol^2)", minimum=0.0, exclusive_minimum=True
    )
    velocity_tolerance: float = spec(
        0.75, "acceptable body-velocity error [m/s]", minimum=0.0, exclusive_minimum=True
    )
    angle_tolerance: float = spec(
        0.05, "acceptable Euler-angle error [rad]", minimum=0.0, exclusive_minimum=True
    )
    rate_tolerance: float = spec(
        0.05, "acceptable body-rate error [rad/s]", minimum=0.0, exclusive_minimum=True
    )
    linear_acceleration_budget: float = spec(
        25.0, "acceptable linear virtual acceleration [m/s^2] (R = 1/budget^2)",
        minimum=0.0, exclusive_minimum=True,
    )
    angular_acceleration_budget: tuple[float, ...] = spec(
        (10.0, 10.0, 150.0), "acceptable angular virtual acceleration per body axis [rad/s^2]",
        minimum=0.0, exclusive_minimum=True, length=3,
    )


@dataclass(frozen=True)
class FlatnessConfig:
    """Gains of the flatness (output-tracking) virtual input, per axis (eq:error_dot_y).

    Defaults, tuned on the linearized cascade x -> tilt -> angular acceleration with the 5 ms
    actuator lag: K_p = K_v = 3 (position alone: omega_n = 1.73 rad/s, zeta = 0.87), roll/pitch
    K_R = 200, K_omega = 25 (omega_n = 14.1 rad/s, zeta = 0.88; 8x the position bandwidth). The whole
    5th-order lateral chain then has real poles -2.4, -2.8, -6.6, -16, -172 rad/s, and zeta >= 0.76
    for a control effectiveness off by +-30 % or a lag up to 10 ms. (K_p = K_v = 4 with
    K_R = 150, K_omega = 25 leaves a zeta = 0.52 pair at 4.9 rad/s and a slow pole at -1.37.) Yaw is
    decoupled from translation and has little authority (about 2.8 rad/s^2 at hover through the
    rotor drag torques), so it is kept slow enough not to saturate the rotors: K_R = 25, K_omega = 10
    (omega_n = 5 rad/s, zeta = 1).

    An infeasible reference (e.g. a velocity step faster than the thrust can follow) would otherwise
    demand a thrust vector beyond the rotors and leave no torque to steer it: ``max_thrust_fraction``
    caps |f_des| with altitude first, as multicopter position controllers do.
    """

    position_gain: tuple[float, ...] = spec(
        (3.0, 3.0, 3.0), "K_p on the world position error [1/s^2]", minimum=0.0, length=3
    )
    velocity_gain: tuple[float, ...] = spec(
        (3.0, 3.0, 3.0), "K_v on the world velocity error [1/s]", minimum=0.0, length=3
    )
    attitude_gain: tuple[float, ...] = spec(
        (200.0, 200.0, 25.0), "K_R on the SO(3) attitude error, body axes [1/s^2]", minimum=0.0, length=3
    )
    rate_gain: tuple[float, ...] = spec(
        (25.0, 25.0, 10.0), "K_omega on the body-rate error [1/s]", minimum=0.0, length=3
    )
    max_thrust_fraction: float = spec(
        0.9,
        "cap on the demanded collective thrust |f_des| as a fraction of the rotors' total 4 k_T Omega_max^2; "
        "above it the vertical part is kept and the horizontal part shortened (the rest is torque headroom)",
        minimum=0.0, maximum=1.0, exclusive_minimum=True,
    )


@dataclass(frozen=True)
class ControllerConfig:
    """Which controller runs: nominal INDI or EA-INDI (eq:u_EA), and which virtual input."""

    mode: str = spec(
        "baseline", "baseline = nominal INDI, ea = estimation-aware INDI (eq:u_EA); settable in flight",
        choices=MODES, read_only=False,
    )
    virtual_input: str = spec(
        "flatness", "virtual-input law: lqr (public code) or flatness (paper text)", choices=VIRTUAL_INPUTS
    )
    lqr: LqrConfig = dataclasses.field(default_factory=LqrConfig, metadata={"nested": LQR_PREFIX})
    flatness: FlatnessConfig = dataclasses.field(
        default_factory=FlatnessConfig, metadata={"nested": FLATNESS_PREFIX}
    )


def _scalar_fields(cls: type) -> set[str]:
    return {f.name for f in dataclasses.fields(cls) if "nested" not in f.metadata}


def controller_parameter_names() -> set[str]:
    """Every dotted parameter name of the ``controller`` section."""
    names = {PREFIX + n for n in _scalar_fields(ControllerConfig)}
    names |= {LQR_PREFIX + n for n in _scalar_fields(LqrConfig)}
    names |= {FLATNESS_PREFIX + n for n in _scalar_fields(FlatnessConfig)}
    return names


def controller_field_specs() -> dict[str, tuple[Any, Mapping[str, Any]]]:
    """``{dotted name: (default, metadata)}`` of every controller parameter, for declaring them."""
    out = {
        name: value
        for name, value in field_specs(ControllerConfig, PREFIX).items()
        if name[len(PREFIX):] in _scalar_fields(ControllerConfig)
    }
    out.update(field_specs(LqrConfig, LQR_PREFIX))
    out.update(field_specs(FlatnessConfig, FLATNESS_PREFIX))
    return out


def controller_config_from_params(flat: Mapping[str, Any], source: str = "parameters") -> ControllerConfig:
    """Build the controller configuration from flat dotted parameters; unknown names are errors."""
    known = controller_parameter_names()
    unknown = sorted(k for k in flat if k.startswith(PREFIX) and k not in known)
    if unknown:
        raise ConfigError(
            f"{source}: unknown controller parameter(s) {', '.join(repr(k) for k in unknown)}; "
            f"known: {', '.join(sorted(known))}"
        )
    top = from_params(ControllerConfig, {k: v for k, v in flat.items() if k in known}, PREFIX, source)
    return dataclasses.replace(
        top,
        lqr=from_params(LqrConfig, flat, LQR_PREFIX, source),
        flatness=from_params(FlatnessConfig, flat, FLATNESS_PREFIX, source),
    )
