"""Estimator parameters (schema section ``estimator.``)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from ea_model.config import ConfigError, Sections, section, spec


class CovariancePropagation(StrEnum):
    """EKF covariance prediction: the discrete transition Φ = exp(FΔt), or the public code's P = F P Fᵀ + Q
    with the continuous Jacobian F (reproduces the code; not a recommended filter)."""

    DISCRETE = "discrete"
    CONTINUOUS_JACOBIAN = "continuous_jacobian"


class AttitudeResidual(StrEnum):
    """The EKF's attitude innovation: the wrap-free rotation vector log(q̂* q_meas), or that plus the 2π the
    public code's unwrapped Euler yaw difference carries across ±π (S_Solve.m 34: the code's quirk, not a
    recommendation)."""

    ROTATION_VECTOR = "rotation_vector"
    PAPER_CODE_UNWRAPPED_YAW = "paper_code_unwrapped_yaw"


class EstimatorKind(StrEnum):
    """Which filter estimates the state (the paper's filtering-agnostic claim: any filter with a covariance).

    ekf = the error-state EKF (ea_estimator.ekf); ukf = the scaled unscented filter on the same error coordinates
    and models (ea_estimator.ukf); iekf = the right-invariant EKF on SE_2(3) driven by the IMU (ea_estimator.iekf).
    All publish the same /odom (pose and the 6x6 twist covariance of (v^B, omega^B), same frames)."""

    EKF = "ekf"
    UKF = "ukf"
    IEKF = "iekf"


@dataclass(frozen=True)
class UkfConfig:
    """The scaled unscented transform (Wan & van der Merwe 2000): sigma-point spread alpha, prior-knowledge
    beta (2 is optimal for Gaussians), secondary scaling kappa; lambda = alpha^2 (n + kappa) - n."""

    alpha: float = spec(0.5, "sigma-point spread alpha in (0, 1]", minimum=0.0, maximum=1.0, exclusive_minimum=True)
    beta: float = spec(2.0, "prior-distribution weight beta (2: Gaussian)", minimum=0.0)
    kappa: float = spec(0.0, "secondary scaling kappa; n + kappa > 0 with n = 12 error coordinates, so that the "
                             "sigma-point scale n + lambda = alpha^2 (n + kappa) is positive", minimum=-12.0,
                        exclusive_minimum=True)

    def __post_init__(self) -> None:
        """Re-check the ranges on direct construction (``spec`` checks only parameters read by ``from_params``)."""
        error_dim = 12  # ea_model.state.ERROR_DIM: the UKF's sigma points live in the 12 error coordinates
        checks = (("alpha", 0.0 < self.alpha <= 1.0, "in (0, 1]"), ("beta", self.beta >= 0.0, ">= 0"),
                  ("kappa", self.kappa > -error_dim, f"> -{error_dim} (n + kappa > 0, n = {error_dim})"))
        for name, valid, allowed in checks:
            value = getattr(self, name)
            if not (math.isfinite(value) and valid):
                raise ConfigError(f"estimator.ukf.{name} = {value!r}: expected a finite value {allowed}")


@dataclass(frozen=True)
class DisturbanceStateConfig:
    """The random walks of the augmented disturbance states (estimator.disturbance_states): a body-frame force
    [N] and torque [N m] on the vehicle, each component's std per step.

    Defaults: P0 spans the INDI study's cells (0.5 N, 0.01 N m at 1σ); the walks (0.032 N, 3.2e-4 N m per √s)
    follow a changing wind within ~0.06 s on paper_text's accelerometer, leaving d̂ a steady 1σ of ~8 mN and
    ~0.2 mN m. Flown paper_text lemniscates score within 4 % of these with walks 10-30x smaller."""

    force_std: float = spec(1.0e-3, "per-step random-walk std of each body-force component [N]", minimum=0.0)
    torque_std: float = spec(1.0e-5, "per-step random-walk std of each body-torque component [N m]", minimum=0.0)
    initial_force_std: float = spec(0.5, "initial std of each body-force component [N]", minimum=0.0,
                                    exclusive_minimum=True)
    initial_torque_std: float = spec(0.01, "initial std of each body-torque component [N m]", minimum=0.0,
                                     exclusive_minimum=True)


GROUPS = 4
"""Error-coordinate groups of three: position, body velocity, attitude, body rates."""


@dataclass(frozen=True)
class EstimatorConfig:
    """Process noise, initial uncertainty and innovation gate of the error-state EKF.

    ``process_noise_std`` is per *step* (per call of ``ekf_predict``), in the same error groups
    and with the same convention as the plant's ``sim.process_noise_std`` (x <- x ⊕ w after the
    integration step), so that Q = diag(std^2) matches the plant when the two agree.
    """

    process_noise_std: tuple[float, ...] = spec(
        (1.0e-6, 1.0e-4, 1.0e-6, 1.0e-4),
        "per-step process noise std Q^(1/2) for (position [m], velocity [m/s], attitude [rad], "
        "rates [rad/s])",
        minimum=0.0, length=GROUPS,
    )
    initial_std: tuple[float, ...] = spec(
        (0.05, 0.02, 0.005, 0.005),
        "initial std P0^(1/2) for (position [m], velocity [m/s], attitude [rad], rates [rad/s])",
        minimum=0.0, exclusive_minimum=True, length=GROUPS,
    )
    gating_enabled: bool = spec(True, "reject measurements whose innovation fails the chi-square gate")
    gate_probability: float = spec(
        0.9999, "chi-square gate probability per sensor (threshold chi2.ppf(p, dof)); in (0, 1)",
        minimum=0.0, exclusive_minimum=True, maximum=1.0,
    )
    covariance_propagation: CovariancePropagation = spec(
        CovariancePropagation.DISCRETE,
        "discrete: P <- Phi P Phi^T + Q with Phi = exp(F dt) to third order (the filter); continuous_jacobian: "
        "P <- F P F^T + Q with the continuous Jacobian F, as the public code's S_Solve.m does (reproduces the "
        "code, not a recommended filter)",
    )
    first_update_step: int = spec(
        0, "first step whose samples are fused: 0 = from t = 0 (the sensors sample at t = 0); 1 = the public "
           "code (S_Solve.m's loop starts at its sample 2, so its first update is at t = dt). Samples of earlier "
           "steps are dropped, not counted", minimum=0,
    )
    attitude_residual: AttitudeResidual = spec(
        AttitudeResidual.ROTATION_VECTOR,
        "attitude innovation: rotation_vector (log(q_hat^-1 q_meas), wrap-free) or paper_code_unwrapped_yaw (the "
        "public code's quirk, S_Solve.m 34: its Euler yaw residual is not wrapped, so when measurement and "
        "estimate straddle +-pi it carries an extra 2 pi; reproduces the code, not a recommended filter)",
    )
    period_steps: int = spec(
        1, "estimation period in physics steps: /odom is published every period_steps steps (every sample is "
           "still fused at its own step); must divide controller.period_steps", minimum=1,
    )
    kind: EstimatorKind = spec(
        EstimatorKind.EKF,
        "the filter: ekf (error-state EKF), ukf (scaled unscented filter on the same error coordinates and "
        "models), iekf (right-invariant EKF on SE_2(3), the IMU as its input); all publish the same /odom",
    )
    ukf: UkfConfig = section(UkfConfig, "ukf.")
    disturbance_states: bool = spec(
        False, "augment the state with a body force and torque random walk (estimator.disturbance.*), estimated "
               "from the model's residual; ekf only")
    disturbance: DisturbanceStateConfig = section(DisturbanceStateConfig, "disturbance.")

    def __post_init__(self) -> None:
        """Re-check what ``spec`` cannot express (open upper bound of p) and direct construction."""
        for name, strict in (("process_noise_std", False), ("initial_std", True)):
            values = getattr(self, name)
            if len(values) != GROUPS:
                raise ConfigError(f"estimator.{name} has {len(values)} elements; expected {GROUPS}")
            for i, v in enumerate(values):
                if not math.isfinite(v) or v < 0.0 or (strict and v == 0.0):
                    bound = "> 0" if strict else ">= 0"
                    raise ConfigError(f"estimator.{name}[{i}] = {v!r}: expected a finite value {bound}")
        if self.disturbance_states and self.kind != EstimatorKind.EKF:
            raise ConfigError(f"estimator.disturbance_states = true needs estimator.kind = ekf; got {self.kind!s}")
        if self.kind != EstimatorKind.EKF and (self.first_update_step or self.covariance_propagation
                                               != CovariancePropagation.DISCRETE
                                               or self.attitude_residual != AttitudeResidual.ROTATION_VECTOR):
            raise ConfigError(f"estimator.kind = {self.kind!s}: the public code's options (first_update_step, "
                              "covariance_propagation, attitude_residual) exist for the ekf only; leave them at "
                              "their defaults")
        if not 0.0 < self.gate_probability < 1.0:
            raise ConfigError(
                f"estimator.gate_probability = {self.gate_probability!r}: expected a value in (0, 1)"
            )


SECTIONS: Sections = {"estimator.": EstimatorConfig}
"""The schema section of the estimator."""
