"""Estimator consistency from what a bag carries: marginal NEES of the pose and of the twist.

/odom carries the 6x6 pose covariance (position, attitude about world axes) and the 6x6 twist
covariance (v^B, omega^B) but not their cross terms. The NEES of a sub-vector under its marginal
covariance is exactly chi-square with the sub-vector's dimension, so each block is tested on its own
(6 degrees of freedom each) — no approximation of the missing cross terms is needed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ea_model.rotations import quat_to_rotmat
from ea_model.state import QUAT, difference
from scipy.stats import chi2


@dataclass(frozen=True)
class ConsistencySummary:
    """Run-averaged NEES of pose and twist with the share of steps inside the per-step 95 % band."""

    pose_nees_mean: float
    twist_nees_mean: float
    pose_in_band: float
    twist_in_band: float
    dof: int = 6

    @staticmethod
    def band(dof: int = 6, confidence: float = 0.95) -> tuple[float, float]:
        """Per-step two-sided χ² band."""
        tail = 0.5 * (1.0 - confidence)
        return float(chi2.ppf(tail, dof)), float(chi2.ppf(1.0 - tail, dof))


def block_nees(
    x_true: np.ndarray, x_hat: np.ndarray, pose_cov: np.ndarray, twist_cov: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-step (pose NEES, twist NEES) for (N, 13) states and (N, 6, 6) covariances."""
    n = len(x_true)
    pose = np.empty(n)
    twist = np.empty(n)
    for k in range(n):
        delta = difference(x_true[k], x_hat[k])
        world_attitude = quat_to_rotmat(x_hat[k, QUAT]) @ delta[6:9]  # R = Exp(R̂ δθ) R̂
        pose_error = np.concatenate([delta[0:3], world_attitude])
        twist_error = np.concatenate([delta[3:6], delta[9:12]])
        pose[k] = pose_error @ np.linalg.solve(pose_cov[k], pose_error)
        twist[k] = twist_error @ np.linalg.solve(twist_cov[k], twist_error)
    return pose, twist


def summarize_consistency(pose_nees: np.ndarray, twist_nees: np.ndarray) -> ConsistencySummary:
    """Means and in-band fractions (expected: mean 6, 95 % of steps in band)."""
    low, high = ConsistencySummary.band()

    def inside(values: np.ndarray) -> float:
        return float(np.mean((values >= low) & (values <= high)))

    return ConsistencySummary(float(np.mean(pose_nees)), float(np.mean(twist_nees)), inside(pose_nees),
                              inside(twist_nees))
