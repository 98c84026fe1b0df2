"""The estimation-awareness term Δ(η) of EA-INDI (paper, "Architecture and Mechanism").

Σ is the 6x6 estimation-error covariance of the acceleration-row states (v^B, ω^B), in that
order and in the body frame `base_link`: exactly ``nav_msgs/Odometry.twist.covariance`` (row
major) as the estimator publishes it, so the controller needs nothing else from the estimator.

Σ̄ = D^-1/2 Σ D^-1/2 is its correlation matrix (unit diagonal). Δ = (I - Σ̄) ẋ̂ therefore has
no diagonal part: Δ = -offdiag(Σ̄) ẋ̂. It vanishes when the estimation errors are uncorrelated
(Σ diagonal, whatever the variances) and grows with the cross-correlations. Being a function of Σ̄ alone,
it does not vanish as the uncertainty does: Σ -> c Σ with c -> 0 leaves Σ̄, hence Δ, unchanged.

Parametric awareness (``controller.awareness = parametric``, section "Parametric Awareness") instead backs the
translational gains off by s(η) (:func:`gain_scale`), which tends to 1 (the nominal law) as Σ -> 0.
"""

from __future__ import annotations

import math

import numpy as np

from ea_controller.config import ParametricConfig
from ea_controller.control_kernels import NON_FINITE_COVARIANCE, OK, awareness_into, correlation_into

TWIST_NAMES = ("v_x", "v_y", "v_z", "omega_x", "omega_y", "omega_z")
"""Names of the twist covariance rows (v^B, ω^B), for error messages."""


def covariance_error(code: int, row: int, column: int, covariance: np.ndarray) -> ValueError:
    """The ValueError for an invalid covariance Σ, naming the entry and what is allowed."""
    value = float(covariance[row, column])
    if code == NON_FINITE_COVARIANCE:
        return ValueError(f"covariance: entry [{row}, {column}] = {value!r} is not finite")
    name = f" ({TWIST_NAMES[row]})" if covariance.shape == (6, 6) else ""
    return ValueError(f"covariance: variance [{row}, {row}] = {value!r}{name} must be positive "
                      "(a zero or negative variance has no correlation coefficient)")


def _as_covariance(sigma: np.ndarray) -> np.ndarray:
    cov = np.asarray(sigma, dtype=float)
    if cov.ndim == 1 and cov.size in (9, 36):  # a flat row-major message array
        n = 3 if cov.size == 9 else 6
        cov = cov.reshape(n, n)
    if cov.ndim != 2 or cov.shape[0] != cov.shape[1]:
        raise ValueError(f"covariance must be a square matrix; got shape {cov.shape}")
    return cov


def correlation_matrix(sigma: np.ndarray) -> np.ndarray:
    """Σ̄ = D^-1/2 Σ D^-1/2 with D = diag(Σ) (eq:corr).

    Raises ValueError, naming the entry, for a non-finite entry or a variance that is zero or
    negative; the result is never NaN. For a valid (symmetric positive semi-definite) Σ the
    result is symmetric with unit diagonal and entries in [-1, 1].
    """
    cov = np.ascontiguousarray(_as_covariance(sigma))
    out = np.empty_like(cov)
    code, row, column = correlation_into(cov, out)
    if code != OK:
        raise covariance_error(code, row, column, cov)
    return out


def awareness_term(sigma: np.ndarray, xdot_hat: np.ndarray) -> np.ndarray:
    """Δ(η) = (I - Σ̄) ẋ̂ (eq:EA_act, with Σ̄ of eq:corr); ẋ̂ = (v̇^B, ω̇^B) from the model."""
    xdot = np.ascontiguousarray(xdot_hat, dtype=float)
    corr = correlation_matrix(sigma)
    if corr.shape[0] != xdot.shape[0]:
        raise ValueError(f"covariance is {corr.shape[0]}x{corr.shape[0]} but ẋ̂ has {xdot.shape[0]} rows")
    out = np.empty_like(xdot)
    awareness_into(corr, xdot, out)
    return out


def velocity_uncertainty(twist_covariance: np.ndarray) -> float:
    """η = sqrt(tr Σ_vv / 3): the RMS std of the body-velocity estimate [m/s] (Σ_vv: the first 3x3 block of the
    twist covariance, flat row-major 36 or 6x6)."""
    flat = np.asarray(twist_covariance, dtype=float).reshape(36)
    mean_variance = float(flat[0] + flat[7] + flat[14]) / 3.0
    return math.sqrt(mean_variance) if mean_variance >= 0.0 else math.nan  # NaN stays NaN (max(0, NaN) is 0)


def gain_scale(twist_covariance: np.ndarray, config: ParametricConfig) -> float:
    """K(η): s(η) = max(minimum_scale, 1 / (1 + η / reference_std)) with η = :func:`velocity_uncertainty`.

    Monotone non-increasing in η, in [minimum_scale, 1], and 1 at η = 0: the nominal gains when the estimate is
    certain. A non-finite η (an invalid covariance) gives the floor, the cautious side.
    """
    eta = velocity_uncertainty(twist_covariance)
    if not np.isfinite(eta):
        return config.minimum_scale
    return max(config.minimum_scale, 1.0 / (1.0 + eta / config.reference_std))
