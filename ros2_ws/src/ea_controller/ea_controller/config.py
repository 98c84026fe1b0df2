"""Controller parameters (schema section ``controller.``) as typed, validated dataclasses.

``controller.mode`` (baseline | ea) is the only parameter that may change in flight
(``read_only=False``); the node applies a change at the next control step. Everything else is
fixed for a run.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from functools import cached_property
from typing import Protocol

import numpy as np
from ea_model.config import Sections, section, spec
from ea_model.params import VehicleParams
from ea_model.timing import ControlLoop


class Mode(StrEnum):
    """Controller mode: nominal INDI or estimation-aware INDI (eq:u_EA)."""

    BASELINE = "baseline"
    EA = "ea"


class VirtualInputLaw(StrEnum):
    """Law for the virtual input ν: the public code's LQR or the text's flatness cascade."""

    LQR = "lqr"
    FLATNESS = "flatness"


class XdotSource(StrEnum):
    """Where INDI's state derivative ẋ̂ = (v̇^B, ω̇^B) comes from: the model at u_{k-1}, the derivative of the
    estimate, or the IMU (accelerometer and differentiated gyro, low-pass filtered with the actuator state)."""

    MODEL = "model"
    OBSERVER = "observer"
    SENSOR = "sensor"


class ControlLaw(StrEnum):
    """The control law: INDI (the paper's, eq:u_EA) or the geometric SE(3) tracking controller of Lee, Leok &
    McClamroch 2010 (the GC row of t:paradigms), on the same reference, mixer and saturation."""

    INDI = "indi"
    GEOMETRIC = "geometric"


class Awareness(StrEnum):
    """What ``controller.mode = ea`` turns on (section "Estimation-Aware Control Synthesis"): additive = the
    paper's Δ(η) = (I - Σ̄) ẋ̂ (eq:EA_act; for the geometric law added to the force and moment feed-forward);
    parametric = the gains backed off by the uncertainty, K(η) (section "Parametric Awareness")."""

    ADDITIVE = "additive"
    PARAMETRIC = "parametric"


MODE_PARAMETER = "controller.mode"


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


class CascadeGains(Protocol):
    """The gains a cascade law (flatness, geometric) packs for its kernel, in one layout (control_kernels.G_*)."""

    @property
    def position_gain(self) -> tuple[float, ...]: ...
    @property
    def velocity_gain(self) -> tuple[float, ...]: ...
    @property
    def attitude_gain(self) -> tuple[float, ...]: ...
    @property
    def rate_gain(self) -> tuple[float, ...]: ...
    @property
    def max_thrust_fraction(self) -> float: ...


def packed_cascade_gains(gains: CascadeGains) -> np.ndarray:
    """K_p, K_v, K_R, K_Ω (3 each), max_thrust_fraction as one read-only vector."""
    out = np.array([*gains.position_gain, *gains.velocity_gain, *gains.attitude_gain, *gains.rate_gain,
                    gains.max_thrust_fraction], dtype=float)
    out.setflags(write=False)
    return out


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

    @cached_property
    def packed(self) -> np.ndarray:
        """The gains as the kernels read them: K_p, K_v, K_R, K_omega (3 each), max_thrust_fraction."""
        return packed_cascade_gains(self)


@dataclass(frozen=True)
class ParametricConfig:
    """Parametric awareness K(η) (controller.awareness = parametric): the translational gains scaled by
    s(η) = max(minimum_scale, 1 / (1 + η / reference_std)), η = sqrt(tr Σ_vv / 3) the RMS std of the body-velocity
    estimate (from the twist covariance). Monotone: s = 1 (no change) as Σ -> 0, s decreases as η grows."""

    reference_std: float = spec(
        0.1, "η at which the gains are halved [m/s] (η = RMS std of the body-velocity estimate)", minimum=0.0,
        exclusive_minimum=True)
    minimum_scale: float = spec(
        0.25, "floor of the gain scale s(η) (the loop must stay stable at any uncertainty)", minimum=0.0,
        maximum=1.0, exclusive_minimum=True)


@dataclass(frozen=True)
class GeometricConfig:
    """Gains of the geometric SE(3) tracking controller (Lee, Leok & McClamroch 2010; controller.law = geometric):
    f = A · R e_3 with A = m(-K_p e_x - K_v e_v + g e_3 + a_d), M = J(-K_R e_R - K_Ω e_Ω) + Ω × JΩ
    - J(Ω^ Rᵀ R_d Ω_d - Rᵀ R_d Ω̇_d): Lee's k_x = m diag(K_p), k_v = m diag(K_v), k_R = J diag(K_R),
    k_Ω = J diag(K_Ω) (J is diagonal, so the per-axis gains are Lee's gain matrices).

    Defaults = the flatness law's (:class:`FlatnessConfig`), so that GC and INDI fly at the same bandwidth:
    on the error dynamics Lee's law imposes (ë_x = -K_p e_x - K_v e_v once R = R_d; ė_Ω = -K_R e_R - K_Ω e_Ω
    near e_R = 0) K_p = K_v = 3 gives ω_n = 1.73 rad/s, ζ = 0.87; roll/pitch K_R = 200, K_Ω = 25 give
    ω_n = 14.1 rad/s, ζ = 0.88, 8x the position bandwidth (Lee et al.'s position-controlled flight mode is
    exponentially stable for k_R, k_Ω large against k_x, k_v) and 14x below the 5 ms actuator lag; yaw K_R = 25,
    K_Ω = 10 (ω_n = 5 rad/s, ζ = 1) stays within the little yaw authority of the rotor drag torques.
    ``max_thrust_fraction`` caps |A| altitude first, as the flatness law does (not in Lee's law; inside the
    cap the law is Lee's exactly)."""

    position_gain: tuple[float, ...] = spec(
        (3.0, 3.0, 3.0), "K_p on the world position error, per axis [1/s^2] (k_x = m K_p)", minimum=0.0, length=3)
    velocity_gain: tuple[float, ...] = spec(
        (3.0, 3.0, 3.0), "K_v on the world velocity error, per axis [1/s] (k_v = m K_v)", minimum=0.0, length=3)
    attitude_gain: tuple[float, ...] = spec(
        (200.0, 200.0, 25.0), "K_R on the SO(3) attitude error e_R, body axes [1/s^2] (k_R = J K_R)", minimum=0.0,
        length=3)
    rate_gain: tuple[float, ...] = spec(
        (25.0, 25.0, 10.0), "K_Ω on the body-rate error e_Ω, body axes [1/s] (k_Ω = J K_Ω)", minimum=0.0,
        length=3)
    max_thrust_fraction: float = spec(
        0.9,
        "cap on |A| (the demanded thrust vector) as a fraction of the rotors' total 4 k_T Omega_max^2, altitude "
        "first, as controller.flatness.max_thrust_fraction (not in Lee's law; the rest is torque headroom)",
        minimum=0.0, maximum=1.0, exclusive_minimum=True,
    )

    @cached_property
    def packed(self) -> np.ndarray:
        """The gains as the kernels read them: K_p, K_v, K_R, K_Ω (3 each), max_thrust_fraction."""
        return packed_cascade_gains(self)


@dataclass(frozen=True)
class ControllerModelConfig:
    """The controller's model of the vehicle, as scale factors on the true parameters (model mismatch).

    The controller (and only it) uses the scaled parameters; the plant and the estimator keep the
    true ones. 1.0 everywhere: the controller's model is exact.
    """

    mass_scale: float = spec(1.0, "factor on vehicle.mass in the controller's model", minimum=0.0,
                             exclusive_minimum=True)
    inertia_scale: float = spec(1.0, "factor on vehicle.inertia in the controller's model", minimum=0.0,
                                exclusive_minimum=True)
    drag_scale: float = spec(
        1.0, "factor on vehicle.drag_area_xy and drag_area_z (translational drag and rotational damping) in the "
             "controller's model", minimum=0.0, exclusive_minimum=True)
    thrust_constant_scale: float = spec(
        1.0, "factor on vehicle.thrust_constant (hence the rotor limits) in the controller's model", minimum=0.0,
        exclusive_minimum=True)

    def apply(self, params: VehicleParams) -> VehicleParams:
        """The controller's model of a vehicle with the true ``params``."""
        return params.scaled(mass=self.mass_scale, inertia=self.inertia_scale, drag=self.drag_scale,
                             thrust_constant=self.thrust_constant_scale)


@dataclass(frozen=True)
class ControllerConfig(ControlLoop):
    """Which controller runs: nominal INDI or EA-INDI (eq:u_EA), and which virtual input."""

    mode: Mode = spec(
        Mode.BASELINE, "baseline = nominal INDI, ea = estimation-aware INDI (eq:u_EA); settable in flight",
        read_only=False,
    )
    virtual_input: VirtualInputLaw = spec(
        VirtualInputLaw.FLATNESS, "virtual-input law: lqr (public code) or flatness (paper text)"
    )
    xdot_source: XdotSource = spec(
        XdotSource.MODEL,
        "INDI's state derivative: model = f(x̂_k, u_{k-1}) (the public code; then INDI equals NDI), observer = "
        "the backward difference of consecutive estimates, sensor = accelerometer (gravity and ω × v restored) "
        "and differentiated gyro through a 2nd-order Butterworth low-pass, the actuator state through the same "
        "filter",
    )
    sensor_filter_cutoff_hz: float = spec(
        30.0, "xdot_source = sensor: cut-off of the 2nd-order Butterworth low-pass on the IMU signals and the "
              "actuator state [Hz] (group delay at low frequency √2 / (2π f_c): 7.5 ms at 30 Hz)",
        minimum=0.0, exclusive_minimum=True)
    law: ControlLaw = spec(
        ControlLaw.INDI, "control law: indi (the paper's INDI, eq:u_EA) or geometric (SE(3) tracking, Lee, Leok & "
                         "McClamroch 2010), same reference, mixer and saturation")
    awareness: Awareness = spec(
        Awareness.ADDITIVE, "what mode = ea turns on: additive (the paper's Δ(η) = (I - Σ̄) ẋ̂, eq:EA_act) or "
                            "parametric (translational gains backed off by the uncertainty, controller.parametric.*)")
    parametric: ParametricConfig = section(ParametricConfig, "parametric.")
    geometric: GeometricConfig = section(GeometricConfig, "geometric.")
    lqr: LqrConfig = section(LqrConfig, "lqr.")
    flatness: FlatnessConfig = section(FlatnessConfig, "flatness.")
    model: ControllerModelConfig = section(ControllerModelConfig, "model.")


SECTIONS: Sections = {"controller.": ControllerConfig}
"""The schema section of the controller."""
