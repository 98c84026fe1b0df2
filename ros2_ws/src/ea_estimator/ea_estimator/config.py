"""Estimator parameters (schema section ``estimator.``)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from ea_model.config import ConfigError, Sections, spec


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
        if not 0.0 < self.gate_probability < 1.0:
            raise ConfigError(
                f"estimator.gate_probability = {self.gate_probability!r}: expected a value in (0, 1)"
            )


SECTIONS: Sections = {"estimator.": EstimatorConfig}
"""The schema section of the estimator."""
